"""Optimal derivative gain K_D of the local PD loop (source, section 5.3).

K_D is varied to maximise the damping ratio of the tool bending mode; the design is
judged by the stability-lobe limit b_max of the cutting transfer function g_yt,w.
High gains pin the structure at the actuator: the tool-mode branch of the root locus
turns back towards an open-loop zero, so the damping has an interior maximum.

All gains enter through the rank-one update A(K_D) = A0 + K_D b c^T
(:mod:`app.engine.stability.rootlocus`). The cutting transfer function at any K_D follows from
four open-loop modal sums by the Sherman-Morrison formula

    G_K(s) = g_tw(s) + K g_tb(s) g_cw(s) / (1 - K g_cb(s)),

with g_xy(s) = x^T (sI - A0)^-1 y for the output row c_t, the input column b_w and the
loop vectors b, c; so a b_max costs O(n) per frequency instead of a new
eigen-decomposition. Every reported b_max is checked against a dense direct solve of
the full closed loop at its chatter frequency, and the optimal-damping pole against a
direct eig of A(K_opt).

References
----------
Source, section 5.3, Figs. 5.7-5.9; eqs. (5.7)-(5.9), (5.15).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.linalg
import scipy.optimize

from app.engine.core.errors import InvalidParameterError, NotConvergedError, UnstableModelError
from app.engine.core.statespace import ComplexArray, FloatArray, StateSpace
from app.engine.core.threads import blas_threads
from app.engine.stability.bmax import force_per_length_unit, omega_grid
from app.engine.stability.rootlocus import (
    RankOneLoop,
    RootLocus,
    affine_root_locus,
    label_branches,
    rank_one_factor,
)

#: The source's figures (section 5.3), in N/mm.
PUBLISHED_B_MAX_BASE_N_PER_MM = 180.0
PUBLISHED_B_MAX_OPT_N_PER_MM = 339.0


@dataclass(frozen=True)
class PDOptimum:
    """The optimal-damping and the maximal-b_max derivative gains of a rig.

    Attributes
    ----------
    kd_opt, zeta_opt, pole_opt
        K_D (N s/m) maximising the tool-mode damping ratio, the ratio and the pole.
    b_max_at_opt, b_max_base, b_max_max
        b_max at K_opt, at the rig's base K_D and at ``kd_for_max_b_max``, in
        ``b_max_unit`` (the model's force per length).
    kd_base, zeta_base
        The rig's own K_D and the tool-mode damping there.
    kd_for_max_b_max
        K_D maximising b_max itself (it differs from kd_opt: b_max also depends on the
        tool-tip residue and on the other modes).
    curve_kd, curve_zeta, curve_b_max
        Tool-mode damping and b_max over a K_D grid, for plotting.
    interior_damping_maximum
        True when the damping maximum lies strictly inside the searched K_D range.
    pinning_zero, pinning_kd, pinning_distance
        The transmission zero the tool branch approaches, the large K_D it was followed
        to, and the remaining distance |pole - zero| there (rad/s).
    """

    kd_opt: float
    zeta_opt: float
    pole_opt: complex
    b_max_at_opt: float
    kd_base: float
    zeta_base: float
    b_max_base: float
    kd_for_max_b_max: float
    b_max_max: float
    b_max_unit: str
    curve_kd: FloatArray
    curve_zeta: FloatArray
    curve_b_max: FloatArray
    interior_damping_maximum: bool
    pinning_zero: complex | None
    pinning_kd: float
    pinning_distance: float
    kd_range: tuple[float, float]
    chatter_frequency_at_opt_rad_s: float
    chatter_frequency_base_rad_s: float

    @property
    def ratio_opt_to_base(self) -> float:
        return self.b_max_at_opt / self.b_max_base

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the API's pd-optimum answer."""
        to_n_per_mm = _to_n_per_mm(self.b_max_unit)
        return {
            "kd_opt": self.kd_opt,
            "zeta_opt": self.zeta_opt,
            "pole_opt": {"real": self.pole_opt.real, "imag": self.pole_opt.imag},
            "b_max_at_opt": self.b_max_at_opt,
            "kd_base": self.kd_base,
            "zeta_base": self.zeta_base,
            "b_max_base": self.b_max_base,
            "kd_for_max_b_max": self.kd_for_max_b_max,
            "b_max_max": self.b_max_max,
            "b_max_unit": self.b_max_unit,
            "kd_unit": "N s/m",
            "ratio_opt_to_base": self.ratio_opt_to_base,
            "kd_difference_b_max_vs_damping": self.kd_for_max_b_max - self.kd_opt,
            "chatter_frequency_at_opt_rad_s": self.chatter_frequency_at_opt_rad_s,
            "chatter_frequency_base_rad_s": self.chatter_frequency_base_rad_s,
            "curve": {"kd": self.curve_kd.tolist(), "zeta": self.curve_zeta.tolist(),
                      "b_max": self.curve_b_max.tolist()},
            "interior_damping_maximum": self.interior_damping_maximum,
            "pinning": {
                "zero": None if self.pinning_zero is None else
                {"real": self.pinning_zero.real, "imag": self.pinning_zero.imag},
                "kd": self.pinning_kd, "distance_rad_s": self.pinning_distance,
            },
            "kd_range": list(self.kd_range),
            "published": {
                "b_max_base_N_per_mm": PUBLISHED_B_MAX_BASE_N_PER_MM,
                "b_max_opt_N_per_mm": PUBLISHED_B_MAX_OPT_N_PER_MM,
                "ratio": PUBLISHED_B_MAX_OPT_N_PER_MM / PUBLISHED_B_MAX_BASE_N_PER_MM,
                "b_max_base_here_N_per_mm": None if to_n_per_mm is None else self.b_max_base * to_n_per_mm,
                "b_max_opt_here_N_per_mm": None if to_n_per_mm is None else self.b_max_at_opt * to_n_per_mm,
            },
        }


def _to_n_per_mm(unit: str) -> float | None:
    from app.engine.core.statespace import FORCE_UNITS, LENGTH_UNITS

    try:
        force, length = unit.split("/")
        return FORCE_UNITS[force] / LENGTH_UNITS[length] * 1e-3
    except (ValueError, KeyError):
        return None


class _KdChannel:
    """g_yt,w of A0 + K b c^T at any K from four open-loop modal sums (Sherman-Morrison)."""

    def __init__(self, A0: FloatArray, b: FloatArray, c: FloatArray, bw: FloatArray, ct: FloatArray,
                 d: float) -> None:
        _, (scale, _p) = scipy.linalg.matrix_balance(A0, permute=False, separate=True)
        s = scale.astype(np.float64)
        A0b = A0 * (1.0 / s)[:, None] * s[None, :]
        lam, V = np.linalg.eig(A0b)
        right = np.linalg.solve(V, np.column_stack([b / s, bw / s]).astype(np.complex128))  # (n, 2)
        left = np.vstack([c * s, ct * s]) @ V  # (2, n)
        self.lam = lam.astype(np.complex128)
        # residues: [cb, cw; tb, tw]
        self.res = left[:, None, :] * right.T[None, :, :]  # (2 out, 2 in, n)
        self.d = d
        self.A0b, self.bb, self.cb, self.bwb, self.ctb = A0b, b / s, c * s, bw / s, ct * s

    def sums(self, omega: FloatArray) -> tuple[ComplexArray, ComplexArray]:
        """(g, g') for the four channels, shape (2, 2, F) each."""
        s = 1j * np.asarray(omega, dtype=np.float64)
        g = np.empty((2, 2, s.size), dtype=np.complex128)
        dg = np.empty_like(g)
        chunk = max(1, 400_000 // max(1, self.lam.size))
        for a in range(0, s.size, chunk):
            sl = slice(a, min(s.size, a + chunk))
            inv = 1.0 / (s[sl, None] - self.lam[None, :])  # (F, n)
            g[:, :, sl] = np.einsum("ijn,fn->ijf", self.res, inv)
            dg[:, :, sl] = -1j * np.einsum("ijn,fn->ijf", self.res, inv * inv)
        return g, dg

    @staticmethod
    def closed(K: float, g: ComplexArray, dg: ComplexArray, d: float) -> tuple[ComplexArray, ComplexArray]:
        """G_K and dG_K/d omega from the sums."""
        gcb, gcw, gtb, gtw = g[0, 0], g[0, 1], g[1, 0], g[1, 1]
        dcb, dcw, dtb, dtw = dg[0, 0], dg[0, 1], dg[1, 0], dg[1, 1]
        den = 1.0 - K * gcb
        G = gtw + K * gtb * gcw / den + d
        dG = dtw + K * ((dtb * gcw + gtb * dcw) * den + K * gtb * gcw * dcb) / den**2
        return G, dG

    def direct(self, K: float, omega: float) -> complex:
        n = self.lam.size
        A = self.A0b + K * np.outer(self.bb, self.cb)
        x = np.linalg.solve(1j * omega * np.eye(n) - A, self.bwb.astype(np.complex128))
        return complex(self.ctb @ x + self.d)


def _b_max_fast(ch: _KdChannel, K: float, w: FloatArray, g: ComplexArray, dg: ComplexArray,
                ) -> tuple[float, float]:
    """(min Re G_K, omega at the minimum), refined to 1e-9 relative in omega."""
    G, dG = ch.closed(K, g, dg, ch.d)
    re, dre = G.real, dG.real
    best = float(re.min())
    if not best < 0:
        raise InvalidParameterError(f"Re g_yt,w is never negative at K_D = {K:.6g}", field="output")
    neg = dre < 0
    idx = np.nonzero(neg[:-1] & ~neg[1:])[0]
    idx = idx[np.minimum(re[idx], re[idx + 1]) <= 0.5 * best]
    cands: list[tuple[float, float]] = []

    def deriv(x: float) -> float:
        gg, dd = ch.sums(np.array([x]))
        return float(ch.closed(K, gg, dd, ch.d)[1][0].real)

    for i in idx:
        a, b = float(w[i]), float(w[i + 1])
        root = scipy.optimize.brentq(deriv, a, b, xtol=1e-14 * b, rtol=4 * np.finfo(float).eps, maxiter=200) \
            if dre[i + 1] != 0 else b
        gg, dd = ch.sums(np.array([root]))
        cands.append((float(ch.closed(K, gg, dd, ch.d)[0][0].real), float(root)))
    if not cands:
        j = int(np.argmin(re))
        cands.append((float(re[j]), float(w[j])))
    return min(cands)


def _verify_b(ch: _KdChannel, K: float, w_c: float, min_re: float) -> None:
    ref = ch.direct(K, w_c)
    if abs(ref.real - min_re) > 1e-7 * abs(ref):
        raise NotConvergedError(
            f"b_max at K_D = {K:.6g}: fast {min_re:.10g} vs direct {ref.real:.10g}", field="model")


def _single_pole(loop: RankOneLoop, s0: complex, kappa: float) -> complex:
    """Newton on the deflated secular equation for one pole from s0."""
    s = complex(s0)
    for _ in range(60):
        k = int(np.argmin(np.abs(s - loop.lam)))
        diff = s - loop.lam
        delta = diff[k]
        diff[k] = 1.0
        inv = 1.0 / diff
        inv[k] = 0.0
        h = 1.0 / kappa - complex(inv @ loop.r)
        f = delta * h - loop.r[k]
        df = h + delta * complex((inv * inv) @ loop.r)
        step = f / df
        s -= step
        if abs(step) <= 1e-13 * max(abs(s), 1.0):
            return s
    raise NotConvergedError(f"the tool-mode pole did not converge at K_D = {kappa:.6g}", field="model")


def _zeta(p: complex) -> float:
    return float(-p.real / abs(p))


#: Default K_D range as multiples of the rig's base K_D: 2 % to 5 x (section 5.3, Fig. 5.8).
KD_MIN_FRACTION = 0.02
KD_MAX_FACTOR = 5.0
#: Largest K_D accepted, N s/m, and the narrowest range resolved.
KD_LIMIT_Ns_per_m = 1e12
KD_MIN_SPAN_Ns_per_m = 1e-6


def kd_range(rig: Any, kd_min: float | None = None, kd_max: float | None = None) -> tuple[float, float]:
    """The K_D range (N s/m) of a PD study of ``rig``: the given ends, or 2 % and 5 x its base K_D.

    The PD optimum and the rig root locus share it, so their defaults cannot drift apart.

    Raises
    ------
    InvalidParameterError
        Unless 0 <= kd_min < kd_max <= 1e12 N s/m, at least 1e-6 apart (field ``kd_max``).
    """
    base = float(rig.kd_base_Ns_per_m or 0.0)
    lo = KD_MIN_FRACTION * base if kd_min is None else float(kd_min)
    hi = KD_MAX_FACTOR * base if kd_max is None else float(kd_max)
    if (not (np.isfinite(lo) and np.isfinite(hi)) or lo < 0 or not hi - lo >= KD_MIN_SPAN_Ns_per_m
            or hi > KD_LIMIT_Ns_per_m):
        raise InvalidParameterError("need 0 <= kd_min < kd_max <= 1e12 N s/m, at least 1e-6 apart",
                                    field="kd_max")
    return lo, hi


def pd_optimum(
    rig: Any,
    kd_min: float | None = None,
    kd_max: float | None = None,
    points: int = 41,
    output: str = "y_t",
    input: str = "w",
) -> PDOptimum:
    """Optimal-damping K_D of a rig's first actuator, b_max there and the b_max optimum.

    Parameters
    ----------
    rig
        A built rig (:class:`app.engine.structure.rig.RigModel`) with a PD loop on actuator 1 and
        an identified tool bending mode.
    kd_min, kd_max
        Search range in N s/m; default 2 % to 5 x the rig's base K_D, extended
        (up to 3 times, x 3) while the damping maximum sits at the upper end.
    points
        K_D grid of the returned curves (and the brackets of the optimisations).
    output, input
        The cutting transfer function (default g_yt,w).

    Raises
    ------
    InvalidParameterError
        No PD loop, no tool bending mode, bad range; UnstableModelError if the closed
        loop is unstable somewhere on the grid (b_max undefined there).
    """
    # many small products: one BLAS thread is several times faster than two here
    with blas_threads():
        return _pd_optimum(rig, kd_min, kd_max, points, output, input)


def _pd_optimum(rig: Any, kd_min: float | None, kd_max: float | None, points: int, output: str, input: str,
                ) -> PDOptimum:
    """See :func:`pd_optimum` (which runs this on one BLAS thread)."""
    A0, A1 = rig.kd_affine()
    if rig.tool_mode_index is None:
        raise InvalidParameterError("the rig has no identified tool bending mode", field="mode_criterion")
    kd_base = float(rig.kd_base_Ns_per_m)
    if not 3 <= points <= 2001:
        raise InvalidParameterError("points must be between 3 and 2001", field="points")
    lo, hi = kd_range(rig, kd_min, kd_max)
    fac = rank_one_factor(A1)
    if fac is None:
        raise InvalidParameterError("K_D does not enter the closed loop as a rank-one term", field="actuators[0]")
    b, c = fac
    model: StateSpace = rig.model
    ii, oi = model.input_index(input), model.output_index(output)
    tool = rig.tool_mode.pole
    tool = complex(tool.real, abs(tool.imag))
    loop = RankOneLoop.build(A0, b, c)
    ch = _KdChannel(A0, b, c, model.B[:, ii], model.C[oi, :], float(model.D[oi, ii]))

    locus, branch, zeta, i = _tool_damping_sweep(A0, A1, lo, hi, points, kd_base, tool, extend=kd_max is None)
    gains = locus.gains
    interior = 0 < i < gains.size - 1
    kappa_pole = {float(k): complex(p) for k, p in zip(gains, branch, strict=True)}

    def pole_at(K: float) -> complex:
        j = int(np.argmin(np.abs(gains - K)))
        return _single_pole(loop, kappa_pole[float(gains[j])], K) if K != gains[j] else kappa_pole[float(gains[j])]

    a_br = float(gains[max(i - 1, 0)])
    b_br = float(gains[min(i + 1, gains.size - 1)])
    res = scipy.optimize.minimize_scalar(lambda K: -_zeta(pole_at(K)), bounds=(a_br, b_br), method="bounded",
                                         options={"xatol": 1e-9 * max(b_br, 1.0)})
    kd_opt = float(res.x)
    if -float(res.fun) < float(zeta[i]):  # bounded Brent never evaluates the bracket ends
        kd_opt = float(gains[i])
    p_opt = pole_at(kd_opt)
    ref = np.linalg.eigvals(A0 + kd_opt * A1)
    if np.min(np.abs(ref - p_opt)) > 1e-9 * abs(p_opt):
        raise NotConvergedError("the optimal-damping pole disagrees with a direct eigenvalue solve", field="model")

    # b_max: a frequency grid placed by every pole met along the sweep (within the band)
    vis = locus.visible_branches()
    band_poles = locus.poles[:, vis].ravel()
    w = omega_grid(np.concatenate([band_poles, [p_opt]]), per_mode=41, per_decade=60)
    w = w[(w > 0) & (w <= 50.0 * abs(tool))]
    g, dg = ch.sums(w)

    for K in (float(gains[0]), float(gains[-1])):
        if np.any(np.linalg.eigvals(A0 + K * A1).real >= 0):
            raise UnstableModelError(f"the closed loop is unstable at K_D = {K:.6g} N s/m; b_max is undefined",
                                     field="kd_max" if K == gains[-1] else "kd_min")

    def bmax(K: float, verify: bool = False) -> tuple[float, float]:
        m, wc = _b_max_fast(ch, K, w, g, dg)
        if verify:
            _verify_b(ch, K, wc, m)
        return -1.0 / (2.0 * m), wc

    curve_kd = np.linspace(float(gains[0]), float(gains[-1]), points)
    curve_zeta = np.array([_zeta(pole_at(float(K))) for K in curve_kd])
    curve_b = np.array([bmax(float(K), verify=True)[0] for K in curve_kd])
    b_opt, wc_opt = bmax(kd_opt, verify=True)
    b_base, wc_base = bmax(kd_base, verify=True)
    j = int(np.argmax(curve_b))
    a2, b2 = float(curve_kd[max(j - 1, 0)]), float(curve_kd[min(j + 1, curve_kd.size - 1)])
    res2 = scipy.optimize.minimize_scalar(lambda K: -bmax(K)[0], bounds=(a2, b2), method="bounded",
                                          options={"xatol": 1e-7 * max(b2, 1.0)})
    kd_bmax = float(res2.x)
    b_best, _ = bmax(kd_bmax, verify=True)
    if b_best < curve_b[j]:
        kd_bmax, b_best = float(curve_kd[j]), float(curve_b[j])

    zero, kd_pin, dist = _pinning(loop, locus, branch, float(gains[-1]))
    return PDOptimum(
        kd_opt=kd_opt, zeta_opt=_zeta(p_opt), pole_opt=p_opt, b_max_at_opt=b_opt, kd_base=kd_base,
        zeta_base=_zeta(pole_at(kd_base)), b_max_base=b_base, kd_for_max_b_max=kd_bmax, b_max_max=b_best,
        b_max_unit=force_per_length_unit(model.units), curve_kd=curve_kd, curve_zeta=curve_zeta,
        curve_b_max=curve_b, interior_damping_maximum=interior, pinning_zero=zero, pinning_kd=kd_pin,
        pinning_distance=dist, kd_range=(float(gains[0]), float(gains[-1])),
        chatter_frequency_at_opt_rad_s=wc_opt, chatter_frequency_base_rad_s=wc_base,
    )


def _tool_damping_sweep(A0: FloatArray, A1: FloatArray, lo: float, hi: float, points: int, kd_base: float,
                        tool: complex, extend: bool) -> tuple[RootLocus, ComplexArray, FloatArray, int]:
    """The root locus over [lo, hi] (and the base K_D) with the tool branch's damping and its
    maximum; with ``extend`` the range grows (up to 3 times, x 3) while the maximum sits at its end."""
    for n_extended in range(4):
        grid = np.unique(np.concatenate([np.linspace(lo, hi, points), [kd_base]]))
        locus = affine_root_locus(A0, A1, grid, gain_name="kd_Ns_per_m",
                                  radius_rad_s=4.0 * abs(tool), check_gains=3)
        locus = label_branches(locus, kd_base, {"tool_bending": tool})
        branch = locus.branch("tool_bending")
        zeta = -branch.real / np.abs(branch)
        i = int(np.argmax(zeta))
        if i < zeta.size - 1 or not extend or n_extended >= 3:
            break
        hi *= 3.0
    return locus, branch, zeta, i


def _pinning(loop: RankOneLoop, locus: RootLocus, branch: ComplexArray, k_end: float,
             ) -> tuple[complex | None, float, float]:
    """Follow the tool branch to 1000 x the last gain; the zero it approaches."""
    zeros = locus.zeros
    if zeros.size == 0:
        return None, k_end, float("inf")
    s = complex(branch[-1])
    K = k_end
    target = 1000.0 * max(k_end, 1e-9)
    while K < target:
        K_next = min(target, K * 1.25)
        s = _single_pole(loop, s, K_next)
        K = K_next
    j = int(np.argmin(np.abs(zeros - s)))
    return complex(zeros[j]), K, float(abs(zeros[j] - s))


def curve_arrays(opt: PDOptimum) -> dict[str, npt.NDArray[np.float64]]:
    """The curves as arrays (for plotting scripts)."""
    return {"kd": opt.curve_kd, "zeta": opt.curve_zeta, "b_max": opt.curve_b_max}


__all__ = ["PDOptimum", "curve_arrays", "pd_optimum"]
