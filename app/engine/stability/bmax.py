"""The stability-lobe limit b_max of a cutting transfer function.

For regenerative chatter in orthogonal cutting with one oriented transfer function G
(tool-tip displacement over cutting force, the source's g_yt,w of eq. (5.15)), the
characteristic equation ``1 + K_f b (1 - exp(-s tau)) G(s) = 0`` has, for any delay,
its stability boundary at ``b_lim(omega) = -1 / (2 K_f Re G(j omega))``. The depth
below which cutting is stable at every spindle speed is therefore

    b_max = K_f b_lim,min = -1 / (2 min_omega Re G(j omega))

(Tlusty's absolute stability limit; the source's b_K,max of section 5.3, in force per
length). This module finds that minimum exactly: the real part is sampled on a grid
placed by the poles' bandwidths so that every local minimum is bracketed, and each
bracket is refined by a root search on d Re G / d omega to 1e-9 relative in omega.

References
----------
Tlusty, J. and Polacek, M. (1963), "The stability of machine tools against
self-excited vibrations in machining".
Altintas, Y. (2012), *Manufacturing Automation*, 2nd ed., section 3.7 (turning).
Source, chapter 5, section 5.3 and eqs. (5.14), (5.15), (5.20).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.linalg
import scipy.optimize

from app.engine.core.errors import (
    EngineError,
    InvalidParameterError,
    NonFiniteError,
    UnstableModelError,
)
from app.engine.core.frequency import FrequencyEvaluator, balanced, direct_response, evaluator
from app.engine.core.statespace import ComplexArray, FloatArray, StateSpace, sort_poles

#: Relative tolerance in omega of each refined minimum.
OMEGA_RTOL = 1e-9
#: Relative agreement required between the fast and the direct Re G at the minimum.
VERIFY_RTOL = 1e-8
#: Agreement (relative to |G|) of the modal form with direct solves for it to be used.
MODAL_CHECK_RTOL = 1e-9


class NoStabilityLimitError(EngineError):
    """A channel whose real part is never negative: chatter-free at every depth."""

    code = "NoStabilityLimit"


@dataclass(frozen=True)
class BMaxResult:
    """The stability-lobe limit of one channel.

    Attributes
    ----------
    b_max
        -1 / (2 min Re G), force per length in the model's units (``b_max_unit``).
    b_max_unit
        ``"N/mm"`` for a model in N and mm, ``"N/m"`` for SI, ...
    chatter_frequency_rad_s
        The frequency at which Re G is smallest.
    min_real_part
        min Re G(j omega), length per force in the model's units.
    depth_limit
        b_max / K_f (length, model units) when a cutting coefficient was given, else None.
    depth_limit_unit
        The model's length unit when ``depth_limit`` is given.
    cutting_coefficient
        K_f used, force per length squared in the model's units, or None.
    output, input
        The channel.
    local_minima_rad_s
        The refined local minima of Re G that could hold the global one (ascending
        omega), for inspection.
    verified_rtol
        Relative disagreement |G_fast - G_direct| / |G| at the chatter frequency between
        the modal/Schur evaluation and a dense direct solve (a measure of how far the
        model's conditioning lets b_max be trusted).
    """

    b_max: float
    b_max_unit: str
    chatter_frequency_rad_s: float
    min_real_part: float
    depth_limit: float | None
    depth_limit_unit: str | None
    cutting_coefficient: float | None
    output: str
    input: str
    local_minima_rad_s: tuple[float, ...]
    verified_rtol: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready plain types (the API answer and the CLI ``--json``)."""
        return {
            "b_max": self.b_max,
            "b_max_unit": self.b_max_unit,
            "chatter_frequency_rad_s": self.chatter_frequency_rad_s,
            "min_real_part": self.min_real_part,
            "depth_limit": self.depth_limit,
            "depth_limit_unit": self.depth_limit_unit,
            "cutting_coefficient": self.cutting_coefficient,
            "output": self.output,
            "input": self.input,
            "local_minima_rad_s": list(self.local_minima_rad_s),
            "verified_rtol": self.verified_rtol,
        }


def force_per_length_unit(units: dict[str, str]) -> str:
    """``"N/mm"`` style unit of b for a model's units."""
    return f"{units.get('force', 'N')}/{units.get('length', 'm')}"


def cutting_coefficient_to_model_units(value_N_per_mm2: float, units: dict[str, str]) -> float:
    """Convert a specific cutting force K_f from N/mm^2 to the model's force/length^2.

    Parameters
    ----------
    value_N_per_mm2
        K_f in N/mm^2 (the machining handbooks' unit; 2000 N/mm^2 for steel).
    units
        The model's ``units``.
    """
    from app.engine.core.statespace import FORCE_UNITS, LENGTH_UNITS

    force_to_N = FORCE_UNITS[units.get("force", "N")]
    length_to_m = LENGTH_UNITS[units.get("length", "m")]
    si = value_N_per_mm2 * 1e6  # N/m^2
    return float(si * length_to_m**2 / force_to_N)


class ChannelResponse:
    """G(j omega) and dG/d omega of one SISO channel, from one decomposition of A.

    The model is balanced first (:func:`balanced`). The modal form (pole-residue sum,
    O(n) per frequency) is used when it agrees with dense direct solves to
    ``MODAL_CHECK_RTOL`` relative to |G| at the lightly damped resonances and a few
    other frequencies; otherwise the Schur form of
    :func:`app.engine.core.frequency.evaluator`. Large FE models have eigenvector matrices
    too ill-conditioned for the core evaluator's fixed limit (1e7) while their residues
    are still accurate; the direct check is what decides here.
    """

    def __init__(self, sys: StateSpace) -> None:
        if len(sys.inputs) != 1 or len(sys.outputs) != 1:
            raise InvalidParameterError("ChannelResponse needs a single-input single-output model")
        self.sys = balanced(sys)
        self.ev: FrequencyEvaluator = self._modal() or evaluator(self.sys, "schur")
        self.d = float(sys.D[0, 0])

    def _modal(self) -> FrequencyEvaluator | None:
        sys = self.sys
        lam, V = np.linalg.eig(sys.A)
        try:
            right = np.linalg.solve(V, sys.B.astype(np.complex128))
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(right)):
            return None
        ev = FrequencyEvaluator("modal", sys.D, poles=lam, left=sys.C @ V, right=right)
        osc = lam[(lam.imag > 0)]
        if osc.size:
            zeta = -osc.real / np.abs(osc)
            light = osc[np.argsort(zeta)][:6]
            pts = [abs(p) for p in light] + [abs(p.imag) + abs(p.real) for p in light]
        else:
            pts = []
        mags = np.abs(lam[lam != 0])
        if mags.size:
            pts += [float(np.min(mags)) * 0.5, float(np.median(mags)), float(np.max(mags))]
        for w in pts:
            s = 1j * float(w)
            if np.any(np.abs(s - lam) == 0):
                continue
            ref = complex(direct_response(sys, s)[0, 0])
            got = complex(ev.at_s(np.array([s]))[0, 0, 0])
            if not np.isfinite(got) or abs(got - ref) > MODAL_CHECK_RTOL * max(abs(ref), 1e-300):
                return None
        return ev

    def value(self, omega_rad_s: npt.ArrayLike) -> ComplexArray:
        """G(j omega), shape (F,)."""
        return self.ev.at(np.atleast_1d(np.asarray(omega_rad_s, dtype=np.float64)))[0, 0, :]

    def derivative(self, omega_rad_s: npt.ArrayLike) -> ComplexArray:
        """dG/d omega = -j C (j omega I - A)^-2 B, shape (F,)."""
        w = np.atleast_1d(np.asarray(omega_rad_s, dtype=np.float64))
        s = (1j * w).astype(np.complex128)
        ev = self.ev
        if ev.method == "modal":
            assert ev.poles is not None and ev.left is not None and ev.right is not None
            r = ev.left[0, :] * ev.right[:, 0]
            out = np.empty(s.size, dtype=np.complex128)
            chunk = max(1, 2_000_000 // max(1, r.size))
            for start in range(0, s.size, chunk):
                sl = slice(start, min(s.size, start + chunk))
                den = s[sl, None] - ev.poles[None, :]
                out[sl] = -1j * np.sum(r[None, :] / den**2, axis=1)
            return out
        assert ev.T is not None and ev.ZhB is not None and ev.CZ is not None
        return 1j * _schur_second_resolvent(ev.T, ev.ZhB[:, 0], ev.CZ[0, :], s)


def _schur_second_resolvent(T: ComplexArray, b: ComplexArray, c: ComplexArray, s: ComplexArray) -> ComplexArray:
    """-c^T (sI - T)^-2 b for upper-triangular T, vectorised over s (= dG/ds)."""
    n = b.size
    f = s.size
    diag = np.diag(T)
    x = np.zeros((n, f), dtype=np.complex128)
    for k in range(n - 1, -1, -1):
        rhs = np.full(f, b[k], dtype=np.complex128)
        if k < n - 1:
            rhs += T[k, k + 1 :] @ x[k + 1 :]
        x[k] = rhs / (s - diag[k])
    y = np.zeros((n, f), dtype=np.complex128)
    for k in range(n - 1, -1, -1):
        rhs = x[k].copy()
        if k < n - 1:
            rhs += T[k, k + 1 :] @ y[k + 1 :]
        y[k] = rhs / (s - diag[k])
    return -(c @ y)


def check_stable(sys: StateSpace, what: str = "b_max") -> ComplexArray:
    """The poles of ``sys``; raise UnstableModelError naming any with Re >= 0."""
    poles = sort_poles(np.linalg.eigvals(sys.A))
    bad = poles[poles.real >= 0.0]
    if bad.size:
        shown = ", ".join(_fmt_pole(p) for p in bad[bad.imag >= 0][:6])
        raise UnstableModelError(
            f"{what} needs a stable model; {bad.size} pole(s) have non-negative real part: {shown}",
            field="model",
        )
    return poles


def _fmt_pole(p: complex) -> str:
    if abs(p.imag) < 1e-12 * max(1.0, abs(p)):
        return f"{p.real:.6g}"
    return f"{p.real:.6g}±{abs(p.imag):.6g}j"


def omega_grid(poles: npt.ArrayLike, per_mode: int = 61, per_decade: int = 60) -> FloatArray:
    """Frequencies (rad/s) fine enough to bracket every local extremum of a response.

    A mode sigma ± j omega_d shapes the response over a few half-bandwidths sigma
    around |lambda|; there ``per_mode`` points are placed on a sinh-stretched
    spacing (densest, about sigma / 2, at the centre, reaching 60 sigma); pairs with
    zeta >= 0.7 and real poles are smooth on the global grid. A global
    logarithmic grid from 1e-3 of the lowest to 1e2 of the highest pole magnitude
    covers the rest; omega = 0 is included.
    """
    p = np.asarray(poles, dtype=np.complex128)
    mags = np.abs(p)
    mags = mags[mags > 0]
    if mags.size == 0:
        lo, hi = 1e-3, 1e3
    else:
        lo, hi = float(mags.min()) * 1e-3, float(mags.max()) * 1e2
    decades = max(1.0, np.log10(hi / lo))
    pieces = [np.array([0.0]), np.logspace(np.log10(lo), np.log10(hi), int(decades * per_decade) + 1)]
    u = np.linspace(-1.0, 1.0, per_mode)
    stretch = 60.0 * np.sinh(4.0 * u) / np.sinh(4.0)
    # well-damped pairs and real poles are smooth on the logarithmic grid
    for lam in p[(p.imag > 0) & (-p.real < 0.7 * np.abs(p))]:
        sigma = max(-lam.real, 1e-12 * abs(lam))
        centre = abs(lam)
        for c in {centre, abs(lam.imag)}:
            pts = c + sigma * stretch
            pieces.append(pts[pts > 0])
    w = np.unique(np.concatenate(pieces))
    return w


def real_part_minima(resp: ChannelResponse, poles: ComplexArray) -> tuple[FloatArray, FloatArray]:
    """Every local minimum of Re G(j omega) on [0, inf), refined in omega.

    Returns
    -------
    omega_rad_s, values
        Ascending local-minimum frequencies and Re G there. omega = 0 appears when Re G
        increases from zero frequency.
    """
    w = omega_grid(poles)
    w = w[w > 0]  # Re G is even in omega: omega = 0 is always stationary, handled below
    dre = resp.derivative(w).real
    re = resp.value(w).real
    found_w: list[float] = []
    # an interior minimum: d Re G / d omega goes from negative to non-negative
    neg = dre < 0
    idx = np.nonzero(neg[:-1] & ~neg[1:])[0]
    # Only brackets that can hold the global minimum are refined: on this grid Re G
    # changes by a few per cent between neighbouring points near a minimum, so a
    # bracket whose grid value is above half the lowest grid value cannot win.
    best = float(np.min(re))
    if best < 0:
        idx = idx[np.minimum(re[idx], re[idx + 1]) <= 0.5 * best]
    for i in idx:
        a, b = float(w[i]), float(w[i + 1])
        if dre[i + 1] == 0.0:
            found_w.append(b)
            continue
        root = scipy.optimize.brentq(
            lambda x: float(resp.derivative(np.array([x]))[0].real), a, b,
            xtol=1e-14 * max(b, 1e-300), rtol=4 * np.finfo(float).eps, maxiter=200,
        )
        found_w.append(float(root))
    if dre[0] > 0:  # Re G rises from omega = 0: the end point is a (boundary) minimum
        found_w.insert(0, 0.0)
    if not found_w:
        # monotone decreasing to the last grid point: the infimum is Re G(inf) = D
        return np.array([float(w[-1])]), np.array([float(re[-1])])
    fw = np.array(sorted(set(found_w)))
    return fw, resp.value(fw).real


def b_max(
    sys: StateSpace,
    output: str = "y_t",
    input: str = "w",
    cutting_coefficient: float | None = None,
) -> BMaxResult:
    """Stability-lobe limit b_max = -1 / (2 min_omega Re G(j omega)) of one channel.

    Parameters
    ----------
    sys
        A stable model; G is its channel from ``input`` (a force) to ``output`` (a
        displacement), in the model's units.
    output, input
        Channel names (default the source's cutting transfer function g_yt,w).
    cutting_coefficient
        Optional specific cutting force K_f in the model's force per length squared
        (see :func:`cutting_coefficient_to_model_units`); gives ``depth_limit``.

    Returns
    -------
    BMaxResult

    Raises
    ------
    UnknownChannelError
        ``output`` or ``input`` not in the model (``field`` is ``"output"``/``"input"``).
    UnstableModelError
        The model has a pole with non-negative real part (named in the message).
    NoStabilityLimitError
        Re G is never negative: no chatter at any depth (``field="output"``).
    NotConvergedError
        The fast and the direct evaluation of Re G at the minimum disagree.

    Notes
    -----
    For a single mode G = 1 / (m s^2 + c s + k), b_max = 2 k zeta (1 + zeta) at
    omega_c = omega_n sqrt(1 + 2 zeta) (Tlusty). The source reports b_K,max = 180 N/mm
    for base PD control and 339 N/mm at optimal tool-mode damping (section 5.3).

    References
    ----------
    Source, section 5.3; Altintas (2012), eq. (3.49).
    """
    sub = sys.select([output], [input])
    if cutting_coefficient is not None:
        if not np.isfinite(cutting_coefficient):
            raise NonFiniteError("cutting_coefficient must be finite", field="cutting_coefficient")
        if cutting_coefficient <= 0:
            raise InvalidParameterError("cutting_coefficient must be > 0", field="cutting_coefficient")
    poles = check_stable(sub)
    resp = ChannelResponse(sub)
    wmin, vals = real_part_minima(resp, poles)
    d = float(sub.D[0, 0])
    scale = float(np.max(np.abs(resp.value(np.abs(poles[poles.imag >= 0]))))) if poles.size else 1.0
    k = int(np.argmin(vals))
    min_re = float(vals[k])
    w_c = float(wmin[k])
    if not min_re < -1e-14 * max(scale, abs(d), 1e-300):
        raise NoStabilityLimitError(
            f"Re G of {output}/{input} is never negative (its minimum is {min_re:.6g} at "
            f"{w_c:.6g} rad/s): there is no chatter limit for this channel",
            field="output",
        )
    if d < 0 and d <= min_re:
        raise NoStabilityLimitError(
            f"Re G of {output}/{input} approaches its infimum {d:.6g} (the feedthrough D) only "
            "as omega -> infinity; b_max is not attained",
            field="output",
        )
    verified = _verify_minimum(sub, resp, w_c, min_re)
    bm = -1.0 / (2.0 * min_re)
    depth = None if cutting_coefficient is None else bm / float(cutting_coefficient)
    return BMaxResult(
        b_max=bm,
        b_max_unit=force_per_length_unit(sub.units),
        chatter_frequency_rad_s=w_c,
        min_real_part=min_re,
        depth_limit=depth,
        depth_limit_unit=sub.units.get("length") if depth is not None else None,
        cutting_coefficient=None if cutting_coefficient is None else float(cutting_coefficient),
        output=output,
        input=input,
        local_minima_rad_s=tuple(float(x) for x in wmin),
        verified_rtol=verified,
    )


def _verify_minimum(sub: StateSpace, resp: ChannelResponse, w_c: float, min_re: float) -> float:
    """Check Re G at the minimum by a dense direct solve, and that it is a minimum.

    The two evaluations (modal/Schur form versus LU of j omega I - A, both on the
    balanced model) must agree to ``VERIFY_RTOL`` relative to |G|, or, for an
    ill-conditioned model, to 100 eps cond(j omega I - A), the accuracy any
    backward-stable method can promise there. Returns the relative disagreement.
    """
    from app.engine.core.errors import NotConvergedError

    bal = resp.sys
    s = 1j * w_c
    g_ref = complex(direct_response(bal, s)[0, 0])
    ref = g_ref.real
    g_fast = complex(resp.value(np.array([w_c]))[0])
    mag = max(abs(g_ref), 1e-300)
    disagreement = abs(g_fast - g_ref) / mag
    tol = VERIFY_RTOL
    if disagreement > tol:
        cond = float(np.linalg.cond(s * np.eye(bal.n_states) - bal.A))
        tol = max(tol, 100.0 * np.finfo(float).eps * cond)
    if disagreement > tol or abs(ref - min_re) > max(tol * mag, VERIFY_RTOL * abs(ref)):
        raise NotConvergedError(
            f"Re G at {w_c:.9g} rad/s: fast evaluation {min_re:.12g}, direct solve {ref:.12g}; "
            "the model is too ill-conditioned for a verified b_max",
            field="model",
        )
    if w_c > 0:
        h = max(w_c * 1e-6, 1e-12)
        for side in (w_c - h, w_c + h):
            if side <= 0:
                continue
            v = float(direct_response(bal, 1j * side)[0, 0].real)
            if v < ref - max(tol * mag, VERIFY_RTOL * abs(ref)):
                raise NotConvergedError(
                    f"Re G at {side:.9g} rad/s ({v:.12g}) is below the refined minimum "
                    f"({ref:.12g}); minimum search failed",
                    field="model",
                )
    return float(disagreement)


def real_part_curve(sys: StateSpace, omega_rad_s: npt.ArrayLike, output: str = "y_t",
                    input: str = "w") -> FloatArray:
    """Re G(j omega) of one channel (for plotting beside b_max)."""
    sub = sys.select([output], [input])
    return ChannelResponse(sub).value(omega_rad_s).real


__all__ = [
    "BMaxResult",
    "ChannelResponse",
    "NoStabilityLimitError",
    "b_max",
    "check_stable",
    "cutting_coefficient_to_model_units",
    "force_per_length_unit",
    "omega_grid",
    "real_part_curve",
    "real_part_minima",
]
