"""Semi-discretisation charts (app/engine/stability/semidiscretisation.py) pinned against the
documented construction computed here (issue 18, docs/testing.md): the monodromy matrix built
by hand as the full first-order map [x_0, y_-1, ..., y_-m] -> [x_m, y_m-1, ..., y_0] of
Insperger and Stepan (2004) with the step integrals in closed form (A_i^-1 (P - I), ...), its
reduced rows and columns, matrix exponentials against cos / sin and scipy, the step ladder by a
plain loop, the bracketing and bisection against a multiplier of known crossing, and the
refusals with their fields and messages.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from app.engine.core.errors import InvalidParameterError, NotConvergedError, UnstableModelError
from app.engine.core.statespace import StateSpace
from app.engine.stability import semidiscretisation as sd
from app.engine.stability.delay import single_mode
from app.engine.stability.milling import MillingSetup
from app.engine.stability.semidiscretisation import (
    STEP_LADDER,
    MillingChart,
    MillingPlant,
    _Batch,
    boundary_kind,
    depth_limits,
    expm_batch,
    milling_chart,
    milling_plant,
    spectral_radius,
    speed_grid,
    steps_for,
    zero_order_start,
)

# two uncoupled modes seen in x and y through a mixing of mode shapes: |pole| = omega_n exactly
W1, W2, Z1, Z2 = 2 * np.pi * 600.0, 2 * np.pi * 1500.0, 0.03, 0.05
SHAPES = np.array([[1.0, 0.4], [-0.3, 1.0]])  # rows x, y; columns the two modes (unit modal mass)


def two_dof(units: dict[str, str] | None = None, D: np.ndarray | None = None, w1: float = W1,
            w2: float = W2) -> StateSpace:
    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1.0
    A[2, 0], A[2, 2] = -(w1**2), -2 * Z1 * w1
    A[3, 1], A[3, 3] = -(w2**2), -2 * Z2 * w2
    B = np.vstack([np.zeros((2, 2)), SHAPES.T])  # modal forces from Fx, Fy
    C = np.hstack([SHAPES, np.zeros((2, 2))])
    return StateSpace.from_arrays(A, B, C, D, inputs=["Fx", "Fy"], outputs=["x", "y"], units=units)


# ---------------------------------------------------------------- milling_plant


def test_milling_plant_channels_frequencies_and_units() -> None:
    sys = two_dof({"length": "mm", "force": "N"})
    plant = milling_plant(sys, ("x", "Fx"), ("y", "Fy"))
    assert plant.directions == ("x", "y")
    assert (plant.n, plant.p) == (4, 2)
    np.testing.assert_array_equal(plant.A, sys.A)
    np.testing.assert_array_equal(plant.B, sys.B)
    np.testing.assert_array_equal(plant.C, sys.C)
    assert plant.length_unit == "mm"
    # |lambda| = omega_n for a damped mode: f_max is the higher natural frequency in Hz
    assert plant.f_max_hz == pytest.approx(1500.0, rel=1e-12)
    # the cut-off drops the modes above it from the step count
    assert milling_plant(sys, ("x", "Fx"), ("y", "Fy"), mode_cutoff_hz=1000.0).f_max_hz == pytest.approx(
        600.0, rel=1e-12)
    assert milling_plant(sys, ("x", "Fx"), ("y", "Fy"), mode_cutoff_hz=100.0).f_max_hz == 0.0
    # the y direction only: the channel y / Fy
    only_y = milling_plant(sys, None, ("y", "Fy"))
    assert only_y.directions == ("y",)
    np.testing.assert_array_equal(only_y.B, sys.B[:, 1:])
    np.testing.assert_array_equal(only_y.C, sys.C[1:])
    # the default unit is the metre
    assert milling_plant(two_dof(), ("x", "Fx")).length_unit == "m"


def test_milling_plant_refusals() -> None:
    A = np.array([[0.0, 1.0], [-1e6, 10.0]])  # negative damping: unstable
    bad = StateSpace.from_arrays(A, [[0.0], [1.0]], [[1.0, 0.0]], inputs=["F"], outputs=["x"])
    with pytest.raises(UnstableModelError, match=r"^a milling chart needs a stable model; 2 pole\(s\)") as exc:
        milling_plant(bad, ("x", "F"))
    assert exc.value.field == "model"
    D = np.array([[1e-9, 0.0], [0.0, 0.0]])
    with pytest.raises(InvalidParameterError,
                       match=r"^semi-discretisation needs strictly proper channels \(D = 0\)$") as exc2:
        milling_plant(two_dof(D=D), ("x", "Fx"), ("y", "Fy"))
    assert exc2.value.field == "model"


# ---------------------------------------------------------------- steps_for


def ladder_by_loop(want: int, max_steps: int) -> int:
    """The smallest ladder value (ladder cut at max_steps, max_steps added) >= want."""
    ladder = sorted({s for s in STEP_LADDER if s <= max_steps} | {max_steps})
    for s in ladder:
        if s >= want:
            return s
    return ladder[-1]


def plant_with(f_max_hz: float) -> MillingPlant:
    one = np.eye(1)
    return MillingPlant(-one, one, one, ("x",), "m", f_max_hz)


def test_steps_for_is_the_rounded_up_requirement() -> None:
    plant = plant_with(1000.0)
    # steps_per_vibration x tau x f_max: 47.5 -> 48; 1e-3 -> the minimum 40; huge -> the cap
    tau = np.array([47.5 / 24000.0, 1e-6, 31.0 / 24000.0, 1.0, 60.1 / 24000.0])
    got = steps_for(plant, tau)
    assert got.dtype == np.int64
    expected = [ladder_by_loop(max(40, math.ceil(24.0 * t * 1000.0)), 512) for t in tau]
    assert got.tolist() == expected == [48, 40, 40, 512, 64]
    # other settings: 10 steps per vibration, at least 21, at most 100 (not a ladder value)
    got = steps_for(plant, tau, steps_per_vibration=10.0, min_steps=21, max_steps=100)
    expected = [ladder_by_loop(max(21, math.ceil(10.0 * t * 1000.0)), 100) for t in tau]
    assert got.tolist() == expected == [24, 24, 24, 100, 28]
    assert steps_for(plant, 0.01, max_steps=448).tolist() == [256]  # 24 x 0.01 x 1000 = 240 -> 256
    assert steps_for(plant_with(0.0), [1e-3, 1.0]).tolist() == [40, 40]  # no mode: the minimum


# ---------------------------------------------------------------- expm_batch


def test_expm_batch_of_rotations_is_accurate_to_the_rounding_level() -> None:
    # exp([[0, w], [-w, 0]]) = [[cos w, sin w], [-sin w, cos w]]; Higham's scaling keeps the
    # error near ||A|| u (too many squarings multiply it)
    w = np.array([3.0, 10.0, 30.0, 0.2])
    M = np.zeros((w.size, 2, 2))
    M[:, 0, 1], M[:, 1, 0] = w, -w
    got = expm_batch(M)
    for g, wk in zip(got, w, strict=True):
        ref = np.array([[np.cos(wk), np.sin(wk)], [-np.sin(wk), np.cos(wk)]])
        assert np.abs(g - ref).max() <= 2.0 * max(wk, 1.0) * np.finfo(float).eps, wk


def test_expm_batch_keeps_the_stack_shape_and_handles_empty_and_zero() -> None:
    rng = np.random.default_rng(5)
    M = rng.normal(size=(2, 3, 3, 3)) * 4.0
    got = expm_batch(M)
    assert got.shape == M.shape
    for i in range(2):
        for j in range(3):
            np.testing.assert_allclose(got[i, j], scipy.linalg.expm(M[i, j]), rtol=1e-11, atol=1e-12)
    assert expm_batch(np.zeros((0, 3, 3))).shape == (0, 3, 3)
    np.testing.assert_allclose(expm_batch(np.zeros((2, 3, 3))), np.broadcast_to(np.eye(3), (2, 3, 3)), atol=1e-15)


# ---------------------------------------------------------------- boundary_kind


def test_boundary_kind_from_the_critical_multiplier() -> None:
    assert boundary_kind(complex(-1.3, 0.0)) == "flip"  # real mu < -1: period doubling
    assert boundary_kind(complex(1.3, 0.0)) == "fold"  # real mu > 1
    assert boundary_kind(complex(0.6, 0.9)) == "hopf"  # a complex pair
    assert boundary_kind(complex(-0.9, -0.6)) == "hopf"
    # "real" is relative: rounding-level imaginary parts of large multipliers are real
    assert boundary_kind(-100.0 * complex(1.0, 1e-9)) == "flip"
    assert boundary_kind(100.0 * complex(1.0, 1e-9)) == "fold"
    assert boundary_kind(complex(1.0, 1e-5)) == "hopf"
    assert boundary_kind(complex(-0.01, 1e-5)) == "hopf"


# ---------------------------------------------------------------- _Batch: the monodromy matrix


SLOW = two_dof(w1=6.0, w2=15.0)


def step_maps(A: np.ndarray, BW: np.ndarray, C: np.ndarray, depth: float, dt: float):
    """x_(i+1) = P x_i + Q0 y_(i-m) + Q1 y_(i-m+1) for one step of the first-order method.

    dx/dt = (A + a B W C) x - a B W y(t - tau), with y(t - tau) linear between y_(i-m) and
    y_(i-m+1): P = exp(A_i dt) and the step integrals as power series,
    int_0^dt exp(A_i (dt - s)) ds = sum A_i^k dt^(k+1) / (k+1)! and
    int_0^dt exp(A_i (dt - s)) s ds = sum A_i^k dt^(k+2) / (k+2)! (Insperger and Stepan 2004).
    """
    Ai = A + depth * BW @ C
    P = scipy.linalg.expm(Ai * dt)
    term = np.eye(A.shape[0])  # A_i^k dt^k / k!
    I0 = np.zeros_like(Ai)
    I1 = np.zeros_like(Ai)
    for k in range(120):
        I0 += term * dt / (k + 1)
        I1 += term * dt**2 / ((k + 1) * (k + 2))
        term = term @ Ai * (dt / (k + 1))
    G0 = -depth * I0 @ BW
    G1 = -depth * (I1 / dt) @ BW
    return P, G0 - G1, G1


def full_monodromy(A: np.ndarray, B: np.ndarray, C: np.ndarray, W: np.ndarray, depth: float, tau: float):
    """The map [x_0, y_-1, ..., y_-m] -> [x_m, y_(m-1), ..., y_0], every step by step_maps.

    Returns it with a function giving the rows/columns of x and of y_k (k < 0) in it.
    """
    n, p, m = A.shape[0], C.shape[0], W.shape[0]
    dim = n + p * m
    dt = tau / m
    # x_j and y_j as matrices acting on the initial vector
    y = {-k: np.zeros((p, dim)) for k in range(1, m + 1)}
    for k in range(1, m + 1):
        y[-k][:, n + p * (k - 1):n + p * k] = np.eye(p)
    x = np.zeros((n, dim))
    x[:, :n] = np.eye(n)
    y[0] = C @ x
    for i in range(m):
        P, Q0, Q1 = step_maps(A, B @ W[i], C, depth, dt)
        x = P @ x + Q0 @ y[i - m] + Q1 @ y[i - m + 1]
        y[i + 1] = C @ x
    phi = np.vstack([x] + [y[m - k] for k in range(1, m + 1)])

    def where(k: int | None) -> slice:
        return slice(0, n) if k is None else slice(n + p * (-k - 1), n + p * (-k))

    return phi, where


def reduced_reference(plant: MillingPlant, W: np.ndarray, depth: float, tau: float) -> np.ndarray:
    """The rows and columns of x and of the y_k the cutting steps use (k = i - m, i - m + 1 for
    a step i with W_i != 0, k != 0), in the order x, then k increasing."""
    m = W.shape[0]
    cut = [i for i in range(m) if np.any(W[i] != 0)]
    used = sorted({i - m for i in cut} | {i - m + 1 for i in cut} - {0})
    phi, where = full_monodromy(plant.A, plant.B, plant.C, W, depth, tau)
    idx = np.concatenate([np.arange(plant.n)] + [np.arange(where(k).start, where(k).stop) for k in used])
    return phi[np.ix_(idx, idx)], phi


def forces(m: int, cut: list[int], p: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    W = np.zeros((m, p, p))
    W[cut] = rng.normal(size=(len(cut), p, p)) * 40.0
    return W


@pytest.mark.parametrize(("m", "cut"), [
    (7, [0, 2, 3, 6]),      # the first and the last step cut: y_-m and y_0 = C x_0 are used
    (9, [3, 4, 5]),         # one cutting run between free runs of 3
    (6, [1, 2, 3, 4, 5]),   # free at the start only
    (5, [0, 1, 2, 3, 4]),   # slotting: every step cuts
])
def test_batch_monodromy_is_the_hand_built_map(m: int, cut: list[int]) -> None:
    # time in units where omega_n = 6 and 15: A dt of order 1 in every entry (with omega_n of
    # kHz, omega_n^2 dt >> 1 and the batched Pade's rounding, ~1e-10 of the norm, adds up)
    plant = milling_plant(SLOW, ("x", "Fx"), ("y", "Fy"))
    W = forces(m, cut, 2, seed=m)
    tau = np.array([2.0, 3.1, 0.7])
    depth = np.array([0.6, 0.25, 1.1])
    batch = _Batch(plant, W, tau)
    phi = batch.monodromy(depth)
    used = sorted({i - m for i in cut} | {i - m + 1 for i in cut} - {0})
    assert phi.shape == (3, 4 + 2 * len(used), 4 + 2 * len(used))
    assert batch.dim == phi.shape[1]
    rho, mu = batch.critical(depth)
    assert mu.dtype == np.complex128
    # only a W matters: forces 1e18 times smaller in other units give the same map
    tiny = _Batch(plant, W * 1e-18, tau).monodromy(depth * 1e18)
    for s in range(3):
        ref, full = reduced_reference(plant, W, depth[s], tau[s])
        np.testing.assert_allclose(phi[s], ref, rtol=1e-9, atol=1e-10 * np.abs(ref).max())
        np.testing.assert_allclose(tiny[s], ref, rtol=1e-9, atol=1e-10 * np.abs(ref).max())
        # the reduction keeps the nonzero multipliers: the dominant one is the full map's
        ev = np.linalg.eigvals(full)
        top = ev[np.argmax(np.abs(ev))]
        assert rho[s] == pytest.approx(abs(top), rel=1e-9)
        assert mu[s] == pytest.approx(top, rel=1e-8) or mu[s] == pytest.approx(np.conj(top), rel=1e-8)
        assert rho[s] == pytest.approx(abs(mu[s]), rel=1e-14)


def test_batch_single_direction_and_depth_zero_is_free_vibration() -> None:
    plant = milling_plant(SLOW, None, ("y", "Fy"))
    m = 8
    W = forces(m, [5, 6], 1, seed=1)
    tau = np.array([1.5, 2.5])
    batch = _Batch(plant, W, tau)
    for s in range(2):
        for a in (0.0, 0.8):
            ref, _ = reduced_reference(plant, W, a, tau[s])
            got = batch.monodromy(np.array([a, a]))[s]
            np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-10 * np.abs(ref).max())
    rho, _ = batch.critical(np.zeros(2))
    free = [np.abs(np.linalg.eigvals(scipy.linalg.expm(plant.A * t))).max() for t in tau]
    np.testing.assert_allclose(rho, free, rtol=1e-9)


# ---------------------------------------------------------------- depth_limits: bracketing and bisection


class KnownCrossing:
    """A stand-in for _Batch.critical: rho(a) = (a / a_c)^q with a_c and the multiplier's phase
    set per speed (found from the batch's delays, tau = 60 / (N n)), every call recorded."""

    def __init__(self, teeth: int, a_c: dict[float, float], phase: dict[float, complex], q: float = 1.0):
        self.teeth, self.a_c, self.phase, self.q = teeth, a_c, phase, q
        self.calls: list[tuple[np.ndarray, np.ndarray]] = []

    def speed(self, tau: float) -> float:
        speeds = list(self.a_c)
        return speeds[int(np.argmin([abs(60.0 / (self.teeth * s) - tau) for s in speeds]))]

    def __call__(self, batch: _Batch, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        speeds = [self.speed(t) for t in batch.tau]
        self.calls.append((np.array(speeds), np.array(depth, dtype=float)))
        rho = np.array([(d / self.a_c[s]) ** self.q for s, d in zip(speeds, depth, strict=True)])
        mu = rho * np.array([self.phase[s] for s in speeds])
        return rho, mu.astype(np.complex128)

    def trials(self, speed: float) -> list[float]:
        return [float(d[list(s).index(speed)]) for s, d in self.calls if speed in s]


def slow_plant() -> MillingPlant:
    # f_max = 10 Hz: at 50 to 400 rpm, 24 x tau x f_max spans the ladder from 40 to 64
    A = np.array([[0.0, 1.0], [-(20 * np.pi) ** 2, -2 * 0.02 * 20 * np.pi]])
    return MillingPlant(A, np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]), ("x",), "m", 10.0)


