"""Heavy analyses in a worker process (issue 15, :mod:`app.domains.kit.isolate`).

The time limit and a disconnect *stop* the computation (its process is killed and reaped,
nothing is stored), an allocation past the memory budget is a 413 and the server stays
healthy, an engine error in the worker is the same 422, and the answers are those of the
engine called directly. Long computations are stand-ins (an engine function replaced by a
spin or an allocation, inherited by the forked child), so these tests take seconds.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import psutil
import pytest
from sqlalchemy import text

from app.api.guard import heavy_in_flight
from app.db.session import make_engine
from app.domains.analyses.stability_schemas import StabilityRequest
from app.domains.analyses.stability_service import stability_result
from app.domains.errors import PayloadTooLargeError, ServiceUnavailableError
from app.domains.kit import isolate
from app.engine.core.errors import UnknownChannelError
from app.engine.core.jsonable import plain
from app.engine.core.statespace import StateSpace
from tests.api.conftest import ClientFactory
from tests.api.test_identification import upload
from tests.api.test_stability import eq_5_20_body, store
from tests.live import free_port, running_server

pytestmark = pytest.mark.skipif(not isolate.supported(), reason="worker processes need os.fork (Linux)")

REPO = Path(__file__).resolve().parents[2]


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def _spin() -> None:
    while True:  # a computation that never ends on its own
        pass


# ------------------------------------------------------------------ the runner itself


def test_outside_a_heavy_request_the_closure_runs_in_the_calling_thread() -> None:
    assert isolate.current() is None
    assert isolate.run(os.getpid, what="x") == os.getpid()
    with isolate.request_limits(threading.Event(), 5.0, 64, enabled=False):
        assert isolate.run(os.getpid, what="x") == os.getpid()


def test_inside_a_heavy_request_it_runs_in_a_child_and_returns_its_value() -> None:
    with isolate.request_limits(threading.Event(), 20.0, 256, enabled=True):
        pid, value = isolate.run(lambda: (os.getpid(), np.arange(5.0) ** 2), what="x")
    assert pid != os.getpid() and _gone(pid)
    np.testing.assert_array_equal(value, [0.0, 1.0, 4.0, 9.0, 16.0])
    assert isolate.running() == frozenset()


def test_errors_come_back_with_their_class_code_and_field() -> None:
    def bad() -> None:
        raise UnknownChannelError("no output 'q' (outputs: y_a, y_t)", field="output")

    with isolate.request_limits(threading.Event(), 20.0, 256, enabled=True):
        with pytest.raises(UnknownChannelError) as info:
            isolate.run(bad, what="x")
        assert info.value.detail == "no output 'q' (outputs: y_a, y_t)" and info.value.field == "output"
        assert info.value.code == "UnknownChannel"
        with pytest.raises(ZeroDivisionError) as zinfo:  # a bug keeps its class and the child's traceback
            isolate.run(lambda: 1 / 0, what="x")
        assert "isolated worker" in "".join(getattr(zinfo.value, "__notes__", []))
        with pytest.raises(TypeError, match="cannot be sent back"):
            isolate.run(lambda: threading.Lock(), what="x")


def test_a_cancelled_or_late_child_is_killed_and_reaped() -> None:
    cancel = threading.Event()
    pids: list[int] = []

    def watch() -> None:
        while not isolate.running():
            time.sleep(0.005)
        pids.extend(isolate.running())
        cancel.set()

    with isolate.request_limits(cancel, 60.0, 256, enabled=True):
        t = threading.Thread(target=watch)
        t.start()
        with pytest.raises(ServiceUnavailableError) as info:
            isolate.run(_spin, what="the spin")
        t.join()
    assert info.value.code == "RequestCancelled" and pids and _gone(pids[0])
    t0 = time.monotonic()
    with isolate.request_limits(threading.Event(), 0.3, 256, enabled=True):
        with pytest.raises(ServiceUnavailableError) as info:
            isolate.run(_spin, what="the spin")
    assert info.value.code == "RequestTimeout" and info.value.headers["Retry-After"] == "1"
    assert time.monotonic() - t0 < 2.0 and isolate.running() == frozenset()


def test_an_allocation_past_the_budget_is_a_413_naming_the_field() -> None:
    with isolate.request_limits(threading.Event(), 20.0, 64, enabled=True):
        with pytest.raises(PayloadTooLargeError) as info:
            isolate.run(lambda: np.ones(2**30), what="the big thing", field="points")  # 8 GB
        assert info.value.field == "points" and "64 MB" in info.value.detail
        # just under the budget is fine (the limit is the address space at the fork + budget + margin)
        assert isolate.run(lambda: float(np.ones(6 * 2**20).sum()), what="x") == 6 * 2**20


def test_the_child_cannot_touch_the_database(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'x.sqlite3'}")
    with engine.connect() as conn:
        conn.execute(text("SELECT 1"))  # a pooled connection the child inherits

    def use_db() -> int:
        with engine.connect() as c:
            return int(c.execute(text("SELECT 1")).scalar_one())

    with isolate.request_limits(threading.Event(), 20.0, 256, enabled=True):
        with pytest.raises(isolate.DatabaseInWorkerError):
            isolate.run(use_db, what="x")
    assert use_db() == 1  # the parent's pool is untouched
    engine.dispose()


# ------------------------------------------------------------------ through the API


def test_time_limit_answers_503_kills_the_child_and_stores_nothing(
    make_client: ClientFactory, row_counts: Callable[[], dict[str, int]], monkeypatch: pytest.MonkeyPatch,
) -> None:
    client = make_client(MAX_REQUEST_SECONDS=1.0)
    mid = upload(client, points=60)
    before = row_counts()
    monkeypatch.setattr("app.domains.identification.service.engine_identify", lambda *a, **k: _spin())
    seen: set[int] = set()
    with ThreadPoolExecutor(1) as pool:
        t0 = time.monotonic()
        future = pool.submit(client.post, f"/api/v1/measurements/{mid}/identify", json={"order": 4})
        while not future.done():
            seen |= isolate.running()
            time.sleep(0.01)
        r = future.result()
    assert r.status_code == 503, r.text
    assert r.json()["error"] == "RequestTimeout" and int(r.headers["retry-after"]) >= 1
    assert set(r.json()) == {"error", "detail", "field"}
    assert time.monotonic() - t0 < 5.0
    assert seen and all(_gone(pid) for pid in seen), seen  # the computation was stopped, not left running
    assert heavy_in_flight(client.app) == 0  # its slot is free at once
    assert row_counts() == before


def test_memory_blow_up_is_413_and_the_server_stays_healthy(
    make_client: ClientFactory, row_counts: Callable[[], dict[str, int]], monkeypatch: pytest.MonkeyPatch,
) -> None:
    client = make_client(MAX_REQUEST_MEMORY_MB=64)
    mid = upload(client, points=60)
    before = row_counts()
    real = sys.modules["app.domains.identification.service"].engine_identify

    def greedy(*args: Any, **kwargs: Any) -> Any:
        hoard = [np.ones(2**20) for _ in range(10_000)]  # 8 MB at a time, towards 80 GB
        return hoard

    monkeypatch.setattr("app.domains.identification.service.engine_identify", greedy)
    r = client.post(f"/api/v1/measurements/{mid}/identify", json={"order": 4})
    assert r.status_code in (413, 503), r.text
    assert set(r.json()) == {"error", "detail", "field"}
    if r.status_code == 413:
        assert r.json()["error"] == "PayloadTooLarge" and r.json()["field"] == "order"
    assert row_counts() == before
    assert client.get("/healthz").status_code == 200
    monkeypatch.setattr("app.domains.identification.service.engine_identify", real)
    assert client.post(f"/api/v1/measurements/{mid}/identify", json={"order": 4}).status_code == 201


def test_an_engine_error_in_the_worker_is_the_same_422(make_client: ClientFactory) -> None:
    answers = []
    for flag in (True, False):
        client = make_client(ISOLATE=flag)
        mid = store(client, eq_5_20_body(name=f"m {flag}"))
        r = client.post(f"/api/v1/models/{mid}/stability", json={
            "output": "nope", "input": "w", "cutting_coefficient_N_per_mm2": 2000.0})
        assert r.status_code == 422, r.text
        answers.append(r.json())
    assert answers[0] == answers[1]
    assert answers[0]["error"] == "UnknownChannel" and answers[0]["field"] == "output"


def test_isolated_results_equal_the_engine_called_directly(make_client: ClientFactory) -> None:
    req = {"output": "y_t", "input": "w", "cutting_coefficient_N_per_mm2": 2000.0,
           "spindle_speed_rpm": [1000.0, 12000.0]}
    e = eq_5_20_body()
    sys_ = StateSpace.from_arrays(e["A"], e["B"], e["C"], inputs=e["inputs"], outputs=e["outputs"],
                                  units=e["units"])
    direct = json.loads(json.dumps(plain(stability_result(sys_, StabilityRequest(**req)))))
    for flag in (True, False):
        client = make_client(ISOLATE=flag)
        mid = store(client, eq_5_20_body(name=f"m {flag}"))
        r = client.post(f"/api/v1/models/{mid}/stability", json=req)
        assert r.status_code == 200, r.text
        got = r.json()
        got.pop("analysis")
        assert got == direct  # bit-equal: the same engine, the result pickled losslessly


# ------------------------------------------------------------------ a live server, a real socket

_SPIN_SERVER = """
import uvicorn
import app.domains.identification.service as s
def spin(*a, **k):
    while True:
        pass
