"""The b_max-optimal state feedback: LMI start, local refinement, fixed-gain certificate.

The synthesis LMI of the ``bmax`` method (positive-real lemma with Y = K X, in
:mod:`lmi`; derivation in docs/synthesis.md) is exact on its own, but the control-
effort bound must share its Lyapunov matrix X, and that coupling is conservative: on
the rig models the certified b is 5-10 times below what the designed gain achieves,
and a gain designed against that pessimistic bound is not the best one. The design is
therefore finished in three steps:

1. LMI designs (the bmax LMI, and the H-infinity LMI with the same effort bound) give
   starting gains; the one with the larger *verified* b_max is kept;
2. local refinement of the gain on the true objective: maximise min Re g(j omega)
   (equivalently b_max) subject to the true closed-loop effort
   ||T_{u,w}||_inf <= bound and stability (Nelder-Mead on the scaled gain, with the
   constraint as an exact penalty, on a pole-placed frequency grid);
3. a fixed-gain certificate: with K fixed the positive-real lemma with its own
   Lyapunov matrix is exact, so minimising eta there certifies b >= 1 / eta for
   the final gain; the effort bound is certified by the bounded real lemma likewise.

The result is verified like every design (:mod:`verify`, the b_max engine).
"""

from __future__ import annotations

from collections.abc import Callable

import cvxpy as cp
import numpy as np
import numpy.typing as npt
import scipy.optimize

from app.engine.core.errors import InfeasibleError
from app.engine.synthesis import lmi
from app.engine.synthesis.plant import GeneralizedPlant
from app.engine.synthesis.scaling import Scaling
from app.engine.synthesis.verify import LoopChannel, eigvals, hinf_norm

FloatArray = npt.NDArray[np.float64]

#: Evaluation budget of the local refinement.
REFINE_MAX_EVAL = 600
#: Relative safety margin on the effort bound inside the refinement.
EFFORT_MARGIN = 2e-3


def _grid(poles: npt.NDArray[np.complex128]) -> FloatArray:
    from app.engine.stability.bmax import omega_grid

    return omega_grid(poles, per_mode=41, per_decade=30)


def _channel_eval(Acl: FloatArray, B: FloatArray, C: FloatArray, D: FloatArray, w: FloatArray) -> npt.NDArray[np.complex128]:
    """C (j w I - A)^-1 B + D for all w, shape (p, m, F), by eigendecomposition."""
    lam, V = np.linalg.eig(Acl)
    left = C @ V
    right = np.linalg.solve(V, B.astype(np.complex128))
    res = 1.0 / (1j * w[:, None] - lam[None, :])
    return np.einsum("pk,fk,km->pmf", left, res, right) + D[:, :, None]


