"""Milling stability charts by first-order semi-discretisation, vectorised over speeds.

The regenerative milling process is the time-periodic delay-differential equation

    dx/dt = A x(t) + a B W(t) (y(t) - y(t - tau)),   y = C x,   tau = 60 / (N n),

with W(t) the explicit per-tooth force projection of :mod:`app.engine.stability.delay`
(F_x = -K_t a h (cos phi + K_r sin phi), F_y = K_t a h (sin phi - K_r cos phi),
h = dx sin phi + dy cos phi). For each spindle speed the depth limit is the smallest
axial depth a at which the spectral radius of the monodromy (Floquet transition) matrix
reaches 1, found by bracketing and bisection to a relative tolerance ``depth_rtol``.

Three facts make a chart of hundreds of speeds cheap:

* The tooth-passing period is 2 pi / N in cutter angle at every speed, so with m steps
  per period the averaged force matrices W_i (closed-form integrals of the projection
  over each step's part of the cutting window) depend on m only, not on the speed.
* A step whose angle interval lies outside the cutting window has W_i = 0: there the
  solution is free vibration, and the delayed outputs of those steps are never used.
  The monodromy matrix is formed on the reduced vector [x_0; y_k for the delayed
  indices k the cutting steps use], whose nonzero eigenvalues are those of the full
  [x_0, y_-1, ..., y_-m] map (Insperger and Stepan 2004, section 4: the rest are zero).
  At 5 % immersion this keeps about 1/7 of the delay chain.
* Speeds with the same m are one batch (computed with one BLAS thread: these are many
  small matrices, for which a multi-threaded BLAS on a loaded 2-core machine was 40 x
  slower): the step exponentials of all speeds and steps
  are one batched ``expm``, the recurrence X_{i+1} = P_i X_i + Q0_i Y_{i-m} + Q1_i
  Y_{i-m+1} is a batched matrix product, and the spectral radii one batched ``eigvals``.

Steps per period: m = max(``min_steps``, ceil(``steps_per_vibration`` x tau x f_max)),
f_max the highest natural frequency of the (lightly damped, below ``mode_cutoff_hz``)
modes, rounded up onto a short ladder of values so that a chart has few batches; m is
reported per speed.

The boundary kind is read from the critical multiplier mu on the unstable side: a real
mu < -1 is a flip (period doubling) bifurcation, a complex pair a secondary Hopf
(Neimark-Sacker) one, a real mu > 1 a fold.

References
----------
Insperger, T. and Stepan, G. (2004), "Updated semi-discretization method for periodic
delay-differential equations with discrete delay", Int. J. Numer. Meth. Engng 61,
117-141 (first-order semi-discretisation; the 1-DOF milling benchmark omega_n =
922 x 2 pi rad/s, zeta = 0.011, m = 0.03993 kg, K_t = 6e8 N/m^2, K_n = 2e8 N/m^2, 2 teeth).
Insperger, T. and Stepan, G. (2002), "Semi-discretization method for delayed systems",
Int. J. Numer. Meth. Engng 55, 503-518.
Altintas, Y. and Budak, E. (1995), CIRP Annals 44(1), 357-362 (the zero-order lobes the
charts are compared with).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from app.engine.core.errors import InvalidParameterError, NotConvergedError
from app.engine.core.statespace import ComplexArray, FloatArray, StateSpace
from app.engine.core.threads import blas_threads
from app.engine.stability.bmax import check_stable
from app.engine.stability.delay import milling_channels
from app.engine.stability.milling import MillingSetup, milling_lobes

#: The values m is rounded up to (a chart then has a handful of batches).
STEP_LADDER = (20, 24, 28, 32, 40, 48, 56, 64, 80, 96, 112, 128, 160, 192, 224, 256, 320, 384, 448, 512)
#: Upper bound on the speeds batched together (memory: speeds x cutting steps x (n+2p)^2).
MAX_BATCH = 256


@dataclass(frozen=True)
class MillingPlant:
    """The channels of a model a milling chart needs: dx/dt = A x + B F, y = C x.

    ``directions`` are ``"x"`` and/or ``"y"`` in the order of B's columns and C's rows.
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    directions: tuple[str, ...]
    length_unit: str
    f_max_hz: float

    @property
    def n(self) -> int:
        return int(self.A.shape[0])

    @property
    def p(self) -> int:
        return int(self.C.shape[0])


