"""The semi-discretisation of the delay equation (app/engine/stability/delay.py) pinned against
closed forms and independent computations (issue 18, docs/testing.md):

* a scalar delay equation x' = alpha x + beta x(t - tau) has the characteristic roots
  lambda = alpha + W_k(beta tau exp(-alpha tau)) / tau (Lambert W), the rightmost on the
  principal branch, so its dominant Floquet multiplier is exp(lambda_0 tau); the first-order
  semi-discretisation converges to it like dt^2;
* at depth 0 the monodromy is exp(A tau) on the state and nilpotent on the stored history;
* on the turning lobe's bottom (the depth -1 / (2 K_f Re G) at the chatter frequency of the
  smallest Re G, the speed from omega tau = 2 pi k + epsilon) the critical multiplier is
  exp(j omega tau) on the unit circle;
* the milling force average is checked against scipy's adaptive quadrature of the force model.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.optimize
import scipy.special

from app.engine.core.errors import InvalidParameterError, UnknownChannelError
from app.engine.core.statespace import StateSpace
from app.engine.stability.delay import (
    DelayStability,
    _milling_W,
    _steps_for,
    milling_channels,
    milling_stability,
    monodromy_multipliers,
    single_mode,
    turning_stability,
)
from app.engine.stability.milling import MillingSetup


def lambert_multiplier(alpha: float, beta: float, tau: float) -> complex:
    """Dominant Floquet multiplier of x' = alpha x + beta x(t - tau)."""
    lam = alpha + scipy.special.lambertw(beta * tau * np.exp(-alpha * tau), 0) / tau
    return complex(np.exp(lam * tau))


def scalar(a: float, b: float, c: float) -> StateSpace:
    return StateSpace.from_arrays([[a]], [[b]], [[c]], inputs=["w"], outputs=["y_t"])


# (a, b, c, K_f, depth, tau): a real and a complex (oscillating) dominant root
SCALAR_CASES = [(-1.0, 2.0, 1.5, 0.7, 1.3, 0.8), (-3.0, 1.0, -2.0, 1.0, 1.0, 1.1)]


@pytest.mark.parametrize("case", SCALAR_CASES)
def test_turning_scalar_delay_equation_converges_to_the_lambert_w_multiplier(case: tuple[float, ...]) -> None:
    a, b, c, kf, depth, tau = case
    # w = -K_f depth (y - y(t - tau)): alpha = a - K, beta = K with K = K_f depth b c
    K = kf * depth * b * c
    exact = lambert_multiplier(a - K, K, tau)
    speed = 60.0 / tau
    errors = []
    for m in (40, 80):
        r = turning_stability(scalar(a, b, c), speed, depth, cutting_coefficient=kf, steps=m)
        assert r.steps == m
        assert r.spectral_radius == pytest.approx(abs(r.critical_multiplier), rel=1e-14)
        errors.append(abs(r.critical_multiplier - exact))
        if exact.imag:  # a conjugate pair: either member
            errors[-1] = min(errors[-1], abs(r.critical_multiplier - exact.conjugate()))
        assert r.stable == (abs(exact) < 1.0)
    assert errors[1] < 0.3 * errors[0]  # second order: a quarter
    assert errors[1] < 1e-4 * abs(exact)
    assert abs(exact.imag) > 0.1 or case is SCALAR_CASES[0]


def scheme_matrix(alpha: float, G: float, c: float, tau: float, m: int) -> np.ndarray:
    """The documented first-order semi-discretisation of x' = alpha x + G y(t - tau), y = c x, written
    out for a scalar: over a step dt = tau / m the delayed y is the line through y_{i-m} and
    y_{i-m+1}, so x_{i+1} = P x_i + (g0 - g1 / dt) y_{i-m} + (g1 / dt) y_{i-m+1} with P = e^{alpha dt},
    g0 = G (P - 1) / alpha, g1 = G (P - 1 - alpha dt) / alpha^2; the state is [x_i, y_{i-1} .. y_{i-m}]
    (for m = 1, y_{i-m+1} is y_i = c x_i itself). One step's matrix."""
    dt = tau / m
    P = np.exp(alpha * dt)
    g0 = G * (P - 1.0) / alpha
    g1 = G * (P - 1.0 - alpha * dt) / alpha**2
    M = np.zeros((m + 1, m + 1))
    M[0, 0] = P
    M[0, m] += g0 - g1 / dt
    if m == 1:
        M[0, 0] += g1 / dt * c
    else:
        M[0, m - 1] += g1 / dt
    M[1, 0] = c
    for j in range(2, m + 1):
        M[j, j - 1] = 1.0
    return M


