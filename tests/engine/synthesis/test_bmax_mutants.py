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


# --- two control inputs: the gain bound is on the spectral norm ||K||_2 -----------------------------
# Two uncoupled modes, 100 and 300 rad/s, c = 2 each, one control force per mass (u1 on mass 1, u2 on
# mass 2), the cutting force on both (weight 3 on the second) and z = x1 + x2. The weight equalises
# the two resonances' -Re peaks (about beta / (2 c omega)) for equal added damping, so the best gain
# under ||K||_2 <= kappa damps both masses fully: K = diag-like, ||K||_2 = kappa, ||K||_F = sqrt(2) kappa.
_K1, _K2, _C0, _BETA = 1e4, 9e4, 2.0, 3.0
_A2 = np.array([[0.0, 1.0, 0.0, 0.0], [-_K1, -_C0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, -_K2, -_C0]])
_B1 = np.array([[0.0], [1.0], [0.0], [_BETA]])
_B2 = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
_CZ = np.array([[1.0, 0.0, 1.0, 0.0]])


def _two_mode_b_max(a1: float, a2: float) -> float:
    """b_max of the two-mode channel with velocity gains -a1 (mass 1) and -a2 (mass 2): modal closed form."""
    w = np.unique(np.concatenate([np.geomspace(1.0, 1e5, 8001), np.linspace(60.0, 400.0, 20001)]))
    g = 1.0 / (_K1 - w * w + 1j * (_C0 + a1) * w) + _BETA / (_K2 - w * w + 1j * (_C0 + a2) * w)
    return -1.0 / (2.0 * float(np.min(g.real)))


def test_two_inputs_gain_bound_is_the_spectral_norm() -> None:
    p = plant_from_arrays(_A2, _B1, _B2, _CZ, np.eye(4), cutting=(0, 0))
    kappa = 10.0
    K0 = np.zeros((2, 4))
    K0[0, 1] = K0[1, 3] = -kappa / 3
    K, min_re = bmax.refine_state_gain(p, choose_scaling(p), [K0], None, kappa)
    assert K.shape == (2, 4)
    km = kappa * (1 - bmax.EFFORT_MARGIN)
    # the spectral bound is kept and active ...
    s = float(np.linalg.norm(K, 2))
    assert s <= km * (1 + 1e-9)
    assert s >= 0.98 * km
    # ... and it is not the Frobenius norm: the gain uses both directions fully
    assert float(np.linalg.norm(K, "fro")) >= 1.2 * kappa
    Acl = _A2 + _B2 @ K
    assert np.max(np.linalg.eigvals(Acl).real) < 0
    true = _min_re(Acl, _B1, _CZ)
    assert true - 1e-15 <= min_re <= true * (1 - 2e-2)
    # brute force over the velocity gains (a1, a2) with ||diag||_2 = max(a1, a2) <= km (a lower bound of
    # the best gain under the spectral bound); under ||K||_F <= km the same family reaches about 0.8 of it
    grid = np.linspace(0.0, km, 21)
    brute = max(_two_mode_b_max(a1, a2) for a1 in grid for a2 in grid)
    frob = max(_two_mode_b_max(km * math.cos(t), km * math.sin(t)) for t in np.linspace(0.0, math.pi / 2, 46))
    assert frob < 0.85 * brute
    assert -1.0 / (2.0 * true) >= 0.95 * brute


# --- a pole region that is active at the optimum ---------------------------------------------------------