def milling_plant(sys: StateSpace, x_channel: tuple[str, str] | None, y_channel: tuple[str, str] | None = None,
                  mode_cutoff_hz: float | None = None) -> MillingPlant:
    """Select the feed (x) and normal (y) channels of ``sys`` for the chart.

    Parameters
    ----------
    sys
        A stable, strictly proper model (displacement per force).
    x_channel, y_channel
        ``(output, input)``; None for a rigid direction. With both, the cross terms are
        the model's own.
    mode_cutoff_hz
        Modes above this frequency do not set the step count (default: all modes).

    Raises
    ------
    InvalidParameterError
        No direction, or a feedthrough D != 0 (``field="model"``).
    UnstableModelError
        A pole with Re >= 0.
    """
    dirs, sub = milling_channels(sys, x_channel, y_channel, "semi-discretisation")
    poles = check_stable(sub, "a milling chart")
    f = np.abs(poles) / (2 * np.pi)
    if mode_cutoff_hz is not None:
        f = f[f <= mode_cutoff_hz]
    f_max = float(np.max(f)) if f.size else 0.0
    return MillingPlant(np.asarray(sub.A, float), np.asarray(sub.B, float), np.asarray(sub.C, float), dirs,
                        sub.units.get("length", "m"), f_max)


def step_force_matrices(setup: MillingSetup, steps: int, directions: tuple[str, ...] = ("x", "y")) -> FloatArray:
    """Mean of W over each of ``steps`` equal angle steps of one tooth period.

    Closed-form integrals of the projection over the part of each step inside the
    cutting window, summed over the teeth; shape (steps, p, p) with p = len(directions),
    force per length squared per length as K_t (the depth multiplies it).
    """
    N, kt, kr = setup.teeth, float(setup.K_t), float(setup.K_r)
    st, ex = setup.angles_rad()
    dth = 2 * np.pi / (N * steps)

    def prim(ph: FloatArray) -> FloatArray:
        s2 = 0.5 * np.sin(ph) ** 2  # int sin cos
        iss = 0.5 * ph - 0.25 * np.sin(2 * ph)  # int sin^2
        icc = 0.5 * ph + 0.25 * np.sin(2 * ph)  # int cos^2
        out = np.empty(ph.shape + (2, 2))
        out[..., 0, 0] = -(s2 + kr * iss)  # fx sin
        out[..., 0, 1] = -(icc + kr * s2)  # fx cos
        out[..., 1, 0] = iss - kr * s2  # fy sin
        out[..., 1, 1] = s2 - kr * icc  # fy cos
        return kt * out

    i = np.arange(steps, dtype=float)
    total = np.zeros((steps, 2, 2))
    for j in range(N):
        a = i * dth + 2 * np.pi * j / N
        a = a - np.floor(a / (2 * np.pi)) * 2 * np.pi
        b = a + dth
        for base in (0.0, 2 * np.pi):
            lo = np.maximum(a, st + base)
            hi = np.minimum(b, ex + base)
            inside = hi > lo
            if np.any(inside):
                total[inside] += prim(hi[inside]) - prim(lo[inside])
    total /= dth
    idx = [{"x": 0, "y": 1}[d] for d in directions]
    return total[:, idx][:, :, idx]


def steps_for(plant: MillingPlant, tau_s: npt.ArrayLike, steps_per_vibration: float = 24.0,
              min_steps: int = 40, max_steps: int = STEP_LADDER[-1]) -> npt.NDArray[np.int64]:
    """Steps per tooth period for each delay: enough per period of the fastest mode."""
    tau = np.atleast_1d(np.asarray(tau_s, dtype=float))
    want = np.ceil(steps_per_vibration * tau * plant.f_max_hz).astype(np.int64)
    want = np.clip(np.maximum(want, min_steps), 1, max_steps)
    ladder = np.array([s for s in STEP_LADDER if s <= max_steps] + [max_steps])
    ladder = np.unique(ladder)
    pos = np.searchsorted(ladder, want)
    return ladder[np.minimum(pos, ladder.size - 1)].astype(np.int64)


_PADE13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
           129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
           40840800.0, 960960.0, 16380.0, 182.0, 1.0)


