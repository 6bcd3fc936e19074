"""b_max behaviours no other test reaches: feedthrough, units, refusal boundaries, the
end-point minima, the verification and neighbour checks, the bracketing grid and its pruning.

Every expected value is computed here from a formula or a direct solve (issue 18).
"""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.core.errors import InvalidParameterError, NotConvergedError, UnstableModelError
from app.engine.core.frequency import direct_response
from app.engine.core.statespace import StateSpace
from app.engine.stability.bmax import (
    ChannelResponse,
    NoStabilityLimitError,
    _verify_minimum,
    b_max,
    check_stable,
    cutting_coefficient_to_model_units,
    omega_grid,
)


def mode(m: float, wn: float, zeta: float, d: float = 0.0, units: dict[str, str] | None = None) -> StateSpace:
    """x'' + 2 zeta wn x' + wn^2 x = w / m, y = x + d w."""
    return StateSpace.from_arrays([[0.0, 1.0], [-wn**2, -2 * zeta * wn]], [[0.0], [1.0 / m]], [[1.0, 0.0]],
                                  [[d]], inputs=["w"], outputs=["y_t"], units=units or {})


def tlusty_min_re(m: float, wn: float, zeta: float) -> float:
    """min Re of 1/(m s^2 + c s + k): -1 / (4 k zeta (1 + zeta))."""
    return -1.0 / (4.0 * m * wn**2 * zeta * (1.0 + zeta))


# -- feedthrough ---------------------------------------------------------------------------

@pytest.mark.parametrize("d", [2e-7, -2e-7])
def test_feedthrough_shifts_the_real_part_by_d(d: float) -> None:
    m, wn, zeta = 2.0, 300.0, 0.02
    res = b_max(mode(m, wn, zeta, d))
    # Re G = Re G_mode + d: the minimum moves by exactly d, at the same frequency
    expected = -1.0 / (2.0 * (tlusty_min_re(m, wn, zeta) + d))
    assert res.b_max == pytest.approx(expected, rel=1e-9)
    assert res.chatter_frequency_rad_s == pytest.approx(wn * np.sqrt(1 + 2 * zeta), rel=1e-8)
    # hand-written response at the chatter frequency, D included
    s = 1j * res.chatter_frequency_rad_s
    g = 1.0 / (m * (s**2 + 2 * zeta * wn * s + wn**2)) + d
    assert res.min_real_part == pytest.approx(g.real, rel=1e-9)


def test_negative_feedthrough_below_every_finite_minimum_is_not_attained() -> None:
    # G = d + 1/(s + 1): Re G = d + 1/(1 + w^2) falls monotonically towards d < 0
    sys = StateSpace.from_arrays([[-1.0]], [[1.0]], [[1.0]], [[-0.5]], inputs=["w"], outputs=["y_t"])
    with pytest.raises(NoStabilityLimitError, match="infinity") as exc:
        b_max(sys)
    assert exc.value.field == "output"


def test_minimum_at_zero_frequency() -> None:
    # G = -1/(s + 2): Re G = -2 / (4 + w^2), most negative at w = 0 (= -1/2)
    sys = StateSpace.from_arrays([[-2.0]], [[1.0]], [[-1.0]], inputs=["w"], outputs=["y_t"])
    res = b_max(sys)
    assert res.chatter_frequency_rad_s == 0.0
    assert res.min_real_part == pytest.approx(-0.5, rel=1e-12)
    assert res.b_max == pytest.approx(1.0, rel=1e-12)


# -- the stability check ---------------------------------------------------------------------

@pytest.mark.parametrize("real_part", [0.5, 1e-9, 0.0])
def test_unstable_or_marginal_poles_are_caught(real_part: float) -> None:
    wn = 100.0
    A = [[real_part, wn], [-wn, real_part]]
    sys = StateSpace.from_arrays(A, [[0.0], [1.0]], [[1.0, 0.0]], inputs=["w"], outputs=["y_t"])
    with pytest.raises(UnstableModelError, match="non-negative real part"):
        check_stable(sys)
    with pytest.raises(UnstableModelError):
        b_max(sys)


def test_slightly_stable_poles_pass_the_check() -> None:
    poles = check_stable(mode(1.0, 100.0, 1e-6))
    np.testing.assert_allclose(np.sort(poles.real), [-1e-4, -1e-4], rtol=1e-9)


