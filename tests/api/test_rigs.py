"""/api/v1/rigs, /rig-presets and /models/{id}/reduce on SQLite and PostgreSQL."""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.engine.core.frequency import direct_response
from app.engine.core.statespace import StateSpace
from app.engine.structure.rig import load_preset
from tests.helpers import small_rig_doc

MEASURED = ["y_a", "y_t", "dy_a", "dy_t"]


def small_doc(name: str = "small") -> dict[str, Any]:
    """A 10-element rig (fast to build and calibrate)."""
    return small_rig_doc(name=name, damping={"type": "modal", "other_zeta": 0.01})


def create(client: TestClient, body: dict[str, Any]) -> dict[str, Any]:
    r = client.post("/api/v1/rigs", json=body)
    assert r.status_code == 201, r.text
    return r.json()


def test_store_and_read_a_rig_with_versions(client: TestClient) -> None:
    body = create(client, small_doc())
    assert body["version"] == 1 and body["n_versions"] == 1
    assert body["document"]["segments"][0]["length_m"] == 0.03
    assert [v["version"] for v in body["versions"]] == [1]
    r = client.get(f"/api/v1/rigs/{body['id']}")
    assert r.status_code == 200 and r.json()["document"] == body["document"]
    listing = client.get("/api/v1/rigs").json()
    assert listing["total"] == 1 and listing["items"][0]["id"] == body["id"]


def test_seed_preset_builds_186_states_with_the_published_frequencies(client: TestClient) -> None:
    presets = client.get("/api/v1/rig-presets").json()["items"]
    assert "seed-rig" in [p["name"] for p in presets]
    rig = create(client, {"preset": "seed-rig"})
    r = client.post(f"/api/v1/rigs/{rig['id']}/build")
    assert r.status_code == 200, r.text
    b = r.json()
    assert {"model_id", "n_states", "natural_frequencies_rad_s", "damping_ratios", "modes"} <= set(b)
    assert b["n_states"] == 186 and b["n_structural_states"] == 184 and b["n_controller_states"] == 2
    np.testing.assert_allclose(b["natural_frequencies_rad_s"][:3], [204, 546, 1503], rtol=0.03)
    assert [m["kind"] for m in b["modes"][:2]] == ["pitching", "tool_bending"]
    assert set(b["modes"][0]) >= {"index", "omega_n_rad_s", "zeta", "kind"}
    model = client.get(f"/api/v1/models/{b['model_id']}").json()
    assert model["source"] == "fe" and model["rig_id"] == rig["id"] and model["n_states"] == 186
    # the stored model's poles are the reported frequencies
    sys = StateSpace.from_dict(model)
    lam = np.linalg.eigvals(sys.A)
    osc = np.sort(np.abs(lam[lam.imag > 1]))
    np.testing.assert_allclose(osc[:3], b["natural_frequencies_rad_s"][:3], rtol=1e-9)
    again = client.post(f"/api/v1/rigs/{rig['id']}/build").json()
    assert again["model_id"] == b["model_id"] and again["reused"] is True


def test_modes_with_shapes(client: TestClient) -> None:
    rig = create(client, small_doc())
    r = client.get(f"/api/v1/rigs/{rig['id']}/modes", params={"count": 2})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["count"] == 2 and len(body["modes"]) == 2
    m = body["modes"][0]
    assert len(m["positions_m"]) == 11 and m["deflection"][0] == 0.0
    assert max(abs(x) for x in m["deflection"]) == pytest.approx(1.0)
    assert client.get(f"/api/v1/rigs/{rig['id']}/modes", params={"count": 0}).status_code == 422


def test_calibration_stores_a_new_version_and_keeps_the_old(client: TestClient) -> None:
    rig = create(client, small_doc())
    from app.engine.structure.rig import RigDescription, build_rig, with_parameters

    true = with_parameters(RigDescription.from_dict(small_doc()), {"materials.al.E_Pa": 7.3e10})
    target = build_rig(true).natural_frequencies_rad_s[:2]
    r = client.post(f"/api/v1/rigs/{rig['id']}/calibrate", json={
        "targets": {"natural_frequencies_rad_s": target},
        "parameters": [{"path": "materials.al.E_Pa", "lower": 6.5e10, "upper": 7.7e10}],
    })
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["previous_rig_id"] == rig["id"]
    assert out["rig"]["version"] == 2 and out["rig"]["lineage"] == rig["lineage"]
    assert out["rig"]["document"]["materials"]["al"]["E_Pa"] == pytest.approx(7.3e10, rel=1e-5)
    assert [v["version"] for v in out["rig"]["versions"]] == [1, 2]
    # least_squares stops at its default xtol (1e-8 relative in E) with a forward-difference
    # Jacobian (diff_step 1e-6); omega_n moves as sqrt(E), so the residual is bounded by about
    # 1e-8 * 0.5 * cond plus the difference error: 1e-6 is that bound, not a machine's output.
    assert len(out["residuals"]) == 2 and abs(out["residuals"][0]["relative"]) < 1e-6
    assert "mode 1 natural_frequency" in out["parameters"][0]["sensitivities"]
    old = client.get(f"/api/v1/rigs/{rig['id']}").json()
    assert old["document"]["materials"]["al"]["E_Pa"] == 7.0e10 and old["n_versions"] == 2
    assert client.get("/api/v1/rigs").json()["items"][0]["version"] == 2
    assert client.get("/api/v1/rigs", params={"all_versions": True}).json()["total"] == 2


