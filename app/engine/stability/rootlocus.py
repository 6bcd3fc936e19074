"""Root loci of a static gain loop, with branches tracked continuously.

Two sweeps share one algorithm:

* a stored model's loop ``u = -k y`` between one input and one output: the closed loop
  is ``A - k/(1 + k D) B C`` (D the loop channel's feedthrough);
* a rig's derivative gain: ``A(K_D) = A0 + K_D A1`` (eqs. 5.7-5.9), with A1 of rank one
  (K_D scales one scalar signal, the filtered derivative of y_a, fed back through the
  actuator).

Both are a rank-one update ``A(K) = A0 + kappa(K) b c^T``. The closed-loop poles are the
roots of the secular equation ``1 / kappa - g(s) = 0`` with ``g(s) = c^T (sI - A0)^-1 b
= sum_k r_k / (s - lambda_k)`` from one eigen-decomposition of the balanced A0, so each
pole costs O(n) per Newton step instead of an O(n^3) eigenvalue solve per gain: 1000
gains of the 186-state seed rig take a fraction of a second where 1000 dense
``eig`` calls take about 20 s on this machine (see docs/stability.md).

Branches are continued from gain to gain (Euler predictor ds/dkappa = -1 / (kappa^2
g'(s)), Newton corrector), matched to their predictions by an optimal assignment
(``scipy.optimize.linear_sum_assignment``) where the nearest-root match is ambiguous,
and the gain step is halved where poles move fast relative to their distance to each
other (break-away and break-in points) or Newton fails; a direct dense eigenvalue solve
is the fallback at a gain where continuation cannot be trusted. Every returned gain's
poles are then checked against a direct ``eig`` of A(K) at a sample of gains (all
gains on request) and the worst relative difference is reported.

The branches end (|K| -> infinity) on the transmission zeros of the loop channel
(A0, b, c^T, d), the finite generalised eigenvalues of the system pencil
``[[A0, b], [c^T, d]] - s [[I, 0], [0, 0]]``: the pinning of section 5.3.

References
----------
Source, section 5.3 and Fig. 5.8; eqs. (5.7)-(5.9).
Emami-Naeini, A. and Van Dooren, P. (1982), "Computation of zeros of linear
multivariable systems", Automatica 18(4), 415-430.
Golub, G. H. (1973), "Some modified matrix eigenvalue problems", SIAM Rev. 15(2)
(the secular equation of a rank-one update).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.linalg
import scipy.optimize

from app.engine.core.errors import InvalidParameterError, NonFiniteError, NotConvergedError
from app.engine.core.statespace import ComplexArray, FloatArray, StateSpace
from app.engine.core.threads import blas_threads

#: Required agreement of returned poles with a direct eig of A(K), relative to |p|.
DIRECT_CHECK_RTOL = 1e-9
#: Agreement asked of poles within 1e-3 (relative) of another pole (break-away points).
CLUSTER_RTOL = 1e-7
#: Largest number of gains a locus returns (requested plus inserted).
MAX_GAINS = 20_000
#: Newton iterations per step before the step is halved.
NEWTON_MAXITER = 30


@dataclass(frozen=True)
class RootLocus:
    """Closed-loop poles along a gain sweep.

    Attributes
    ----------
    gains
        Ascending gains (requested ones plus those inserted by refinement), shape (G,).
    poles
        Shape (G, n); column j is branch j, continuous in the gain.
    open_loop_poles
        Poles at zero gain.
    zeros
        Finite transmission zeros of the loop channel: where branches end.
    labels
        Per branch, ``"tool_bending"``, ``"pitching"`` (upper half-plane member of the
        pair; ``"..._conjugate"`` for the lower) or None.
    gain_name
        ``"k"`` (model loop) or ``"kd_Ns_per_m"`` (rig derivative gain).
    direct_check_max_rel_error
        Largest |p - p_eig| / max(|p_eig|, 1) over the gains checked by a direct eig
        (for poles within 1e-3 of another, where the eigenvalue problem itself is only
        sqrt(eps)-conditioned, scaled by DIRECT_CHECK_RTOL / CLUSTER_RTOL).
    direct_check_gains
        How many gains were checked by a direct eig.
    inserted_gains
        How many gains the adaptive refinement added.
    fallback_gains
        Gains at which continuation gave way to a dense eig plus assignment.
    radius_rad_s
        Branches beyond this distance from the origin are left out of ``to_dict``.
    direct_check_tolerance_ratio
        Worst difference from the direct eig over its tolerance (<= 1; see
        ``_direct_check``: 1e-9 relative, or ten times the reference eig's own error
        bound where that is larger).
    mode_names
        Per branch, the engine's name of the mode it continues (``"tool"``,
        ``"pitching"``, ``"mode_<k>"``; both members of a pair), set by
        :func:`app.engine.core.modes.locus_names`; empty when not named.
    """

    gains: FloatArray
    poles: ComplexArray
    open_loop_poles: ComplexArray
    zeros: ComplexArray
    labels: tuple[str | None, ...]
    gain_name: str
    direct_check_max_rel_error: float
    direct_check_gains: int
    inserted_gains: int
    fallback_gains: int
    radius_rad_s: float | None = None
    direct_check_tolerance_ratio: float = 0.0
    mode_names: tuple[str | None, ...] = ()

    def branch(self, label: str) -> ComplexArray:
        """The poles of the labelled branch along the gains."""
        try:
            j = self.labels.index(label)
        except ValueError:
            raise InvalidParameterError(f"no branch is labelled {label!r}", field="label") from None
        return self.poles[:, j]

    def visible_branches(self) -> list[int]:
        """Branches that come within ``radius_rad_s`` of the origin (all when None), and
        every labelled branch."""
        if self.radius_rad_s is None:
            return list(range(self.poles.shape[1]))
        near = np.any(np.abs(self.poles) <= self.radius_rad_s, axis=0)
        near |= np.array([lab is not None for lab in self.labels])
        return [int(j) for j in np.flatnonzero(near)]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the API's ``{"gains", "branches", "open_loop_poles", "zeros"}``."""
        vis = self.visible_branches()
        return {
            "gains": self.gains.tolist(),
            "gain_name": self.gain_name,
            "branches": [
                {"real": self.poles[:, j].real.tolist(), "imag": self.poles[:, j].imag.tolist(),
                 "label": self.labels[j], "mode": self.mode_names[j] if self.mode_names else None}
                for j in vis
            ],
            "open_loop_poles": _complex_list(self.open_loop_poles, self.radius_rad_s),
            "zeros": _complex_list(self.zeros, self.radius_rad_s),
            "n_branches_total": int(self.poles.shape[1]),
            "radius_rad_s": self.radius_rad_s,
            "direct_check_max_rel_error": self.direct_check_max_rel_error,
            "direct_check_gains": self.direct_check_gains,
            "direct_check_tolerance_ratio": self.direct_check_tolerance_ratio,
            "inserted_gains": self.inserted_gains,
            "fallback_gains": self.fallback_gains,
        }