@pytest.fixture
def known(monkeypatch: pytest.MonkeyPatch) -> KnownCrossing:
    speeds = [40.0, 90.0, 200.0, 300.0, 350.0]
    a_c = {40.0: 2.2e-3, 90.0: 0.7e-3, 200.0: 5.0e-3, 300.0: 1.3e-3, 350.0: 3.9e-3}
    phase = {40.0: -1.0 + 0j, 90.0: np.exp(0.8j), 200.0: 1.0 + 0j, 300.0: np.exp(-2.1j), 350.0: -1.0 + 0j}
    fake = KnownCrossing(2, a_c, phase)
    monkeypatch.setattr(_Batch, "critical", lambda batch, depth: fake(batch, depth))
    monkeypatch.setattr(sd, "MAX_BATCH", 2)  # the speeds of one step count in batches of two
    assert sorted(a_c) == speeds
    return fake


def test_depth_limits_bracket_by_factor_then_narrow_to_the_tolerance(known: KnownCrossing) -> None:
    plant = slow_plant()
    speeds = np.array(list(known.a_c))
    setup = MillingSetup(2, 1e8, 0.3, 0.5, "down")
    a0 = np.array([1e-3, 1e-3, 1.2e-2, 2e-3, 1e-4])
    lim = depth_limits(plant, setup, speeds, start_depth=a0)
    np.testing.assert_array_equal(lim.spindle_speed_rpm, speeds)
    tau = 60.0 / (2 * speeds)
    expected_m = [ladder_by_loop(max(40, math.ceil(24.0 * t * 10.0)), 512) for t in tau]
    assert lim.steps_per_period.tolist() == expected_m
    assert len(set(expected_m)) >= 3  # several batches (and two with more than MAX_BATCH = 2 speeds)
    assert lim.evaluations == len(known.calls)  # every call of critical counted once
    for k, s in enumerate(speeds):
        a_c, trials = known.a_c[s], known.trials(s)
        # bracketing: a0 x 1.5^j while stable, a0 / 1.5^j while unstable, until the boundary is crossed
        up = a0[k] < a_c
        j = 0
        while (a0[k] * 1.5 ** (j if up else -j) < a_c) == up:
            j += 1
        bracket = [a0[k] * (1.5**i if up else 1.5**-i) for i in range(j + 1)]
        np.testing.assert_allclose(trials[:j + 1], bracket, rtol=1e-14)
        stable = [t for t in trials if t < a_c]
        unstable = [t for t in trials if t >= a_c]
        lo, hi = max(stable), min(unstable)
        assert lim.depth_limit[k] == lo  # the largest depth verified stable
        assert 0 < hi - lo <= 0.005 * hi
        assert lim.critical_multiplier[k] == pytest.approx(hi / a_c * known.phase[s], rel=1e-12)
        # each refinement lies inside the bracket then known, not closer than rtol / 4 to an end
        lo_k, hi_k = max(t for t in trials[:j + 1] if t < a_c), min(t for t in trials[:j + 1] if t >= a_c)
        for t in trials[j + 1:]:
            assert lo_k + 0.25 * 0.005 * hi_k * (1 - 1e-12) <= t <= hi_k - 0.25 * 0.005 * hi_k * (1 - 1e-12)
            if t < a_c:
                lo_k = t
            else:
                hi_k = t
    assert lim.critical_multiplier.dtype == np.complex128
    assert lim.boundary == ("flip", "hopf", "fold", "hopf", "flip")