def test_an_active_pole_region_is_met_at_the_constrained_optimum() -> None:
    # poles no further left than Re = -10 (a bandwidth-like limit on the damping): with the gain bound
    # 2e3 alone the best gain damps heavily (Re about -40 and -300); with the region the damping gain
    # stays at k2 >= 2 - 2 * 10 = -18 and the rest of the gain bound goes into stiffness
    p = _plant()
    sigma, gb = 10.0, 2e3

    def region(poles: np.ndarray) -> float:
        return float(max(0.0, -sigma - np.min(poles.real)))

    K, _ = bmax.refine_state_gain(p, choose_scaling(p), [np.array([[0.0, -5.0]])], None, gb, region)
    Acl = A0 + B @ K
    assert np.min(np.linalg.eigvals(Acl).real) >= -sigma * (1 + 1e-9)
    assert np.max(np.linalg.eigvals(Acl).real) < 0
    km = gb * (1 - bmax.EFFORT_MARGIN)
    assert np.linalg.norm(K, 2) <= km * (1 + 1e-9)
    b = -1.0 / (2.0 * _min_re(Acl, B, np.array([[1.0, 0.0]])))
    # brute force over (k1, k2) in the region and the gain bound (g = 1 / (k' - w^2 + j c' w), poles of
    # s^2 + c' s + k': Re = -c' / 2 while underdamped)
    w = np.unique(np.concatenate([np.geomspace(1e-1, 1e5, 4001), np.linspace(60.0, 200.0, 14001)]))
    best = 0.0
    for k2 in np.linspace(-20.0, 0.0, 41):
        for k1 in -np.sqrt(max(km * km - k2 * k2, 0.0)) * np.linspace(0.0, 1.0, 41):
            kp, cp_ = 1e4 - k1, 2.0 - k2
            lam = np.roots([1.0, cp_, kp])
            if np.min(lam.real) < -sigma:
                continue
            g = 1.0 / (kp - w * w + 1j * cp_ * w)
            best = max(best, -1.0 / (2.0 * float(np.min(g.real))))
    assert b >= 0.97 * best
    # the region is active: the gain bound alone allows far more (heavily damped poles)
    assert np.min(np.linalg.eigvals(Acl).real) <= -0.95 * sigma


# --- a channel without a stability limit is never traded for one with a limit ----------------------


def test_a_limit_free_start_is_kept_beside_gains_with_a_limit() -> None:
    # Re g = 0.01 + Re g_x with the damping reduced to c' = 0.55 (k2 = +1.45): still positive everywhere
    # (min Re g_x about -1 / (2 c' omega) = -0.0091, no stability limit: b_max infinite); with c' = 0.4
    # (k2 = +1.6) there is a limit. Given both as starts, the limit-free one is the better and is kept.
    p = _plant(d11=0.01)
    free, limited = np.array([[0.0, 1.45]]), np.array([[0.0, 1.6]])
    c = np.array([[1.0, 0.0]])
    assert _min_re(A0 + B @ free, B, c, 0.01) > 0.0
    assert _min_re(A0 + B @ limited, B, c, 0.01) < 0.0
    for starts in ([free, limited], [limited, free]):
        K, min_re = bmax.refine_state_gain(p, choose_scaling(p), starts, None, None)
        assert min_re >= 0.0
        assert _min_re(A0 + B @ K, B, c, 0.01) >= 0.0


# --- the certificate does not depend on the units of the cutting channel ---------------------------


@pytest.mark.parametrize(("sw", "sz"), [(1e-4, 1.0), (1.0, 1e-4), (1e-3, 1e-3)])
def test_certificate_in_small_units(sw: float, sz: float) -> None:
    # the cutting force and output in other units: g = sw sz g0, b_max = b_max0 / (sw sz) exactly
    p = plant_from_arrays(A0, sw * B, B, sz * np.array([[1.0, 0.0]]), np.eye(2), cutting=(0, 0))
    K = np.array([[-3e3, -40.0]])
    Acl = A0 + B @ K
    want = -1.0 / (2.0 * _min_re(Acl, sw * B, sz * np.array([[1.0, 0.0]])))
    for S in (choose_scaling(p), identity_scaling(p)):
        np.testing.assert_allclose(bmax.certify_fixed_gain(p, S, K, 0.0, "clarabel"), want, rtol=1e-5)


# --- the local search: its budget and its start -------------------------------------------------------


def _spy_minimize(monkeypatch: pytest.MonkeyPatch) -> list[dict[str, Any]]:
    """Replace scipy.optimize.minimize by a spy that delegates and records x0, the keywords and the calls."""
    calls: list[dict[str, Any]] = []
    real = scipy.optimize.minimize

    def spy(fun: Any, x0: Any, **kw: Any) -> Any:
        rec: dict[str, Any] = {"x0": np.array(x0, dtype=float), "kw": kw, "nfev": 0}

        def counted(th: np.ndarray) -> float:
            rec["nfev"] += 1
            return float(fun(th))

        calls.append(rec)
        return real(counted, x0, **kw)

    monkeypatch.setattr(scipy.optimize, "minimize", spy)
    return calls