s.engine_identify = spin
uvicorn.run("app.api.app:create_app", factory=True, host="127.0.0.1", port={port}, log_level="warning")
"""


def test_a_disconnected_clients_computation_is_killed(tmp_path: Path) -> None:
    port = free_port()
    env = {**os.environ, "HILSTAB_DATABASE_URL": f"sqlite:///{tmp_path / 'hilstab.sqlite3'}",
           "HILSTAB_DATA_DIR": str(tmp_path), "HILSTAB_AUTO_UPGRADE": "true", "HILSTAB_SEED_ON_START": "false",
           "HILSTAB_AUTH_MODE": "none", "HILSTAB_MAX_HEAVY_REQUESTS": "1", "HILSTAB_MAX_REQUEST_SECONDS": "60",
           "PYTHONPATH": str(REPO), "OPENBLAS_NUM_THREADS": "1"}
    argv = [sys.executable, "-c", _SPIN_SERVER.replace("{port}", str(port))]
    with running_server(argv, port, env, tmp_path / "server.log", cwd=REPO, timeout_s=60) as url:
        server = next(p for p in psutil.Process().children() if str(port) in " ".join(p.cmdline()))
        from tests.api.test_identification import measurement_body

        with httpx.Client(base_url=url, timeout=30) as c:
            mid = c.post("/api/v1/measurements", json=measurement_body(points=60)).json()["id"]
            models_before = c.get("/api/v1/models").json()["total"]
        body = json.dumps({"order": 4}).encode()
        sock = socket.create_connection(("127.0.0.1", port))
        sock.sendall(f"POST /api/v1/measurements/{mid}/identify HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                     f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n\r\n".encode() + body)
        deadline = time.monotonic() + 30
        workers: list[psutil.Process] = []
        while not workers and time.monotonic() < deadline:
            workers = server.children()
            time.sleep(0.02)
        assert workers, "the identify never started its worker process"
        while workers[0].cpu_times().user < 0.05 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert workers[0].cpu_times().user >= 0.05  # it computes (spins)
        sock.close()  # the client goes away
        t0 = time.monotonic()
        while time.monotonic() - t0 < 10 and server.children():
            time.sleep(0.02)
        assert server.children() == [] and _gone(workers[0].pid), "the abandoned computation still runs"
        with httpx.Client(base_url=url, timeout=30) as c:
            assert c.get("/healthz").status_code == 200
            assert c.get("/api/v1/models").json()["total"] == models_before  # nothing stored
            # the single heavy slot is free again: another heavy analysis is answered, not 503 busy
            model = c.post("/api/v1/models", json={"name": "m", "A": [[-1.0]], "B": [[1.0]], "C": [[1.0]]})
            r = c.post(f"/api/v1/models/{model.json()['id']}/frequency-response",
                       json={"omega_rad_s": [1.0, 2.0]})
            assert r.status_code == 200, r.text
