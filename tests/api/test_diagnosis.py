"""POST /api/v1/models/{id}/diagnose on SQLite and PostgreSQL (issue 6)."""

from __future__ import annotations

from typing import Any

import numpy as np
from fastapi.testclient import TestClient

from tests.engine.diagnose.diagnose_cases import CHANNELS, OMEGA, channel_matrix, eq520, noisy

W = np.geomspace(20.0, 3000.0, 300)


def post_model(client: TestClient, A: Any = None, name: str = "eq520") -> int:
    m = eq520()
    body = {**m.to_dict(), "name": name}
    if A is not None:
        body["A"] = A
    r = client.post("/api/v1/models", json=body)
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def post_measurement(client: TestClient, G: np.ndarray, seed: int = 1, name: str = "meas",
                     channels=CHANNELS) -> int:
    Gm, sigma = noisy(G, np.random.default_rng(seed))
    body = {"name": name, "omega_rad_s": W.tolist(), "channels": [
        {"output": o, "input": i, "real": Gm[k].real.tolist(), "imag": Gm[k].imag.tolist(), "std": sigma[k].tolist()}
        for k, (o, i) in enumerate(channels)]}
    r = client.post("/api/v1/measurements", json=body)
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def truth() -> np.ndarray:
    return channel_matrix(eq520(), W)


def test_a_sensor_gain_is_found_and_the_augmented_model_stored(client: TestClient) -> None:
    mid = post_model(client)
    G = truth()
    G[[2, 3]] *= 1.08  # y_t reads 8 % high
    meas = post_measurement(client, G)
    r = client.post(f"/api/v1/models/{mid}/diagnose", json={"measurement_id": meas})
    assert r.status_code == 200, r.text
    rep = r.json()
    assert [e["kind"] for e in rep["effects"]] == ["sensor_gain"]
    e = rep["effects"][0]
    assert e["parameters"]["output"] == "y_t"
    np.testing.assert_allclose(e["parameters"]["gain"], 1.08, rtol=0.005)
    assert rep["residual_test"]["explained"] is False and rep["noise_source"] == "std"
    assert rep["error_after"]["nrmse"] < rep["error_before"]["nrmse"] / 2
    assert rep["impact"]["b_max_before"] is not None and rep["impact"]["b_max_after"] is not None
    # b_max scales with 1 / gain on g_yt,w: the sensor reading 8 % high lowers b_max by 1.08
    np.testing.assert_allclose(rep["impact"]["b_max_before"] / rep["impact"]["b_max_after"], 1.08, rtol=0.01)
    aug = client.get(f"/api/v1/models/{rep['augmented_model_id']}").json()
    assert aug["source"] == "augmented" and aug["parent_id"] == mid and aug["measurement_id"] == meas
    assert aug["meta"]["diagnosis"]["effects"][0]["kind"] == "sensor_gain"
    # an identical request returns the stored report and stores no second model
    again = client.post(f"/api/v1/models/{mid}/diagnose", json={"measurement_id": meas}).json()
    assert again["analysis"]["cached"] is True and again["augmented_model_id"] == rep["augmented_model_id"]
    listed = client.get("/api/v1/models", params={"source": "augmented"}).json()
    assert listed["total"] == 1


def test_a_delay_is_stored_as_pade_states_with_the_exact_delay_in_meta(client: TestClient) -> None:
    mid = post_model(client)
    meas = post_measurement(client, truth() * np.exp(-1j * W * 0.8e-3))
    rep = client.post(f"/api/v1/models/{mid}/diagnose",
                      json={"measurement_id": meas, "effects": ["time_delay"], "pade_order": 3}).json()
    assert [e["kind"] for e in rep["effects"]] == ["time_delay"]
    aug = client.get(f"/api/v1/models/{rep['augmented_model_id']}").json()
    assert aug["n_states"] == 4 + 2 * 3
    np.testing.assert_allclose(aug["meta"]["exact_input_delays_s"]["w"], 0.8e-3, rtol=0.01)


