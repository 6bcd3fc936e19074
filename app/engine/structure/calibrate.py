"""Model updating: fit rig parameters to measured modal data (seed 5.3-5.4, Fig. 5.12).

Bounded nonlinear least squares (scipy ``least_squares``, trust-region reflective) over
chosen parameters of a :class:`~app.engine.structure.rig.RigDescription`, addressed by JSON path
(``"materials.aluminium.E_Pa"``, ``"actuators[0].kp_N_per_m"``). Targets are natural
frequencies, optionally damping ratios and mode-shape points, each for a mode numbered
as in the *starting* model.

Modes are matched by shape, not by frequency order: every evaluation pairs each target
mode with the mode of the current model whose nodal shape has the largest modal
assurance criterion (MAC) against the starting model's shape (an optimal assignment),
so two modes that cross in frequency while parameters move keep their identity.

Examples
--------
>>> from app.engine.structure.rig import load_preset
>>> from app.engine.structure.calibrate import calibrate
>>> rig = load_preset("seed-rig")
>>> res = calibrate(rig, {"natural_frequencies_rad_s": [204.0]},
...                 [{"path": "actuators[0].kp_N_per_m", "lower": 1e5, "upper": 4e5}])
>>> abs(res.residuals[0].relative) < 1e-6
True
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.optimize

from app.engine.core.errors import EngineError, InvalidParameterError, NotConvergedError
from app.engine.core.statespace import FloatArray
from app.engine.structure.rig import (
    Position,
    RigDescription,
    RigModel,
    build_rig,
    get_parameter,
    with_parameters,
)

#: Smallest MAC accepted when matching a target mode to a mode of the updated model.
MIN_MAC = 0.5


@dataclass(frozen=True)
class Target:
    """One measured quantity: ``kind`` in natural_frequency / damping_ratio / mode_shape."""

    kind: str
    mode: int
    value: float
    weight: float = 1.0
    position: Position | None = None

    def label(self) -> str:
        if self.kind == "mode_shape":
            assert self.position is not None
            return f"mode {self.mode} shape at {self.position.to_dict()}"
        return f"mode {self.mode} {self.kind}"


@dataclass(frozen=True)
class Parameter:
    """A parameter allowed to move: JSON path, bounds, starting value."""

    path: str
    lower: float
    upper: float
    initial: float


@dataclass(frozen=True)
class TargetResidual:
    target: Target
    model_value: float
    relative: float

    def to_dict(self) -> dict[str, Any]:
        out = {"kind": self.target.kind, "mode": self.target.mode, "target": self.target.value,
               "model": self.model_value, "residual": self.model_value - self.target.value,
               "relative": self.relative, "label": self.target.label()}
        if self.target.position is not None:
            out["position"] = self.target.position.to_dict()
        return out


@dataclass(frozen=True)
class FittedParameter:
    """A fitted value with its normalised sensitivities (d log q / d log p per target)."""

    path: str
    initial: float
    value: float
    lower: float
    upper: float
    at_bound: bool
    sensitivities: tuple[float, ...]

    def to_dict(self, labels: Sequence[str]) -> dict[str, Any]:
        return {"path": self.path, "initial": self.initial, "value": self.value, "lower": self.lower,
                "upper": self.upper, "at_bound": self.at_bound,
                "sensitivities": dict(zip(labels, self.sensitivities, strict=True))}


@dataclass(frozen=True)
class CalibrationResult:
    """The updated rig, the fitted parameters and the residual per target."""

    rig: RigDescription
    parameters: tuple[FittedParameter, ...]
    residuals: tuple[TargetResidual, ...]
    matched_modes: tuple[tuple[int, int, float], ...]  # (target mode, model mode index, MAC)
    cost: float
    n_evaluations: int
    converged: bool
    message: str

    def to_dict(self) -> dict[str, Any]:
        labels = [r.target.label() for r in self.residuals]
        return {
            "parameters": [p.to_dict(labels) for p in self.parameters],
            "residuals": [r.to_dict() for r in self.residuals],
            "matched_modes": [{"target_mode": a, "model_mode": b, "mac": m} for a, b, m in self.matched_modes],
            "cost": self.cost, "n_evaluations": self.n_evaluations, "converged": self.converged,
            "message": self.message,
        }


#: A target whose starting residual (relative, weighted) exceeds this is refused before the fit:
#: no bounded parameter change reconciles a 1e8-fold mismatch, and squaring such residuals
#: overflows the optimiser (e.g. a frequency of 1e-300 rad/s, a wrong unit).
MAX_START_RESIDUAL = 1e8

#: Largest magnitude of a parameter bound (SI): far beyond any physical parameter of the rig
#: (E ~ 1e11 Pa), and small enough that the optimiser's scaled steps and squares stay finite
#: (bounds of 1e100 overflow it).
MAX_BOUND = 1e30

#: Largest regularisation weight: above it the parameters are pinned to their current values
#: anyway, and the squared penalty overflows.
MAX_REGULARISATION = 1e6


def _finite(v: Any) -> float | None:
    """``v`` as a finite float, or None when it is not a (finite) JSON number.

    Python's JSON reader gives arbitrarily large integers, which ``np.isfinite`` refuses
    (TypeError) and ``float`` may not convert (OverflowError).
    """
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    try:
        f = float(v)
    except OverflowError:
        return None
    return f if np.isfinite(f) else None


def _number(raw: Mapping[str, Any], key: str, where: str) -> float:
    v = _finite(raw.get(key))
    if v is None:
        raise InvalidParameterError(f"{where}.{key} must be a finite number", field=f"{where}.{key}")
    return v


def parse_targets(raw: Any) -> list[Target]:
    """Targets from ``{"natural_frequencies_rad_s": [...], "damping_ratios": [...],
    "mode_shape_points": [{"mode", "position", "value"}]}``.

    Frequencies and damping ratios are either plain lists (modes 1, 2, ...) or lists of
    ``{"mode", "value", "weight"}``. A mode-shape point is the deflection at a position
    relative to the deflection at the tool end (the last node) of the same mode.
    """
    if not isinstance(raw, Mapping):
        raise InvalidParameterError("targets must be an object", field="targets")
    extra = set(raw) - {"natural_frequencies_rad_s", "damping_ratios", "mode_shape_points"}
    if extra:
        raise InvalidParameterError(f"unknown target kind {sorted(extra)[0]!r}", field=f"targets.{sorted(extra)[0]}")
    out: list[Target] = []
    for key, kind in (("natural_frequencies_rad_s", "natural_frequency"), ("damping_ratios", "damping_ratio")):
        items = raw.get(key, [])
        if not isinstance(items, list):
            raise InvalidParameterError(f"targets.{key} must be a list", field=f"targets.{key}")
        for i, it in enumerate(items):
            where = f"targets.{key}[{i}]"
            if isinstance(it, Mapping):
                mode = it.get("mode")
                if isinstance(mode, bool) or not isinstance(mode, int) or mode < 1:
                    raise InvalidParameterError(f"{where}.mode must be a mode number >= 1", field=f"{where}.mode")
                value = _number(it, "value", where)
                weight = _number(it, "weight", where) if "weight" in it else 1.0
            elif _finite(it) is not None:
                mode, value, weight = i + 1, float(it), 1.0
            else:
                raise InvalidParameterError(f"{where} must be a number or {{mode, value}}", field=where)
            if kind == "natural_frequency" and value <= 0:
                raise InvalidParameterError(f"{where} must be a positive frequency", field=where)
            if kind == "damping_ratio" and not 0 <= value < 1:
                raise InvalidParameterError(f"{where} must be a damping ratio in [0, 1)", field=where)
            if weight <= 0:
                raise InvalidParameterError(f"{where}.weight must be positive", field=f"{where}.weight")
            out.append(Target(kind, mode, value, weight))
    pts = raw.get("mode_shape_points", [])
    if not isinstance(pts, list):
        raise InvalidParameterError("targets.mode_shape_points must be a list", field="targets.mode_shape_points")
    for i, it in enumerate(pts):
        where = f"targets.mode_shape_points[{i}]"
        if not isinstance(it, Mapping):
            raise InvalidParameterError(f"{where} must be an object", field=where)
        mode = it.get("mode")
        if isinstance(mode, bool) or not isinstance(mode, int) or mode < 1:
            raise InvalidParameterError(f"{where}.mode must be a mode number >= 1", field=f"{where}.mode")
        pos = it.get("position")
        if not isinstance(pos, Mapping) or len(pos) != 1 or not ({"node", "distance_m"} & set(pos)):
            raise InvalidParameterError(f"{where}.position needs node or distance_m", field=f"{where}.position")
        if "node" in pos and (isinstance(pos["node"], bool) or not isinstance(pos["node"], int)):
            raise InvalidParameterError(f"{where}.position.node must be a node number, got {pos['node']!r}",
                                        field=f"{where}.position.node")
        position = (Position(node=pos["node"]) if "node" in pos
                    else Position(distance_m=_number(pos, "distance_m", f"{where}.position")))
        out.append(Target("mode_shape", mode, _number(it, "value", where),
                          _number(it, "weight", where) if "weight" in it else 1.0, position))
    if not out:
        raise InvalidParameterError("give at least one target", field="targets")
    return out


def parse_parameters(desc: RigDescription, raw: Any) -> list[Parameter]:
    """Parameters from ``[{"path", "lower", "upper"}]``; every path must name a number."""
    if not isinstance(raw, list) or not raw:
        raise InvalidParameterError("parameters must be a non-empty list", field="parameters")
    out = []
    seen: set[str] = set()
    for i, it in enumerate(raw):
        where = f"parameters[{i}]"
        if not isinstance(it, Mapping) or not isinstance(it.get("path"), str):
            raise InvalidParameterError(f"{where} needs a path", field=f"{where}.path")
        path = it["path"]
        if path in seen:
            raise InvalidParameterError(f"{where}.path {path!r} is listed twice", field=f"{where}.path")
        seen.add(path)
        try:
            value = get_parameter(desc, path)
        except EngineError as exc:
            raise InvalidParameterError(exc.detail, field=f"{where}.path") from None
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InvalidParameterError(f"{path!r} is not a numeric parameter ({value!r})", field=f"{where}.path")
        lo, hi = _number(it, "lower", where), _number(it, "upper", where)
        for key, b in (("lower", lo), ("upper", hi)):
            if abs(b) > MAX_BOUND:
                raise InvalidParameterError(f"{where}.{key} {b:g} is beyond +-{MAX_BOUND:g}; give physical bounds (SI)",
                                            field=f"{where}.{key}")
        if not lo < hi:
            raise InvalidParameterError(f"{where}: lower must be below upper", field=f"{where}.lower")
        if not lo <= float(value) <= hi:
            raise InvalidParameterError(
                f"{where}: the current value {float(value):g} of {path} is outside [{lo:g}, {hi:g}]",
                field=f"{where}.lower")
        out.append(Parameter(path, lo, hi, float(value)))
    return out


def _nodal_shapes(model: RigModel) -> np.ndarray:
    """Nodal displacement part of each oscillatory mode, shape (n_kept_dofs, n_modes)."""
    return model.nodal_eigenvectors[:, list(model.mode_columns)]


def _mac(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    num = np.abs(np.conj(a).T @ b) ** 2
    den = np.outer(np.sum(np.abs(a) ** 2, axis=0), np.sum(np.abs(b) ** 2, axis=0))
    return num / den


def _shape_value(model: RigModel, mode_pos: int, position: Position) -> float:
    from app.engine.structure.rig import _shape

    xi = model.nodal_eigenvectors[:, model.mode_columns[mode_pos]]
    c = _shape(model.chain, position)[model.kept_dofs]
    tip = np.zeros(model.chain.n_dofs)
    tip[-2] = 1.0
    ref = complex(tip[model.kept_dofs] @ xi)
    if ref == 0:
        return 0.0
    return float(np.real(complex(c @ xi) / ref))


def _target_field(tg: Sequence[Target], i: int) -> str:
    """The request field of target ``i`` (targets are parsed kind by kind, in request order)."""
    key = {"natural_frequency": "natural_frequencies_rad_s", "damping_ratio": "damping_ratios",
           "mode_shape": "mode_shape_points"}[tg[i].kind]
    return f"targets.{key}[{sum(1 for t in tg[:i] if t.kind == tg[i].kind)}]"


def _check_start(tg: Sequence[Target], q0: FloatArray, values: FloatArray, weights: FloatArray,
                 denom: FloatArray) -> None:
    """Refuse a target the starting rig misses by more than :data:`MAX_START_RESIDUAL` (weighted, relative)."""
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        r0 = weights * (q0 - values) / denom
    for i, r in enumerate(r0):
        if not abs(r) <= MAX_START_RESIDUAL:
            raise InvalidParameterError(
                f"{_target_field(tg, i)}: the target {tg[i].value:g} (weight {tg[i].weight:g}) is off the starting "
                f"rig's value by a weighted relative residual of {abs(r):.3g} (more than {MAX_START_RESIDUAL:g}); "
                "check its unit and value", field=_target_field(tg, i))


def _check_identifiable(ps: Sequence[Parameter], x0: FloatArray, lower: FloatArray, upper: FloatArray,
                        scale: FloatArray, scaled_quantities: Any) -> None:
    """Refuse parameters the targets cannot tell apart (a rank-deficient Jacobian at the start).

    E.g. K_P and k_s enter every eigenvalue only as K_P - k_s. The Jacobian of the weighted
    residuals with respect to the bound-scaled parameters is formed by central differences;
    a singular value below 1e-5 of the largest means a direction the data cannot fix
    (target noise would be amplified 1e5 times along it).
    """
    J = np.empty((0, 0))
    for k in range(len(ps)):
        # central differences over a step of 1e-4 of the bound interval (kept inside the
        # bounds): truncation and eigenvalue round-off both stay near 1e-8 relative
        h = 1e-4 * scale[k]
        lo, hi = max(x0[k] - h, lower[k]), min(x0[k] + h, upper[k])
        xl, xh = x0.copy(), x0.copy()
        xl[k], xh[k] = lo, hi
        col = (scaled_quantities(xh) - scaled_quantities(xl)) / (hi - lo) * scale[k]
        J = col[:, None] if k == 0 else np.column_stack([J, col])
    _, sv, vt = np.linalg.svd(J, full_matrices=False)
    if sv.size == 0 or sv[0] == 0.0:
        raise InvalidParameterError("none of the parameters changes any target", field="parameters")
    if sv[-1] < 1e-5 * sv[0]:
        null = vt[-1]
        involved = [ps[k].path for k in np.argsort(-np.abs(null)) if abs(null[k]) > 0.1 * np.max(np.abs(null))]
        raise InvalidParameterError(
            f"the targets cannot tell {' and '.join(involved)} apart (they change the targets only in combination); "
            "drop one, add targets they affect differently, or give a regularisation weight", field="parameters")


def _least_squares(fun: Any, x0: Any, lower: Any, upper: Any, max_evaluations: int,
                   **options: Any) -> scipy.optimize.OptimizeResult:
    """Bounded trust-region least squares; a rig made invalid by a trial point or no convergence
    within ``max_evaluations`` is refused naming ``parameters``."""
    try:
        sol = scipy.optimize.least_squares(fun, x0, bounds=(lower, upper), max_nfev=max_evaluations, method="trf",
                                           **options)
    except EngineError as exc:
        raise InvalidParameterError(
            f"a trial parameter set made the rig invalid ({exc.detail}); narrow the bounds", field="parameters"
        ) from None
    if sol.status == 0:
        raise NotConvergedError(f"calibration did not converge in {max_evaluations} model evaluations",
                                field="parameters")
    return sol


def calibrate(
    desc: RigDescription,
    targets: Any,
    parameters: Any,
    regularisation: float = 0.0,
    max_evaluations: int = 200,
) -> CalibrationResult:
    """Fit rig parameters to modal targets by bounded nonlinear least squares.

    Parameters
    ----------
    desc
        The starting rig; its modes define the target mode numbers.
    targets
        See :func:`parse_targets`. Frequency residuals are relative, (omega - omega_t) /
        omega_t; damping-ratio residuals are (zeta - zeta_t) / max(zeta_t, 0.01);
        mode-shape residuals are absolute in the normalised shape. Each is multiplied by
        its weight.
    parameters
        ``[{"path", "lower", "upper"}]``; the starting value is the rig's current one.
    regularisation
        Weight 0 <= r <= :data:`MAX_REGULARISATION` of the extra residuals
        r (p - p_0) / (upper - lower), which pull towards the starting values and make
        more parameters than targets well posed.
    max_evaluations
        Upper limit of model builds.

    Returns
    -------
    CalibrationResult
        The updated rig (re-validated), fitted values, normalised sensitivities at the
        solution (central differences) and the residual of every target.

    Raises
    ------
    InvalidParameterError
        An ill-posed request: more parameters than targets without regularisation,
        parameters the targets cannot tell apart (e.g. K_P and k_s, which enter only as
        K_P - k_s), a path that does not exist or is not a number, bounds that do not
        contain the current value, a target mode the model does not have, a target the
        starting rig misses by more than :data:`MAX_START_RESIDUAL` (a wrong unit).
    NotConvergedError
        When the optimiser stops at its evaluation limit.
    """
    tg = parse_targets(targets)
    ps = parse_parameters(desc, parameters)
    base = build_rig(desc)
    _check_request(tg, ps, regularisation, base)
    obj = _Objective(desc, tg, ps, base, regularisation)
    _check_start(tg, obj.quantities(obj.x0), obj.values, obj.weights, obj.denom)
    if regularisation == 0 and len(ps) > 1:
        _check_identifiable(ps, obj.x0, obj.lower, obj.upper, obj.scale,
                            lambda x: obj.weights * obj.quantities(x) / obj.denom)
    sol = _least_squares(obj.residuals, obj.x0, obj.lower, obj.upper, max_evaluations, x_scale=obj.scale,
                         diff_step=1e-6)
    x = np.clip(sol.x, obj.lower, obj.upper)
    m, match = obj.model_at(x)
    low_mac = [(t, mac) for t, (_, mac) in match.items() if mac < MIN_MAC]
    if low_mac:
        raise InvalidParameterError(
            f"target mode {low_mac[0][0]} no longer resembles any mode of the updated model (MAC "
            f"{low_mac[0][1]:.2f}); the parameters moved the structure too far", field="parameters")
    q = obj.quantities(x)
    sens = obj.sensitivities(x, q)
    fitted = tuple(
        FittedParameter(p.path, p.initial, float(v), p.lower, p.upper,
                        bool(np.isclose(v, p.lower, rtol=1e-9, atol=0) or np.isclose(v, p.upper, rtol=1e-9, atol=0)),
                        tuple(float(s) for s in sens[:, k]))
        for k, (p, v) in enumerate(zip(ps, x, strict=True)))
    res = tuple(TargetResidual(t, float(qv), float((qv - t.value) / d))
                for t, qv, d in zip(tg, q, obj.denom, strict=True))
    rig = with_parameters(desc, {p.path: float(v) for p, v in zip(ps, x, strict=True)})
    matched = tuple((t, m.modes[j].index, mac) for t, (j, mac) in sorted(match.items()))
    return CalibrationResult(rig, fitted, res, matched, float(sol.cost), int(sol.nfev), bool(sol.status > 0),
                             str(sol.message))


def _check_request(tg: Sequence[Target], ps: Sequence[Parameter], regularisation: float, base: RigModel) -> None:
    """Refuse an ill-posed request before any fit: the regularisation, the counts, target modes and points."""
    if not np.isfinite(regularisation) or not 0 <= regularisation <= MAX_REGULARISATION:
        raise InvalidParameterError(f"regularisation must be in [0, {MAX_REGULARISATION:g}], got {regularisation:g}",
                                    field="regularisation")
    if len(ps) > len(tg) and regularisation == 0:
        raise InvalidParameterError(
            f"{len(ps)} parameters but only {len(tg)} targets: the fit is not determined; add targets, "
            "drop parameters or give a regularisation weight", field="parameters")
    n_modes = len(base.modes)
    for i, t in enumerate(tg):
        if t.mode > n_modes:
            raise InvalidParameterError(f"target mode {t.mode} does not exist; the model has {n_modes} modes",
                                        field=f"targets[{i}].mode")
    chain = base.chain
    for i, t in enumerate(tg):
        if t.position is None:
            continue
        where = f"targets.mode_shape_points[{i - sum(1 for x in tg if x.kind != 'mode_shape')}].position"
        node, dist = t.position.node, t.position.distance_m
        if node is not None and (isinstance(node, bool) or not isinstance(node, int) or not 1 <= node <= chain.n_nodes):
            raise InvalidParameterError(f"node {node!r} is outside the structure (nodes 1 to {chain.n_nodes})",
                                        field=f"{where}.node")
        if dist is not None and not (np.isfinite(dist) and 0 <= dist <= chain.total_length_m):
            raise InvalidParameterError(
                f"distance {dist} m is outside the structure (0 to {chain.total_length_m:.6g} m)",
                field=f"{where}.distance_m")


class _Objective:
    """The least-squares problem: trial rigs (cached by parameter values), their modes matched to the
    targets' by MAC, the weighted relative residuals and the regularisation."""

    def __init__(self, desc: RigDescription, tg: Sequence[Target], ps: Sequence[Parameter], base: RigModel,
                 regularisation: float) -> None:
        self.desc, self.tg, self.ps, self.regularisation = desc, tg, ps, regularisation
        self.wanted = sorted({t.mode for t in tg})
        self.ref_shapes = _nodal_shapes(base)[:, [m - 1 for m in self.wanted]]
        self.scale = np.array([p.upper - p.lower for p in ps])
        self.x0 = np.array([p.initial for p in ps])
        self.lower = np.array([p.lower for p in ps])
        self.upper = np.array([p.upper for p in ps])
        self.values = np.array([t.value for t in tg])
        self.weights = np.array([t.weight for t in tg])
        self.denom = np.array([t.value if t.kind == "natural_frequency" else
                               max(t.value, 0.01) if t.kind == "damping_ratio" else 1.0 for t in tg])
        self._cache: dict[bytes, tuple[RigModel, dict[int, tuple[int, float]]]] = {}

    def model_at(self, x: FloatArray) -> tuple[RigModel, dict[int, tuple[int, float]]]:
        """The rig at parameters ``x`` and, per target mode, its matched mode (index, MAC)."""
        key = np.asarray(x, dtype=np.float64).tobytes()
        if key not in self._cache:
            rig = with_parameters(self.desc, {p.path: float(v) for p, v in zip(self.ps, x, strict=True)})
            m = build_rig(rig)
            mac = _mac(self.ref_shapes, _nodal_shapes(m))
            rows, cols = scipy.optimize.linear_sum_assignment(-mac)
            match = {self.wanted[r]: (int(c), float(mac[r, c])) for r, c in zip(rows, cols, strict=True)}
            self._cache[key] = (m, match)
        return self._cache[key]

    def quantities(self, x: FloatArray) -> FloatArray:
        """The targeted modal quantities of the rig at ``x``."""
        m, match = self.model_at(x)
        out = np.empty(len(self.tg))
        for i, t in enumerate(self.tg):
            if t.mode not in match:
                raise InvalidParameterError(
                    f"a trial rig has fewer modes than target mode {t.mode} needs", field="parameters")
            j = match[t.mode][0]
            if t.kind == "natural_frequency":
                out[i] = m.modes[j].omega_n_rad_s
            elif t.kind == "damping_ratio":
                out[i] = m.modes[j].zeta
            else:
                assert t.position is not None
                out[i] = _shape_value(m, j, t.position)
        return out

    def residuals(self, x: FloatArray) -> FloatArray:
        r = self.weights * (self.quantities(x) - self.values) / self.denom
        if not np.all(np.isfinite(r)):
            raise InvalidParameterError("a trial parameter set gave non-finite modal data", field="parameters")
        if self.regularisation > 0:
            r = np.concatenate([r, self.regularisation * (x - self.x0) / self.scale])
        return r

    def sensitivities(self, x: FloatArray, q: FloatArray) -> FloatArray:
        """Normalised sensitivities d log q / d log p by central differences at ``x`` (targets x parameters)."""
        sens = np.zeros((len(self.tg), len(self.ps)))
        for k in range(len(self.ps)):
            h = 1e-4 * max(abs(x[k]), self.scale[k] * 1e-3)
            xp, xm = x.copy(), x.copy()
            xp[k] = min(x[k] + h, self.upper[k])
            xm[k] = max(x[k] - h, self.lower[k])
            dq = (self.quantities(xp) - self.quantities(xm)) / (xp[k] - xm[k])
            with np.errstate(divide="ignore", invalid="ignore"):
                sens[:, k] = np.where(q != 0, dq * x[k] / q, 0.0)
        return sens


