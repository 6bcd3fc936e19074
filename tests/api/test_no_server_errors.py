"""No request a user can send gets a 5xx; every 4xx has the one error shape and writes nothing.

A bounded, deterministic property test (hypothesis, ``derandomize=True``, a few dozen
examples per area) over every route of ``app/api/routers.py``. Each area's test stores a
small world first (a stable 2-state oscillator, a 4-state two-input model, an unstable
model, a 1-state model, a pure integrator, a measured FRF, a 10-element rig and its
built FE model), then sends bodies made from a valid one by mutations: wrong types,
missing and unknown fields, empty lists, huge / NaN / inf numbers (sent as the
``NaN``/``Infinity`` tokens and as ``1e400``, which Python's JSON reads as inf), zero and
negative sizes, unknown channel names, unknown / zero / negative / 64-bit-overflowing ids,
ragged matrices, 0- and 1-state models, unstable models for analyses that need stable
ones and degenerate frequency ranges. The properties:

* no response is >= 500 (the TestClient re-raises the server's exception; it is caught
  and reported with the request);
* every 4xx body is ``{"error": str, "detail": str, "field": str | null}`` (no other key);
* a 4xx writes nothing (row counts of every table are unchanged);
* a body with a NUL character (U+0000) anywhere is refused with a 4xx: PostgreSQL cannot
  store it, so both backends must refuse it up front (``app.domains.validation``), and this
  is how an SQLite-only run still checks it.

Failures are collected per area and reported together (request and exception), one test
function per area so that the owner of each area sees their own.

Runs on SQLite only (``database_url`` is parametrised indirectly to ``sqlite``): the
properties are about request validation, not the backend, and one backend keeps the file
well under a minute. The per-backend behaviour is covered by the areas' own tests.
"""

from __future__ import annotations

import copy
import json
import math
import os
import traceback
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.engine.core.frequency import frequency_response
from app.engine.core.statespace import StateSpace
from tests.api.test_rigs import small_doc
from tests.helpers import lightly_damped

pytestmark = pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)

API = "/api/v1"
ERROR_KEYS = {"error", "detail", "field"}
BIG_ID = 2**63  # one past the largest 64-bit signed integer
HUGE_INT = 10**30
OVER_FLOAT = 10**400  # an integer literal no float can hold (json.loads gives a Python int)

# --------------------------------------------------------------------------------------
# nasty values
# --------------------------------------------------------------------------------------

NASTY_SCALARS: list[Any] = [
    None, True, False, 0, -1, 1, 2, 2**31, BIG_ID, -BIG_ID - 1, HUGE_INT, OVER_FLOAT, 0.0, -0.0, 1e-320, 1e-300, 0.5, -0.5,
    1e308, -1e308, math.inf, -math.inf, math.nan, "", " ", "x", "NaN", "1", "nope", "y_t", "w", "a\x00b",
]
NASTY_CONTAINERS: list[Any] = [
    [], [[]], [[], []], [1, "a"], [None], [math.nan], [math.inf, 1.0], [[1.0, 2.0], [3.0]], [[math.nan]],
    [[1e308, 1e308], [1e308, 1e308]], {}, {"a": 1}, {"": None}, [0.0, 0.0], [-1.0, 1.0], [2.0, 1.0], [1.0, 1.0],
    ["y_t"], ["nope"], ["w", "w"],
]
NASTY = NASTY_SCALARS + NASTY_CONTAINERS
#: Where a number stands, these are tried more often: they are what breaks numerics.
NASTY_NUMBERS: list[Any] = [math.inf, -math.inf, math.nan, 1e308, -1e308, 1e-320, 1e-300, OVER_FLOAT, -OVER_FLOAT,
                            BIG_ID, 0, 0.0, -1, -1e-3, 1, 2]
NASTY_BODIES: list[Any] = [None, [], [1, 2], "text", 0, 1.5, True, {}, {"": 1}]


def nasty(current: Any = None) -> st.SearchStrategy[Any]:
    """A replacement for ``current``: a number-breaking value where a number stands, else anything."""
    if isinstance(current, int | float) and not isinstance(current, bool):
        return st.one_of(st.sampled_from(NASTY_NUMBERS), st.sampled_from(NASTY))
    return st.sampled_from(NASTY)


def mutated(base: dict[str, Any], extra: dict[str, list[Any]] | None = None, depth: int = 2) -> st.SearchStrategy[Any]:
    """Bodies made from ``base`` by up to a few mutations (drop, replace, add a key; go one level down)."""
    extra = extra or {}

    @st.composite
    def build(draw: st.DrawFn) -> Any:
        if draw(st.integers(0, 19)) == 0:
            return draw(st.sampled_from(NASTY_BODIES))
        body = copy.deepcopy(base)
        for _ in range(draw(st.integers(0, 3))):
            _mutate(draw, body, extra, depth)
        return body

    return build()


def _mutate(draw: st.DrawFn, body: Any, extra: dict[str, list[Any]], depth: int) -> None:
    if isinstance(body, dict):
        keys = sorted(set(body) | set(extra))
        action = draw(st.sampled_from(["replace", "replace", "replace", "drop", "add", "down"]))
        if action == "add" or not keys:
            body[draw(st.sampled_from(["colour", "extra", "", "A"]))] = draw(nasty())
            return
        key = draw(st.sampled_from(keys))
        if action == "drop":
            body.pop(key, None)
        elif action == "down" and depth > 0 and isinstance(body.get(key), dict | list) and body.get(key):
            _mutate(draw, body[key], extra, depth - 1)
        else:
            choices = extra.get(key, [])
            if choices and draw(st.booleans()):
                body[key] = copy.deepcopy(draw(st.sampled_from(choices)))
            else:
                body[key] = draw(nasty(body.get(key)))
    elif isinstance(body, list) and body:
        i = draw(st.integers(0, len(body) - 1))
        action = draw(st.sampled_from(["replace", "drop", "dup", "down"]))
        if action == "drop":
            body.pop(i)
        elif action == "dup":
            body.append(copy.deepcopy(body[i]))
        elif action == "down" and depth > 0 and isinstance(body[i], dict | list) and body[i]:
            _mutate(draw, body[i], extra, depth - 1)
        else:
            body[i] = draw(nasty(body[i]))


