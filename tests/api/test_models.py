"""/api/v1/models on SQLite and PostgreSQL: the contract, bad inputs, round trips, numerics."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.api.deps import SessionDep
from app.domains.models import service as model_service
from app.engine.core.errors import InvalidParameterError
from app.engine.core.statespace import StateSpace
from tests.helpers import exact_poles, lightly_damped

SUMMARY_KEYS = {"id", "name", "n_states", "inputs", "outputs", "units", "source", "parent_id", "created_at"}


def oscillator(name: str = "osc", wn: float = 100.0, zeta: float = 0.02, **extra: Any) -> dict[str, Any]:
    """m y'' + c y' + k y = w in first-order form (unit mass): poles -zeta wn +- j wn sqrt(1-zeta^2)."""
    return {
        "name": name, "A": [[0.0, 1.0], [-wn**2, -2 * zeta * wn]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]],
        "inputs": ["w"], "outputs": ["y_t"], "units": {"length": "mm", "force": "N", "time": "s"}, **extra,
    }


def post(client: TestClient, body: dict[str, Any]) -> Any:
    return client.post("/api/v1/models", json=body)


# ---------------------------------------------------------------------------- contract


def test_create_returns_the_contract_summary(client: TestClient) -> None:
    r = post(client, oscillator(description="a test oscillator"))
    assert r.status_code == 201, r.text
    body = r.json()
    assert SUMMARY_KEYS <= set(body)
    assert body["n_states"] == 2 and body["inputs"] == ["w"] and body["outputs"] == ["y_t"]
    assert body["units"] == {"length": "mm", "force": "N", "time": "s"}
    assert body["source"] == "user" and body["parent_id"] is None
    assert r.headers["location"] == f"/api/v1/models/{body['id']}"
    assert body["created_at"].endswith("Z") or "+00:00" in body["created_at"]


def test_get_returns_matrices_and_zero_D_when_omitted(client: TestClient) -> None:
    mid = post(client, oscillator()).json()["id"]
    r = client.get(f"/api/v1/models/{mid}")
    assert r.status_code == 200
    body = r.json()
    assert body["A"] == [[0.0, 1.0], [-10000.0, -4.0]]
    assert body["D"] == [[0.0]]
    assert body["description"] == ""


def test_default_names_and_si_units(client: TestClient) -> None:
    r = post(client, {"name": "bare", "A": [[-1.0]], "B": [[1.0, 2.0]], "C": [[1.0], [3.0]]})
    assert r.status_code == 201, r.text
    assert r.json()["inputs"] == ["u1", "u2"] and r.json()["outputs"] == ["y1", "y2"]
    assert r.json()["units"] == {"length": "m", "force": "N", "time": "s"}


def test_unknown_model_is_404(client: TestClient) -> None:
    for method, path in (("get", "/api/v1/models/999"), ("delete", "/api/v1/models/999"),
                         ("get", "/api/v1/models/999/poles")):
        r = getattr(client, method)(path)
        assert r.status_code == 404, path
        assert r.json() == {"error": "NotFound", "detail": "model 999 does not exist", "field": "id"}
    r = client.post("/api/v1/models/999/frequency-response", json={"omega_rad_s": [1.0]})
    assert r.status_code == 404


def test_duplicate_name_is_409_and_writes_nothing(client: TestClient, row_counts) -> None:
    assert post(client, oscillator("same")).status_code == 201
    before = row_counts()
    r = post(client, oscillator("same"))
    assert r.status_code == 409
    assert r.json()["field"] == "name"
    assert row_counts() == before


def test_list_paginates_and_filters(client: TestClient) -> None:
    for k in range(7):
        assert post(client, oscillator(f"osc-{k}", wn=100.0 + k)).status_code == 201
    assert post(client, oscillator("other")).status_code == 201
    r = client.get("/api/v1/models", params={"limit": 3, "offset": 0})
    assert r.status_code == 200
    page = r.json()
    assert page["total"] == 8 and len(page["items"]) == 3 and page["limit"] == 3
    assert [m["name"] for m in page["items"]] == ["osc-0", "osc-1", "osc-2"]
    assert "A" not in page["items"][0]
    last = client.get("/api/v1/models", params={"limit": 3, "offset": 6}).json()
    assert [m["name"] for m in last["items"]] == ["osc-6", "other"] and last["total"] == 8
    assert client.get("/api/v1/models", params={"name": "osc-3"}).json()["total"] == 1
    found = client.get("/api/v1/models", params={"name_contains": "OSC-"}).json()
    assert found["total"] == 7
    assert client.get("/api/v1/models", params={"source": "seed"}).json()["total"] == 0
    assert client.get("/api/v1/models", params={"source": "user"}).json()["total"] == 8
    # LIKE wildcards in the filter are literal
    assert client.get("/api/v1/models", params={"name_contains": "%"}).json()["total"] == 0


