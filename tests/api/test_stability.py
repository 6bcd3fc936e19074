"""/models/{id}/stability, /models/{id}/root-locus, /rigs/{id}/root-locus, /rigs/{id}/pd-optimum
on SQLite and PostgreSQL: contract, stored results, 422 refusals that write nothing."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from scipy.optimize import linear_sum_assignment

from app.engine.core.frequency import direct_response
from app.engine.core.statespace import StateSpace
from tests.api.test_rigs import small_doc
from tests.helpers import published_models


def eq_5_20_body(name: str = "eq 5.20") -> dict[str, Any]:
    e = published_models()["eq_5_20_identified"]
    B = np.c_[e["B_u"], e["B_w"]].tolist()
    return {"name": name, "A": e["A"], "B": B, "C": np.eye(4).tolist(), "inputs": ["u", "w"],
            "outputs": ["y_a", "y_t", "dy_a", "dy_t"], "units": {"length": "mm", "force": "N"}}


def store(client: TestClient, body: dict[str, Any]) -> int:
    r = client.post("/api/v1/models", json=body)
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def test_stability_contract_and_stored_result(client: TestClient) -> None:
    mid = store(client, eq_5_20_body())
    req = {"output": "y_t", "input": "w", "cutting_coefficient_N_per_mm2": 2000.0,
           "spindle_speed_rpm": [1000.0, 12000.0]}
    r = client.post(f"/api/v1/models/{mid}/stability", json=req)
    assert r.status_code == 200, r.text
    d = r.json()
    for key in ("b_max", "b_max_unit", "chatter_frequency_rad_s", "min_real_part", "depth_limit", "lobes"):
        assert key in d
    assert d["b_max_unit"] == "N/mm"
    # independent: -1/(2 Re G) at the reported chatter frequency by a direct solve
    e = eq_5_20_body()
    sys_ = StateSpace.from_arrays(e["A"], e["B"], e["C"], inputs=e["inputs"], outputs=e["outputs"])
    g = direct_response(sys_.select(["y_t"], ["w"]), 1j * d["chatter_frequency_rad_s"])[0, 0]
    assert d["b_max"] == pytest.approx(-1 / (2 * g.real), rel=1e-9)
    assert 160 < d["b_max"] < 200  # the published base figure is 180 N/mm
    assert d["depth_limit"] == pytest.approx(d["b_max"] / 2000.0, rel=1e-12)
    assert d["b_lim_unit"] == "mm"
    lobe = d["lobes"][0]
    assert set(lobe) >= {"k", "spindle_speed_rpm", "b_lim"}
    assert len(lobe["spindle_speed_rpm"]) == len(lobe["b_lim"]) > 10
    env = [b for b in d["envelope"]["b_lim"] if b is not None]
    assert min(env) >= d["depth_limit"] * (1 - 1e-6)
    assert d["analysis"]["cached"] is False and d["analysis"]["engine_version"]
    again = client.post(f"/api/v1/models/{mid}/stability", json=req).json()
    assert again["analysis"]["cached"] is True
    assert again["analysis"]["analysis_id"] == d["analysis"]["analysis_id"]
    assert again["b_max"] == d["b_max"]
    listed = client.get("/api/v1/analyses", params={"kind": "stability", "model_id": mid}).json()
    assert listed["total"] == 1


def test_milling_object(client: TestClient) -> None:
    mid = store(client, eq_5_20_body())
    req = {"spindle_speed_rpm": [2000.0, 20000.0],
           "milling": {"teeth": 4, "K_t_N_per_mm2": 2000.0, "K_r": 0.3, "radial_immersion": 0.5, "mode": "up"}}
    r = client.post(f"/api/v1/models/{mid}/stability", json=req)
    assert r.status_code == 200, r.text
    m = r.json()["milling"]
    assert m["asymptote"] > 0 and m["b_lim_unit"] == "mm" and m["teeth"] == 4
    assert m["lobes"] and m["setup"]["x_channel"] == ["y_t", "w"]


@pytest.mark.parametrize(
    "body,code,field",
    [
        ({"output": "y_x"}, "UnknownChannel", "output"),
        ({"input": "f"}, "UnknownChannel", "input"),
        ({"spindle_speed_rpm": [5000.0, 100.0]}, "InvalidParameter", "spindle_speed_rpm"),
        ({"cutting_coefficient_N_per_mm2": -1.0}, None, "cutting_coefficient_N_per_mm2"),
        ({"milling": {"teeth": 2, "K_t_N_per_mm2": 600.0, "K_r": 0.3, "radial_immersion": 1.5}}, None,
         "milling.radial_immersion"),
        ({"bogus": 1}, None, "bogus"),
    ],
)
def test_stability_refusals_are_422_and_write_nothing(client: TestClient, row_counts, body: dict[str, Any],
                                                      code: str | None, field: str) -> None:
    mid = store(client, eq_5_20_body())
    before = row_counts()
    r = client.post(f"/api/v1/models/{mid}/stability", json=body)
    assert r.status_code == 422, r.text
    err = r.json()
    if code is not None:
        assert err["error"] == code
    assert err["field"] == field, err
    assert row_counts() == before


def test_unstable_and_never_negative_channels_are_422(client: TestClient, row_counts) -> None:
    unstable = store(client, {"name": "unstable", "A": [[0, 1], [-1e4, 3.0]], "B": [[0], [1]], "C": [[1, 0]],
                              "inputs": ["w"], "outputs": ["y_t"]})
    low_pass = store(client, {"name": "lp", "A": [[-5.0]], "B": [[1.0]], "C": [[1.0]], "inputs": ["w"],
                              "outputs": ["y_t"]})
    before = row_counts()
    r = client.post(f"/api/v1/models/{unstable}/stability", json={})
    assert r.status_code == 422 and r.json()["error"] == "UnstableModel"
    assert "1.5±" in r.json()["detail"]
    r = client.post(f"/api/v1/models/{low_pass}/stability", json={})
    assert r.status_code == 422 and r.json()["error"] == "NoStabilityLimit"
    assert row_counts() == before
    assert client.post("/api/v1/models/999/stability", json={}).status_code == 404


def test_model_root_locus(client: TestClient, row_counts) -> None:
    mid = store(client, eq_5_20_body())
    r = client.post(f"/api/v1/models/{mid}/root-locus",
                    json={"input": "u", "output": "dy_a", "gain_min": 0.0, "gain_max": 50.0, "points": 60})
    assert r.status_code == 200, r.text
    d = r.json()
    assert len(d["gains"]) >= 60 and len(d["branches"]) == 4
    assert all(len(b["real"]) == len(d["gains"]) for b in d["branches"])
    assert len(d["open_loop_poles"]) == 4 and len(d["zeros"]) == 3
    e = eq_5_20_body()
    A, B, C = np.array(e["A"]), np.array(e["B"])[:, 0], np.eye(4)[2]
    k = d["gains"][-1]
    ref = np.linalg.eigvals(A - k * np.outer(B, C))
    got = np.array([complex(b["real"][-1], b["imag"][-1]) for b in d["branches"]])
    dist = np.abs(got[:, None] - ref[None, :])
    rows, cols = linear_sum_assignment(dist)
    assert np.max(dist[rows, cols] / np.abs(ref[cols])) < 1e-9
    before = row_counts()
    bad = client.post(f"/api/v1/models/{mid}/root-locus", json={"input": "u", "output": "dy_a",
                                                               "gain_min": 5.0, "gain_max": 1.0})
    assert bad.status_code == 422 and bad.json()["field"] == "gain_max"
    bad = client.post(f"/api/v1/models/{mid}/root-locus", json={"input": "x", "output": "dy_a"})
    assert bad.status_code == 422 and bad.json()["field"] == "input"
    assert row_counts() == before


@pytest.fixture
def small_rig(client: TestClient) -> int:
    r = client.post("/api/v1/rigs", json=small_doc("stability rig"))
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def test_rig_root_locus_labels_the_tool_branch(client: TestClient, small_rig: int) -> None:
    r = client.post(f"/api/v1/rigs/{small_rig}/root-locus", json={"kd_max": 150.0, "points": 40})
    assert r.status_code == 200, r.text
    d = r.json()
    labels = [b["label"] for b in d["branches"]]
    assert "tool_bending" in labels and "tool_bending_conjugate" in labels
    assert d["kd_base_Ns_per_m"] in d["gains"] and d["gain_name"] == "kd_Ns_per_m"
    assert d["direct_check_tolerance_ratio"] <= 1.0
    cached = client.post(f"/api/v1/rigs/{small_rig}/root-locus", json={"kd_max": 150.0, "points": 40}).json()
    assert cached["analysis"]["cached"] is True
    bad = client.post(f"/api/v1/rigs/{small_rig}/root-locus", json={"kd_min": 200.0, "kd_max": 100.0})
    assert bad.status_code == 422 and bad.json()["field"] == "kd_max"
    assert client.post("/api/v1/rigs/999/root-locus", json={}).status_code == 404


def test_rig_pd_optimum_contract(client: TestClient, small_rig: int) -> None:
    r = client.post(f"/api/v1/rigs/{small_rig}/pd-optimum", json={"points": 15})
    assert r.status_code == 200, r.text
    d = r.json()
    for key in ("kd_opt", "zeta_opt", "b_max_at_opt", "kd_base", "b_max_base", "kd_for_max_b_max", "b_max_max"):
        assert isinstance(d[key], float)
    assert d["kd_base"] == 30.0
    assert set(d["curve"]) == {"kd", "zeta", "b_max"} and len(d["curve"]["kd"]) == 15
    assert d["zeta_opt"] >= max(d["curve"]["zeta"]) - 1e-12
    assert d["b_max_max"] >= max(d["curve"]["b_max"]) * (1 - 1e-9)
    assert d["b_max_unit"] == "N/m"
    # independent: the engine's rig rebuilt from the same document, its closed loop at the
    # returned K_D values; b_max by the generic stability function, zeta by a direct eig
    from app.engine.stability.bmax import b_max
    from app.engine.structure.rig import RigDescription, build_rig

    rig = build_rig(RigDescription.from_dict(small_doc("stability rig")))
    for kd, value in ((d["kd_opt"], d["b_max_at_opt"]), (d["kd_base"], d["b_max_base"])):
        np.testing.assert_allclose(value, b_max(rig.with_kd(kd)).b_max, rtol=1e-7)
    A0, A1 = rig.kd_affine()

    def tool_zeta(kd: float) -> float:
        lam = np.linalg.eigvals(A0 + kd * A1)
        p = lam[np.argmin(np.abs(lam - complex(d["pole_opt"]["real"], d["pole_opt"]["imag"])))]
        return float(-p.real / abs(p))

    # the engine's pole is within 1e-9 |p| of a direct eig (it refuses otherwise), so zeta
    # = -Re p / |p| is within 1e-9 (1 + zeta) / zeta relative
    z0 = tool_zeta(d["kd_opt"])
    np.testing.assert_allclose(d["zeta_opt"], z0, rtol=1e-9 * (1 + z0) / z0)
    # a maximum over the swept range: lower damping 5 % either side where that is inside it
    # (on this small rig the damping still rises at the range's end, so kd_opt sits there)
    lo, hi = min(d["curve"]["kd"]), max(d["curve"]["kd"])
    inside = [f * d["kd_opt"] for f in (0.95, 1.05) if lo <= f * d["kd_opt"] <= hi]
    assert inside
    for kd in inside:
        assert tool_zeta(kd) < d["zeta_opt"], kd
    bad = client.post(f"/api/v1/rigs/{small_rig}/pd-optimum", json={"points": 1})
    assert bad.status_code == 422


def test_milling_from_a_stored_measurement(client: TestClient, row_counts) -> None:
    mid = store(client, eq_5_20_body())
    e = eq_5_20_body()
    sys_ = StateSpace.from_arrays(e["A"], e["B"], e["C"], inputs=e["inputs"], outputs=e["outputs"])
    w = np.linspace(50.0, 3000.0, 6000)
    from app.engine.core.frequency import frequency_response

    g = frequency_response(sys_, w, outputs=["y_t"], inputs=["w"])[0, 0]
    meas = {"name": "measured y_t/w", "units": {"length": "mm", "force": "N"}, "omega_rad_s": w.tolist(),
            "channels": [{"output": "y_t", "input": "w", "real": g.real.tolist(), "imag": g.imag.tolist()}]}
    r = client.post("/api/v1/measurements", json=meas)
    assert r.status_code == 201, r.text
    meas_id = r.json()["id"]
    milling = {"teeth": 2, "K_t_N_per_mm2": 2000.0, "K_r": 0.3, "radial_immersion": 1.0}
    model_based = client.post(f"/api/v1/models/{mid}/stability", json={"milling": milling}).json()["milling"]
    r = client.post(f"/api/v1/models/{mid}/stability", json={"milling": {**milling, "measurement_id": meas_id}})
    assert r.status_code == 200, r.text
    measured = r.json()["milling"]
    assert measured["setup"]["measurement_id"] == meas_id and measured["b_lim_unit"] == "mm"
    assert measured["asymptote"] == pytest.approx(model_based["asymptote"], rel=1e-3)
    before = row_counts()
    r = client.post(f"/api/v1/models/{mid}/stability", json={"milling": {**milling, "measurement_id": 999}})
    assert r.status_code == 404 and r.json()["field"] == "milling.measurement_id"
    r = client.post(f"/api/v1/models/{mid}/stability",
                    json={"milling": {**milling, "measurement_id": meas_id,
                                      "x_channel": {"output": "y_a", "input": "w"}}})
    assert r.status_code == 422 and r.json()["error"] == "UnknownChannel"
    assert row_counts() == before
