"""Optimal-damping K_D on the seed rig: the published ratio, a true optimum, pinning."""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.stability.bmax import b_max
from app.engine.stability.pdopt import pd_optimum


@pytest.fixture(scope="module")
def rig():
    from app.engine.structure.rig import build_rig, load_preset

    return build_rig(load_preset("seed-rig"))


@pytest.fixture(scope="module")
def opt(rig):
    return pd_optimum(rig, points=25)


def zeta_rtol(zeta: float) -> float:
    # pd_optimum refuses a pole further than 1e-9 |p| from a direct eig of A0 + K_D A1 (its
    # stated accuracy); zeta = -Re p / |p| then moves by at most 1e-9 (1 + zeta) / zeta relative
    # (1.4e-8 at the seed's zeta 0.079; eps ||A_bal|| kappa(p) / |Re p| is 2.8e-9 there)
    return 1e-9 * (1 + zeta) / zeta


def tool_zeta_direct(rig, kd: float, near: complex) -> float:
    A0, A1 = rig.kd_affine()
    lam = np.linalg.eigvals(A0 + kd * A1)
    p = lam[np.argmin(np.abs(lam - near))]
    return float(-p.real / abs(p))


def test_ratio_within_20_percent_of_published(rig, opt) -> None:
    # 339 / 180 = 1.88 (section 5.3); absolute values depend on units the source leaves open
    assert opt.ratio_opt_to_base == pytest.approx(339 / 180, rel=0.2)
    d = opt.to_dict()
    assert d["b_max_unit"] == "N/m"
    # independent: the ratio from the generic b_max of the closed loop rebuilt at each K_D,
    # and the damping at kd_opt from a direct eig of A0 + K_D A1
    ref_base = b_max(rig.with_kd(opt.kd_base)).b_max
    ref_opt = b_max(rig.with_kd(opt.kd_opt)).b_max
    assert ref_opt / ref_base == pytest.approx(339 / 180, rel=0.2)
    np.testing.assert_allclose(d["published"]["b_max_base_here_N_per_mm"], ref_base / 1000, rtol=1e-7)
    z0 = tool_zeta_direct(rig, opt.kd_opt, opt.pole_opt)
    np.testing.assert_allclose(d["zeta_opt"], z0, rtol=zeta_rtol(z0))
    for f in (0.95, 1.05):
        assert tool_zeta_direct(rig, f * opt.kd_opt, opt.pole_opt) < z0


def test_kd_opt_is_a_true_interior_maximum_of_tool_damping(rig, opt) -> None:
    assert opt.interior_damping_maximum
    assert opt.kd_range[0] < opt.kd_opt < opt.kd_range[1]
    # independent: direct eig of A(K) around the optimum
    z0 = tool_zeta_direct(rig, opt.kd_opt, opt.pole_opt)
    assert z0 == pytest.approx(opt.zeta_opt, rel=zeta_rtol(z0))
    for f in (0.99, 1.01, 0.9, 1.1):
        assert tool_zeta_direct(rig, f * opt.kd_opt, opt.pole_opt) < z0
    assert opt.zeta_opt >= opt.curve_zeta.max() - 1e-12
    # the damping falls off at both ends of the curve (pinning limits it)
    assert opt.curve_zeta[0] < opt.zeta_opt and opt.curve_zeta[-1] < opt.zeta_opt


def test_b_max_values_match_generic_b_max_of_the_closed_loop(rig, opt) -> None:
    for kd, value in ((opt.kd_opt, opt.b_max_at_opt), (opt.kd_base, opt.b_max_base)):
        ref = b_max(rig.with_kd(kd)).b_max
        np.testing.assert_allclose(value, ref, rtol=1e-7)
    # the b_max optimum is at least as good as the damping optimum and the grid
    assert opt.b_max_max >= opt.b_max_at_opt * (1 - 1e-9)
    assert opt.b_max_max >= opt.curve_b_max.max() * (1 - 1e-9)
    assert abs(opt.kd_for_max_b_max - opt.kd_opt) > 1e-3 * opt.kd_opt


def test_tool_branch_ends_on_a_transmission_zero(opt) -> None:
    assert opt.pinning_zero is not None
    assert opt.pinning_distance < 1e-3 * abs(opt.pinning_zero)
    # the zero lies near the tool mode (it is the pinned structure's tool resonance)
    assert 300 < abs(opt.pinning_zero) < 700