@pytest.mark.parametrize("m", [1, 2, 3, 7])
def test_monodromy_is_the_documented_scheme_for_few_steps(m: int) -> None:
    a, b, c, w, depth, tau = -1.0, 2.0, 1.5, -0.7, 1.3, 0.8
    # x' = a x + b depth w (y - y(t - tau)): alpha = a + depth b w c, G = -depth b w
    mult = monodromy_multipliers(np.array([[a]]), np.array([[b]]), np.array([[c]]), lambda t0, t1: np.array([[w]]),
                                 depth, tau, m)
    # one period is m steps of the same map (constant W)
    ref = np.linalg.eigvals(np.linalg.matrix_power(scheme_matrix(a + depth * b * w * c, -depth * b * w, c, tau, m), m))
    assert mult.size == m + 1
    assert same_multiset(mult, ref) < 1e-12


def same_multiset(got: np.ndarray, ref: np.ndarray) -> float:
    d = np.abs(got[:, None] - ref[None, :])
    r, col = scipy.optimize.linear_sum_assignment(d)
    return float(np.max(d[r, col]))


def test_default_cutting_coefficient_is_one() -> None:
    a, b, c, _, depth, tau = SCALAR_CASES[0]
    exact = lambert_multiplier(a - depth * b * c, depth * b * c, tau)
    r = turning_stability(scalar(a, b, c), 60.0 / tau, depth, steps=80)
    assert r.spectral_radius == pytest.approx(abs(exact), rel=1e-4)


def test_speeds_below_one_rpm_are_speeds() -> None:
    sys = single_mode(M, WN, ZETA, output="y_t", input="w")
    r = turning_stability(sys, 0.5, 0.0, steps=2)
    lam = np.linalg.eigvals(sys.A)
    assert r.spectral_radius == pytest.approx(np.exp(lam.real.max() * 120.0), rel=1e-6)
    assert milling_stability(sys, MillingSetup(2, 1.0, 0.3, 0.5), 0.5, 0.0, ("y_t", "w"), steps=2).steps == 2


def test_unstable_scalar_delay_equation_is_reported_unstable() -> None:
    # a > 0 and a small delayed feedback: the rightmost root stays in the right half plane
    a, b, c, kf, depth, tau = 0.4, 1.0, 1.0, 1.0, 0.1, 1.0
    K = kf * depth * b * c
    exact = lambert_multiplier(a - K, K, tau)
    assert abs(exact) > 1.2
    r = turning_stability(scalar(a, b, c), 60.0 / tau, depth, cutting_coefficient=kf, steps=40)
    assert not r.stable
    assert r.spectral_radius == pytest.approx(abs(exact), rel=1e-4)


def test_teeth_divide_the_delay() -> None:
    a, b, c, kf, depth, tau = SCALAR_CASES[1]
    K = kf * depth * b * c
    exact = lambert_multiplier(a - K, K, tau)
    r = turning_stability(scalar(a, b, c), 60.0 / (3 * tau), depth, cutting_coefficient=kf, teeth=3, steps=80)
    assert r.spectral_radius == pytest.approx(abs(exact), rel=1e-4)


def test_two_decoupled_channels_give_both_scalar_multipliers() -> None:
    """p = 2 outputs: the history block holds both; each channel's multiplier must appear."""
    tau, depth, m = 0.9, 1.5, 40
    A = np.diag([-1.0, -0.3])
    B = np.diag([2.0, 1.0])
    C = np.diag([1.5, 0.8])
    W = np.diag([-0.7, -1.2])
    mult = monodromy_multipliers(A, B, C, lambda t0, t1: W, depth, tau, m)
    assert mult.shape == (2 + 2 * m,) and mult.dtype == np.complex128
    for i in range(2):
        K = -depth * B[i, i] * W[i, i] * C[i, i]
        exact = lambert_multiplier(A[i, i] - K, K, tau)
        assert np.min(np.abs(mult - exact)) < 2e-5 * abs(exact)


def test_zero_depth_monodromy_is_the_free_motion_over_one_delay() -> None:
    sys = StateSpace.from_arrays([[0.0, 1.0, 0.0], [-4e4, -20.0, 0.0], [0.0, 0.0, -300.0]],
                                 [[0.0], [1.0], [1.0]], [[1.0, 0.0, 2.0]], inputs=["w"], outputs=["y_t"])
    tau = 60.0 / 900.0
    r = turning_stability(sys, 900.0, 0.0, steps=30)
    free = scipy.linalg.eigvals(scipy.linalg.expm(sys.A * tau))
    k = int(np.argmax(np.abs(free)))
    assert r.spectral_radius == pytest.approx(abs(free[k]), rel=1e-10)
    assert r.critical_multiplier in (pytest.approx(free[k], rel=1e-9), pytest.approx(free[k].conjugate(), rel=1e-9))
    mult = monodromy_multipliers(sys.A, sys.B, sys.C, lambda t0, t1: np.array([[-1.0]]), 0.0, tau, 30)
    big = np.sort(np.abs(mult))[::-1]
    np.testing.assert_allclose(big[:3], np.sort(np.abs(free))[::-1], rtol=1e-10)
    assert big[3] < 1e-10


