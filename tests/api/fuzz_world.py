"""A small stored world for fuzzing a live server: every kind of object the API has, with its ids.

:func:`store_world` posts, through HTTP, two small models (an oscillator from the cutting
force ``w`` and a control input ``u`` to ``y_t``, and a one-state lag), a measurement of
the oscillator, a 10-element rig and its built model, an LQR controller, a stored
stability analysis, a reduction, a session with a share link, an approval, a finished job
and a read token. :func:`world_ids` gives the ids by parameter name (``model_id``,
``rig_id``...) for the fuzzer's dictionaries, so generated requests reach the success paths
(the ids a random integer hits are never there).
"""

from __future__ import annotations

import time
from typing import Any

import httpx
import numpy as np

from tests.helpers import small_rig_doc

API = "/api/v1"

#: A lightly damped tool mode at 546 rad/s, driven by the cutting force w and the actuator u, both
#: states measured (position y_t and velocity dy_t: LQR needs the state).
OSC: dict[str, Any] = {
    "name": "fuzz-osc", "A": [[0.0, 1.0], [-298116.0, -15.8]], "B": [[0.0, 0.0], [1.0, 0.5]],
    "C": [[1.0, 0.0], [0.0, 1.0]], "inputs": ["w", "u"], "outputs": ["y_t", "dy_t"],
    "units": {"length": "mm", "force": "N", "time": "s"},
}
LAG: dict[str, Any] = {"name": "fuzz-lag", "A": [[-100.0]], "B": [[1.0]], "C": [[1.0]], "inputs": ["w"],
                       "outputs": ["y_t"]}


def _measurement(points: int = 40) -> dict[str, Any]:
    """The oscillator's w -> y_t response on 100..2000 rad/s (the closed form, a little ripple)."""
    A, B, C = (np.array(OSC[k]) for k in ("A", "B", "C"))
    omega = np.geomspace(100.0, 2000.0, points)
    g = np.array([(C @ np.linalg.solve(1j * w * np.eye(2) - A, B))[0, 0] for w in omega])  # y_t / w
    g = g * (1 + 0.01 * np.cos(np.arange(points)))
    return {"name": "fuzz-frf", "omega_rad_s": omega.tolist(), "units": OSC["units"], "channels": [
        {"output": "y_t", "input": "w", "real": g.real.tolist(), "imag": g.imag.tolist(),
         "coherence": [0.99] * points}]}


def _ok(r: httpx.Response) -> dict[str, Any]:
    assert r.status_code in (200, 201, 202), (r.request.method, str(r.request.url), r.status_code, r.text)
    body: dict[str, Any] = r.json()
    return body


def _policy() -> dict[str, Any]:
    return {"name": "fuzz-policy", "check": [{"kind": "stable"}]}


LQR = {"method": "lqr", "roles": {"control": "u", "disturbance": ["w"], "performance": ["y_t"],
                                  "measured": ["y_t", "dy_t"]}}


def _wait_for_job(c: httpx.Client, job_id: int) -> None:
    deadline = time.monotonic() + 120
    while _ok(c.get(f"/jobs/{job_id}"))["status"] not in ("done", "failed", "cancelled", "interrupted"):
        assert time.monotonic() < deadline, "the seed job did not finish in 120 s"
        time.sleep(0.5)


