"""Mutation-driven tests of app.engine.synthesis.bmax (docs/testing.md).

A one-mode plant (m = 1, k = 1e4, c = 2: 100 rad/s, 1 % damping) with the control force and
the cutting force at the mass and the displacement as the cutting output. The refined gain
is checked against a brute-force search over the two gains (stiffness and damping) under
the same effort bound, with b_max and the effort norm computed here (dense frequency scan,
SLICOT ab13dd); the fixed-gain certificate against its closed form: the positive-real
lemma with its own Lyapunov matrix is exact, so eta* = -2 min Re g and
b_cert = b_max / (1 + backoff).
"""

from __future__ import annotations

import math
from typing import Any

import control
import numpy as np
import pytest
import scipy.optimize

from app.engine.core.errors import InfeasibleError
from app.engine.synthesis import bmax
from app.engine.synthesis.plant import plant_from_arrays
from app.engine.synthesis.scaling import choose_scaling, identity_scaling

A0 = np.array([[0.0, 1.0], [-1e4, -2.0]])
B = np.array([[0.0], [1.0]])


def _plant(d11: float = 0.0, d12: float = 0.0) -> Any:
    # z = [x; 0.1 u], y = x (state measured); cutting channel: w -> x (+ d11 w + d12 u)
    C1 = np.array([[1.0, 0.0], [0.0, 0.0]])
    return plant_from_arrays(A0, B, B, C1, np.eye(2), D11=[[d11], [0.0]], D12=[[d12], [0.1]], cutting=(0, 0))


def _min_re(A: np.ndarray, b: np.ndarray, c: np.ndarray, d: float = 0.0) -> float:
    """min over omega > 0 of Re (c (j omega I - A)^-1 b + d): dense scan, then a bounded refinement."""
    n = A.shape[0]

    def re_many(w: np.ndarray) -> np.ndarray:
        M = 1j * w[:, None, None] * np.eye(n)[None] - A[None]
        x = np.linalg.solve(M, np.broadcast_to(b.astype(complex), (w.size,) + b.shape))
        return (c[None] @ x)[:, 0, 0].real + d

    lam = np.linalg.eigvals(A)
    w = np.unique(np.concatenate([np.geomspace(1e-1, 1e5, 6001),
                                  *[abs(p) * np.linspace(0.5, 2.0, 3001) for p in lam if abs(p) > 0]]))
    v = re_many(w)
    k = int(np.argmin(v))
    r = scipy.optimize.minimize_scalar(lambda x: float(re_many(np.array([x]))[0]),
                                       bounds=(w[max(k - 1, 0)], w[min(k + 1, w.size - 1)]), method="bounded",
                                       options={"xatol": 1e-10 * w[k]})
    return min(float(r.fun), float(v[k]))


def _effort(K: np.ndarray) -> float:
    Acl = A0 + B @ K
    return float(control.linfnorm(control.ss(Acl, B, K, np.zeros((1, 1))))[0])


def test_channel_eval_is_the_transfer_matrix() -> None:
    rng = np.random.default_rng(5)
    A = np.array([[-1.0, 20.0, 0.0], [-20.0, -1.0, 3.0], [0.0, 0.0, -7.0]])
    Bm, C, D = rng.standard_normal((3, 3)), rng.standard_normal((2, 3)), rng.standard_normal((2, 3))
    w = np.array([0.0, 0.5, 19.0, 20.0, 300.0])
    G = bmax._channel_eval(A, Bm, C, D, w)
    assert G.shape == (2, 3, 5)
    for k, om in enumerate(w):
        np.testing.assert_allclose(G[:, :, k], C @ np.linalg.solve(1j * om * np.eye(3) - A, Bm) + D, rtol=1e-12,
                                   atol=1e-13)


def test_grid_resolves_the_poles() -> None:
    lam = np.array([-1.0 + 100.0j, -1.0 - 100.0j, -5.0 + 0.0j])
    w = bmax._grid(lam)
    assert np.all(np.diff(w) > 0) and w[0] >= 0
    # a 1 %-damped resonance is resolved: points within its half-bandwidth on both sides
    near = w[np.abs(w - 100.0) <= 1.0]
    assert near.size >= 10 and near.min() < 100.0 < near.max()


