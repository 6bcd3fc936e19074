"""``hilstab approve --server``: the server runs and stores the approval; the same checks as a local run.

A real HTTP server (uvicorn in a thread, token auth on) on a fresh database of each
backend; the CLI talks to it with urllib as it would in CI.
"""

from __future__ import annotations

import json
import re
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from app.api.app import create_app
from app.cli.main import main
from app.config import Settings
from app.db.arrays import pack
from app.db.tables import Controller
from tests import approval_truth as truth

TOKEN = "approval-test-token-0123"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def server(database_url: str, tmp_path: Path) -> Iterator[tuple[str, Any]]:
    import uvicorn

    app = create_app(Settings(DATABASE_URL=database_url, DATA_DIR=tmp_path, SEED_ON_START=False,
                              AUTH_MODE="token", API_TOKEN=TOKEN))
    port = _free_port()
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not srv.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("the test server did not start")
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{port}", app
    finally:
        srv.should_exit = True
        thread.join(timeout=10)


def _store(url: str, app: Any, tmp_path: Path) -> dict[str, int]:
    h = {"authorization": f"Bearer {TOKEN}"}
    with httpx.Client(base_url=url, headers=h, timeout=60) as c:
        model = c.post("/api/v1/models", json=truth.model_doc()).json()["id"]
        base = c.post("/api/v1/models", json=truth.model_doc(name="approved")).json()["id"]
        meas = c.post("/api/v1/measurements", files={"file": ("s.csv", (tmp_path / "sweep.csv").read_bytes(), "text/csv")},
                      data={"name": "sweep", "units": json.dumps({"length": "mm", "force": "N"})}).json()["id"]
    with app.state.sessionmaker.begin() as session:
        row = Controller(name="dK_D 10", kind="static", method="pd", model_id=model, n_states=0, n_inputs=4,
                         n_outputs=1, D=pack(truth.controller_doc(-10.0)["controller"]["K"]), inputs=truth.OUTPUTS,
                         outputs=["u"], result={"verified": True}, description="")
        session.add(row)
        session.flush()
        ctrl = int(row.id)
    return {"model_id": model, "measurement_id": meas, "controller_id": ctrl, "baseline_model_id": base}


def _count(url: str, model_id: int) -> int:
    r = httpx.get(f"{url}/api/v1/models/{model_id}/approvals", headers={"authorization": f"Bearer {TOKEN}"})
    return int(r.json()["total"])


def _without_units_source(checks: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{**c, "detail": re.sub(r" \(measurement units (?:[^()]|\([^)]*\))*\)", "", c["detail"])} for c in checks]


def test_server_run_stores_the_approval_and_equals_the_local_run(server: tuple[str, Any], tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    url, app = server
    truth.write_subject(tmp_path)
    ids = _store(url, app, tmp_path)
    local_doc = truth.base_policy()
    (tmp_path / "local.toml").write_text(truth.to_toml(local_doc))
    assert main(["approve", str(tmp_path / "local.toml"), "--json"]) == 0
    local = json.loads(capsys.readouterr().out)

    remote_doc = truth.base_policy()
    remote_doc["subject"] = {**ids, "measurement_units": {"length": "mm", "force": "N"}}
    (tmp_path / "remote.toml").write_text(truth.to_toml(remote_doc))
    junit = tmp_path / "junit.xml"
    code = main(["approve", str(tmp_path / "remote.toml"), "--server", url, "--token", TOKEN, "--json",
                 "--junit", str(junit)])
    remote = json.loads(capsys.readouterr().out)
    assert code == 0 and remote["verdict"] == "approved" and junit.exists()
    assert remote["policy_sha256"] == local["policy_sha256"]
    a, b = _without_units_source(remote["checks"]), _without_units_source(local["checks"])
    for x, y in zip(a, b, strict=True):
        for k in x:
            assert x[k] == y[k], (x["kind"], k, x[k], y[k])
    stored = httpx.get(f"{url}/api/v1/approvals/{remote['id']}", headers={"authorization": f"Bearer {TOKEN}"}).json()
    assert stored == remote and _count(url, ids["model_id"]) == 1


def test_server_refusals_exit_2_and_store_nothing(server: tuple[str, Any], tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    url, app = server
    truth.write_subject(tmp_path)
    ids = _store(url, app, tmp_path)
    doc = truth.base_policy()
    doc["subject"] = dict(ids)
    doc["check"][3]["output"] = "y_x"        # only the server knows the model's channels
    (tmp_path / "p.toml").write_text(truth.to_toml(doc))
    assert main(["approve", str(tmp_path / "p.toml"), "--server", url, "--token", TOKEN]) == 2
    assert "HTTP 422 InvalidPolicy (policy.check[3].output)" in capsys.readouterr().err
    doc["check"][3]["output"] = "y_t"
    (tmp_path / "p.toml").write_text(truth.to_toml(doc))
    assert main(["approve", str(tmp_path / "p.toml"), "--server", url, "--token", "wrong-token-0123456789"]) == 2
    assert "HTTP 401" in capsys.readouterr().err
    doc["subject"] = {"model": "model.json"}   # a file with --server
    (tmp_path / "p.toml").write_text(truth.to_toml(doc))
    assert main(["approve", str(tmp_path / "p.toml"), "--server", url, "--token", TOKEN]) == 2
    assert "(subject.model)" in capsys.readouterr().err
    assert _count(url, ids["model_id"]) == 0