# --------------------------------------------------------------------------------------
# the world every area's test stores first
# --------------------------------------------------------------------------------------

OSC = {"name": "osc", "A": [[0.0, 1.0], [-298116.0, -15.8]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]],
       "inputs": ["w"], "outputs": ["y_t"], "units": {"length": "mm", "force": "N", "time": "s"}}


def _post(client: TestClient, url: str, body: Any) -> dict[str, Any]:
    r = client.post(url, json=body)
    assert r.status_code in (200, 201), (url, r.text)
    return r.json()


def _measurement_body(name: str = "osc-frf", points: int = 40) -> dict[str, Any]:
    sys = StateSpace.from_dict(OSC)
    omega = np.geomspace(100.0, 2000.0, points)
    g = frequency_response(sys, omega)[0, 0]
    g = g * (1 + 0.01 * np.cos(np.arange(points)))  # a little deterministic "noise"
    return {"name": name, "omega_rad_s": omega.tolist(), "units": OSC["units"], "channels": [
        {"output": "y_t", "input": "w", "real": g.real.tolist(), "imag": g.imag.tolist(),
         "coherence": [0.99] * points}]}


def store_world(client: TestClient, rig: bool = False, build: bool = False) -> dict[str, Any]:
    w: dict[str, Any] = {}
    w["osc"] = _post(client, f"{API}/models", OSC)["id"]
    two = lightly_damped(2, seed=3, omega_range_rad_s=(200.0, 1500.0))
    w["two"] = _post(client, f"{API}/models", {"name": "two", **two.to_dict()})["id"]
    w["unstable"] = _post(client, f"{API}/models", {
        "name": "unstable", "A": [[0.0, 1.0], [-1e4, 5.0]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]],
        "inputs": ["w"], "outputs": ["y_t"]})["id"]
    w["one"] = _post(client, f"{API}/models", {"name": "one", "A": [[-100.0]], "B": [[1.0]], "C": [[1.0]],
                                                "inputs": ["w"], "outputs": ["y_t"]})["id"]
    w["integrator"] = _post(client, f"{API}/models", {"name": "integrator", "A": [[0.0]], "B": [[1.0]],
                                                       "C": [[1.0]], "inputs": ["w"], "outputs": ["y_t"]})["id"]
    # a 0-state (static) model is refused at the door (checked in the models test), so there is none to analyse
    w["meas"] = _post(client, f"{API}/measurements", _measurement_body())["id"]
    if rig:
        w["rig"] = _post(client, f"{API}/rigs", small_doc())["id"]
        if build:
            w["fe"] = _post(client, f"{API}/rigs/{w['rig']}/build", None)["model_id"]
    return w


def model_ids(w: dict[str, Any]) -> list[Any]:
    ids = [w[k] for k in ("osc", "two", "unstable", "one", "integrator", "fe") if w.get(k) is not None]
    return ids + [0, -1, 999_999, BIG_ID, "abc", "1.5"]


def other_ids(real: list[int]) -> list[Any]:
    return [*real, 0, -1, 999_999, BIG_ID, "abc"]


# --------------------------------------------------------------------------------------
# sending and checking
# --------------------------------------------------------------------------------------

ROW_TABLES = ("models", "rigs", "measurements", "measurement_sets", "controllers", "analysis_results",
              "provenance_links")


def _row_counts(client: TestClient) -> dict[str, int]:
    from sqlalchemy import text

    with client.app.state.sessionmaker() as session:  # type: ignore[attr-defined]
        out = {}
        for t in ROW_TABLES:
            try:
                out[t] = int(session.execute(text(f'SELECT COUNT(*) FROM "{t}"')).scalar_one())
            except Exception:  # a table another area has not added: not counted
                session.rollback()
        return out


class Probe:
    """Sends requests and records every violation (with the request) instead of stopping at the first."""

    def __init__(self, client: TestClient) -> None:
        self.client = client
        self.failures: dict[tuple[str, str, str], str] = {}
        self.missing_field: dict[tuple[str, str], str] = {}
        self.statuses: dict[str, set[int]] = {}

    def send(self, method: str, url: str, body: Any = None, route: str | None = None) -> None:
        route = route or url
        kwargs: dict[str, Any] = {}
        if body is not None or method in ("POST", "PUT", "PATCH"):
            kwargs = {"content": json.dumps(body, allow_nan=True), "headers": {"content-type": "application/json"}}
        before = _row_counts(self.client)
        desc = f"{method} {url} {json.dumps(body, allow_nan=True)[:600]}"
        try:
            r = self.client.request(method, url, **kwargs)
        except Exception as exc:
            key = (route, type(exc).__name__, _origin(exc))
            self.failures.setdefault(key, f"{desc}\n  -> 500 {type(exc).__name__}: {str(exc)[:300]}\n{_app_frames(exc)}")
            return
        self.statuses.setdefault(route, set()).add(r.status_code)
        if r.status_code < 400 and "\\u0000" in json.dumps(body, allow_nan=True):
            self.failures.setdefault((route, "nul", str(r.status_code)),
                                     f"{desc}\n  -> {r.status_code}: a NUL character was accepted")
        if r.status_code >= 500:
            self.failures.setdefault((route, str(r.status_code), r.text[:80]), f"{desc}\n  -> {r.status_code} {r.text}")
            return
        if 400 <= r.status_code < 500:
            try:
                got = r.json()
            except ValueError:
                got = None
            ok = (isinstance(got, dict) and {"error", "detail"} <= set(got) <= ERROR_KEYS
                  and isinstance(got["error"], str) and got["error"]
                  and isinstance(got["detail"], str) and got["detail"]
                  and isinstance(got.get("field"), str | type(None)))
            if not ok:
                self.failures.setdefault((route, "shape", str(r.status_code)),
                                         f"{desc}\n  -> {r.status_code} not the error shape: {r.text[:300]}")
            elif r.status_code == 422 and got.get("field") is None:
                self.missing_field.setdefault((route, got["error"]), f"{desc}\n  -> 422 {r.text[:300]}")
            after = _row_counts(self.client)
            if after != before:
                self.failures.setdefault((route, "wrote", str(r.status_code)),
                                         f"{desc}\n  -> {r.status_code} but rows changed {before} -> {after}")

    def check(self) -> None:
        if os.environ.get("HILSTAB_FUZZ_VERBOSE"):
            for route, codes in sorted(self.statuses.items()):
                print(f"{route}: {sorted(codes)}")
            for (route, code), text in sorted(self.missing_field.items()):
                print(f"422 without field: {route} {code}\n{text}")
        if self.failures:
            lines = [f"{len(self.failures)} violation(s):"]
            for (route, kind, _), text in sorted(self.failures.items()):
                lines.append(f"--- {route} [{kind}]\n{text}")
            pytest.fail("\n".join(lines), pytrace=False)