def store_world(base_url: str) -> dict[str, Any]:
    """Store the world on the server at ``base_url``; its ids by role.

    The spares the DELETE operations may remove are stored *first*: the fuzzer's boundary
    values for an id are 1 and 2, so those ids go to spares and the world keeps working.
    """
    w: dict[str, Any] = {}
    with httpx.Client(base_url=base_url + API, timeout=120) as c:
        w["osc"] = _ok(c.post("/models", json=OSC))["id"]
        w["lag"] = _ok(c.post("/models", json=LAG))["id"]
        w["spare_model"] = [_ok(c.post("/models", json={**LAG, "name": f"fuzz-spare-{k}"}))["id"] for k in (1, 2)]
        w["spare_meas"] = [_ok(c.post("/measurements", json={**_measurement(), "name": f"fuzz-spare-{k}"}))["id"]
                           for k in (1, 2)]
        w["meas"] = _ok(c.post("/measurements", json=_measurement()))["id"]
        w["spare_controller"] = [_ok(c.post(f"/models/{w['osc']}/synthesize", json={**LQR, "name": f"spare-{k}"}))[
            "controller_id"] for k in (1, 2)]
        w["controller"] = _ok(c.post(f"/models/{w['osc']}/synthesize", json=LQR))["controller_id"]
        w["spare_session"] = [_ok(c.post("/sessions", json={"name": f"fuzz-spare-{k}", "state": {
            "page": "model", "model_id": w["lag"]}}))["id"] for k in (1, 2)]
        w["session"] = _ok(c.post("/sessions", json={"name": "fuzz-session", "state": {
            "page": "model", "model_id": w["osc"]}}))["id"]
        w["spare_token"] = [_ok(c.post("/tokens", json={"name": f"fuzz-spare-{k}", "scope": "read"}))["id"]
                            for k in (1, 2)]
        share = _ok(c.post(f"/sessions/{w['session']}/share"))
        w["share"], w["share_token"] = share["id"], share["token"]
        w["spare_share"] = [_ok(c.post(f"/sessions/{w['session']}/share"))["id"]]
        w["token"] = _ok(c.post("/tokens", json={"name": "fuzz-read", "scope": "read"}))["id"]
        w["rig"] = _ok(c.post("/rigs", json=small_rig_doc(name="fuzz-rig")))["id"]
        w["fe"] = _ok(c.post(f"/rigs/{w['rig']}/build"))["model_id"]
        for body in ({"envelope_points": 100}, {"envelope_points": 200}, {}):
            _ok(c.post(f"/models/{w['osc']}/stability", json=body))
        analyses = sorted(a["id"] for a in _ok(c.get("/analyses"))["items"])
        w["spare_analysis"], w["analysis"] = analyses[:2], analyses[2]
        w["reduced"] = _ok(c.post(f"/models/{w['fe']}/reduce", json={"radius_rad_s": 5000.0}))["model"]["id"]
        w["approval"] = _ok(c.post("/approvals", json={"model_id": w["osc"], "policy": _policy()}))["id"]
        w["job"] = _ok(c.post("/jobs", json={"kind": "milling_chart", "params": {
            "model_id": w["osc"], "milling": {"teeth": 2, "K_t_N_per_mm2": 600.0, "K_r": 0.3, "radial_immersion": 0.5},
            "spindle_speed_rpm": [3000.0, 9000.0], "points": 5}}))["id"]
        _wait_for_job(c, w["job"])
    return w


def world_ids(w: dict[str, Any]) -> dict[str, list[Any]]:
    """The stored ids for each id parameter of the API (path, query and body names)."""
    return {
        "model_id": [w["osc"], w["lag"], w["fe"], w["reduced"]],
        "baseline_model_id": [w["osc"], w["lag"]],
        "measurement_id": [w["meas"]],
        "rig_id": [w["rig"]],
        "controller_id": [w["controller"]],
        "analysis_id": [w["analysis"]],
        "session_id": [w["session"]],
        "share_id": [w["share"]],
        "approval_id": [w["approval"]],
        "job_id": [w["job"]],
        "token_id": [w["token"]],
        "token": [w["share_token"]],
    }


#: The DELETE operations and the spare each may delete (operation id -> (parameter, world key)).
SPARES: dict[str, tuple[str, str]] = {
    "models_delete": ("model_id", "spare_model"),
    "measurements_delete": ("measurement_id", "spare_meas"),
    "analyses_delete": ("analysis_id", "spare_analysis"),
    "synthesis_delete_controller": ("controller_id", "spare_controller"),
    "sessions_delete_session": ("session_id", "spare_session"),
    "sessions_revoke_share": ("share_id", "spare_share"),
    "tokens_revoke_token": ("token_id", "spare_token"),
}
