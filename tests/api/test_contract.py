"""The typed contract: every answer matches its declared schema, and the document is client-friendly.

``test_every_answer_matches_its_declared_schema`` runs every analysis endpoint once (the
seed models, a small rig, a measurement generated here) and checks each answer three ways:
the response model round-trips it exactly (no key lost, none added, none renamed), it
validates against the committed OpenAPI document's schema (what a generated client sees),
and a cached analysis equals its stored result. A schema that cannot describe a good
answer fails here instead of turning it into a 500 in production.
"""

from __future__ import annotations

import collections
import json
import re
from typing import Any

import jsonschema_rs
import numpy as np
import pytest
from fastapi.routing import APIRoute
from fastapi.testclient import TestClient
from pydantic import BaseModel

from app.api.openapi import OPENAPI_PATH
from app.api.routers import ROUTERS
from app.domains.models.seed import seed_reference_models
from app.domains.validation import MAX_ID
from app.engine.core.frequency import frequency_response
from app.engine.structure.rig import RigDescription, build_rig, with_parameters
from tests.engine.diagnose.diagnose_cases import channel_matrix, eq520, noisy
from tests.helpers import small_rig_doc, two_mode_truth

API = "/api/v1"
DOCUMENT: dict[str, Any] = json.loads(OPENAPI_PATH.read_text(encoding="utf-8"))

#: The generalised plant of Scherer, Gahinet and Chilali (1997), Example 7 (H2 form).
SGC_H2 = {
    "A": [[0, 10, 2], [-1, 1, 0], [0, 2, -5]], "B1": [[1], [0], [1]], "B2": [[0], [1], [0]],
    "C1": [[0, 1, 0], [0, 0, 1], [0, 0, 0]], "D12": [[0], [0], [1]], "C2": [[0, 1, 0]], "D21": [[2]],
}


def _route(method: str, path: str) -> tuple[str, APIRoute]:
    """The ``/api/v1`` route answering ``method path`` and its full path template."""
    for router in ROUTERS:
        for route in router.routes:
            if isinstance(route, APIRoute) and method in route.methods and route.path_regex.match(path[len(API):]):
                return API + route.path, route
    raise AssertionError(f"no route for {method} {path}")


def _document_schema(template: str, method: str, status: int) -> dict[str, Any]:
    op = DOCUMENT["paths"][template][method.lower()]
    schema = op["responses"][str(status)]["content"]["application/json"]["schema"]
    return {**schema, "components": DOCUMENT["components"]}


class Recorder:
    """Calls the API and checks every answer against its declared model and the committed document."""

    def __init__(self, client: TestClient) -> None:
        self.client = client
        self.checked: collections.Counter[str] = collections.Counter()

    def __call__(self, method: str, path: str, **kwargs: Any) -> Any:
        r = self.client.request(method, API + path, **kwargs)
        assert r.status_code < 300, (method, path, r.status_code, r.text)
        if r.status_code == 204:
            return None
        body = r.json()
        template, route = _route(method, API + path)
        model = route.response_model
        assert isinstance(model, type) and issubclass(model, BaseModel), f"{template} declares no response model"
        # the declared model holds the answer exactly: nothing dropped, added or renamed
        assert model.model_validate(body).model_dump(mode="json") == body, template
        # and so does the committed document (what a generated client reads)
        errors = [e.message for e in jsonschema_rs.validator_for(
            _document_schema(template, method, r.status_code)).iter_errors(body)]
        assert not errors, (template, errors[:3])
        self.checked[f"{method} {template}"] += 1
        return body


def _measurement(name: str = "two-mode FRF") -> dict[str, Any]:
    """The two-mode truth measured at 120 points with 0.3 % relative noise (seeded)."""
    w = np.linspace(60.0, 1200.0, 120)
    g = frequency_response(two_mode_truth(), w)
    rng = np.random.default_rng(0)
    channels = []
    for o, out in enumerate(("y_a", "y_t")):
        for i, inp in enumerate(("u", "w")):
            y = g[o, i] * (1 + 0.003 * (rng.standard_normal(w.size) + 1j * rng.standard_normal(w.size)) / np.sqrt(2))
            channels.append({"output": out, "input": inp, "real": y.real.tolist(), "imag": y.imag.tolist()})
    return {"name": name, "omega_rad_s": w.tolist(), "channels": channels}


def _sensor_gain_measurement() -> dict[str, Any]:
    """eq. (5.20) measured with y_t reading 8 % high, with a std column (a diagnosis with one effect)."""
    w = np.geomspace(20.0, 3000.0, 300)
    G = channel_matrix(eq520(), w)
    G[[2, 3]] *= 1.08
    Gm, sigma = noisy(G, np.random.default_rng(1))
    chans = (("y_a", "u"), ("y_a", "w"), ("y_t", "u"), ("y_t", "w"))
    return {"name": "eq520 sensor gain", "omega_rad_s": w.tolist(), "channels": [
        {"output": o, "input": i, "real": Gm[k].real.tolist(), "imag": Gm[k].imag.tolist(), "std": sigma[k].tolist()}
        for k, (o, i) in enumerate(chans)]}


