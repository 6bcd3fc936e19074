"""LMI building blocks in cvxpy, for state feedback and full-order output feedback.

Both parametrisations express the closed loop *affinely* in the decision variables,
so that every specification is one LMI in the same variables:

* **state feedback** u = K x (Bernussou, Peres and Geromel 1989): X = P^-1, Y = K X;
  the closed loop appears as ``AX = A X + B2 Y``, ``CX = Cz X + Dzu Y``,
  ``B = Bw``, ``D = Dzw``, ``Lyap = X``.
* **output feedback** (Gahinet and Apkarian 1994; Scherer, Gahinet and Chilali 1997,
  eqs. (29)-(31)): variables X, Y (symmetric), Ahat, Bhat, Chat, Dhat;
  ``AX = [[A X + B2 Chat, A + B2 Dhat C2], [Ahat, Y A + Bhat C2]]``,
  ``B = [[Bw + B2 Dhat D21], [Y Bw + Bhat D21]]``,
  ``CX = [Cz X + Dzu Chat, Cz + Dzu Dhat C2]``, ``D = Dzw + Dzu Dhat D21``,
  ``Lyap = [[X, I], [I, Y]]``.

The specifications (all with closed-loop Lyapunov matrix ``Lyap``):

* bounded real lemma, ||T||_inf < gamma:
  ``[[He AX, B, CX^T], [B^T, -gamma I, D^T], [CX, D, -gamma I]] < 0``;
* H2, ||T||_2^2 < trace Z: ``[[He AX, B], [B^T, -I]] < 0``,
  ``[[Lyap, CX^T], [CX, Z]] > 0``, ``D = 0``;
* positive real, Re T(j omega) >= -eta / 2 (the b_max method, docs/synthesis.md):
  ``[[He AX, B - CX^T], [B^T - CX, -(2 D + eta)]] <= 0``;
* Chilali-Gahinet LMI regions ``L0 (x) Lyap + L1 (x) AX + L1^T (x) AX^T < 0``.

cvxpy has no strict inequalities: "< 0" is imposed as "<= -eps I" with an explicit
margin ``eps``, and the second (back-off) solve maximises that margin.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np
import numpy.typing as npt

from app.engine.core.errors import InfeasibleError, InvalidParameterError, NotConvergedError
from app.engine.synthesis.plant import Channel, GeneralizedPlant

FloatArray = npt.NDArray[np.float64]

#: Solvers accepted (cvxpy names).
SOLVERS = {"clarabel": "CLARABEL", "scs": "SCS"}


def he(M: Any) -> Any:
    """M + M^T."""
    return M + M.T


def sym(M: Any) -> Any:
    """Symmetric part, so cvxpy accepts the expression in a PSD constraint."""
    return (M + M.T) / 2


@dataclass
class Affine:
    """The closed loop of one channel, affine in the decision variables."""

    B: Any
    CX: Any
    D: Any


@dataclass
class StateFeedbackVars:
    """X = P^-1 (n x n, symmetric), Y = K X (nu x n)."""

    p: GeneralizedPlant
    X: Any = field(init=False)
    Y: Any = field(init=False)

    def __post_init__(self) -> None:
        self.X = cp.Variable((self.p.n, self.p.n), symmetric=True, name="X")
        self.Y = cp.Variable((self.p.nu, self.p.n), name="Y")

    @property
    def size(self) -> int:
        return self.p.n

    def lyap(self) -> Any:
        return self.X

    def AX(self) -> Any:
        return self.p.A @ self.X + self.p.B2 @ self.Y

    def channel(self, ch: Channel) -> Affine:
        return Affine(ch.Bw, ch.Cz @ self.X + ch.Dzu @ self.Y, ch.Dzw)

    def gain(self) -> FloatArray:
        X = np.asarray(self.X.value)
        Y = np.asarray(self.Y.value)
        return np.linalg.solve(X.T, Y.T).T


@dataclass
class OutputFeedbackVars:
    """The Scherer-Gahinet-Chilali variables (X, Y, Ahat, Bhat, Chat, Dhat), D22 = 0."""

    p: GeneralizedPlant
    X: Any = field(init=False)
    Y: Any = field(init=False)
    Ah: Any = field(init=False)
    Bh: Any = field(init=False)
    Ch: Any = field(init=False)
    Dh: Any = field(init=False)

    fixed_D: FloatArray | None = None

    def __post_init__(self) -> None:
        n, nu, ny = self.p.n, self.p.nu, self.p.ny
        self.X = cp.Variable((n, n), symmetric=True, name="X")
        self.Y = cp.Variable((n, n), symmetric=True, name="Y")
        self.Ah = cp.Variable((n, n), name="Ahat")
        self.Bh = cp.Variable((n, ny), name="Bhat")
        self.Ch = cp.Variable((nu, n), name="Chat")
        # H2 needs D11 + D12 Dhat D21 = 0 exactly: Dhat is then a constant
        self.Dh = cp.Variable((nu, ny), name="Dhat") if self.fixed_D is None else cp.Constant(self.fixed_D)

    @property
    def size(self) -> int:
        return 2 * self.p.n

    def lyap(self) -> Any:
        n = self.p.n
        return cp.bmat([[self.X, np.eye(n)], [np.eye(n), self.Y]])

    def AX(self) -> Any:
        p = self.p
        return cp.bmat([
            [p.A @ self.X + p.B2 @ self.Ch, p.A + p.B2 @ self.Dh @ p.C2],
            [self.Ah, self.Y @ p.A + self.Bh @ p.C2],
        ])

    def channel(self, ch: Channel) -> Affine:
        p = self.p
        B = cp.vstack([ch.Bw + p.B2 @ self.Dh @ ch.Dw21, self.Y @ ch.Bw + self.Bh @ ch.Dw21])
        CX = cp.hstack([ch.Cz @ self.X + ch.Dzu @ self.Ch, ch.Cz + ch.Dzu @ self.Dh @ p.C2])
        D = ch.Dzw + ch.Dzu @ self.Dh @ ch.Dw21
        return Affine(B, CX, D)

    def controller(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Controller reconstruction (Scherer, Gahinet and Chilali 1997, section IV-A).

        With M N^T = I - X Y (from an SVD, so both factors are equally conditioned):
        Dk = Dhat, Ck = (Chat - Dk C2 X) M^-T, Bk = N^-1 (Bhat - Y B2 Dk),
        Ak = N^-1 (Ahat - N Bk C2 X - Y B2 Ck M^T - Y (A + B2 Dk C2) X) M^-T.
        """
        p = self.p
        X, Y = np.asarray(self.X.value), np.asarray(self.Y.value)
        X, Y = (X + X.T) / 2, (Y + Y.T) / 2
        Ah, Bh = np.asarray(self.Ah.value), np.asarray(self.Bh.value)
        Ch, Dh = np.asarray(self.Ch.value), np.asarray(self.Dh.value)
        U, s, Vt = np.linalg.svd(np.eye(p.n) - X @ Y)
        if s.min() <= 1e-12 * max(1.0, s.max()):
            raise NotConvergedError(
                "controller reconstruction failed: I - X Y is singular (the certificate is "
                "at the boundary of feasibility)", field="controller",
            )
        M = U * np.sqrt(s)
        N = Vt.T * np.sqrt(s)
        Dk = Dh
        MinvT = np.linalg.inv(M).T
        Ck = (Ch - Dk @ p.C2 @ X) @ MinvT
        Bk = np.linalg.solve(N, Bh - Y @ p.B2 @ Dk)
        Ak = np.linalg.solve(N, Ah - N @ Bk @ p.C2 @ X - Y @ p.B2 @ Ck @ M.T - Y @ (p.A + p.B2 @ Dk @ p.C2) @ X) @ MinvT
        return Ak, Bk, Ck, Dk