M, WN, ZETA, KF = 0.5, 600.0, 0.02, 1.0


def lobe_bottom(k: int) -> tuple[float, float, float]:
    """(speed, depth, chatter frequency) of lobe k's lowest point for G = 1 / (m (s^2 + 2 zeta
    wn s + wn^2)): the frequency of the most negative Re G, found by a bounded search."""
    def re_g(w: float) -> float:
        return float((1.0 / (M * ((1j * w) ** 2 + 2 * ZETA * WN * 1j * w + WN**2))).real)
    res = scipy.optimize.minimize_scalar(re_g, bounds=(WN, 1.2 * WN), method="bounded",
                                         options={"xatol": 1e-10})
    w = float(res.x)
    g = 1.0 / (M * ((1j * w) ** 2 + 2 * ZETA * WN * 1j * w + WN**2))
    eps = np.mod(3 * np.pi + 2 * np.arctan2(g.imag, g.real), 2 * np.pi)
    return 60.0 * w / (2 * np.pi * k + eps), -1.0 / (2.0 * KF * g.real), w


def test_single_mode_lobe_bottom_is_marginal_with_the_chatter_frequency() -> None:
    speed, depth, w = lobe_bottom(2)
    sys = single_mode(M, WN, ZETA, output="y_t", input="w")
    tau = 60.0 / speed
    # 60 steps: the first-order scheme's radius is within 2e-3 of 1 there, the angle within 1e-6
    at = turning_stability(sys, speed, depth, cutting_coefficient=KF, steps=60)
    assert at.spectral_radius == pytest.approx(1.0, abs=3e-3)
    assert abs(abs(np.angle(at.critical_multiplier)) - abs(np.angle(np.exp(1j * w * tau)))) < 1e-5
    assert turning_stability(sys, speed, 0.97 * depth, cutting_coefficient=KF, steps=60).stable
    assert not turning_stability(sys, speed, 1.03 * depth, cutting_coefficient=KF, steps=60).stable


def test_single_mode_model() -> None:
    sys = single_mode(0.5, 600.0, 0.02, output="o", input="i", units={"length": "mm", "force": "N"})
    np.testing.assert_allclose(sys.A, [[0.0, 1.0], [-600.0**2, -2 * 0.02 * 600.0]], rtol=1e-15)
    np.testing.assert_allclose(sys.B, [[0.0], [2.0]], rtol=1e-15)
    np.testing.assert_allclose(sys.C, [[1.0, 0.0]])
    assert sys.outputs == ("o",) and sys.inputs == ("i",)
    assert sys.units["length"] == "mm"
    plain = single_mode(1.0, 10.0, 0.1)
    assert plain.outputs == ("x",) and plain.inputs == ("F",)


@pytest.mark.parametrize(("speed", "expected"), [
    (1000.0, None),   # within the bounds: ceil(24 tau wmax / 2 pi)
    (50000.0, 40),    # at most a few points per vibration period: the floor
    (20.0, 600),      # very slow: the ceiling
])
def test_default_steps_resolve_the_fastest_mode(speed: float, expected: int | None) -> None:
    sys = single_mode(M, WN, ZETA, output="y_t", input="w")
    tau = 60.0 / speed
    wmax = float(np.max(np.abs(np.linalg.eigvals(sys.A))))
    want = int(np.ceil(24 * tau * wmax / (2 * np.pi)))
    assert _steps_for(sys, tau, None) == (want if expected is None else expected)
    if expected is None:
        assert 40 < want < 600
        # the same rule in turning and milling (the ceiling's 600 steps would cost seconds)
        assert turning_stability(sys, speed, 1.0).steps == want
        assert milling_stability(sys, MillingSetup(1, 1.0, 0.3, 1.0), speed, 0.0, ("y_t", "w")).steps == want


def test_explicit_steps() -> None:
    sys = single_mode(M, WN, ZETA, output="y_t", input="w")
    assert turning_stability(sys, 1000.0, 1.0, steps=2).steps == 2
    with pytest.raises(InvalidParameterError, match="^steps must be at least 2$") as exc:
        turning_stability(sys, 1000.0, 1.0, steps=1)
    assert exc.value.field == "steps"