def test_regula_falsi_hits_a_linear_crossing(known: KnownCrossing) -> None:
    # rho linear in a: the secant of the bracket [lo, hi] meets rho = 1 at a_c itself
    setup = MillingSetup(2, 1e8, 0.3, 0.5, "down")
    lim = depth_limits(slow_plant(), setup, [200.0], depth_rtol=0.01, start_depth=1e-3, steps=8)
    trials = known.trials(200.0)
    # 1, 1.5, 2.25, 3.375 (stable), 5.0625 (unstable) x 1e-3, then the secant root 5e-3
    np.testing.assert_allclose(trials[:5], [1e-3 * 1.5**i for i in range(5)], rtol=1e-14)
    assert trials[5] == pytest.approx(known.a_c[200.0], rel=1e-12)
    assert lim.steps_per_period.tolist() == [8]
    assert lim.evaluations == len(trials)
    assert 0 < known.a_c[200.0] - lim.depth_limit[0] <= 0.01 * known.a_c[200.0] * 1.0001


def test_a_radius_of_exactly_one_is_not_stable(monkeypatch: pytest.MonkeyPatch) -> None:
    # the limit is where rho reaches 1: a depth with rho = 1 is on the unstable side. rho = a:
    # from 0.5 by a factor 4 the bracket is [0.5, 2] and the secant lands on 1.0 exactly
    fake = KnownCrossing(2, {5000.0: 1.0}, {5000.0: -1.0 + 0j})
    monkeypatch.setattr(_Batch, "critical", lambda batch, depth: fake(batch, depth))
    setup = MillingSetup(2, 1e8, 0.3, 0.5, "down")
    lim = depth_limits(slow_plant(), setup, [5000.0], depth_rtol=0.01, start_depth=0.5, steps=4, factor=4.0)
    assert fake.trials(5000.0)[:3] == [0.5, 2.0, 1.0]
    assert lim.depth_limit[0] < 1.0 and lim.critical_multiplier[0] == -1.0
    # starting on the boundary: it is unstable, the next trial is below
    fake.calls.clear()
    depth_limits(slow_plant(), setup, [5000.0], depth_rtol=0.01, start_depth=1.0, steps=4, factor=4.0)
    assert fake.trials(5000.0)[:2] == [1.0, 0.25]