def test_noise_only_stores_nothing_new(client: TestClient, row_counts) -> None:
    mid = post_model(client)
    meas = post_measurement(client, truth(), seed=3)
    before = row_counts()["models"]
    rep = client.post(f"/api/v1/models/{mid}/diagnose", json={"measurement_id": meas}).json()
    assert rep["effects"] == [] and rep["augmented_model_id"] is None
    assert rep["verdict"].startswith("no effect")
    assert row_counts()["models"] == before


def test_unknown_measurement_is_404_and_writes_nothing(client: TestClient, row_counts) -> None:
    mid = post_model(client)
    before = row_counts()
    r = client.post(f"/api/v1/models/{mid}/diagnose", json={"measurement_id": 999})
    assert r.status_code == 404
    assert r.json()["field"] == "measurement_id"
    assert row_counts() == before


def test_unknown_model_is_404(client: TestClient) -> None:
    r = client.post("/api/v1/models/999/diagnose", json={"measurement_id": 1})
    assert r.status_code == 404


def test_no_shared_channel_is_422_and_writes_nothing(client: TestClient, row_counts) -> None:
    mid = post_model(client)
    G = truth()[:1]
    meas = post_measurement(client, G, channels=(("y_z", "q"),))
    before = row_counts()
    r = client.post(f"/api/v1/models/{mid}/diagnose", json={"measurement_id": meas})
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["field"] == "measurement_id" and "share no channel" in body["detail"]
    assert row_counts() == before


def test_bad_effect_kinds_and_limits_are_422(client: TestClient) -> None:
    mid = post_model(client)
    meas = post_measurement(client, truth())
    r = client.post(f"/api/v1/models/{mid}/diagnose", json={"measurement_id": meas, "effects": ["gremlins"]})
    assert r.status_code == 422 and r.json()["field"] == "effects"
    r = client.post(f"/api/v1/models/{mid}/diagnose", json={"measurement_id": meas, "max_effects": 0})
    assert r.status_code == 422 and r.json()["field"] == "max_effects"
    r = client.post(f"/api/v1/models/{mid}/diagnose", json={"measurement_id": meas, "pade_order": 40})
    assert r.status_code == 422 and r.json()["field"] == "pade_order"
    r = client.post(f"/api/v1/models/{mid}/diagnose", json={"measurement_id": "x"})
    assert r.status_code == 422


def test_unstable_model_is_diagnosed_with_impact_null_and_the_reason(client: TestClient) -> None:
    A = (np.array(eq520().A) + 40.0 * np.eye(4)).tolist()
    mid = post_model(client, A=A, name="unstable")
    meas = post_measurement(client, truth())
    r = client.post(f"/api/v1/models/{mid}/diagnose", json={"measurement_id": meas, "max_effects": 1})
    assert r.status_code == 200, r.text
    imp = r.json()["impact"]
    assert imp["b_max_before"] is None and "stable" in imp["b_max_note"]
    _ = OMEGA


def test_a_rig_built_model_gets_a_physical_explanation(client: TestClient) -> None:
    from app.engine.structure.rig import build_rig, load_preset, with_parameters

    rig = client.post("/api/v1/rigs", json={"preset": "seed-rig"}).json()
    mid = client.post(f"/api/v1/rigs/{rig['id']}/build").json()["model_id"]
    desc = load_preset("seed-rig")
    e0 = desc.to_dict()["materials"]["aluminium"]["E_Pa"]
    truth = build_rig(with_parameters(desc, {"materials.aluminium.E_Pa": 1.05 * e0})).model
    meas = post_measurement(client, channel_matrix(truth, W), seed=4)
    r = client.post(f"/api/v1/models/{mid}/diagnose", json={
        "measurement_id": meas, "rig_parameters": ["materials.aluminium.E_Pa"]})
    assert r.status_code == 200, r.text
    rep = r.json()
    assert [e["kind"] for e in rep["effects"]] == ["parameter_error"]
    np.testing.assert_allclose(rep["effects"][0]["parameters"]["value"], 1.05 * e0, rtol=0.003)
    aug = client.get(f"/api/v1/models/{rep['augmented_model_id']}").json()
    assert aug["n_states"] == 186 and aug["rig_id"] == rig["id"] and aug["parent_id"] == mid
