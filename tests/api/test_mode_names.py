"""Mode names in the answers (issue 17): poles, synthesis metrics, reduced models; both databases."""

from __future__ import annotations

import numpy as np
from fastapi.testclient import TestClient

from app.engine.core.statespace import StateSpace
from tests.engine.synthesis.synthesis_cases import published_model


def _post_model(client: TestClient, sys: StateSpace, name: str) -> int:
    r = client.post("/api/v1/models", json={"name": name, **sys.to_dict()})
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def _upper_near(A: np.ndarray, w: float) -> complex:
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 0]
    return complex(lam[np.argmin(np.abs(np.abs(lam) - w))])


def test_poles_name_the_modes_with_rule_and_confidence(client: TestClient) -> None:
    sys = published_model("eq_5_20_identified")
    mid = _post_model(client, sys, "eq-5.20 names")
    body = client.get(f"/api/v1/models/{mid}/poles").json()
    by_name = {m["name"]: m for m in body["modes"]}
    assert set(by_name) == {"tool", "pitching"}
    tool = by_name["tool"]
    p = _upper_near(sys.A, 542.0)
    assert (tool["pole_real"], tool["pole_imag"]) == (p.real, p.imag)
    assert tool["rule"] == "participation" and tool["identity"] == "named" and tool["confidence"] > 4.0
    assert by_name["pitching"]["omega_n_rad_s"] == abs(_upper_near(sys.A, 201.0))
    # both members of each pair carry the name
    names = sorted(q["mode"] for q in body["poles"])
    assert names == ["pitching", "pitching", "tool", "tool"]
    assert "participation" in body["mode_rules"]


def test_bmax_metrics_report_the_continuation_of_the_tool_mode(client: TestClient) -> None:
    sys = published_model("eq_5_20_identified")
    mid = _post_model(client, sys, "eq-5.20 bmax names")
    r = client.post(f"/api/v1/models/{mid}/synthesize", json={"method": "bmax"})
    assert r.status_code == 201, r.text
    m = r.json()["metrics"]
    # the closed-loop pole pair near 542 rad/s from the returned gain (the tool mode is barely
    # moved; the 178 rad/s pair is the pitching mode, moved down and damped)
    K = np.array(r.json()["controller"]["K"])
    cl = np.linalg.eigvals(sys.A + sys.B[:, [0]] @ K)
    tool = _upper_near(sys.A + sys.B[:, [0]] @ K, 542.0)
    assert abs(abs(tool) - 542.4) < 0.1 and min(abs(cl - tool)) < 1e-9 * abs(tool)
    np.testing.assert_allclose(m["tool_mode_frequency_rad_s"], abs(tool), rtol=1e-9)
    np.testing.assert_allclose(m["tool_mode_zeta"], -tool.real / abs(tool), rtol=1e-9)
    assert abs(m["pitching_mode_frequency_rad_s"] - 178.4) < 0.1
    assert m["tool_mode"]["name"] == "tool" and m["tool_mode"]["rule"] == "continuation"
    assert m["limiting_mode"]["name"] == "tool"


def test_a_reduced_model_keeps_its_parents_names(client: TestClient) -> None:
    sys = published_model("eq_5_20_identified")
    mid = _post_model(client, sys, "eq-5.20 to reduce")
    r = client.post(f"/api/v1/models/{mid}/reduce", json={"radius_rad_s": 1000.0})
    assert r.status_code == 201, r.text
    child = r.json()["model"]["id"]
    parent = {m["name"]: m for m in client.get(f"/api/v1/models/{mid}/poles").json()["modes"]}
    kept = {m["name"]: m for m in client.get(f"/api/v1/models/{child}/poles").json()["modes"]}
    assert set(kept) == {"tool", "pitching"}
    for name in kept:
        assert kept[name]["rule"] == "frequency_and_shape"
        np.testing.assert_allclose(kept[name]["omega_n_rad_s"], parent[name]["omega_n_rad_s"], rtol=1e-9)