# -- units of the cutting coefficient ----------------------------------------------------------

@pytest.mark.parametrize(("units", "expected"), [
    ({"force": "N", "length": "mm"}, 2000.0),          # N/mm^2 itself
    ({"force": "N", "length": "m"}, 2000.0 * 1e6),     # 1 mm^2 = 1e-6 m^2
    ({"force": "kN", "length": "mm"}, 2.0),            # 1 kN = 1000 N
    ({"force": "kN", "length": "m"}, 2000.0 * 1e6 / 1e3),
    ({"force": "N", "length": "um"}, 2000.0 * 1e-6),   # 1 mm^2 = 1e6 um^2
])
def test_cutting_coefficient_conversion(units: dict[str, str], expected: float) -> None:
    assert cutting_coefficient_to_model_units(2000.0, units) == pytest.approx(expected, rel=1e-12)


def test_depth_limit_is_the_same_physical_depth_in_kN_mm_and_N_m() -> None:
    m, wn, zeta = 0.5, 800.0, 0.03  # kg, rad/s: G in m/N
    si = b_max(mode(m, wn, zeta, units={"force": "N", "length": "m"}),
               cutting_coefficient=cutting_coefficient_to_model_units(1500.0, {"force": "N", "length": "m"}))
    # the same structure in mm per kN: G_mm/kN = G_m/N * 1e3 mm/m * 1e3 N/kN
    mk = StateSpace.from_arrays([[0.0, 1.0], [-wn**2, -2 * zeta * wn]], [[0.0], [1e6 / m]], [[1.0, 0.0]],
                                inputs=["w"], outputs=["y_t"], units={"force": "kN", "length": "mm"})
    kmm = b_max(mk, cutting_coefficient=cutting_coefficient_to_model_units(1500.0, {"force": "kN", "length": "mm"}))
    assert si.b_max_unit == "N/m" and kmm.b_max_unit == "kN/mm"
    assert kmm.b_max == pytest.approx(si.b_max * 1e-3 / 1e3, rel=1e-9)  # N/m -> kN/mm
    assert si.depth_limit_unit == "m" and kmm.depth_limit_unit == "mm"
    assert kmm.depth_limit == pytest.approx(si.depth_limit * 1e3, rel=1e-9)
    # depth = b_max / K_f, with K_f = 1500 N/mm^2 = 1.5e9 N/m^2
    assert si.depth_limit == pytest.approx(si.b_max / 1.5e9, rel=1e-12)


@pytest.mark.parametrize("kf", [0.0, -1.0])
def test_zero_or_negative_cutting_coefficient_is_refused(kf: float) -> None:
    with pytest.raises(InvalidParameterError, match="> 0") as exc:
        b_max(mode(1.0, 100.0, 0.05), cutting_coefficient=kf)
    assert exc.value.field == "cutting_coefficient"


def test_smallest_positive_cutting_coefficient_is_accepted() -> None:
    res = b_max(mode(1.0, 100.0, 0.05), cutting_coefficient=1e-300)
    assert res.depth_limit == pytest.approx(res.b_max / 1e-300, rel=1e-12)


# -- verification and neighbour checks ------------------------------------------------------

def test_verification_rejects_a_minimum_that_the_direct_solve_contradicts() -> None:
    sys = mode(1.0, 500.0, 0.01)
    res = b_max(sys)
    resp = ChannelResponse(sys.select(["y_t"], ["w"]))
    w_c = res.chatter_frequency_rad_s
    assert _verify_minimum(sys, resp, w_c, res.min_real_part) < 1e-8
    with pytest.raises(NotConvergedError, match="direct solve"):
        _verify_minimum(sys, resp, w_c, res.min_real_part * (1 + 1e-6))


def test_neighbour_check_rejects_a_point_that_is_not_a_minimum() -> None:
    sys = mode(1.0, 500.0, 0.01)
    res = b_max(sys)
    resp = ChannelResponse(sys.select(["y_t"], ["w"]))
    w_off = res.chatter_frequency_rad_s * 1.001  # on the rising flank
    re_off = float(direct_response(resp.sys, 1j * w_off)[0, 0].real)
    with pytest.raises(NotConvergedError, match="below the refined minimum"):
        _verify_minimum(sys, resp, w_off, re_off)