def _complex_list(z: ComplexArray, radius: float | None) -> list[dict[str, float]]:
    sel = z if radius is None else z[np.abs(z) <= radius]
    return [{"real": float(v.real), "imag": float(v.imag)} for v in sel]


# ------------------------------------------------------------------ rank-one structure


@dataclass(frozen=True)
class RankOneLoop:
    """A(kappa) = A0 + kappa b c^T in modal coordinates of the balanced A0."""

    A0: FloatArray
    b: FloatArray
    c: FloatArray
    lam: ComplexArray  # distinct open-loop poles (active in the secular equation)
    r: ComplexArray  # residues of g(s) = c^T (sI - A0)^-1 b at them
    fixed: ComplexArray  # extra copies of repeated open-loop poles: poles at every gain

    @property
    def n(self) -> int:
        return int(self.lam.size + self.fixed.size)

    def all_open_loop(self) -> ComplexArray:
        return np.concatenate([self.lam, self.fixed])

    @classmethod
    def build(cls, A0: FloatArray, b: FloatArray, c: FloatArray) -> RankOneLoop:
        _, (scale, _p) = scipy.linalg.matrix_balance(A0, permute=False, separate=True)
        d = scale.astype(np.float64)
        A0b = A0 * (1.0 / d)[:, None] * d[None, :]
        bb, cb = b / d, c * d
        lam, V = np.linalg.eig(A0b)
        bh = np.linalg.solve(V, bb.astype(np.complex128))
        ch = cb @ V
        r = (ch * bh).astype(np.complex128)
        lam = lam.astype(np.complex128)
        # A repeated (semi-simple) eigenvalue of multiplicity m stays an eigenvalue of
        # multiplicity >= m - 1 under a rank-one update: one copy carries the summed
        # residue in the secular equation, the others are poles at every gain.
        keep: list[int] = []
        fixed: list[complex] = []
        tol = 1e-12 * max(float(np.max(np.abs(lam))), 1.0)
        for i in range(lam.size):
            for j in keep:
                if abs(lam[i] - lam[j]) <= max(tol * 1e-3, 1e-13 * abs(lam[j])):
                    r[j] += r[i]
                    fixed.append(complex(lam[i]))
                    break
            else:
                keep.append(i)
        return cls(A0b, bb, cb, lam[keep], r[keep], np.array(fixed, dtype=np.complex128))

    def matrix(self, kappa: float) -> FloatArray:
        """The balanced A(kappa) (same eigenvalues as the unbalanced one)."""
        return self.A0 + kappa * np.outer(self.b, self.c)

    def g_and_dg(self, s: ComplexArray) -> tuple[ComplexArray, ComplexArray]:
        """g(s) and g'(s) (infinite at an open-loop pole)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / (s[:, None] - self.lam[None, :])
            return inv @ self.r, -(inv * inv) @ self.r


def rank_one_factor(A1: npt.ArrayLike) -> tuple[FloatArray, FloatArray] | None:
    """(b, c) with A1 = b c^T when A1 has numerical rank one, else None."""
    M = np.asarray(A1, dtype=np.float64)
    if not np.any(M):
        return None
    # A1 of a rig is sparse: factor on its nonzero rows and columns
    rows = np.flatnonzero(np.any(M != 0, axis=1))
    cols = np.flatnonzero(np.any(M != 0, axis=0))
    sub = M[np.ix_(rows, cols)]
    U, sv, Vt = np.linalg.svd(sub, full_matrices=False)
    if sv.size > 1 and sv[1] > 1e-12 * sv[0]:
        return None
    b = np.zeros(M.shape[0])
    c = np.zeros(M.shape[1])
    b[rows] = U[:, 0] * sv[0]
    c[cols] = Vt[0]
    if np.max(np.abs(np.outer(b, c) - M)) > 1e-12 * np.max(np.abs(M)):
        return None
    return b, c


# ------------------------------------------------------------------ continuation


class _Tracker:
    """Predictor-corrector continuation of all branches of A0 + kappa b c^T."""

    def __init__(self, loop: RankOneLoop, kappa_of: Any, radius: float | None) -> None:
        self.loop = loop
        self.kappa_of = kappa_of
        self.radius = radius
        self.fallbacks = 0
        self.last_reason = ""
        self.trace0 = float(np.trace(loop.A0))
        self.cb = float(loop.c @ loop.b)

    @property
    def n_active(self) -> int:
        return int(self.loop.lam.size)

    def direct(self, gain: float) -> ComplexArray:
        return np.linalg.eigvals(self.loop.matrix(self.kappa_of(gain))).astype(np.complex128)

    def tangent(self, s: ComplexArray, kappa: float) -> ComplexArray:
        """ds/dkappa along each branch (implicit differentiation of the deflated f)."""
        na = self.n_active
        out = np.zeros_like(s)
        sa = s[:na]
        k = np.argmin(np.abs(sa[:, None] - self.loop.lam[None, :]), axis=1)
        if kappa == 0.0:
            # first-order perturbation from the open-loop poles: ds/dkappa = r_k
            out[:na] = self.loop.r[k]
            return out
        _, df, delta = self._deflated(sa, kappa, k)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = delta / (kappa * kappa * df)
        out[:na] = np.where(np.isfinite(t), t, 0.0)
        return out

    def _deflated(self, s: ComplexArray, kappa: float, k: npt.NDArray[np.intp],
                  ) -> tuple[ComplexArray, ComplexArray, ComplexArray]:
        """f = (s - lambda_k)(1/kappa - g(s)), f' and s - lambda_k, the pole of g at the
        given lambda_k cancelled analytically (a branch next to an almost uncontrollable
        open-loop pole, residue at rounding level, is still found accurately)."""
        lam, r = self.loop.lam, self.loop.r
        diff = s[:, None] - lam[None, :]
        rows = np.arange(s.size)
        delta = diff[rows, k]
        diff[rows, k] = 1.0
        inv = 1.0 / diff
        inv[rows, k] = 0.0
        g_rest = inv @ r
        dg_rest = -((inv * inv) @ r)
        h = 1.0 / kappa - g_rest
        return delta * h - r[k], h - delta * dg_rest, delta

    def step(self, s_prev: ComplexArray, t_prev: ComplexArray, k0: float, k1: float,
             ) -> tuple[ComplexArray, ComplexArray, bool]:
        """Poles and tangents at gain k1 continued from k0; ok False: split the step."""
        kap0, kap1 = self.kappa_of(k0), self.kappa_of(k1)
        na = self.n_active
        pred = s_prev + (kap1 - kap0) * t_prev
        s = pred.copy()
        s[na:] = self.loop.fixed
        t_new = np.zeros_like(s)
        if kap1 == 0.0:
            s[:na] = self.loop.lam
            return s, self.tangent(s, 0.0), True
        # nearest open-loop pole of each predicted root, kept through the iterations
        k = np.argmin(np.abs(pred[:na, None] - self.loop.lam[None, :]), axis=1)
        idx = np.arange(na)
        for _ in range(NEWTON_MAXITER):
            f, df, delta = self._deflated(s[idx], kap1, k[idx])
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                stp = f / df
                tan = delta / (kap1 * kap1 * df)
            if not (np.all(np.isfinite(stp)) and np.all(np.isfinite(tan))):
                self.last_reason = "non-finite Newton step"
                return s, t_new, False
            s[idx] -= stp
            t_new[idx] = tan
            # Newton converges quadratically: once the step is below 1e-9 |s| the
            # error after it is at the rounding level (checked against eig afterwards)
            done = np.abs(stp) <= 1e-9 * np.maximum(np.abs(s[idx]), 1.0)
            idx = idx[~done]
            if idx.size == 0:
                break
        else:
            self.last_reason = f"Newton did not converge for {idx.size} branches"
            return s, t_new, False
        # branch identity: root j must be the one predicted for branch j
        d2 = (s.real[:, None] - pred.real[None, :]) ** 2 + (s.imag[:, None] - pred.imag[None, :]) ** 2
        n = s.size
        ar = np.arange(n)
        if not (np.all(np.argmin(d2, axis=1) == ar) and np.all(np.argmin(d2, axis=0) == ar)):
            perm = _match_perm(d2)
            s, t_new = s[perm], t_new[perm]
            d2 = d2[perm]
        # the step is resolved when each root landed near its own prediction and far from
        # every other branch's (branches meeting: break-away and break-in points), and no
        # pole moved by more than 10 % of its size (poles moving fast)
        miss = np.sqrt(np.diagonal(d2))
        np.fill_diagonal(d2, np.inf)
        gap = np.sqrt(d2.min(axis=0))  # from each prediction to the nearest other root
        moved = np.abs(s - s_prev)
        floor = 1.0 if self.radius is None else 1e-3 * self.radius
        scale = np.maximum(np.maximum(np.abs(s_prev), np.abs(s)), floor)
        relevant = np.ones(n, dtype=bool) if self.radius is None else (
            (np.abs(s) <= 2 * self.radius) | (np.abs(s_prev) <= 2 * self.radius))
        relevant[na:] = False  # repeated open-loop poles do not move
        too_fast = relevant & ((moved > 0.1 * scale) | ((miss > 0.25 * gap) & (miss > 1e-9 * scale)))
        if np.any(too_fast):
            self.last_reason = f"{int(np.sum(too_fast))} branches moved too far or came close to another"
            return s, t_new, False
        # two branches converging on one root lose another root: the sum of the roots
        # must be the trace of A(kappa) = trace(A0) + kappa c.b
        if abs(np.sum(s) - (self.trace0 + kap1 * self.cb)) > 1e-10 * float(np.sum(np.abs(s))):
            self.last_reason = "the roots do not sum to the trace (a root was lost)"
            return s, t_new, False
        return s, t_new, True


def _match_perm(d2: FloatArray) -> npt.NDArray[np.intp]:
    """perm with root perm[j] assigned to branch j, by optimal assignment on the
    branches whose nearest-root match is ambiguous."""
    n = d2.shape[0]
    ar = np.arange(n)
    ok = (np.argmin(d2, axis=1) == ar) & (np.argmin(d2, axis=0) == ar)
    perm = ar.copy()
    amb = np.flatnonzero(~ok)
    ri, ci = scipy.optimize.linear_sum_assignment(np.sqrt(d2[np.ix_(amb, amb)]))
    perm[amb[ci]] = amb[ri]
    return perm


def _assign_with_fixed(new: ComplexArray, pred: ComplexArray, fixed: ComplexArray) -> ComplexArray:
    """Like :func:`_assign`, the last ``fixed.size`` branches being the repeated open-loop
    poles, which keep their values: the roots nearest them are removed first."""
    if fixed.size == 0:
        return _assign(new, pred)
    rest = list(range(new.size))
    for f in fixed:
        j = min(rest, key=lambda i: abs(new[i] - f))
        rest.remove(j)
    na = new.size - fixed.size
    out = np.empty_like(new)
    out[:na] = _assign(new[rest], pred[:na])
    out[na:] = fixed
    return out


def _assign(new: ComplexArray, prev: ComplexArray) -> ComplexArray:
    d = np.abs(new[:, None] - prev[None, :])
    ri, ci = scipy.optimize.linear_sum_assignment(d)
    out = np.empty_like(new)
    out[ci] = new[ri]
    return out


def _sweep(tracker: _Tracker, gains: FloatArray, max_depth: int = 7, max_inserted: int | None = None,
           ) -> tuple[FloatArray, ComplexArray, int]:
    """Continue all branches across ``gains`` (ascending), refining where needed."""
    limit = MAX_GAINS if max_inserted is None else gains.size + max_inserted
    out_g: list[float] = [float(gains[0])]
    g0 = float(gains[0])
    s = tracker.loop.all_open_loop()
    if tracker.kappa_of(g0) != 0.0:
        # continue from the open-loop poles (K = 0), where every branch is known, to the
        # first gain; those intermediate points are not returned
        _, pre, _ = _sweep(tracker, np.array([0.0, g0]), max_depth, max_inserted)
        s = pre[-1]
    out_s: list[ComplexArray] = [s]
    t = tracker.tangent(s, tracker.kappa_of(g0))
    inserted = 0
    for k_next in gains[1:]:
        stack = [float(k_next)]
        k_cur = out_g[-1]
        width = float(k_next) - k_cur
        depth_of = {float(k_next): 0}
        while stack:
            target = stack[-1]
            s_new, t_new, ok = tracker.step(s, t, k_cur, target)
            # the depth of a step is that of its width, w / 2**depth of the gain interval w: a target
            # retried from an accepted midpoint is as deep as the midpoint (else a target that fails
            # from every nearby gain restarts at depth 0 after each midpoint and halves until the
            # floating-point midpoints run out: 12,468 gains, 18 s, for one interval of a 3-state locus)
            span = target - k_cur
            depth = max(depth_of[target], int(np.floor(np.log2(width / span))) if 0.0 < span < width else 0)
            if not ok and depth < max_depth and len(out_g) + len(stack) < limit:
                mid = 0.5 * (k_cur + target)
                if mid != k_cur and mid != target:
                    depth_of[mid] = depth + 1
                    stack.append(mid)
                    continue
            if not ok:
                # continuation cannot be trusted here: dense eig, optimal assignment
                tracker.fallbacks += 1
                s_new = _assign_with_fixed(tracker.direct(target), s + (tracker.kappa_of(target)
                                                                        - tracker.kappa_of(k_cur)) * t,
                                           tracker.loop.fixed)
                t_new = tracker.tangent(s_new, tracker.kappa_of(target))
            stack.pop()
            if stack:
                inserted += 1
            out_g.append(target)
            out_s.append(s_new)
            s, t = s_new, t_new
            k_cur = target
    return np.array(out_g), np.vstack(out_s), inserted


def _direct_check(tracker: _Tracker, gains: FloatArray, poles: ComplexArray, count: int | None,
                  ) -> tuple[float, float, int]:
    """Compare with a direct eig of the balanced A(K) at ``count`` spread gains (all: None).

    Returns (worst relative difference |p - p_eig| / max(|p_eig|, 1), worst ratio of that
    difference to the tolerance, gains checked). The tolerance of each pole is
    DIRECT_CHECK_RTOL, or, where the reference eig itself cannot be that accurate, ten
    times its first-order error bound eps ||A|| kappa_i / |p_i| (kappa_i the eigenvalue
    condition number from left and right eigenvectors); for poles within 1e-3 of
    another (break-away points, sqrt(eps)-conditioned) CLUSTER_RTOL.
    """
    idx = np.arange(gains.size) if count is None or count >= gains.size else np.unique(
        np.linspace(0, gains.size - 1, count).round().astype(int))
    worst = worst_ratio = 0.0
    eps = np.finfo(float).eps
    for i in idx:
        A = tracker.loop.matrix(tracker.kappa_of(float(gains[i])))
        ref = np.linalg.eigvals(A)
        got = poles[i]
        d = np.abs(got[:, None] - ref[None, :])
        ri, ci = scipy.optimize.linear_sum_assignment(d)
        mag = np.maximum(np.abs(ref[ci]), 1.0)
        rel = d[ri, ci] / mag
        tol = np.full(rel.size, DIRECT_CHECK_RTOL)
        if np.any(rel > tol):
            # is the reference itself that accurate? its first-order error bound
            ref2, vl, vr = scipy.linalg.eig(A, left=True, right=True)
            order = scipy.optimize.linear_sum_assignment(np.abs(ref[:, None] - ref2[None, :]))[1]
            vl, vr = vl[:, order], vr[:, order]
            with np.errstate(divide="ignore"):
                kappa_i = (np.linalg.norm(vl, axis=0) * np.linalg.norm(vr, axis=0)
                           / np.abs(np.sum(vl.conj() * vr, axis=0)))
            tol = np.maximum(tol, 10.0 * eps * np.linalg.norm(A, 2) * kappa_i[ci] / mag)
        gap = np.abs(ref[:, None] - ref[None, :])
        np.fill_diagonal(gap, np.inf)
        clustered = gap.min(axis=1)[ci] < 1e-3 * mag
        tol = np.where(clustered, np.maximum(tol, CLUSTER_RTOL), tol)
        worst = max(worst, float(rel.max()))
        worst_ratio = max(worst_ratio, float(np.max(rel / tol)))
    return worst, worst_ratio, int(idx.size)


def transmission_zeros(A: npt.ArrayLike, b: npt.ArrayLike, c: npt.ArrayLike, d: float = 0.0) -> ComplexArray:
    """Finite zeros of the SISO channel (A, b, c^T, d): generalised eigenvalues of the
    system pencil [[A, b], [c^T, d]] - s [[I, 0], [0, 0]], infinite ones removed.

    The state is balanced first; an eigenvalue counts as infinite when |beta| is at
    the rounding level of the pencil or |alpha/beta| exceeds 1e6 times ||A||.
    """
    A = np.asarray(A, dtype=np.float64)
    bv = np.asarray(b, dtype=np.float64).reshape(-1)
    cv = np.asarray(c, dtype=np.float64).reshape(-1)
    n = A.shape[0]
    _, (scale, _p) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    ds = scale.astype(np.float64)
    Ab = A * (1.0 / ds)[:, None] * ds[None, :]
    bb, cb = bv / ds, cv * ds
    # scale b and c to the size of A so that the pencil is well balanced
    na = max(float(np.linalg.norm(Ab, 1)), 1e-300)
    sb = na / max(float(np.linalg.norm(bb)), 1e-300)
    sc = na / max(float(np.linalg.norm(cb)), 1e-300)
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = Ab
    M[:n, n] = bb * sb
    M[n, :n] = cb * sc
    M[n, n] = d * sb * sc
    N = np.zeros((n + 1, n + 1))
    N[:n, :n] = np.eye(n)
    w = scipy.linalg.eigvals(M, N, homogeneous_eigvals=True)
    alpha, beta = w[0], w[1]
    finite = np.abs(beta) > 1e3 * np.finfo(float).eps * np.abs(alpha) / max(1.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(finite, alpha / np.where(finite, beta, 1.0), np.inf)
    z = z[np.isfinite(z)]
    z = z[np.abs(z) < 1e6 * na]
    from app.engine.core.statespace import sort_poles

    return sort_poles(z)


# ------------------------------------------------------------------ public sweeps


def _gain_grid(gain_min: float, gain_max: float, points: int, field_prefix: str = "gain") -> FloatArray:
    for name, v in ((f"{field_prefix}_min", gain_min), (f"{field_prefix}_max", gain_max)):
        if not np.isfinite(v):
            raise NonFiniteError(f"{name} must be finite", field=name)
    if not gain_max > gain_min:
        raise InvalidParameterError(f"{field_prefix}_max must be greater than {field_prefix}_min",
                                    field=f"{field_prefix}_max")
    if not gain_max - gain_min >= 1e-12 * max(abs(gain_min), abs(gain_max), 1e-150):
        raise InvalidParameterError(f"the {field_prefix} range is too narrow to resolve in floating point",
                                    field=f"{field_prefix}_max")
    if not 2 <= points <= MAX_GAINS // 2:
        raise InvalidParameterError(f"points must be between 2 and {MAX_GAINS // 2}", field="points")
    return np.linspace(gain_min, gain_max, int(points))


def _check_finite_loop(A0: FloatArray, b: FloatArray, c: FloatArray, kappa_max: float, field: str) -> None:
    """A(kappa) must be representable: ||A0|| + |kappa| ||b|| ||c|| far below overflow."""
    size = float(np.max(np.abs(A0))) + abs(kappa_max) * float(np.max(np.abs(b))) * float(np.max(np.abs(c)))
    if not np.isfinite(size) or size > 1e150:
        raise InvalidParameterError(
            f"the closed-loop matrix at the largest gain has entries of order {size:.3g}: the gain is too large "
            "for this model", field=field)


def affine_root_locus(
    A0: npt.ArrayLike,
    A1: npt.ArrayLike,
    gains: Sequence[float] | FloatArray,
    *,
    gain_name: str = "K",
    zeros_of: tuple[FloatArray, FloatArray] | None = None,
    radius_rad_s: float | None = None,
    check_gains: int | None = 25,
    refine: bool = True,
) -> RootLocus:
    """Root locus of A(K) = A0 + K A1 over ascending ``gains``.

    Parameters
    ----------
    A0, A1
        (n, n). A1 of rank one uses the secular-equation continuation; otherwise every
        gain is a dense eig with branches matched by optimal assignment.
    gains
        Ascending gains; refinement inserts more where poles move fast or meet.
    zeros_of
        (b, c) whose channel's zeros are the branch end points; default from A1 = b c^T.
    radius_rad_s
        Only branches within this distance of the origin are returned by ``to_dict``
        and steer the refinement.
    check_gains
        Gains checked against a direct eig (None: all).

    Raises
    ------
    NotConvergedError
        When the returned poles disagree with a direct eig by more than
        ``DIRECT_CHECK_RTOL``.
    """
    A0m = np.asarray(A0, dtype=np.float64)
    A1m = np.asarray(A1, dtype=np.float64)
    g = np.asarray(gains, dtype=np.float64)
    if np.any(np.diff(g) <= 0):
        raise InvalidParameterError("gains must be strictly ascending", field="gains")
    fac = rank_one_factor(A1m)
    if fac is None:
        return _dense_locus(A0m, A1m, g, gain_name, radius_rad_s)
    b, c = fac
    _check_finite_loop(A0m, b, c, float(np.max(np.abs(g))), "kd_max")
    loop = RankOneLoop.build(A0m, b, c)
    tracker = _Tracker(loop, lambda k: float(k), radius_rad_s)
    # the sweep is many small matrix-vector products: BLAS threads only add overhead
    # (8x slower on this 2-core machine with two threads)
    # overflow or 0/0 in a trial step only marks the step as failed (finiteness checks)
    with blas_threads(), np.errstate(all="ignore"):
        gg, poles, inserted = _sweep(tracker, g, max_depth=7 if refine else 0)
    worst, ratio, n_checked = _direct_check(tracker, gg, poles, check_gains)
    if ratio > 1.0:
        raise NotConvergedError(
            f"root-locus poles differ from a direct eigenvalue solve by {worst:.3g} (relative), "
            f"{ratio:.3g} x the tolerance", field="model")
    zb, zc = zeros_of if zeros_of is not None else (b, c)
    zeros = transmission_zeros(A0m, zb, zc)
    open_loop = np.linalg.eigvals(A0m).astype(np.complex128)
    from app.engine.core.statespace import sort_poles

    return RootLocus(gg, poles, sort_poles(open_loop), zeros, tuple([None] * poles.shape[1]), gain_name,
                     worst, n_checked, inserted, tracker.fallbacks, radius_rad_s, ratio)


def _dense_locus(A0: FloatArray, A1: FloatArray, gains: FloatArray, gain_name: str,
                 radius: float | None) -> RootLocus:
    """Fallback for A1 of rank > 1: a dense eig per gain, branches by optimal assignment."""
    rows = [np.linalg.eigvals(A0 + gains[0] * A1).astype(np.complex128)]
    for k in gains[1:]:
        rows.append(_assign(np.linalg.eigvals(A0 + k * A1).astype(np.complex128), rows[-1]))
    poles = np.vstack(rows)
    from app.engine.core.statespace import sort_poles

    return RootLocus(gains, poles, sort_poles(np.linalg.eigvals(A0)), np.zeros(0, dtype=np.complex128),
                     tuple([None] * poles.shape[1]), gain_name, 0.0, int(gains.size), 0, int(gains.size), radius)


def model_root_locus(
    sys: StateSpace,
    input: str,
    output: str,
    gain_min: float = 0.0,
    gain_max: float = 1.0,
    points: int = 200,
    radius_rad_s: float | None = None,
    check_gains: int | None = 25,
) -> RootLocus:
    """Root locus of the static loop u = -k y of one channel of a model.

    The closed loop is A - k/(1 + k D) B C (B the input's column, C the output's row, D
    their feedthrough); as k grows the branches approach the channel's transmission
    zeros, the eigenvalues of A - B C / D when D != 0.

    Parameters
    ----------
    sys
        The model (stability not required).
    input, output
        The loop channel.
    gain_min, gain_max, points
        Linearly spaced gains k (in the input's unit per output unit).

    Raises
    ------
    UnknownChannelError
        For a name the model does not have.
    InvalidParameterError
        Bad gain range, or 1 + k D = 0 inside it (an algebraic loop with no solution).
    """
    ii, oi = sys.input_index(input), sys.output_index(output)
    gains = _gain_grid(gain_min, gain_max, points)
    b = sys.B[:, ii].copy()
    c = sys.C[oi, :].copy()
    d = float(sys.D[oi, ii])
    if d != 0:
        k_sing = -1.0 / d
        if gain_min <= k_sing <= gain_max:
            raise InvalidParameterError(
                f"1 + k D = 0 at k = {k_sing:.6g} inside the gain range: the loop has no solution there",
                field="gain_max")
    A = sys.A

    def kappa(k: float) -> float:
        return -k / (1.0 + k * d)

    if not np.any(b) or not np.any(c):
        # the loop does nothing: every gain has the open-loop poles
        lam = np.linalg.eigvals(A).astype(np.complex128)
        poles = np.tile(lam, (gains.size, 1))
        return RootLocus(gains, poles, lam, np.zeros(0, dtype=np.complex128), tuple([None] * lam.size), "k",
                         0.0, 0, 0, 0, radius_rad_s)
    _check_finite_loop(A, b, c, max(abs(kappa(float(gains[0]))), abs(kappa(float(gains[-1])))), "gain_max")
    loop = RankOneLoop.build(A, b, c)
    tracker = _Tracker(loop, kappa, radius_rad_s)
    with blas_threads(), np.errstate(all="ignore"):
        gg, poles, inserted = _sweep(tracker, gains)
    worst, ratio, n_checked = _direct_check(tracker, gg, poles, check_gains)
    if ratio > 1.0:
        raise NotConvergedError(
            f"root-locus poles differ from a direct eigenvalue solve by {worst:.3g} (relative), "
            f"{ratio:.3g} x the tolerance", field="model")
    from app.engine.core.statespace import sort_poles

    zeros = transmission_zeros(A, b, c, d)
    return RootLocus(gg, poles, sort_poles(np.linalg.eigvals(A)), zeros, tuple([None] * poles.shape[1]), "k",
                     worst, n_checked, inserted, tracker.fallbacks, radius_rad_s, ratio)


def label_branches(locus: RootLocus, gain: float, named_poles: dict[str, complex]) -> RootLocus:
    """Attach labels: the branch whose pole at ``gain`` is nearest each named pole.

    ``gain`` must be one of ``locus.gains`` (the rig's base K_D, where its modes were
    classified). The conjugate branch gets ``"<name>_conjugate"``.
    """
    i = int(np.argmin(np.abs(locus.gains - gain)))
    if abs(locus.gains[i] - gain) > 1e-12 * max(1.0, abs(gain)):
        raise InvalidParameterError("the labelling gain is not on the locus", field="kd_base")
    row = locus.poles[i]
    labels: list[str | None] = list(locus.labels)
    for name, p in named_poles.items():
        j = int(np.argmin(np.abs(row - p)))
        jc = int(np.argmin(np.abs(row - np.conj(p))))
        if abs(row[j] - p) > 1e-6 * max(abs(p), 1.0):
            raise NotConvergedError(f"no branch passes through the {name} pole {p:.6g}", field="model")
        labels[j] = name
        if jc != j:
            labels[jc] = f"{name}_conjugate"
    return dataclasses.replace(locus, labels=tuple(labels))


__all__ = [
    "RankOneLoop",
    "RootLocus",
    "affine_root_locus",
    "label_branches",
    "model_root_locus",
    "rank_one_factor",
    "transmission_zeros",
]