BAD_RIGS: list[tuple[Callable[[dict[str, Any]], Any], str]] = [
    (lambda d: d["segments"][1].update(length_m=0.0), "segments[1].length_m"),
    (lambda d: d["segments"][2].update(elements=-3), "segments[2].elements"),
    (lambda d: d["segments"][0].update(material="unobtainium"), "segments[0].material"),
    (lambda d: d["materials"]["al"].update(E_Pa=-1.0), "materials.al.E_Pa"),
    (lambda d: d["actuators"][0].update(position={"distance_m": 9.0}), "actuators[0].position.distance_m"),
    (lambda d: d["sensors"][0].update(position={"node": 40}), "sensors[0].position.node"),
]


@pytest.mark.parametrize("mutate, field", BAD_RIGS)
def test_bad_rigs_are_refused_with_the_field_and_nothing_stored(
    client: TestClient, row_counts: Callable[[], dict[str, int]], mutate: Any, field: str
) -> None:
    before = row_counts()
    doc = small_doc()
    mutate(doc)
    r = client.post("/api/v1/rigs", json=doc)
    assert r.status_code == 422, r.text
    assert r.json()["field"] == field and r.json()["error"] == "InvalidRigDescription"
    assert row_counts() == before


def test_other_refusals(client: TestClient, row_counts: Callable[[], dict[str, int]]) -> None:
    assert client.post("/api/v1/rigs", json={"preset": "nope"}).json()["field"] == "preset"
    r = client.post("/api/v1/rigs", json={**small_doc(), "colour": "red"})
    assert r.status_code == 422 and r.json()["field"] == "colour"
    big = small_doc()
    big["segments"][1]["elements"] = 10_000
    assert client.post("/api/v1/rigs", json=big).status_code == 413
    assert client.post("/api/v1/rigs/999/build").status_code == 404
    assert client.get("/api/v1/rigs/999/modes").status_code == 404
    rig = create(client, small_doc())
    before = row_counts()
    for body, field in [
        ({"targets": {"natural_frequencies_rad_s": [100.0]},
          "parameters": [{"path": "materials.al.E_Pa", "lower": 6e10, "upper": 8e10},
                         {"path": "materials.steel.E_Pa", "lower": 2e11, "upper": 2.2e11}]}, "parameters"),
        ({"targets": {"natural_frequencies_rad_s": [100.0]},
          "parameters": [{"path": "materials.gold.E_Pa", "lower": 1.0, "upper": 2.0}]}, "parameters[0].path"),
        ({"targets": {}, "parameters": [{"path": "materials.al.E_Pa", "lower": 6e10, "upper": 8e10}]}, "targets"),
    ]:
        r = client.post(f"/api/v1/rigs/{rig['id']}/calibrate", json=body)
        assert r.status_code == 422, r.text
        assert r.json()["field"] == field
    assert row_counts() == before


def test_reduce_endpoint_matches_the_engine_and_records_the_parent(client: TestClient) -> None:
    rig = create(client, {"preset": "seed-rig"})
    full_id = client.post(f"/api/v1/rigs/{rig['id']}/build").json()["model_id"]
    r = client.post(f"/api/v1/models/{full_id}/reduce",
                    json={"radius_rad_s": 700, "method": "modal_dc", "states_as_outputs": MEASURED})
    assert r.status_code == 201, r.text
    out = r.json()
    red = out["model"]
    assert red["source"] == "reduced" and red["parent_id"] == full_id and red["n_states"] == 4
    np.testing.assert_array_equal(red["C"], np.eye(4))
    np.testing.assert_allclose(np.array(red["A"])[:2], [[0, 0, 1, 0], [0, 0, 0, 1]],
                               atol=1e-9 * np.max(np.abs(red["A"])))
    ch = {(c["output"], c["input"]): c for c in out["error_report"]["channels"]}
    assert ch[("y_t", "w")]["max_relative"] < 0.05
    # the stored matrices reproduce the full model's g_yt,w at the tool resonance within the report's bound
    full = StateSpace.from_dict(client.get(f"/api/v1/models/{full_id}").json()).select(["y_t"], ["w"])
    small = StateSpace.from_dict(red).select(["y_t"], ["w"])
    g, gr = direct_response(full, 546j)[0, 0], direct_response(small, 546j)[0, 0]
    assert abs(gr / g - 1) <= ch[("y_t", "w")]["max_relative"] + 1e-9
    # bad requests
    for body, code, field in [
        ({"radius_rad_s": -1}, 422, "radius_rad_s"),
        ({"method": "pod"}, 422, "method"),
        ({"states_as_outputs": ["y_a"]}, 422, "states_as_outputs"),
        ({"radius_rad_s": 10}, 422, "radius_rad_s"),
    ]:
        r = client.post(f"/api/v1/models/{full_id}/reduce", json=body)
        assert r.status_code == code, r.text
        assert r.json()["field"] == field
    assert client.post("/api/v1/models/999/reduce", json={}).status_code == 404


def test_preset_document_round_trips_through_the_api(client: TestClient) -> None:
    doc = copy.deepcopy(load_preset("seed-rig").to_dict())
    doc["name"] = "my copy"
    rig = create(client, doc)
    assert rig["name"] == "my copy"
    assert rig["document"]["segments"] == doc["segments"]
