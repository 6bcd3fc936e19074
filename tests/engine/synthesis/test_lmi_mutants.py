"""Mutation-driven tests of app.engine.synthesis.lmi (docs/testing.md).

Each LMI on plants of one or two states, against closed forms: with the gain fixed at
zero (Y = 0) the bounded real lemma's optimum is the H-infinity norm |c b / a| of
c b / (s - a), the H2 LMI's the squared H2 norm (c b)^2 / (2 |a|), the positive-real
LMI's -2 min Re g; the region LMIs are feasible exactly when the poles are in the region;
state and output feedback optima against the Riccati-based syntheses of SLICOT
(python-control's hinfsyn/h2syn) and the reconstructed controller's closed loop.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import control
import cvxpy as cp
import numpy as np
import pytest
import scipy.linalg

from app.engine.core.errors import InfeasibleError, InvalidParameterError, NotConvergedError
from app.engine.synthesis import lmi
from app.engine.synthesis.plant import plant_from_arrays
from tests.engine.synthesis.synthesis_cases import to_control


def _first_order(a: float, b1: float, c1: float, d11: float = 0.0, b2: float = 1.0, d12: float = 0.0) -> Any:
    return plant_from_arrays([[a]], [[b1]], [[b2]], [[c1]], [[1.0]], D11=[[d11]], D12=[[d12]])


def _min(obj: Any, cons: list[Any]) -> float:
    prob = cp.Problem(cp.Minimize(obj), cons)
    assert lmi.solve(prob, "clarabel", "test") == "optimal"
    return float(prob.value)


def test_he_and_sym() -> None:
    M = np.array([[1.0, 2.0], [5.0, 3.0]])
    np.testing.assert_array_equal(lmi.he(M), [[2.0, 7.0], [7.0, 6.0]])
    np.testing.assert_array_equal(lmi.sym(M), [[1.0, 3.5], [3.5, 3.0]])


@pytest.mark.parametrize("a,b,c,d", [(-2.0, 3.0, 1.0, 0.0), (-0.5, 1.0, -2.0, 0.0), (-1.0, 1.0, 1.0, 5.0)])
def test_bounded_real_lemma_gives_the_hinf_norm(a: float, b: float, c: float, d: float) -> None:
    p = _first_order(a, b, c, d)
    v = lmi.StateFeedbackVars(p)
    gamma = cp.Variable()
    g = _min(gamma, [lmi.brl(v, p.main_channel(), gamma, 1e-9), v.Y == 0, v.X >> 1e-9])
    # |c b / (j w - a) + d| is largest at w = 0 (d >= 0, c b / -a of the same sign) or at infinity
    want = max(abs(c * b / -a + d), abs(d))
    np.testing.assert_allclose(g, want, rtol=1e-5)


def test_bounded_real_lemma_with_several_channels() -> None:
    # w in R^2, z in R^3 (non-square: the identity blocks must be nw and nz)
    A = np.array([[-1.0, 4.0], [-4.0, -1.0]])
    B1 = np.array([[1.0, 0.5], [0.0, 1.0]])
    C1 = np.array([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0]])
    D11 = np.array([[0.1, 0.0], [0.0, 0.0], [0.0, 0.2]])
    p = plant_from_arrays(A, B1, [[0.0], [1.0]], C1, np.eye(2), D11=D11)
    v = lmi.StateFeedbackVars(p)
    gamma = cp.Variable()
    g = _min(gamma, [lmi.brl(v, p.main_channel(), gamma, 1e-9), v.Y == 0, v.X >> 1e-9])
    want = control.linfnorm(control.ss(A, B1, C1, D11))[0]
    np.testing.assert_allclose(g, want, rtol=1e-5)


@pytest.mark.parametrize("a,b,c", [(-2.0, 3.0, 1.0), (-0.5, 1.0, -2.0)])
def test_h2_lmi_gives_the_squared_h2_norm(a: float, b: float, c: float) -> None:
    p = _first_order(a, b, c)
    v = lmi.StateFeedbackVars(p)
    Z = cp.Variable((1, 1), symmetric=True)
    val = _min(cp.trace(Z), lmi.h2(v, p.main_channel(), Z, 1e-9) + [v.Y == 0])
    np.testing.assert_allclose(val, (c * b) ** 2 / (2 * abs(a)), rtol=1e-5)


def test_h2_lmi_with_several_channels_against_the_gramian() -> None:
    A = np.array([[-1.0, 4.0], [-4.0, -1.0]])
    B1 = np.array([[1.0, 0.5], [0.0, 1.0]])
    C1 = np.array([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0]])
    p = plant_from_arrays(A, B1, [[0.0], [1.0]], C1, np.eye(2))
    v = lmi.StateFeedbackVars(p)
    Z = cp.Variable((3, 3), symmetric=True)
    val = _min(cp.trace(Z), lmi.h2(v, p.main_channel(), Z, 1e-9) + [v.Y == 0])
    W = scipy.linalg.solve_continuous_lyapunov(A, -B1 @ B1.T)
    np.testing.assert_allclose(val, np.trace(C1 @ W @ C1.T), rtol=1e-5)


def test_h2_refuses_feedthrough() -> None:
    p = _first_order(-1.0, 1.0, 1.0, d11=1e-6)
    v = lmi.StateFeedbackVars(p)
    with pytest.raises(InvalidParameterError) as exc:
        lmi.h2(v, p.main_channel(), cp.Variable((1, 1), symmetric=True), 1e-9)
    assert exc.value.field == "plant.D11" and "zero closed-loop feedthrough" in exc.value.detail
    # a feedthrough of 1e-13 is zero
    lmi.h2(v, _first_order(-1.0, 1.0, 1.0, d11=1e-13).main_channel(), cp.Variable((1, 1), symmetric=True), 1e-9)


def test_h2_state_feedback_optimum_is_the_lq_riccati() -> None:
    # dx = a x + w + u, z = [x; r u]: the optimal H2 state feedback is the LQ gain with Q = 1, R = r^2,
    # ||T||_2^2 = trace(B1^T P B1) = P (Riccati)
    a, r = 1.0, 0.5
    p = plant_from_arrays([[a]], [[1.0]], [[1.0]], [[1.0], [0.0]], [[1.0]], D12=[[0.0], [r]])
    v = lmi.StateFeedbackVars(p)
    Z = cp.Variable((2, 2), symmetric=True)
    val = _min(cp.trace(Z), lmi.h2(v, p.main_channel(), Z, 1e-9))
    P = scipy.linalg.solve_continuous_are([[a]], [[1.0]], [[1.0]], [[r * r]])[0, 0]
    np.testing.assert_allclose(val, P, rtol=1e-4)
    np.testing.assert_allclose(v.gain(), [[-P / (r * r)]], rtol=1e-3)


def test_state_feedback_gain_is_y_x_inverse() -> None:
    p = plant_from_arrays(np.eye(2), np.ones((2, 1)), np.ones((2, 2)), np.ones((1, 2)), np.eye(2))
    v = lmi.StateFeedbackVars(p)
    assert v.size == 2 and v.X.shape == (2, 2) and v.Y.shape == (2, 2)
    v.X.value = np.array([[2.0, 0.5], [0.5, 1.0]])
    v.Y.value = np.array([[1.0, 3.0], [-1.0, 0.0]])
    np.testing.assert_allclose(v.gain(), v.Y.value @ np.linalg.inv(v.X.value), rtol=1e-12)


def test_positive_real_lmi_gives_the_minimum_real_part() -> None:
    # g = c b / (s - a) + d with c b = -1, a = -2: Re g is smallest at w = 0, g(0) = -1/2 + d
    for d in (0.0, 0.2):
        p = plant_from_arrays([[-2.0]], [[1.0]], [[1.0]], [[-1.0]], [[1.0]], D11=[[d]], cutting=(0, 0))
        v = lmi.StateFeedbackVars(p)
        eta = cp.Variable()
        val = _min(eta, [lmi.positive_real(v, p.cutting, eta, 1e-9), v.Y == 0, v.X >> 1e-9])
        np.testing.assert_allclose(val, -2.0 * (-0.5 + d), rtol=1e-5)
    # a lightly damped mode: eta* = -2 min Re g, g = 1 / (s^2 + 2 s + 1e4)
    A = np.array([[0.0, 1.0], [-100.0, -2.0]])
    p = plant_from_arrays(A, [[0.0], [1.0]], [[0.0], [1.0]], [[1.0, 0.0]], np.eye(2), cutting=(0, 0))
    v = lmi.StateFeedbackVars(p)
    eta = cp.Variable()
    val = _min(eta, [lmi.positive_real(v, p.cutting, eta, 1e-9), v.Y == 0, v.X >> 1e-9])
    w = np.linspace(0.0, 30.0, 300001)
    re = (1.0 / (100.0 - w ** 2 + 2j * w)).real
    np.testing.assert_allclose(val, -2.0 * re.min(), rtol=1e-5)


def _region_feasible(A: np.ndarray, omega0: float = 1.0, **kw: Any) -> bool:
    n = A.shape[0]
    p = plant_from_arrays(A, np.ones((n, 1)), np.ones((n, 1)), np.ones((1, n)), np.eye(n))
    v = lmi.StateFeedbackVars(p)
    cons = list(lmi.regions(v, omega0, kw.get("min_damping"), kw.get("min_decay_rate"),
                            kw.get("max_natural_frequency_rad_s"), 1e-7).values())
    prob = cp.Problem(cp.Minimize(0), cons + [v.Y == 0, v.X >> np.eye(n), v.X << 1e6 * np.eye(n)])
    try:
        lmi.solve(prob, "clarabel", "region")
    except InfeasibleError:
        return False
    return True


def test_region_names() -> None:
    p = plant_from_arrays([[-1.0]], [[1.0]], [[1.0]], [[1.0]], [[1.0]])
    v = lmi.StateFeedbackVars(p)
    assert set(lmi.regions(v, 1.0, 0.5, 1.0, 2.0, 1e-9)) == {"min_damping", "min_decay_rate",
                                                               "max_natural_frequency_rad_s"}
    assert lmi.regions(v, 1.0, None, None, None, 1e-9) == {}
    assert set(lmi.regions(v, 1.0, None, 1.0, None, 1e-9)) == {"min_decay_rate"}


def test_decay_rate_region() -> None:
    A = np.array([[-3.0, 5.0], [-5.0, -3.0]])  # poles -3 +- 5j
    assert _region_feasible(A, min_decay_rate=2.5)
    assert not _region_feasible(A, min_decay_rate=3.5)
    # in scaled time: the rate is divided by omega0 (A is then the scaled matrix)
    assert _region_feasible(A, omega0=2.0, min_decay_rate=5.0)
    assert not _region_feasible(A, omega0=2.0, min_decay_rate=7.0)


def test_natural_frequency_region() -> None:
    A = np.array([[-3.0, 4.0], [-4.0, -3.0]])  # |lambda| = 5
    assert _region_feasible(A, max_natural_frequency_rad_s=5.5)
    assert not _region_feasible(A, max_natural_frequency_rad_s=4.5)
    assert _region_feasible(A, omega0=10.0, max_natural_frequency_rad_s=55.0)
    assert not _region_feasible(A, omega0=10.0, max_natural_frequency_rad_s=45.0)


def test_damping_region() -> None:
    A = np.array([[-3.0, 4.0], [-4.0, -3.0]])  # zeta = 3 / 5 = 0.6
    assert _region_feasible(A, min_damping=0.55)
    assert not _region_feasible(A, min_damping=0.65)
    # a real pole has zeta = 1; an undamped-ish pole fails any positive damping
    assert _region_feasible(np.array([[-1.0]]), min_damping=0.99)
    assert not _region_feasible(np.array([[-0.01, 1.0], [-1.0, -0.01]]), min_damping=0.05)
    assert _region_feasible(np.array([[-0.1, 1.0], [-1.0, -0.1]]), min_damping=0.05)


def test_gain_bound_in_original_units() -> None:
    # dx = x + u is stabilised by u = k x only for k < -1: |K| > 1 is needed
    p = plant_from_arrays([[1.0]], [[1.0]], [[1.0]], [[1.0]], [[1.0]])

    def feasible(kappa: float, Su: float, T: float) -> tuple[bool, float]:
        # the plant in the scaled coordinates x = T x_s, u = Su u_s (time unscaled)
        sp = plant_from_arrays([[1.0]], [[1.0 / T]], [[Su / T]], [[T]], [[T]])
        v = lmi.StateFeedbackVars(sp)
        mu = cp.Variable()
        cons = [lmi.sym(v.AX() + v.AX().T) << -1e-6 * np.eye(1)] + lmi.gain_bound(v, kappa, np.array([[Su]]),
                                                                                   np.array([[T]]), mu)
        prob = cp.Problem(cp.Minimize(0), cons)
        try:
            lmi.solve(prob, "clarabel", "gain bound")
        except InfeasibleError:
            return False, math.nan
        K = Su * v.gain()[0, 0] / T  # original units: K = Su Ks T^-1
        return True, K

    del p
    for Su, T in ((1.0, 1.0), (0.5, 3.0), (4.0, 0.2)):
        ok, K = feasible(1.3, Su, T)
        assert ok and abs(K) <= 1.3 * (1 + 1e-6) and K < -1.0
        assert not feasible(0.8, Su, T)[0]


def test_gain_bound_with_two_controls() -> None:
    # two inputs, nu = 2: the bound is on ||K||_2 with the nu x nu identity
    A = np.array([[1.0, 0.0], [0.0, 1.0]])
    p = plant_from_arrays(A, np.eye(2), np.eye(2), np.eye(2), np.eye(2))
    v = lmi.StateFeedbackVars(p)
    mu = cp.Variable()
    cons = [lmi.sym(v.AX() + v.AX().T) << -1e-6 * np.eye(2)] + lmi.gain_bound(v, 1.5, np.eye(2), np.eye(2), mu)
    lmi.solve(cp.Problem(cp.Minimize(0), cons), "clarabel", "gain bound")
    K = v.gain()
    assert np.linalg.norm(K, 2) <= 1.5 * (1 + 1e-6)
    assert np.max(np.linalg.eigvals(A + K).real) < 0


def test_h2_feedthrough() -> None:
    p = plant_from_arrays([[-1.0]], [[1.0, 0.0]], [[1.0]], [[1.0], [0.0]], [[1.0], [2.0]],
                          D11=[[0.0, 0.0], [0.0, 0.0]], D12=[[0.0], [1.0]], D21=[[1.0, 0.0], [0.0, 1.0]])
    np.testing.assert_array_equal(lmi.h2_feedthrough(p), np.zeros((1, 2)))
    # D11 = D12 [0.5] D21 solvable: Dhat = -0.5 [[1, 0]] ...
    q = plant_from_arrays([[-1.0]], [[1.0, 0.0]], [[1.0]], [[1.0], [0.0]], [[1.0], [2.0]],
                          D11=[[0.0, 0.0], [3.0, -1.5]], D12=[[0.0], [1.0]], D21=[[2.0, -1.0], [0.0, 0.0]])
    Dh = lmi.h2_feedthrough(q)
    np.testing.assert_allclose(q.D11 + q.D12 @ Dh @ q.D21, 0.0, atol=1e-12)
    np.testing.assert_allclose(Dh, [[-1.5, 0.0]], atol=1e-12)
    r = plant_from_arrays([[-1.0]], [[1.0]], [[1.0]], [[1.0], [0.0]], [[1.0]], D11=[[1.0], [0.0]],
                          D12=[[0.0], [1.0]], D21=[[1.0]])
    with pytest.raises(InvalidParameterError) as exc:
        lmi.h2_feedthrough(r)
    assert exc.value.field == "plant.D11" and "H2 is infinite for every controller" in exc.value.detail
    # a residual relative to |D11| above 1: a large D11 solvable to rounding passes
    s = plant_from_arrays([[-1.0]], [[1.0]], [[1.0]], [[1.0], [0.0]], [[1.0]], D11=[[0.0], [3e8]],
                          D12=[[0.0], [7.0]], D21=[[3.0]])
    np.testing.assert_allclose(lmi.h2_feedthrough(s), [[-3e8 / 21.0]], rtol=1e-12)


def _of_problem(p: Any, method: str, backoff: float = 0.05) -> tuple[float, lmi.OutputFeedbackVars]:
    """The LMI optimum, and the variables of a second solve at (1 + backoff) times it (an
    interior point, from which the controller is reconstructed as the design does)."""
    fixed = lmi.h2_feedthrough(p) if method == "h2" else None
    v = lmi.OutputFeedbackVars(p, fixed_D=fixed)
    if method == "hinf":
        gamma = cp.Variable()
        # the bounded real lemma with a positive definite closed-loop Lyapunov matrix
        val = _min(gamma, [lmi.brl(v, p.main_channel(), gamma, 1e-9), lmi.sym(v.lyap()) >> 1e-9 * np.eye(v.size)])
    else:
        Z = cp.Variable((p.nz, p.nz), symmetric=True)
        val = _min(cp.trace(Z), lmi.h2(v, p.main_channel(), Z, 1e-9))
    v2 = lmi.OutputFeedbackVars(p, fixed_D=fixed)
    t = cp.Variable()
    n = p.n
    box = [v2.X << 1e4 * np.eye(n), v2.Y << 1e4 * np.eye(n), t <= 1.0]
    if method == "hinf":
        cons = [lmi.brl(v2, p.main_channel(), val * (1 + backoff), t), lmi.sym(v2.lyap()) >> t * np.eye(v2.size)]
    else:
        Z2 = cp.Variable((p.nz, p.nz), symmetric=True)
        cons = lmi.h2(v2, p.main_channel(), Z2, t) + [cp.trace(Z2) <= val * (1 + backoff)]
    prob = cp.Problem(cp.Maximize(t), cons + box)
    lmi.solve(prob, "clarabel", "back-off")
    assert t.value > 0
    return val, v2


def _closed_loop(p: Any, Ak: np.ndarray, Bk: np.ndarray, Ck: np.ndarray, Dk: np.ndarray) -> control.StateSpace:
    A = np.block([[p.A + p.B2 @ Dk @ p.C2, p.B2 @ Ck], [Bk @ p.C2, Ak]])
    B = np.vstack([p.B1 + p.B2 @ Dk @ p.D21, Bk @ p.D21])
    C = np.hstack([p.C1 + p.D12 @ Dk @ p.C2, p.D12 @ Ck])
    D = p.D11 + p.D12 @ Dk @ p.D21
    return control.ss(A, B, C, D)


def _of_plant() -> Any:
    # unstable first-order plant, a noisy measurement, a weighted control
    return plant_from_arrays([[1.0]], [[1.0, 0.0]], [[1.0]], [[1.0], [0.0]], [[1.0]],
                             D12=[[0.0], [1.0]], D21=[[0.0, 1.0]])


def test_output_feedback_hinf_optimum_and_controller() -> None:
    p = _of_plant()
    g, v = _of_problem(p, "hinf")
    assert v.size == 2
    # the optimum is the infimum over stabilising controllers: the Riccati (SLICOT) controller
    # cannot do better, and the controller reconstructed at 1.05 times it achieves that level
    K, _, _, _ = control.hinfsyn(to_control(p), 1, 1)
    ref = _closed_loop(p, K.A, K.B, K.C, K.D)
    assert np.max(np.linalg.eigvals(ref.A).real) < 0
    assert control.linfnorm(ref)[0] >= g * (1 - 1e-5)
    Ak, Bk, Ck, Dk = v.controller()
    cl = _closed_loop(p, Ak, Bk, Ck, Dk)
    assert np.max(np.linalg.eigvals(cl.A).real) < 0
    assert g * (1 - 1e-6) <= control.linfnorm(cl)[0] <= 1.05 * g * (1 + 1e-6)


def test_output_feedback_h2_optimum_is_the_riccati_h2syn() -> None:
    p = _of_plant()
    val, v = _of_problem(p, "h2")
    K = control.h2syn(to_control(p), 1, 1)
    cl_ref = _closed_loop(p, K.A, K.B, K.C, K.D)
    h2_ref = float(np.sqrt(np.trace(cl_ref.C @ scipy.linalg.solve_continuous_lyapunov(cl_ref.A, -cl_ref.B @ cl_ref.B.T)
                                    @ cl_ref.C.T)))
    np.testing.assert_allclose(math.sqrt(val), h2_ref, rtol=1e-4)
    Ak, Bk, Ck, Dk = v.controller()
    np.testing.assert_array_equal(Dk, np.zeros((1, 1)))   # the fixed Dhat
    cl = _closed_loop(p, Ak, Bk, Ck, Dk)
    assert np.max(np.linalg.eigvals(cl.A).real) < 0
    W = scipy.linalg.solve_continuous_lyapunov(cl.A, -cl.B @ cl.B.T)
    assert h2_ref ** 2 * (1 - 1e-4) <= np.trace(cl.C @ W @ cl.C.T) <= 1.05 * val * (1 + 1e-6)


def test_output_feedback_with_two_states_and_feedthrough() -> None:
    # D21 and D11 non-zero exercise the channel's D21 terms; a 2-state plant with two measurements
    A = np.array([[0.0, 1.0], [2.0, -1.0]])
    p = plant_from_arrays(A, [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0], [0.0, 0.0]],
                          [[1.0, 0.0], [0.0, 1.0]], D11=[[0.1, 0.0, 0.0], [0.0, 0.0, 0.0]], D12=[[0.0], [1.0]],
                          D21=[[0.0, 1.0, 0.0], [0.5, 0.0, 1.0]])
    g, v = _of_problem(p, "hinf")
    cl = _closed_loop(p, *v.controller())
    assert np.max(np.linalg.eigvals(cl.A).real) < 0
    assert g * (1 - 1e-6) <= control.linfnorm(cl)[0] <= 1.05 * g * (1 + 1e-6)
    K, _, _, _ = control.hinfsyn(to_control(p), 2, 1)
    assert control.linfnorm(_closed_loop(p, K.A, K.B, K.C, K.D))[0] >= g * (1 - 1e-5)


def test_controller_reconstruction_refuses_singular_i_minus_xy() -> None:
    p = _of_plant()
    v = lmi.OutputFeedbackVars(p)
    for var, val in ((v.X, [[2.0]]), (v.Y, [[0.5]]), (v.Ah, [[0.0]]), (v.Bh, [[0.0]]), (v.Ch, [[0.0]]),
                     (v.Dh, [[0.0]])):
        var.value = np.array(val)
    with pytest.raises(NotConvergedError) as exc:
        v.controller()
    assert exc.value.field == "controller" and "I - X Y is singular" in exc.value.detail


def test_lyapunov_block_of_output_feedback() -> None:
    p = plant_from_arrays(-np.eye(2), np.ones((2, 1)), np.ones((2, 1)), np.ones((1, 2)), np.ones((1, 2)))
    v = lmi.OutputFeedbackVars(p)
    v.X.value = np.array([[2.0, 0.1], [0.1, 3.0]])
    v.Y.value = np.array([[5.0, 0.0], [0.0, 7.0]])
    np.testing.assert_allclose(v.lyap().value, np.block([[v.X.value, np.eye(2)], [np.eye(2), v.Y.value]]))
    assert v.size == 4 and v.Bh.shape == (2, 1) and v.Ch.shape == (1, 2) and v.Dh.shape == (1, 1)


def test_solve_statuses() -> None:
    x = cp.Variable()
    with pytest.raises(InfeasibleError) as exc:
        lmi.solve(cp.Problem(cp.Minimize(x), [x >= 1, x <= 0]), "clarabel", "what")
    assert exc.value.field == "constraints" and exc.value.detail == "what: the LMIs are infeasible"
    with pytest.raises(NotConvergedError) as exc2:
        lmi.solve(cp.Problem(cp.Minimize(x), [x <= 0]), "clarabel", "what")
    assert exc2.value.field == "solver" and "is not 'optimal'" in exc2.value.detail and "what:" in exc2.value.detail
    prob = cp.Problem(cp.Minimize(x), [x >= 1.5])
    assert lmi.solve(prob, "clarabel", "what") == "optimal"
    np.testing.assert_allclose(x.value, 1.5, rtol=1e-7)
    prob = cp.Problem(cp.Minimize(x), [x >= 1.5])
    assert lmi.solve(prob, "scs", "what") == "optimal"
    np.testing.assert_allclose(x.value, 1.5, rtol=1e-5)
    with pytest.raises(KeyError):
        lmi.solve(prob, "mosek", "what")


def test_solve_tolerance_reaches_the_solver() -> None:
    # a tight tolerance gives the optimum of an SDP to about that tolerance
    X = cp.Variable((2, 2), symmetric=True)
    C = np.array([[2.0, 1.0], [1.0, 3.0]])
    prob = cp.Problem(cp.Minimize(cp.trace(C @ X)), [X >> np.eye(2)])
    lmi.solve(prob, "clarabel", "sdp", tol=1e-10)
    np.testing.assert_allclose(prob.value, 5.0, rtol=1e-9)
    prob2 = cp.Problem(cp.Minimize(cp.trace(C @ X)), [X >> np.eye(2)])
    lmi.solve(prob2, "scs", "sdp", tol=1e-9)
    np.testing.assert_allclose(prob2.value, 5.0, rtol=1e-7)


# --- the documented variables, the change of variables with feedthrough, the strictness margins,
# the gain bound at its boundary, the H2 feedthrough's refusal threshold ---


def test_variables_carry_the_documented_names_and_x_y_are_symmetric_by_construction() -> None:
    # the module docstring names the decision variables; cvxpy prints them by these names
    # (str(problem) when a failed design is debugged), and X, Y are declared symmetric: the
    # Lyapunov matrix is symmetric by construction, not by the solver's choice
    p = plant_from_arrays(-np.eye(2), np.ones((2, 1)), np.ones((2, 2)), np.ones((1, 2)), np.ones((3, 2)))
    s = lmi.StateFeedbackVars(p)
    assert (s.X.name(), s.Y.name()) == ("X", "Y")
    assert s.X.shape == (2, 2) and s.Y.shape == (2, 2)
    assert s.X.attributes["symmetric"] and not s.Y.attributes["symmetric"]
    assert s.X.is_symmetric() and not s.Y.is_symmetric()
    o = lmi.OutputFeedbackVars(p)
    names = [v.name() for v in (o.X, o.Y, o.Ah, o.Bh, o.Ch, o.Dh)]
    assert names == ["X", "Y", "Ahat", "Bhat", "Chat", "Dhat"]
    assert [v.shape for v in (o.X, o.Y, o.Ah, o.Bh, o.Ch, o.Dh)] == [(2, 2), (2, 2), (2, 2), (2, 3), (2, 2), (2, 3)]
    assert o.X.is_symmetric() and o.Y.is_symmetric()
    assert o.X.attributes["symmetric"] and o.Y.attributes["symmetric"]
    assert not any(v.is_symmetric() for v in (o.Ah, o.Bh, o.Ch, o.Dh))
    assert "X" in str(cp.Problem(cp.Minimize(cp.trace(o.X) + cp.sum(o.Ah)))) and "Ahat" in str(
        cp.Problem(cp.Minimize(cp.sum(o.Ah))))
    # with a fixed feedthrough Dhat is that constant, not a variable
    F = np.array([[0.5, -1.0, 2.0], [0.0, 3.0, 1.0]])
    f = lmi.OutputFeedbackVars(p, fixed_D=F)
    assert isinstance(f.Dh, cp.Constant) and not f.Dh.variables()
    np.testing.assert_array_equal(f.Dh.value, F)
    assert [v.name() for v in (f.X, f.Y, f.Ah, f.Bh, f.Ch)] == ["X", "Y", "Ahat", "Bhat", "Chat"]


def _feedthrough_plant(rng: np.random.Generator, n: int = 2, nw: int = 2, nu: int = 2, nz: int = 3, ny: int = 2) -> Any:
    """A plant with every feedthrough D11, D12, D21 non-zero (D22 = 0)."""
    def r(*shape: int) -> np.ndarray:
        return rng.normal(size=shape)
    return plant_from_arrays(r(n, n), r(n, nw), r(n, nu), r(nz, n), r(ny, n), D11=r(nz, nw), D12=r(nz, nu),
                             D21=r(ny, nw))


def _freq(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, s: complex) -> np.ndarray:
    return C @ np.linalg.solve(s * np.eye(A.shape[0]) - A, B) + D


def test_state_feedback_channel_with_dzu_is_the_closed_loop_times_x() -> None:
    # u = K x, K = Y X^-1: the closed loop (A + B2 K, B1, C1 + D12 K, D11) in the variables
    # AX = (A + B2 K) X, CX = (C1 + D12 K) X
    rng = np.random.default_rng(3)
    p = _feedthrough_plant(rng)
    v = lmi.StateFeedbackVars(p)
    X = np.array([[2.0, 0.3], [0.3, 1.5]])
    Y = rng.normal(size=(2, 2))
    v.X.value, v.Y.value = X, Y
    K = Y @ np.linalg.inv(X)
    a = v.channel(p.main_channel())
    np.testing.assert_allclose(v.AX().value, (p.A + p.B2 @ K) @ X, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.CX.value, (p.C1 + p.D12 @ K) @ X, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(a.B, p.B1)
    np.testing.assert_array_equal(a.D, p.D11)


def _set_of_values(v: lmi.OutputFeedbackVars, rng: np.random.Generator, with_dh: bool = True) -> None:
    n = v.p.n
    Q = rng.normal(size=(n, n))
    v.X.value = Q @ Q.T + n * np.eye(n)
    R = rng.normal(size=(n, n))
    v.Y.value = R @ R.T + 0.5 * np.eye(n)
    v.Ah.value = rng.normal(size=v.Ah.shape)
    v.Bh.value = rng.normal(size=v.Bh.shape)
    v.Ch.value = rng.normal(size=v.Ch.shape)
    if with_dh:
        v.Dh.value = rng.normal(size=v.Dh.shape)


def _of_check(p: Any, v: lmi.OutputFeedbackVars) -> None:
    """The closed loop of the reconstructed controller, formed by the LFT formulas, against the
    change of variables: with P the closed-loop Lyapunov matrix and Pi1 = [[X, I], [M^T, 0]],
    Pi1^T P Pi1 = Lyap, Pi1^T P A_cl Pi1 = AX, Pi1^T P B_cl = B, C_cl Pi1 = CX (SGC97 eqs. (29)-(31));
    so A_cl = Pi1 (Lyap^-1 AX) Pi1^-1, and the transfer function is that of
    (Lyap^-1 AX, Lyap^-1 B, CX, D), whatever the factorisation M N^T = I - X Y."""
    Ak, Bk, Ck, Dk = v.controller()
    np.testing.assert_array_equal(Dk, v.Dh.value)
    cl = _closed_loop(p, Ak, Bk, Ck, Dk)
    L = v.lyap().value
    AX = v.AX().value
    a = v.channel(p.main_channel())
    Bv, CXv = a.B.value, a.CX.value
    Dv = a.D.value if isinstance(a.D, cp.Expression) else a.D
    LA, LB = np.linalg.solve(L, AX), np.linalg.solve(L, Bv)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(cl.A)), np.sort_complex(np.linalg.eigvals(LA)),
                               rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(cl.D, Dv, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(Dv, p.D11 + p.D12 @ v.Dh.value @ p.D21, rtol=1e-12, atol=1e-12)
    for s in (0.3j, 1.0 + 2.0j, -0.7 + 0.1j, 5.0j):
        np.testing.assert_allclose(_freq(cl.A, cl.B, cl.C, cl.D, s), _freq(LA, LB, CXv, Dv, s),
                                   rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize("seed", [0, 1])
def test_output_feedback_change_of_variables_with_free_dk_is_the_reconstructed_closed_loop(seed: int) -> None:
    rng = np.random.default_rng(seed)
    p = _feedthrough_plant(rng)
    v = lmi.OutputFeedbackVars(p)
    _set_of_values(v, rng)
    _of_check(p, v)


def test_output_feedback_change_of_variables_with_fixed_dk() -> None:
    rng = np.random.default_rng(7)
    p = _feedthrough_plant(rng, n=3, nw=2, nu=1, nz=2, ny=2)
    v = lmi.OutputFeedbackVars(p, fixed_D=np.array([[0.7, -1.2]]))
    _set_of_values(v, rng, with_dh=False)
    _of_check(p, v)


def _viol(con: Any) -> float:
    return float(con.violation())


def test_positive_real_margin_is_subtracted() -> None:
    # sym(M) << -margin I: the violation is lambda_max(sym M) + margin, M built by hand
    p = plant_from_arrays([[-2.0]], [[1.0]], [[0.5]], [[-1.0]], [[1.0]], D11=[[0.3]], D12=[[0.4]], cutting=(0, 0))
    v = lmi.StateFeedbackVars(p)
    v.X.value, v.Y.value = np.array([[0.25]]), np.array([[0.1]])
    x, y, eta = 0.25, 0.1, 0.2
    ax = -2.0 * x + 0.5 * y
    cx = -1.0 * x + 0.4 * y
    M = np.array([[2 * ax, 1.0 - cx], [1.0 - cx, -(2 * 0.3 + eta)]])
    lam = np.linalg.eigvalsh(M).max()
    for margin in (1.0, 2.5):
        assert lam + margin > 0.1
        np.testing.assert_allclose(_viol(lmi.positive_real(v, p.cutting, eta, margin)), lam + margin, rtol=1e-9)


def test_region_margins_are_subtracted() -> None:
    A = np.array([[-1.0, 3.0], [-0.5, -2.0]])
    B2 = np.array([[1.0], [0.5]])
    p = plant_from_arrays(A, np.ones((2, 1)), B2, np.ones((1, 2)), np.eye(2))
    v = lmi.StateFeedbackVars(p)
    X = np.array([[1.0, 0.2], [0.2, 0.5]])
    Y = np.array([[0.3, -0.4]])
    v.X.value, v.Y.value = X, Y
    M = A @ X + B2 @ Y
    w0, zeta, rate, wn = 2.0, 0.4, 0.6, 3.0
    a, r = rate / w0, wn / w0
    th = math.acos(zeta)
    want = {
        "min_decay_rate": M + M.T + 2 * a * X,
        "max_natural_frequency_rad_s": np.block([[-r * X, M], [M.T, -r * X]]),
        "min_damping": np.block([[math.sin(th) * (M + M.T), math.cos(th) * (M - M.T)],
                                 [math.cos(th) * (M.T - M), math.sin(th) * (M + M.T)]]),
    }
    margin = 3.0
    cons = lmi.regions(v, w0, zeta, rate, wn, margin)
    assert set(cons) == set(want)
    for name, W in want.items():
        lam = np.linalg.eigvalsh((W + W.T) / 2).max()
        assert lam + margin > 0.1
        np.testing.assert_allclose(_viol(cons[name]), lam + margin, rtol=1e-9, err_msg=name)


@pytest.mark.parametrize("nu", [1, 2])
def test_gain_bound_is_the_norm_of_k_at_its_boundary(nu: int) -> None:
    # with X = mu (T^T T)^-1 (the second LMI active) the first LMI's Schur complement is
    # mu (kappa^2 I - K K^T), K = Su Y X^-1 T^-1: it holds exactly when ||K||_2 <= kappa
    rng = np.random.default_rng(11 + nu)
    n = 2
    p = plant_from_arrays(np.eye(n), np.ones((n, 1)), np.ones((n, nu)), np.ones((1, n)), np.eye(n))
    T = np.array([[2.0, 0.5], [0.0, 0.8]])
    Su = np.diag([1.5, 0.7][:nu])
    kappa, mu_val = 1.7, 0.6
    X = mu_val * np.linalg.inv(T.T @ T)
    K0 = rng.normal(size=(nu, n))
    K0 /= np.linalg.norm(K0, 2)
    for factor, inside in ((0.99, True), (1.01, False)):
        K = factor * kappa * K0
        Y = np.linalg.solve(Su, K @ T @ X)
        v = lmi.StateFeedbackVars(p)
        v.X.value, v.Y.value = X, Y
        mu = cp.Variable(name="mu")
        mu.value = mu_val
        c1, c2, c3 = lmi.gain_bound(v, kappa, Su, T, mu)
        np.testing.assert_allclose(Su @ v.gain() @ np.linalg.inv(T), K, rtol=1e-9, atol=1e-12)
        assert c2.violation() < 1e-12 and c3.violation() == 0.0
        assert (c1.violation() < 1e-12) == inside
        if not inside:
            # the block's smallest eigenvalue, by hand
            W = np.block([[mu_val * kappa**2 * np.eye(nu), Su @ Y], [Y.T @ Su, X]])
            np.testing.assert_allclose(c1.violation(), -np.linalg.eigvalsh((W + W.T) / 2).min(), rtol=1e-9)
    # the second LMI: X below mu (T^T T)^-1 is refused by exactly the eigenvalue of the difference
    v = lmi.StateFeedbackVars(p)
    v.X.value, v.Y.value = 0.9 * X, np.zeros((nu, n))
    mu = cp.Variable(name="mu")
    mu.value = mu_val
    c1, c2, c3 = lmi.gain_bound(v, kappa, Su, T, mu)
    np.testing.assert_allclose(c2.violation(), 0.1 * np.linalg.eigvalsh(X).max(), rtol=1e-9)
    # mu >= 0: a negative mu is refused by its size, a positive one is not
    mu.value = -0.25
    assert c3.violation() == pytest.approx(0.25)
    mu.value = 0.5
    assert c3.violation() == 0.0


def test_h2_feedthrough_without_zero_entries_and_the_refusal_threshold() -> None:
    # every entry non-zero (and all ones): D11 + D12 Dh D21 = 0 with Dh = -D12^+ D11 D21^+
    for d11, d12, d21 in (([[3.0]], [[1.0]], [[2.0]]), ([[1.0]], [[2.0]], [[1.0]]),
                          ([[1.0, 1.0], [1.0, 1.0]], [[2.0], [2.0]], [[1.0, 1.0]])):
        nz, nw = np.shape(d11)
        p = plant_from_arrays([[-1.0]], np.ones((1, nw)), [[1.0]], np.ones((nz, 1)), [[1.0]], D11=d11, D12=d12,
                              D21=d21)
        Dh = lmi.h2_feedthrough(p)
        want = -np.linalg.lstsq(np.asarray(d12), np.asarray(d11), rcond=None)[0]
        want = np.linalg.lstsq(np.asarray(d21).T, want.T, rcond=None)[0].T
        np.testing.assert_allclose(Dh, want, rtol=1e-12)
        assert np.any(Dh != 0)
        np.testing.assert_allclose(p.D11 + p.D12 @ Dh @ p.D21, 0.0, atol=1e-12)

    # D11 = [[e], [big]], D12 = [[0], [1]], D21 = [[1]]: the best Dh leaves the residual e exactly;
    # the refusal threshold is 1e-9 max(1, ||D11||)
    def refused(e: float, big: float) -> bool:
        p = plant_from_arrays([[-1.0]], [[1.0]], [[1.0]], [[1.0], [0.0]], [[1.0]], D11=[[e], [big]],
                              D12=[[0.0], [1.0]], D21=[[1.0]])
        try:
            Dh = lmi.h2_feedthrough(p)
        except InvalidParameterError:
            return True
        np.testing.assert_allclose(Dh, [[-big]], rtol=1e-12)
        return False

    assert not refused(0.9e-9, 1.0) and refused(1.2e-9, 1.0)     # ||D11|| ~ 1: 1e-9
    assert not refused(0.9e-9, 0.5) and refused(1.2e-9, 0.5)     # ||D11|| < 1: still 1e-9
    assert not refused(0.9e-5, 1e4) and refused(1.2e-5, 1e4)     # ||D11|| = 1e4: 1e-5


def _diag_of_vars(x: list[float], y: list[float]) -> lmi.OutputFeedbackVars:
    n = len(x)
    p = plant_from_arrays(-np.eye(n), np.ones((n, 1)), np.ones((n, 1)), np.ones((1, n)), np.ones((1, n)))
    v = lmi.OutputFeedbackVars(p)
    v.X.value, v.Y.value = np.diag(x), np.diag(y)
    v.Ah.value, v.Bh.value, v.Ch.value, v.Dh.value = -np.eye(n), np.ones((n, 1)), np.ones((1, n)), np.zeros((1, 1))
    return v


def test_controller_refusal_is_relative_to_the_largest_singular_value_of_i_minus_xy() -> None:
    # I - X Y = diag(1 - x_i y_i): singular values chosen exactly; refused when
    # s_min <= 1e-12 max(1, s_max)
    msg = ("controller reconstruction failed: I - X Y is singular (the certificate is at the boundary of "
           "feasibility)")
    # s = (1e4, 1e-9): 1e-9 <= 1e-8 is refused
    v = _diag_of_vars([2.0, 101.0], [(1.0 - 1e-9) / 2.0, 10001.0 / 101.0])
    s = np.linalg.svd(np.eye(2) - v.X.value @ v.Y.value, compute_uv=False)
    assert s.max() == pytest.approx(1e4, rel=1e-12) and s.min() == pytest.approx(1e-9, rel=1e-6)
    with pytest.raises(NotConvergedError) as exc:
        v.controller()
    assert exc.value.field == "controller" and exc.value.detail == msg
    # s = (1e4, 2e-8): not refused, the controller is finite
    v = _diag_of_vars([2.0, 101.0], [(1.0 - 2e-8) / 2.0, 10001.0 / 101.0])
    assert all(np.all(np.isfinite(m)) for m in v.controller())
    # s = (0.5, 1.5e-12): the scale is 1 (not s_max), 1.5e-12 > 1e-12 is not refused ...
    v = _diag_of_vars([2.0, 1.0], [(1.0 - 1.5e-12) / 2.0, 0.5])
    s = np.linalg.svd(np.eye(2) - v.X.value @ v.Y.value, compute_uv=False)
    assert s.max() == pytest.approx(0.5) and 1.2e-12 < s.min() < 1.8e-12
    assert all(np.all(np.isfinite(m)) for m in v.controller())
    # ... and 0.8e-12 is
    v = _diag_of_vars([2.0, 1.0], [(1.0 - 0.8e-12) / 2.0, 0.5])
    with pytest.raises(NotConvergedError):
        v.controller()


def test_refusal_messages_in_full() -> None:
    # the texts the service returns to the user
    p = _first_order(-1.0, 1.0, 1.0, d11=0.5)
    with pytest.raises(InvalidParameterError) as exc:
        lmi.h2(lmi.StateFeedbackVars(p), p.main_channel(), cp.Variable((1, 1), symmetric=True), 1e-9)
    assert exc.value.detail == ("H2 needs zero closed-loop feedthrough from w to z (D11 = 0 under state feedback, "
                                "D11 + D12 Dk D21 = 0 solvable under output feedback)")
    r = plant_from_arrays([[-1.0]], [[1.0]], [[1.0]], [[1.0], [0.0]], [[1.0]], D11=[[1.0], [0.0]],
                          D12=[[0.0], [1.0]], D21=[[1.0]])
    with pytest.raises(InvalidParameterError) as exc:
        lmi.h2_feedthrough(r)
    assert exc.value.detail == "H2 is infinite for every controller: D11 + D12 Dk D21 = 0 has no solution"


def test_positive_real_lmi_is_built_without_warnings() -> None:
    # the 1 x 1 corner is reshaped with an explicit order: cvxpy warns (FutureWarning) when the
    # order is left to its default, whose value is announced to change
    p = plant_from_arrays([[-2.0]], [[1.0]], [[1.0]], [[-1.0]], [[1.0]], cutting=(0, 0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for v in (lmi.StateFeedbackVars(p), lmi.OutputFeedbackVars(p)):
            con = lmi.positive_real(v, p.cutting, cp.Variable(), 1e-9)
            assert con.shape == (v.size + 1, v.size + 1)