def test_every_answer_matches_its_declared_schema(client: TestClient) -> None:
    with client.app.state.sessionmaker.begin() as session:
        seed_reference_models(session)
    call = Recorder(client)
    models = call("GET", "/models")
    assert models["total"] == 3
    fe, _, ident = (m["id"] for m in models["items"])
    call("GET", f"/models/{ident}")
    call("GET", f"/models/{ident}/poles")
    call("GET", f"/models/{ident}/provenance")
    call("POST", f"/models/{ident}/frequency-response", json={"omega_min": 10, "omega_max": 1000, "points": 5})

    # stability: b_max, turning and milling lobes (from the model and from a measurement)
    milling = {"teeth": 2, "K_t_N_per_mm2": 700, "K_r": 0.3, "radial_immersion": 0.5,
               "y_channel": {"output": "y_a", "input": "u"}}
    stab_req = {"cutting_coefficient_N_per_mm2": 700, "envelope_points": 5, "lobes": 2,
                "spindle_speed_rpm": [2000, 10000], "milling": milling}
    stab = call("POST", f"/models/{fe}/stability", json=stab_req)
    cached = call("POST", f"/models/{fe}/stability", json=stab_req)
    assert cached["analysis"]["cached"] is True
    assert {k: v for k, v in cached.items() if k != "analysis"} == {k: v for k, v in stab.items() if k != "analysis"}
    stored = call("GET", f"/analyses/{stab['analysis']['analysis_id']}")
    assert stored["result"] == {k: v for k, v in stab.items() if k != "analysis"}
    meas = call("POST", "/measurements", json=_measurement())
    from_meas = call("POST", f"/models/{fe}/stability", json={"envelope_points": 5, "lobes": 1, "milling": {
        **milling, "x_channel": {"output": "y_t", "input": "w"}, "measurement_id": meas["id"]}})
    assert from_meas["milling"]["setup"]["measurement_id"] == meas["id"]
    assert "measurement_id" not in stab["milling"]["setup"]  # present only when a measurement was used
    call("POST", f"/models/{ident}/root-locus", json={"input": "u", "output": "dy_a", "points": 5})

    # a rig: build, modes, root locus over K_D, PD optimum, calibration, reduction
    rig = call("POST", "/rigs", json=small_rig_doc())
    call("GET", "/rigs")
    call("GET", f"/rigs/{rig['id']}")
    call("GET", "/rig-presets")
    built = call("POST", f"/rigs/{rig['id']}/build")
    call("GET", f"/rigs/{rig['id']}/modes", params={"count": 2})
    call("POST", f"/rigs/{rig['id']}/root-locus", json={"kd_max": 150.0, "points": 5})
    call("POST", f"/rigs/{rig['id']}/pd-optimum", json={"points": 5})
    true = with_parameters(RigDescription.from_dict(small_rig_doc()), {"materials.al.E_Pa": 7.3e10})
    target = build_rig(true).natural_frequencies_rad_s[:2]
    call("POST", f"/rigs/{rig['id']}/calibrate", json={
        "targets": {"natural_frequencies_rad_s": [float(t) for t in target]},
        "parameters": [{"path": "materials.al.E_Pa", "lower": 6.5e10, "upper": 7.7e10}]})
    call("POST", f"/models/{built['model_id']}/reduce", json={"radius_rad_s": 3000, "method": "modal_dc"})

    # measurements: identification (automatic order) and comparison
    call("GET", "/measurements")
    call("GET", f"/measurements/{meas['id']}")
    identified = call("POST", f"/measurements/{meas['id']}/identify", json={"order": "auto", "max_order": 4})
    assert [c["order"] for c in identified["fit"]["candidates"]] == [1, 2, 3, 4]
    call("POST", f"/measurements/{meas['id']}/compare", json={"model_ids": [identified["model_id"], ident]})

    # diagnosis: one effect found (a sensor reading 8 % high), the augmented model stored
    m520 = call("POST", "/models", json={"name": "eq520", **eq520().to_dict()})
    gain_meas = call("POST", "/measurements", json=_sensor_gain_measurement())
    rep = call("POST", f"/models/{m520['id']}/diagnose", json={"measurement_id": gain_meas["id"]})
    assert [e["kind"] for e in rep["effects"]] == ["sensor_gain"] and rep["augmented_model_id"] is not None
    assert "augmentation" in rep
    truth = call("POST", "/models", json={"name": "two-mode truth", **two_mode_truth().to_dict()})
    noise_only = call("POST", f"/models/{truth['id']}/diagnose", json={"measurement_id": meas["id"]})
    assert "augmentation" not in noise_only and noise_only["augmented_model_id"] is None

    # synthesis: state feedback on a model (bmax, lqr), output feedback on a generalised plant
    design = call("POST", f"/models/{ident}/synthesize", json={"method": "bmax"})
    assert "bmax" in design and "lqr" not in design
    lqr = call("POST", f"/models/{ident}/synthesize", json={"method": "lqr"})
    assert "lqr" in lqr
    plant = call("POST", "/synthesize", json={"plant": SGC_H2, "method": "h2"})
    assert set(plant["controller"]) == {"A", "B", "C", "D", "inputs", "outputs"}
    call("GET", f"/controllers/{design['controller_id']}")
    call("GET", f"/controllers/{plant['controller_id']}")
    call("GET", "/analyses")

    analysis_ops = {
        "POST /api/v1/models/{model_id}/stability", "POST /api/v1/models/{model_id}/root-locus",
        "POST /api/v1/rigs/{rig_id}/root-locus", "POST /api/v1/rigs/{rig_id}/pd-optimum",
        "POST /api/v1/models/{model_id}/reduce", "POST /api/v1/measurements/{measurement_id}/identify",
        "POST /api/v1/measurements/{measurement_id}/compare", "POST /api/v1/models/{model_id}/diagnose",
        "POST /api/v1/models/{model_id}/synthesize", "POST /api/v1/synthesize",
        "POST /api/v1/rigs/{rig_id}/calibrate", "POST /api/v1/rigs/{rig_id}/build", "GET /api/v1/rigs/{rig_id}/modes",
        "GET /api/v1/models/{model_id}/poles", "POST /api/v1/models/{model_id}/frequency-response",
        "GET /api/v1/analyses",
    }
    assert analysis_ops <= set(call.checked), sorted(analysis_ops - set(call.checked))


