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

from app.engine.core.errors import InvalidParameterError, UnstableModelError
from app.engine.core.statespace import StateSpace
from app.engine.stability.semidiscretisation import (
    STEP_LADDER,
    MillingPlant,
    _Batch,
    boundary_kind,
    expm_batch,
    milling_plant,
    steps_for,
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
    for s in range(3):
        ref, full = reduced_reference(plant, W, depth[s], tau[s])
        np.testing.assert_allclose(phi[s], ref, rtol=1e-9, atol=1e-10 * np.abs(ref).max())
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
