"""Candidate effects as parametric corrections of a model response (issue 6, step 4).

Every effect changes the model in one of three ways, which compose:

* a factor on every point of one input's column (``in_mult``: input gain, actuator
  lag, input delay),
* a factor on every point of one output's row (``out_mult``: sensor gain and lag),
* an additive term inside the plant (``add``: an unmodelled mode, a shifted mode, a
  rebuilt rig),

so the augmented response is ``G = Out * (G0 + Add) * In`` at every flat point, with
``G0`` the model's response evaluated once. That is what makes fitting cheap even for
the 186-state rig model: no candidate needs a new frequency response of the model.

Fitting is weighted nonlinear least squares (``scipy.optimize.least_squares``) on the
noise-normalised residual ``sqrt(2) [Re, Im] (G_meas - G) / sigma``, whose sum of
squares is the chi-square of :mod:`.residual`; the inverse of ``J^T J`` at the optimum
is the parameters' covariance (Gauss-Newton approximation, Seber and Wild, Nonlinear
Regression, section 2.1).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from app.engine.core.statespace import ComplexArray, FloatArray
from app.engine.diagnose.residual import Shared, chi_square


@dataclass(frozen=True)
class Components:
    """How one effect changes the response at the flat points (None: no change)."""

    in_mult: ComplexArray | None = None
    out_mult: ComplexArray | None = None
    add: ComplexArray | None = None


@dataclass(frozen=True)
class Effect:
    """One candidate or accepted effect.

    Attributes
    ----------
    kind
        ``"time_delay"``, ``"actuator_lag"``, ``"sensor_lag"``, ``"input_gain"``,
        ``"sensor_gain"``, ``"unmodeled_mode"``, ``"mode_shift"``, ``"parameter_error"``.
    target
        What it acts on: ``{"input": "u"}``, ``{"output": "y_t"}``, ``{"mode_index": 1}``,
        ``{"parameter": "..."}`` or ``{}`` (all channels).
    theta
        Free parameters in the optimiser's coordinates.
    data
        Fixed data of the candidate (the mode's pole and residues, a gauge choice...).
    """

    kind: str
    target: dict[str, Any]
    theta: tuple[float, ...]
    data: dict[str, Any] = field(default_factory=dict)

    @property
    def label(self) -> str:
        t = ", ".join(f"{k}={v}" for k, v in self.target.items())
        return f"{self.kind}({t})" if t else self.kind

    def with_theta(self, theta: Sequence[float]) -> Effect:
        return replace(self, theta=tuple(float(v) for v in theta))


class Kind:
    """Behaviour of one effect kind; subclasses implement the numerics."""

    kind: str = ""
    #: Whether the joint refinement may move this effect's parameters.
    refinable: bool = True

    def components(self, eff: Effect, theta: FloatArray, sh: Shared) -> Components:
        raise NotImplementedError

    def bounds(self, eff: Effect, sh: Shared) -> tuple[FloatArray, FloatArray]:
        n = len(eff.theta)
        return np.full(n, -np.inf), np.full(n, np.inf)

    def parameters(self, eff: Effect, theta: FloatArray) -> dict[str, float]:
        """The public, unit-named parameters (as reported)."""
        raise NotImplementedError

    def diff_step(self, eff: Effect) -> float:
        """Relative finite-difference step of the Jacobian in the parameters (scipy's default for
        exact responses; larger where an evaluation carries its own numerical noise, a rebuild)."""
        return DEFAULT_DIFF_STEP

    def plausibility(self, eff: Effect, sh: Shared) -> str | None:
        """None when the fitted effect is physically plausible, else the reason it is not."""
        return None

    def evidence(self, eff: Effect, sh: Shared) -> str:
        return ""

    def confidence(self, eff: Effect) -> dict[str, dict[str, float]] | None:
        """The kind's own confidence figures, or None to use the fit's covariance."""
        return None

    def confidence_from_cov(self, eff: Effect, cov: FloatArray) -> dict[str, Any] | None:
        """Confidence of structured parameters from the covariance, or None for the generic path."""
        return None


KINDS: dict[str, Kind] = {}
#: scipy's relative step of a forward difference, sqrt(machine epsilon).
DEFAULT_DIFF_STEP = float(np.sqrt(np.finfo(np.float64).eps))


def register(kind: Kind) -> Kind:
    KINDS[kind.kind] = kind
    return kind


@dataclass
class Parts:
    """Accumulated ``In``, ``Out`` and ``Add`` of a set of effects."""

    in_mult: ComplexArray
    out_mult: ComplexArray
    add: ComplexArray

    @classmethod
    def identity(cls, n: int) -> Parts:
        return cls(np.ones(n, dtype=np.complex128), np.ones(n, dtype=np.complex128), np.zeros(n, dtype=np.complex128))

    def combine(self, c: Components) -> Parts:
        return Parts(
            self.in_mult if c.in_mult is None else self.in_mult * c.in_mult,
            self.out_mult if c.out_mult is None else self.out_mult * c.out_mult,
            self.add if c.add is None else self.add + c.add,
        )

    def response(self, G0: ComplexArray) -> ComplexArray:
        return self.out_mult * (G0 + self.add) * self.in_mult


def parts_of(effects: Sequence[Effect], sh: Shared) -> Parts:
    p = Parts.identity(sh.n)
    for e in effects:
        p = p.combine(KINDS[e.kind].components(e, np.asarray(e.theta, dtype=np.float64), sh))
    return p


def response_of(effects: Sequence[Effect], sh: Shared) -> ComplexArray:
    """The augmented response at the flat points, ``Out (G0 + Add) In``."""
    return parts_of(effects, sh).response(sh.G0)


def normalised_residual(G: ComplexArray, sh: Shared) -> FloatArray:
    r = (sh.Gm - G) / sh.sigma
    return np.sqrt(2.0) * np.concatenate([r.real, r.imag])


@dataclass(frozen=True)
class Fit:
    """Result of fitting some effects with the others fixed."""

    effects: tuple[Effect, ...]
    chi_square: float
    covariance: FloatArray | None
    success: bool
    message: str
    #: Accepted effects re-fitted together with the candidate, if they were.
    others: tuple[Effect, ...] = ()


def fit_effects(
    free: Sequence[Effect],
    fixed: Sequence[Effect],
    sh: Shared,
    max_nfev: int = 200,
) -> Fit:
    """Weighted nonlinear least squares of the ``free`` effects' parameters, ``fixed`` held.

    Returns the fitted effects, the chi-square and the Gauss-Newton covariance of the
    concatenated parameters.
    """
    base = parts_of(fixed, sh)
    kinds = [KINDS[e.kind] for e in free]
    sizes = [len(e.theta) for e in free]
    x0 = np.concatenate([np.asarray(e.theta, dtype=np.float64) for e in free]) if free else np.zeros(0)
    if x0.size == 0:
        chi = chi_square(sh.Gm - base.response(sh.G0), sh.sigma)
        return Fit(tuple(free), chi, None, True, "nothing to fit")
    los, his, steps = [], [], []
    for k, e in zip(kinds, free, strict=True):
        lo, hi = k.bounds(e, sh)
        los.append(lo)
        his.append(hi)
        steps.append(np.full(len(e.theta), k.diff_step(e)))
    lo = np.concatenate(los)
    hi = np.concatenate(his)
    span = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
    x0 = np.clip(x0, np.where(np.isfinite(lo), lo + 1e-9 * span, lo), np.where(np.isfinite(hi), hi - 1e-9 * span, hi))

    def split(x: FloatArray) -> list[FloatArray]:
        out, k = [], 0
        for n in sizes:
            out.append(x[k : k + n])
            k += n
        return out

    def fun(x: FloatArray) -> FloatArray:
        p = base
        for kind, e, th in zip(kinds, free, split(x), strict=True):
            p = p.combine(kind.components(e, th, sh))
        return normalised_residual(p.response(sh.G0), sh)

    with np.errstate(all="ignore"):
        res = least_squares(fun, x0, bounds=(lo, hi), x_scale="jac", max_nfev=max_nfev, method="trf",
                            diff_step=np.concatenate(steps))
    x = res.x
    fitted = tuple(e.with_theta(th.tolist()) for e, th in zip(free, split(x), strict=True))
    chi = float(np.sum(res.fun**2))
    cov: FloatArray | None
    try:
        cov = gauss_newton_covariance(np.asarray(res.jac))
    except (np.linalg.LinAlgError, ValueError):
        cov = None
    return Fit(fitted, chi, cov, bool(res.success), str(res.message))


def gauss_newton_covariance(J: FloatArray) -> FloatArray:
    """``(J^T J)^+`` computed on the column-equilibrated Jacobian, so that parameters of very different
    scales (a delay in s beside a modulus in Pa) keep their variances: a pseudo-inverse of the raw
    ``J^T J`` would drop the small-curvature direction as rank deficiency (a 1e-28 eigenvalue ratio)."""
    d = np.sqrt(np.sum(J * J, axis=0))
    d = np.where(d > 0, d, 1.0)
    Js = J / d
    return np.linalg.pinv(Js.T @ Js, rcond=1e-12) / np.outer(d, d)


def public_confidence(eff: Effect, cov: FloatArray | None, scale: float = 1.0) -> dict[str, Any]:
    """Standard deviations and 95 % intervals of the public parameters (delta method)."""
    kind = KINDS[eff.kind]
    own = kind.confidence(eff)
    if own is not None:
        return own
    th = np.asarray(eff.theta, dtype=np.float64)
    if cov is not None:
        structured = kind.confidence_from_cov(eff, cov * scale)
        if structured is not None:
            return structured
    base = kind.parameters(eff, th)
    names = [k for k, v in base.items() if isinstance(v, (int, float)) and not isinstance(v, bool)]
    if cov is None or th.size == 0:
        return {}
    Jp = np.zeros((len(names), th.size))
    for j in range(th.size):
        h = 1e-6 * max(1.0, abs(th[j]))
        tp = th.copy()
        tp[j] += h
        pp = kind.parameters(eff, tp)
        for i, nm in enumerate(names):
            Jp[i, j] = (float(pp[nm]) - float(base[nm])) / h
    C = Jp @ (cov * scale) @ Jp.T
    out = {}
    for i, nm in enumerate(names):
        if np.all(Jp[i] == 0):
            continue
        sd = float(np.sqrt(max(C[i, i], 0.0)))
        v = float(base[nm])
        out[nm] = {"std": sd, "ci95_low": v - 1.96 * sd, "ci95_high": v + 1.96 * sd}
    return out
