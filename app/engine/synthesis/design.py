"""Controller synthesis: hinf, h2, lqr, mixed and bmax, with pole regions, verified.

:func:`synthesize` poses the chosen method on a :class:`GeneralizedPlant`, scales it
(:mod:`scaling`), solves the LMIs twice (the optimum, then a back-off solve at a
slightly relaxed objective that maximises the strictness margin for a well-conditioned
certificate), reconstructs the controller, maps it back to the original units and
verifies it independently (:mod:`verify`). An unverified controller is never returned
as a success: :class:`VerificationError` is raised with the reason.

Method summary (see docs/synthesis.md for the derivations):

========  ===============================================================  ===========
method    objective                                                        bound is on
========  ===============================================================  ===========
hinf      min gamma, ||T_zw||_inf < gamma (bounded real lemma)             ||T_zw||_inf
h2        min ||T_zw||_2                                                    ||T_zw||_2
mixed     min ||T_zw||_2 subject to ||T_zw||_inf < max_hinf                 ||T_zw||_2
bmax      min eta, Re g_cut(j omega) >= -eta/2 (positive-real lemma),       b_max = 1/eta
          subject to a control-effort bound
lqr       Riccati (scipy) and the LMI max trace P side by side             LQ cost
========  ===============================================================  ===========
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import cvxpy as cp
import numpy as np
import numpy.typing as npt
import scipy.linalg

from app.engine.core import modes
from app.engine.core.errors import (
    EngineError,
    InfeasibleError,
    InvalidParameterError,
    NotConvergedError,
)
from app.engine.core.jsonable import nullable, nullable_floats, plain
from app.engine.synthesis import lmi
from app.engine.synthesis.plant import (
    Channel,
    GeneralizedPlant,
    check_detectable,
    check_stabilisable,
)
from app.engine.synthesis.scaling import Scaling, choose_scaling, identity_scaling
from app.engine.synthesis.verify import (
    Controller,
    LoopChannel,
    closed_loop,
    eigvals,
    h2_norm,
    hinf_norm,
    is_stable,
    pole_regions_hold,
)

FloatArray = npt.NDArray[np.float64]

METHODS = ("hinf", "h2", "lqr", "mixed", "bmax")
CONSTRAINT_NAMES = (
    "min_damping", "min_decay_rate", "max_natural_frequency_rad_s",
    "max_control_gain", "max_control_hinf", "max_hinf",
)
#: Relative back-off of the objective for the certificate solve.
DEFAULT_BACKOFF = 0.005
#: Strictness margin of the first (optimal) solve, in scaled units.
EPS_MARGIN = 1e-8
#: Upper bound on the Lyapunov matrix in the first solve (scaled units).
LYAP_MAX = 1e4
#: The bound of the retry before a problem is declared infeasible.
LYAP_MAX_RETRY = 1e8
#: Tolerance with which an achieved value may exceed its certified bound.
VERIFY_RTOL = 1e-6
#: Tolerance below the LMI optimum an achieved value may fall (single-objective designs).
OPT_RTOL = 1e-3
#: Default control-effort bound of the bmax method: ||T_{u,w}||_inf <= 1 (N per N).
DEFAULT_BMAX_CONTROL_HINF = 1.0
#: Default H-infinity bound of the mixed method, relative to the smallest bound compatible
#: with the H2 LMIs in the same variables (the H-infinity optimum with one Lyapunov matrix).
DEFAULT_MIXED_HINF_FACTOR = 1.5
#: Default pole radius of the bmax method, relative to the fastest open-loop pole.
BMAX_BAND_FACTOR = 2.0
#: Required agreement of the LMI and the Riccati LQ gains.
LQR_AGREE_RTOL = 1e-6


class VerificationError(EngineError):
    """A design whose independent verification failed; the controller is withheld."""

    code = "NotVerified"


@dataclass(frozen=True)
class Constraints:
    """Constraints any method may take (units in the names; None = absent).

    Attributes
    ----------
    min_damping
        Minimum closed-loop damping ratio (a conic sector), 0 < zeta < 1.
    min_decay_rate
        Minimum decay rate (Re p <= -alpha), 1/s.
    max_natural_frequency_rad_s
        Maximum pole magnitude (a disk), rad/s.
    max_control_gain
        Spectral-norm bound on the state-feedback gain (state feedback only).
    max_control_hinf
        H-infinity bound on the closed loop from the disturbances w to the control u.
    max_hinf
        H-infinity bound on T_zw (the ``mixed`` method's constraint).
    """

    min_damping: float | None = None
    min_decay_rate: float | None = None
    max_natural_frequency_rad_s: float | None = None
    max_control_gain: float | None = None
    max_control_hinf: float | None = None
    max_hinf: float | None = None

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> Constraints:
        """Validate ``{"min_damping": .., ...}``; ``field`` names the bad entry."""
        data = dict(data or {})
        vals: dict[str, float | None] = {}
        for key, value in data.items():
            if key not in CONSTRAINT_NAMES:
                raise InvalidParameterError(
                    f"unknown constraint {key!r}; the constraints are {list(CONSTRAINT_NAMES)}",
                    field=f"constraints.{key}",
                )
            if value is None:
                vals[key] = None
                continue
            try:
                x = float(value)
            except (TypeError, ValueError) as exc:
                raise InvalidParameterError(f"{key} must be a number", field=f"constraints.{key}") from exc
            if not np.isfinite(x) or x <= 0:
                raise InvalidParameterError(f"{key} must be a finite number > 0, got {value!r}", field=f"constraints.{key}")
            if key == "min_damping" and x >= 1:
                raise InvalidParameterError("min_damping must be below 1", field="constraints.min_damping")
            vals[key] = x
        return cls(**vals)

    def to_dict(self) -> dict[str, float | None]:
        return {k: getattr(self, k) for k in CONSTRAINT_NAMES}

    def region_names(self) -> list[str]:
        return [k for k in ("min_damping", "min_decay_rate", "max_natural_frequency_rad_s") if getattr(self, k) is not None]


@dataclass(frozen=True)
class Check:
    """One verified quantity: what was certified and what the closed loop achieves."""

    name: str
    bound: float | None
    achieved: float
    ok: bool
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        # nullable: an unbounded quantity (b_max with no stability limit) is null, the note says why
        return {"name": self.name, "bound": nullable(self.bound), "achieved": nullable(self.achieved), "ok": self.ok,
                "note": self.note}


@dataclass(frozen=True)
class SynthesisResult:
    """A verified design.

    Attributes
    ----------
    method, structure
        ``"hinf"``...; ``"state_feedback"`` (a static gain on the measurements) or
        ``"output_feedback"`` (a full-order dynamic controller).
    controller
        u = Ck xk + Dk y (Dk alone for state feedback), in the model's units and seconds.
    K
        For state feedback, the gain on the measurements y (nu x ny), else None.
    optimum
        The LMI optimum of the objective (before the back-off), original units.
    bound
        The certified bound of the back-off solve (the guarantee).
    achieved
        The objective's value for the closed loop, computed independently.
    verified, reason
        True when all checks hold; otherwise the design raises unless asked not to.
    checks
        Every checked quantity (objective, constraints, stability, LQ agreement).
    closed_loop_poles
        Closed-loop eigenvalues.
    metrics
        ``hinf``, ``h2`` of T_zw, and for model-based plants ``b_max``,
        ``tool_mode_zeta`` and ``peak_control_per_cutting_force``.
    """

    method: str
    structure: str
    controller: Controller
    K: FloatArray | None
    u_names: tuple[str, ...]
    y_names: tuple[str, ...]
    optimum: float
    bound: float
    achieved: float
    verified: bool
    reason: str
    solver: str
    solver_status: str
    checks: tuple[Check, ...]
    closed_loop_poles: npt.NDArray[np.complex128]
    metrics: dict[str, Any]
    constraints: Constraints
    scaling: str
    timings_s: dict[str, float] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    def controller_dict(self) -> dict[str, Any]:
        """``{"K"}`` for a static gain, else ``{"A", "B", "C", "D"}``, with channel names."""
        if self.K is not None:
            return {"K": self.K.tolist(), "inputs": list(self.y_names), "outputs": list(self.u_names)}
        c = self.controller
        return {"A": c.Ak.tolist(), "B": c.Bk.tolist(), "C": c.Ck.tolist(), "D": c.Dk.tolist(),
                "inputs": list(self.y_names), "outputs": list(self.u_names)}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready plain types (the API answer and the CLI ``--json``)."""
        # the objective figures and the metrics are nullable where unbounded (b_max with no
        # stability limit, with its note; H2 of a loop with feedthrough); anything else that
        # is not finite is refused by plain (docs/service.md)
        return plain({
            "method": self.method,
            "structure": self.structure,
            "controller": self.controller_dict(),
            "optimum": nullable(self.optimum),
            "bound": nullable(self.bound),
            "achieved": nullable(self.achieved),
            "verified": self.verified,
            "reason": self.reason,
            "solver": self.solver,
            "solver_status": self.solver_status,
            "checks": [c.to_dict() for c in self.checks],
            "closed_loop_poles": [[float(p.real), float(p.imag)] for p in self.closed_loop_poles],
            "metrics": nullable_floats(self.metrics),
            "constraints": self.constraints.to_dict(),
            "scaling": self.scaling,
            "timings_s": dict(self.timings_s),
            **{k: self.extra[k] for k in ("lqr", "bmax") if k in self.extra},
        })


# --------------------------------------------------------------------------- set-up

@dataclass
class _Problem:
    """Everything the LMI build needs, in scaled coordinates."""

    plant: GeneralizedPlant  # scaled, D22 = 0
    S: Scaling
    output_feedback: bool
    main: Channel
    main_f: float  # original = main_f * scaled (H-infinity, PR); H2 also * sqrt(omega0)
    effort: Channel
    effort_f: float
    cutting: Channel | None
    cutting_f: float
    cons: Constraints


def _normalise(ch: Channel) -> tuple[Channel, float]:
    """Divide a channel's input side and output side by scalars: returns (channel, factor)."""
    cw = max(float(np.linalg.norm(ch.Bw)), float(np.linalg.norm(ch.Dw21)), 1e-300)
    cz = max(float(np.linalg.norm(ch.Cz)), float(np.linalg.norm(ch.Dzu)), float(np.linalg.norm(ch.Dzw)) / cw, 1e-300)
    return Channel(ch.Bw / cw, ch.Dw21 / cw, ch.Cz / cz, ch.Dzw / (cz * cw), ch.Dzu / cz, ch.name), cz * cw


def _build(
    pr: _Problem, method: str, backoff_bound: float | None, solver: str, lyap_max: float,
    fixed_hinf_s: float | None, only: list[str] | None = None,
) -> tuple[cp.Problem, lmi.Vars, Any, Any]:
    """Assemble the LMI problem.

    ``backoff_bound`` None: minimise the objective with margin EPS_MARGIN.
    Else: objective <= backoff_bound (scaled), maximise the margin t.
    ``only`` restricts the constraints (for naming an infeasible one).
    """
    v: lmi.Vars
    if pr.output_feedback:
        fixed = lmi.h2_feedthrough(pr.plant) if method in ("h2", "mixed", "mixed_gamma") else None
        v = lmi.OutputFeedbackVars(pr.plant, fixed_D=fixed)
    else:
        v = lmi.StateFeedbackVars(pr.plant)
    if backoff_bound is None:
        margin: Any = EPS_MARGIN
        t = None
    else:
        t = cp.Variable(name="t")
        margin = t
    cons: list[Any] = []
    obj_var: Any
    if method == "hinf":
        obj_var = cp.Variable(name="gamma")
        cons.append(lmi.brl(v, pr.main, obj_var, margin))
    elif method in ("h2", "mixed"):
        Z = cp.Variable((pr.plant.nz, pr.plant.nz), symmetric=True, name="Z")
        obj_var = cp.trace(Z)
        cons.extend(lmi.h2(v, pr.main, Z, margin))
        if method == "mixed" and fixed_hinf_s is not None and (only is None or "max_hinf" in only):
            cons.append(lmi.brl(v, pr.main, fixed_hinf_s, margin))
    elif method == "mixed_gamma":
        # the smallest H-infinity bound compatible with the H2 LMIs in the same variables
        Z = cp.Variable((pr.plant.nz, pr.plant.nz), symmetric=True, name="Z")
        obj_var = cp.Variable(name="gamma")
        cons.extend(lmi.h2(v, pr.main, Z, margin))
        cons.append(lmi.brl(v, pr.main, obj_var, margin))
    elif method == "bmax":
        assert pr.cutting is not None
        obj_var = cp.Variable(name="eta")
        cons.append(lmi.positive_real(v, pr.cutting, obj_var, margin))
    else:  # pragma: no cover - guarded by synthesize
        raise InvalidParameterError(f"unknown method {method!r}", field="method")
    c = pr.cons
    def want(name: str) -> bool:
        return only is None or name in only

    region = lmi.regions(
        v, pr.S.omega0,
        c.min_damping if want("min_damping") else None,
        c.min_decay_rate if want("min_decay_rate") else None,
        c.max_natural_frequency_rad_s if want("max_natural_frequency_rad_s") else None,
        margin,
    )
    cons.extend(region.values())
    if c.max_control_hinf is not None and want("max_control_hinf"):
        cons.append(lmi.brl(v, pr.effort, c.max_control_hinf / pr.effort_f, margin))
    if c.max_control_gain is not None and want("max_control_gain"):
        assert isinstance(v, lmi.StateFeedbackVars)
        mu = cp.Variable(name="mu")
        cons.extend(lmi.gain_bound(v, c.max_control_gain, pr.S.Su, pr.S.T, mu))
    L = v.lyap()
    cons.append(lmi.sym(L) >> margin * np.eye(v.size))
    cons.append(lmi.sym(L) << lyap_max * np.eye(v.size))
    if backoff_bound is None:
        prob = cp.Problem(cp.Minimize(obj_var), cons)
    else:
        assert t is not None
        cons.append(obj_var <= backoff_bound)
        cons.append(t <= 1.0)
        prob = cp.Problem(cp.Maximize(t), cons)
    return prob, v, obj_var, t


def _to_original(pr: _Problem, method: str, value_s: float) -> float:
    """A scaled objective value in original units (gamma, H2 norm, or b_max)."""
    if method == "hinf":
        return value_s * pr.main_f
    if method in ("h2", "mixed"):
        return float(np.sqrt(max(value_s, 0.0))) * pr.main_f * float(np.sqrt(pr.S.omega0))
    if method == "bmax":
        eta = value_s * pr.cutting_f
        return float("inf") if eta <= 0 else 1.0 / eta
    raise AssertionError(method)


def _backoff_value(method: str, opt_s: float, backoff: float) -> float:
    if method in ("h2", "mixed"):
        return opt_s * (1.0 + backoff) ** 2
    if method == "bmax":
        return opt_s + backoff * abs(opt_s) + 1e-9
    return opt_s * (1.0 + backoff)


def _name_infeasible(pr: _Problem, method: str, solver: str, fixed_hinf_s: float | None) -> InfeasibleError:
    """Find which constraint alone makes the problem infeasible."""
    names = pr.cons.region_names() + [k for k in ("max_control_gain", "max_control_hinf") if getattr(pr.cons, k) is not None]
    if method == "mixed" and fixed_hinf_s is not None:
        names.append("max_hinf")
    for nm in names:
        prob, *_ = _build(pr, method, None, solver, LYAP_MAX_RETRY, fixed_hinf_s, only=[nm])
        try:
            lmi.solve(prob, solver, "constraint check")
        except InfeasibleError:
            return InfeasibleError(
                f"the constraint {nm} = {getattr(pr.cons, nm, None) if nm != 'max_hinf' else pr.cons.max_hinf} "
                f"cannot be met by any {'controller' if pr.output_feedback else 'state feedback'} "
                f"with a common Lyapunov matrix", field=f"constraints.{nm}",
            )
        except NotConvergedError:
            continue
    if names:
        return InfeasibleError(
            f"each constraint is feasible alone, but together {names} are infeasible", field="constraints"
        )
    return InfeasibleError("the synthesis LMIs are infeasible", field="plant")


# --------------------------------------------------------------------------- entry point

def synthesize(
    plant: GeneralizedPlant,
    method: str = "hinf",
    constraints: Constraints | Mapping[str, Any] | None = None,
    solver: str = "clarabel",
    backoff: float = DEFAULT_BACKOFF,
    scale: bool = True,
    raise_unverified: bool = True,
) -> SynthesisResult:
    """Design a controller for ``plant`` by LMI optimisation and verify it.

    Parameters
    ----------
    plant
        The generalised plant (:func:`~app.engine.synthesis.plant.from_model` or
        :func:`~app.engine.synthesis.plant.plant_from_dict`).
    method
        ``"hinf"``, ``"h2"``, ``"lqr"``, ``"mixed"`` or ``"bmax"``.
    constraints
        :class:`Constraints` or its dict.
    solver
        ``"clarabel"`` (default) or ``"scs"``.
    backoff
        Relative relaxation of the optimum for the certificate solve (0 < backoff < 0.2).
    scale
        Scale the plant before solving (see :mod:`scaling`); False only for comparisons.
    raise_unverified
        Raise :class:`VerificationError` when a check fails (the default); False
        returns the result with ``verified=False`` and the reason (diagnostics only).

    Returns
    -------
    SynthesisResult

    Raises
    ------
    InvalidParameterError
        Unknown method or solver, bad constraints, a method/structure mismatch.
    NotStabilisableError, NotDetectableError
        Unstable modes out of reach of the control or the measurements.
    InfeasibleError
        The LMIs have no solution; ``field`` names the constraint responsible.
    NotConvergedError
        The solver did not report "optimal".
    VerificationError
        The reconstructed controller failed an independent check.
    """
    t0 = time.perf_counter()
    cons, output_feedback = _checked_request(plant, method, solver, backoff, constraints)
    if method == "lqr":
        return _lqr(plant, cons, solver, t0)
    pr, S = _scaled_problem(plant, cons, output_feedback, scale)
    fixed_hinf_s: float | None = None
    if method == "mixed":
        fixed_hinf_s = _mixed_hinf_bound(pr, solver)
        cons = pr.cons
    timings: dict[str, float] = {}
    t1 = time.perf_counter()
    extra: dict[str, Any] = {}
    K_y: FloatArray | None
    lyap_active = False
    if method == "bmax" and not output_feedback:
        K_x, optimum, bound, extra = _bmax_state_feedback(plant, pr, solver, backoff)
        status = "optimal"
        timings["lmi"] = time.perf_counter() - t1
        t2 = time.perf_counter()
        K_y = K_x @ np.linalg.inv(plant.C2)
        ctrl = Controller.static(K_y)
    else:
        opt_s, bound_s, v2, status, lyap_active = _optimum_and_certificate(pr, method, solver, backoff, fixed_hinf_s)
        timings["lmi"] = time.perf_counter() - t1
        t2 = time.perf_counter()
        optimum = _to_original(pr, method, opt_s)
        bound = _to_original(pr, method, bound_s)
        ctrl, K_y = _controller_of(plant, S, v2, output_feedback)
    checks, poles, metrics, achieved = _verify(plant, ctrl, method, cons, bound, optimum, K_y, S, lyap_active)
    timings["verify"] = time.perf_counter() - t2
    timings["total"] = time.perf_counter() - t0
    bad = [c for c in checks if not c.ok]
    reason = "; ".join(f"{c.name}: {c.note}" for c in bad)
    result = SynthesisResult(
        method=method, structure="output_feedback" if output_feedback else "state_feedback",
        controller=ctrl, K=K_y, u_names=plant.u_names, y_names=plant.y_names,
        optimum=optimum, bound=bound, achieved=achieved, verified=not bad, reason=reason,
        solver=solver, solver_status=status, checks=tuple(checks), closed_loop_poles=poles,
        metrics=metrics, constraints=cons, scaling=S.kind, timings_s=timings, extra=extra,
    )
    if bad and raise_unverified:
        raise VerificationError(f"the {method} design failed verification: {reason}", field="method")
    return result


def _checked_request(plant: GeneralizedPlant, method: str, solver: str, backoff: float,
                     constraints: Constraints | Mapping[str, Any] | None) -> tuple[Constraints, bool]:
    """Refuse a bad request (naming the field); the constraints with the method's defaults, and
    whether the design is output feedback (the measurements do not give the state)."""
    if method not in METHODS:
        raise InvalidParameterError(f"unknown method {method!r}; choose one of {list(METHODS)}", field="method")
    if solver not in lmi.SOLVERS:
        raise InvalidParameterError(f"unknown solver {solver!r}; choose one of {sorted(lmi.SOLVERS)}", field="solver")
    if not (0 < backoff < 0.2):
        raise InvalidParameterError("backoff must be in (0, 0.2)", field="backoff")
    cons = constraints if isinstance(constraints, Constraints) else Constraints.from_dict(constraints)
    check_stabilisable(plant)
    output_feedback = not plant.state_measured()
    if output_feedback:
        check_detectable(plant)
    if method == "bmax" and plant.cutting is None:
        raise InvalidParameterError(
            "bmax needs a cutting channel (a model with roles, or \"cutting\" in the plant)", field="plant.cutting"
        )
    if method == "bmax" and plant.cutting is not None and (plant.cutting.Cz.shape[0] != 1 or plant.cutting.Bw.shape[1] != 1):
        raise InvalidParameterError("the cutting channel must be single-input single-output", field="roles.cutting_output")
    if cons.max_control_gain is not None and output_feedback:
        raise InvalidParameterError(
            "max_control_gain applies to state feedback only (the measurements do not give the state)",
            field="constraints.max_control_gain",
        )
    if cons.max_hinf is not None and method != "mixed":
        raise InvalidParameterError("max_hinf is the mixed method's constraint", field="constraints.max_hinf")
    if method == "bmax" and cons.max_control_hinf is None and cons.max_control_gain is None:
        cons = replace(cons, max_control_hinf=DEFAULT_BMAX_CONTROL_HINF)
    if method == "bmax" and cons.max_natural_frequency_rad_s is None:
        # beyond a few times the fastest modelled pole a reduced model says nothing
        band = BMAX_BAND_FACTOR * float(np.max(np.abs(eigvals(plant.A))))
        cons = replace(cons, max_natural_frequency_rad_s=band)
    return cons, output_feedback


def _scaled_problem(plant: GeneralizedPlant, cons: Constraints, output_feedback: bool, scale: bool,
                    ) -> tuple[_Problem, Scaling]:
    """The scaled problem with its normalised channels (main, effort, cutting) and the scaling."""
    # D22 != 0: design for y~ = y - D22 u, fix up the controller afterwards
    p0 = replace(plant, D22=np.zeros_like(plant.D22)) if np.any(plant.D22 != 0) else plant
    S = choose_scaling(p0) if scale else identity_scaling(p0)
    sp = S.plant(p0)
    main, main_f = _normalise(sp.main_channel())
    effort, effort_f = _normalise(S.channel(p0.effort_channel()))
    if p0.cutting is not None:
        cutting, cutting_f = _normalise(S.channel(p0.cutting))
    else:
        cutting, cutting_f = None, 1.0
    return _Problem(sp, S, output_feedback, main, main_f, effort, effort_f, cutting, cutting_f, cons), S


def _mixed_hinf_bound(pr: _Problem, solver: str) -> float:
    """The mixed method's H-infinity bound in scaled units: the request's, or a factor above the optimum
    (then recorded in ``pr.cons``)."""
    if pr.cons.max_hinf is not None:
        return pr.cons.max_hinf / pr.main_f
    prob, *_rest, gvar, _ = _build(pr, "mixed_gamma", None, solver, LYAP_MAX, None)
    _solve_or_name(prob, solver, "H-infinity optimum for the mixed bound", pr, "hinf", None)
    fixed_hinf_s = DEFAULT_MIXED_HINF_FACTOR * float(gvar.value)
    pr.cons = replace(pr.cons, max_hinf=fixed_hinf_s * pr.main_f)
    return fixed_hinf_s


def _optimum_and_certificate(pr: _Problem, method: str, solver: str, backoff: float, fixed_hinf_s: float | None,
                             ) -> tuple[float, float, Any, str, bool]:
    """The LMI optimum, then a certificate at the backed-off bound (relaxed further if the solver cannot
    reach "optimal" there): (optimum, bound, certificate variables, solver status, Lyapunov bound active),
    in scaled units."""
    lyap_bound = LYAP_MAX
    prob, v, obj, _ = _build(pr, method, None, solver, lyap_bound, fixed_hinf_s)
    try:
        lmi.solve(prob, solver, f"{method} optimum")
    except InfeasibleError:
        # the bound on the Lyapunov matrix may be what is infeasible (non-homogeneous
        # LMIs with aggressive regions need a large X): retry before refusing
        lyap_bound = LYAP_MAX_RETRY
        prob, v, obj, _ = _build(pr, method, None, solver, lyap_bound, fixed_hinf_s)
        _solve_or_name(prob, solver, f"{method} optimum", pr, method, fixed_hinf_s)
    opt_s = float(obj.value)
    lyap_top = float(np.max(np.linalg.eigvalsh(_sym(np.asarray(lmi.sym(v.lyap()).value)))))
    # with the Lyapunov bound active the optimum is that of a restricted problem, not a
    # lower bound on what a controller can achieve
    lyap_active = lyap_top > 0.5 * lyap_bound
    lyap_max2 = min(max(10.0 * lyap_top, 10.0), lyap_bound)
    status = ""
    for attempt in range(3):
        # a relaxed objective gives room for a strictly feasible, well-conditioned
        # certificate; when the solver cannot reach "optimal" there, relax further
        b_try = backoff * 4.0**attempt
        bound_s = _backoff_value(method, opt_s, b_try)
        prob2, v2, obj2, tvar = _build(pr, method, bound_s, solver, lyap_max2, fixed_hinf_s)
        try:
            status = lmi.solve(prob2, solver, f"{method} certificate (back-off) solve")
        except NotConvergedError:
            if attempt == 2:
                raise
            continue
        break
    if tvar.value is None or float(tvar.value) <= 0:
        raise NotConvergedError(f"{method}: no strictly feasible certificate at the backed-off bound", field="solver")
    return opt_s, bound_s, v2, status, lyap_active


def _controller_of(plant: GeneralizedPlant, S: Scaling, v2: Any, output_feedback: bool,
                   ) -> tuple[Controller, FloatArray | None]:
    """The controller of the certificate's variables in the plant's units (and K on y for state feedback)."""
    if output_feedback:
        assert isinstance(v2, lmi.OutputFeedbackVars)
        Ak, Bk, Ck, Dk = S.controller_back(*v2.controller())
        if np.any(plant.D22 != 0):
            Ak, Bk, Ck, Dk = _undo_d22(Ak, Bk, Ck, Dk, plant.D22)
        return Controller(Ak, Bk, Ck, Dk), None
    assert isinstance(v2, lmi.StateFeedbackVars)
    K_y = S.state_gain_back(v2.gain()) @ np.linalg.inv(plant.C2)
    return Controller.static(K_y), K_y


def _bmax_state_feedback(
    plant: GeneralizedPlant, pr: _Problem, solver: str, backoff: float,
) -> tuple[FloatArray, float, float, dict[str, Any]]:
    """The bmax state feedback: LMI starts, refinement on the true b_max, fixed-gain certificate.

    The LMI solves here only provide *starting gains* (an "optimal_inaccurate" start is
    still a start); the returned bound comes from the fixed-gain certificate, solved to
    status "optimal", and the design is verified like any other (see :mod:`bmax`).
    """
    from app.engine.synthesis import bmax as bm

    cons = pr.cons
    starts: list[FloatArray] = []
    lmi_b: float | None = None
    for meth in ("bmax", "hinf"):
        prob, v, obj, _ = _build(pr, meth, None, solver, LYAP_MAX, None)
        try:
            lmi.solve(prob, solver, f"{meth} start for bmax")
        except InfeasibleError:
            raise _name_infeasible(pr, meth, solver, None) from None
        except NotConvergedError:
            if prob.status != "optimal_inaccurate" or v.X.value is None:
                continue
        assert isinstance(v, lmi.StateFeedbackVars)
        starts.append(pr.S.state_gain_back(v.gain()))
        if meth == "bmax" and obj.value is not None:
            lmi_b = _to_original(pr, "bmax", float(obj.value))
    if not starts:
        raise NotConvergedError("bmax: no LMI starting gain could be computed", field="solver")


    def region_penalty(poles: npt.NDArray[np.complex128]) -> float:
        pen = 0.0
        wn = np.abs(poles)
        if cons.min_damping is not None:
            z = float(np.min(-poles.real / np.maximum(wn, 1e-300)))
            pen += max(0.0, cons.min_damping * 1.001 - z)
        if cons.min_decay_rate is not None:
            pen += max(0.0, float(np.max(poles.real)) / cons.min_decay_rate + 1.001)
        if cons.max_natural_frequency_rad_s is not None:
            pen += max(0.0, float(np.max(wn)) / (cons.max_natural_frequency_rad_s * 0.999) - 1.0)
        return pen

    K, _ = bm.refine_state_gain(plant, pr.S, starts, cons.max_control_hinf, cons.max_control_gain, region_penalty)
    opt = bm.certify_fixed_gain(plant, pr.S, K, 0.0, solver)
    bound = bm.certify_fixed_gain(plant, pr.S, K, backoff, solver)
    extra = {"bmax": {"lmi_optimum_b": lmi_b, "starts": len(starts),
                      "note": "LMI start refined on the true b_max; bound certified with the gain fixed"}}
    return K, opt, bound, extra


def _sym(M: FloatArray) -> FloatArray:
    return (M + M.T) / 2


def _solve_or_name(prob: cp.Problem, solver: str, what: str, pr: _Problem, method: str, fixed: float | None) -> None:
    try:
        lmi.solve(prob, solver, what)
    except InfeasibleError:
        raise _name_infeasible(pr, method, solver, fixed) from None


def _undo_d22(Ak: FloatArray, Bk: FloatArray, Ck: FloatArray, Dk: FloatArray, D22: FloatArray) -> tuple[FloatArray, ...]:
    """The controller on y for one designed on y - D22 u."""
    M = np.linalg.inv(np.eye(Dk.shape[0]) + Dk @ D22)
    return (Ak - Bk @ D22 @ M @ Ck, Bk - Bk @ D22 @ M @ Dk, M @ Ck, M @ Dk)


# --------------------------------------------------------------------------- verification

def _verify(
    plant: GeneralizedPlant, ctrl: Controller, method: str, cons: Constraints,
    bound: float, optimum: float, K_y: FloatArray | None, S: Scaling, lyap_active: bool = False,
) -> tuple[list[Check], npt.NDArray[np.complex128], dict[str, Any], float]:
    checks: list[Check] = []
    L = closed_loop(plant, ctrl)
    poles = eigvals(L.A)
    stable = is_stable(L.A)
    worst = float(np.max(poles.real)) if poles.size else -np.inf
    checks.append(Check("stability", None, worst, stable, "" if stable else f"closed-loop pole with Re = {worst:.6g} >= 0"))
    metrics: dict[str, Any] = {}
    if not stable:
        return checks, poles, metrics, float("nan")
    hinf, w_pk = hinf_norm(L)
    h2, h2_note = _h2_or_nan(L)
    metrics["hinf"] = hinf
    metrics["hinf_peak_frequency_rad_s"] = w_pk if np.isfinite(w_pk) else None
    metrics["h2"] = None if np.isnan(h2) else h2
    single = not (cons.region_names() or cons.max_control_gain or cons.max_control_hinf
                  or method in ("mixed", "bmax") or lyap_active)
    achieved: float
    if method == "hinf":
        achieved = hinf
    elif method in ("h2", "mixed"):
        achieved = h2
    else:
        achieved = float("nan")
    if method in ("hinf", "h2", "mixed"):
        ok = achieved <= bound * (1 + VERIFY_RTOL)
        note = "" if ok else f"achieved {achieved:.8g} exceeds the certified bound {bound:.8g}"
        if h2_note and method != "hinf":
            ok, note = False, h2_note
        if ok and single and achieved < optimum * (1 - OPT_RTOL):
            ok, note = False, f"achieved {achieved:.8g} below the LMI optimum {optimum:.8g}: the solver's optimum is wrong"
        checks.append(Check(method, bound, achieved, ok, note))
    if method == "mixed" and cons.max_hinf is not None:
        ok = hinf <= cons.max_hinf * (1 + VERIFY_RTOL)
        checks.append(Check("max_hinf", cons.max_hinf, hinf, ok, "" if ok else "H-infinity bound exceeded"))
    # control effort
    eff = closed_loop(plant, ctrl, plant.effort_channel())
    eff_hinf, _ = hinf_norm(eff)
    metrics["control_hinf"] = eff_hinf
    if cons.max_control_hinf is not None:
        ok = eff_hinf <= cons.max_control_hinf * (1 + VERIFY_RTOL)
        checks.append(Check("max_control_hinf", cons.max_control_hinf, eff_hinf, ok, "" if ok else "control-effort bound exceeded"))
    if cons.max_control_gain is not None and K_y is not None:
        gx = float(np.linalg.norm(K_y @ plant.C2, 2))
        ok = gx <= cons.max_control_gain * (1 + VERIFY_RTOL)
        checks.append(Check("max_control_gain", cons.max_control_gain, gx, ok, "" if ok else "gain bound exceeded"))
    for msg in pole_regions_hold(poles, cons.min_damping, cons.min_decay_rate, cons.max_natural_frequency_rad_s):
        name = msg.split(":")[0]
        checks.append(Check(name, getattr(cons, name), float("nan"), False, msg))
    for name in cons.region_names():
        if not any(c.name == name for c in checks):
            checks.append(Check(name, getattr(cons, name), _region_value(poles, name), True))
    if plant.cutting is not None:
        cm = cutting_metrics(plant, ctrl, L.A)
        metrics.update(cm)
        if method == "bmax":
            achieved = float(cm["b_max"]) if cm["b_max"] is not None else float("nan")
            ok = bool(np.isfinite(achieved) or cm.get("b_max_note") == "no stability limit") and (
                achieved >= bound * (1 - VERIFY_RTOL))
            checks.append(Check("bmax", bound, achieved, ok, "" if ok else f"achieved b_max {achieved:.8g} below the certified {bound:.8g}"))
    return checks, poles, metrics, achieved


def _h2_or_nan(L: LoopChannel) -> tuple[float, str]:
    """The verified H2 norm, or (nan, why) when the Lyapunov equation cannot verify one."""
    try:
        return h2_norm(L), ""
    except NotConvergedError as exc:
        return float("nan"), exc.detail


def _region_value(poles: npt.NDArray[np.complex128], name: str) -> float:
    wn = np.abs(poles)
    if name == "min_damping":
        return float(np.min(np.where(wn > 0, -poles.real / np.where(wn > 0, wn, 1.0), 1.0)))
    if name == "min_decay_rate":
        return float(-np.max(poles.real))
    return float(np.max(wn))


def open_loop_mode_names(plant: GeneralizedPlant) -> modes.ModeSet:
    """The plant's modes named by the participation rule (docs/modes.md) on its measured
    outputs, the cutting channel's output standing for ``y_t`` when it is not measured."""
    tool_row = None if plant.cutting is None else plant.cutting.Cz
    outputs = modes.plant_outputs(plant.y_names, plant.C2, tool_row)
    return modes.name_by_participation(plant.A, np.hstack([plant.B1, plant.B2]), outputs)


def cutting_metrics(plant: GeneralizedPlant, ctrl: Controller, Acl: FloatArray | None = None,
                    open_loop_modes: modes.ModeSet | None = None) -> dict[str, Any]:
    """b_max, tool-mode damping and peak control per cutting force of the closed loop.

    * ``b_max``: :func:`app.engine.stability.bmax.b_max` of the closed-loop cutting channel
      (inf when Re g is never negative);
    * ``tool_mode_zeta``, ``tool_mode_frequency_rad_s``: the closed-loop continuation of
      the open-loop tool mode (homotopy in the gain, :mod:`app.engine.core.modes`); the
      open loop's names are ``open_loop_modes`` or, by default, the participation rule
      on the plant's measured outputs (the cutting output standing for ``y_t``); also
      ``pitching_mode_*``, ``limiting_mode`` (the mode nearest the chatter frequency)
      and ``modes`` (docs/modes.md);
    * ``peak_control_per_cutting_force``: ||T_{u, w_cut}||_inf.
    """
    from app.engine.core.statespace import StateSpace
    from app.engine.stability.bmax import NoStabilityLimitError, b_max

    assert plant.cutting is not None
    cut = closed_loop(plant, ctrl, plant.cutting)
    sys = StateSpace.from_arrays(cut.A, cut.B, cut.C, cut.D, inputs=["w"], outputs=["y_t"], units=plant.units)
    out: dict[str, Any] = {}
    try:
        r = b_max(sys, output="y_t", input="w")
        out["b_max"] = float(r.b_max)
        out["chatter_frequency_rad_s"] = float(r.chatter_frequency_rad_s)
        out["b_max_unit"] = r.b_max_unit
    except NoStabilityLimitError:
        out["b_max"] = float("inf")
        out["chatter_frequency_rad_s"] = None
        out["b_max_note"] = "no stability limit"
    if open_loop_modes is None:
        open_loop_modes = open_loop_mode_names(plant)
    out.update(modes.cutting_mode_metrics(open_loop_modes, plant.A, cut.A, out["chatter_frequency_rad_s"]))
    eff_cut = Channel(plant.cutting.Bw, plant.cutting.Dw21, np.zeros((plant.nu, plant.n)),
                      np.zeros((plant.nu, 1)), np.eye(plant.nu), "u")
    e = closed_loop(plant, ctrl, eff_cut)
    out["peak_control_per_cutting_force"] = hinf_norm(e)[0]
    return out


# --------------------------------------------------------------------------- LQR

def _lqr(plant: GeneralizedPlant, cons: Constraints, solver: str, t0: float) -> SynthesisResult:
    """LQ state feedback by the Riccati equation and by the LMI max trace P, compared.

    Cost J = int (z^T z) dt with z = C1 x + D12 u: Q = C1^T C1, R = D12^T D12,
    N = C1^T D12. The LMI (Willems 1971; Boyd et al. 1994, section 7.2.1) is
    ``maximise trace P`` subject to ``[[A^T P + P A + Q, P B + N], [B^T P + N^T, R]] >= 0``;
    its maximal solution is the stabilising Riccati solution.
    """
    if any(getattr(cons, k) is not None for k in CONSTRAINT_NAMES):
        given = [k for k in CONSTRAINT_NAMES if getattr(cons, k) is not None]
        raise InvalidParameterError(
            f"lqr takes no constraints (got {given}); use h2 with constraints instead", field=f"constraints.{given[0]}"
        )
    if not plant.state_measured():
        raise InvalidParameterError("lqr needs the state measured (C2 square invertible, D21 = D22 = 0)", field="roles.measured")
    if np.any(plant.D11 != 0):
        raise InvalidParameterError("lqr needs D11 = 0 (no direct feedthrough from w to z)", field="plant.D11")
    # the LMI is solved in scaled coordinates: a plant whose dynamic range the scaling
    # cannot represent is refused (naming the matrix) before the Riccati equation, whose
    # own balancing would overflow on it
    S = choose_scaling(plant)
    S.plant(plant)
    A, B, C1, D12 = plant.A, plant.B2, plant.C1, plant.D12
    Q, R, N = C1.T @ C1, D12.T @ D12, C1.T @ D12
    if np.linalg.eigvalsh(R).min() <= 1e-12 * max(1.0, float(np.abs(R).max())):
        raise InvalidParameterError("lqr needs D12 of full column rank (a control weight)", field="weights.control")
    t1 = time.perf_counter()
    try:
        P = scipy.linalg.solve_continuous_are(A, B, Q, R, s=N)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise NotConvergedError(f"the Riccati equation has no stabilising solution ({exc})", field="plant") from exc
    K_are = -np.linalg.solve(R, B.T @ P + N.T)
    t_are = time.perf_counter() - t1
    # LMI in scaled coordinates
    w0 = S.omega0
    As = S.Tinv @ A @ S.T / w0
    Bs = S.Tinv @ B @ S.Su / w0
    Qs = S.T.T @ Q @ S.T / w0
    Ns = S.T.T @ N @ S.Su / w0
    Rs = S.Su @ R @ S.Su / w0
    c = max(float(np.abs(Qs).max()), float(np.abs(Rs).max()), 1e-300)
    Qs, Ns, Rs = Qs / c, Ns / c, Rs / c
    n = plant.n
    Pv = cp.Variable((n, n), symmetric=True, name="P")
    M = cp.bmat([[As.T @ Pv + Pv @ As + Qs, Pv @ Bs + Ns], [Bs.T @ Pv + Ns.T, Rs]])
    prob = cp.Problem(cp.Maximize(cp.trace(Pv)), [lmi.sym(M) >> 0])
    t2 = time.perf_counter()
    status = lmi.solve(prob, solver, "LQ LMI", tol=1e-9, loosest=1e-9)
    t_lmi = time.perf_counter() - t2
    Ps = _sym(np.asarray(Pv.value, dtype=np.float64)) * c
    K_lmi = S.state_gain_back(np.asarray(-np.linalg.solve(Rs * c, Bs.T @ Ps + Ns.T * c), dtype=np.float64))
    P_lmi = S.Tinv.T @ Ps @ S.Tinv
    rel = float(np.linalg.norm(K_lmi - K_are)) / max(float(np.linalg.norm(K_are)), 1e-300)
    K_y = K_are @ np.linalg.inv(plant.C2)
    ctrl = Controller.static(K_y)
    checks: list[Check] = []
    L = closed_loop(plant, ctrl)
    poles = eigvals(L.A)
    stable = is_stable(L.A)
    checks.append(Check("stability", None, float(np.max(poles.real)), stable, "" if stable else "unstable closed loop"))
    checks.append(Check("lqr_gain_agreement", LQR_AGREE_RTOL, rel, rel <= LQR_AGREE_RTOL,
                        "" if rel <= LQR_AGREE_RTOL else f"LMI and Riccati gains differ by {rel:.3g} (relative)"))
    metrics: dict[str, Any] = {}
    bound = float(np.sqrt(max(np.trace(plant.B1.T @ P_lmi @ plant.B1), 0.0)))
    achieved = float("nan")
    if stable:
        achieved, h2_note = _h2_or_nan(L)
        riccati_cost = float(np.sqrt(max(np.trace(plant.B1.T @ P @ plant.B1), 0.0)))
        ok = abs(achieved - riccati_cost) <= 1e-6 * max(riccati_cost, 1e-300) and abs(bound - achieved) <= 1e-4 * max(achieved, 1e-300)
        checks.append(Check("lq_cost", bound, achieved, ok,
                            h2_note or ("" if ok else f"LQ cost by Lyapunov {achieved:.10g}, Riccati {riccati_cost:.10g}, LMI {bound:.10g}")))
        metrics["hinf"] = hinf_norm(L)[0]
        metrics["h2"] = achieved if np.isfinite(achieved) else None
        if plant.cutting is not None:
            metrics.update(cutting_metrics(plant, ctrl, L.A))
    bad = [c for c in checks if not c.ok]
    reason = "; ".join(f"{c.name}: {c.note}" for c in bad)
    res = SynthesisResult(
        method="lqr", structure="state_feedback", controller=ctrl, K=K_y, u_names=plant.u_names,
        y_names=plant.y_names, optimum=bound, bound=bound, achieved=achieved, verified=not bad, reason=reason,
        solver=solver, solver_status=status, checks=tuple(checks), closed_loop_poles=poles, metrics=metrics,
        constraints=cons, scaling=S.kind,
        timings_s={"riccati": t_are, "lmi": t_lmi, "total": time.perf_counter() - t0},
        extra={"lqr": {"K_riccati": (K_are).tolist(), "K_lmi": K_lmi.tolist(), "relative_difference": rel,
                       "convention": "u = K x"}},
    )
    if bad:
        raise VerificationError(f"the lqr design failed verification: {reason}", field="method")
    return res
