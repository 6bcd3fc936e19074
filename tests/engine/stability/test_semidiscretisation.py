"""Milling charts by semi-discretisation against closed forms, an independent Floquet
implementation and a direct time-domain simulation of the delay equation.

Benchmark: Insperger and Stepan (2004), 1 DOF, omega_n = 922 x 2 pi rad/s, zeta = 0.011,
m = 0.03993 kg, K_t = 6e8 N/m^2, K_n = 2e8 N/m^2, 2 teeth.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from app.engine.core.errors import InvalidParameterError
from app.engine.stability.delay import _milling_W, milling_stability, single_mode
from app.engine.stability.milling import MillingSetup, milling_lobes
from app.engine.stability.semidiscretisation import (
    depth_limits,
    expm_batch,
    milling_chart,
    milling_plant,
    spectral_radius,
    step_force_matrices,
)

IS_M, IS_WN, IS_ZETA = 0.03993, 922 * 2 * np.pi, 0.011
IS_KT, IS_KN = 6e8, 2e8
K = IS_M * IS_WN**2
SI = {"length": "m", "force": "N", "time": "s"}


def sdof():
    return single_mode(IS_M, IS_WN, IS_ZETA, units=SI)


def test_batched_expm_matches_scipy():
    rng = np.random.default_rng(3)
    M = rng.normal(size=(40, 4, 4)) * rng.uniform(1e-3, 200, size=(40, 1, 1))
    got = expm_batch(M)
    for g, m in zip(got, M, strict=True):
        ref = scipy.linalg.expm(m)
        np.testing.assert_allclose(g, ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max())


@pytest.mark.parametrize("immersion,mode", [(1.0, "down"), (0.05, "down"), (0.3, "up")])
def test_closed_form_force_averages_match_quadrature(immersion, mode):
    """The per-step closed-form integrals against delay.py's Gauss-Legendre averages."""
    setup = MillingSetup(3, IS_KT, IS_KN / IS_KT, immersion, mode)
    m = 37
    W = step_force_matrices(setup, m, ("x", "y"))
    speed = 9000.0
    tau = 60 / (3 * speed)
    mean = _milling_W(setup, speed, ("x", "y"))
    ref = np.array([mean(i * tau / m, (i + 1) * tau / m) for i in range(m)])
    np.testing.assert_allclose(W, ref, rtol=0, atol=1e-9 * IS_KT)


