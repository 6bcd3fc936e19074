"""POST /api/v1/models/{id}/diagnose on a rig-built model with a pair of rig parameters the data cannot
tell apart (issue 13, item 3): the answer (through the response schema, which forbids undeclared keys)
moves one, names the other as confounded with the combination the data determine, and carries the
``dropped`` list."""

from __future__ import annotations

import numpy as np
from fastapi.testclient import TestClient

from tests.api.test_diagnosis import W, post_measurement
from tests.engine.diagnose.diagnose_cases import channel_matrix

KS, KP = "actuators[0].ks_N_per_m", "actuators[0].kp_N_per_m"


def test_a_confounded_pair_is_named_through_the_api(client: TestClient) -> None:
    from app.engine.structure.rig import build_rig, load_preset, with_parameters

    rig = client.post("/api/v1/rigs", json={"preset": "seed-rig"}).json()
    mid = client.post(f"/api/v1/rigs/{rig['id']}/build").json()["model_id"]
    desc = load_preset("seed-rig")
    ks0 = desc.to_dict()["actuators"][0]["ks_N_per_m"]
    kp0 = desc.to_dict()["actuators"][0]["kp_N_per_m"]
    truth = build_rig(with_parameters(desc, {KS: 1.05 * ks0})).model
    meas = post_measurement(client, channel_matrix(truth, W), seed=6)
    r = client.post(f"/api/v1/models/{mid}/diagnose", json={
        "measurement_id": meas, "rig_parameters": [KS, KP], "effects": ["parameter_error"]})
    assert r.status_code == 200, r.text
    rep = r.json()
    assert isinstance(rep["dropped"], list)
    (eff,) = rep["effects"]
    p = eff["parameters"]
    other = {KS: KP, KP: KS}[p["parameter"]]
    assert p["unique"] is False and [c["parameter"] for c in p["confounded_with"]] == [other]
    net_true = kp0 - 1.05 * ks0
    sign = 1.0 if p["parameter"] == KP else -1.0  # kp - ks, or ks - kp
    np.testing.assert_allclose(sign * p["combination_value"], net_true, rtol=3e-3)
    assert "combination_value" in eff["confidence"]
    assert any("confounded" in n for n in rep["notes"])
