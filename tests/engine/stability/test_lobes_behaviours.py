"""Lobe-diagram behaviours pinned against numbers computed here (issue 18): the spindle speed
of every lobe point from its chatter frequency and phase, the depth with a cutting
coefficient, the default speed range, and that no lobe is skipped.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.core.statespace import StateSpace
from app.engine.stability.bmax import b_max
from app.engine.stability.lobes import turning_lobes
from tests.engine.stability.lobe_reference import brute_force_turning_boundary

M, WN, ZETA = 0.8, 700.0, 0.03


def g_mode(omega: np.ndarray) -> np.ndarray:
    s = 1j * omega
    return 1.0 / (M * (s**2 + 2 * ZETA * WN * s + WN**2))


def sys_mode() -> StateSpace:
    return StateSpace.from_arrays([[0.0, 1.0], [-WN**2, -2 * ZETA * WN]], [[0.0], [1.0 / M]], [[1.0, 0.0]],
                                  inputs=["w"], outputs=["y_t"], units={"length": "m", "force": "N"})


@pytest.mark.parametrize("teeth", [1, 3])
def test_every_lobe_point_sits_at_its_phase_condition_speed(teeth: int) -> None:
    kf = 2.5e6
    diagram = turning_lobes(sys_mode(), cutting_coefficient=kf, teeth=teeth, spindle_speed_rpm=(500.0, 40000.0))
    assert diagram.lobes
    for lobe in diagram.lobes:
        w = np.asarray(lobe.chatter_frequency_rad_s)
        g = g_mode(w)
        # epsilon = 3 pi + 2 atan2(Im G, Re G), reduced to [0, 2 pi)
        eps = np.mod(3 * np.pi + 2 * np.arctan2(g.imag, g.real), 2 * np.pi)
        speed = 60.0 * w / (teeth * (2 * np.pi * lobe.k + eps))
        np.testing.assert_allclose(lobe.spindle_speed_rpm, speed, rtol=1e-9)
        np.testing.assert_allclose(lobe.b_lim, -1.0 / (2.0 * kf * g.real), rtol=1e-9)
        assert np.all(g.real < 0)


def test_asymptote_with_a_cutting_coefficient_is_b_max_over_kf() -> None:
    kf = 3.0e6
    without = turning_lobes(sys_mode(), spindle_speed_rpm=(1000.0, 20000.0))
    with_kf = turning_lobes(sys_mode(), cutting_coefficient=kf, spindle_speed_rpm=(1000.0, 20000.0))
    bm = 2 * M * WN**2 * ZETA * (1 + ZETA)  # Tlusty's single-mode b_max (N/m)
    assert without.asymptote == pytest.approx(bm, rel=1e-9)
    assert with_kf.asymptote == pytest.approx(bm / kf, rel=1e-9)
    assert without.b_lim_unit == "N/m" and with_kf.b_lim_unit == "m"
    finite = np.isfinite(with_kf.envelope_b_lim)
    np.testing.assert_allclose(np.asarray(with_kf.envelope_b_lim)[finite] * kf,
                               np.asarray(without.envelope_b_lim)[finite], rtol=1e-9)


def test_default_speed_range_holds_twenty_consecutive_lobes() -> None:
    diagram = turning_lobes(sys_mode())
    ks = [lobe.k for lobe in diagram.lobes]
    assert ks == list(range(len(ks)))
    assert len(ks) >= 20
    speeds = np.asarray(diagram.envelope_speed_rpm)
    # the range runs from the lowest speed of lobe 19 to 1.2 x the highest of lobe 0,
    # both over chatter frequencies whose depth is below 20 x the asymptote
    w = np.linspace(WN * 0.5, WN * 2.0, 400_001)
    g = g_mode(w)
    depth = -1.0 / (2.0 * g.real)
    keep = (g.real < 0) & (depth <= 20 * b_max(sys_mode()).b_max)
    eps = np.mod(3 * np.pi + 2 * np.arctan2(g.imag, g.real), 2 * np.pi)[keep]
    top = np.max(60.0 * w[keep] / eps)
    bottom = np.min(60.0 * w[keep] / (2 * np.pi * 19 + eps))
    # the code takes the extremes over its own chatter-frequency grid (240 points a decade
    # away from the resonance), which cannot pass the continuous extremes and lies within a
    # grid step of them: the speed of lobe 0 grows like 1/epsilon where the depth cap cuts
    # the branch, so a step of ~1 % in omega can move it by a few per cent
    assert 0.97 * 1.2 * top <= speeds[-1] <= 1.2 * top * (1 + 1e-9)
    assert bottom * (1 - 1e-9) <= speeds[0] <= 1.03 * bottom


def test_no_lobe_in_the_range_is_skipped() -> None:
    lo, hi = 2000.0, 9000.0
    diagram = turning_lobes(sys_mode(), spindle_speed_rpm=(lo, hi))
    w = np.asarray(sorted({x for lobe in diagram.lobes for x in lobe.chatter_frequency_rad_s}))
    g = g_mode(w)
    eps = np.mod(3 * np.pi + 2 * np.arctan2(g.imag, g.real), 2 * np.pi)
    expected = []
    for k in range(200):
        n = 60.0 * w / (2 * np.pi * k + eps)
        if np.any((n >= lo) & (n <= hi)):
            expected.append(k)
    assert [lobe.k for lobe in diagram.lobes] == expected
    assert len(expected) >= 3


def test_low_speed_envelope_is_the_smallest_depth_over_all_lobes() -> None:
    """At 1 to 12 rev/min hundreds of lobes cross (lobe k sits at n = 60 omega / (2 pi k +
    epsilon)), several within one step of the chatter-frequency grid. Independent reference:
    on a grid 100 times finer than the engine's, every crossing of omega tau - epsilon(omega)
    with 2 pi k is located and the exact -1 / (2 Re G) taken there; the envelope is the
    smallest of them."""
    speeds = np.array([1.0, 3.3, 12.0])
    diagram = turning_lobes(sys_mode(), spindle_speed_rpm=(1.0, 12.0), envelope_points=3)
    np.testing.assert_allclose(diagram.envelope_speed_rpm, [1.0, np.sqrt(12.0), 12.0], rtol=1e-12)
    speeds[1] = diagram.envelope_speed_rpm[1]
    w = np.linspace(WN * 1.000001, WN * (1 + 8 * ZETA), 400_001)
    g = g_mode(w)
    eps = np.mod(3 * np.pi + 2 * np.arctan2(g.imag, g.real), 2 * np.pi)
    for n, got in zip(speeds, diagram.envelope_b_lim, strict=True):
        h = (w * 60.0 / n - eps) / (2 * np.pi)
        i = np.flatnonzero(np.floor(h[1:]) != np.floor(h[:-1]))
        assert i.size > 100  # hundreds of lobes
        t = (np.floor(h[i + 1]) - h[i]) / (h[i + 1] - h[i])
        wk = w[i] + t * (w[i + 1] - w[i])
        best = float(np.min(-1.0 / (2.0 * g_mode(wk).real)))
        assert got == pytest.approx(best, rel=2e-4)
        assert best >= diagram.asymptote * (1 - 1e-9)


def two_light_modes() -> tuple[StateSpace, object]:
    """Two lightly damped modes (0.44 % at 202 rad/s, 0.15 % at 548 rad/s, as the seed rig's at
    its lowest K_D), in modal coordinates; G(j omega) in closed form alongside."""
    modes = [(202.0, 0.0044, 1.0 / 0.8), (548.0, 0.0015, -0.6 / 0.8)]
    A = np.zeros((4, 4))
    B = np.zeros((4, 1))
    C = np.zeros((1, 4))
    for i, (wn, z, r) in enumerate(modes):
        A[2 * i:2 * i + 2, 2 * i:2 * i + 2] = [[0.0, 1.0], [-wn**2, -2 * z * wn]]
        B[2 * i + 1, 0] = r
        C[0, 2 * i] = 1.0

    def g(omega: np.ndarray) -> np.ndarray:
        s = 1j * omega
        return sum(r / (s**2 + 2 * z * wn * s + wn**2) for wn, z, r in modes)

    sys = StateSpace.from_arrays(A, B, C, inputs=["w"], outputs=["y_t"], units={"length": "m", "force": "N"})
    return sys, g


def brute_force_boundary(g, speeds_rpm: np.ndarray) -> np.ndarray:  # noqa: ANN001 - a closure
    """The boundary from the definition on a dense grid (0.002 rad/s): every sign change of
    (omega tau - epsilon) / 2 pi crossing an integer (epsilon's 2 pi wraps excluded) where
    Re G < 0, depth -1 / (2 Re G) at the crossing."""
    w = np.concatenate([np.arange(150.0, 260.0, 0.002), np.arange(500.0, 600.0, 0.002),
                        np.linspace(260.0, 500.0, 20001), np.linspace(600.0, 3000.0, 40001)])
    w.sort()
    return brute_force_turning_boundary(w, g(w), speeds_rpm)


def test_envelope_keeps_the_crossings_next_to_a_resonance() -> None:
    """Between a lightly damped mode's zero crossing of Re G and the first grid point past it
    epsilon sweeps fastest; a lobe crossing there was lost, and the envelope read up to 5 times
    the brute-force boundary (22 times on the K_D sweep's coarser grid). The envelope must now
    follow the definition: never more than 1 % below it and, where the boundary is not on a
    lobe's steep flank, within 2 %."""
    sys, g = two_light_modes()
    d = turning_lobes(sys, spindle_speed_rpm=(200.0, 12000.0), envelope_points=120)
    sp = np.asarray(d.envelope_speed_rpm)
    env = np.asarray(d.envelope_b_lim)
    exact = brute_force_boundary(g, sp)
    assert np.all(np.isfinite(exact))
    ratio = env / exact
    assert ratio.min() > 0.99
    assert ratio.max() < 1.25  # the steep flanks: a 1e-3 shift in speed changes the depth more
    assert np.mean(np.abs(ratio - 1.0) < 0.02) > 0.9
