"""Scherer, Gahinet and Chilali (1997), Example 7, and cross-checks with python-control.

The H2 optimum of Example 7 is 7.748 (the paper's value, reproduced by python-control's
``scherer_etal_ex7_H2_h2syn.py``). For the H-infinity problem the reference is the
Riccati-based gamma iteration of SLICOT SB10AD (python-control's ``hinfsyn``), whose
controller's closed-loop norm is computed here independently.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

from app.engine.synthesis import synthesize
from app.engine.synthesis.verify import Controller, closed_loop, h2_norm, hinf_norm
from tests.engine.synthesis.synthesis_cases import random_plant, sgc_example7, to_control

SGC_H2_OPTIMUM = 7.748


def test_example7_h2_optimum_within_1_percent() -> None:
    r = synthesize(sgc_example7("h2"), "h2")
    assert r.verified and r.structure == "output_feedback"
    np.testing.assert_allclose(r.optimum, SGC_H2_OPTIMUM, rtol=1e-2)
    np.testing.assert_allclose(r.achieved, SGC_H2_OPTIMUM, rtol=1e-2)
    # the closed-loop H2 norm by python-control's Lyapunov-based norm, independently
    L = closed_loop(sgc_example7("h2"), r.controller)
    np.testing.assert_allclose(control.norm(control.ss(L.A, L.B, L.C, L.D), p=2), r.achieved, rtol=1e-8)


def test_example7_hinf_optimum_matches_riccati_gamma_iteration() -> None:
    p = sgc_example7("hinf")
    r = synthesize(p, "hinf")
    assert r.verified and r.structure == "output_feedback"
    K, _, gam, _ = control.hinfsyn(to_control(p), 1, 1)
    ref = hinf_norm(closed_loop(p, Controller(K.A, K.B, K.C, K.D)))[0]
    np.testing.assert_allclose(r.optimum, ref, rtol=1e-2)
    np.testing.assert_allclose(r.achieved, ref, rtol=1e-2)
    # the LMI optimum is a lower bound for every stabilising controller
    assert r.optimum <= ref * (1 + 1e-4)
    # our achieved value is independent of the solver: python-control's norm agrees
    L = closed_loop(p, r.controller)
    np.testing.assert_allclose(control.norm(control.ss(L.A, L.B, L.C, L.D), p="inf"), r.achieved, rtol=1e-6)


def test_example7_h2_cross_check_h2syn() -> None:
    p = sgc_example7("h2")
    K = control.h2syn(to_control(p), 1, 1)
    ref = h2_norm(closed_loop(p, Controller(K.A, K.B, K.C, K.D)))
    r = synthesize(p, "h2")
    np.testing.assert_allclose(r.achieved, ref, rtol=1e-2)


@pytest.mark.parametrize("seed", [101])
def test_output_feedback_hinf_agrees_with_hinfsyn_on_random_plants(seed: int) -> None:
    """Where the two disagree, the independently computed closed-loop norm decides."""
    rng = np.random.default_rng(seed)
    p = random_plant(rng, 4, 1, 1, 1, ny=1)
    r = synthesize(p, "hinf")
    K, _, gam, _ = control.hinfsyn(to_control(p), 1, 1)
    L = closed_loop(p, Controller(K.A, K.B, K.C, K.D))
    assert np.all(np.linalg.eigvals(L.A).real < 0), "hinfsyn's loop is unstable here: see docs"
    theirs = hinf_norm(L)[0]
    # both achieve (nearly) the optimum; neither may be better than the LMI lower bound
    assert theirs >= r.optimum * (1 - 1e-3)
    np.testing.assert_allclose(r.achieved, theirs, rtol=1e-2)


def test_hinfsyn_near_optimal_controller_can_destabilise() -> None:
    """A case python-control's hinfsyn gets wrong (docs/synthesis.md): at the gamma its
    iteration stops at, the Riccati solutions are nearly singular, the reconstructed
    controller has a pole near -2e10 and the closed loop has unstable poles. Our design on
    the same plant is verified stable with the LMI optimum achieved."""
    rng = np.random.default_rng(102)
    p = random_plant(rng, 4, 1, 1, 1, ny=1)
    K, _, gam, _ = control.hinfsyn(to_control(p), 1, 1)
    L = closed_loop(p, Controller(K.A, K.B, K.C, K.D))
    theirs_unstable = bool(np.any(np.linalg.eigvals(L.A).real >= 0))
    r = synthesize(p, "hinf")
    assert r.verified
    np.testing.assert_allclose(r.achieved, gam, rtol=1e-2)
    if not theirs_unstable:
        pytest.skip("this slycot build returned a stabilising controller here")
    assert theirs_unstable


@pytest.mark.parametrize("seed", range(3))
def test_output_feedback_h2_agrees_with_h2syn_on_random_plants(seed: int) -> None:
    rng = np.random.default_rng(200 + seed)
    p = random_plant(rng, 4, 1, 1, 1, ny=1)
    r = synthesize(p, "h2")
    K = control.h2syn(to_control(p), 1, 1)
    theirs = h2_norm(closed_loop(p, Controller(K.A, K.B, K.C, K.D)))
    np.testing.assert_allclose(r.achieved, theirs, rtol=1e-2)
    assert theirs >= r.optimum * (1 - 1e-3)


def test_scs_is_either_verified_or_refused() -> None:
    """SCS often stops at 'optimal_inaccurate' at these tolerances: that is refused, never passed on."""
    from app.engine.core.errors import NotConvergedError

    try:
        r = synthesize(sgc_example7("h2"), "h2", solver="scs")
    except NotConvergedError as exc:
        assert exc.field == "solver" and "optimal" in exc.detail
    else:
        assert r.verified and r.solver == "scs"
        np.testing.assert_allclose(r.achieved, SGC_H2_OPTIMUM, rtol=1e-2)
