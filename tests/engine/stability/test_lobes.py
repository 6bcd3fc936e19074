"""Lobe diagrams against the delay equation's own Floquet multipliers (semi-discretisation)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.engine.core.errors import InvalidParameterError
from app.engine.core.statespace import StateSpace
from app.engine.stability.bmax import b_max
from app.engine.stability.delay import milling_stability, single_mode, turning_stability
from app.engine.stability.lobes import turning_lobes
from app.engine.stability.milling import (
    MillingSetup,
    averaged_directional_matrix,
    milling_lobes,
    milling_lobes_frf,
)
from tests.helpers import PUBLISHED_MODELS

REFERENCE = PUBLISHED_MODELS  # the shipped copy of ../shared/reference/published_models.json

# Insperger and Stepan (2004), 1-DOF milling benchmark
IS_M, IS_WN, IS_ZETA = 0.03993, 922 * 2 * np.pi, 0.011
IS_KT, IS_KN, IS_TEETH = 6e8, 2e8, 2


def eq_5_20() -> StateSpace:
    e = json.loads(REFERENCE.read_text())["eq_5_20_identified"]
    return StateSpace.from_arrays(e["A"], np.c_[e["B_u"], e["B_w"]], np.eye(4), inputs=["u", "w"],
                                  outputs=["y_a", "y_t", "dy_a", "dy_t"], units={"length": "mm", "force": "N"})


def envelope_band(diagram, speed: float, rel: float = 0.02) -> tuple[float, float]:
    """Lowest and highest envelope value within +-rel of a speed (distance from the boundary)."""
    sp = np.asarray(diagram.envelope_speed_rpm)
    env = np.asarray(diagram.envelope_b_lim)
    sel = (sp >= speed * (1 - rel)) & (sp <= speed * (1 + rel))
    return float(env[sel].min()), float(env[sel].max())


def test_turning_asymptote_is_b_max_and_envelope_reaches_it() -> None:
    sys = eq_5_20()
    d = turning_lobes(sys, spindle_speed_rpm=(200.0, 3000.0), envelope_points=4000)
    assert d.asymptote == pytest.approx(b_max(sys).b_max, rel=1e-12)
    env = np.asarray(d.envelope_b_lim)
    # many lobes at low speed: the envelope's minima touch the asymptote, never go below
    assert env.min() >= d.asymptote * (1 - 1e-6)
    assert env.min() <= d.asymptote * 1.001
    assert d.b_lim_unit == "N/mm"
    assert all(min(lobe.b_lim) >= d.asymptote * (1 - 1e-12) for lobe in d.lobes)


def test_turning_lobes_agree_with_delay_equation_at_random_points() -> None:
    sys = eq_5_20()
    kf = 2000.0  # N/mm^2
    d = turning_lobes(sys, cutting_coefficient=kf, spindle_speed_rpm=(1500.0, 12000.0), envelope_points=3000)
    assert d.b_lim_unit == "mm"
    rng = np.random.default_rng(7)
    checked = 0
    while checked < 14:
        n = float(np.exp(rng.uniform(np.log(1600.0), np.log(11000.0))))
        depth = float(rng.uniform(0.02, 0.6))
        lo, hi = envelope_band(d, n)
        if depth < 0.85 * lo:
            expect = True
        elif depth > 1.15 * hi:
            expect = False
        else:
            continue
        verdict = turning_stability(sys, n, depth, cutting_coefficient=kf)
        assert verdict.stable == expect, (n, depth, lo, hi, verdict)
        checked += 1


def test_single_mode_turning_boundary_matches_delay_equation_closely() -> None:
    # the lobe boundary itself, checked by bisection on the Floquet multipliers
    sys = single_mode(2.0, 600.0, 0.02, output="y_t", input="w")
    d = turning_lobes(sys, spindle_speed_rpm=(2000.0, 8000.0), envelope_points=400)
    for n in (2500.0, 4100.0, 6300.0):
        b_lobe = float(np.interp(n, d.envelope_speed_rpm, d.envelope_b_lim))
        assert turning_stability(sys, n, 0.97 * b_lobe, steps=160).stable
        assert not turning_stability(sys, n, 1.03 * b_lobe, steps=160).stable


def test_directional_matrix_against_quadrature_of_the_force_model() -> None:
    kr = 0.3
    for imm, mode in ((1.0, "down"), (0.4, "up"), (0.25, "down")):
        setup = MillingSetup(3, 1.0, kr, imm, mode)
        st, ex = setup.angles_rad()
        phi = np.linspace(st, ex, 20001)
        s, c = np.sin(phi), np.cos(phi)
        # F = K_t a h [-(cos + K_r sin), sin - K_r cos], h = [sin, cos] . [dx, dy]; alpha = 2 int Q
        q = np.array([[-(c + kr * s) * s, -(c + kr * s) * c], [(s - kr * c) * s, (s - kr * c) * c]])
        integral = 2 * np.trapezoid(q, phi, axis=-1)
        np.testing.assert_allclose(averaged_directional_matrix(setup), integral, rtol=1e-7, atol=1e-9)
    slot = averaged_directional_matrix(MillingSetup(2, 1.0, kr, 1.0))
    np.testing.assert_allclose(slot, [[-kr * np.pi, -np.pi], [np.pi, -kr * np.pi]], atol=1e-12)


def test_one_dof_slotting_asymptote_is_analytic() -> None:
    # 1-DOF slotting: mean force coefficient N K_n / 4, so a_min = 8 k zeta (1 + zeta) / (N K_n)
    sys = single_mode(IS_M, IS_WN, IS_ZETA)
    setup = MillingSetup(IS_TEETH, IS_KT, IS_KN / IS_KT, 1.0)
    d = milling_lobes(sys, setup, ("x", "F"), spindle_speed_rpm=(3000.0, 25000.0))
    k = IS_M * IS_WN**2
    np.testing.assert_allclose(d.asymptote, 8 * k * IS_ZETA * (1 + IS_ZETA) / (IS_TEETH * IS_KN), rtol=1e-4)
    # the same from measured-FRF arrays
    w = np.linspace(100.0, 4 * IS_WN, 20000)
    g = 1.0 / (k - IS_M * w**2 + 2j * IS_ZETA * IS_M * IS_WN * w)
    d2 = milling_lobes_frf(w, setup, g, spindle_speed_rpm=(3000.0, 25000.0))
    np.testing.assert_allclose(d2.asymptote, d.asymptote, rtol=1e-3)


@pytest.mark.parametrize("immersion", [1.0, 0.05])
def test_insperger_stepan_benchmark_zero_order_lobes_vs_semi_discretisation(immersion: float) -> None:
    """Away from the boundary the zero-order lobes and the Floquet multipliers agree.

    The zero-order approximation neglects the harmonics of the cutting-force window;
    "away" is therefore wider than for turning: outside [0.6, 1.6] x the envelope's
    range within +-3 % in speed. At 5 % immersion the approximation misses the flip
    lobes; those points are checked separately below.
    """
    sys = single_mode(IS_M, IS_WN, IS_ZETA, units={"length": "m", "force": "N"})
    setup = MillingSetup(IS_TEETH, IS_KT, IS_KN / IS_KT, immersion, "down")
    d = milling_lobes(sys, setup, ("x", "F"), spindle_speed_rpm=(4000.0, 25000.0), envelope_points=2000)
    rng = np.random.default_rng(11)
    checked = agree = 0
    for _ in range(400):
        if checked >= 10:
            break
        n = float(rng.uniform(4500.0, 24000.0))
        depth = float(rng.uniform(0.05e-3, 3 * d.asymptote))
        lo, hi = envelope_band(d, n, 0.03)
        if depth < 0.6 * lo:
            expect = True
        elif depth > 1.6 * hi:
            expect = False
        else:
            continue
        verdict = milling_stability(sys, setup, n, depth, ("x", "F"))
        if immersion == 0.05 and expect and not verdict.stable:
            # a flip lobe the zero-order approximation cannot see: multiplier real, < -1
            assert verdict.critical_multiplier.real < -1.0
            assert abs(verdict.critical_multiplier.imag) < 1e-6
            checked += 1
            continue
        assert verdict.stable == expect, (n, depth, lo, hi, verdict)
        checked += 1
        agree += 1
    assert checked >= 10 and agree >= 6


def test_low_immersion_flip_lobe_found_by_semi_discretisation() -> None:
    # 5 % down milling at 16,900 rpm: the zero-order boundary is ~8 mm, the periodic
    # equation loses stability by period doubling well below it (Insperger and Stepan 2004)
    sys = single_mode(IS_M, IS_WN, IS_ZETA)
    setup = MillingSetup(IS_TEETH, IS_KT, IS_KN / IS_KT, 0.05, "down")
    d = milling_lobes(sys, setup, ("x", "F"), spindle_speed_rpm=(15000.0, 19000.0), envelope_points=400)
    zoa = float(np.interp(16900.0, d.envelope_speed_rpm, d.envelope_b_lim))
    depth = 0.6 * zoa
    verdict = milling_stability(sys, setup, 16900.0, depth, ("x", "F"))
    assert not verdict.stable
    assert verdict.critical_multiplier.real < -1.0 and abs(verdict.critical_multiplier.imag) < 1e-6
    assert milling_stability(sys, setup, 16900.0, 0.2 * zoa, ("x", "F")).stable


def test_two_direction_model_and_refusals() -> None:
    # symmetric 2-DOF tool: x and y decoupled, same mode
    k, m, z = 2e6, 0.5, 0.03
    wn = np.sqrt(k / m)
    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1
    A[2, 0] = A[3, 1] = -k / m
    A[2, 2] = A[3, 3] = -2 * z * wn
    B = np.zeros((4, 2))
    B[2, 0] = B[3, 1] = 1 / m
    sys = StateSpace.from_arrays(A, B, np.eye(2, 4), inputs=["Fx", "Fy"], outputs=["x", "y"])
    setup = MillingSetup(4, 8e8, 0.3, 0.5, "up")
    d = milling_lobes(sys, setup, ("x", "Fx"), ("y", "Fy"), spindle_speed_rpm=(5000.0, 20000.0))
    assert np.isfinite(d.asymptote) and d.asymptote > 0
    n = 11000.0
    lo, hi = envelope_band(d, n, 0.03)
    assert milling_stability(sys, setup, n, 0.5 * lo, ("x", "Fx"), ("y", "Fy")).stable
    assert not milling_stability(sys, setup, n, 2.0 * hi, ("x", "Fx"), ("y", "Fy")).stable
    with pytest.raises(InvalidParameterError) as exc:
        MillingSetup(0, 8e8, 0.3, 0.5)
    assert exc.value.field == "milling.teeth"
    with pytest.raises(InvalidParameterError) as exc:
        MillingSetup(2, 8e8, 0.3, 1.5)
    assert exc.value.field == "milling.radial_immersion"
    with pytest.raises(InvalidParameterError) as exc:
        turning_lobes(eq_5_20(), spindle_speed_rpm=(500.0, 100.0))
    assert exc.value.field == "spindle_speed_rpm"
