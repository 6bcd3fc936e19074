"""State feedback: H-infinity on random plants, LQR against the Riccati equation, regions."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.engine.core.errors import InfeasibleError, NotConvergedError
from app.engine.synthesis import synthesize
from app.engine.synthesis.verify import closed_loop, hinf_norm
from tests.engine.synthesis.synthesis_cases import random_plant


@pytest.mark.parametrize("seed", range(6))
def test_hinf_state_feedback_achieves_lmi_gamma_within_1_percent(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 6))
    p = random_plant(rng, n, 2, 1 + seed % 2, 2, ny=None)
    r = synthesize(p, "hinf")
    assert r.verified and r.structure == "state_feedback"
    gamma_cl = hinf_norm(closed_loop(p, r.controller))[0]
    np.testing.assert_allclose(gamma_cl, r.optimum, rtol=1e-2)
    assert gamma_cl <= r.bound * (1 + 1e-6)


@pytest.mark.parametrize("seed", range(5))
def test_lqr_lmi_gain_matches_riccati(seed: int) -> None:
    rng = np.random.default_rng(50 + seed)
    n = int(rng.integers(2, 6))
    p = random_plant(rng, n, 1, 1 + seed % 2, 2, ny=None)
    r = synthesize(p, "lqr")
    K_lmi = np.array(r.extra["lqr"]["K_lmi"])
    # an independent Riccati solve (Q = C1'C1, R = D12'D12, N = C1'D12; u = -R^-1(B'P + N') x)
    Q, R, N = p.C1.T @ p.C1, p.D12.T @ p.D12, p.C1.T @ p.D12
    P = scipy.linalg.solve_continuous_are(p.A, p.B2, Q, R, s=N)
    K_ref = -np.linalg.solve(R, p.B2.T @ P + N.T)
    np.testing.assert_allclose(K_lmi, K_ref, rtol=1e-6, atol=1e-6 * np.abs(K_ref).max())
    np.testing.assert_allclose(r.K, K_ref, rtol=1e-12)


@pytest.mark.parametrize("constraint", [
    {"min_damping": 0.6}, {"min_decay_rate": 1.0}, {"max_natural_frequency_rad_s": 8.0},
])
def test_pole_regions_hold_for_hinf_and_h2(constraint: dict[str, float]) -> None:
    rng = np.random.default_rng(7)
    p = random_plant(rng, 4, 1, 1, 1, ny=None)
    for method in ("hinf", "h2"):
        r = synthesize(p, method, constraints=constraint)
        poles = r.closed_loop_poles
        wn = np.abs(poles)
        if "min_damping" in constraint:
            assert np.all(-poles.real / wn >= constraint["min_damping"] - 1e-6)
        if "min_decay_rate" in constraint:
            assert np.all(poles.real <= -constraint["min_decay_rate"] * (1 - 1e-6))
        if "max_natural_frequency_rad_s" in constraint:
            assert np.all(wn <= constraint["max_natural_frequency_rad_s"] * (1 + 1e-6))


def test_mixed_h2_under_hinf_bound() -> None:
    rng = np.random.default_rng(11)
    p = random_plant(rng, 4, 1, 1, 1, ny=None)
    h = synthesize(p, "hinf")
    h2 = synthesize(p, "h2")
    bound = 1.2 * h.optimum
    r = synthesize(p, "mixed", constraints={"max_hinf": bound})
    assert r.metrics["hinf"] <= bound * (1 + 1e-6)
    # H2 under a constraint cannot beat the unconstrained H2 optimum
    assert r.achieved >= h2.optimum * (1 - 1e-3)


@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), method=st.sampled_from(["hinf", "h2"]),
       zeta=st.one_of(st.none(), st.floats(0.05, 0.5)))
def test_property_verified_designs_are_stable_and_meet_their_regions(seed: int, method: str, zeta: float | None) -> None:
    rng = np.random.default_rng(seed)
    p = random_plant(rng, int(rng.integers(2, 5)), 1, 1, 1, ny=None)
    cons = {} if zeta is None else {"min_damping": zeta}
    try:
        r = synthesize(p, method, constraints=cons)
    except (InfeasibleError, NotConvergedError):
        return  # a refusal is allowed; an unverified success is not
    poles = np.linalg.eigvals(closed_loop(p, r.controller).A)
    assert r.verified and np.all(poles.real < 0)
    if zeta is not None:
        assert np.all(-poles.real / np.abs(poles) >= zeta - 1e-6)