def test_curved_multiplier_converges_like_bisection(known: KnownCrossing) -> None:
    # rho = (a / a_c)^12: regula falsi alone creeps from the stable end (2 % of the width a
    # step, ~300 steps to 1e-3); the bisection steps halve the bracket: about 2 log2(w0 / (rtol a_c))
    known.q = 12.0
    setup = MillingSetup(2, 1e8, 0.3, 0.5, "down")
    lim = depth_limits(slow_plant(), setup, [90.0, 300.0], depth_rtol=1e-3, start_depth=[1e-4, 3e-2], steps=8,
                       factor=4.0)
    for k, s in enumerate((90.0, 300.0)):
        a_c = known.a_c[s]
        trials = known.trials(s)
        stable = [t for t in trials if (t / a_c) ** 12 < 1]
        unstable = [t for t in trials if (t / a_c) ** 12 >= 1]
        assert lim.depth_limit[k] == max(stable)
        assert 0 < min(unstable) - max(stable) <= 1e-3 * min(unstable)
        # bracketing by factor 4 from 1e-4 up / 3e-2 down
        n_bracket = next(i for i, t in enumerate(trials) if (t / a_c > 1) != (trials[0] / a_c > 1)) + 1
        # the refinements stay rtol / 4 inside the bracket known then (regula falsi creeps to lo)
        lo_k = max(t for t in trials[:n_bracket] if t < a_c)
        hi_k = min(t for t in trials[:n_bracket] if t >= a_c)
        for t in trials[n_bracket:]:
            assert lo_k + 0.25e-3 * hi_k * (1 - 1e-9) <= t <= hi_k - 0.25e-3 * hi_k * (1 - 1e-9), (s, t)
            lo_k, hi_k = (t, hi_k) if t < a_c else (lo_k, t)
        w0 = 3 * a_c  # a bracket [a, 4a] around a_c is at most 3 a_c wide
        assert len(trials) - n_bracket <= 2 * math.log2(w0 / (1e-3 * a_c)) + 4, (s, len(trials))