# ------------------------------------------------------------------ the document


def _operations() -> list[tuple[str, str, dict[str, Any]]]:
    return [(path, method, op) for path, item in DOCUMENT["paths"].items() for method, op in item.items()]


def test_operation_ids_are_unique_tag_and_function_names() -> None:
    ids = [op["operationId"] for _, _, op in _operations()]
    assert len(ids) == len(set(ids))
    for path, _, op in _operations():
        assert re.fullmatch(r"[a-z][a-z0-9]*(_[a-z0-9]+)+", op["operationId"]), (path, op["operationId"])
        assert op["operationId"].startswith(op["tags"][0].replace("-", "_") + "_"), op["operationId"]
    by_id = {op["operationId"]: (method, path) for path, method, op in _operations()}
    assert by_id["models_get_poles"] == ("get", "/api/v1/models/{model_id}/poles")
    assert by_id["models_list"] == ("get", "/api/v1/models")
    assert by_id["models_create"] == ("post", "/api/v1/models")
    assert by_id["models_get"] == ("get", "/api/v1/models/{model_id}")
    assert by_id["models_frequency_response"] == ("post", "/api/v1/models/{model_id}/frequency-response")


def test_every_operation_declares_the_error_shape_and_nothing_else() -> None:
    schemas = DOCUMENT["components"]["schemas"]
    assert "HTTPValidationError" not in schemas and "ValidationError" not in schemas
    assert "HTTPValidationError" not in json.dumps(DOCUMENT)
    assert set(schemas["ErrorResponse"]["required"]) == {"error", "detail", "field"}
    ref = {"$ref": "#/components/schemas/ErrorResponse"}
    for path, method, op in _operations():
        codes = {"401", "404", "409", "413", "422"} if path.startswith(API) else {"503"} if path == "/healthz" else set()
        for code in codes:
            assert op["responses"][code]["content"]["application/json"]["schema"] == ref, (method, path, code)
        for code, response in op["responses"].items():
            if code[0] in "45":
                assert response["content"]["application/json"]["schema"] == ref, (method, path, code)


def test_schema_names_and_titles_are_unique() -> None:
    schemas = DOCUMENT["components"]["schemas"]
    titles = collections.Counter(s.get("title", name) for name, s in schemas.items())
    assert [t for t, n in titles.items() if n > 1] == []
    assert [n for n in schemas if n.endswith(("-Input", "-Output"))] == []
    for name, s in schemas.items():
        assert s.get("title", name) == name, name