def test_modal_form_that_fails_its_spot_check_is_not_used(monkeypatch: pytest.MonkeyPatch) -> None:
    import app.engine.stability.bmax as bm

    sys = mode(1.0, 500.0, 0.01)
    assert ChannelResponse(sys).ev.method == "modal"
    monkeypatch.setattr(bm, "MODAL_CHECK_RTOL", -1.0)  # every spot check now fails
    resp = ChannelResponse(sys)
    assert resp.ev.method == "schur"
    # and the Schur path gives the same b_max
    assert b_max(sys).b_max == pytest.approx(2 * 500.0**2 * 0.01 * 1.01, rel=1e-9)


# -- the bracketing grid and its pruning ----------------------------------------------------

def test_grid_resolves_every_mode_and_spans_the_band() -> None:
    poles = np.array([-0.5 + 500j, -0.5 - 500j, -30 + 2000j, -30 - 2000j, -7.0])
    w = omega_grid(poles)
    assert w[0] == 0.0 and np.all(np.diff(w) > 0)
    assert w[1] == pytest.approx(7.0 * 1e-3, rel=1e-12)  # 1e-3 of the smallest |pole|
    assert w[-1] == pytest.approx(abs(poles[2]) * 1e2, rel=1e-12)  # 1e2 of the largest
    for lam in poles[poles.imag > 0]:
        sigma, c = -lam.real, abs(lam)
        near = w[(w > c - 60 * sigma * 1.0001) & (w < c + 60 * sigma * 1.0001)]
        assert near.min() <= c - 59.9 * sigma and near.max() >= c + 59.9 * sigma
        # the finest spacing at the centre is below half the half-bandwidth
        inner = near[np.abs(near - c) < 2 * sigma]
        assert np.max(np.diff(inner)) < 0.5 * sigma


def two_modes(ratio: float) -> StateSpace:
    """Two well-separated modes whose Re minima are -1 and about -ratio (times a scale)."""
    z1, z2, w1, w2 = 0.02, 0.02, 100.0, 1000.0
    k1 = 1.0 / (4 * z1 * (1 + z1))  # min Re of mode 1 = -1
    k2 = 1.0 / (4 * z2 * (1 + z2) * ratio)
    A = np.zeros((4, 4))
    A[0, 1] = A[2, 3] = 1.0
    A[1, 0], A[1, 1] = -w1**2, -2 * z1 * w1
    A[3, 2], A[3, 3] = -w2**2, -2 * z2 * w2
    B = [[0.0], [w1**2 / k1], [0.0], [w2**2 / k2]]
    return StateSpace.from_arrays(A, B, [[1.0, 0.0, 1.0, 0.0]], inputs=["w"], outputs=["y_t"])


def brute_force_min(sys: StateSpace) -> tuple[float, float]:
    w = np.linspace(1.0, 3000.0, 300_001)
    n = sys.n_states
    re = np.array([np.linalg.solve(1j * x * np.eye(n) - sys.A, sys.B)[:, 0] @ sys.C[0] for x in w[::50]]).real
    k = int(np.argmin(re))
    return float(w[::50][k]), float(re[k])


def test_secondary_minimum_within_half_of_the_global_is_refined() -> None:
    res = b_max(two_modes(0.6))
    # omega = 0 is listed too: Re G rises from zero frequency (a boundary minimum)
    assert res.local_minima_rad_s[0] == 0.0
    interior = [w for w in res.local_minima_rad_s if w > 0]
    assert len(interior) == 2
    assert interior[1] == pytest.approx(1000.0 * np.sqrt(1.04), rel=2e-3)


def test_secondary_minimum_far_above_the_global_is_pruned() -> None:
    res = b_max(two_modes(0.3))
    interior = [w for w in res.local_minima_rad_s if w > 0]
    assert len(interior) == 1
    assert interior[0] == pytest.approx(100.0 * np.sqrt(1.04), rel=2e-3)


@pytest.mark.parametrize("ratio", [0.98, 1.02])
def test_nearly_equal_minima_pick_the_global_one(ratio: float) -> None:
    sys = two_modes(ratio)
    res = b_max(sys)
    w_bf, re_bf = brute_force_min(sys)
    # the brute-force grid (step 0.5 rad/s) lands within its step of the true minimum
    assert res.chatter_frequency_rad_s == pytest.approx(w_bf, abs=0.5)
    assert res.min_real_part <= re_bf + 1e-12
    assert res.min_real_part == pytest.approx(re_bf, rel=1e-4)
