"""Run an approval policy's checks on a model, its measurement, controller and baseline.

Each check kind is one function of the engine's own analyses (docs/approval.md gives
the exact computation of each):

* ``stable``: eigenvalues of A (:meth:`StateSpace.poles`), and with a controller those
  of the closed loop (:func:`app.engine.synthesis.verify.closed_loop`);
* ``fit``: NRMSE of the model against the measurement on the shared channels
  (:func:`app.engine.identification.compare.compare`), in the measurement's units;
* ``diagnosis``: :func:`app.engine.diagnose.diagnose` with every effect kind;
* ``b_max``: :func:`app.engine.stability.bmax.b_max` of one channel;
* ``damping``: the damping ratio of a named mode (:func:`app.engine.approval.modes.find_mode`);
* ``baseline``: b_max and the modes' natural frequencies against the baseline model;
* ``controller``: the closed loop of the model and the controller, formed afresh:
  stability, b_max and the peak control effort ``||T_{u,w}||_inf``
  (:func:`app.engine.synthesis.design.cutting_metrics`).

A check that cannot be computed (b_max of an unstable model, say) fails with the
reason; input that cannot be run at all (an unknown channel) is refused by :func:`bind`
with the policy path before any check runs.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.engine import ENGINE_VERSION
from app.engine.approval.modes import find_mode, oscillatory_poles
from app.engine.approval.policy import CheckSpec, Policy, PolicyError, require_subject
from app.engine.core.errors import EngineError, InvalidParameterError
from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import (
    LENGTH_UNITS,
    StateSpace,
    response_unit_factor,
    validate_units,
)
from app.engine.synthesis.verify import Controller

#: The approval verdicts.
APPROVED, REJECTED = "approved", "rejected"


# --------------------------------------------------------------------------- the subject


@dataclass(frozen=True)
class ControllerSpec:
    """A stored or designed controller: ``u = Ck xk + Dk y`` on named channels.

    ``inputs`` are the model outputs it measures (y), ``outputs`` the model inputs it
    drives (u); ``verified`` is the design report's flag when the document has one.
    """

    controller: Controller
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    verified: bool | None = None

    @classmethod
    def from_dict(cls, doc: Any, field: str = "subject.controller") -> ControllerSpec:
        """Read ``GET /api/v1/controllers/{id}``, ``hilstab synthesize --json`` or the bare
        ``{"K" | "A","B","C","D", "inputs", "outputs"}``.

        Raises
        ------
        PolicyError
            A document that is not a controller (``field`` names the subject entry).
        """
        if not isinstance(doc, Mapping):
            raise PolicyError(field, "a controller file holds a JSON object")
        verified: bool | None = None
        body: Any = doc
        if "controller" in doc:
            body = doc["controller"]
            v = doc.get("verified", (doc.get("result") or {}).get("verified") if isinstance(doc.get("result"), Mapping) else None)
            verified = bool(v) if isinstance(v, bool) else None
        if not isinstance(body, Mapping) or "inputs" not in body or "outputs" not in body:
            raise PolicyError(field, "not a controller: expected K (or A, B, C, D) with inputs and outputs")
        ins, outs = body["inputs"], body["outputs"]
        if not (isinstance(ins, list) and isinstance(outs, list) and all(isinstance(x, str) for x in ins + outs)):
            raise PolicyError(field, "controller inputs and outputs must be lists of channel names")
        ny, nu = len(ins), len(outs)
        try:
            if "K" in body:
                K = np.array(body["K"], dtype=np.float64).reshape(nu, ny)
                ctrl = Controller.static(K)
            else:
                Ak = np.array(body["A"], dtype=np.float64)
                nk = Ak.shape[0] if Ak.ndim == 2 else -1
                Ak = Ak.reshape(nk, nk)
                ctrl = Controller(Ak, np.array(body["B"], dtype=np.float64).reshape(nk, ny),
                                  np.array(body["C"], dtype=np.float64).reshape(nu, nk),
                                  np.array(body["D"], dtype=np.float64).reshape(nu, ny))
        except (KeyError, TypeError, ValueError) as exc:
            raise PolicyError(field, f"controller matrices do not fit its {ny} inputs and {nu} outputs ({exc})") from None
        for name, arr in (("A", ctrl.Ak), ("B", ctrl.Bk), ("C", ctrl.Ck), ("D", ctrl.Dk)):
            if not np.all(np.isfinite(arr)):
                raise PolicyError(field, f"controller {name} has non-finite entries")
        return cls(ctrl, tuple(ins), tuple(outs), verified)


@dataclass(frozen=True)
class Subject:
    """What a policy judges, loaded.

    Attributes
    ----------
    model
        The model.
    measurement
        One FrequencyData per excitation level (units set), or None.
    controller, baseline
        Or None.
    model_meta, baseline_meta
        Stored metadata (a rig build's ``tool_mode_index``), for mode names.
    description
        How the subject was named (files or ids), echoed in the report.
    units_source
        Where the measurement's units came from (``"declared in the policy"``...).
    """

    model: StateSpace
    measurement: Sequence[FrequencyData] | None = None
    controller: ControllerSpec | None = None
    baseline: StateSpace | None = None
    model_meta: Mapping[str, Any] = field(default_factory=dict)
    baseline_meta: Mapping[str, Any] = field(default_factory=dict)
    description: Mapping[str, Any] = field(default_factory=dict)
    units_source: str = "declared in the policy"


def measurement_units(declared: Mapping[str, str] | None, stored: Mapping[str, str] | None,
                      carries_units: bool) -> tuple[dict[str, str], str]:
    """The units of a measurement and where they came from; never guessed.

    Parameters
    ----------
    declared
        ``subject.measurement_units`` of the policy, or None.
    stored
        The units the measurement carries (a stored measurement, a JSON file), or None.
    carries_units
        False for a CSV file (it has no units column).

    Raises
    ------
    PolicyError
        A CSV without declared units, or declared units that contradict the stored ones
        (``field="subject.measurement_units"``).
    """
    if not carries_units:
        if declared is None:
            raise PolicyError("subject.measurement_units", "a CSV carries no units: declare them, e.g. "
                              'measurement_units = { length = "mm", force = "N" }')
        return validate_units(declared), "declared in the policy (a CSV carries none)"
    have = validate_units(stored)
    if declared is not None:
        want = validate_units(declared)
        if want != have:
            raise PolicyError("subject.measurement_units", f"declares {want} but the measurement is stored in {have}")
        return have, "stored with the measurement, as declared in the policy"
    return have, "stored with the measurement"


def _channel_key(o: str, i: str) -> str:
    return f"{o}/{i}"


def bind(policy: Policy, subject: Subject) -> None:
    """Check that every check can run on this subject: channels, modes, controller wiring.

    Runs before any check is computed, so a policy that names a channel the model does
    not have is refused as a whole (exit 2, 422), with the path.

    Raises
    ------
    PolicyError
        ``check[k].output``, ``check[k].per_channel."y_t/w"``, ``check[k].mode``,
        ``subject.controller``, ``subject.measurement``... naming what is missing.
    """
    sys = subject.model
    require_subject(policy.checks, {"measurement": subject.measurement is not None,
                                    "baseline": subject.baseline is not None,
                                    "controller": subject.controller is not None})
    if subject.measurement is not None:
        fd0 = subject.measurement[0]
        if not any(o in sys.outputs and i in sys.inputs for o, i in fd0.channels):
            raise PolicyError("subject.measurement", f"shares no channel with the model (measured "
                              f"{[_channel_key(*c) for c in fd0.channels]}, model outputs {list(sys.outputs)}, "
                              f"inputs {list(sys.inputs)})")
    if subject.controller is not None:
        c = subject.controller
        for y in c.inputs:
            if y not in sys.outputs:
                raise PolicyError("subject.controller", f"the controller measures {y!r}, which is not a model output "
                                  f"{list(sys.outputs)}")
        for u in c.outputs:
            if u not in sys.inputs:
                raise PolicyError("subject.controller", f"the controller drives {u!r}, which is not a model input "
                                  f"{list(sys.inputs)}")
    for chk in policy.checks:
        p = chk.params
        if "output" in p and chk.kind != "damping":
            models = [("model", sys)] + ([("baseline", subject.baseline)] if chk.kind == "baseline" and subject.baseline else [])
            for what, m in models:
                if p["output"] not in m.outputs:
                    raise PolicyError(f"{chk.path}.output", f"unknown channel: the {what} has no output {p['output']!r}; "
                                      f"its outputs are {list(m.outputs)}")
                if p["input"] not in m.inputs:
                    raise PolicyError(f"{chk.path}.input", f"unknown channel: the {what} has no input {p['input']!r}; "
                                      f"its inputs are {list(m.inputs)}")
        if chk.kind == "controller" and subject.controller is not None and p["input"] in subject.controller.outputs:
            raise PolicyError(f"{chk.path}.input", f"{p['input']!r} is the controller's own output; the cutting "
                              "force must be another model input")
        if chk.kind == "fit" and "per_channel" in p and subject.measurement is not None:
            chans = {_channel_key(o, i) for o, i in subject.measurement[0].channels
                     if o in sys.outputs and i in sys.inputs}
            for key in p["per_channel"]:
                if key not in chans:
                    raise PolicyError(f'{chk.path}.per_channel."{key}"', f"unknown channel; the model and the "
                                      f"measurement share {sorted(chans)}")
        if chk.kind == "damping" and "mode" in p:
            try:
                find_mode(sys, p["mode"], meta=subject.model_meta, output=p["output"], input=p["input"])
            except EngineError as exc:
                where = exc.field if exc.field in ("output", "input") else "mode"
                raise PolicyError(f"{chk.path}.{where}", exc.detail) from None


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class CheckResult:
    """The outcome of one check (``to_dict`` is the report's ``checks[k]``)."""

    index: int
    kind: str
    name: str
    passed: bool
    value: Any
    limit: Any
    unit: str | None
    detail: str
    evidence: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return json_ready({
            "kind": self.kind, "name": self.name, "passed": self.passed, "value": self.value, "limit": self.limit,
            "unit": self.unit, "detail": self.detail, "evidence": self.evidence,
        })


@dataclass(frozen=True)
class ApprovalResult:
    """A policy's verdict: approved when every check passed."""

    policy: str
    policy_sha256: str
    checks: tuple[CheckResult, ...]
    subject: dict[str, Any]
    duration_s: float

    @property
    def verdict(self) -> str:
        return APPROVED if all(c.passed for c in self.checks) else REJECTED

    def to_dict(self) -> dict[str, Any]:
        """The ``hilstab approve --json`` contract (the API adds the stored fields)."""
        return {
            "verdict": self.verdict, "policy": self.policy, "policy_sha256": self.policy_sha256,
            "checks": [c.to_dict() for c in self.checks], "subject": json_ready(self.subject),
            "engine_version": ENGINE_VERSION,
        }


def json_ready(value: Any) -> Any:
    """Plain JSON types: numpy scalars to Python, NaN and inf to None."""
    if isinstance(value, Mapping):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        f = float(value)
        return f if math.isfinite(f) else None
    return value


# --------------------------------------------------------------------------- the check kinds


def _units_text(u: Mapping[str, str]) -> str:
    return f"{u.get('length', 'm')}/{u.get('force', 'N')}"


def units_consistency(model: StateSpace, fd: FrequencyData, source: str) -> tuple[str, float]:
    """Say how model and measurement units meet: the note for the detail and the factor.

    The model's response is multiplied by
    :func:`app.engine.core.statespace.response_unit_factor` (displacement per force in
    the model's units to the measurement's) before any comparison.
    """
    f = response_unit_factor(model.units, fd.units)
    mu, du = _units_text(model.units), _units_text(fd.units)
    if mu == du:
        return f"units: model and measurement both in {mu} (measurement units {source})", f
    return (f"units: model in {mu}, measurement in {du} (measurement units {source}); the model's response is "
            f"scaled by {f:g} before comparing"), f


def _units_hint(model_resp: np.ndarray, fd: FrequencyData) -> str:
    """A warning when data and model differ by a power of 1000: the declared units may be wrong."""
    ok = np.all(np.isfinite(model_resp), axis=1)
    if not np.any(ok):
        return ""
    ratio = float(np.median(np.abs(fd.response[ok]))) / max(float(np.median(np.abs(model_resp[ok]))), 1e-300)
    if ratio <= 0:
        return ""
    e = math.log10(ratio)
    k = round(e / 3.0)
    if k != 0 and abs(e - 3 * k) < 0.3:
        names = {v: u for u, v in LENGTH_UNITS.items()}
        return (f"; the measurement is about 1e{3 * k:d} times the model: are subject.measurement_units right? "
                f"(lengths: {', '.join(sorted(names.values()))})")
    return ""


def _check_stable(chk: CheckSpec, s: Subject) -> tuple[bool, Any, Any, str | None, str, dict[str, Any]]:
    p = s.model.poles()
    worst = float(np.max(p.real))
    parts = [f"model: largest Re p = {worst:.6g} 1/s ({s.model.n_states} poles)"]
    ev: dict[str, Any] = {"model_max_real_part": worst}
    value = worst
    if s.controller is not None:
        lam = _closed_loop_poles(chk, s)
        w2 = float(np.max(lam.real)) if lam.size else -math.inf
        parts.append(f"closed loop with the controller: largest Re p = {w2:.6g} 1/s")
        ev["closed_loop_max_real_part"] = w2
        value = max(value, w2)
    passed = value < 0
    if not passed:
        bad = p[p.real >= 0] if worst >= 0 else np.array([])
        if bad.size:
            parts.append("unstable model poles " + ", ".join(f"{complex(x):.4g}" for x in bad[:4]))
    return passed, value, 0.0, "1/s", "; ".join(parts), ev


def _cut_plant(s: Subject, output: str, input: str) -> Any:
    from app.engine.synthesis.plant import from_model

    assert s.controller is not None
    c = s.controller
    roles = {"control": list(c.outputs), "disturbance": [input], "performance": [output],
             "measured": list(c.inputs), "cutting_output": output, "cutting_input": input}
    return from_model(s.model, roles)


def _closed_loop_poles(chk: CheckSpec, s: Subject) -> np.ndarray:
    """Poles of the model with the controller on its named channels (u = Ck xk + Dk y).

    Formed from the model directly: stability needs no cutting channel, so a model whose
    only input is the control input is judged too. D_yu != 0 is handled (the loop must be
    well posed: I - Dk D_yu invertible).
    """
    from app.engine.synthesis.verify import eigvals

    assert s.controller is not None
    m, K = s.model, s.controller.controller
    ui = [m.input_index(u) for u in s.controller.outputs]
    yi = [m.output_index(y) for y in s.controller.inputs]
    Bu, Cy, Dyu = m.B[:, ui], m.C[yi, :], m.D[np.ix_(yi, ui)]
    M = np.eye(len(ui)) - K.Dk @ Dyu
    if np.linalg.cond(M) > 1e12:
        raise InvalidParameterError("the loop is ill-posed: I - Dk D_yu is singular", field="subject.controller")
    Ux = np.linalg.solve(M, K.Dk @ Cy)  # u = Ux x + Uk xk
    Uk = np.linalg.solve(M, K.Ck)
    A = np.block([[m.A + Bu @ Ux, Bu @ Uk], [K.Bk @ (Cy + Dyu @ Ux), K.Ak + K.Bk @ Dyu @ Uk]])
    return eigvals(A)


def _check_fit(chk: CheckSpec, s: Subject) -> tuple[bool, Any, Any, str | None, str, dict[str, Any]]:
    from app.engine.identification.compare import compare

    assert s.measurement is not None
    p = chk.params
    note, _ = units_consistency(s.model, s.measurement[0], s.units_source)
    worst_overall = -math.inf
    per: dict[str, float] = {}
    hint = ""
    for fd in s.measurement:
        res = compare(fd, [s.model], names=["model"])
        fit = res.fits[0]
        worst_overall = max(worst_overall, fit.nrmse)
        for cf in fit.per_channel:
            key = _channel_key(cf.output, cf.input)
            per[key] = max(per.get(key, -math.inf), cf.nrmse)
        hint = hint or _units_hint(_model_on(s.model, fd), fd)
    worst_key = max(per, key=lambda k: per[k])
    failures = []
    if "max_nrmse" in p and not worst_overall <= p["max_nrmse"]:
        failures.append(f"overall NRMSE {worst_overall:.4g} > {p['max_nrmse']:g}")
    for key, lim in p.get("per_channel", {}).items():
        if not per[key] <= lim:
            failures.append(f"{key} NRMSE {per[key]:.4g} > {lim:g}")
    levels = f" (worst of {len(s.measurement)} excitation levels)" if len(s.measurement) > 1 else ""
    detail = (f"NRMSE {worst_overall:.4g} over {len(per)} channel(s){levels}; worst channel {worst_key} "
              f"{per[worst_key]:.4g}")
    if failures:
        detail += "; failed: " + ", ".join(failures)
    detail += "; " + note + hint
    limit: Any = p.get("max_nrmse")
    if "per_channel" in p:
        limit = {"overall": p.get("max_nrmse"), **p["per_channel"]}
    ev = {"per_channel_nrmse": per, "worst_channel": worst_key, "worst_channel_nrmse": per[worst_key]}
    return not failures, worst_overall, limit, "1", detail, ev


def _model_on(sys: StateSpace, fd: FrequencyData) -> np.ndarray:
    from app.engine.identification.fitmetrics import model_response_on

    return model_response_on(sys, fd)


def _check_diagnosis(chk: CheckSpec, s: Subject) -> tuple[bool, Any, Any, str | None, str, dict[str, Any]]:
    from app.engine.diagnose import diagnose

    assert s.measurement is not None
    note, _ = units_consistency(s.model, s.measurement[0], s.units_source)
    allow = list(chk.params["allow"])
    rep = diagnose(s.model, list(s.measurement))
    found = [e["kind"] for e in rep.effects]
    bad = [k for k in found if k not in allow]
    explained = bool(rep.residual_test_after.get("explained"))
    passed = explained and not bad
    effects = [{"kind": e["kind"], "parameters": e["parameters"], "nrmse_after": e["error_after"]["nrmse"]}
               for e in rep.effects]
    named = "; ".join(f"{e['kind']} ({', '.join(f'{k}={_short(v)}' for k, v in e['parameters'].items())})"
                      for e in effects) or "none"
    detail = f"{rep.verdict}; effects found: {named}"
    if bad:
        detail += f"; not allowed: {', '.join(bad)}"
    elif not explained:
        detail += "; the residual after the effects is still more than noise"
    detail += f"; NRMSE before {rep.error_before['nrmse']:.4g}, after {rep.error_after['nrmse']:.4g}, " \
              f"noise level {rep.noise_level:.4g}; {note}"
    if not passed and not found:
        detail += _units_hint(_model_on(s.model, s.measurement[0]), s.measurement[0])
    worst = max(rep.error_before.get("per_channel", []) or [{}], key=lambda c: c.get("nrmse") or 0.0)
    ev = {"verdict": rep.verdict, "effects": effects, "not_allowed": bad, "noise_level": rep.noise_level,
          "nrmse_before": rep.error_before["nrmse"], "nrmse_after": rep.error_after["nrmse"],
          "worst_channel": (f"{worst['output']}/{worst['input']}" if "output" in worst else None)}
    return passed, found, allow, None, detail, ev


def _short(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _check_b_max(chk: CheckSpec, s: Subject) -> tuple[bool, Any, Any, str | None, str, dict[str, Any]]:
    from app.engine.stability.bmax import b_max

    p = chk.params
    r = b_max(s.model, output=p["output"], input=p["input"])
    passed = r.b_max >= p["min"]
    detail = (f"b_max of {p['output']}/{p['input']} = {r.b_max:.6g} {r.b_max_unit} at the chatter frequency "
              f"{r.chatter_frequency_rad_s:.6g} rad/s ({'>=' if passed else '<'} {p['min']:g})")
    return passed, r.b_max, p["min"], r.b_max_unit, detail, {"chatter_frequency_rad_s": r.chatter_frequency_rad_s}


def _check_damping(chk: CheckSpec, s: Subject) -> tuple[bool, Any, Any, str | None, str, dict[str, Any]]:
    p = chk.params
    m = find_mode(s.model, p.get("mode"), p.get("omega_rad_s"), p.get("tolerance", 0.05), s.model_meta,
                  p["output"], p["input"])
    passed = m.zeta >= p["min_zeta"]
    what = f"the {p['mode']} mode" if "mode" in p else "the mode"
    detail = (f"{what} at {m.omega_n_rad_s:.6g} rad/s has zeta {m.zeta:.5g} ({'>=' if passed else '<'} "
              f"{p['min_zeta']:g}); chosen as {m.rule}")
    ev = {"omega_n_rad_s": m.omega_n_rad_s, "pole": [m.pole.real, m.pole.imag], "rule": m.rule}
    return passed, m.zeta, p["min_zeta"], "1", detail, ev


def _check_baseline(chk: CheckSpec, s: Subject) -> tuple[bool, Any, Any, str | None, str, dict[str, Any]]:
    from app.engine.stability.bmax import b_max

    assert s.baseline is not None
    p = chk.params
    value: dict[str, Any] = {}
    limit: dict[str, Any] = {}
    parts, failures = [], []
    ev: dict[str, Any] = {}
    if "max_b_max_drop" in p:
        if s.baseline.units != s.model.units:
            raise InvalidParameterError(f"the baseline is in {s.baseline.units}, the model in {s.model.units}: "
                                        "b_max values are not comparable", field="baseline")
        b0 = b_max(s.baseline, output=p["output"], input=p["input"]).b_max
        b1 = b_max(s.model, output=p["output"], input=p["input"]).b_max
        drop = (b0 - b1) / b0
        value["b_max_drop"] = drop
        limit["max_b_max_drop"] = p["max_b_max_drop"]
        ev.update(b_max_baseline=b0, b_max_model=b1)
        parts.append(f"b_max {b0:.6g} -> {b1:.6g} (relative drop {drop:.4g})")
        if not drop <= p["max_b_max_drop"]:
            failures.append(f"b_max dropped by {drop:.4g} > {p['max_b_max_drop']:g}")
    if "max_frequency_shift" in p:
        base, new = oscillatory_poles(s.baseline), oscillatory_poles(s.model)
        if base.size == 0 or new.size == 0:
            raise InvalidParameterError("the model or the baseline has no oscillatory mode to compare", field="baseline")
        shifts = []
        for k, pb in enumerate(base):
            j = int(np.argmin(np.abs(np.abs(new) - abs(pb))))
            shifts.append((abs(abs(new[j]) - abs(pb)) / abs(pb), k, float(abs(pb)), float(abs(new[j]))))
        worst = max(shifts)
        value["frequency_shift"] = worst[0]
        limit["max_frequency_shift"] = p["max_frequency_shift"]
        ev["modes"] = [{"baseline_omega_rad_s": b, "model_omega_rad_s": n, "relative_shift": r} for r, _, b, n in shifts]
        parts.append(f"largest mode shift {worst[0]:.4g} (mode {worst[1] + 1} of {base.size}: {worst[2]:.6g} -> "
                     f"{worst[3]:.6g} rad/s)")
        if not worst[0] <= p["max_frequency_shift"]:
            failures.append(f"mode {worst[1] + 1} moved by {worst[0]:.4g} > {p['max_frequency_shift']:g}")
    detail = "; ".join(parts) + ("; failed: " + ", ".join(failures) if failures else "")
    return not failures, value, limit, "relative", detail, ev


def _check_controller(chk: CheckSpec, s: Subject) -> tuple[bool, Any, Any, str | None, str, dict[str, Any]]:
    from app.engine.synthesis.design import cutting_metrics
    from app.engine.synthesis.verify import closed_loop, eigvals

    assert s.controller is not None
    p = chk.params
    plant = _cut_plant(s, p["output"], p["input"])
    lam = eigvals(closed_loop(plant, s.controller.controller).A)
    worst = float(np.max(lam.real)) if lam.size else -math.inf
    value: dict[str, Any] = {"stabilising": bool(worst < 0), "max_real_part": worst}
    limit: dict[str, Any] = {"stabilising": True}
    failures = []
    parts = [f"closed loop of the model and the controller ({s.controller.controller.order} states, "
             f"u = {','.join(s.controller.outputs)} from {','.join(s.controller.inputs)}): largest Re p = {worst:.6g} 1/s"]
    if s.controller.verified is False:
        failures.append("the design report says the controller was not verified")
    if worst >= 0:
        failures.append("the closed loop is unstable")
        bad = lam[lam.real >= 0]
        parts.append("unstable poles " + ", ".join(f"{complex(x):.4g}" for x in bad[:4]))
        for key in ("max_peak_effort", "min_b_max"):
            if key in p:
                limit[key] = p[key]
        detail = "; ".join(parts) + "; failed: " + ", ".join(failures)
        return False, value, limit, None, detail, {"verified": s.controller.verified}
    m = cutting_metrics(plant, s.controller.controller)
    unit = m.get("b_max_unit") or f"{s.model.units.get('force', 'N')}/{s.model.units.get('length', 'm')}"
    value["peak_effort"] = m["peak_control_per_cutting_force"]
    value["b_max"] = m["b_max"]
    parts.append(f"peak effort ||T_u,{p['input']}||_inf = {m['peak_control_per_cutting_force']:.5g}; "
                 f"b_max of {p['output']}/{p['input']} = {m['b_max']:.6g} {unit}")
    if "max_peak_effort" in p:
        limit["max_peak_effort"] = p["max_peak_effort"]
        if not m["peak_control_per_cutting_force"] <= p["max_peak_effort"]:
            failures.append(f"peak effort {m['peak_control_per_cutting_force']:.5g} > {p['max_peak_effort']:g}")
    if "min_b_max" in p:
        limit["min_b_max"] = p["min_b_max"]
        if not m["b_max"] >= p["min_b_max"]:
            failures.append(f"b_max {m['b_max']:.6g} < {p['min_b_max']:g}")
    detail = "; ".join(parts) + ("; failed: " + ", ".join(failures) if failures else "")
    ev = {"verified": s.controller.verified, "tool_mode_zeta": m.get("tool_mode_zeta"),
          "tool_mode_frequency_rad_s": m.get("tool_mode_frequency_rad_s")}
    return not failures, value, limit, f"effort: force/force; b_max: {unit}", detail, ev


_KINDS: dict[str, Callable[[CheckSpec, Subject], tuple[bool, Any, Any, str | None, str, dict[str, Any]]]] = {
    "stable": _check_stable, "fit": _check_fit, "diagnosis": _check_diagnosis, "b_max": _check_b_max,
    "damping": _check_damping, "baseline": _check_baseline, "controller": _check_controller,
}

#: Limits of each kind when the check cannot be computed (so the report still shows them).
_LIMIT_KEYS = {"fit": "max_nrmse", "b_max": "min", "damping": "min_zeta", "diagnosis": "allow"}


def run_check(chk: CheckSpec, subject: Subject) -> CheckResult:
    """One check; a computation the engine refuses (an unstable model's b_max) is a failure with its reason."""
    try:
        passed, value, limit, unit, detail, ev = _KINDS[chk.kind](chk, subject)
    except (EngineError, np.linalg.LinAlgError) as exc:
        reason = exc.detail if isinstance(exc, EngineError) else f"numerical failure ({exc})"
        lim = chk.params.get(_LIMIT_KEYS.get(chk.kind, ""), None)
        return CheckResult(chk.index, chk.kind, chk.label, False, None, lim, None, f"could not be computed: {reason}")
    return CheckResult(chk.index, chk.kind, chk.label, bool(passed), value, limit, unit, detail, ev)


def evaluate(policy: Policy, subject: Subject) -> ApprovalResult:
    """Bind the policy to the subject (refusing what cannot run) and run every check.

    Raises
    ------
    PolicyError
        From :func:`bind`, before any check is computed.
    """
    bind(policy, subject)
    t0 = time.perf_counter()
    results = tuple(run_check(c, subject) for c in policy.checks)
    return ApprovalResult(policy.name, policy.sha256, results, dict(subject.description), time.perf_counter() - t0)
