"""Generated subjects with known truth for the approval tests (issue 12).

The model is the identified 4-state model of eq. (5.20) in mm, N, s (inputs u, w;
outputs y_a, y_t, dy_a, dy_t). "Measurements" are its displacement responses evaluated
by python-control (an independent evaluator), optionally delayed by ``exp(-j w tau)``,
with complex Gaussian noise of 1 % of |G| plus 0.2 % of the channel peak and the matching
std column. Variants: the tool mode moved by a factor (eigenvalue replaced in the
eigendecomposition, so the truth is exact), an unstable model, and static controllers
``u = K y`` with known closed-loop poles ``eig(A + B_u K C)``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import control
import numpy as np

from tests.helpers import published_models

OUTPUTS = ["y_a", "y_t", "dy_a", "dy_t"]
INPUTS = ["u", "w"]
UNITS = {"length": "mm", "force": "N", "time": "s"}
CHANNELS = (("y_a", "u"), ("y_a", "w"), ("y_t", "u"), ("y_t", "w"))
#: Few frequencies keep each diagnosis to a fraction of a second.
OMEGA = np.geomspace(100.0, 2000.0, 120)


def matrices() -> tuple[np.ndarray, np.ndarray]:
    d = published_models()["eq_5_20_identified"]
    return np.array(d["A"], dtype=float), np.column_stack([d["B_u"], d["B_w"]])


def model_doc(A: np.ndarray | None = None, name: str = "eq-5.20", units: dict[str, str] | None = None) -> dict[str, Any]:
    A0, B = matrices()
    A = A0 if A is None else A
    return {"name": name, "A": A.tolist(), "B": B.tolist(), "C": np.eye(4).tolist(), "inputs": INPUTS,
            "outputs": OUTPUTS, "units": dict(units or UNITS)}


def tool_pole(A: np.ndarray) -> complex:
    lam = np.linalg.eigvals(A)
    return complex(max((p for p in lam if p.imag > 0), key=abs))


def shifted_tool_mode(factor: float) -> np.ndarray:
    """A with the tool mode's pole pair multiplied by ``factor`` (frequency times factor, same zeta)."""
    A, _ = matrices()
    lam, V = np.linalg.eig(A)
    k = int(np.argmax(np.where(lam.imag > 0, np.abs(lam), -1)))
    j = int(np.argmin(np.abs(lam - np.conj(lam[k]))))
    lam2 = lam.copy()
    lam2[k] *= factor
    lam2[j] = np.conj(lam2[k])
    A2 = V @ np.diag(lam2) @ np.linalg.inv(V)
    assert np.max(np.abs(A2.imag)) < 1e-9 * np.max(np.abs(A2))
    return np.real(A2)


def unstable_A() -> np.ndarray:
    """A whose tool mode has negative damping (its pole mirrored into the right half-plane)."""
    A, _ = matrices()
    lam, V = np.linalg.eig(A)
    k = int(np.argmax(np.where(lam.imag > 0, np.abs(lam), -1)))
    j = int(np.argmin(np.abs(lam - np.conj(lam[k]))))
    lam2 = lam.copy()
    lam2[k] = complex(-lam[k].real, lam[k].imag)
    lam2[j] = np.conj(lam2[k])
    return np.real(V @ np.diag(lam2) @ np.linalg.inv(V))


def measurement_rows(A: np.ndarray | None = None, delay_s: float = 0.0, seed: int = 1, scale: float = 1.0,
                     omega: np.ndarray = OMEGA) -> list[str]:
    """CSV lines (header first) of the measured displacement channels, with a std column."""
    A0, B = matrices()
    A = A0 if A is None else A
    g = np.asarray(control.ss(A, B, np.eye(4), np.zeros((4, 2)))(1j * omega)).reshape(4, 2, -1)
    rng = np.random.default_rng(seed)
    rows = ["omega_rad_s,output,input,real,imag,std"]
    for o, i in CHANNELS:
        G = g[OUTPUTS.index(o), INPUTS.index(i)] * np.exp(-1j * omega * delay_s) * scale
        sd = 0.01 * np.abs(G) + 0.002 * np.max(np.abs(G))
        G = G + sd / np.sqrt(2) * (rng.standard_normal(G.size) + 1j * rng.standard_normal(G.size))
        rows += [f"{w:.12g},{o},{i},{x.real:.12g},{x.imag:.12g},{s:.8g}" for w, x, s in zip(omega, G, sd, strict=True)]
    return rows


def controller_doc(gain_dy_a: float) -> dict[str, Any]:
    """u = gain * dy_a (negative gain: extra derivative feedback, damping)."""
    return {"controller": {"K": [[0.0, 0.0, gain_dy_a, 0.0]], "inputs": OUTPUTS, "outputs": ["u"]}, "verified": True}


def closed_loop_max_real(gain_dy_a: float) -> float:
    A, B = matrices()
    K = np.array([[0.0, 0.0, gain_dy_a, 0.0]])
    return float(np.max(np.linalg.eigvals(A + B[:, [0]] @ K @ np.eye(4)).real))