def expm_batch(M: FloatArray) -> FloatArray:
    """exp of every matrix in a stack (..., k, k): Pade 13 with scaling and squaring.

    Higham (2005)'s degree-13 approximant, theta_13 = 5.37, vectorised over the stack
    (scipy's ``expm`` loops over a stack in Python: 1-2 ms per 4x4 matrix).
    """
    shape = M.shape
    k = shape[-1]
    X = M.reshape(-1, k, k)
    norm = np.max(np.sum(np.abs(X), axis=1), axis=1)
    with np.errstate(divide="ignore"):
        s = np.maximum(0, np.ceil(np.log2(np.maximum(norm, 1e-300) / 5.371920351148152))).astype(np.int64)
    X = X / (2.0 ** s)[:, None, None]
    b = _PADE13
    ident = np.broadcast_to(np.eye(k), X.shape)
    X2 = X @ X
    X4 = X2 @ X2
    X6 = X4 @ X2
    U = X @ (X6 @ (b[13] * X6 + b[11] * X4 + b[9] * X2) + b[7] * X6 + b[5] * X4 + b[3] * X2 + b[1] * ident)
    V = X6 @ (b[12] * X6 + b[10] * X4 + b[8] * X2) + b[6] * X6 + b[4] * X4 + b[2] * X2 + b[0] * ident
    R = np.linalg.solve(V - U, V + U)
    for it in range(int(s.max(initial=0))):
        sq = s > it
        R[sq] = R[sq] @ R[sq]
    return R.reshape(shape)


def monodromy_dimension(plant: MillingPlant, setup: MillingSetup, steps: int) -> int:
    """Rows of the (reduced) monodromy matrix with ``steps`` per period: n + p x delayed outputs used."""
    W = step_force_matrices(setup, steps, plant.directions)
    scale = np.max(np.abs(W), axis=(1, 2))
    cut = np.flatnonzero(scale > 1e-14 * max(float(np.max(scale, initial=0.0)), 1e-300))
    used = {int(i) - steps for i in cut} | {int(i) - steps + 1 for i in cut}
    return plant.n + plant.p * len(used - {0})


