"""POST /api/v1/measurements/{id}/identify and /compare on SQLite and PostgreSQL.

The measurement is generated here from a known two-mode model with 0.3 % complex
relative noise and uploaded like any user's data.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.engine.core.frequency import frequency_response
from app.engine.core.statespace import StateSpace
from tests.helpers import TWO_MODE_WN_RAD_S, TWO_MODE_ZETA, two_mode_truth

WN = TWO_MODE_WN_RAD_S
ZETA = TWO_MODE_ZETA
NOISE = 0.003


def truth() -> StateSpace:
    return two_mode_truth()


def measurement_body(points: int = 400, seed: int = 0, with_std: bool = False, name: str = "rig FRF") -> dict[str, Any]:
    w = np.linspace(60.0, 1200.0, points)
    g = frequency_response(truth(), w)
    rng = np.random.default_rng(seed)
    channels = []
    for o, out in enumerate(("y_a", "y_t")):
        for i, inp in enumerate(("u", "w")):
            sigma = NOISE * np.abs(g[o, i])
            e = sigma * (rng.standard_normal(points) + 1j * rng.standard_normal(points)) / np.sqrt(2)
            y = g[o, i] + e
            ch: dict[str, Any] = {"output": out, "input": inp, "real": y.real.tolist(), "imag": y.imag.tolist()}
            if with_std:
                ch["std"] = sigma.tolist()
            channels.append(ch)
    return {"name": name, "omega_rad_s": w.tolist(), "channels": channels}


def upload(client: TestClient, **kwargs: Any) -> int:
    r = client.post("/api/v1/measurements", json=measurement_body(**kwargs))
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def test_identify_stores_the_model_and_returns_the_contract(client: TestClient) -> None:
    mid = upload(client)
    r = client.post(f"/api/v1/measurements/{mid}/identify", json={"order": 4})
    assert r.status_code == 201, r.text
    body = r.json()
    assert {"model_id", "model", "fit"} <= set(body)
    fit = body["fit"]
    for key in ("nrmse", "fit_percent", "per_channel", "poles", "aic", "bic", "converged", "weighting",
                "noise_level", "n_params", "iterations", "warnings"):
        assert key in fit, key
    assert fit["converged"] is True and fit["weighting"] == "relative" and fit["warnings"] == []
    assert {"output", "input", "nrmse", "db_rms", "phase_rms_deg"} <= set(fit["per_channel"][0])
    got = sorted((p["omega_n_rad_s"], p["zeta"]) for p in fit["poles"])
    for (w_got, z_got), w_true, z_true in zip(got, WN, ZETA, strict=True):
        assert w_got == pytest.approx(w_true, rel=2e-3)
        assert z_got == pytest.approx(z_true, rel=5e-2)
    assert fit["nrmse"] <= 1.2 * NOISE * 1.1  # noise NRMSE is ~NOISE; allow its sampling spread
    assert fit["noise_level"] == pytest.approx(NOISE, rel=0.2)
    assert r.headers["location"] == f"/api/v1/models/{body['model_id']}"
    stored = client.get(f"/api/v1/models/{body['model_id']}").json()
    assert stored["source"] == "identified" and stored["measurement_id"] == mid
    assert stored["n_states"] == 4 and stored["inputs"] == ["u", "w"] and stored["outputs"] == ["y_a", "y_t"]
    np.testing.assert_allclose(stored["A"], body["model"]["A"], rtol=0, atol=0)
    # the stored model is the one the report describes: its poles are the reported ones
    poles = client.get(f"/api/v1/models/{body['model_id']}/poles").json()["poles"]
    wn_stored = sorted({round(p["omega_n_rad_s"], 6) for p in poles})
    # round(., 6) (to pair the conjugates) moves each value by up to 5e-7 rad/s; both lists are
    # eigenvalues of the same stored 4-state A (round-off ~1e-13 relative)
    np.testing.assert_allclose(wn_stored, sorted(w for w, _ in got), rtol=1e-12, atol=5e-7)


def test_measured_output_form_with_velocity_outputs(client: TestClient) -> None:
    mid = upload(client, with_std=True)
    r = client.post(f"/api/v1/measurements/{mid}/identify",
                    json={"order": 4, "velocity_outputs": True, "state_form": "measured_outputs", "name": "id4"})
    assert r.status_code == 201, r.text
    body = r.json()
    model = body["model"]
    assert model["name"] == "id4"
    assert model["outputs"] == ["y_a", "y_t", "dy_a", "dy_t"] and model["states"] == model["outputs"]
    np.testing.assert_allclose(model["C"], np.eye(4), atol=1e-12)
    assert body["fit"]["weighting"] == "std" and body["fit"]["relative_degree"] == 2
    eig = np.linalg.eigvals(np.array(model["A"]))
    np.testing.assert_allclose(sorted(np.abs(eig)), sorted(WN * 2), rtol=2e-3)


def test_auto_order_reports_every_candidate(client: TestClient) -> None:
    mid = upload(client, points=300)
    r = client.post(f"/api/v1/measurements/{mid}/identify", json={"order": "auto", "max_order": 7})
    assert r.status_code == 201, r.text
    fit = r.json()["fit"]
    assert fit["order"] == 4
    orders = [c["order"] for c in fit["candidates"]]
    assert orders[:5] == [1, 2, 3, 4, 5]
    assert all({"order", "nrmse", "aic", "bic", "n_params"} <= set(c) for c in fit["candidates"])


@pytest.mark.parametrize(("body", "fieldname"), [
    ({"order": 0}, "order"),
    ({"order": 9}, "order"),  # above the configured limit of 8
    ({"order": 4, "outputs": ["y_z"]}, "outputs"),
    ({"order": 4, "omega_min_rad_s": 5000.0}, "omega_min_rad_s"),
    ({"order": 4, "omega_min_rad_s": 60.0, "omega_max_rad_s": 70.0}, "order"),  # 8 parameters... 2 frequencies
    ({"order": 6, "state_form": "measured_outputs"}, "state_form"),
    ({"order": 4, "weighting": "std"}, "weighting"),
    ({"order": "auto", "max_order": 9}, "max_order"),
    ({"order": "four"}, "order"),
    ({"order": True}, "order"),
    ({"order": 4, "bogus": 1}, "bogus"),
])
def test_refusals_are_422_and_write_nothing(
    make_client: Callable[..., TestClient], row_counts: Callable[[], dict[str, int]], body: dict[str, Any],
    fieldname: str,
) -> None:
    client = make_client(MAX_IDENTIFY_ORDER=8)
    mid = upload(client, points=200)
    before = row_counts()
    r = client.post(f"/api/v1/measurements/{mid}/identify", json=body)
    assert r.status_code == 422, r.text
    err = r.json()
    assert set(err) == {"error", "detail", "field"}
    assert err["field"] == fieldname, err
    assert row_counts() == before


def test_unknown_measurement_is_404(client: TestClient) -> None:
    r = client.post("/api/v1/measurements/999/identify", json={"order": 4})
    assert r.status_code == 404 and r.json()["field"] == "id"
    r = client.post("/api/v1/measurements/999/compare", json={"model_ids": [1]})
    assert r.status_code == 404


def test_compare_identified_and_reference_models(client: TestClient) -> None:
    mid = upload(client)
    id4 = client.post(f"/api/v1/measurements/{mid}/identify", json={"order": 4}).json()["model_id"]
    id2 = client.post(f"/api/v1/measurements/{mid}/identify", json={"order": 2}).json()["model_id"]
    t = truth()
    off = StateSpace.from_arrays(t.A * 1.04, t.B, t.C, inputs=list(t.inputs), outputs=list(t.outputs))
    fe = client.post("/api/v1/models", json={"name": "fe-like", **off.to_dict()}).json()["id"]
    r = client.post(f"/api/v1/measurements/{mid}/compare", json={"model_ids": [id4, id2, fe]})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["measurement_id"] == mid
    assert [m["model_id"] for m in body["models"]] == [id4, id2, fe]
    by_id = {m["model_id"]: m for m in body["models"]}
    assert by_id[id4]["nrmse"] < by_id[id2]["nrmse"] and by_id[id4]["nrmse"] < by_id[fe]["nrmse"]
    assert body["best"] == by_id[id4]["name"]
    assert by_id[id4]["n_params"] is not None and by_id[fe]["n_params"] is None
    assert by_id[id4]["aic"] is not None and by_id[fe]["aic"] is None
    assert len(body["overlay"]["channels"]) == 4
    ch = body["overlay"]["channels"][0]
    assert len(ch["models"]) == 3 and len(ch["measured"]["magnitude"]) == len(body["overlay"]["omega_rad_s"])
    # a band and a channel subset
    r = client.post(f"/api/v1/measurements/{mid}/compare",
                    json={"model_ids": [id4], "outputs": ["y_t"], "omega_max_rad_s": 600.0})
    assert r.status_code == 200
    assert r.json()["channels"] == [{"output": "y_t", "input": "u"}, {"output": "y_t", "input": "w"}]
    assert r.json()["band_rad_s"][1] <= 600.0
    # refusals
    other = client.post("/api/v1/models", json={"name": "other", "A": [[-1.0]], "B": [[1.0]], "C": [[1.0]],
                                                "inputs": ["v"], "outputs": ["z"]}).json()["id"]
    r = client.post(f"/api/v1/measurements/{mid}/compare", json={"model_ids": [id4, other]})
    assert r.status_code == 422 and r.json()["field"] == "model_ids"
    r = client.post(f"/api/v1/measurements/{mid}/compare", json={"model_ids": []})
    assert r.status_code == 422 and r.json()["field"] == "model_ids"
    r = client.post(f"/api/v1/measurements/{mid}/compare", json={"model_ids": [id4, 4242]})
    assert r.status_code == 404


def test_name_conflict_is_409_and_levels_must_be_chosen(
    client: TestClient, row_counts: Callable[[], dict[str, int]],
) -> None:
    mid = upload(client, points=200)
    assert client.post(f"/api/v1/measurements/{mid}/identify", json={"order": 4, "name": "id"}).status_code == 201
    before = row_counts()
    r = client.post(f"/api/v1/measurements/{mid}/identify", json={"order": 4, "name": "id"})
    assert r.status_code == 409 and r.json()["field"] == "name"
    assert row_counts() == before
    # a measurement with two excitation levels: the level must be named
    one = measurement_body(points=200, seed=1)
    two = measurement_body(points=200, seed=2)
    body = {"name": "two levels", "levels": [
        {"excitation_level": 1.0, "omega_rad_s": one["omega_rad_s"], "channels": one["channels"]},
        {"excitation_level": 2.0, "omega_rad_s": two["omega_rad_s"], "channels": two["channels"]},
    ]}
    r = client.post("/api/v1/measurements", json=body)
    assert r.status_code == 201, r.text
    lid = r.json()["id"]
    r = client.post(f"/api/v1/measurements/{lid}/identify", json={"order": 4})
    assert r.status_code == 422 and r.json()["field"] == "excitation_level"
    r = client.post(f"/api/v1/measurements/{lid}/identify", json={"order": 4, "excitation_level": 2.0})
    assert r.status_code == 201, r.text
    assert r.json()["fit"]["converged"] is True
