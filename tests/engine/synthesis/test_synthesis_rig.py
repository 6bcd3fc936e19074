"""Every method on the published 4-state rig models (eq. 5.14, 5.20), and bmax vs hinf."""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.core.errors import InfeasibleError, NotConvergedError
from app.engine.stability.bmax import b_max
from app.engine.synthesis import from_model, synthesize
from tests.engine.synthesis.synthesis_cases import PUBLISHED, published_model


@pytest.mark.parametrize("key", PUBLISHED)
@pytest.mark.parametrize("method", ["hinf", "h2", "lqr", "mixed", "bmax"])
def test_every_method_gives_a_verified_stabilising_design(key: str, method: str) -> None:
    sys = published_model(key)
    r = synthesize(from_model(sys), method)
    assert r.verified and r.structure == "state_feedback"
    assert np.all(r.closed_loop_poles.real < 0)
    assert all(c.ok for c in r.checks)
    # the closed-loop cutting channel's b_max recomputed from the gain alone
    K = np.asarray(r.K)
    Acl = sys.A + sys.B[:, [0]] @ K @ np.linalg.inv(sys.C)
    from app.engine.core.statespace import StateSpace
    cl = StateSpace.from_arrays(Acl, sys.B[:, [1]], sys.C[[1], :], inputs=["w"], outputs=["y_t"])
    np.testing.assert_allclose(b_max(cl).b_max, r.metrics["b_max"], rtol=1e-9)


@pytest.mark.parametrize("key", PUBLISHED)
@pytest.mark.parametrize("effort", [1.0, 1.5])
def test_bmax_beats_hinf_under_the_same_effort_bound(key: str, effort: float) -> None:
    sys = published_model(key)
    p = from_model(sys)
    band = 2.0 * float(np.max(np.abs(np.linalg.eigvals(sys.A))))
    cons = {"max_control_hinf": effort, "max_natural_frequency_rad_s": band}
    h = synthesize(p, "hinf", constraints=cons)
    b = synthesize(p, "bmax", constraints=cons)
    base = b_max(sys, output="y_t", input="w").b_max
    assert b.metrics["b_max"] > h.metrics["b_max"]
    assert b.metrics["b_max"] > base
    for r in (h, b):
        assert r.metrics["peak_control_per_cutting_force"] <= effort * (1 + 1e-6)
        assert np.max(np.abs(r.closed_loop_poles)) <= band * (1 + 1e-6)
    # the certified bound holds for the final bmax gain
    assert b.bound <= b.metrics["b_max"] * (1 + 1e-6)


def test_min_damping_region_on_the_rig() -> None:
    p = from_model(published_model("eq_5_20_identified"))
    r = synthesize(p, "h2", constraints={"min_damping": 0.2})
    wn = np.abs(r.closed_loop_poles)
    assert np.min(-r.closed_loop_poles.real / wn) >= 0.2 - 1e-6
    assert r.metrics["tool_mode_zeta"] >= 0.2 - 1e-6


def test_scaling_is_what_makes_the_rig_lmis_solvable() -> None:
    """With scaling the rig's hinf design is verified, its achieved norm within the back-off
    of the LMI optimum; without it the LMI is either refused by the solver (NotConverged /
    Infeasible, naming the field) or answered with a result that is not verified or worse
    than the scaled design (on eq. 5.14: an 'optimal' optimum 3x too high, below which the
    controller then lands, so the solver's optimum is wrong)."""
    p = from_model(published_model("eq_5_14_fe_reduced"))
    scaled = synthesize(p, "hinf")
    assert scaled.verified and scaled.scaling == "modal" and all(c.ok for c in scaled.checks)
    assert scaled.optimum * (1 - 1e-3) <= scaled.achieved <= scaled.bound * (1 + 1e-6)
    assert scaled.bound <= scaled.optimum * (1 + 0.006)
    try:
        raw = synthesize(p, "hinf", scale=False, raise_unverified=False)
    except (NotConvergedError, InfeasibleError) as exc:
        assert exc.field in ("solver", "constraints") or str(exc.field).startswith("constraints.")
        return
    assert raw.scaling == "none"
    worse = raw.achieved > scaled.achieved * (1 + 1e-3)
    assert not raw.verified or worse, (raw.verified, raw.achieved, scaled.achieved)
    if not raw.verified:
        assert raw.reason and any(not c.ok for c in raw.checks)


@pytest.mark.parametrize("method", ["hinf", "h2", "mixed", "bmax"])
def test_output_feedback_from_the_displacements_only(method: str) -> None:
    """Measuring y_a, y_t only (no velocities) gives a full-order dynamic controller."""
    sys = published_model("eq_5_20_identified")
    p = from_model(sys, roles={"measured": ["y_a", "y_t"]})
    r = synthesize(p, method)
    assert r.verified and r.structure == "output_feedback" and r.controller.order == 4
    # closed loop of plant and controller assembled here from the returned matrices
    c = r.controller
    Bu, C2 = sys.B[:, [0]], sys.C[[0, 1], :]
    Acl = np.block([[sys.A + Bu @ c.Dk @ C2, Bu @ c.Ck], [c.Bk @ C2, c.Ak]])
    assert np.all(np.linalg.eigvals(Acl).real < 0)
    if method == "bmax":
        assert r.metrics["peak_control_per_cutting_force"] <= 1.0 + 1e-6
        assert r.achieved >= r.bound * (1 - 1e-6)