def test_a_jump_in_the_radius_is_bracketed_without_aiming_below_the_tolerance(known: KnownCrossing) -> None:
    # rho = (a / a_c)^400, nearly a jump: regula falsi aims at the stable end every time; the
    # points stay 2 % of the width and then rtol / 4 inside the bracket
    known.q = 400.0
    setup = MillingSetup(2, 1e8, 0.3, 0.5, "down")
    lim = depth_limits(slow_plant(), setup, [200.0], depth_rtol=0.01, start_depth=1e-3, steps=4, factor=3.0)
    a_c, trials = known.a_c[200.0], known.trials(200.0)
    assert trials[:3] == pytest.approx([1e-3, 3e-3, 9e-3], rel=1e-14)
    lo_k, hi_k = 3e-3, 9e-3
    for t in trials[3:]:
        assert lo_k + 0.25e-2 * hi_k * (1 - 1e-9) <= t <= hi_k - 0.25e-2 * hi_k * (1 - 1e-9), t
        assert lo_k + 0.02 * (hi_k - lo_k) * (1 - 1e-9) <= t <= hi_k - 0.02 * (hi_k - lo_k) * (1 - 1e-9), t
        lo_k, hi_k = (t, hi_k) if t < a_c else (lo_k, t)
    assert lim.depth_limit[0] == lo_k and 0 < hi_k - lo_k <= 0.01 * hi_k


def test_no_boundary_within_a_factor_1e12(monkeypatch: pytest.MonkeyPatch) -> None:
    setup = MillingSetup(2, 1e8, 0.3, 0.5, "down")
    for never in (np.inf, 1e-300):  # always stable: the depth grows; always unstable: it shrinks
        fake = KnownCrossing(2, {2500.0: 0.1, 5000.0: never}, {2500.0: -1.0 + 0j, 5000.0: -1.0 + 0j})
        monkeypatch.setattr(_Batch, "critical", lambda batch, depth, f=fake: f(batch, depth))
        with pytest.raises(NotConvergedError,
                           match=r"^no stability boundary found within a factor 1e12 of 0\.002 at 5000 rpm$") as exc:
            depth_limits(slow_plant(), setup, [2500.0, 5000.0], start_depth=[1.0, 2e-3], steps=4, factor=1e3)
        assert exc.value.field == "spindle_speed_rpm"
    # a boundary 1e11 above (below) the start is found: 1.5^62 = 8.3e10, 1.5^63 = 1.25e11
    for a_c in (1e11 * 2e-3, 1.2e-12 * 2e-3):
        fake = KnownCrossing(2, {5000.0: a_c}, {5000.0: -1.0 + 0j})
        monkeypatch.setattr(_Batch, "critical", lambda batch, depth, f=fake: f(batch, depth))
        lim = depth_limits(slow_plant(), setup, [5000.0], depth_rtol=0.5, start_depth=2e-3, steps=4)
        assert lim.depth_limit[0] < a_c <= lim.depth_limit[0] * 2.0 * 1.0000001