class _Batch:
    """Monodromy matrices of a set of speeds sharing m, at per-speed depths."""

    def __init__(self, plant: MillingPlant, W: FloatArray, tau_s: FloatArray) -> None:
        self.plant = plant
        self.m = m = W.shape[0]
        self.tau = tau_s
        self.dt = tau_s / m
        n, p = plant.n, plant.p
        scale = np.max(np.abs(W), axis=(1, 2)) if W.size else np.zeros(m)
        self.cut = np.flatnonzero(scale > 1e-14 * max(float(np.max(scale, initial=0.0)), 1e-300))
        self.W = W[self.cut]  # (c, p, p)
        self.BW = np.einsum("ij,cjk->cik", plant.B, self.W)  # (c, n, p)
        self.BWC = np.einsum("cik,kl->cil", self.BW, plant.C)  # (c, n, n)
        used = sorted({int(i) - m for i in self.cut} | {int(i) - m + 1 for i in self.cut})
        self.delayed = [k for k in used if k != 0]  # y_k, k < 0, carried in the vector
        self.col = {k: n + p * r for r, k in enumerate(self.delayed)}
        self.dim = n + p * len(self.delayed)
        # free-flight runs between cutting steps: exp(A dt run) per speed
        self.runs: dict[int, FloatArray] = {}
        cut_set = set(int(i) for i in self.cut)
        self.schedule: list[tuple[str, int]] = []
        i = 0
        while i < m:
            if i in cut_set:
                self.schedule.append(("cut", i))
                i += 1
            else:
                j = i
                while j < m and j not in cut_set:
                    j += 1
                self.schedule.append(("free", j - i))
                i = j
        for length in {ln for kind, ln in self.schedule if kind == "free"}:
            self.runs[length] = expm_batch(plant.A[None, :, :] * (self.dt * length)[:, None, None])
        self.keep = sorted({m + k for k in self.delayed})  # X_j needed for the last rows

    def monodromy(self, depth: FloatArray) -> FloatArray:
        """Phi for each speed at its depth, shape (S, dim, dim)."""
        pl = self.plant
        n, p = pl.n, pl.p
        S = self.tau.size
        c = self.cut.size
        cut_pos = {int(i): r for r, i in enumerate(self.cut)}
        if c:
            big = np.zeros((S, c, n + 2 * p, n + 2 * p))
            big[:, :, :n, :n] = pl.A[None, None] + depth[:, None, None, None] * self.BWC[None]
            big[:, :, :n, n:n + p] = -depth[:, None, None, None] * self.BW[None]
            big[:, :, n:n + p, n + p:] = np.eye(p)
            E = expm_batch(big * self.dt[:, None, None, None])
            P = E[:, :, :n, :n]
            g0 = E[:, :, :n, n:n + p]
            g1 = E[:, :, :n, n + p:] / self.dt[:, None, None, None]
            Q0 = g0 - g1  # multiplies y_{i-m}
            Q1 = g1  # multiplies y_{i-m+1}
        X = np.zeros((S, n, self.dim))
        X[:, :, :n] = np.eye(n)
        C = pl.C
        y0 = np.einsum("ij,sjk->sik", C, X)  # y_0 = C x_0
        stored: dict[int, FloatArray] = {}
        if 0 in self.keep:
            stored[0] = X
        step = 0
        for kind, arg in self.schedule:
            if kind == "free":
                X = self.runs[arg] @ X
                step += arg
            else:
                r = cut_pos[arg]
                Xn = P[:, r] @ X
                for k, Q in ((arg - self.m, Q0[:, r]), (arg - self.m + 1, Q1[:, r])):
                    if k == 0:
                        Xn += Q @ y0
                    else:
                        col = self.col[k]
                        Xn[:, :, col:col + p] += Q
                X = Xn
                step += 1
            if step in self.keep and step not in stored:
                stored[step] = X
        rows = [X] + [np.einsum("ij,sjk->sik", C, stored[self.m + k]) for k in self.delayed]
        return np.concatenate(rows, axis=1)

    def critical(self, depth: FloatArray) -> tuple[FloatArray, ComplexArray]:
        """Spectral radius and the multiplier of largest modulus per speed."""
        mult = np.linalg.eigvals(self.monodromy(depth))
        k = np.argmax(np.abs(mult), axis=1)
        mu = mult[np.arange(mult.shape[0]), k]
        return np.abs(mu), mu.astype(np.complex128)


def boundary_kind(mu: complex) -> str:
    """``"flip"`` (real mu < -1), ``"hopf"`` (complex pair) or ``"fold"`` (real mu > 1)."""
    if abs(mu.imag) <= 1e-6 * abs(mu):
        return "flip" if mu.real < 0 else "fold"
    return "hopf"


@dataclass(frozen=True)
class DepthLimits:
    """Per-speed depth limits (the chart's rows), in the model's length unit."""

    spindle_speed_rpm: FloatArray
    depth_limit: FloatArray
    boundary: tuple[str, ...]
    steps_per_period: npt.NDArray[np.int64]
    critical_multiplier: ComplexArray
    evaluations: int


def depth_limits(
    plant: MillingPlant,
    setup: MillingSetup,
    speeds_rpm: npt.ArrayLike,
    depth_rtol: float = 0.005,
    start_depth: float | npt.ArrayLike | None = None,
    steps: int | None = None,
    steps_per_vibration: float = 24.0,
    min_steps: int = 40,
    factor: float = 1.5,
) -> DepthLimits:
    """The stability boundary depth at each speed, by bracketing and bisection.

    From ``start_depth`` (per speed or one value; :func:`milling_chart` passes the
    zero-order envelope) the depth is multiplied by ``factor`` while the process is
    stable and divided by it while it is not, which brackets the boundary; the bracket is then narrowed by safeguarded regula falsi on
    rho(a) - 1 until (hi - lo) <= depth_rtol hi. The returned depth is ``lo``, the
    largest depth verified stable; the critical multiplier is the one at ``hi``.

    Raises
    ------
    NotConvergedError
        When no boundary is found within 2^40 of the start depth at some speed.
    """
    speeds = np.atleast_1d(np.asarray(speeds_rpm, dtype=float))
    if speeds.size == 0 or np.any(~np.isfinite(speeds)) or np.any(speeds <= 0):
        raise InvalidParameterError("spindle speeds must be finite and > 0", field="spindle_speed_rpm")
    if not 1e-6 <= depth_rtol <= 0.5:
        raise InvalidParameterError("depth_rtol must be in [1e-6, 0.5]", field="depth_rtol")
    tau = 60.0 / (setup.teeth * speeds)
    if steps is not None:
        if steps < 2:
            raise InvalidParameterError("steps must be at least 2", field="steps")
        ms = np.full(speeds.size, int(steps), dtype=np.int64)
    else:
        ms = steps_for(plant, tau, steps_per_vibration, min_steps)
    a0 = np.broadcast_to(np.asarray(1.0 if start_depth is None else start_depth, dtype=float), speeds.shape)
    if np.any(~np.isfinite(a0)) or np.any(a0 <= 0):
        raise InvalidParameterError("start depths must be finite and > 0", field="start_depth")
    with blas_threads():
        return _depth_limits(plant, setup, speeds, tau, ms, a0, depth_rtol, factor)