@pytest.mark.parametrize("scaled", [True, False])
def test_certificate_is_b_max_over_one_plus_backoff(scaled: bool) -> None:
    p = _plant(d12=0.05)
    S = choose_scaling(p) if scaled else identity_scaling(p)
    K = np.array([[-3e3, -40.0]])
    backoff = 0.01
    b = bmax.certify_fixed_gain(p, S, K, backoff, "clarabel")
    # closed-loop cutting channel: x' = (A + B K) x + B w, z = (Cz + Dzu K) x
    Acl = A0 + B @ K
    c = np.array([[1.0, 0.0]]) + 0.05 * K
    want = -1.0 / (2.0 * _min_re(Acl, B, c)) / (1 + backoff)
    np.testing.assert_allclose(b, want, rtol=1e-5)
    # with no back-off the certificate is the b_max itself
    b0 = bmax.certify_fixed_gain(p, S, K, 0.0, "clarabel")
    np.testing.assert_allclose(b0, want * (1 + backoff), rtol=1e-5)


def test_certificate_with_feedthrough() -> None:
    # g = 0.001 w + x: min Re g = 0.001 + min Re g_x still negative (min Re g_x about -1 / (2 c omega) = -0.0025)
    p = _plant(d11=0.001)
    K = np.zeros((1, 2))
    want = -1.0 / (2.0 * _min_re(A0, B, np.array([[1.0, 0.0]]), 0.001))
    np.testing.assert_allclose(bmax.certify_fixed_gain(p, choose_scaling(p), K, 0.0, "clarabel"), want, rtol=1e-5)


def test_certificate_of_a_never_negative_channel_is_infinite() -> None:
    # Re g = 10 + Re g_x >= 10 - 0.0025 > 0 at every frequency: eta* < 0, no limit
    p = _plant(d11=10.0)
    assert bmax.certify_fixed_gain(p, choose_scaling(p), np.zeros((1, 2)), 0.0, "clarabel") == math.inf


def _brute_force(bound: float) -> float:
    """The largest b_max over u = k1 x + k2 v with effort <= bound, by a grid over (k1, k2).

    With k' = 1e4 - k1 and c' = 2 - k2: g = 1 / (k' - w^2 + j c' w) and the effort
    (k1 + j k2 w) g, both evaluated on a dense grid (vectorised)."""
    # the resonance (about 100 rad/s) amplifies the effort of a stiffness gain by 1 / (c' omega):
    # the feasible gains are small, the grid covers them finely
    w = np.unique(np.concatenate([np.geomspace(1e-1, 1e5, 4001), np.linspace(80.0, 125.0, 9001)]))
    best = 0.0
    for k1 in np.linspace(-400.0, 400.0, 81):
        for k2 in -np.linspace(0.2, 6.0, 59):
            kp, cp_ = 1e4 - k1, 2.0 - k2
            if kp <= 0 or cp_ <= 0:
                continue
            g = 1.0 / (kp - w * w + 1j * cp_ * w)
            if np.max(np.abs((k1 + 1j * k2 * w) * g)) > bound:
                continue
            best = max(best, -1.0 / (2.0 * float(np.min(g.real))))
    return best


def test_refined_gain_maximises_b_max_under_the_effort_bound() -> None:
    p = _plant()
    S = choose_scaling(p)
    bound = 0.5
    K, min_re = bmax.refine_state_gain(p, S, [np.zeros((1, 2)), np.array([[-1e5, 0.0]])], bound, None)
    assert K.shape == (1, 2)
    Acl = A0 + B @ K
    assert np.max(np.linalg.eigvals(Acl).real) < 0
    eff = _effort(K)
    assert eff <= bound * (1 - bmax.EFFORT_MARGIN) * (1 + 1e-6)
    # the returned min Re is the gain's (a grid estimate: within 1 % at a 1 %-wide resonance)
    true = _min_re(Acl, B, np.array([[1.0, 0.0]]))
    assert true - 1e-15 <= min_re <= true * (1 - 1e-2)
    b = -1.0 / (2.0 * true)
    b_open = -1.0 / (2.0 * _min_re(A0, B, np.array([[1.0, 0.0]])))
    assert b > 1.5 * b_open
    # close to a brute-force search with the same margin: the refinement is local (Nelder-Mead on a
    # grid estimate); here it stops 3.6 % below the brute-force optimum (398 at K = [-40, -1.9])
    assert b >= 0.95 * _brute_force(bound * (1 - bmax.EFFORT_MARGIN))
    # the effort bound is active at the optimum (more gain would help)
    assert eff >= 0.95 * bound * (1 - bmax.EFFORT_MARGIN)


