"""The units check through the API (issue 13), and a stored measurement's GET answer as a CLI file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.cli.main import main
from tests.engine.diagnose.diagnose_cases import CHANNELS, OMEGA, channel_matrix, eq520, noisy

MM = {"length": "mm", "force": "N", "time": "s"}


def _body(G: np.ndarray, units: dict[str, str] | None, name: str) -> dict[str, object]:
    Gm, sigma = noisy(G, np.random.default_rng(5))
    chans = [{"output": o, "input": i, "real": Gm[k].real.tolist(), "imag": Gm[k].imag.tolist(),
              "std": sigma[k].tolist()} for k, (o, i) in enumerate(CHANNELS)]
    return {"name": name, "omega_rad_s": OMEGA.tolist(), "channels": chans, **({"units": units} if units else {})}


def test_diagnose_and_compare_say_units_mismatch(client: TestClient, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    r = client.post("/api/v1/models", json={**eq520().to_dict(), "units": MM, "name": "eq520 mm"})
    assert r.status_code == 201, r.text
    model_id = r.json()["id"]
    G = channel_matrix(eq520(), OMEGA)  # the mm model's numbers
    bad = client.post("/api/v1/measurements", json=_body(G, None, "sweep as m"))  # uploaded without units: read as m
    good = client.post("/api/v1/measurements", json=_body(G, MM, "sweep in mm"))
    assert bad.status_code == 201 and good.status_code == 201, bad.text
    d = client.post(f"/api/v1/models/{model_id}/diagnose", json={"measurement_id": bad.json()["id"]})
    assert d.status_code == 200, d.text
    rep = d.json()
    assert rep["verdict"].startswith("units mismatch") and rep["effects"] == []
    uc = rep["units_check"]
    assert uc["consistent"] is False and uc["factor"] == 1000.0 and uc["likely_measurement_units"] == {"length": "mm"}
    d = client.post(f"/api/v1/models/{model_id}/diagnose", json={"measurement_id": good.json()["id"]}).json()
    assert d["units_check"]["consistent"] is True and d["effects"] == []
    c = client.post(f"/api/v1/measurements/{bad.json()['id']}/compare", json={"model_ids": [model_id]})
    assert c.status_code == 200, c.text
    assert c.json()["units_check"]["consistent"] is False
    # the GET answer of a stored measurement is a valid CLI measurement file (its units included)
    got = client.get(f"/api/v1/measurements/{good.json()['id']}")
    assert got.status_code == 200
    meas = tmp_path / "meas.json"
    meas.write_text(got.text)
    model = tmp_path / "model.json"
    model.write_text(client.get(f"/api/v1/models/{model_id}").text)
    assert main(["diagnose", str(model), str(meas), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["units_check"]["consistent"] is True and out["effects"] == []
    # --units overrides the file's own units
    assert main(["diagnose", str(model), str(meas), "--units", '{"length": "m"}', "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["units_check"]["factor"] == 1000.0