@pytest.mark.parametrize("budget", [40, 90])
def test_the_search_keeps_the_evaluation_budget(monkeypatch: pytest.MonkeyPatch, budget: int) -> None:
    calls = _spy_minimize(monkeypatch)
    monkeypatch.setattr(bmax, "REFINE_MAX_EVAL", budget)
    p = _plant()
    S = choose_scaling(p)
    K0 = np.array([[-20.0, -1.0]])  # effort about 1 / 3 < 0.5: feasible, far from the optimum
    bmax.refine_state_gain(p, S, [K0], 0.5, None)
    assert len(calls) == 1
    rec = calls[0]
    assert rec["kw"]["method"].lower() == "nelder-mead"
    assert rec["kw"]["options"]["maxfev"] == budget
    # the budget is used up (the search has not converged this early) and never exceeded
    assert budget - 3 <= rec["nfev"] <= budget
    # the search runs on the scaled gain: theta with K = Su theta Tinv (Scaling.state_gain_back), from the start
    np.testing.assert_allclose(S.state_gain_back(rec["x0"].reshape(1, 2)), K0, rtol=1e-12, atol=1e-12)



# --- the certificate is a lower bound ------------------------------------------------------------------


@pytest.mark.parametrize(("zeta", "d11", "scaled"), [(0.01, 0.0024, True), (1e-4, 0.0, True), (1e-4, 0.0, False)])
def test_certificate_never_exceeds_the_true_b_max(zeta: float, d11: float, scaled: bool) -> None:
    # b >= 1 / eta* is certified: the strict LMI (<< -1e-9 I) errs on the safe side, the certificate is
    # not above the true b_max (here 2e-6 to 5e-6 below it; elsewhere the solver's accuracy, about 5e-7,
    # can outweigh the margin: the back-off covers that). The channels: a 1 % mode with a feedthrough
    # that leaves min Re g at 3 % of its value without it, and a 0.01 % mode (b_max = 1 / (2 max(-Re g)))
    A = np.array([[0.0, 1.0], [-1e4, -200.0 * zeta]])
    p = plant_from_arrays(A, B, B, np.array([[1.0, 0.0]]), np.eye(2), D11=[[d11]], cutting=(0, 0))
    true = -1.0 / (2.0 * _min_re(A, B, np.array([[1.0, 0.0]]), d11))
    S = choose_scaling(p) if scaled else identity_scaling(p)
    b = bmax.certify_fixed_gain(p, S, np.zeros((1, 2)), 0.0, "clarabel")
    assert b <= true * (1 + 1e-7)  # 1e-7: the reference's own accuracy
    assert b >= true * (1 - 1e-4)


def test_an_undamped_loop_is_not_stable(monkeypatch: pytest.MonkeyPatch) -> None:
    # k2 = +2 cancels the damping: poles at +-100 j, not asymptotically stable (b_max 0, effort unbounded).
    # With a pole region that only an undamped loop (Re within 1e-10 of the axis, the eigenvalues' rounding
    # level is eps ||A|| = 2e-12) or an unstable one meets, no gain qualifies: refused, even from that start.
    monkeypatch.setattr(bmax, "REFINE_MAX_EVAL", 30)
    K0 = np.array([[0.0, 2.0]])
    lam = np.linalg.eigvals(A0 + B @ K0)
    assert np.max(np.abs(lam.real)) <= 1e-12

    def undamped_only(poles: np.ndarray) -> float:
        return 0.0 if np.max(poles.real) >= -1e-10 else 1.0

    p = _plant()
    with pytest.raises(InfeasibleError):
        bmax.refine_state_gain(p, choose_scaling(p), [K0], None, None, undamped_only)


@pytest.mark.parametrize("scaled", [True, False])
def test_certificate_of_the_two_mode_two_input_loop(scaled: bool) -> None:
    # four states, two inputs: the certificate of a fixed gain is the closed loop's b_max (dense scan)
    p = plant_from_arrays(_A2, _B1, _B2, _CZ, np.eye(4), cutting=(0, 0))
    K = np.array([[-50.0, -6.0, 0.0, 0.0], [0.0, 0.0, 100.0, -9.0]])
    S = choose_scaling(p) if scaled else identity_scaling(p)
    want = -1.0 / (2.0 * _min_re(_A2 + _B2 @ K, _B1, _CZ))
    np.testing.assert_allclose(bmax.certify_fixed_gain(p, S, K, 0.0, "clarabel"), want, rtol=1e-5)