def _app_frames(exc: BaseException) -> str:
    """The traceback's frames in hilstab's own code (the framework's are noise here)."""
    frames = [f for f in traceback.extract_tb(exc.__traceback__) if "/app/" in f.filename]
    return "".join(f"    {f.filename.split('/app/')[-1]}:{f.lineno} in {f.name}: {f.line}\n" for f in frames[-8:])


def _origin(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    for frame in reversed(tb):
        if "/app/" in frame.filename:
            return f"{frame.filename.split('/app/')[-1]}:{frame.lineno}"
    return tb[-1].filename if tb else ""


def fuzz(probe: Probe, requests: st.SearchStrategy[tuple[str, str, Any, str]], max_examples: int) -> None:
    """Send ``max_examples`` requests drawn (deterministically) from ``requests``."""

    # HILSTAB_FUZZ_EXAMPLES=k multiplies the examples for a longer exploratory run (the default stays bounded)
    max_examples *= int(os.environ.get("HILSTAB_FUZZ_EXAMPLES", "1"))

    @settings(max_examples=max_examples, derandomize=True, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(requests)
    def run(req: tuple[str, str, Any, str]) -> None:
        method, url, body, route = req
        probe.send(method, url, body, route)

    run()


def req(method: str, template: str, ids: list[Any] | st.SearchStrategy[Any] | None,
        body: st.SearchStrategy[Any] | None = None) -> st.SearchStrategy[tuple[str, str, Any, str]]:
    id_st = ids if isinstance(ids, st.SearchStrategy) else st.sampled_from(ids or [None])
    body_st = body if body is not None else st.none()
    return st.tuples(id_st, body_st).map(
        lambda t: (method, template.format(id=t[0]) if "{id}" in template else template, t[1], f"{method} {template}"))


def fixed(probe: Probe, cases: list[tuple[str, str, Any]]) -> None:
    """Hand-picked edge cases sent every time (they are the ones the fuzzing found or must keep finding)."""
    for method, url, body in cases:
        probe.send(method, url, body, f"{method} {url}")


# --------------------------------------------------------------------------------------
# one test per area
# --------------------------------------------------------------------------------------

Area = Callable[[TestClient], None]

MATRICES = [[[1.0]], [[0.0, 1.0]], [[1.0], [2.0]], [[1.0, 2.0], [3.0]], [], [[]], [[math.nan]], [[math.inf]],
            [[1e308, 1e308], [-1e308, 1e308]], [["a"]], [[0.0, 1.0], [-1.0, -0.1]]]


def test_models_and_measurements_never_answer_5xx(client: TestClient) -> None:
    """Foundation: /models, /measurements, /analyses (store, list, read, delete, poles, frequency response)."""
    w = store_world(client)
    p = Probe(client)
    mids = model_ids(w)
    model_body = {"name": "fuzz", "A": [[0.0, 1.0], [-4.0, -0.4]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]],
                  "D": [[0.0]], "inputs": ["w"], "outputs": ["y"], "states": ["x", "v"],
                  "units": {"length": "mm"}, "meta": {}}
    model_extra = {k: MATRICES for k in ("A", "B", "C", "D")} | {
        "units": [{"length": "furlong"}, {"colour": "red"}, {"length": 1}], "states": [["x"], ["x", "x"]],
        "inputs": [["w", "w"], [""], []], "outputs": [["y", "y"], [""], []], "name": ["a" * 201, "osc"]}
    fr_body = {"omega_min": 100.0, "omega_max": 1000.0, "points": 5, "spacing": "log", "outputs": ["y_t"],
               "inputs": ["w"]}
    fr_extra = {"points": [0, -1, 1, 2, 10**9, HUGE_INT], "omega_min": [0.0, -1.0, 1000.0, 1e308, math.inf],
                "omega_max": [0.0, 100.0, -5.0, 1e308], "omega_rad_s": [[], [0.0], [-1.0], [1e308], [math.nan], [546.0]],
                "outputs": [["nope"], []], "inputs": [["nope"], []], "spacing": ["lin", "linear"]}
    meas = _measurement_body("fuzz-meas", points=6)
    meas_extra = {"omega_rad_s": [[], [1.0], [-1.0, 1.0, 2.0, 3.0, 4.0, 5.0], [1.0] * 6, [6.0, 5.0, 4.0, 3.0, 2.0, 1.0],
                                  [math.nan] * 6, [1e308] * 6],
                  "channels": [[], [{"output": "y", "input": "u"}],
                               [{"output": "y", "input": "u", "real": [1.0] * 6}],
                               [{"output": "y", "input": "u", "magnitude": [1.0] * 6, "phase_deg": [0.0] * 6},
                                {"output": "y", "input": "u", "magnitude": [1.0] * 6, "phase_deg": [0.0] * 6}]],
                  "levels": [[], [{"excitation_level": 1.0, "omega_rad_s": [1.0, 2.0], "channels": []}]],
                  "rig_id": [0, -1, 999_999, BIG_ID], "excitation_level": [math.nan, -1.0, 0.0]}
    list_q = st.sampled_from(["", "?limit=0", "?limit=-1", f"?limit={BIG_ID}", "?limit=100000", "?offset=-1",
                              f"?offset={BIG_ID}", "?limit=abc", "?name_contains=%25", "?name_contains=_",
                              "?source=nope", f"?parent_id={BIG_ID}", "?parent_id=-1", f"?rig_id={BIG_ID}",
                              f"?model_id={BIG_ID}", "?kind=%00"])
    requests = st.one_of(
        req("POST", f"{API}/models", None, mutated(model_body, model_extra)),
        req("GET", f"{API}/models{{id}}", list_q),
        req("GET", f"{API}/models/{{id}}", mids),
        req("GET", f"{API}/models/{{id}}/poles", mids),
        req("GET", f"{API}/models/{{id}}/provenance", mids),
        req("POST", f"{API}/models/{{id}}/frequency-response", mids, mutated(fr_body, fr_extra)),
        req("DELETE", f"{API}/models/{{id}}", [0, -1, 999_999, BIG_ID, "abc"]),
        req("POST", f"{API}/measurements", None, mutated(meas, meas_extra, depth=3)),
        req("GET", f"{API}/measurements{{id}}", list_q),
        req("GET", f"{API}/measurements/{{id}}", other_ids([w["meas"]])),
        req("DELETE", f"{API}/measurements/{{id}}", [0, -1, 999_999, BIG_ID]),
        req("GET", f"{API}/analyses{{id}}", list_q),
        req("GET", f"{API}/analyses/{{id}}", [0, -1, 999_999, BIG_ID]),
        req("DELETE", f"{API}/analyses/{{id}}", [0, -1, 999_999, BIG_ID]),
    )
    fixed(p, [
        ("GET", f"{API}/models/{BIG_ID}", None),
        ("GET", f"{API}/models?limit=1&offset={BIG_ID}", None),
        ("POST", f"{API}/models", {**model_body, "A": [], "B": [], "C": []}),
        ("POST", f"{API}/models", {**model_body, "D": []}),
        ("POST", f"{API}/models", {**model_body, "A": [[OVER_FLOAT, 1.0], [-4.0, -0.4]]}),
        ("POST", f"{API}/models/{w['integrator']}/frequency-response", {"omega_min": 1e-320, "omega_max": 1.0,
                                                                         "points": 3}),
        ("POST", f"{API}/models", {**model_body, "A": [[1e308, 1e308], [1e308, 1e308]]}),
        ("POST", f"{API}/models/{w['osc']}/frequency-response", {"omega_rad_s": [1e308]}),
        ("POST", f"{API}/models/{w['osc']}/frequency-response", {"omega_min": 1e-320, "omega_max": 1e308, "points": 3}),
        ("POST", f"{API}/models/{w['integrator']}/frequency-response", {"omega_rad_s": [0.0]}),
        ("POST", f"{API}/measurements", {**meas, "rig_id": BIG_ID}),
    ])
    fuzz(p, requests, max_examples=200)
    p.check()


def test_rigs_never_answer_5xx(client: TestClient) -> None:
    """/rigs, /rig-presets: store (engine-validated documents), list, read, build, modes, calibrate."""
    w = store_world(client, rig=True)
    p = Probe(client)
    doc = small_doc("fuzz-rig")
    rig_extra = {"segments": [[], [{}], [{"part": "base"}]], "materials": [{}, {"steel": {}}],
                 "actuators": [[], [{}]], "sensors": [[], [{}]], "preset": ["seed-rig", "nope", ""],
                 "damping": [{"type": "rayleigh"}, {"type": "modal", "modes": [{"mode": 0, "zeta": -1}]}, {"type": "x"}],
                 "support": [{"type": "springs"}, {"type": "springs", "k_translational_N_per_m": -1,
                                                  "k_rotational_Nm_per_rad": math.inf}, {"type": "clamped"}],
                 "units": [{"length": "mm"}], "mode_criterion": [{}, {"base_parts": []}, {"min_energy_share": 2}]}
    cal = {"targets": {"natural_frequencies_rad_s": [200.0]},
           "parameters": [{"path": "materials.al.E_Pa", "lower": 6e10, "upper": 8e10}], "max_evaluations": 5}
    cal_extra = {"targets": [{}, {"natural_frequencies_rad_s": []}, {"natural_frequencies_rad_s": [-1.0]},
                             {"natural_frequencies_rad_s": [{"mode": 99, "value": 1.0}]},
                             {"damping_ratios": [2.0]}, {"mode_shape_points": [{"mode": 1, "position": "x", "value": 1}]},
                             {"natural_frequencies_rad_s": [math.nan]}],
                 "parameters": [[], [{}], [{"path": "materials.al.E_Pa"}],
                                [{"path": "materials.al.E_Pa", "lower": 8e10, "upper": 6e10}],
                                [{"path": "materials.al.E_Pa", "lower": -1.0, "upper": 0.0}],
                                [{"path": "segments.99.length_m", "lower": 0.01, "upper": 0.1}],
                                [{"path": "", "lower": 1, "upper": 2}]],
                 "max_evaluations": [0, 1, 3], "regularisation": [-1.0, math.inf, 1e308]}
    rids = other_ids([w["rig"]])
    requests = st.one_of(
        req("POST", f"{API}/rigs", None, mutated(doc, rig_extra, depth=3)),
        req("GET", f"{API}/rigs{{id}}", st.sampled_from(["", "?limit=0", f"?limit={BIG_ID}", "?offset=-1",
                                                         f"?offset={BIG_ID}", "?all_versions=maybe"])),
        req("GET", f"{API}/rigs/{{id}}", rids),
        req("POST", f"{API}/rigs/{{id}}/build", [0, -1, 999_999, BIG_ID, "abc"]),
        req("GET", f"{API}/rigs/{{id}}/modes", st.sampled_from(
            [f"{w['rig']}?count=0", f"{w['rig']}?count=-1", f"{w['rig']}?count=201", f"{w['rig']}?count={BIG_ID}",
             f"{w['rig']}?count=x", "0", f"{BIG_ID}", "999999"])),
        req("POST", f"{API}/rigs/{{id}}/calibrate", rids, mutated(cal, cal_extra, depth=3)),
        req("GET", f"{API}/rig-presets", None),
    )
    fixed(p, [
        ("GET", f"{API}/rigs/{BIG_ID}", None),
        ("POST", f"{API}/rigs/{BIG_ID}/build", None),
        ("GET", f"{API}/rigs/{w['rig']}/modes?count=200", None),
        ("POST", f"{API}/rigs", {"preset": "seed-rig", "segments": []}),
        ("POST", f"{API}/rigs", {"preset": "seed-rig", "name": ""}),
        ("POST", f"{API}/rigs", {**doc, "segments": [{**doc["segments"][0], "elements": 0}]}),
        ("POST", f"{API}/rigs", {**doc, "segments": [{**doc["segments"][0], "length_m": 1e308}]}),
        ("POST", f"{API}/rigs", {**doc, "materials": {**doc["materials"], "al": {"E_Pa": 1e308,
                                                                                 "density_kg_per_m3": 1e-300}}}),
        ("POST", f"{API}/rigs/{w['rig']}/calibrate", {**cal, "parameters": [
            {"path": "materials.al.E_Pa", "lower": 0.0, "upper": 1e308}]}),
        ("POST", f"{API}/rigs/{w['rig']}/calibrate", {**cal, "targets": {"natural_frequencies_rad_s": [1e308]}}),
    ])
    fuzz(p, requests, max_examples=120)
    p.check()


def test_reduction_never_answers_5xx(client: TestClient) -> None:
    """/models/{id}/reduce on small, 1-state, integrator, unstable and FE models."""
    w = store_world(client, rig=True, build=True)
    p = Probe(client)
    body = {"radius_rad_s": 700.0, "method": "modal_dc", "states_as_outputs": None, "band_rad_s": None}
    extra = {"radius_rad_s": [0.0, -1.0, 1e-300, 1e308, math.inf, math.nan, 1.0, 1e6],
             "method": ["modal", "modal_dc", "balanced", "hankel"],
             "states_as_outputs": [[], ["y_a", "y_t", "dy_a", "dy_t"], ["y_t"], ["nope"], ["y_t", "y_t"]],
             "band_rad_s": [0.0, -1.0, math.inf, math.nan, 1e308], "name": ["osc", "", "a" * 201]}
    requests = req("POST", f"{API}/models/{{id}}/reduce", model_ids(w), mutated(body, extra))
    fixed(p, [
        ("POST", f"{API}/models/{w['fe']}/reduce", {"radius_rad_s": 700.0, "method": "balanced"}),
        ("POST", f"{API}/models/{w['fe']}/reduce", {"radius_rad_s": 1e-3, "method": "modal_dc"}),
        ("POST", f"{API}/models/{w['unstable']}/reduce", {"method": "balanced"}),
        ("POST", f"{API}/models/{w['integrator']}/reduce", {"method": "balanced"}),
        ("POST", f"{API}/models/{w['integrator']}/reduce", {"method": "modal_dc", "radius_rad_s": 1e-3}),
        ("POST", f"{API}/models/{w['one']}/reduce", {"method": "modal_dc", "radius_rad_s": 1.0}),
        ("POST", f"{API}/models/{w['osc']}/reduce", {"method": "modal", "radius_rad_s": 1e308}),
        ("POST", f"{API}/models/{w['osc']}/reduce", {"method": "modal", "band_rad_s": 1e308}),
        ("POST", f"{API}/models/{w['two']}/reduce", {"method": "modal", "radius_rad_s": 1e308, "name": "osc"}),
    ])
    fuzz(p, requests, max_examples=100)
    p.check()


def test_identification_never_answers_5xx(client: TestClient) -> None:
    """/measurements/{id}/identify and /compare."""
    w = store_world(client)
    p = Probe(client)
    mids = other_ids([w["meas"]])
    ident = {"order": 2, "weighting": "auto", "state_form": "modal"}
    ident_extra = {"order": [0, -1, 1, 2, 3, 61, BIG_ID, "auto", "two", 2.0],
                   "max_order": [0, 1, 2, 61, BIG_ID], "omega_min_rad_s": [0.0, -1.0, 1e308, 5000.0, math.nan],
                   "omega_max_rad_s": [0.0, 50.0, 1e308, math.inf], "outputs": [[], ["nope"], ["y_t", "y_t"]],
                   "inputs": [[], ["nope"]], "weighting": ["std", "estimated", "none", "relative", "bogus"],
                   "state_form": ["measured_outputs"], "velocity_outputs": [True], "relative_degree": [1, 2, 3],
                   "excitation_level": [1.0, math.nan], "n_averages": [0.0, 1e-300, math.inf, 1.0],
                   "criterion": ["aic", "x"], "name": ["osc", "", "a" * 201]}
    comp = {"model_ids": [w["osc"]]}
    all_m = [w[k] for k in ("osc", "two", "unstable", "one", "integrator")]
    comp_extra = {"model_ids": [[], all_m, [w["osc"]] * 21, [0], [-1], [999_999], [BIG_ID], ["1"], [1.5]],
                  "outputs": [[], ["nope"]], "inputs": [[], ["nope"]],
                  "omega_min_rad_s": [0.0, -1.0, 1e308, 5000.0], "omega_max_rad_s": [0.0, 1.0, 1e308],
                  "excitation_level": [1.0, math.nan]}
    requests = st.one_of(
        req("POST", f"{API}/measurements/{{id}}/identify", mids, mutated(ident, ident_extra)),
        req("POST", f"{API}/measurements/{{id}}/compare", mids, mutated(comp, comp_extra)),
    )
    m = w["meas"]
    fixed(p, [
        ("POST", f"{API}/measurements/{BIG_ID}/identify", ident),
        ("POST", f"{API}/measurements/{m}/identify", {**ident, "omega_min_rad_s": 500.0, "omega_max_rad_s": 500.0}),
        ("POST", f"{API}/measurements/{m}/identify", {**ident, "omega_min_rad_s": 1e-300, "omega_max_rad_s": 1e308}),
        ("POST", f"{API}/measurements/{m}/identify", {"order": 30}),
        ("POST", f"{API}/measurements/{m}/identify", {"order": 1, "state_form": "measured_outputs"}),
        ("POST", f"{API}/measurements/{m}/identify", {"order": 2, "weighting": "estimated", "n_averages": 1e-300}),
        ("POST", f"{API}/measurements/{m}/identify", {"order": "auto", "max_order": 1}),
        ("POST", f"{API}/measurements/{m}/compare", {"model_ids": [w["osc"], BIG_ID]}),
        ("POST", f"{API}/measurements/{m}/compare", {"model_ids": all_m}),
        ("POST", f"{API}/measurements/{m}/compare", {"model_ids": [w["osc"]], "omega_min_rad_s": 300.0,
                                                     "omega_max_rad_s": 300.0}),
    ])
    fuzz(p, requests, max_examples=100)
    p.check()


def test_stability_root_locus_pd_optimum_never_answer_5xx(client: TestClient) -> None:
    """/models/{id}/stability, /models/{id}/root-locus, /rigs/{id}/root-locus, /rigs/{id}/pd-optimum."""
    w = store_world(client, rig=True)
    p = Probe(client)
    mids = model_ids(w)
    rids = other_ids([w["rig"]])
    stab = {"output": "y_t", "input": "w", "cutting_coefficient_N_per_mm2": 2000.0, "teeth": 1, "lobes": 3,
            "spindle_speed_rpm": [1000.0, 6000.0], "envelope_points": 20}
    mill = {"teeth": 2, "K_t_N_per_mm2": 2000.0, "K_r": 0.3, "radial_immersion": 0.5, "mode": "down"}
    stab_extra = {"output": ["nope", "y_a", ""], "input": ["nope", "u"],
                  "spindle_speed_rpm": [[0.0, 0.0], [6000.0, 1000.0], [-1.0, 1.0], [1.0, 1e308], [1e-300, 1e-300],
                                        [1000.0, 1000.0]],
                  "envelope_points": [1, 2, 5000, 5001], "lobes": [0, 1, 400, 401],
                  "cutting_coefficient_N_per_mm2": [1e-300, 1e308, math.inf],
                  "milling": [mill, {**mill, "radial_immersion": 1.0, "mode": "up"},
                              {**mill, "y_channel": {"output": "y_t", "input": "w"}},
                              {**mill, "x_channel": {"output": "nope", "input": "w"}}, {}]}
    rl = {"input": "w", "output": "y_t", "gain_min": 0.0, "gain_max": 1e5, "points": 20}
    rl_extra = {"input": ["nope", "u"], "output": ["nope", "y_a"], "gain_min": [-1e308, 1e308, math.nan, 5.0],
                "gain_max": [0.0, -1.0, 1e308, math.inf], "points": [0, 1, 2, 5000, 5001],
                "radius_rad_s": [0.0, -1.0, 1e-300, 1e308]}
    rrl = {"kd_min": 0.0, "kd_max": 100.0, "points": 10, "radius_rad_s": 5000.0}
    rrl_extra = {"kd_min": [-1.0, 1e308, 200.0], "kd_max": [0.0, 1e-300, 1e308], "points": [0, 1, 2, 5001],
                 "radius_rad_s": [0.0, 1e-300, None]}
    pd = {"kd_min": 1.0, "kd_max": 100.0, "points": 5, "output": "y_t", "input": "w"}
    pd_extra = {"kd_min": [0.0, -1.0, 1e308, 200.0], "kd_max": [0.0, 1e-300, 1e308, 0.5], "points": [0, 2, 3, 402],
                "output": ["nope", "y_a"], "input": ["nope", "u"]}
    requests = st.one_of(
        req("POST", f"{API}/models/{{id}}/stability", mids, mutated(stab, stab_extra)),
        req("POST", f"{API}/models/{{id}}/root-locus", mids, mutated(rl, rl_extra)),
        req("POST", f"{API}/rigs/{{id}}/root-locus", rids, mutated(rrl, rrl_extra)),
        req("POST", f"{API}/rigs/{{id}}/pd-optimum", rids, mutated(pd, pd_extra)),
    )
    fixed(p, stability_cases(w))
    fuzz(p, requests, max_examples=100)
    p.check()


def stability_cases(w: dict[str, Any]) -> list[tuple[str, str, Any]]:
    cases: list[tuple[str, str, Any]] = []
    for key in ("unstable", "one", "integrator", "two"):
        if w.get(key) is None:
            continue
        m = w[key]
        cases += [
            ("POST", f"{API}/models/{m}/stability", {"output": "y_t", "input": "w"}),
            ("POST", f"{API}/models/{m}/root-locus", {"output": "y_t", "input": "w", "gain_max": 10.0, "points": 5}),
        ]
    cases += [
        ("POST", f"{API}/models/{w['osc']}/stability", {"spindle_speed_rpm": [1000.0, 1000.0]}),
        ("POST", f"{API}/models/{w['osc']}/stability", {"spindle_speed_rpm": [1e-300, 1e-299]}),
        ("POST", f"{API}/models/{w['osc']}/root-locus", {"output": "y_t", "input": "w", "gain_min": 5.0,
                                                          "gain_max": 5.0, "points": 2}),
        ("POST", f"{API}/models/{w['osc']}/root-locus", {"output": "y_t", "input": "w", "gain_max": 1e308}),
        ("POST", f"{API}/rigs/{w['rig']}/root-locus", {"kd_min": 50.0, "kd_max": 50.0, "points": 2}),
        ("POST", f"{API}/rigs/{w['rig']}/pd-optimum", {"kd_min": 50.0, "kd_max": 50.0, "points": 3}),
        ("POST", f"{API}/rigs/{w['rig']}/pd-optimum", {"kd_min": 100.0, "kd_max": 1.0, "points": 3}),
        ("POST", f"{API}/rigs/{BIG_ID}/pd-optimum", {}),
        # non-finite request numbers reach the analysis store's canonical JSON (a plain ValueError)
        ("POST", f"{API}/models/{w['osc']}/stability", {"cutting_coefficient_N_per_mm2": math.inf}),
        ("POST", f"{API}/models/{w['osc']}/stability", {"spindle_speed_rpm": [1000.0, math.inf]}),
        ("POST", f"{API}/models/{w['osc']}/stability", {"milling": {"teeth": 2, "K_t_N_per_mm2": math.inf,
                                                                     "K_r": 0.3, "radial_immersion": 0.5}}),
        ("POST", f"{API}/models/{w['osc']}/root-locus", {"input": "w", "output": "y_t", "gain_max": math.inf}),
        ("POST", f"{API}/models/{w['osc']}/root-locus", {"input": "w", "output": "y_t", "gain_min": math.nan}),
        ("POST", f"{API}/models/{w['osc']}/root-locus", {"input": "w", "output": "y_t", "radius_rad_s": math.inf}),
        ("POST", f"{API}/rigs/{w['rig']}/root-locus", {"kd_max": math.inf}),
        ("POST", f"{API}/rigs/{w['rig']}/pd-optimum", {"kd_max": math.inf}),
        # overflow / underflow inside the numerics
        ("POST", f"{API}/models/{w['osc']}/stability", {"cutting_coefficient_N_per_mm2": 1e-320}),
        ("POST", f"{API}/rigs/{w['rig']}/root-locus", {"kd_max": 1e308}),
        ("POST", f"{API}/rigs/{w['rig']}/pd-optimum", {"kd_max": 1e308}),
        ("POST", f"{API}/rigs/{w['rig']}/pd-optimum", {"kd_min": 1e-320, "kd_max": 1e-300}),
        ("POST", f"{API}/models/{w['osc']}/stability", {"cutting_coefficient_N_per_mm2": 1e-300}),
        ("POST", f"{API}/models/{w['osc']}/root-locus", {"input": "w", "output": "y_t", "points": 10,
                                                          "gain_max": 1e-320}),
        ("POST", f"{API}/models/{w['osc']}/root-locus", {"input": "w", "output": "y_t", "points": 10,
                                                          "gain_min": -1e308}),
        ("POST", f"{API}/models/{w['integrator']}/root-locus", {"input": "w", "output": "y_t", "points": 10,
                                                                 "gain_min": -1e308}),
        ("POST", f"{API}/models/{w['osc']}/root-locus", {"input": "w", "output": "y_t", "points": 10,
                                                          "gain_min": -1e308, "gain_max": 1e308}),
    ]
    return cases


def test_diagnosis_never_answers_5xx(client: TestClient) -> None:
    """/models/{id}/diagnose against a stored measurement."""
    w = store_world(client)
    p = Probe(client)
    body = {"measurement_id": w["meas"], "effects": None, "max_effects": 1, "pade_order": 2}
    extra = {"measurement_id": [0, -1, 999_999, BIG_ID, "1"], "effects": [[], ["nope"], ["delay"], ["delay", "delay"]],
             "max_effects": [0, -1, 9, BIG_ID], "n_averages": [0, -1, 1, BIG_ID], "pade_order": [0, -1, 1, 50, BIG_ID],
             "name": ["osc", "", "a" * 201]}
    requests = req("POST", f"{API}/models/{{id}}/diagnose", model_ids(w), mutated(body, extra))
    fixed(p, [("POST", f"{API}/models/{w[k]}/diagnose", {"measurement_id": w["meas"], "max_effects": 1})
              for k in ("unstable", "one", "integrator", "two")]
          + [("POST", f"{API}/models/{w['osc']}/diagnose", {"measurement_id": BIG_ID})])
    fuzz(p, requests, max_examples=60)
    p.check()


SGC = {"A": [[0, 10, 2], [-1, 1, 0], [0, 2, -5]], "B1": [[1], [0], [1]], "B2": [[0], [1], [0]],
       "C1": [[0, 1, 0], [0, 0, 1], [0, 0, 0]], "D12": [[0], [0], [1]], "C2": [[0, 1, 0]], "D21": [[2]]}


def test_synthesis_never_answers_5xx(client: TestClient) -> None:
    """/models/{id}/synthesize, /synthesize (generalised plant), /controllers/{id}."""
    w = store_world(client)
    p = Probe(client)
    mbody = {"method": "lqr", "roles": {"control": "u", "disturbance": ["w"], "performance": ["y_t"]},
             "constraints": {}, "solver": "clarabel"}
    mextra = {"method": ["hinf", "h2", "lqr", "mixed", "bmax", "mu"],
              "roles": [{}, {"control": "nope"}, {"control": "u", "disturbance": []}, {"actuator": "u"},
                        {"control": "u", "performance": ["y_t", "y_t"]}, {"control": ["u", "w"]}],
              "weights": [{"performance": {"y_t": 0.0}}, {"control": -1.0}, {"control": 0.0},
                          {"performance": {"nope": 1.0}}, {"control": math.inf}],
              "constraints": [{"min_damping": 2.0}, {"min_decay_rate": -1.0}, {"max_natural_frequency_rad_s": 0.0},
                              {"max_control_gain": 0.0}, {"max_hinf": 1e-300}, {"min_damping": math.nan}],
              "backoff": [0.0, 0.2, 1e-300], "solver": ["scs", "mosek"]}
    pbody = {"method": "h2", "plant": SGC}
    pextra = {"plant": [{**SGC, "A": [[1.0, 2.0], [3.0]]}, {**SGC, "B2": []}, {**SGC, "D21": [[0.0]]},
                        {k: v for k, v in SGC.items() if k != "C2"}, {"A": [], "B1": [], "B2": [], "C1": [], "C2": []},
                        {**SGC, "A": [[math.nan, 0, 0], [0, 0, 0], [0, 0, 0]]}, {**SGC, "cutting": {"w": 5, "z": 0}},
                        {"A": [[-1.0]], "B1": [[1.0]], "B2": [[1.0]], "C1": [[1.0]], "C2": [[1.0]], "D12": [[0.0]]}],
              "method": ["hinf", "h2", "lqr", "mixed", "bmax"]}
    mids = [w["two"], w["osc"], w["unstable"], w["one"], 0, 999_999, BIG_ID]
    requests = st.one_of(
        req("POST", f"{API}/models/{{id}}/synthesize", mids, mutated(mbody, mextra)),
        req("POST", f"{API}/synthesize", None, mutated(pbody, pextra, depth=3)),
        req("GET", f"{API}/controllers/{{id}}", [0, -1, 999_999, BIG_ID, "abc"]),
        req("DELETE", f"{API}/controllers/{{id}}", [0, -1, 999_999, BIG_ID]),
    )
    fixed(p, [
        ("GET", f"{API}/controllers/{BIG_ID}", None),
        ("POST", f"{API}/synthesize", {"method": "hinf", "plant": {"A": [], "B1": [], "B2": [], "C1": [], "C2": []}}),
        ("POST", f"{API}/models/{w['one']}/synthesize", {"method": "hinf"}),
        ("POST", f"{API}/synthesize", {"method": "h2", "plant": {**SGC, "A": [[OVER_FLOAT, 10, 2], [-1, 1, 0], [0, 2, -5]]}}),
        ("POST", f"{API}/synthesize", {"method": "h2", "plant": {**SGC, "A": [[1e308, 10, 2], [-1, 1, 0], [0, 2, -5]]}}),
        ("POST", f"{API}/synthesize", {"method": "h2", "plant": {**SGC, "B1": [[1e308], [0], [1]]}}),
        ("POST", f"{API}/synthesize", {"method": "h2", "plant": {**SGC, "C1": [[0, 1, 0], [0, 0, 1], [0, 0, 1e308]]}}),
        ("POST", f"{API}/synthesize", {"method": "h2", "plant": {**SGC, "D12": [[0], [0], [1e308]]}}),
        ("POST", f"{API}/synthesize", {"method": "h2", "plant": {**SGC, "C2": [[0, 2**31, 0]]}}),
        ("POST", f"{API}/models/{w['two']}/synthesize", {**mbody, "weights": {"control": OVER_FLOAT}}),
        ("POST", f"{API}/models/{w['two']}/synthesize", {**mbody, "weights": {"performance": {"y_t": OVER_FLOAT}}}),
        ("POST", f"{API}/models/{w['integrator']}/synthesize", {"method": "lqr"}),
    ])
    fuzz(p, requests, max_examples=60)
    p.check()


# --------------------------------------------------------------------------------------
# the 5xx this file found in finished areas, fixed: each answer is now a 422 naming the field
# --------------------------------------------------------------------------------------


def _seg(doc: dict[str, Any], **over: Any) -> dict[str, Any]:
    out = copy.deepcopy(doc)
    out["segments"][1].update(over)
    return out


def test_found_5xx_in_rigs_reduction_identification_are_422_naming_the_field(client: TestClient) -> None:
    """Regression: every request here was a 500 (OverflowError, TypeError, ValueError,
    AssertionError or an overflow RuntimeWarning) before the fix; now 422 with the field."""
    w = store_world(client, rig=True)
    doc = small_doc("regress")
    rig, meas = w["rig"], w["meas"]
    cal = {"targets": {"natural_frequencies_rad_s": [200.0]},
           "parameters": [{"path": "materials.al.E_Pa", "lower": 6e10, "upper": 8e10}], "max_evaluations": 3}
    cases: list[tuple[str, str, Any, str]] = [
        ("GET", f"{API}/rigs/{BIG_ID}", None, "rig_id"),
        ("GET", f"{API}/rigs/{BIG_ID}/modes", None, "rig_id"),
        ("POST", f"{API}/rigs/{BIG_ID}/build", None, "rig_id"),
        ("POST", f"{API}/rigs/{BIG_ID}/calibrate", cal, "rig_id"),
        ("GET", f"{API}/rigs?offset={BIG_ID}", None, "offset"),
        ("POST", f"{API}/rigs", _seg(doc, elements=math.nan), "segments[1].elements"),
        ("POST", f"{API}/rigs", _seg(doc, elements=math.inf), "segments[1].elements"),
        ("POST", f"{API}/rigs", _seg(doc, length_m=OVER_FLOAT), "segments[1].length_m"),
        ("POST", f"{API}/rigs", {**doc, "mode_criterion": {"base_parts": None}}, "mode_criterion.base_parts"),
        ("POST", f"{API}/rigs", {**doc, "mode_criterion": {"tool_parts": 3}}, "mode_criterion.tool_parts"),
        ("POST", f"{API}/rigs", _seg(doc, part="bo\x00dy"), "segments"),
        ("POST", f"{API}/rigs/{rig}/calibrate", {**cal, "targets": {"natural_frequencies_rad_s": [-BIG_ID - 1]}},
         "targets.natural_frequencies_rad_s[0]"),
        ("POST", f"{API}/rigs/{rig}/calibrate", {**cal, "targets": {"natural_frequencies_rad_s": [1e-300]}},
         "targets.natural_frequencies_rad_s[0]"),
        ("POST", f"{API}/rigs/{rig}/calibrate", {**cal, "targets": {"mode_shape_points": [
            {"mode": 1, "position": {"node": None}, "value": 0.5}]}}, "targets.mode_shape_points[0].position.node"),
        ("POST", f"{API}/rigs/{rig}/calibrate", {**cal, "parameters": [
            {"path": "materials.al.E_Pa", "lower": 6e10, "upper": OVER_FLOAT}]}, "parameters[0].upper"),
        ("POST", f"{API}/rigs/{rig}/calibrate", {**cal, "regularisation": 1e308}, "regularisation"),
        ("POST", f"{API}/rigs/{rig}/calibrate", {**cal, "regularisation": 0.1, "parameters": [
            {"path": "materials.al.E_Pa", "lower": 6e10, "upper": 1e308}]}, "parameters[0].upper"),
        ("POST", f"{API}/models/{w['integrator']}/reduce", {"method": "modal", "band_rad_s": 1e-320}, "band_rad_s"),
        ("POST", f"{API}/models/{w['integrator']}/reduce", {"method": "modal", "radius_rad_s": 1e-320},
         "radius_rad_s"),
        ("POST", f"{API}/models/{w['osc']}/reduce", {"name": "r\x00"}, "name"),
        ("POST", f"{API}/measurements/{BIG_ID}/identify", {"order": 2}, "measurement_id"),
        ("POST", f"{API}/measurements/{BIG_ID}/compare", {"model_ids": [w["osc"]]}, "measurement_id"),
        ("POST", f"{API}/measurements/{meas}/compare", {"model_ids": [w["osc"], BIG_ID]}, "model_ids[1]"),
        ("POST", f"{API}/measurements/{meas}/compare", {"model_ids": [-BIG_ID - 1]}, "model_ids[0]"),
        ("POST", f"{API}/measurements/{meas}/identify", {"order": 2, "n_averages": 1e-320}, "n_averages"),
        ("POST", f"{API}/measurements/{meas}/identify", {"order": 2, "name": "m\x00"}, "name"),
    ]
    before = _row_counts(client)
    for method, url, body, field in cases:
        r = client.request(method, url, content=json.dumps(body, allow_nan=True),
                           headers={"content-type": "application/json"})
        assert r.status_code == 422, (method, url, body, r.text)
        assert r.json()["field"] == field, (method, url, body, r.text)
    assert _row_counts(client) == before