Vars = StateFeedbackVars | OutputFeedbackVars


def brl(v: Vars, ch: Channel, gamma: Any, margin: Any) -> Any:
    """Bounded real lemma: ||T_ch||_inf < gamma (scaled)."""
    a = v.channel(ch)
    nw = ch.Bw.shape[1]
    nz = ch.Cz.shape[0]
    M = cp.bmat([
        [he(v.AX()), a.B, a.CX.T],
        [a.B.T, -gamma * np.eye(nw), _t(a.D)],
        [a.CX, a.D, -gamma * np.eye(nz)],
    ])
    return sym(M) << -margin * np.eye(v.size + nw + nz)


def _t(D: Any) -> Any:
    return D.T


def h2(v: Vars, ch: Channel, Z: Any, margin: Any) -> list[Any]:
    """||T_ch||_2^2 < trace Z, with the feedthrough forced to zero."""
    a = v.channel(ch)
    nw = ch.Bw.shape[1]
    nz = ch.Cz.shape[0]
    out = [
        sym(cp.bmat([[he(v.AX()), a.B], [a.B.T, -np.eye(nw)]])) << -margin * np.eye(v.size + nw),
        sym(cp.bmat([[v.lyap(), a.CX.T], [a.CX, Z]])) >> margin * np.eye(v.size + nz),
    ]
    D = a.D.value if isinstance(a.D, cp.Expression) else a.D
    if np.any(np.abs(np.asarray(D)) > 1e-12):
        raise InvalidParameterError(
            "H2 needs zero closed-loop feedthrough from w to z (D11 = 0 under state feedback, "
            "D11 + D12 Dk D21 = 0 solvable under output feedback)", field="plant.D11"
        )
    return out


def h2_feedthrough(p: GeneralizedPlant) -> FloatArray:
    """The constant Dhat with D11 + D12 Dhat D21 = 0 (zero when D11 = 0).

    Raises
    ------
    InvalidParameterError
        When no such Dhat exists (the H2 norm is infinite for every controller).
    """
    if not np.any(p.D11 != 0):
        return np.zeros((p.nu, p.ny))
    Dh = -np.linalg.pinv(p.D12) @ p.D11 @ np.linalg.pinv(p.D21)
    res = p.D11 + p.D12 @ Dh @ p.D21
    if np.linalg.norm(res) > 1e-9 * max(1.0, float(np.linalg.norm(p.D11))):
        raise InvalidParameterError(
            "H2 is infinite for every controller: D11 + D12 Dk D21 = 0 has no solution", field="plant.D11"
        )
    return Dh


