"""Independent verification of a synthesised controller.

Nothing here uses the LMI solver's certificate: the closed loop is formed from the
plant and the reconstructed controller, and its properties are computed afresh.

* stability: the eigenvalues of the closed-loop A;
* H-infinity norm: the level-set (Hamiltonian) algorithm of Boyd, Balakrishnan and
  Kabamba (1989) in the quadratically convergent form of Bruinsma and Steinbuch
  (1990), then *confirmed* on a dense frequency grid (the grid peak may not exceed
  the norm, and the norm must be attained at the frequency found);
* H2 norm: trace(C W C^T) with W the controllability Gramian from a Lyapunov
  equation (Zhou, Doyle and Glover 1996, lemma 4.4);
* b_max: :func:`app.engine.stability.bmax.b_max` (the chatter-stability engine).

References
----------
Boyd, S., Balakrishnan, V. and Kabamba, P. (1989), "A bisection method for computing
the H-infinity norm of a transfer matrix", Math. Control Signals Systems 2, 207-219.
Bruinsma, N. A. and Steinbuch, M. (1990), "A fast algorithm to compute the
H-infinity norm of a transfer function matrix", Systems & Control Letters 14, 287-293.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.linalg

from app.engine.core.errors import NotConvergedError
from app.engine.synthesis.plant import Channel, GeneralizedPlant

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

#: Relative accuracy of the H-infinity norm computation.
HINF_RTOL = 1e-8
#: Points of the confirming frequency grid.
GRID_POINTS = 4000
#: Largest relative residual of the H2 Lyapunov solution accepted as verified.
H2_RESIDUAL_RTOL = 1e-10


def eigvals(A: FloatArray) -> ComplexArray:
    """Eigenvalues as complex128 (numpy's eigvals is typed float-or-complex)."""
    return np.asarray(np.linalg.eigvals(np.asarray(A, dtype=np.float64)), dtype=np.complex128)


@dataclass(frozen=True)
class Controller:
    """u = Ck xk + Dk y, dxk/dt = Ak xk + Bk y (a static gain when it has no states)."""

    Ak: FloatArray
    Bk: FloatArray
    Ck: FloatArray
    Dk: FloatArray

    @property
    def order(self) -> int:
        return int(self.Ak.shape[0])

    @classmethod
    def static(cls, K: FloatArray) -> Controller:
        nu, ny = K.shape
        return cls(np.zeros((0, 0)), np.zeros((0, ny)), np.zeros((nu, 0)), np.asarray(K, dtype=np.float64))


@dataclass(frozen=True)
class LoopChannel:
    """A closed-loop channel (A, B, C, D) of plant and controller."""

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray


def closed_loop(plant: GeneralizedPlant, K: Controller, ch: Channel | None = None) -> LoopChannel:
    """The closed loop of ``plant`` and ``K`` on channel ``ch`` (default w -> z).

    Handles D22 != 0 (the loop must be well posed: I - Dk D22 invertible).

    Raises
    ------
    NotConvergedError
        An ill-posed loop (I - Dk D22 singular).
    """
    ch = ch or plant.main_channel()
    n, nk = plant.n, K.order
    M = np.eye(plant.nu) - K.Dk @ plant.D22
    if np.linalg.cond(M) > 1e12:
        raise NotConvergedError("the loop is ill-posed: I - Dk D22 is singular", field="plant.D22")
    Mi = np.linalg.inv(M)
    Ux = Mi @ K.Dk @ plant.C2
    Uk = Mi @ K.Ck
    Uw = Mi @ K.Dk @ ch.Dw21
    # y = C2 x + D21 w + D22 u
    Yx = plant.C2 + plant.D22 @ Ux
    Yk = plant.D22 @ Uk
    Yw = ch.Dw21 + plant.D22 @ Uw
    A = np.block([[plant.A + plant.B2 @ Ux, plant.B2 @ Uk], [K.Bk @ Yx, K.Ak + K.Bk @ Yk]])
    B = np.vstack([ch.Bw + plant.B2 @ Uw, K.Bk @ Yw])
    C = np.hstack([ch.Cz + ch.Dzu @ Ux, ch.Dzu @ Uk])
    D = ch.Dzw + ch.Dzu @ Uw
    assert A.shape == (n + nk, n + nk)
    return LoopChannel(A, B, C, D)


def sigma_max(L: LoopChannel, omega_rad_s: npt.ArrayLike) -> FloatArray:
    """Largest singular value of C (j omega I - A)^-1 B + D at each frequency.

    Vectorised over frequency through :func:`app.engine.core.frequency.evaluator` (modal
    form when well conditioned and spot-checked, else complex Schur).
    """
    from app.engine.core.frequency import evaluator
    from app.engine.core.statespace import StateSpace

    w = np.atleast_1d(np.asarray(omega_rad_s, dtype=np.float64))
    if L.A.shape[0] == 0:
        return np.full(w.size, float(np.linalg.norm(L.D, 2)))
    sys = StateSpace.from_arrays(L.A, L.B, L.C, L.D)
    G = evaluator(sys).at(w)  # (p, m, F)
    if G.shape[0] == 1 or G.shape[1] == 1:
        return np.asarray(np.sqrt(np.sum(np.abs(G) ** 2, axis=(0, 1))), dtype=np.float64)
    return np.asarray(np.linalg.svd(np.moveaxis(G, 2, 0), compute_uv=False)[:, 0], dtype=np.float64)


def _sigma_direct(L: LoopChannel, w: FloatArray) -> FloatArray:
    """sigma_max by dense solves (few frequencies, small models: cheaper than a decomposition)."""
    n = L.A.shape[0]
    out = np.empty(w.size)
    for i, om in enumerate(w):
        G = L.C @ np.linalg.solve(1j * om * np.eye(n) - L.A, L.B) + L.D
        out[i] = float(np.linalg.norm(G, 2))
    return out


def _hamiltonian_imag_freqs(L: LoopChannel, gamma: float) -> FloatArray:
    """Frequencies omega >= 0 where sigma_max(G(j omega)) = gamma (imaginary Hamiltonian eigenvalues)."""
    A, B, C, D = L.A, L.B, L.C, L.D
    m = B.shape[1]
    p = C.shape[0]
    R = gamma**2 * np.eye(m) - D.T @ D
    Ri = np.linalg.inv(R)
    F = A + B @ Ri @ D.T @ C
    H = np.block([[F, B @ Ri @ B.T], [-C.T @ (np.eye(p) + D @ Ri @ D.T) @ C, -F.T]])
    ev = eigvals(H)
    scale = max(float(np.max(np.abs(ev))), 1e-300)
    # an eigenvalue on the axis is computed with |Re| ~ eps * ||H||; off-axis ones at a
    # level just above the norm sit at ~ sqrt(rtol) |lambda| from it
    imag = ev[np.abs(ev.real) <= 1e-6 * np.maximum(np.abs(ev), 1e-3 * scale)]
    return np.asarray(np.sort(np.unique(np.round(np.abs(imag.imag), 12))), dtype=np.float64)


def hinf_norm(L: LoopChannel, rtol: float = HINF_RTOL, confirm: bool = True) -> tuple[float, float]:
    """H-infinity norm of a *stable* closed-loop channel and the peak frequency (rad/s).

    Level-set iteration (Bruinsma and Steinbuch 1990): from a lower bound gamma_lb
    (at omega = 0, infinity and the pole frequencies), the imaginary eigenvalues of the
    Hamiltonian at (1 + 2 rtol) gamma_lb bracket the frequencies where the gain exceeds
    the level; the midpoints give a better lower bound. Stops when the level has no
    crossings. The result is then confirmed on a dense grid.

    Raises
    ------
    NotConvergedError
        When the grid finds a gain above the computed norm (the Hamiltonian eigenvalue
        test was misled), or the iteration does not settle.
    """
    # the norm is homogeneous in B and C: compute it for B / nb, C / nc, D / (nb nc) and
    # multiply back, so that neither gamma^2 in the Hamiltonian nor |G|^2 on the grid
    # overflows or underflows for gains far from 1
    nb = float(np.max(np.abs(L.B))) if L.B.size else 0.0
    nc = float(np.max(np.abs(L.C))) if L.C.size else 0.0
    if nb == 0.0 or nc == 0.0:
        return 0.0, 0.0
    if nb != 1.0 or nc != 1.0:
        with np.errstate(under="ignore"):
            Ln = LoopChannel(L.A, L.B / nb, L.C / nc, (L.D / nb) / nc)
        g, w = hinf_norm(Ln, rtol, confirm)
        with np.errstate(over="ignore"):
            out = g * nb * nc
        if not np.isfinite(out):
            raise NotConvergedError("the closed loop's H-infinity norm overflows float64", field="controller")
        return out, w
    A = L.A
    n = A.shape[0]
    dnorm = float(np.linalg.norm(L.D, 2)) if L.D.size else 0.0
    if n == 0:
        return dnorm, 0.0
    lam = eigvals(A)
    cand = [0.0]
    for p in lam:
        cand.append(abs(p.imag))
        cand.append(abs(p))
    cand_arr = np.unique(np.array(cand))
    vals = sigma_max(L, cand_arr) if confirm else _sigma_direct(L, cand_arr)
    k = int(np.argmax(vals))
    glb, wpk = float(vals[k]), float(cand_arr[k])
    if dnorm > glb:
        glb, wpk = dnorm, np.inf
    if glb == 0.0:
        return 0.0, 0.0
    sig = sigma_max if confirm else _sigma_direct
    glb, wpk = _level_set_iterations(L, glb, wpk, rtol, sig)
    if confirm:
        peak, w_grid = _grid_peak(L, lam)
        if peak > glb * (1.0 + 1e3 * rtol):
            # the eigenvalue test missed a crossing: restart from the grid's lower bound
            glb, wpk = _level_set_iterations(L, peak, w_grid, rtol, sig)
            peak, w_grid = _grid_peak(L, lam)
            if peak > glb * (1.0 + 1e3 * rtol):
                raise NotConvergedError(
                    f"H-infinity norm check failed: grid gain {peak:.10g} exceeds the computed norm {glb:.10g}",
                    field="controller",
                )
    return glb, wpk


def _level_set_iterations(
    L: LoopChannel, glb: float, wpk: float, rtol: float, sig: Any,
) -> tuple[float, float]:
    for _ in range(60):
        g = (1.0 + 2.0 * rtol) * glb
        ws = _hamiltonian_imag_freqs(L, g)
        if ws.size == 0:
            return glb, wpk
        if ws.size == 1:
            mids = ws
        else:
            mids = np.concatenate([0.5 * (ws[:-1] + ws[1:]), ws])
        sv = sig(L, mids)
        k = int(np.argmax(sv))
        if sv[k] <= glb * (1.0 + 1e-14):
            return glb, wpk
        glb, wpk = float(sv[k]), float(mids[k])
    raise NotConvergedError("the H-infinity norm iteration did not converge", field="controller")


def _grid_peak(L: LoopChannel, lam: ComplexArray) -> tuple[float, float]:
    mags = np.abs(lam[np.abs(lam) > 0])
    lo = float(mags.min()) * 1e-3 if mags.size else 1e-3
    hi = float(mags.max()) * 1e3 if mags.size else 1e3
    grid = np.logspace(np.log10(lo), np.log10(hi), GRID_POINTS)
    extra = [abs(p.imag) + s * abs(p.real) for p in lam if p.imag > 0 for s in np.linspace(-3, 3, 25)]
    grid = np.unique(np.concatenate([grid, np.array([x for x in extra if x > 0]), [0.0]]))
    sv = sigma_max(L, grid)
    k = int(np.argmax(sv))
    return float(sv[k]), float(grid[k])


def h2_norm(L: LoopChannel) -> float:
    """H2 norm of a stable channel from the controllability Gramian (inf when D != 0).

    Computed on a scaled copy, so that a closed loop whose plant and controller
    coordinates differ by many orders of magnitude (a measurement scaled by 2**31)
    neither loses the answer nor overflows: B and C are divided by their largest
    entries, A is balanced by an exact diagonal similarity (powers of two, LAPACK
    gebal), and the norm is multiplied back after the square root. The Lyapunov
    solution is then checked by its residual.

    Raises
    ------
    NotConvergedError
        The Lyapunov equation is too ill-conditioned to give a verified value (the
        solver had to perturb it, or its residual is not small); ``field="controller"``.
    """
    if L.D.size and float(np.max(np.abs(L.D))) > 0:
        return float("inf")
    if L.A.shape[0] == 0:
        return 0.0
    nb = float(np.max(np.abs(L.B))) if L.B.size else 0.0
    nc = float(np.max(np.abs(L.C))) if L.C.size else 0.0
    if nb == 0.0 or nc == 0.0:
        return 0.0
    _, (s, _perm) = scipy.linalg.matrix_balance(L.A, permute=False, separate=True)
    s = np.asarray(s, dtype=np.float64)
    A = L.A * (s[None, :] / s[:, None])
    B = (L.B / nb) / s[:, None]
    C = (L.C / nc) * s[None, :]
    fb, fc = float(np.max(np.abs(B))), float(np.max(np.abs(C)))
    B, C = B / fb, C / fc
    Q = B @ B.T
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        W = scipy.linalg.solve_continuous_lyapunov(A, -Q)
    residual = float(np.linalg.norm(A @ W + W @ A.T + Q, 1))
    ref = 2.0 * float(np.linalg.norm(A, 1)) * float(np.linalg.norm(W, 1)) + float(np.linalg.norm(Q, 1))
    if caught or not np.all(np.isfinite(W)) or residual > H2_RESIDUAL_RTOL * ref:
        why = str(caught[0].message) if caught else f"relative Lyapunov residual {residual / max(ref, 1e-300):.3g}"
        raise NotConvergedError(
            f"the closed loop's H2 norm cannot be verified: the Lyapunov equation is ill-conditioned ({why})",
            field="controller",
        )
    val = float(np.trace(C @ W @ C.T))
    out = float(np.sqrt(max(val, 0.0))) * fb * fc
    with np.errstate(over="ignore"):
        out = out * nb * nc
    if not np.isfinite(out):
        raise NotConvergedError("the closed loop's H2 norm overflows float64", field="controller")
    return out


def is_stable(A: FloatArray) -> bool:
    """All eigenvalues strictly in the open left half-plane."""
    if A.shape[0] == 0:
        return True
    return bool(np.all(eigvals(A).real < 0))


def pole_regions_hold(
    poles: ComplexArray,
    min_damping: float | None,
    min_decay_rate: float | None,
    max_natural_frequency_rad_s: float | None,
    rtol: float = 1e-6,
) -> list[str]:
    """The region constraints the poles violate (empty when all hold)."""
    bad: list[str] = []
    if poles.size == 0:
        return bad
    wn = np.abs(poles)
    if min_damping is not None:
        zeta = np.where(wn > 0, -poles.real / np.where(wn > 0, wn, 1.0), 1.0)
        if float(np.min(zeta)) < min_damping - rtol:
            bad.append(f"min_damping: smallest damping ratio {float(np.min(zeta)):.6g} < {min_damping:g}")
    if min_decay_rate is not None:
        worst = float(np.max(poles.real))
        if worst > -min_decay_rate * (1 - rtol):
            bad.append(f"min_decay_rate: slowest pole has Re = {worst:.6g} > -{min_decay_rate:g}")
    if max_natural_frequency_rad_s is not None and float(np.max(wn)) > max_natural_frequency_rad_s * (1 + rtol):
        bad.append(f"max_natural_frequency_rad_s: fastest pole |p| = {float(np.max(wn)):.6g} rad/s")
    return bad
