"""Verification behaviours found unpinned by mutation testing (issue 18, docs/testing.md).

References are closed forms: the resonance peak 1 / (2 zeta sqrt(1 - zeta^2)) of a second-order
lag and its frequency wn sqrt(1 - 2 zeta^2), the level-set crossings of 1 / (s + a), H2 norms
c^2 / (2a) and wn / (4 zeta), the lower LFT of a static gain on a first-order plant written by
hand, and the pole-region definitions. Small systems only: fast.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import app.engine.synthesis.verify as vm
from app.engine.core.errors import NotConvergedError
from app.engine.synthesis.plant import plant_from_arrays
from app.engine.synthesis.verify import (
    Controller,
    LoopChannel,
    closed_loop,
    eigvals,
    h2_norm,
    hinf_norm,
    is_stable,
    pole_regions_hold,
    sigma_max,
)


def lag2(wn: float, zeta: float, gain: float = 1.0) -> LoopChannel:
    A = np.array([[0.0, 1.0], [-wn**2, -2 * zeta * wn]])
    return LoopChannel(A, np.array([[0.0], [gain * wn**2]]), np.array([[1.0, 0.0]]), np.zeros((1, 1)))


def lag1(a: float, c: float = 1.0, d: float = 0.0) -> LoopChannel:
    return LoopChannel(np.array([[-a]]), np.array([[1.0]]), np.array([[c]]), np.array([[d]]))


@pytest.mark.parametrize("wn, zeta", [(3.0, 0.05), (250.0, 0.3), (1e4, 0.01)])
@pytest.mark.parametrize("confirm", [True, False])
def test_resonance_peak_in_closed_form(wn: float, zeta: float, confirm: bool) -> None:
    g, w = hinf_norm(lag2(wn, zeta), confirm=confirm)
    np.testing.assert_allclose(g, 1 / (2 * zeta * np.sqrt(1 - zeta**2)), rtol=2e-8)
    np.testing.assert_allclose(w, wn * np.sqrt(1 - 2 * zeta**2), rtol=1e-3)


def test_scaling_of_b_and_c_is_undone() -> None:
    # the same lag with B x 1e-150 and C x 1e160: the norm scales by 1e10 exactly
    L = lag2(40.0, 0.02)
    big = LoopChannel(L.A, L.B * 1e-150, L.C * 1e160, L.D)
    g, w = hinf_norm(big)
    np.testing.assert_allclose(g, 1e10 / (2 * 0.02 * np.sqrt(1 - 0.02**2)), rtol=2e-8)
    np.testing.assert_allclose(w, 40.0 * np.sqrt(1 - 2 * 0.02**2), rtol=1e-3)
    with pytest.raises(NotConvergedError) as err:
        hinf_norm(LoopChannel(L.A, L.B * 1e200, L.C * 1e200, L.D))
    assert err.value.field == "controller"


def test_zero_channels_and_static_loops() -> None:
    L = lag2(5.0, 0.1)
    assert hinf_norm(LoopChannel(L.A, 0 * L.B, L.C, L.D)) == (0.0, 0.0)
    assert hinf_norm(LoopChannel(L.A, L.B, 0 * L.C, L.D)) == (0.0, 0.0)
    assert hinf_norm(LoopChannel(L.A, np.zeros((2, 0)), np.zeros((0, 2)), np.zeros((0, 0)))) == (0.0, 0.0)
    # no states: the norm of D (B and C empty are scaled as 1)
    D = np.diag([3.0, 4.0])  # 2-norm 4 (Frobenius 5)
    static = LoopChannel(np.zeros((0, 0)), np.ones((0, 2)), np.ones((2, 0)), D)
    assert hinf_norm(static) == (0.0, 0.0)  # an empty B has no largest entry: zero gain from the states
    np.testing.assert_allclose(sigma_max(static, [0.0, 1.0, 1e9]), [4.0, 4.0, 4.0], rtol=1e-15)
    # an empty B or C on a model with states: zero H2 norm
    assert h2_norm(LoopChannel(L.A, np.zeros((2, 0)), L.C, np.zeros((1, 0)))) == 0.0
    assert h2_norm(LoopChannel(L.A, L.B, np.zeros((0, 2)), np.zeros((0, 1)))) == 0.0
    assert h2_norm(LoopChannel(np.zeros((0, 0)), np.ones((0, 1)), np.ones((1, 0)), np.zeros((1, 1)))) == 0.0


def test_a_norm_attained_at_infinity() -> None:
    # G = s / (s + 1) = 1 - 1 / (s + 1): |G| rises to 1 as omega -> infinity
    g, w = hinf_norm(lag1(1.0, c=-1.0, d=1.0))
    assert g == pytest.approx(1.0, rel=1e-12) and w == np.inf
    # and one attained at omega = 0: 2 / (s + 1)
    g, w = hinf_norm(lag1(1.0, c=2.0))
    assert g == pytest.approx(2.0, rel=1e-12) and w == 0.0


def test_level_set_crossings_of_a_first_order_lag() -> None:
    # |1 / (j w + a)| = gamma at w = sqrt(1 / gamma^2 - a^2)
    for a, gamma in ((2.0, 0.3), (0.5, 1.5), (10.0, 0.0999)):
        ws = vm._hamiltonian_imag_freqs(lag1(a), gamma)
        np.testing.assert_allclose(ws, [np.sqrt(1 / gamma**2 - a**2)], rtol=1e-9)
    assert vm._hamiltonian_imag_freqs(lag1(2.0), 0.6).size == 0  # above the peak 1/2
    # two crossings of the resonance, symmetric about it for light damping
    L = lag2(100.0, 0.01)
    ws = vm._hamiltonian_imag_freqs(L, 30.0)
    assert ws.size == 2
    np.testing.assert_allclose(vm._sigma_direct(L, ws), [30.0, 30.0], rtol=1e-8)


def test_sigma_max_of_a_mimo_channel_against_the_svd() -> None:
    rng = np.random.default_rng(7)
    A = np.diag([-1.0, -20.0, -300.0])
    B, C, D = rng.standard_normal((3, 2)), rng.standard_normal((3, 3)), rng.standard_normal((3, 2))
    L = LoopChannel(A, B, C, D)
    w = np.array([0.0, 0.7, 15.0, 400.0, 1e5])
    ref = [np.linalg.svd(C @ np.linalg.solve(1j * x * np.eye(3) - A, B) + D, compute_uv=False)[0] for x in w]
    np.testing.assert_allclose(sigma_max(L, w), ref, rtol=1e-10)
    np.testing.assert_allclose(vm._sigma_direct(L, w), ref, rtol=1e-12)
    col = LoopChannel(A, B[:, :1], C, D[:, :1])
    ref = [np.linalg.norm(C @ np.linalg.solve(1j * x * np.eye(3) - A, B[:, :1]) + D[:, :1]) for x in w]
    np.testing.assert_allclose(sigma_max(col, w), ref, rtol=1e-10)
    row = LoopChannel(A, B, C[:1], D[:1])
    ref = [np.linalg.norm(C[:1] @ np.linalg.solve(1j * x * np.eye(3) - A, B) + D[:1]) for x in w]
    np.testing.assert_allclose(sigma_max(row, w), ref, rtol=1e-10)
    assert sigma_max(L, 3.0).shape == (1,)
    g, _ = hinf_norm(L)
    grid = np.concatenate([[0.0], np.logspace(-3, 6, 20001)])
    assert g >= vm._sigma_direct(L, grid[::50]).max() * (1 - 1e-12)


def test_a_missed_crossing_is_caught_by_the_grid(monkeypatch: pytest.MonkeyPatch) -> None:
    L = lag2(100.0, 0.01)
    # the Hamiltonian test sees no crossing: the lower bound from the candidates stands,
    # the grid finds a higher gain and the iteration restarts from it
    monkeypatch.setattr(vm, "_hamiltonian_imag_freqs", lambda L, g: np.zeros(0))
    g, w = hinf_norm(L)
    grid_g, grid_w = vm._grid_peak(L, eigvals(L.A))
    assert g == pytest.approx(grid_g, rel=1e-12) and w == pytest.approx(grid_w, rel=1e-12)
    # a grid gain above the restarted norm is refused
    peaks = iter([1e3, 2e3])
    monkeypatch.setattr(vm, "_grid_peak", lambda L, lam: (next(peaks), 99.0))
    with pytest.raises(NotConvergedError) as err:
        hinf_norm(L)
    assert err.value.field == "controller" and "exceeds the computed norm" in str(err.value)


def test_the_grid_reaches_the_resonances() -> None:
    # the confirming grid spans 1e-3 of the slowest to 1e3 of the fastest pole and samples
    # each resonance densely: its peak is within 1e-6 of the closed form
    for wn, zeta in ((2.0, 1e-3), (5e4, 2e-3)):
        peak, w = vm._grid_peak(lag2(wn, zeta), eigvals(lag2(wn, zeta).A))
        np.testing.assert_allclose(peak, 1 / (2 * zeta * np.sqrt(1 - zeta**2)), rtol=1e-6)
        np.testing.assert_allclose(w, wn * np.sqrt(1 - 2 * zeta**2), rtol=1e-5)
    # a first-order lag has its peak at the grid's 0
    peak, w = vm._grid_peak(lag1(3.0), eigvals(lag1(3.0).A))
    assert (peak, w) == (pytest.approx(1 / 3, rel=1e-14), 0.0)


def test_the_level_set_iteration_gives_up(monkeypatch: pytest.MonkeyPatch) -> None:
    # crossings every time and an ever higher gain between them: 60 rounds, then refused
    monkeypatch.setattr(vm, "_hamiltonian_imag_freqs", lambda L, g: np.array([1.0, 2.0]))
    count = iter(range(1, 1000))
    rising = lambda L, w: np.array([1.0 + next(count) for _ in np.atleast_1d(w)])  # noqa: E731
    with pytest.raises(NotConvergedError) as err:
        vm._level_set_iterations(lag2(100.0, 0.01), 1.0, 0.0, 1e-8, rising)
    assert err.value.field == "controller"


@pytest.mark.parametrize("a, c", [(2.0, 3.0), (1e-3, 1.0), (5e3, 1e-2)])
def test_h2_norm_of_a_first_order_lag(a: float, c: float) -> None:
    np.testing.assert_allclose(h2_norm(lag1(a, c)), np.sqrt(c**2 / (2 * a)), rtol=1e-12)


def test_h2_norm_of_a_second_order_lag_and_its_scaling() -> None:
    wn, zeta = 300.0, 0.04
    np.testing.assert_allclose(h2_norm(lag2(wn, zeta)), np.sqrt(wn / (4 * zeta)), rtol=1e-10)
    L = lag2(wn, zeta)
    # a state scaled by 2^31 (measurement units) and B, C far from 1: the same norm
    T = np.diag([2.0**31, 1.0])
    Ts = LoopChannel(T @ L.A @ np.linalg.inv(T), T @ L.B * 1e-120, L.C @ np.linalg.inv(T) * 1e125, L.D)
    np.testing.assert_allclose(h2_norm(Ts), 1e5 * np.sqrt(wn / (4 * zeta)), rtol=1e-10)
    assert h2_norm(LoopChannel(L.A, L.B, L.C, np.array([[1e-300]]))) == np.inf
    assert h2_norm(LoopChannel(L.A, L.B, L.C, np.array([[-2.0]]))) == np.inf
    assert h2_norm(LoopChannel(L.A, 0 * L.B, L.C, L.D)) == 0.0
    assert h2_norm(LoopChannel(L.A, L.B, 0 * L.C, L.D)) == 0.0
    with pytest.raises(NotConvergedError) as err:
        h2_norm(LoopChannel(L.A, L.B * 1e200, L.C * 1e200, L.D))
    assert err.value.field == "controller" and "overflows" in str(err.value)


def test_h2_norm_refuses_an_unverified_lyapunov_solution(monkeypatch: pytest.MonkeyPatch) -> None:
    import scipy.linalg

    L = lag2(300.0, 0.04)
    real = scipy.linalg.solve_continuous_lyapunov

    def warned(A: np.ndarray, Q: np.ndarray) -> np.ndarray:
        warnings.warn("perturbed", RuntimeWarning, stacklevel=1)
        return real(A, Q)

    monkeypatch.setattr(scipy.linalg, "solve_continuous_lyapunov", warned)
    with pytest.raises(NotConvergedError) as err:
        h2_norm(L)
    assert "(perturbed)" in str(err.value) and err.value.field == "controller"
    # a solution off by delta ||W|| I leaves a residual of about delta (2 ||A|| ||W||): refused
    # at 1e-8, accepted at 1e-13 (the bound is 1e-10 of 2 ||A|| ||W|| + ||Q||)
    def off(delta: float) -> object:
        def solve(A: np.ndarray, Q: np.ndarray) -> np.ndarray:
            W = real(A, Q)
            return W + delta * np.linalg.norm(W, 1) * np.eye(W.shape[0])
        return solve

    for rel, ok in ((1e-8, False), (1e-13, True)):
        monkeypatch.setattr(scipy.linalg, "solve_continuous_lyapunov", off(rel))
        if ok:
            np.testing.assert_allclose(h2_norm(L), np.sqrt(300.0 / (4 * 0.04)), rtol=1e-10)
        else:
            with pytest.raises(NotConvergedError) as err:
                h2_norm(L)
            assert "relative Lyapunov residual" in str(err.value)
    monkeypatch.setattr(scipy.linalg, "solve_continuous_lyapunov", lambda A, Q: np.full_like(A, np.nan))
    with pytest.raises(NotConvergedError):
        h2_norm(L)


def first_order_plant(d22: float = 0.0) -> object:
    # dx = -x + w + 2 u; z = [x; u]; y = 3 x + 0.5 w + d22 u
    return plant_from_arrays([[-1.0]], [[1.0]], [[2.0]], [[1.0], [0.0]], [[3.0]], [[0.0], [0.0]], [[0.0], [1.0]],
                             [[0.5]], [[d22]])


@pytest.mark.parametrize("d22", [0.0, 0.4])
def test_closed_loop_of_a_static_gain_by_hand(d22: float) -> None:
    k = -0.7
    L = closed_loop(first_order_plant(d22), Controller.static(np.array([[k]])))  # type: ignore[arg-type]
    # u = k y, y = 3 x + 0.5 w + d22 u  =>  u = k (3 x + 0.5 w) / (1 - k d22)
    m = 1.0 / (1.0 - k * d22)
    np.testing.assert_allclose(L.A, [[-1.0 + 2 * k * 3 * m]], rtol=1e-14)
    np.testing.assert_allclose(L.B, [[1.0 + 2 * k * 0.5 * m]], rtol=1e-14)
    np.testing.assert_allclose(L.C, [[1.0], [k * 3 * m]], rtol=1e-14)
    np.testing.assert_allclose(L.D, [[0.0], [k * 0.5 * m]], rtol=1e-14, atol=1e-15)
    K = Controller.static(np.array([[k]]))
    assert K.order == 0 and K.Bk.shape == (0, 1) and K.Ck.shape == (1, 0) and K.Dk.dtype == np.float64


def test_closed_loop_of_a_dynamic_controller_by_hand() -> None:
    # controller dxk = -5 xk + y, u = 2 xk + 0.1 y, on the plant above with D22 = 0.4
    p = first_order_plant(0.4)
    K = Controller(np.array([[-5.0]]), np.array([[1.0]]), np.array([[2.0]]), np.array([[0.1]]))
    L = closed_loop(p, K)  # type: ignore[arg-type]
    assert K.order == 1 and L.A.shape == (2, 2)
    # u = (2 xk + 0.1 (3 x + 0.5 w)) / (1 - 0.04); y = 3 x + 0.5 w + 0.4 u
    m = 1 / 0.96
    ux, uk, uw = 0.3 * m, 2 * m, 0.05 * m
    yx, yk, yw = 3 + 0.4 * ux, 0.4 * uk, 0.5 + 0.4 * uw
    np.testing.assert_allclose(L.A, [[-1 + 2 * ux, 2 * uk], [yx, -5 + yk]], rtol=1e-14)
    np.testing.assert_allclose(L.B, [[1 + 2 * uw], [yw]], rtol=1e-14)
    np.testing.assert_allclose(L.C, [[1.0, 0.0], [ux, uk]], rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(L.D, [[0.0], [uw]], rtol=1e-14, atol=1e-16)
    # on another channel: w -> u (the effort channel)
    Le = closed_loop(p, K, p.effort_channel())  # type: ignore[attr-defined]
    np.testing.assert_allclose(Le.C, [[ux, uk]], rtol=1e-14)
    np.testing.assert_allclose(Le.D, [[uw]], rtol=1e-14)


def test_an_ill_posed_loop_is_refused() -> None:
    with pytest.raises(NotConvergedError) as err:
        closed_loop(first_order_plant(0.5), Controller.static(np.array([[2.0]])))  # type: ignore[arg-type]
    assert err.value.field == "plant.D22"
    # 1 - Dk D22 = 1e-9: far from singular in the condition-number sense (a scalar has 1)
    closed_loop(first_order_plant(0.5), Controller.static(np.array([[2.0 - 2e-9]])))  # type: ignore[arg-type]


def test_stability_and_eigenvalues() -> None:
    assert is_stable(np.zeros((0, 0)))
    assert is_stable(np.array([[-1e-300]]))
    assert not is_stable(np.array([[0.0]]))
    assert not is_stable(np.array([[0.0, 1.0], [-4.0, 0.0]]))
    assert is_stable(np.array([[0.0, 1.0], [-4.0, -1e-9]]))
    ev = eigvals(np.array([[0, 1], [-4, 0]]))
    assert ev.dtype == np.complex128
    np.testing.assert_allclose(np.sort(ev.imag), [-2.0, 2.0], rtol=1e-14)
    assert eigvals(np.diag([1.0, 2.0])).dtype == np.complex128


def test_pole_regions() -> None:
    p = np.array([-1 + 10j, -1 - 10j, -3.0])  # zeta = 1/sqrt(101) = 0.0995, decay 1, |p| 10.05
    z = 1 / np.sqrt(101)
    assert pole_regions_hold(np.zeros(0, dtype=complex), 0.9, 5.0, 1.0) == []
    assert pole_regions_hold(p, None, None, None) == []
    assert pole_regions_hold(p, z, 1.0, np.sqrt(101)) == []
    assert pole_regions_hold(p, z * (1 + 1e-7) , 1.0 * (1 + 1e-7), np.sqrt(101) * (1 - 1e-7)) == []
    bad = pole_regions_hold(p, z + 1e-5, 1.0 + 1e-5, 10.0)
    assert [b.split(":")[0] for b in bad] == ["min_damping", "min_decay_rate", "max_natural_frequency_rad_s"]
    assert bad[0] == f"min_damping: smallest damping ratio {z:.6g} < {z + 1e-5:g}"
    assert bad[1] == f"min_decay_rate: slowest pole has Re = -1 > -{1.0 + 1e-5:g}"
    assert bad[2] == f"max_natural_frequency_rad_s: fastest pole |p| = {np.sqrt(101):.6g} rad/s"
    # a pole at the origin counts as damped (zeta 1), not as a division by zero
    assert pole_regions_hold(np.array([0.0 + 0j, -2.0]), 0.99, None, None) == []
    assert pole_regions_hold(np.array([0.0 + 0j]), None, 0.0, None) == []
    assert pole_regions_hold(np.array([0.0 + 0j]), None, 1e-3, None) != []
    # rtol widens each bound
    assert pole_regions_hold(p, z + 1e-5, None, None, rtol=1e-4) == []
    assert pole_regions_hold(p, None, 1.001, None, rtol=1e-2) == []
    assert pole_regions_hold(p, None, None, 10.0, rtol=1e-2) == []


def test_a_mimo_feedthrough_norm_is_its_largest_singular_value() -> None:
    # a small dynamic part and D = diag(3, 4): the norm is 4, attained at infinity
    L = LoopChannel(np.diag([-1.0, -2.0]), -1e-3 * np.eye(2), np.eye(2), np.diag([3.0, 4.0]))
    g, w = hinf_norm(L)
    assert w == np.inf and g == pytest.approx(4.0, rel=1e-9)


def test_a_peak_at_dc_of_a_heavily_damped_pair() -> None:
    # zeta = 0.9: no resonance, |G| falls from 1 at omega = 0 (only complex poles)
    g, w = hinf_norm(lag2(10.0, 0.9))
    assert g == pytest.approx(1.0, rel=1e-12) and w == 0.0


def test_only_b_or_only_c_far_from_one_is_scaled_too() -> None:
    # B's largest entry exactly 1, C 1e200: without scaling gamma^2 overflows
    wn, zeta = 30.0, 0.05
    L = lag2(wn, zeta, gain=1 / wn**2)
    assert np.max(np.abs(L.B)) == 1.0
    big = LoopChannel(L.A, L.B, 1e200 * L.C, L.D)
    peak = 1 / (wn**2 * 2 * zeta * np.sqrt(1 - zeta**2))
    np.testing.assert_allclose(hinf_norm(big)[0], 1e200 * peak, rtol=2e-8)


def two_resonances() -> LoopChannel:
    A = np.zeros((4, 4))
    A[:2, :2] = [[0.0, 1.0], [-100.0**2, -2 * 0.02 * 100.0]]
    A[2:, 2:] = [[0.0, 1.0], [-400.0**2, -2 * 0.01 * 400.0]]
    B = np.array([[0.0, 0.0], [1e4, 0.0], [0.0, 0.0], [0.0, 2e5]])
    C = np.array([[1.0, 0.0, 1.0, 0.0], [0.5, 0.0, -1.0, 0.0]])
    return LoopChannel(A, B, C, np.zeros((2, 2)))


@pytest.mark.parametrize("confirm", [True, False])
def test_two_resonances_against_slycot(confirm: bool) -> None:
    import control

    L = two_resonances()
    ref = control.norm(control.ss(L.A, L.B, L.C, L.D), p="inf")
    g, w = hinf_norm(L, confirm=confirm)
    np.testing.assert_allclose(g, ref, rtol=1e-7)
    np.testing.assert_allclose(vm._sigma_direct(L, np.array([w]))[0], g, rtol=1e-8)


def test_the_grid_lower_bound_is_taken_when_the_level_set_misses(monkeypatch: pytest.MonkeyPatch) -> None:
    # no crossings ever, and a grid that reports 1.5 x the true peak at 99 rad/s: the norm
    # restarts from the grid's value and frequency, which then passes the second check
    L = lag2(100.0, 0.01, gain=1e-4)  # B and C with largest entries 1: no rescaling
    true = 1e-4 / (2 * 0.01 * np.sqrt(1 - 0.01**2))
    monkeypatch.setattr(vm, "_hamiltonian_imag_freqs", lambda L, g: np.zeros(0))
    monkeypatch.setattr(vm, "_grid_peak", lambda L, lam: (1.5 * true, 99.0))
    g, w = hinf_norm(L)
    assert g == pytest.approx(1.5 * true, rel=1e-12) and w == 99.0


def test_the_grid_samples_slow_resonances_below_1_rad_s() -> None:
    wn, zeta = 0.5, 1e-3
    peak, w = vm._grid_peak(lag2(wn, zeta), eigvals(lag2(wn, zeta).A))
    np.testing.assert_allclose(peak, 1 / (2 * zeta * np.sqrt(1 - zeta**2)), rtol=1e-6)


@pytest.mark.parametrize("factor, refused", [(1.02, True), (0.98, False)])
def test_the_lyapunov_residual_bound_is_1e_10_of_its_scale(monkeypatch: pytest.MonkeyPatch, factor: float,
                                                            refused: bool) -> None:
    # W + c I leaves the residual c (A + A^T); the documented bound is 1e-10 (2 ||A||_1 ||W||_1
    # + ||Q||_1). A symmetric and already balanced, B and C with largest entries 1: h2_norm
    # works on these matrices as they are
    import scipy.linalg

    A = np.array([[-2.0, 1.0], [1.0, -3.0]])
    L = LoopChannel(A, np.array([[1.0], [0.5]]), np.array([[1.0, -0.7]]), np.zeros((1, 1)))
    real = scipy.linalg.solve_continuous_lyapunov

    def off(Ai: np.ndarray, Qneg: np.ndarray) -> np.ndarray:
        W = real(Ai, Qneg)
        ref = 2 * np.linalg.norm(Ai, 1) * np.linalg.norm(W, 1) + np.linalg.norm(Qneg, 1)
        c = factor * 1e-10 * ref / np.linalg.norm(Ai + Ai.T, 1)
        return W + c * np.eye(2)

    monkeypatch.setattr(scipy.linalg, "solve_continuous_lyapunov", off)
    if refused:
        with pytest.raises(NotConvergedError):
            h2_norm(L)
    else:
        W = real(A, -L.B @ L.B.T)
        np.testing.assert_allclose(h2_norm(L), np.sqrt((L.C @ W @ L.C.T).item()), rtol=1e-8)


def test_damping_of_slow_poles_is_relative_to_their_modulus() -> None:
    p = np.array([-0.1 + 0.5j, -0.1 - 0.5j])
    z = 0.1 / abs(p[0])
    bad = pole_regions_hold(p, 0.5, None, None)
    assert bad == [f"min_damping: smallest damping ratio {z:.6g} < 0.5"]
    assert pole_regions_hold(p, z * (1 - 1e-3), None, None) == []


def test_the_grid_resolves_a_heavily_damped_peak_below_its_pole() -> None:
    # zeta = 0.5: the peak 1 / (2 zeta sqrt(1 - zeta^2)) sits at wn sqrt(1 - 2 zeta^2) = 0.71 wn,
    # below |lambda| and outside the points placed around the resonance: the log grid, from
    # 1e-3 of the slowest pole, must resolve it
    L = lag2(100.0, 0.5)
    peak, w = vm._grid_peak(L, eigvals(L.A))
    np.testing.assert_allclose(peak, 1 / (2 * 0.5 * np.sqrt(1 - 0.25)), rtol=1e-6)