def _depth_limits(plant: MillingPlant, setup: MillingSetup, speeds: FloatArray, tau: FloatArray,
                  ms: npt.NDArray[np.int64], a0: FloatArray, depth_rtol: float, factor: float) -> DepthLimits:
    depth = np.empty(speeds.size)
    mu_out = np.empty(speeds.size, dtype=np.complex128)
    evaluations = 0
    for m in np.unique(ms):
        W = step_force_matrices(setup, int(m), plant.directions)
        where = np.flatnonzero(ms == m)
        for start in range(0, where.size, MAX_BATCH):
            idx = where[start:start + MAX_BATCH]
            batch = _Batch(plant, W, tau[idx])
            lo, hi, mu, ev = _bisect(batch, a0[idx], depth_rtol, speeds[idx], factor)
            evaluations += ev
            depth[idx] = lo
            mu_out[idx] = mu
    kinds = tuple(boundary_kind(complex(x)) for x in mu_out)
    return DepthLimits(speeds, depth, kinds, ms, mu_out, evaluations)


def _bisect(batch: _Batch, a0: FloatArray, rtol: float, speeds: FloatArray, factor: float,
            ) -> tuple[FloatArray, FloatArray, ComplexArray, int]:
    S = speeds.size
    lo = np.zeros(S)
    hi = np.full(S, np.inf)
    r_lo = np.zeros(S)
    r_hi = np.full(S, np.nan)
    mu_hi = np.zeros(S, dtype=np.complex128)
    trial = a0.copy()
    evaluations = 0
    # bracket: double while stable, halve while unstable
    for _ in range(200):
        open_ = ~np.isfinite(hi) | (lo == 0)
        if not np.any(open_):
            break
        idx = np.flatnonzero(open_)
        sub = _sub(batch, idx)
        rho, mu = sub.critical(trial[idx])
        evaluations += 1
        stable = rho < 1.0
        s_idx, u_idx = idx[stable], idx[~stable]
        lo[s_idx], r_lo[s_idx] = trial[s_idx], rho[stable]
        hi[u_idx], r_hi[u_idx], mu_hi[u_idx] = trial[u_idx], rho[~stable], mu[~stable]
        trial[s_idx] = np.where(np.isfinite(hi[s_idx]), trial[s_idx], factor * trial[s_idx])
        trial[u_idx] = np.where(lo[u_idx] > 0, trial[u_idx], trial[u_idx] / factor)
        far = (trial > a0 * 1e12) | (trial < a0 * 1e-12)
        if np.any(far):
            k = int(np.flatnonzero(far)[0])
            raise NotConvergedError(
                f"no stability boundary found within a factor 1e12 of {a0[k]:.3g} at {speeds[k]:.6g} rpm",
                field="spindle_speed_rpm")
    # side: +1 after a step that moved lo (hi kept), -1 after one that moved hi, back to 0
    # when the same end moves twice in a row
    side = np.zeros(S, dtype=np.int64)
    for _ in range(200):
        active = (hi - lo) > rtol * hi
        if not np.any(active):
            break
        idx = np.flatnonzero(active)
        a_lo, a_hi = lo[idx], hi[idx]
        f_lo, f_hi = r_lo[idx] - 1.0, r_hi[idx] - 1.0
        x = a_lo + (a_hi - a_lo) * (-f_lo) / (f_hi - f_lo)
        width = a_hi - a_lo
        x = np.clip(x, a_lo + 0.02 * width, a_hi - 0.02 * width)
        # after a step that kept one end (side != 0) take the midpoint: regula falsi alone stalls
        # on curved rho, keeping one end for ever; with the midpoints every second step at
        # least halves the bracket. Regula falsi resumes once the same end has moved twice.
        x = np.where(side[idx] != 0, 0.5 * (a_lo + a_hi), x)
        # never aim finer than the tolerance: a point inside it cannot help
        x = np.clip(x, a_lo + 0.25 * rtol * a_hi, a_hi - 0.25 * rtol * a_hi)
        rho, mu = _sub(batch, idx).critical(x)
        evaluations += 1
        stable = rho < 1.0
        s_idx, u_idx = idx[stable], idx[~stable]
        lo[s_idx], r_lo[s_idx] = x[stable], rho[stable]
        hi[u_idx], r_hi[u_idx], mu_hi[u_idx] = x[~stable], rho[~stable], mu[~stable]
        side[s_idx] = np.where(side[s_idx] == 1, 0, 1)  # hi kept again
        side[u_idx] = np.where(side[u_idx] == -1, 0, -1)
    else:
        raise NotConvergedError("depth bisection did not converge", field="depth_rtol")
    return lo, hi, mu_hi, evaluations


