"""``nonlinearity`` (app/engine/diagnose/nonlinear.py): a mode's pole per excitation level.

The added response is checked against the modal sum written out here (``R / (s - p) + conj(R) /
(s - conj p)`` with ``p = -zeta omega + j omega sqrt(1 - zeta^2)``), the trend against the
least-squares slope of a straight line (numpy.polyfit), its standard deviation against the
variance of a linear combination computed by hand.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from app.engine.diagnose import nonlinear
from app.engine.diagnose.base import KINDS, Effect
from tests.engine.diagnose._flat import flat

OMEGA = np.geomspace(100.0, 1000.0, 30)
R = 3.0 - 40.0j
W0 = 300.0


def two_level_shared():
    sh = flat(OMEGA)
    n = OMEGA.size
    level = np.tile(np.r_[np.zeros(n // 2, int), np.ones(n - n // 2, int)], 4)
    return dataclasses.replace(sh, level_idx=level, levels=(0.5, 2.0))


def upper_pole(w: float, z: float) -> complex:
    return complex(-z * w, w * np.sqrt(1 - z * z))


def mode(s: np.ndarray, p: complex) -> np.ndarray:
    return R / (s - p) + np.conj(R) / (s - np.conj(p))


def effect(theta, levels=(0.5, 2.0)) -> Effect:
    data = {"Rpt": R, "lam": upper_pole(W0, 0.02), "omega_model_rad_s": W0, "levels": list(levels),
            "mode_name": "first bending"}
    return Effect("nonlinearity", {"mode_index": 1}, tuple(theta), data)


def test_components_swap_the_model_mode_for_each_levels_mode() -> None:
    sh = two_level_shared()
    th = np.array([310.0, 0.03, 280.0, 0.08])
    c = KINDS["nonlinearity"].components(effect(th), th, sh)
    p = np.where(sh.level_idx == 0, 0, 1)
    want = np.empty(sh.n, complex)
    for k in (0, 1):
        m = p == k
        want[m] = mode(sh.s[m], upper_pole(th[2 * k], th[2 * k + 1])) - mode(sh.s[m], upper_pole(W0, 0.02))
    np.testing.assert_allclose(c.add, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    assert c.in_mult is None and c.out_mult is None


def test_bounds_per_level() -> None:
    lo, hi = KINDS["nonlinearity"].bounds(effect([W0, 0.02, W0, 0.02]), two_level_shared())
    np.testing.assert_allclose(lo, [90.0, 1e-5, 90.0, 1e-5], rtol=1e-15)
    np.testing.assert_allclose(hi, [900.0, 0.95, 900.0, 0.95], rtol=1e-15)


def test_trend_of_a_frequency_falling_with_level() -> None:
    lv = np.array([1.0, 2.0, 4.0])
    w = np.array([300.0, 296.0, 289.0])
    z = np.array([0.02, 0.0201, 0.0199])
    q, slope = nonlinear._trend(lv, w, z)
    assert q == "omega_rad_s" and slope == pytest.approx(np.polyfit(lv, w, 1)[0], rel=1e-12)
    p = KINDS["nonlinearity"].parameters(effect(np.column_stack([w, z]).ravel(), lv), np.column_stack([w, z]).ravel())
    assert p["quantity"] == "omega_rad_s" and p["trend"] == "decreasing"
    assert p["slope_per_unit_level"] == pytest.approx(np.polyfit(lv, w, 1)[0], rel=1e-12)
    assert p["mode_index"] == 1 and p["mode"] == "first bending" and p["omega_model_rad_s"] == W0
    assert p["per_level"] == [{"excitation_level": 1.0, "omega_rad_s": 300.0, "zeta": 0.02},
                              {"excitation_level": 2.0, "omega_rad_s": 296.0, "zeta": 0.0201},
                              {"excitation_level": 4.0, "omega_rad_s": 289.0, "zeta": 0.0199}]


@pytest.mark.parametrize(("zfac", "quantity"), [(11.0, "zeta"), (9.0, "omega_rad_s")])
def test_damping_wins_only_when_it_moves_ten_times_more(zfac: float, quantity: str) -> None:
    """Relative change over the levels: omega 1 %; zeta zfac %."""
    lv = np.array([0.0, 1.0])
    w = np.array([1.0 - 0.005, 1.0 + 0.005]) * 300.0  # relative change 1 %
    z = np.array([1.0 + 0.005 * zfac, 1.0 - 0.005 * zfac]) * 0.02  # relative change zfac %, falling
    q, slope = nonlinear._trend(lv, w, z)
    assert q == quantity
    want = np.polyfit(lv, z if quantity == "zeta" else w, 1)[0]
    assert slope == pytest.approx(want, rel=1e-10)
    th = np.column_stack([w, z]).ravel()
    p = KINDS["nonlinearity"].parameters(effect(th, lv), th)
    assert p["trend"] == ("decreasing" if quantity == "zeta" else "increasing")


def test_trend_is_flat_for_one_level_or_equal_levels() -> None:
    assert nonlinear._trend(np.array([1.0]), np.array([300.0]), np.array([0.02])) == ("omega_rad_s", 0.0)
    assert nonlinear._trend(np.array([2.0, 2.0]), np.array([300.0, 320.0]), np.array([0.02, 0.5])) == (
        "omega_rad_s", 0.0)


def test_confidence_of_the_slope_is_that_of_a_linear_combination() -> None:
    """Levels 1, 2, 3: the slope is (v3 - v1) / 2, so its variance is (C11 + C33 - 2 C13) / 4."""
    th = np.array([300.0, 0.02, 297.0, 0.02, 293.0, 0.02])
    eff = effect(th, (1.0, 2.0, 3.0))
    cov = np.diag([4.0, 1e-6, 9.0, 4e-6, 16.0, -1e-6])
    cov[0, 4] = cov[4, 0] = 3.0
    cov[0, 2] = cov[2, 0] = 5.0
    out = KINDS["nonlinearity"].confidence_from_cov(eff, cov)
    s = np.sqrt((4.0 + 16.0 - 2 * 3.0) / 4)
    assert out["slope_per_unit_level"]["std"] == pytest.approx(s, rel=1e-12)
    assert out["slope_per_unit_level"]["ci95_low"] == pytest.approx(-3.5 - 1.96 * s, rel=1e-12)
    assert out["slope_per_unit_level"]["ci95_high"] == pytest.approx(-3.5 + 1.96 * s, rel=1e-12)
    assert [d["omega_rad_s"]["std"] for d in out["per_level"]] == pytest.approx([2.0, 3.0, 4.0], rel=1e-12)
    assert [d["zeta"]["std"] for d in out["per_level"]] == pytest.approx([1e-3, 2e-3, 0.0], rel=1e-12)
    assert KINDS["nonlinearity"].confidence_from_cov(eff, np.eye(4)) is None


def test_confidence_of_a_damping_trend_uses_the_damping_entries() -> None:
    th = np.array([300.0, 0.02, 300.0, 0.03, 300.0, 0.05])
    eff = effect(th, (1.0, 2.0, 3.0))
    cov = np.diag([4.0, 1e-6, 9.0, 4e-6, 16.0, 9e-6])
    out = KINDS["nonlinearity"].confidence_from_cov(eff, cov)
    s = np.sqrt((1e-6 + 9e-6) / 4)
    assert out["slope_per_unit_level"]["std"] == pytest.approx(s, rel=1e-12)
    assert out["slope_per_unit_level"]["ci95_low"] == pytest.approx(0.015 - 1.96 * s, rel=1e-12)


def test_confidence_without_a_level_spread_has_no_slope() -> None:
    th = np.array([300.0, 0.02, 297.0, 0.02])
    out = KINDS["nonlinearity"].confidence_from_cov(effect(th, (2.0, 2.0)), np.eye(4))
    assert "slope_per_unit_level" not in out and len(out["per_level"]) == 2


@pytest.mark.parametrize(("th", "bad"), [([W0, 0.02, 0.49 * W0, 0.02], "factor 2"),
                                         ([W0, 0.02, 0.51 * W0, 0.02], None),
                                         ([2.01 * W0, 0.02, W0, 0.02], "factor 2"),
                                         ([1.99 * W0, 0.02, W0, 0.02], None),
                                         ([W0, 0.51, W0, 0.02], "damping exceeds 0.5"),
                                         ([W0, 0.02, W0, 0.5], None)])
def test_plausibility(th, bad) -> None:
    msg = KINDS["nonlinearity"].plausibility(effect(th), two_level_shared())
    assert msg is None if bad is None else (msg is not None and bad in msg)


def test_evidence_lists_each_level() -> None:
    th = [300.0, 0.02, 290.0, 0.02]
    ev = KINDS["nonlinearity"].evidence(effect(th), two_level_shared())
    assert ("mode 1 (first bending, 300 rad/s in the model) changes with the excitation level: "
            "omega_rad_s 300 at level 0.5, 290 at level 2 (decreasing)") in ev
    assert "the rig behaves nonlinearly" in ev


@pytest.mark.parametrize(("lv", "wmean", "zrel", "quantity"), [
    ([0.0, 3.0], 300.0, 5.0, "omega_rad_s"),    # a spread of 3 levels: relative changes over the spread
    ([0.0, 3.0], 300.0, 20.0, "zeta"),
    ([0.0, 1.0], 300.0, 10.5, "zeta"),
    ([0.0, 1.0], 0.5, 8.0, "omega_rad_s"),      # a mode below 1 rad/s: relative to its own frequency
])
def test_the_relative_change_over_the_level_spread_decides(lv, wmean, zrel, quantity) -> None:
    """omega changes by 1 % of its mean over the levels, zeta by zrel %: zeta wins above 10 %."""
    lv = np.array(lv)
    w = wmean * np.array([1.0 - 0.005, 1.0 + 0.005])
    z = 0.02 * np.array([1.0 + 0.005 * zrel, 1.0 - 0.005 * zrel])
    q, slope = nonlinear._trend(lv, w, z)
    assert q == quantity
    assert slope == pytest.approx(np.polyfit(lv, z if quantity == "zeta" else w, 1)[0], rel=1e-10)


@pytest.mark.parametrize(("w", "trend"), [([300.0, 300.5], "increasing"), ([300.0, 300.0], "decreasing")])
def test_trend_name_is_increasing_only_for_a_positive_slope(w, trend) -> None:
    th = [w[0], 0.02, w[1], 0.02]
    p = KINDS["nonlinearity"].parameters(effect(th, (0.0, 1.0)), np.array(th))
    assert p["trend"] == trend and p["slope_per_unit_level"] == pytest.approx(w[1] - w[0], abs=1e-12)


def test_parameters_without_a_mode_name() -> None:
    eff = effect([W0, 0.02, W0, 0.02])
    del eff.data["mode_name"]
    assert KINDS["nonlinearity"].parameters(eff, np.array(eff.theta))["mode"] == ""


def test_confidence_of_two_close_levels_has_a_slope() -> None:
    """Levels 1 and 1.5: the slope is (v2 - v1) / 0.5, its variance (C11 + C22 - 2 C12) / 0.25."""
    th = np.array([300.0, 0.02, 299.0, 0.02])
    cov = np.diag([4.0, 1e-6, 9.0, 1e-6])
    cov[0, 2] = cov[2, 0] = 1.0
    out = KINDS["nonlinearity"].confidence_from_cov(effect(th, (1.0, 1.5)), cov)
    assert out["slope_per_unit_level"]["std"] == pytest.approx(np.sqrt((4.0 + 9.0 - 2.0) / 0.25), rel=1e-12)


@pytest.mark.parametrize(("th", "bad"), [([W0, 0.02, 0.5 * W0, 0.02], None), ([2.0 * W0, 0.02, W0, 0.02], None),
                                         ([W0, 0.02, W0, 0.51], "a level's damping exceeds 0.5")])
def test_plausibility_at_the_bounds_and_the_last_levels_damping(th, bad) -> None:
    assert th[2] / W0 in (0.5, 1.0) and th[0] / W0 in (1.0, 2.0)  # the premise: exact ratios
    msg = KINDS["nonlinearity"].plausibility(effect(th), two_level_shared())
    assert msg is None if bad is None else msg == bad


def test_plausibility_message_of_a_moved_mode() -> None:
    msg = KINDS["nonlinearity"].plausibility(effect([W0, 0.02, 0.4 * W0, 0.02]), two_level_shared())
    assert msg == "a level moves the mode by more than a factor 2"