@pytest.mark.parametrize("params,field", [({"limit": 0}, "limit"), ({"offset": -1}, "offset"),
                                          ({"limit": 100000}, "limit"), ({"limit": "ten"}, "limit")])
def test_bad_pagination_is_422(client: TestClient, params: dict[str, Any], field: str) -> None:
    r = client.get("/api/v1/models", params=params)
    assert r.status_code == 422
    assert r.json()["field"] == field


def test_delete_removes_model_and_its_analyses(client: TestClient, row_counts) -> None:
    mid = post(client, oscillator()).json()["id"]
    from app.domains.analyses.service import Subjects, cached_analysis

    with client.app.state.sessionmaker.begin() as session:
        cached_analysis(session, "test", Subjects(model_id=mid), {"x": 1}, lambda: {"value": 1.0})
    assert row_counts()["analysis_results"] == 1
    assert client.delete(f"/api/v1/models/{mid}").status_code == 204
    assert client.get(f"/api/v1/models/{mid}").status_code == 404
    counts = row_counts()
    assert counts["models"] == 0 and counts["analysis_results"] == 0
    # ids are not reused
    assert post(client, oscillator()).json()["id"] == mid + 1


def test_delete_with_derived_model_is_409(client: TestClient, row_counts) -> None:
    parent = post(client, oscillator("parent")).json()["id"]
    with client.app.state.sessionmaker.begin() as session:
        sys = model_service.load_state_space(session, parent)
        child = model_service.store_model(session, sys, "parent", source="reduced", parent_id=parent, make_unique=True)
        assert child.name == "parent (2)"
        child_id = child.id
    got = client.get(f"/api/v1/models/{child_id}").json()
    assert got["source"] == "reduced" and got["parent_id"] == parent
    assert client.get("/api/v1/models", params={"parent_id": parent}).json()["total"] == 1
    before = row_counts()
    r = client.delete(f"/api/v1/models/{parent}")
    assert r.status_code == 409
    assert str(child_id) in r.json()["detail"]
    assert row_counts() == before
    assert client.delete(f"/api/v1/models/{child_id}").status_code == 204
    assert client.delete(f"/api/v1/models/{parent}").status_code == 204


def test_a_failed_request_rolls_back_what_it_wrote(client: TestClient, row_counts) -> None:
    """The session dependency owns the transaction: an error after a write leaves nothing."""

    def write_then_fail(session: SessionDep) -> None:
        sys = StateSpace.from_arrays([[-1.0]], [[1.0]], [[1.0]])
        model_service.store_model(session, sys, "half-written")
        raise InvalidParameterError("failed after writing", field="x")

    client.app.add_api_route("/api/v1/test-write-then-fail", write_then_fail, methods=["POST"])
    before = row_counts()
    r = client.post("/api/v1/test-write-then-fail")
    assert r.status_code == 422 and r.json()["field"] == "x"
    assert row_counts() == before


# ---------------------------------------------------------------------------- bad inputs