def _turning_boundary(speed_rpm: float, teeth: int, kf: float) -> float:
    """Exact boundary of x'' m + c x' + k x = -kf a (x - x(t - tau)) (a time-invariant DDE).

    On each lobe j the chatter frequency solves omega tau = 2 pi j + eps(omega),
    eps = 3 pi + 2 atan2(Im G, Re G) (mod 2 pi); the boundary is min_j -1 / (2 kf Re G).
    """
    tau = 60 / (teeth * speed_rpm)
    c = 2 * IS_ZETA * IS_M * IS_WN

    def G(w):
        return 1 / (K - IS_M * w**2 + 1j * c * w)

    def eps(w):
        g = G(w)
        return np.mod(3 * np.pi + 2 * np.arctan2(g.imag, g.real), 2 * np.pi)

    lo, hi = IS_WN * 1.0000001, IS_WN * 3
    best = np.inf
    w = np.linspace(lo, hi, 20001)
    f = w * tau - eps(w)
    for j in range(int(f.min() // (2 * np.pi)) - 1, int(f.max() // (2 * np.pi)) + 2):
        h = f - 2 * np.pi * j
        idx = np.flatnonzero(np.sign(h[:-1]) != np.sign(h[1:]))
        for i in idx:
            if abs(h[i] - h[i + 1]) > np.pi:  # the wrap of eps, not a root
                continue
            root = scipy.optimize.brentq(lambda x, j=j: x * tau - eps(x) - 2 * np.pi * j, w[i], w[i + 1], xtol=1e-12)
            re = G(root).real
            if re < 0:
                best = min(best, -1 / (2 * kf * re))
    return best


def test_time_invariant_case_matches_exact_turning_boundary():
    """4 teeth in slotting, 1 DOF: sum over the two teeth in cut of sin(cos + K_r sin) is K_r,
    so W = -K_t K_r exactly: the chart must equal the closed-form turning boundary
    (and the zero-order lobes, which are exact here)."""
    setup = MillingSetup(4, IS_KT, IS_KN / IS_KT, 1.0, "down")
    plant = milling_plant(sdof(), ("x", "F"))
    W = step_force_matrices(setup, 40, ("x",))
    np.testing.assert_allclose(W[:, 0, 0], -IS_KN, rtol=1e-12)
    # where lobe j touches the asymptote 2 k zeta (1 + zeta) / K_f: omega_c = omega_n sqrt(1 + 2 zeta),
    # omega_c tau = 2 pi j + eps(omega_c)
    asym = 2 * K * IS_ZETA * (1 + IS_ZETA) / IS_KN
    wc = IS_WN * np.sqrt(1 + 2 * IS_ZETA)
    g = 1 / (K - IS_M * wc**2 + 1j * 2 * IS_ZETA * IS_M * IS_WN * wc)
    eps_c = np.mod(3 * np.pi + 2 * np.arctan2(g.imag, g.real), 2 * np.pi)
    touch = 60 * wc / (4 * (2 * np.pi * 2 + eps_c))
    speeds = np.array([3000.0, 4700.0, 7400.0, touch])
    lim = depth_limits(plant, setup, speeds, depth_rtol=1e-3, start_depth=1e-3, steps=128)
    exact = np.array([_turning_boundary(s, 4, IS_KN) for s in speeds])
    assert exact[-1] == pytest.approx(asym, rel=1e-6)
    np.testing.assert_allclose(lim.depth_limit, exact, rtol=1e-2)
    assert all(b == "hopf" for b in lim.boundary)  # time-invariant: a complex multiplier pair
    chart = milling_chart(sdof(), setup, ("x", "F"), None, (touch, touch), 1, 1e-3, steps=128)
    assert chart.zero_order_asymptote == pytest.approx(asym, rel=1e-4)
    assert chart.depth_limit[0] == pytest.approx(lim.depth_limit[-1], rel=2e-3)


def test_slotting_benchmark_limits_and_zero_order():
    """2 teeth, slotting: up and down milling are the same process; the lowest boundary
    sits within a few per cent of the zero-order asymptote 8 k zeta (1 + zeta) / (N K_n)."""
    kw = dict(spindle_speed_rpm=(5000.0, 9000.0), points=15, depth_rtol=2e-3)
    down = milling_chart(sdof(), MillingSetup(2, IS_KT, IS_KN / IS_KT, 1.0, "down"), ("x", "F"), **kw)
    up = milling_chart(sdof(), MillingSetup(2, IS_KT, IS_KN / IS_KT, 1.0, "up"), ("x", "F"), **kw)
    np.testing.assert_array_equal(down.depth_limit, up.depth_limit)
    asym = 8 * K * IS_ZETA * (1 + IS_ZETA) / (2 * IS_KN)
    assert asym == pytest.approx(2.98e-4, rel=2e-3)
    assert down.zero_order_asymptote == pytest.approx(asym, rel=1e-4)
    assert asym * 1.0 < min(down.depth_limit) < asym * 1.1


def test_against_independent_floquet_implementation():
    """delay.milling_stability builds the full monodromy with Gauss-Legendre force averages
    (no reduction, no batching): it must call each boundary stable 0.5 % below and
    unstable 1 % above, at the same steps, for the flip and Hopf lobes of 5 % immersion."""
    sys = sdof()
    setup = MillingSetup(2, IS_KT, IS_KN / IS_KT, 0.05, "down")
    speeds = [3725.0, 8850.0, 16936.0]
    chart = milling_chart(sys, setup, ("x", "F"), None, (3725.0, 3725.0), 1)
    lim = depth_limits(milling_plant(sys, ("x", "F")), setup, speeds, 0.002, start_depth=2e-3)
    assert chart.depth_limit[0] == pytest.approx(lim.depth_limit[0], rel=3e-3)
    assert lim.boundary == ("hopf", "hopf", "flip")
    mu = lim.critical_multiplier[2]
    assert mu.real < -1 and abs(mu.imag) < 1e-6
    for s, d, m in zip(speeds, lim.depth_limit, lim.steps_per_period, strict=True):
        assert milling_stability(sys, setup, s, d * 0.995, ("x", "F"), steps=int(m)).stable
        assert not milling_stability(sys, setup, s, d * 1.01, ("x", "F"), steps=int(m)).stable
    # the zero-order approximation misses the flip lobe: more than twice too high there
    zo = milling_lobes(sys, setup, ("x", "F"), None, (16900.0, 16970.0), envelope_points=8)
    assert np.min(zo.envelope_b_lim) > 2 * lim.depth_limit[2]
    # vectorised over speeds = one speed at a time
    one = [depth_limits(milling_plant(sys, ("x", "F")), setup, [s], 0.002, start_depth=2e-3).depth_limit[0]
           for s in speeds]
    np.testing.assert_allclose(lim.depth_limit, one, rtol=1e-12)


def _simulate(speed_rpm: np.ndarray, depth: np.ndarray, setup: MillingSetup, periods: int = 100,
              per_period: int = 200) -> np.ndarray:
    """RK4 integration of m x'' + c x' + k x = a w(t) (x(t) - x(t - tau)), vectorised over
    points; the delayed value at half steps by linear interpolation of the stored grid.
    Returns max |x| over the last 20 periods divided by that over periods 30-50."""
    N = setup.teeth
    tau = 60 / (N * speed_rpm)
    h = tau / per_period
    omega = 2 * np.pi * speed_rpm / 60
    st, ex = setup.angles_rad()
    c = 2 * IS_ZETA * IS_M * IS_WN

    def w(t):
        total = np.zeros_like(t)
        for j in range(N):
            phi = np.mod(omega * t + 2 * np.pi * j / N, 2 * np.pi)
            cut = (phi >= st) & (phi <= ex)
            total += np.where(cut, -IS_KT * (np.sin(phi) * np.cos(phi) + setup.K_r * np.sin(phi) ** 2), 0.0)
        return total

    steps = periods * per_period
    X = np.zeros((steps + 1, speed_rpm.size))
    rng = np.random.default_rng(0)
    x = 1e-6 * rng.uniform(0.5, 1.0, speed_rpm.size)
    v = np.zeros(speed_rpm.size)
    hist0 = x.copy()  # x(t) = x(0) for t <= 0
    X[0] = x

    def f(x_, v_, xd, awk):
        return v_, (awk * (x_ - xd) - c * v_ - K * x_) / IS_M

    for n in range(steps):
        t = n * h
        a0, a1, a2 = depth * w(t), depth * w(t + h / 2), depth * w(t + h)
        i = n - per_period
        d0 = X[i] if i >= 0 else hist0
        d2 = X[i + 1] if i + 1 >= 0 else hist0
        d1 = 0.5 * (d0 + d2)
        k1x, k1v = f(x, v, d0, a0)
        k2x, k2v = f(x + h / 2 * k1x, v + h / 2 * k1v, d1, a1)
        k3x, k3v = f(x + h / 2 * k2x, v + h / 2 * k2v, d1, a1)
        k4x, k4v = f(x + h * k3x, v + h * k3v, d2, a2)
        x = x + h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        v = v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        X[n + 1] = x
    late = np.abs(X[-20 * per_period:]).max(axis=0)
    early = np.abs(X[30 * per_period:50 * per_period]).max(axis=0)
    return late / early


def test_direct_time_domain_simulation_on_both_sides_of_the_boundary():
    """The delay equation integrated directly (RK4, 200 steps per tooth period): decay 10 %
    below the chart's boundary, growth 10 % above, at a flip point (5 % immersion,
    16936 rpm) and a Hopf point (slotting, 5741 rpm)."""
    sys = sdof()
    low = MillingSetup(2, IS_KT, IS_KN / IS_KT, 0.05, "down")
    slot = MillingSetup(2, IS_KT, IS_KN / IS_KT, 1.0, "down")
    a_flip = depth_limits(milling_plant(sys, ("x", "F")), low, [16936.0], 0.002, 3e-3).depth_limit[0]
    a_hopf = depth_limits(milling_plant(sys, ("x", "F")), slot, [5741.0], 0.002, 4e-4).depth_limit[0]
    for setup, speed, a in ((low, 16936.0, a_flip), (slot, 5741.0, a_hopf)):
        ratio = _simulate(np.array([speed, speed]), np.array([0.9 * a, 1.1 * a]), setup)
        assert ratio[0] < 0.5, (speed, ratio)
        assert ratio[1] > 2.0, (speed, ratio)


def test_spectral_radius_grid_and_refusals():
    sys = sdof()
    setup = MillingSetup(2, IS_KT, IS_KN / IS_KT, 0.05, "down")
    plant = milling_plant(sys, ("x", "F"))
    rho = spectral_radius(plant, setup, [16936.0], [0.0, 1e-3, 6e-3])
    free = np.max(np.abs(np.linalg.eigvals(scipy.linalg.expm(sys.A * 60 / (2 * 16936.0)))))
    assert rho[0, 0] == pytest.approx(free, rel=1e-9)  # depth 0: free vibration over one period
    assert rho[0, 1] < 1 < rho[0, 2]
    with pytest.raises(InvalidParameterError) as e:
        depth_limits(plant, setup, [-5.0])
    assert e.value.field == "spindle_speed_rpm"
    with pytest.raises(InvalidParameterError) as e:
        depth_limits(plant, setup, [5000.0], depth_rtol=0.9)
    assert e.value.field == "depth_rtol"