def positive_real(v: Vars, ch: Channel, eta: Any, margin: Any) -> Any:
    """Re T_ch(j omega) >= -eta / 2 for all omega (SISO channel): the b_max LMI."""
    a = v.channel(ch)
    M = cp.bmat([[he(v.AX()), a.B - a.CX.T], [a.B.T - a.CX, cp.reshape(-(2 * a.D + eta), (1, 1), order="C")]])
    return sym(M) << -margin * np.eye(v.size + 1)


def regions(
    v: Vars,
    scale_omega0: float,
    min_damping: float | None,
    min_decay_rate: float | None,
    max_natural_frequency_rad_s: float | None,
    margin: Any,
) -> dict[str, Any]:
    """Chilali-Gahinet LMI regions in scaled time (frequencies divided by omega0).

    Returns a dict constraint-name -> cvxpy constraint, so infeasibility can be named.
    """
    M = v.AX()
    L = v.lyap()
    k = v.size
    out: dict[str, Any] = {}
    if min_decay_rate is not None:
        a = min_decay_rate / scale_omega0
        out["min_decay_rate"] = sym(he(M) + 2 * a * L) << -margin * np.eye(k)
    if max_natural_frequency_rad_s is not None:
        r = max_natural_frequency_rad_s / scale_omega0
        out["max_natural_frequency_rad_s"] = sym(cp.bmat([[-r * L, M], [M.T, -r * L]])) << -margin * np.eye(2 * k)
    if min_damping is not None:
        theta = float(np.arccos(min_damping))
        s, c = np.sin(theta), np.cos(theta)
        out["min_damping"] = sym(cp.bmat([[s * he(M), c * (M - M.T)], [c * (M.T - M), s * he(M)]])) << -margin * np.eye(2 * k)
    return out


def gain_bound(v: StateFeedbackVars, kappa: float, Su: FloatArray, T: FloatArray, mu: Any) -> list[Any]:
    """||K||_2 <= kappa for the state gain in original units, K = Su Y X^-1 T^-1.

    [[mu kappa^2 I, Su Y], [Y^T Su, X]] >= 0 and X >= mu (T^T T)^-1 give
    K K^T <= kappa^2 (derivation in docs/synthesis.md).
    """
    nu = v.p.nu
    TtTi = np.linalg.inv(T.T @ T)
    TtTi = (TtTi + TtTi.T) / 2
    return [
        sym(cp.bmat([[mu * kappa**2 * np.eye(nu), Su @ v.Y], [v.Y.T @ Su, v.X]])) >> 0,
        sym(v.X - mu * TtTi) >> 0,
        mu >= 0,
    ]


def solve(prob: cp.Problem, solver: str, what: str, tol: float = 1e-8, loosest: float = 1e-6) -> str:
    """Solve and insist on status "optimal" ("optimal_inaccurate" is not a success).

    Raises
    ------
    InfeasibleError
        Status infeasible (or infeasible_inaccurate).
    NotConvergedError
        Any other non-optimal status, or a solver error.
    """
    name = SOLVERS[solver]
    kwargs: dict[str, Any] = {}
    if name == "CLARABEL":
        kwargs = dict(tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol, max_iter=400)
    elif name == "SCS":
        kwargs = dict(eps_abs=tol, eps_rel=tol, max_iters=100_000)
    try:
        with warnings.catch_warnings():
            # cvxpy warns "Solution may be inaccurate"; the status is checked below instead
            warnings.simplefilter("ignore", UserWarning)
            _solve_loosening(prob, name, kwargs, tol, loosest)
    except cp.error.SolverError as exc:
        raise NotConvergedError(f"{what}: the {solver} solver failed ({exc})", field="solver") from exc
    status = str(prob.status)
    if status in ("infeasible", "infeasible_inaccurate"):
        raise InfeasibleError(f"{what}: the LMIs are infeasible", field="constraints")
    if status != "optimal":
        raise NotConvergedError(f"{what}: solver status {status!r} is not 'optimal'", field="solver")
    return status


def _solve_loosening(prob: cp.Problem, name: str, kwargs: dict[str, Any], tol: float, loosest: float) -> None:
    prob.solve(solver=name, **kwargs)
    t = tol
    while str(prob.status) == "optimal_inaccurate" and name == "CLARABEL" and t * 10 <= loosest * 1.0001:
        # interior-point iterations can stall just short of a tight gap; a looser gap
        # (at most ``loosest``) is still far below the back-off and the verification
        # tolerances, and every design is verified independently of the solver anyway
        t *= 10
        kwargs.update(tol_gap_abs=t, tol_gap_rel=t, tol_feas=min(t, 1e-7))
        prob.solve(solver=name, **kwargs)