def write_subject(directory: Path, *, delay_s: float = 0.0, A: np.ndarray | None = None,
                  baseline_A: np.ndarray | None = None, gain: float | None = -10.0, scale: float = 1.0) -> None:
    """model.json, sweep.csv, baseline.json and controller.json in ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "model.json").write_text(json.dumps(model_doc(A)))
    (directory / "baseline.json").write_text(json.dumps(model_doc(baseline_A, name="approved")))
    (directory / "sweep.csv").write_text("\n".join(measurement_rows(delay_s=delay_s, scale=scale)) + "\n")
    if gain is not None:
        (directory / "controller.json").write_text(json.dumps(controller_doc(gain)))


# --------------------------------------------------------------------------- policies

#: The checks of the issue's example policy, on the generated subject (all pass on it).
BASE_CHECKS: list[dict[str, Any]] = [
    {"kind": "stable"},
    {"kind": "fit", "max_nrmse": 0.05},
    {"kind": "diagnosis", "allow": ["time_delay"]},
    {"kind": "b_max", "output": "y_t", "input": "w", "min": 180.0},
    {"kind": "damping", "mode": "tool", "min_zeta": 0.01},
    {"kind": "baseline", "max_b_max_drop": 0.05, "max_frequency_shift": 0.02},
    {"kind": "controller", "max_peak_effort": 2.0, "min_b_max": 300.0},
]


def base_policy(local: bool = True) -> dict[str, Any]:
    subject: dict[str, Any] = {"model": "model.json", "measurement": "sweep.csv",
                               "measurement_units": {"length": "mm", "force": "N"},
                               "controller": "controller.json", "baseline": "baseline.json"}
    return {"name": "seed rig tool model", "subject": subject if local else {},
            "check": json.loads(json.dumps(BASE_CHECKS))}


def _set(path: list[Any], value: Any) -> Any:
    def f(doc: dict[str, Any]) -> None:
        node: Any = doc
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
    return f


def _drop(path: list[Any]) -> Any:
    def f(doc: dict[str, Any]) -> None:
        node: Any = doc
        for key in path[:-1]:
            node = node[key]
        del node[path[-1]]
    return f


def _no_measurement(doc: dict[str, Any]) -> None:
    doc["subject"].pop("measurement", None)
    doc["subject"].pop("measurement_units", None)


#: (id, mutation of base_policy(), the path the refusal must name, applies to the API too)
BAD_POLICIES: list[tuple[str, Any, str, bool]] = [
    ("unknown kind", _set(["check", 0, "kind"], "stabel"), "check[0].kind", True),
    ("misspelt key", _set(["check", 3, "mni"], 180.0), "check[3].mni", True),
    ("negative limit", _set(["check", 3, "min"], -180.0), "check[3].min", True),
    ("wrong type", _set(["check", 1, "max_nrmse"], "0.05"), "check[1].max_nrmse", True),
    ("boolean as number", _set(["check", 6, "max_peak_effort"], True), "check[6].max_peak_effort", True),
    ("unknown output", _set(["check", 3, "output"], "y_x"), "check[3].output", True),
    ("unknown input", _set(["check", 6, "input"], "f"), "check[6].input", True),
    ("unknown per-channel channel", _set(["check", 1, "per_channel"], {"y_t/v": 0.08}), 'check[1].per_channel."y_t/v"', True),
    ("missing limit", _drop(["check", 3, "min"]), "check[3].min", True),
    ("unknown effect", _set(["check", 2, "allow"], ["time_delya"]), "check[2].allow[0]", True),
    ("unknown mode", _set(["check", 4, "mode"], "spindle"), "check[4].mode", True),
    # (a plain model's pitching mode is named by the participation rule since issue 17: not a bad policy)
    ("mode and omega both", _set(["check", 4, "omega_rad_s"], 546.0), "check[4].mode", True),
    ("zeta of 1 or more", _set(["check", 4, "min_zeta"], 1.5), "check[4].min_zeta", True),
    ("unknown top-level key", _set(["nmae"], "x"), "nmae", True),
    ("missing name", _drop(["name"]), "name", True),
    ("no checks", _set(["check"], []), "check", True),
    ("unit not recognised", _set(["subject", "measurement_units", "length"], "inch"), "subject.measurement_units.length", False),
    ("unit kind not recognised", _set(["subject", "measurement_units", "lenght"], "mm"), "subject.measurement_units.lenght", False),
    ("fit without a measurement", _no_measurement, "check[1].kind", False),
    ("CSV without units", _drop(["subject", "measurement_units"]), "subject.measurement_units", False),
    ("missing model file", _set(["subject", "model"], "nope.json"), "subject.model", False),
    ("missing measurement file", _set(["subject", "measurement"], "nope.csv"), "subject.measurement", False),
    ("id without a server", _set(["subject", "controller_id"], 2), "subject.controller_id", False),
    ("unknown subject key", _set(["subject", "modle"], "model.json"), "subject.modle", False),
]


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def _toml_key(k: str) -> str:
    return k if k.replace("_", "").isalnum() else json.dumps(k)


def to_toml(doc: dict[str, Any]) -> str:
    """A small TOML writer for the policies above (top-level scalars, [subject], [[check]])."""
    lines = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in doc.items()
             if not isinstance(v, (dict, list)) or v == []]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{_toml_key(a)} = {_toml_value(b)}" for a, b in v.items()]
    checks = doc.get("check")
    if isinstance(checks, list):
        for c in checks:
            lines += ["", "[[check]]"] + [f"{_toml_key(a)} = {_toml_value(b)}" for a, b in c.items()]
    return "\n".join(lines) + "\n"