def test_response_schemas_are_closed_and_typed() -> None:
    """Analysis answers declare their keys (no ``additionalProperties: true``, no untyped result)."""
    schemas = DOCUMENT["components"]["schemas"]
    for name in ("StabilityRead", "RootLocusRead", "RigRootLocusRead", "PDOptimumRead", "ReduceRead", "IdentifyRead",
                 "CompareRead", "DiagnosisRead", "SynthesisRead", "CalibrateRead", "BuildRead", "ModesRead",
                 "PolesRead", "FrequencyResponseRead", "AnalysisList"):
        s = schemas[name]
        assert s["additionalProperties"] is False, name
        for prop, sub in s["properties"].items():
            assert sub not in ({}, {"type": "object"}), (name, prop)


def test_every_path_id_is_bounded() -> None:
    for path, method, op in _operations():
        for p in op.get("parameters", []):
            if p["in"] == "path" and p["name"].endswith("_id"):
                assert (p["schema"]["minimum"], p["schema"]["maximum"]) == (1, MAX_ID), (method, path, p["name"])


@pytest.mark.parametrize("path", ["/models/{id}/diagnose", "/models/{id}/reduce", "/models/{id}/synthesize",
                                  "/models/{id}/stability", "/rigs/{id}/pd-optimum",
                                  "/measurements/{id}/identify"])
def test_an_id_beyond_32_bits_is_a_422_naming_it(client: TestClient, row_counts, path: str) -> None:
    before = row_counts()
    r = client.post(API + path.format(id=MAX_ID + 1), json={})
    assert r.status_code == 422, r.text
    assert r.json()["field"] in ("model_id", "rig_id", "measurement_id")
    assert row_counts() == before


@pytest.mark.parametrize("path", ["/models", "/measurements", "/rigs", "/analyses"])
def test_every_list_refuses_a_page_over_the_limit(make_client, path: str) -> None:
    client = make_client(MAX_PAGE_SIZE=20)
    assert client.get(API + path, params={"limit": 20}).status_code == 200
    r = client.get(API + path, params={"limit": 21})
    assert r.status_code == 422 and r.json()["field"] == "limit" and "20" in r.json()["detail"]
    r = client.get(API + path, params={"offset": MAX_ID + 1})
    assert r.status_code == 422 and r.json()["field"] == "offset"


@pytest.mark.parametrize(("method", "path", "body", "status"), [
    ("GET", "/models/999", None, 404),
    ("POST", "/models/999/stability", {}, 404),
    ("POST", "/rigs/999/pd-optimum", {}, 404),
    ("POST", "/measurements/999/identify", {"order": 2}, 404),
    ("POST", "/models", {"name": "bad", "A": [[1.0, 2.0]], "B": [[1.0]], "C": [[1.0]]}, 422),
    ("POST", "/models/1/stability", {"envelope_points": 1}, 422),
    ("GET", "/models", {"limit": 0}, 422),
])
def test_error_answers_match_the_documented_error_schema(client: TestClient, method: str, path: str,
                                                        body: Any, status: int) -> None:
    if method == "GET":
        r = client.get(API + path, params=body)
    else:
        r = client.request(method, API + path, json=body)
    assert r.status_code == status, r.text
    template, _ = _route(method, API + path)
    validator = jsonschema_rs.validator_for(_document_schema(template, method, status))
    assert [e.message for e in validator.iter_errors(r.json())] == []
    assert set(r.json()) == {"error", "detail", "field"}


def test_a_multi_level_diagnosis_matches_its_schema(client: TestClient) -> None:
    """Three excitation levels with a softening mode: the nonlinearity effect (per-level
    parameters and spreads) and per-level channel figures, through the declared schema."""
    from tests.engine.diagnose.diagnose_cases import CHANNELS, OMEGA, shifted_mode_response

    model = eq520()
    levels = []
    for k, (level, w_mode) in enumerate([(1.0, 542.3), (2.0, 536.0), (4.0, 524.0)]):
        Gm, sigma = noisy(shifted_mode_response(model, 1, w_mode, 0.0107), np.random.default_rng(20 + k))
        levels.append({"excitation_level": level, "omega_rad_s": OMEGA.tolist(), "channels": [
            {"output": o, "input": i, "real": Gm[j].real.tolist(), "imag": Gm[j].imag.tolist(),
             "std": sigma[j].tolist()} for j, (o, i) in enumerate(CHANNELS)]})
    call = Recorder(client)
    mid = call("POST", "/models", json={"name": "eq520", **model.to_dict()})["id"]
    meas = call("POST", "/measurements", json={"name": "three levels", "levels": levels})["id"]
    rep = call("POST", f"/models/{mid}/diagnose", json={"measurement_id": meas})
    nonlinear = [e for e in rep["effects"] if e["kind"] == "nonlinearity"]
    assert nonlinear and len(nonlinear[0]["parameters"]["per_level"]) == 3
    assert "per_level" in nonlinear[0]["confidence"]
    assert {row.get("excitation_level") for row in rep["error_before"]["per_channel"]} == {1.0, 2.0, 4.0}