def test_refinement_respects_a_gain_bound_and_a_pole_region() -> None:
    p = _plant()
    S = choose_scaling(p)
    gb = 2e3
    K, _ = bmax.refine_state_gain(p, S, [np.zeros((1, 2))], None, gb)
    assert np.linalg.norm(K, 2) <= gb * (1 - bmax.EFFORT_MARGIN) * (1 + 1e-9)
    # the bound is active: without it the gain grows far beyond
    assert np.linalg.norm(K, 2) >= 0.9 * gb * (1 - bmax.EFFORT_MARGIN)

    # a region penalty: every pole with Re <= -20 (the open loop has Re = -1)
    def region(poles: np.ndarray) -> float:
        return float(max(0.0, np.max(poles.real) + 20.0))

    K2, _ = bmax.refine_state_gain(p, S, [np.array([[0.0, -60.0]])], None, 5e3, region)
    assert np.max(np.linalg.eigvals(A0 + B @ K2).real) <= -20.0 * (1 - 1e-9)
    assert np.linalg.norm(K2, 2) <= 5e3


def test_the_best_start_is_refined() -> None:
    # a feasible start and an unstable one (+1e5 stiffness removed: negative stiffness)
    p = _plant()
    S = choose_scaling(p)
    good = np.array([[0.0, -1.5]])  # effort 1.5 / 3.5 < 0.5
    K, _ = bmax.refine_state_gain(p, S, [np.array([[2e4, 0.0]]), good], 0.5, None)
    assert np.max(np.linalg.eigvals(A0 + B @ K).real) < 0
    assert _effort(K) <= 0.5
    assert -1.0 / (2.0 * _min_re(A0 + B @ K, B, np.array([[1.0, 0.0]]))) > \
        -1.0 / (2.0 * _min_re(A0 + B @ good, B, np.array([[1.0, 0.0]])))


def test_no_feasible_gain_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    # a penalty on every gain: nothing is ever feasible (a short search suffices to show it)
    monkeypatch.setattr(bmax, "REFINE_MAX_EVAL", 30)
    p = _plant()
    with pytest.raises(InfeasibleError) as exc:
        bmax.refine_state_gain(p, choose_scaling(p), [np.zeros((1, 2))], 0.5, None, lambda poles: 1.0)
    assert exc.value.field == "constraints"
    assert "effort and pole-region" in exc.value.detail


def test_a_never_negative_channel_keeps_the_first_feasible_gain() -> None:
    # Re g > 0 everywhere for every small gain: the objective is flat (-30), the first feasible gain is kept
    p = _plant(d11=10.0)
    K0 = np.array([[0.0, -0.2]])  # effort 0.2 / 2.2 < 0.2
    K, min_re = bmax.refine_state_gain(p, choose_scaling(p), [K0], 0.2, None)
    np.testing.assert_allclose(K, K0, rtol=1e-12)
    np.testing.assert_allclose(min_re, _min_re(A0 + B @ K0, B, np.array([[1.0, 0.0]]), 10.0), rtol=1e-5)


def test_refined_channel_includes_the_control_feedthrough() -> None:
    # the cutting output sees u directly (Dzu = 0.002): g = (Cz + Dzu K) (sI - A - B K)^-1 B
    p = _plant(d12=0.002)
    K, min_re = bmax.refine_state_gain(p, choose_scaling(p), [np.zeros((1, 2))], 0.5, None)
    c = np.array([[1.0, 0.0]]) + 0.002 * K
    true = _min_re(A0 + B @ K, B, c)
    assert true - 1e-15 <= min_re <= true * (1 - 2e-2)
    # and not the channel with the feedthrough's sign reversed (11 % apart here)
    other = _min_re(A0 + B @ K, B, np.array([[1.0, 0.0]]) - 0.002 * K)
    assert abs(other - true) > 0.05 * abs(true)


def test_effort_and_gain_bounds_together() -> None:
    # a loose gain bound beside the effort bound: the effort bound still holds (the penalties add)
    p = _plant()
    K, _ = bmax.refine_state_gain(p, choose_scaling(p), [np.zeros((1, 2))], 0.5, 1e6)
    assert _effort(K) <= 0.5 * (1 - bmax.EFFORT_MARGIN) * (1 + 1e-6)
    assert np.linalg.norm(K, 2) <= 1e6


def test_a_slightly_positive_channel_stays_without_limit() -> None:
    # Re g >= 0.01 - 0.0025 > 0 at K = 0: a gain without a stability limit is better than any with one
    # (the objective is -30 there, below log of any |min Re|); without bounds nothing else limits the search
    p = _plant(d11=0.01)
    K, min_re = bmax.refine_state_gain(p, choose_scaling(p), [np.zeros((1, 2))], None, None)
    assert 0.0 <= min_re < 1.0
    assert _min_re(A0 + B @ K, B, np.array([[1.0, 0.0]]), 0.01) >= 0.0