@pytest.mark.parametrize(("speed", "depth"), [(0.0, 1.0), (-5.0, 1.0), (100.0, -1e-9)])
def test_turning_refuses_non_positive_speed_and_negative_depth(speed: float, depth: float) -> None:
    sys = single_mode(M, WN, ZETA, output="y_t", input="w")
    with pytest.raises(InvalidParameterError, match="^speed must be > 0 and depth >= 0$") as exc:
        turning_stability(sys, speed, depth)
    assert exc.value.field == "spindle_speed_rpm"
    setup = MillingSetup(2, 1.0, 0.3, 0.5)
    with pytest.raises(InvalidParameterError, match="^speed must be > 0 and depth >= 0$") as exc:
        milling_stability(sys, setup, speed, depth, ("y_t", "w"))
    assert exc.value.field == "spindle_speed_rpm"


def two_channel() -> StateSpace:
    """Two decoupled modes with names, and a third output with a feedthrough."""
    A = scipy.linalg.block_diag([[0.0, 1.0], [-3.6e5, -24.0]], [[0.0, 1.0], [-4.9e5, -14.0]])
    B = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 0.0], [0.0, 3.0]])
    C = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [1.0, 0.0, 0.0, 0.0]])
    D = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 1e-3]])
    return StateSpace.from_arrays(A, B, C, D, inputs=["fx", "fy"], outputs=["dx", "dy", "bad"])


def test_turning_uses_the_named_channel_and_refuses_a_feedthrough() -> None:
    sys = two_channel()
    # dy per fy alone: the mode at 700 rad/s; at depth 0 the multiplier is its free motion
    r = turning_stability(sys, 1000.0, 0.0, output="dy", input="fy", steps=10)
    lam = np.linalg.eigvals(np.array([[0.0, 1.0], [-4.9e5, -14.0]]))
    assert r.spectral_radius == pytest.approx(np.exp(lam.real.max() * 0.06), rel=1e-10)
    with pytest.raises(InvalidParameterError, match=r"^the delay check needs a strictly proper channel \(D = 0\)$") as exc:
        turning_stability(sys, 1000.0, 1.0, output="bad", input="fy")
    assert exc.value.field == "model"
    with pytest.raises(UnknownChannelError):
        turning_stability(sys, 1000.0, 1.0)  # the default channel y_t/w does not exist


@pytest.mark.parametrize(("x", "y", "dirs", "outs", "ins"), [
    (("dx", "fx"), None, ("x",), ("dx",), ("fx",)),
    (None, ("dy", "fy"), ("y",), ("dy",), ("fy",)),
    (("dx", "fx"), ("dy", "fy"), ("x", "y"), ("dx", "dy"), ("fx", "fy")),
    (("dy", "fy"), ("dx", "fx"), ("x", "y"), ("dy", "dx"), ("fy", "fx")),
])
def test_milling_channels_pick_directions_in_order(x, y, dirs, outs, ins) -> None:  # noqa: ANN001
    got_dirs, sub = milling_channels(two_channel(), x, y, "the check")
    assert got_dirs == dirs
    assert sub.outputs == outs and sub.inputs == ins


def test_milling_channels_refusals() -> None:
    with pytest.raises(InvalidParameterError, match="^at least one direction is needed$") as exc:
        milling_channels(two_channel(), None, None, "the check")
    assert exc.value.field == "milling.x_channel"
    with pytest.raises(InvalidParameterError, match=r"^my method needs strictly proper channels \(D = 0\)$") as exc:
        milling_channels(two_channel(), ("dx", "fx"), ("bad", "fy"), "my method")
    assert exc.value.field == "model"
    with pytest.raises(InvalidParameterError, match=r"^the delay check needs strictly proper channels"):
        milling_stability(two_channel(), MillingSetup(2, 1.0, 0.3, 0.5), 1000.0, 1.0, ("bad", "fy"))


def force_matrix(phi: float, setup: MillingSetup) -> np.ndarray:
    """The explicit force model per unit depth: F = K_t a [fx; fy] h, h = [sin, cos] . [dx, dy]."""
    s, c = np.sin(phi), np.cos(phi)
    fx = -setup.K_t * (c + setup.K_r * s)
    fy = setup.K_t * (s - setup.K_r * c)
    return np.array([[fx * s, fx * c], [fy * s, fy * c]])