BAD_MODELS: list[tuple[str, dict[str, Any], int, str, str | None]] = [
    # (case, changes to a good body, status, error, field prefix)
    ("non-square A", {"A": [[0.0, 1.0, 0.0], [-1.0, -1.0, 0.0]]}, 422, "DimensionMismatch", "A"),
    ("ragged A", {"A": [[0.0, 1.0], [-1.0]]}, 422, "DimensionMismatch", "A"),
    ("B rows", {"B": [[0.0], [1.0], [2.0]]}, 422, "DimensionMismatch", "B"),
    ("C columns", {"C": [[1.0, 0.0, 0.0]]}, 422, "DimensionMismatch", "C"),
    ("D shape", {"D": [[0.0, 0.0]]}, 422, "DimensionMismatch", "D"),
    ("empty A", {"A": []}, 422, "DimensionMismatch", "A"),
    ("1-D B", {"B": [0.0, 1.0]}, 422, "ValidationError", "B"),
    ("text in A", {"A": [[0.0, "one"], [-1.0, -1.0]]}, 422, "ValidationError", "A[0][1]"),
    ("null in C", {"C": [[1.0, None]]}, 422, "ValidationError", "C[0][1]"),
    ("duplicate inputs", {"B": [[0.0, 0.0], [1.0, 1.0]], "inputs": ["w", "w"]}, 422, "InvalidParameter", "inputs"),
    ("duplicate outputs", {"C": [[1.0, 0.0], [0.0, 1.0]], "outputs": ["y", "y"]}, 422, "InvalidParameter", "outputs"),
    ("empty input name", {"inputs": [" "]}, 422, "InvalidParameter", "inputs"),
    ("too many input names", {"inputs": ["u", "w"]}, 422, "DimensionMismatch", "inputs"),
    ("state names count", {"states": ["x1"]}, 422, "DimensionMismatch", "states"),
    ("unknown length unit", {"units": {"length": "inch"}}, 422, "InvalidParameter", "units.length"),
    ("unknown unit kind", {"units": {"mass": "kg"}}, 422, "InvalidParameter", "units.mass"),
    ("blank name", {"name": "   "}, 422, "ValidationError", None),
    ("missing name", {"name": None}, 422, "ValidationError", "name"),
    ("missing A", {"A": None}, 422, "ValidationError", "A"),
    ("unknown field", {"E": [[1.0]]}, 422, "ValidationError", "E"),
    ("long name", {"name": "x" * 201}, 422, "ValidationError", "name"),
]


@pytest.mark.parametrize("case,changes,status,error,field", BAD_MODELS, ids=[c[0] for c in BAD_MODELS])
def test_bad_model_is_refused_and_writes_nothing(
    client: TestClient, row_counts, case: str, changes: dict[str, Any], status: int, error: str, field: str | None
) -> None:
    body = oscillator()
    for key, value in changes.items():
        if value is None:
            body.pop(key, None)
        else:
            body[key] = value
    before = row_counts()
    r = post(client, body)
    assert r.status_code == status, r.text
    got = r.json()
    assert set(got) == {"error", "detail", "field"}
    assert got["error"] == error, got
    if field is not None:
        assert got["field"] is not None and got["field"].startswith(field), got
    assert got["detail"]
    assert row_counts() == before


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_entries_are_422(client: TestClient, row_counts, literal: str) -> None:
    raw = ('{"name": "nf", "A": [[0.0, 1.0], [-1.0, ' + literal + ']], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]]}').encode()
    before = row_counts()
    r = client.post("/api/v1/models", content=raw, headers={"content-type": "application/json"})
    assert r.status_code == 422
    assert r.json()["error"] == "NonFiniteValue" and r.json()["field"] == "A"
    assert row_counts() == before