def _sub(batch: _Batch, idx: npt.NDArray[np.int64]) -> _Batch:
    if idx.size == batch.tau.size:
        return batch
    out = object.__new__(_Batch)
    out.__dict__.update(batch.__dict__)
    out.tau = batch.tau[idx]
    out.dt = batch.dt[idx]
    out.runs = {k: v[idx] for k, v in batch.runs.items()}
    return out


def spectral_radius(plant: MillingPlant, setup: MillingSetup, speeds_rpm: npt.ArrayLike, depths: npt.ArrayLike,
                    steps: int | None = None, steps_per_vibration: float = 24.0, min_steps: int = 40) -> FloatArray:
    """Spectral radius on a speed x depth grid, shape (speeds, depths)."""
    speeds = np.atleast_1d(np.asarray(speeds_rpm, dtype=float))
    dep = np.atleast_1d(np.asarray(depths, dtype=float))
    if np.any(dep < 0) or not np.all(np.isfinite(dep)):
        raise InvalidParameterError("depths must be finite and >= 0", field="depths")
    tau = 60.0 / (setup.teeth * speeds)
    ms = np.full(speeds.size, int(steps)) if steps else steps_for(plant, tau, steps_per_vibration, min_steps)
    out = np.empty((speeds.size, dep.size))
    with blas_threads():
        _fill_radii(out, plant, setup, tau, ms, dep)
    return out


def _fill_radii(out: FloatArray, plant: MillingPlant, setup: MillingSetup, tau: FloatArray,
                ms: npt.NDArray[np.int64], dep: FloatArray) -> None:
    for m in np.unique(ms):
        W = step_force_matrices(setup, int(m), plant.directions)
        idx = np.flatnonzero(ms == m)
        batch = _Batch(plant, W, tau[idx])
        for j, a in enumerate(dep):
            out[idx, j] = batch.critical(np.full(idx.size, a))[0]


@dataclass(frozen=True)
class MillingChart:
    """The result of :func:`milling_chart` (the ``milling_chart`` job's answer)."""

    spindle_speed_rpm: FloatArray
    depth_limit: FloatArray
    depth_unit: str
    boundary: tuple[str, ...]
    steps_per_period: npt.NDArray[np.int64]
    critical_multiplier: ComplexArray
    depth_rtol: float
    zero_order_asymptote: float | None
    grid: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "spindle_speed_rpm": self.spindle_speed_rpm.tolist(),
            "depth_limit": self.depth_limit.tolist(),
            "depth_unit": self.depth_unit,
            "boundary": list(self.boundary),
            "steps_per_period": [int(m) for m in self.steps_per_period],
            "method": "semi-discretisation",
            "depth_rtol": self.depth_rtol,
            "critical_multiplier": {"real": self.critical_multiplier.real.tolist(),
                                    "imag": self.critical_multiplier.imag.tolist()},
            "zero_order_asymptote": self.zero_order_asymptote,
        }
        if self.grid is not None:
            out["grid"] = self.grid
        return out


