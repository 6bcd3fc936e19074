"""POST /api/v1/rigs/{id}/calibrate with a measured FRF (issue 13), on SQLite and PostgreSQL.

The measurement is made from the small rig with two parameters changed (hidden from the fit) and 1 %
noise with a std column; the calibration stores a new rig version with the fit report.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from fastapi.testclient import TestClient

from app.engine.structure.rig import RigDescription, build_rig, with_parameters
from tests.engine.diagnose.diagnose_cases import CHANNELS, channel_matrix, noisy
from tests.helpers import small_rig_doc

W = np.geomspace(40.0, 4000.0, 200)
E, KD = "materials.al.E_Pa", "actuators[0].kd_Ns_per_m"
TRUE = {E: 7.0e10 * 1.06, KD: 30.0 * 0.85}


def _measurement(units: dict[str, str] | None = None, scale: float = 1.0) -> dict[str, Any]:
    truth = build_rig(with_parameters(RigDescription.from_dict(small_rig_doc()), TRUE)).model
    Gm, sigma = noisy(channel_matrix(truth, W), np.random.default_rng(8))
    Gm, sigma = Gm * scale, sigma * scale
    return {"name": f"sweep x{scale:g}", "omega_rad_s": W.tolist(), **({"units": units} if units else {}),
            "channels": [{"output": o, "input": i, "real": Gm[k].real.tolist(), "imag": Gm[k].imag.tolist(),
                          "std": sigma[k].tolist()} for k, (o, i) in enumerate(CHANNELS)]}


def _setup(client: TestClient) -> tuple[dict[str, Any], int]:
    rig = client.post("/api/v1/rigs", json=small_rig_doc())
    meas = client.post("/api/v1/measurements", json=_measurement())
    assert rig.status_code == 201 and meas.status_code == 201, (rig.text, meas.text)
    return rig.json(), int(meas.json()["id"])


def test_calibrate_to_a_measured_frf(client: TestClient) -> None:
    rig, mid = _setup(client)
    r = client.post(f"/api/v1/rigs/{rig['id']}/calibrate", json={"measurement_id": mid, "parameters": [E, KD]})
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["previous_rig_id"] == rig["id"] and out["rig"]["version"] == 2
    doc = out["rig"]["document"]
    np.testing.assert_allclose(doc["materials"]["al"]["E_Pa"], TRUE[E], rtol=0.01)
    np.testing.assert_allclose(doc["actuators"][0]["kd_Ns_per_m"], TRUE[KD], rtol=0.01)
    for p in out["parameters"]:
        assert p["ci95_low"] <= TRUE[p["path"]] <= p["ci95_high"], p
    fit = out["frf_fit"]
    assert fit["nrmse_after"] < 0.2 * fit["nrmse_before"] and fit["noise_source"] == "std"
    assert fit["correlation"]["parameters"] == [E, KD] and fit["confounded"] == []
    assert out["residuals"] == [] and out["matched_modes"] == []
    stored = client.get(f"/api/v1/rigs/{out['rig']['id']}").json()
    assert stored["document"] == doc and stored["version"] == 2
    # bounds narrow the search: the fit stops at the bound and says so
    r = client.post(f"/api/v1/rigs/{rig['id']}/calibrate",
                    json={"measurement_id": mid, "parameters": [E], "bounds": {E: [6.5e10, 7.2e10]}})
    assert r.status_code == 200, r.text
    assert r.json()["parameters"][0]["at_bound"] is True


def test_refusals_write_nothing(client: TestClient, row_counts: Callable[[], dict[str, int]]) -> None:
    rig, mid = _setup(client)
    mm = client.post("/api/v1/measurements", json=_measurement(scale=1e3)).json()["id"]  # mm numbers read as m
    before = row_counts()
    for body, status, field in [
        ({"measurement_id": mid, "parameters": [E], "targets": {"natural_frequencies_rad_s": [100.0]}}, 422,
         "targets"),
        ({"parameters": [E]}, 422, "targets"),
        ({"measurement_id": 999, "parameters": [E]}, 404, "measurement_id"),
        ({"measurement_id": mid, "parameters": ["materials.gold.E_Pa"]}, 422, "parameters[0]"),
        ({"measurement_id": mid, "parameters": []}, 422, "parameters"),
        ({"measurement_id": mid, "parameters": [E], "bounds": {KD: [1.0, 2.0]}}, 422, "bounds"),
        ({"measurement_id": mm, "parameters": [E]}, 422, "measurement_id"),
    ]:
        r = client.post(f"/api/v1/rigs/{rig['id']}/calibrate", json=body)
        assert r.status_code == status, (body, r.text)
        assert r.json()["field"] == field, r.json()
    r = client.post(f"/api/v1/rigs/{rig['id']}/calibrate", json={"measurement_id": mm, "parameters": [E]})
    assert r.json()["detail"].startswith("units mismatch")
    assert row_counts() == before