def test_invalid_json_is_422(client: TestClient) -> None:
    r = client.post("/api/v1/models", content=b'{"name": "x", "A": [[1', headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["field"] == "body"


def test_model_over_the_state_limit_is_413(make_client, row_counts) -> None:
    c = make_client(MAX_STATES=10)
    sys = lightly_damped(6)  # 12 states
    before = row_counts()
    r = c.post("/api/v1/models", json={"name": "big", **sys.to_dict()})
    assert r.status_code == 413
    assert r.json()["error"] == "PayloadTooLarge" and r.json()["field"] == "A"
    assert "10" in r.json()["detail"]
    assert row_counts() == before


# ---------------------------------------------------------------------------- round trip


def test_200_state_model_round_trips_bit_exactly(client: TestClient) -> None:
    rng = np.random.default_rng(7)
    n, m, p = 200, 3, 4
    A = rng.standard_normal((n, n)) * 10.0 ** rng.integers(-300, 300, (n, n))
    A[0, 0], A[0, 1], A[1, 0] = -0.0, 5e-324, np.nextafter(1.0, 2.0)  # signed zero, subnormal, 1 + ulp
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((p, n)) / 3.0
    D = rng.standard_normal((p, m)) * 1e-17
    body = {"name": "big", "A": A.tolist(), "B": B.tolist(), "C": C.tolist(), "D": D.tolist(),
            "inputs": ["u", "w", "v"], "outputs": ["a", "b", "c", "d"]}
    r = post(client, body)
    assert r.status_code == 201, r.text[:500]
    got = client.get(f"/api/v1/models/{r.json()['id']}")
    assert got.status_code == 200
    out = got.json()
    for name, ref in (("A", A), ("B", B), ("C", C), ("D", D)):
        arr = np.array(out[name], dtype=np.float64)
        assert arr.shape == ref.shape
        assert arr.tobytes() == ref.tobytes(), f"{name} is not bit-exact"
    # and straight from the database, without JSON in between
    with client.app.state.sessionmaker() as session:
        sys = model_service.load_state_space(session, r.json()["id"])
    assert sys.A.tobytes() == A.tobytes() and sys.D.tobytes() == D.tobytes()
    assert np.signbit(sys.A[0, 0])
    # its speed is a benchmark (python -m benchmarks service), not a test: shared machines are noisy


# ---------------------------------------------------------------------------- poles


def test_poles_of_an_oscillator_match_the_analytic_values(client: TestClient) -> None:
    wn, zeta = 250.0, 0.03
    mid = post(client, oscillator(wn=wn, zeta=zeta)).json()["id"]
    r = client.get(f"/api/v1/models/{mid}/poles")
    assert r.status_code == 200
    body = r.json()
    assert body["n_states"] == 2 and body["stable"] is True
    wd = wn * np.sqrt(1 - zeta**2)
    for pole, sign in zip(body["poles"], (-1, 1), strict=True):
        np.testing.assert_allclose(pole["real"], -zeta * wn, rtol=1e-12)
        np.testing.assert_allclose(pole["imag"], sign * wd, rtol=1e-12)
        np.testing.assert_allclose(pole["omega_n_rad_s"], wn, rtol=1e-12)
        np.testing.assert_allclose(pole["zeta"], zeta, rtol=1e-10)


def test_poles_are_sorted_by_natural_frequency_and_complete(client: TestClient) -> None:
    sys = lightly_damped(10, seed=3)
    mid = post(client, {"name": "m20", **sys.to_dict()}).json()["id"]
    poles = client.get(f"/api/v1/models/{mid}/poles").json()["poles"]
    assert len(poles) == 20
    wn = [p["omega_n_rad_s"] for p in poles]
    assert wn == sorted(wn)
    got = np.sort_complex(np.array([p["real"] + 1j * p["imag"] for p in poles]))
    ref = np.sort_complex(exact_poles(10, seed=3))
    np.testing.assert_allclose(got, ref, rtol=1e-10)


def test_unstable_model_reports_it(client: TestClient) -> None:
    mid = post(client, {"name": "unstable", "A": [[1.0, 0.0], [0.0, -2.0]], "B": [[1.0], [1.0]],
                        "C": [[1.0, 1.0]]}).json()["id"]
    body = client.get(f"/api/v1/models/{mid}/poles").json()
    assert body["stable"] is False
    assert [p["real"] for p in body["poles"]] == [1.0, -2.0]


# ---------------------------------------------------------------------------- frequency response


def test_frequency_response_matches_the_analytic_oscillator(client: TestClient) -> None:
    wn, zeta = 100.0, 0.02
    mid = post(client, oscillator(wn=wn, zeta=zeta)).json()["id"]
    omega = [1.0, 50.0, 99.0, 100.0, 101.0, 1000.0]
    r = client.post(f"/api/v1/models/{mid}/frequency-response", json={"omega_rad_s": omega})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["omega_rad_s"] == omega
    (ch,) = body["channels"]
    assert ch["output"] == "y_t" and ch["input"] == "w"
    w = np.array(omega)
    ref = 1.0 / (wn**2 - w**2 + 2j * zeta * wn * w)
    g = np.array(ch["real"]) + 1j * np.array(ch["imag"])
    np.testing.assert_allclose(g, ref, rtol=1e-12)
    np.testing.assert_allclose(ch["magnitude"], np.abs(ref), rtol=1e-12)
    np.testing.assert_allclose(ch["phase_deg"], np.degrees(np.angle(ref)), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(ch["phase_deg"][3], -90.0, atol=1e-9)  # at resonance


def test_frequency_response_grid_and_channel_selection(client: TestClient) -> None:
    sys = lightly_damped(3)
    mid = post(client, {"name": "m6", **sys.to_dict()}).json()["id"]
    r = client.post(f"/api/v1/models/{mid}/frequency-response",
                    json={"omega_min": 10.0, "omega_max": 1e4, "points": 4, "outputs": ["y_t"], "inputs": ["w"]})
    assert r.status_code == 200, r.text
    body = r.json()
    np.testing.assert_allclose(body["omega_rad_s"], [10.0, 100.0, 1000.0, 10000.0], rtol=1e-14)
    assert [(c["output"], c["input"]) for c in body["channels"]] == [("y_t", "w")]
    r = client.post(f"/api/v1/models/{mid}/frequency-response",
                    json={"omega_min": 0.0, "omega_max": 30.0, "points": 4, "spacing": "linear"})
    assert r.json()["omega_rad_s"] == [0.0, 10.0, 20.0, 30.0]
    assert len(r.json()["channels"]) == 4


def test_200_state_frequency_response_is_accurate(client: TestClient) -> None:
    sys = lightly_damped(100, seed=11)
    mid = post(client, {"name": "m200", **sys.to_dict()}).json()["id"]
    r = client.post(f"/api/v1/models/{mid}/frequency-response",
                    json={"omega_min": 10.0, "omega_max": 1e4, "points": 10_000})
    assert r.status_code == 200
    body = r.json()
    w = np.array(body["omega_rad_s"])
    assert w.size == 10_000
    G = {(c["output"], c["input"]): np.array(c["real"]) + 1j * np.array(c["imag"]) for c in body["channels"]}
    for k in np.linspace(0, w.size - 1, 25).astype(int):
        ref = np.linalg.solve(1j * w[k] * np.eye(200) - sys.A, sys.B) @ sys.C.T.T
        ref = sys.C @ np.linalg.solve(1j * w[k] * np.eye(200) - sys.A, sys.B)
        for a, o in enumerate(sys.outputs):
            for b, i in enumerate(sys.inputs):
                assert abs(G[(o, i)][k] - ref[a, b]) <= 1e-9 * abs(ref[a, b]) + 1e-300


BAD_FRF: list[tuple[str, dict[str, Any], int, str]] = [
    ("both ways", {"omega_rad_s": [1.0], "points": 3}, 422, "points"),
    ("grid incomplete", {"omega_min": 1.0, "omega_max": 10.0}, 422, "points"),
    ("nothing", {}, 422, "omega_min"),
    ("negative omega", {"omega_rad_s": [1.0, -2.0]}, 422, "omega_rad_s"),
    ("empty list", {"omega_rad_s": []}, 422, "omega_rad_s"),
    ("log from zero", {"omega_min": 0.0, "omega_max": 10.0, "points": 5}, 422, "omega_min"),
    ("max below min", {"omega_min": 10.0, "omega_max": 1.0, "points": 5}, 422, "omega_max"),
    ("zero points", {"omega_min": 1.0, "omega_max": 10.0, "points": 0}, 422, "points"),
    ("bad spacing", {"omega_min": 1.0, "omega_max": 10.0, "points": 5, "spacing": "cubic"}, 422, "spacing"),
    ("text omega", {"omega_rad_s": [1.0, "two"]}, 422, "omega_rad_s[1]"),
    ("unknown output", {"omega_rad_s": [1.0], "outputs": ["nope"]}, 422, "output"),
    ("unknown input", {"omega_rad_s": [1.0], "inputs": ["nope"]}, 422, "input"),
    ("too many points", {"omega_min": 1.0, "omega_max": 10.0, "points": 1001}, 413, "points"),
    ("too many listed", {"omega_rad_s": [1.0] * 1001}, 413, "omega_rad_s"),
]


@pytest.mark.parametrize("case,body,status,field", BAD_FRF, ids=[c[0] for c in BAD_FRF])
def test_bad_frequency_response_request(make_client, row_counts, case: str, body: dict[str, Any],
                                        status: int, field: str) -> None:
    c = make_client(MAX_FREQUENCY_POINTS=1000)
    mid = post(c, oscillator()).json()["id"]
    before = row_counts()
    r = c.post(f"/api/v1/models/{mid}/frequency-response", json=body)
    assert r.status_code == status, r.text
    assert r.json()["field"] is not None and r.json()["field"].startswith(field), r.json()
    assert row_counts() == before


def test_a_name_race_the_service_cannot_see_is_409(client: TestClient, row_counts, monkeypatch) -> None:
    """Two requests with one name at once: the unique constraint answers 409, not 500."""
    from app.domains.models import repository

    assert post(client, oscillator("raced")).status_code == 201
    monkeypatch.setattr(repository.MODELS, "get_by_name", lambda session, name: None)  # the check misses it
    before = row_counts()
    r = post(client, oscillator("raced"))
    assert r.status_code == 409 and r.json()["error"] == "Conflict"
    assert row_counts() == before


def test_provenance_lists_parents_and_children(client: TestClient) -> None:
    from app.domains.provenance import add_link

    parent = post(client, oscillator("p")).json()["id"]
    meas = client.post("/api/v1/measurements", json={"name": "m", "omega_rad_s": [1.0, 2.0], "channels": [
        {"output": "y_t", "input": "w", "real": [0.1, 0.2], "imag": [0.0, 0.0]}]}).json()["id"]
    with client.app.state.sessionmaker.begin() as session:
        sys = model_service.load_state_space(session, parent)
        child = model_service.store_model(session, sys, "c", source="augmented", parent_id=parent).id
        add_link(session, "model", child, "measurement", meas, "augmented_from")
    prov = client.get(f"/api/v1/models/{child}/provenance").json()
    assert prov["parents"] == [{"kind": "model", "id": parent, "relation": "derived_from"},
                               {"kind": "measurement", "id": meas, "relation": "augmented_from"}]
    assert prov["children"] == []
    assert client.get(f"/api/v1/models/{parent}/provenance").json()["children"] == [
        {"kind": "model", "id": child, "relation": "derived_from"}]
    # the measurement cannot go while the augmented model refers to it
    assert client.delete(f"/api/v1/measurements/{meas}").status_code == 409
    assert client.delete(f"/api/v1/models/{child}").status_code == 204
    assert client.delete(f"/api/v1/measurements/{meas}").status_code == 204
    assert client.get("/api/v1/models/999/provenance").status_code == 404


@pytest.mark.parametrize("changes,field", [
    ({"name": "a\u0000b"}, "name"), ({"inputs": ["w\u0000"]}, "inputs[0]"),
    ({"description": "x\u0000"}, "description"), ({"meta": {"k": ["v\u0000"]}}, "meta"),
])
def test_nul_characters_are_refused_on_both_backends(client: TestClient, row_counts, changes, field) -> None:
    """PostgreSQL cannot store U+0000; refuse it everywhere so both backends answer alike."""
    before = row_counts()
    r = post(client, {**oscillator(), **changes})
    assert r.status_code == 422, r.text
    assert r.json()["field"].startswith(field)
    assert row_counts() == before


@pytest.mark.parametrize("path", ["/api/v1/models/99999999999", "/api/v1/models?offset=99999999999",
                                  "/api/v1/models?parent_id=99999999999", "/api/v1/analyses?model_id=99999999999"])
def test_out_of_range_ids_are_4xx_not_500(client: TestClient, path: str) -> None:
    r = client.get(path)
    assert r.status_code == 422, r.text
    assert set(r.json()) == {"error", "detail", "field"}


def test_overflow_from_request_numbers_is_422(client: TestClient, row_counts) -> None:
    """An integer beyond 64 bits reaching a driver or numpy is the request's fault: 422, not 500."""

    def overflow(session: SessionDep) -> None:
        model_service.store_model(session, StateSpace.from_arrays([[-1.0]], [[1.0]], [[1.0]]), "half")
        float(10**400)

    client.app.add_api_route("/api/v1/test-overflow", overflow, methods=["POST"])
    before = row_counts()
    r = client.post("/api/v1/test-overflow")
    assert r.status_code == 422 and r.json()["error"] == "NumberTooLarge"
    assert row_counts() == before