def quad_mean(setup: MillingSetup, speed: float, t0: float, t1: float) -> np.ndarray:
    """Mean of the sum over teeth in cut, by adaptive quadrature with the window edges as breakpoints."""
    om = 2 * np.pi * speed / 60.0
    st, ex = setup.angles_rad()

    def total(t: float, i: int, j: int) -> float:
        out = 0.0
        for tooth in range(setup.teeth):
            phi = om * t + 2 * np.pi * tooth / setup.teeth
            if st <= np.mod(phi, 2 * np.pi) <= ex:
                out += force_matrix(phi, setup)[i, j]
        return out

    edges = []
    for tooth in range(setup.teeth):
        for edge in (st, ex):
            for rev in range(-2, 8):
                t = (edge + 2 * np.pi * rev - 2 * np.pi * tooth / setup.teeth) / om
                if t0 < t < t1:
                    edges.append(t)
    ts = np.unique([t0, *edges, t1])
    mean = np.zeros((2, 2))
    for i in range(2):
        for j in range(2):
            mean[i, j] = sum(scipy.integrate.quad(total, a, b, args=(i, j), epsabs=1e-12, epsrel=1e-12)[0]
                             for a, b in zip(ts[:-1], ts[1:], strict=True))
    return mean / (t1 - t0)


@pytest.mark.parametrize("setup", [
    MillingSetup(2, 6e8, 0.3, 0.5, "down"),
    MillingSetup(3, 2e8, 0.6, 0.2, "up"),
    MillingSetup(1, 1e8, 0.0, 1.0),
    MillingSetup(4, 1e8, 0.5, 1.0),  # slotting with 4 teeth: two in the cut at once
])
def test_milling_force_average_against_quadrature(setup: MillingSetup) -> None:
    speed = 6000.0
    rev = 60.0 / speed
    W = _milling_W(setup, speed, ("x", "y"))
    # steps across the entry and exit, one past one revolution (the angle wraps past 2 pi
    # inside it), ones in the second and one in the fifth revolution (W is periodic)
    # (short steps as in use: Gauss-Legendre on 6 points is exact to ~1e-7 only over a whole window)
    for t0, t1 in [(0.0, rev / 40), (0.3 * rev, 0.37 * rev), (0.48 * rev, 0.53 * rev), (0.97 * rev, 1.04 * rev),
                   (1.45 * rev, 1.5 * rev), (1.11 * rev, 1.14 * rev), (4.7 * rev, 4.76 * rev)]:
        ref = quad_mean(setup, speed, t0, t1)
        np.testing.assert_allclose(W(t0, t1), ref, rtol=1e-9, atol=1e-9 * setup.K_t)
    ref = quad_mean(setup, speed, 0.4 * rev, 0.45 * rev)
    np.testing.assert_allclose(_milling_W(setup, speed, ("y",))(0.4 * rev, 0.45 * rev), ref[1:, 1:],
                               rtol=1e-9, atol=1e-9 * setup.K_t)
    np.testing.assert_allclose(_milling_W(setup, speed, ("x",))(0.4 * rev, 0.45 * rev), ref[:1, :1],
                               rtol=1e-9, atol=1e-9 * setup.K_t)


def test_milling_stability_is_the_monodromy_of_the_averaged_force() -> None:
    """Assembly: tau = 60 / (N n), the model's two directions, the depth; the force average
    from the quadrature above."""
    sys = two_channel()
    setup = MillingSetup(2, 4e4, 0.3, 0.5, "down")
    speed, depth, m = 5000.0, 0.8, 24
    tau = 60.0 / (setup.teeth * speed)
    got = milling_stability(sys, setup, speed, depth, ("dx", "fx"), ("dy", "fy"), steps=m)
    sub = sys.select(["dx", "dy"], ["fx", "fy"])
    dt = tau / m
    means = {i: quad_mean(setup, speed, i * dt, (i + 1) * dt) for i in range(m)}
    mult = monodromy_multipliers(sub.A, sub.B, sub.C, lambda t0, t1: means[round(t0 / dt)], depth, tau, m)
    k = int(np.argmax(np.abs(mult)))
    assert got.steps == m
    assert got.spectral_radius == pytest.approx(abs(mult[k]), rel=1e-8)
    assert got.stable == (abs(mult[k]) < 1)
    free = np.max(np.abs(np.linalg.eigvals(scipy.linalg.expm(sub.A * tau))))
    assert abs(got.spectral_radius - free) > 1e-3  # the cutting force matters here


def test_delay_stability_json() -> None:
    r = DelayStability(False, 1.25, complex(0.5, -1.0), 77)
    assert r.to_dict() == {"stable": False, "spectral_radius": 1.25, "critical_multiplier": [0.5, -1.0], "steps": 77}