@pytest.mark.parametrize(("speeds", "kwargs", "field", "message"), [
    ([], {}, "spindle_speed_rpm", "^spindle speeds must be finite and > 0$"),
    ([5000.0, float("nan")], {}, "spindle_speed_rpm", "^spindle speeds must be finite and > 0$"),
    ([5000.0, float("inf")], {}, "spindle_speed_rpm", "^spindle speeds must be finite and > 0$"),
    ([0.0, 5000.0], {}, "spindle_speed_rpm", "^spindle speeds must be finite and > 0$"),
    ([5000.0], {"depth_rtol": 0.5000001}, "depth_rtol", r"^depth_rtol must be in \[1e-6, 0\.5\]$"),
    ([5000.0], {"depth_rtol": 0.99e-6}, "depth_rtol", r"^depth_rtol must be in \[1e-6, 0\.5\]$"),
    ([5000.0], {"steps": 1}, "steps", "^steps must be at least 2$"),
    ([5000.0], {"start_depth": 0.0}, "start_depth", "^start depths must be finite and > 0$"),
    ([5000.0, 6000.0], {"start_depth": [1e-3, float("nan")]}, "start_depth", "^start depths must be finite and > 0$"),
    ([5000.0], {"start_depth": float("inf")}, "start_depth", "^start depths must be finite and > 0$"),
])
def test_depth_limits_refusals(speeds, kwargs, field, message) -> None:  # noqa: ANN001
    setup = MillingSetup(2, 1e8, 0.3, 0.5, "down")
    with pytest.raises(InvalidParameterError, match=message) as exc:
        depth_limits(slow_plant(), setup, speeds, **kwargs)
    assert exc.value.field == field


def test_depth_limits_accepts_its_bounds(known: KnownCrossing) -> None:
    setup = MillingSetup(2, 1e8, 0.3, 0.5, "down")
    plant = slow_plant()
    # below 1 rpm, steps = 2, the tolerance bounds 1e-6 and 0.5, a start depth far below 1
    for kw in ({"depth_rtol": 1e-6}, {"depth_rtol": 0.5}, {"steps": 2}):
        lim = depth_limits(plant, setup, [40.0], start_depth=1e-3, **kw)
        rtol = kw.get("depth_rtol", 0.005)
        assert 0 < known.a_c[40.0] - lim.depth_limit[0] <= rtol * known.a_c[40.0] * 1.0001
    assert depth_limits(plant, setup, [0.5], start_depth=1e-3, steps=4).depth_limit[0] < known.a_c[40.0]
    # other steps per vibration and minimum: 10 x tau x 10 = 7.5 at 400 rpm -> at least 21 -> 24
    lim = depth_limits(plant, setup, [400.0], start_depth=1e-3, steps_per_vibration=10.0, min_steps=21)
    assert lim.steps_per_period.tolist() == [24]
    # an integer start depth is a depth like any other
    depth_limits(plant, setup, [300.0], start_depth=1, steps=4)
    trials = known.trials(300.0)
    j = math.ceil(math.log(1.0 / known.a_c[300.0]) / math.log(1.5))
    np.testing.assert_allclose(trials[:j + 1], [1.5**-i for i in range(j + 1)], rtol=1e-14)
    # the default start depth is 1 length unit: 1 / 1.5^j down to the boundary
    depth_limits(plant, setup, [90.0], steps=4)
    trials = known.trials(90.0)
    j = math.ceil(math.log(1.0 / known.a_c[90.0]) / math.log(1.5))
    np.testing.assert_allclose(trials[:j + 1], [1.5**-i for i in range(j + 1)], rtol=1e-14)


# ---------------------------------------------------------------- spectral_radius on a grid


def test_spectral_radius_grid_is_the_hand_built_map() -> None:
    # f_max = 10 Hz, 2 teeth: 24 x tau x 10 = 46.5 at 155 rpm (48; 25 would need 56), 42.4 at
    # 170 (48 both), 18 at 400 (the minimum 40; 41 would need 48)
    plant = slow_plant()
    setup = MillingSetup(2, 1e4, 0.3, 0.4, "up")
    speeds = np.array([155.0, 400.0, 170.0])
    depths = np.array([0.0, 0.05, 0.3])
    rho = spectral_radius(plant, setup, speeds, depths)
    assert rho.shape == (3, 3)
    for k, s in enumerate(speeds):
        tau = 30.0 / s
        m = ladder_by_loop(max(40, math.ceil(24.0 * tau * 10.0)), 512)
        W = sd.step_force_matrices(setup, m, ("x",))
        for j, a in enumerate(depths):
            _, full = reduced_reference(plant, W, a, tau)
            assert rho[k, j] == pytest.approx(np.abs(np.linalg.eigvals(full)).max(), rel=1e-8), (s, a)
    # with the steps given
    got = spectral_radius(plant, setup, [170.0], [0.3], steps=12)
    _, full = reduced_reference(plant, sd.step_force_matrices(setup, 12, ("x",)), 0.3, 30.0 / 170.0)
    assert got[0, 0] == pytest.approx(np.abs(np.linalg.eigvals(full)).max(), rel=1e-8)
    # other steps per vibration and minimum: 10 x tau x 10 = 7.5 -> at least 21 -> 24 steps
    got = spectral_radius(plant, setup, [400.0], [0.3], steps_per_vibration=10.0, min_steps=21)
    _, full = reduced_reference(plant, sd.step_force_matrices(setup, 24, ("x",)), 0.3, 30.0 / 400.0)
    assert got[0, 0] == pytest.approx(np.abs(np.linalg.eigvals(full)).max(), rel=1e-8)
    # depth 0 and below 1 length unit are valid; a negative or non-finite depth is not
    assert spectral_radius(plant, setup, 170.0, 0.0, steps=4).shape == (1, 1)
    for bad in ([-1e-9, 0.1], [0.1, float("nan")], [float("inf")]):
        with pytest.raises(InvalidParameterError, match="^depths must be finite and >= 0$") as exc:
            spectral_radius(plant, setup, [170.0], bad, steps=4)
        assert exc.value.field == "depths"


# ---------------------------------------------------------------- speed_grid