def speed_grid(spindle_speed_rpm: tuple[float, float], points: int) -> FloatArray:
    """``points`` speeds evenly spaced from min to max (rpm)."""
    lo, hi = (float(v) for v in spindle_speed_rpm)
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo <= 0 or hi < lo:
        raise InvalidParameterError("spindle_speed_rpm must be [min, max] with 0 < min <= max",
                                    field="spindle_speed_rpm")
    if points < 1:
        raise InvalidParameterError("points must be at least 1", field="points")
    return np.linspace(lo, hi, int(points))


def zero_order_start(sys: StateSpace, setup: MillingSetup, x_channel: tuple[str, str] | None,
                     y_channel: tuple[str, str] | None, speeds_rpm: FloatArray,
                     ) -> tuple[FloatArray | None, float | None]:
    """The zero-order envelope at the speeds and its asymptote: where bracketing starts.

    ``(None, None)`` when the zero-order lobes have no finite boundary (the bracketing
    then starts from 1 length unit). Speeds where the envelope is infinite start at the
    asymptote.
    """
    lo, hi = float(speeds_rpm.min()), float(speeds_rpm.max())
    if hi <= lo * (1 + 1e-6):  # one speed: a short range around it
        lo, hi = lo * 0.999, hi * 1.001
    try:
        lobes = milling_lobes(sys, setup, x_channel, y_channel, spindle_speed_rpm=(lo, hi),
                              envelope_points=max(50, 4 * speeds_rpm.size))
    except (ValueError, ArithmeticError):
        return None, None
    a = float(lobes.asymptote)
    if not (math.isfinite(a) and a > 0):
        return None, None
    env = np.asarray(lobes.envelope_b_lim, dtype=float)
    sp = np.asarray(lobes.envelope_speed_rpm, dtype=float)
    ok = np.isfinite(env) & (env > 0)
    if ok.sum() < 2:
        return np.full(speeds_rpm.shape, a), a
    start = np.interp(speeds_rpm, sp[ok], env[ok])
    return np.maximum(start, a), a


def milling_chart(
    sys: StateSpace,
    setup: MillingSetup,
    x_channel: tuple[str, str] | None,
    y_channel: tuple[str, str] | None = None,
    spindle_speed_rpm: tuple[float, float] = (1000.0, 10000.0),
    points: int = 100,
    depth_rtol: float = 0.005,
    steps: int | None = None,
    grid_depths: npt.ArrayLike | None = None,
) -> MillingChart:
    """Stability chart (depth limit per spindle speed) of milling by semi-discretisation.

    Parameters
    ----------
    sys
        Stable, strictly proper model; displacements per forces in its units.
    setup
        Cutter and engagement; K_t in the model's force per length squared.
    x_channel, y_channel
        ``(output, input)`` of the feed and normal directions (None: rigid).
    spindle_speed_rpm, points
        Speed range and number of evenly spaced speeds.
    depth_rtol
        Relative width of the final bracket on each depth limit.
    steps
        Steps per tooth period for every speed (default chosen from the modes).
    grid_depths
        Optional depths (model length unit) at which the full speed x depth grid of
        spectral radii is returned as ``grid``.

    Returns
    -------
    MillingChart
        Depth limits in the model's length unit.
    """
    plant = milling_plant(sys, x_channel, y_channel)
    speeds = speed_grid(spindle_speed_rpm, points)
    start, asymptote = zero_order_start(sys, setup, x_channel, y_channel, speeds)
    lim = depth_limits(plant, setup, speeds, depth_rtol, start, steps)
    grid = None
    if grid_depths is not None:
        dep = np.atleast_1d(np.asarray(grid_depths, dtype=float))
        rho = spectral_radius(plant, setup, speeds, dep, steps)
        grid = {"depths": dep.tolist(), "spectral_radius": rho.tolist()}
    return MillingChart(speeds, lim.depth_limit, plant.length_unit, lim.boundary, lim.steps_per_period,
                        lim.critical_multiplier, float(depth_rtol), asymptote, grid)


__all__ = ["DepthLimits", "expm_batch", "monodromy_dimension", "MillingChart", "MillingPlant", "boundary_kind", "depth_limits", "milling_chart",
           "milling_plant", "spectral_radius", "speed_grid", "step_force_matrices", "steps_for",
           "zero_order_start"]