def refine_state_gain(
    plant: GeneralizedPlant,
    S: Scaling,
    starts: list[FloatArray],
    effort_bound: float | None,
    gain_bound: float | None,
    region_penalty: Callable[[npt.NDArray[np.complex128]], float] | None = None,
) -> tuple[FloatArray, float]:
    """Maximise the true b_max over the state gain K (u = K x), from ``starts``.

    Returns
    -------
    K, min_re
        The best gain found (original units) and its grid estimate of min Re g.
    """
    assert plant.cutting is not None
    cut = plant.cutting
    A, B2 = plant.A, plant.B2

    def parts(K: FloatArray) -> tuple[FloatArray, float, float] | None:
        Acl = A + B2 @ K
        lam = eigvals(Acl)
        if np.max(lam.real) >= -1e-9 * max(1.0, float(np.max(np.abs(lam)))):
            return None
        w = _grid(lam)
        g = _channel_eval(Acl, cut.Bw, cut.Cz + cut.Dzu @ K, cut.Dzw + cut.Dzu @ K @ cut.Dw21, w)[0, 0]
        min_re = float(np.min(g.real))
        eff = 0.0
        if effort_bound is not None:
            # exact (Hamiltonian) effort norm: a grid estimate misses sharp peaks
            eff = hinf_norm(LoopChannel(Acl, plant.B1, K, np.zeros((plant.nu, plant.nw))), 1e-6, confirm=False)[0]
        return Acl, min_re, eff

    best_feasible: list[tuple[float, FloatArray]] = []

    def objective_of(K: FloatArray) -> float:
        r = parts(K)
        if r is None:
            return 1e6
        _, min_re, eff = r
        pen = 0.0
        if effort_bound is not None:
            pen += max(0.0, eff / (effort_bound * (1 - EFFORT_MARGIN)) - 1.0)
        if gain_bound is not None:
            pen += max(0.0, float(np.linalg.norm(K, 2)) / (gain_bound * (1 - EFFORT_MARGIN)) - 1.0)
        if region_penalty is not None:
            pen += region_penalty(eigvals(r[0]))
        if min_re >= 0:
            val = -30.0
        else:
            val = float(np.log(-min_re))
        if pen == 0.0 and (not best_feasible or val < best_feasible[0][0]):
            best_feasible[:] = [(val, K)]
        return val + 1e3 * pen

    def to_K(theta: FloatArray) -> FloatArray:
        return S.state_gain_back(theta.reshape(plant.nu, plant.n))

    def to_theta(K: FloatArray) -> FloatArray:
        return (np.linalg.solve(S.Su, K) @ S.T).ravel()

    f: Callable[[FloatArray], float] = lambda th: objective_of(to_K(th))  # noqa: E731
    best_theta, best_val = None, np.inf
    for K0 in starts:
        th0 = to_theta(K0)
        v0 = f(th0)
        if v0 < best_val:
            best_theta, best_val = th0, v0
    assert best_theta is not None
    scale = np.maximum(np.abs(best_theta), 0.05 * max(float(np.max(np.abs(best_theta))), 1e-3))
    simplex = np.vstack([best_theta] + [best_theta + 0.1 * scale[i] * np.eye(best_theta.size)[i] for i in range(best_theta.size)])
    res = scipy.optimize.minimize(
        f, best_theta, method="Nelder-Mead",
        options={"maxfev": REFINE_MAX_EVAL, "xatol": 1e-6, "fatol": 1e-7, "initial_simplex": simplex},
    )
    del res
    if not best_feasible:
        raise InfeasibleError(
            "bmax: no starting gain meets the effort and pole-region constraints", field="constraints"
        )
    K = best_feasible[0][1]
    r = parts(K)
    return K, (r[1] if r is not None else np.nan)


def certify_fixed_gain(
    plant: GeneralizedPlant, S: Scaling, K: FloatArray, backoff: float, solver: str
) -> float:
    """Certified b for a fixed state gain: min eta in the PR lemma with its own Lyapunov matrix.

    Solved in the scaled coordinates of ``S`` (the closed loop A + B2 K transforms like A).
    Returns b_cert = 1 / (eta* (1 + backoff)) (inf when eta* <= 0).
    """
    assert plant.cutting is not None
    ch = S.channel(plant.cutting)
    Ks = np.linalg.solve(S.Su, K) @ S.T
    As = S.Tinv @ (plant.A @ S.T) / S.omega0 + (S.Tinv @ plant.B2 @ S.Su / S.omega0) @ Ks
    cw = max(float(np.linalg.norm(ch.Bw)), 1e-300)
    Cc = ch.Cz + ch.Dzu @ Ks
    cz = max(float(np.linalg.norm(Cc)), 1e-300)
    b = ch.Bw / cw
    c = Cc / cz
    d = float((ch.Dzw + ch.Dzu @ Ks @ ch.Dw21)[0, 0]) / (cw * cz)
    n = plant.n
    P = cp.Variable((n, n), symmetric=True)
    eta = cp.Variable()
    M = cp.bmat([[As.T @ P + P @ As, P @ b - c.T], [b.T @ P - c, cp.reshape(-(2 * d + eta), (1, 1), order="C")]])
    prob = cp.Problem(cp.Minimize(eta), [lmi.sym(M) << -1e-9 * np.eye(n + 1), P >> 1e-9 * np.eye(n), P << 1e6 * np.eye(n)])
    lmi.solve(prob, solver, "fixed-gain b_max certificate")
    assert eta.value is not None
    eta_s = float(eta.value) * (1 + backoff) + 1e-12
    eta_o = eta_s * cw * cz
    return float("inf") if eta_o <= 0 else 1.0 / eta_o