def test_speed_grid_endpoints_spacing_and_refusals() -> None:
    got = speed_grid((1000, 4000), 7)
    assert got.tolist() == [1000.0 + 500.0 * i for i in range(7)]
    assert speed_grid((0.5, 0.5), 1).tolist() == [0.5]  # one point; min = max; below 1 rpm
    assert speed_grid([300.0, 900.0], 2).tolist() == [300.0, 900.0]
    message = r"^spindle_speed_rpm must be \[min, max\] with 0 < min <= max$"
    for bad in ((0.0, 100.0), (-5.0, 100.0), (200.0, 100.0), (float("nan"), 100.0), (100.0, float("inf")),
                (float("-inf"), 100.0)):
        with pytest.raises(InvalidParameterError, match=message) as exc:
            speed_grid(bad, 10)
        assert exc.value.field == "spindle_speed_rpm"
    with pytest.raises(InvalidParameterError, match="^points must be at least 1$") as exc:
        speed_grid((100.0, 200.0), 0)
    assert exc.value.field == "points"


# ---------------------------------------------------------------- zero_order_start


class Lobes:
    def __init__(self, asymptote: float, speed: list[float], env: list[float]) -> None:
        self.asymptote, self.envelope_speed_rpm, self.envelope_b_lim = asymptote, tuple(speed), tuple(env)