# ---------------------------------------------------------------------------------------
# calibration from a measured frequency response (issue 13)

#: Default bounds of an FRF-calibrated parameter: a factor 2 either way of its current value.
FRF_BOUND_FACTOR = 2.0
#: Parameters whose estimates correlate beyond this cannot be told apart by the data.
CONFOUNDED_CORRELATION = 0.99
#: Step in log(parameter) of the finite-difference Jacobian (a rebuild carries ~1e-7 relative
#: numerical noise; see app.engine.diagnose.physical).
FRF_LOG_STEP = 1e-5


@dataclass(frozen=True)
class FrfCalibrationResult:
    """The rig with parameters fitted to a measured FRF, and the fit report."""

    rig: RigDescription
    paths: tuple[str, ...]
    initial: tuple[float, ...]
    values: tuple[float, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    std: tuple[float, ...]
    correlation: tuple[tuple[float, ...], ...]
    nrmse_before: float
    nrmse_after: float
    chi_square_before: float
    chi_square_after: float
    n_points: int
    noise_source: str
    noise_scale: float
    n_evaluations: int
    converged: bool
    message: str
    confounded: tuple[tuple[str, str, float], ...]
    units_check: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        params = []
        for k, p in enumerate(self.paths):
            v, sd = self.values[k], self.std[k]
            at = bool(np.isclose(v, self.lower[k], rtol=1e-9, atol=0) or np.isclose(v, self.upper[k], rtol=1e-9, atol=0))
            params.append({"path": p, "initial": self.initial[k], "value": v, "lower": self.lower[k],
                           "upper": self.upper[k], "at_bound": at, "sensitivities": {},
                           "std": _finite(sd), "ci95_low": _finite(v - 1.96 * sd), "ci95_high": _finite(v + 1.96 * sd),
                           "relative_change": v / self.initial[k] - 1.0})
        warnings = [f"{a} and {b} are confounded by the data (correlation {c:+.4f}): only a combination of them is "
                    "determined; fix one of them" for a, b, c in self.confounded]
        return {
            "parameters": params, "residuals": [], "matched_modes": [],
            "cost": 0.5 * self.chi_square_after, "n_evaluations": self.n_evaluations, "converged": self.converged,
            "message": self.message,
            "frf_fit": {
                "nrmse_before": self.nrmse_before, "nrmse_after": self.nrmse_after,
                "chi_square_before": self.chi_square_before, "chi_square_after": self.chi_square_after,
                "n_points": self.n_points, "noise_source": self.noise_source, "noise_scale": self.noise_scale,
                "correlation": {"parameters": list(self.paths), "matrix": [list(r) for r in self.correlation]},
                "confounded": [{"parameters": [a, b], "correlation": c} for a, b, c in self.confounded],
                "warnings": warnings, "units_check": dict(self.units_check),
            },
        }


def _frf_parameters(desc: RigDescription, parameters: Any, bounds: Any) -> list[Parameter]:
    """Paths (strings, or {"path", "lower", "upper"} objects) and optional bounds {path: [lower, upper]}."""
    if not isinstance(parameters, (list, tuple)) or not parameters:
        raise InvalidParameterError("parameters must be a non-empty list of rig parameter paths", field="parameters")
    if bounds is not None and not isinstance(bounds, Mapping):
        raise InvalidParameterError('bounds must be an object {"path": [lower, upper]}', field="bounds")
    raw = []
    for k, p in enumerate(parameters):
        if isinstance(p, Mapping):
            raw.append(dict(p))
            continue
        if not isinstance(p, str):
            raise InvalidParameterError(f"parameters[{k}] must be a JSON path string", field=f"parameters[{k}]")
        try:
            v0 = float(get_parameter(desc, p))
        except EngineError as exc:
            raise InvalidParameterError(f"parameters[{k}]: {exc.detail}", field=f"parameters[{k}]") from None
        b = (bounds or {}).get(p)
        if b is None:
            lo, hi = sorted((v0 / FRF_BOUND_FACTOR, v0 * FRF_BOUND_FACTOR))
        elif isinstance(b, (list, tuple)) and len(b) == 2:
            lo, hi = b
        else:
            raise InvalidParameterError(f"bounds[{p!r}] must be [lower, upper]", field=f"bounds.{p}")
        raw.append({"path": p, "lower": lo, "upper": hi})
    # a mapping without "path" is refused by parse_parameters below, naming the entry
    unknown = sorted(set(bounds or {}) - {r.get("path") for r in raw})
    if unknown:
        raise InvalidParameterError(f"bounds name parameters not fitted: {unknown}", field="bounds")
    ps = parse_parameters(desc, raw)
    for k, p in enumerate(ps):
        if not p.lower > 0:
            raise InvalidParameterError(f"{p.path}: an FRF calibration fits positive parameters (log scale); "
                                        f"its lower bound is {p.lower:g}", field=f"parameters[{k}]")
    return ps


def _frf_uncertainty(jac: FloatArray, values: FloatArray, scale: float,
                     paths: Sequence[str]) -> tuple[FloatArray, FloatArray, tuple[tuple[str, str, float], ...]]:
    """Standard deviations (delta method from log p: d p = p d log p), correlations and the confounded
    pairs of the fitted parameters, from the Gauss-Newton covariance in log p times ``scale``."""
    from app.engine.diagnose.base import gauss_newton_covariance

    cov_log = gauss_newton_covariance(jac) * scale
    sd_log = np.sqrt(np.clip(np.diag(cov_log), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov_log / np.outer(sd_log, sd_log)
    corr = np.where(np.isfinite(corr), corr, 0.0)
    n = len(paths)
    confounded = tuple((paths[a], paths[b], float(corr[a, b])) for a in range(n) for b in range(a + 1, n)
                       if abs(corr[a, b]) > CONFOUNDED_CORRELATION)
    return values * sd_log, corr, confounded


def calibrate_frf(
    desc: RigDescription,
    measurements: Any,
    parameters: Any,
    bounds: Any = None,
    max_evaluations: int = 200,
    n_averages: int | None = None,
) -> FrfCalibrationResult:
    """Fit rig parameters to a measured frequency response, weighted by its noise.

    The residual of every shared channel and point, ``sqrt(2) (G_meas - G(p)) / sigma``,
    with ``sigma`` from the measurement's std column (or coherence and ``n_averages``, or
    estimated from the data's roughness: :func:`app.engine.diagnose.residual.build_shared`),
    is minimised over ``log p`` by bounded trust-region least squares, each evaluation a
    rebuild of the rig (eq. 5.9). The covariance of the estimates is the Gauss-Newton
    ``(J^T J)^-1`` (scaled by the reduced chi-square when the noise was estimated), from which
    the 95 % intervals and the correlations follow; pairs correlated beyond
    :data:`CONFOUNDED_CORRELATION` are named (K_P and k_s enter the loop only as K_P - k_s).

    Parameters
    ----------
    desc
        The starting rig.
    measurements
        One FrequencyData per excitation level, in its declared units.
    parameters
        JSON paths (``"actuators[0].ks_N_per_m"``), or ``{"path", "lower", "upper"}`` objects.
    bounds
        ``{path: [lower, upper]}`` (SI); default a factor :data:`FRF_BOUND_FACTOR` either way.
    max_evaluations
        Upper limit of rig builds of the optimiser.
    n_averages
        Averages behind a coherence column.

    Raises
    ------
    InvalidParameterError
        Bad paths or bounds, a measurement sharing no channel with the rig's model, or units that
        disagree with the model's (the units check's message names the likely units).
    NotConvergedError
        When the optimiser stops at its evaluation limit.
    """
    from app.engine.diagnose.residual import (
        build_shared,
        chi_square,
        error_figures,
        model_response_flat,
    )
    from app.engine.identification.units_check import units_check

    ps = _frf_parameters(desc, parameters, bounds)
    fds = list(measurements)
    base = build_rig(desc).model
    sh = build_shared(base, fds, n_averages)
    uc = units_check(base, fds)
    if not uc.consistent:
        raise InvalidParameterError(uc.message, field="measurement_id")
    v0 = np.array([p.initial for p in ps])
    lo = np.log(np.array([p.lower for p in ps]) / v0)
    hi = np.log(np.array([p.upper for p in ps]) / v0)
    channels = list(sh.channels)
    n_builds = [0]

    def response(x: FloatArray) -> np.ndarray:
        n_builds[0] += 1
        rig = with_parameters(desc, {p.path: float(v) for p, v in zip(ps, v0 * np.exp(x), strict=True)})
        return sh.factor * model_response_flat(build_rig(rig).model, fds, channels)

    def fun(x: FloatArray) -> FloatArray:
        r = (sh.Gm - response(x)) / sh.sigma
        return np.sqrt(2.0) * np.concatenate([r.real, r.imag])

    sol = _least_squares(fun, np.zeros(len(ps)), lo, hi, max_evaluations, diff_step=FRF_LOG_STEP, ftol=1e-10,
                         x_scale="jac")
    x = np.clip(sol.x, lo, hi)
    values = v0 * np.exp(x)
    chi0 = chi_square(sh.Gm - sh.G0, sh.sigma)
    chi1 = float(np.sum(sol.fun**2))
    dof = max(2 * sh.n - len(ps), 1)
    scale = max(1.0, chi1 / dof) if sh.noise.source == "estimated" else 1.0
    std, corr, confounded = _frf_uncertainty(np.asarray(sol.jac), values, scale, [p.path for p in ps])
    rig = with_parameters(desc, {p.path: float(v) for p, v in zip(ps, values, strict=True)})
    G1 = sh.factor * model_response_flat(build_rig(rig).model, fds, channels)
    return FrfCalibrationResult(
        rig, tuple(p.path for p in ps), tuple(float(v) for v in v0), tuple(float(v) for v in values),
        tuple(p.lower for p in ps), tuple(p.upper for p in ps), tuple(float(s) for s in std),
        tuple(tuple(float(c) for c in row) for row in corr),
        float(error_figures(sh, sh.G0)["nrmse"]), float(error_figures(sh, G1)["nrmse"]), float(chi0), chi1,
        sh.n, sh.noise.source, float(scale), n_builds[0], bool(sol.status > 0), str(sol.message), confounded,
        uc.to_dict(),
    )
