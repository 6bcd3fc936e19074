"""POST /api/v1/models/{id}/synthesize and /api/v1/synthesize, on SQLite and PostgreSQL."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from fastapi.testclient import TestClient

from app.engine.core.statespace import StateSpace
from tests.engine.synthesis.synthesis_cases import published_model


def _post_model(client: TestClient, sys: StateSpace, name: str = "eq-5.20") -> int:
    r = client.post("/api/v1/models", json={"name": name, **sys.to_dict()})
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


SGC_H2 = {
    "A": [[0, 10, 2], [-1, 1, 0], [0, 2, -5]], "B1": [[1], [0], [1]], "B2": [[0], [1], [0]],
    "C1": [[0, 1, 0], [0, 0, 1], [0, 0, 0]], "D12": [[0], [0], [1]], "C2": [[0, 1, 0]], "D21": [[2]],
}


def test_model_synthesis_stores_a_verified_controller(client: TestClient) -> None:
    mid = _post_model(client, published_model("eq_5_20_identified"))
    r = client.post(f"/api/v1/models/{mid}/synthesize", json={"method": "bmax"})
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["verified"] is True and body["solver_status"] == "optimal"
    assert body["structure"] == "state_feedback" and len(body["controller"]["K"][0]) == 4
    assert body["controller"]["inputs"] == ["y_a", "y_t", "dy_a", "dy_t"]
    # the default control-effort bound of bmax (1 N per N) holds
    assert body["metrics"]["peak_control_per_cutting_force"] <= 1.0 + 1e-6
    designs = [row["design"] for row in body["comparison"]]
    assert designs == ["base PD", "optimal-damping PD", "bmax"]
    base, pd, own = body["comparison"]
    assert own["b_max"] > base["b_max"]
    assert all(p[0] < 0 for p in body["closed_loop_poles"])
    # the closed loop recomputed from the returned gain has the returned poles
    sys = published_model("eq_5_20_identified")
    K = np.array(body["controller"]["K"])
    poles = np.sort_complex(np.linalg.eigvals(sys.A + sys.B[:, [0]] @ K))
    want = np.sort_complex(np.array([complex(a, b) for a, b in body["closed_loop_poles"]]))
    np.testing.assert_allclose(poles, want, rtol=1e-9)
    stored = client.get(f"/api/v1/controllers/{body['controller_id']}").json()
    assert stored["model_id"] == mid and stored["kind"] == "static"
    np.testing.assert_array_equal(np.array(stored["controller"]["K"]), K)
    # the model cannot be deleted while its controller exists
    assert client.delete(f"/api/v1/models/{mid}").status_code == 409
    assert client.delete(f"/api/v1/controllers/{body['controller_id']}").status_code == 204
    assert client.delete(f"/api/v1/models/{mid}").status_code == 204


def test_generalised_plant_output_feedback(client: TestClient) -> None:
    r = client.post("/api/v1/synthesize", json={"plant": SGC_H2, "method": "h2"})
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["structure"] == "output_feedback" and body["model_id"] is None
    assert abs(body["achieved"] - 7.748) / 7.748 < 1e-2
    c = body["controller"]
    assert np.array(c["A"]).shape == (3, 3) and np.array(c["D"]).shape == (1, 1)
    assert body["comparison"] == []


def test_refusals_are_422_and_write_nothing(client: TestClient, row_counts: Callable[[], dict[str, int]]) -> None:
    mid = _post_model(client, published_model("eq_5_20_identified"))
    before = row_counts()
    cases = [
        (f"/api/v1/models/{mid}/synthesize", {"method": "hinf", "roles": {"actuator": "u"}}, "UnknownRole", "roles.actuator"),
        (f"/api/v1/models/{mid}/synthesize", {"method": "hinf", "roles": {"control": "f"}}, "UnknownChannel", "roles.control"),
        (f"/api/v1/models/{mid}/synthesize", {"method": "mu"}, "ValidationError", "method"),
        (f"/api/v1/models/{mid}/synthesize", {"method": "hinf", "constraints": {"min_damping": 0.9, "max_control_hinf": 1e-3}},
         "Infeasible", None),
        (f"/api/v1/models/{mid}/synthesize", {"method": "hinf", "constraints": {"min_damping": -1}}, "InvalidParameter",
         "constraints.min_damping"),
        ("/api/v1/synthesize", {"method": "hinf", "plant": {**SGC_H2, "B2": [[0], [1]]}}, "DimensionMismatch", "plant.B2"),
        ("/api/v1/synthesize", {"method": "hinf", "plant": {**SGC_H2, "A": [[1, 0, 0], [0, -1, 0], [0, 0, -2]],
                                                             "B2": [[0], [1], [0]]}}, "NotStabilisable", "plant.B2"),
        ("/api/v1/synthesize", {"method": "h2", "plant": {**SGC_H2, "A": [[1, 0, 0], [0, -1, 0], [0, 0, -2]],
                                                           "B2": [[1], [1], [0]], "C2": [[0, 1, 0]]}},
         "NotDetectable", "plant.C2"),
        ("/api/v1/synthesize", {"method": "bmax", "plant": SGC_H2}, "InvalidParameter", "plant.cutting"),
    ]
    for url, body, code, field in cases:
        r = client.post(url, json=body)
        assert r.status_code == 422, (body, r.text)
        got = r.json()
        assert got["error"] == code, (body, got)
        if field is not None:
            assert got["field"] == field, (body, got)
        else:
            assert got["field"].startswith("constraints"), got
    assert client.post("/api/v1/models/999/synthesize", json={"method": "hinf"}).status_code == 404
    assert row_counts() == before