def test_zero_order_start_interpolates_the_envelope(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple] = []
    answer: list = [Lobes(2.0, [100.0, 200.0, 300.0, 400.0], [5.0, float("inf"), 3.0, 2.5])]

    def fake(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        calls.append((args, kwargs))
        if isinstance(answer[0], Exception):
            raise answer[0]
        return answer[0]

    monkeypatch.setattr(sd, "milling_lobes", fake)
    sys, setup = object(), MillingSetup(2, 1e8, 0.3, 0.5, "down")
    xc, yc = ("x", "Fx"), ("y", "Fy")
    speeds = np.array([150.0, 120.0, 350.0, 400.0])
    start, asym = zero_order_start(sys, setup, xc, yc, speeds)  # type: ignore[arg-type]
    assert calls[-1] == ((sys, setup, xc, yc), {"spindle_speed_rpm": (120.0, 400.0), "envelope_points": 50})
    # the finite envelope (100, 5), (300, 3), (400, 2.5) interpolated, never below the asymptote
    np.testing.assert_allclose(start, [4.0 + 0.5, 4.8, 2.75, 2.5], rtol=1e-12)
    assert asym == 2.0
    answer[0] = Lobes(4.6, [100.0, 200.0, 300.0, 400.0], [5.0, float("inf"), 3.0, 2.5])
    start, _ = zero_order_start(sys, setup, xc, None, speeds)  # type: ignore[arg-type]
    np.testing.assert_allclose(start, [4.6, 4.8, 4.6, 4.6], rtol=1e-12)
    # many speeds: 4 envelope points per speed; one speed: a range +-0.1 % around it
    zero_order_start(sys, setup, xc, yc, np.linspace(100.0, 400.0, 13))  # type: ignore[arg-type]
    assert calls[-1][1]["envelope_points"] == 52
    zero_order_start(sys, setup, xc, yc, np.array([250.0, 250.0]))  # type: ignore[arg-type]
    lo, hi = calls[-1][1]["spindle_speed_rpm"]
    assert lo == pytest.approx(250.0 * 0.999, rel=1e-15) and hi == pytest.approx(250.0 * 1.001, rel=1e-15)
    zero_order_start(sys, setup, xc, yc, np.array([250.0, 250.0 * (1 + 2e-6)]))  # type: ignore[arg-type]
    assert calls[-1][1]["spindle_speed_rpm"] == (250.0, 250.0 * (1 + 2e-6))
    # fewer than two finite, positive envelope points: the asymptote everywhere
    answer[0] = Lobes(1.5, [100.0, 200.0, 300.0], [float("inf"), 0.0, 7.0])
    start, asym = zero_order_start(sys, setup, xc, yc, speeds)  # type: ignore[arg-type]
    assert start.tolist() == [1.5] * 4 and asym == 1.5
    answer[0] = Lobes(0.5, [100.0, 200.0], [0.7, 0.9])  # an asymptote below one length unit
    start, asym = zero_order_start(sys, setup, xc, yc, np.array([150.0]))  # type: ignore[arg-type]
    assert start.tolist() == [pytest.approx(0.8, rel=1e-14)] and asym == 0.5
    # no finite positive asymptote, or no lobes at all: no start
    for bad in (Lobes(float("inf"), [100.0, 200.0], [1.0, 2.0]), Lobes(0.0, [100.0, 200.0], [1.0, 2.0]),
                Lobes(float("nan"), [100.0, 200.0], [1.0, 2.0]), ValueError("no lobes"), ZeroDivisionError()):
        answer[0] = bad
        assert zero_order_start(sys, setup, xc, yc, speeds) == (None, None)  # type: ignore[arg-type]


# ---------------------------------------------------------------- milling_chart and its dict


def test_milling_chart_fields_grid_and_dict(monkeypatch: pytest.MonkeyPatch) -> None:
    speeds = [100.0, 150.0, 200.0, 250.0, 300.0]
    a_c = dict(zip(speeds, [2e-3, 5e-4, 1e-3, 3e-3, 8e-4], strict=True))
    phase = dict(zip(speeds, [-1.0 + 0j, np.exp(1j), 1.0 + 0j, np.exp(-0.5j), -1.0 + 0j], strict=True))
    fake = KnownCrossing(2, a_c, phase)
    monkeypatch.setattr(_Batch, "critical", lambda batch, depth: fake(batch, depth))
    sys = sd_single_mode()
    setup = MillingSetup(2, 1e8, 0.3, 0.5, "up")
    starts: list = []
    real_start = sd.zero_order_start

    def spy(*args):  # noqa: ANN002, ANN202
        starts.append((args, real_start(*args)))
        return starts[-1][1]

    monkeypatch.setattr(sd, "zero_order_start", spy)
    # the one mode as the normal (y) direction: the feed direction rigid
    chart = milling_chart(sys, setup, None, ("x", "F"), (100.0, 300.0), 5, 0.01, steps=6,
                          grid_depths=[0.0, 1e-3])
    assert starts[0][0][:4] == (sys, setup, None, ("x", "F"))
    np.testing.assert_array_equal(starts[0][0][4], speeds)
    start, asym = starts[0][1]
    assert chart.zero_order_asymptote == asym and asym > 0
    np.testing.assert_array_equal(chart.spindle_speed_rpm, speeds)
    assert chart.depth_unit == "mm"
    assert chart.steps_per_period.tolist() == [6] * 5
    assert chart.depth_rtol == 0.01 and type(chart.depth_rtol) is float
    for k, s in enumerate(speeds):
        trials = fake.trials(s)
        assert trials[0] == pytest.approx(start[k], rel=1e-14)  # bracketing from the zero-order start
        lo = max(t for t in trials if t < a_c[s])
        assert chart.depth_limit[k] == lo and a_c[s] - lo <= 0.01 * a_c[s] * 1.0001
        hi = min(t for t in trials if t >= a_c[s])
        assert chart.critical_multiplier[k] == pytest.approx(hi / a_c[s] * phase[s], rel=1e-12)
    assert chart.boundary == ("flip", "hopf", "fold", "hopf", "flip")
    assert chart.grid == {"depths": [0.0, 1e-3], "spectral_radius": [[0.0, 1e-3 / a_c[s]] for s in speeds]}
    d = chart.to_dict()
    assert d["spindle_speed_rpm"] == speeds and d["depth_limit"] == chart.depth_limit.tolist()
    assert d["depth_unit"] == "mm" and d["method"] == "semi-discretisation" and d["depth_rtol"] == 0.01
    assert d["boundary"] == list(chart.boundary) and d["steps_per_period"] == [6] * 5
    assert d["critical_multiplier"] == {"real": chart.critical_multiplier.real.tolist(),
                                        "imag": chart.critical_multiplier.imag.tolist()}
    assert d["zero_order_asymptote"] == asym and d["grid"] == chart.grid
    # the defaults: 100 speeds from 1000 to 10000 rpm, depth_rtol 0.005, steps from the modes, no grid
    fake2 = KnownCrossing(2, {float(s): 1e-3 for s in np.linspace(1000.0, 10000.0, 100)},
                          {float(s): -1.0 + 0j for s in np.linspace(1000.0, 10000.0, 100)})
    monkeypatch.setattr(_Batch, "critical", lambda batch, depth: fake2(batch, depth))
    chart = milling_chart(sys, setup, ("x", "F"))
    np.testing.assert_allclose(chart.spindle_speed_rpm, 1000.0 + 9000.0 / 99 * np.arange(100), rtol=1e-15)
    assert chart.spindle_speed_rpm.size == 100 and chart.depth_rtol == 0.005 and chart.grid is None
    assert chart.steps_per_period.tolist() == [40] * 100  # 24 x tau x 10 Hz < 40 at these speeds
    assert np.all(1e-3 - chart.depth_limit <= 0.005 * 1e-3 * 1.0001) and np.all(chart.depth_limit < 1e-3)
    assert "grid" not in chart.to_dict()
    assert MillingChart(np.array([1.0]), np.array([2.0]), "m", ("flip",), np.array([40]), np.array([-1.5 + 0j]),
                        0.1, None).to_dict()["zero_order_asymptote"] is None


def sd_single_mode() -> StateSpace:
    return single_mode(1.0, 20 * np.pi, 0.02, units={"length": "mm", "force": "N"})


def test_speeds_bracketed_at_different_paces_against_the_hand_built_map() -> None:
    # 10 % immersion (free flight between the cuts), two speeds started 1e4 apart: one speed's
    # bracket closes many steps before the other's, so the batch is evaluated on subsets
    plant = slow_plant()
    setup = MillingSetup(2, 1e4, 0.3, 0.1, "down")
    speeds = [155.0, 230.0]
    lim = depth_limits(plant, setup, speeds, depth_rtol=0.01, start_depth=[1.0, 1e-4], steps=12)
    W = sd.step_force_matrices(setup, 12, ("x",))
    assert np.any(np.all(W == 0, axis=(1, 2)))  # some steps are free flight
    for k, s in enumerate(speeds):
        lo = lim.depth_limit[k]
        rho = [np.abs(np.linalg.eigvals(reduced_reference(plant, W, a, 30.0 / s)[1])).max()
               for a in (lo, lo / (1 - 0.01))]
        assert rho[0] < 1.0 <= rho[1], (s, lo, rho)


def test_milling_chart_grid_uses_the_given_steps() -> None:
    # the grid's spectral radius at the chart's step count, against the hand-built map
    sys = sd_single_mode()
    setup = MillingSetup(2, 1e4, 0.3, 0.4, "up")
    chart = milling_chart(sys, setup, ("x", "F"), None, (170.0, 170.0), 1, 0.05, steps=6, grid_depths=[0.3])
    plant = milling_plant(sys, ("x", "F"))
    _, full = reduced_reference(plant, sd.step_force_matrices(setup, 6, ("x",)), 0.3, 30.0 / 170.0)
    assert chart.grid is not None
    assert chart.grid["spectral_radius"][0][0] == pytest.approx(np.abs(np.linalg.eigvals(full)).max(), rel=1e-8)
