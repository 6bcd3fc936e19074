"""PD-optimum behaviours found unpinned by mutation testing (issue 18, docs/testing.md).

A two-mass chain (ground -k1- m1 -k2- m2) with a velocity feedback K_D on m1 and the cutting
force w and y_t on m2 stands in for a rig: small enough that every figure of ``pd_optimum``
can be recomputed here by dense direct solves (eig of A0 + K_D A1, (i omega I - A)^-1 b on a
fine grid, scalar optimisation of those), and its pinning zero is the closed form of m2 on
k2 with m1 held still. Fast (well under a second per call), unlike the 186-state seed rig of
test_pdopt.py.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import scipy.optimize

import app.engine.stability.pdopt as pdm
from app.engine.core.errors import InvalidParameterError, NotConvergedError, UnstableModelError
from app.engine.core.statespace import StateSpace
from app.engine.stability.pdopt import (
    PUBLISHED_B_MAX_BASE_N_PER_MM,
    PUBLISHED_B_MAX_OPT_N_PER_MM,
    _KdChannel,
    _to_n_per_mm,
    _verify_b,
    curve_arrays,
    kd_range,
    pd_optimum,
)

M1, M2, K1, K2 = 1.0, 0.2, 4e4, 2e4
C1, C2 = 2.0, 0.5


def two_mass(kd_base: float = 20.0, c1: float = C1, a1_sign: float = -1.0, d: float = 0.0,
             units: dict[str, str] | None = None, tool: bool = True, rank_two: bool = False) -> Any:
    M = np.diag([M1, M2])
    K = np.array([[K1 + K2, -K2], [-K2, K2]])
    C = np.array([[c1 + C2, -C2], [-C2, C2]])
    Mi = np.linalg.inv(M)
    A0 = np.block([[np.zeros((2, 2)), np.eye(2)], [-Mi @ K, -Mi @ C]])
    A1 = np.zeros((4, 4))
    A1[2, 2] = a1_sign / M1  # a damper K_D from m1 to ground
    if rank_two:
        A1[3, 3] = -1.0
    B = np.zeros((4, 2))
    B[2, 0], B[3, 1] = 1.0 / M1, 1.0 / M2
    Cm = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])
    D = np.zeros((3, 2))
    D[1, 1] = d
    model = StateSpace.from_arrays(A0 + kd_base * A1, B, Cm, D, inputs=["u", "w"],
                                   outputs=["y_a", "y_t", "dy_t"], units=units or {})
    return SimpleNamespace(kd_affine=lambda: (A0, A1), tool_mode_index=1 if tool else None,
                           kd_base_Ns_per_m=kd_base, model=model,
                           tool_mode=SimpleNamespace(pole=tool_pole(A0 + kd_base * A1)))


def tool_pole(A: np.ndarray) -> complex:
    # the tool mode (m2 against m1) is the faster oscillating pair over the K_D studied here
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 0]
    return complex(lam[np.argmax(np.abs(lam))])


def zeta_direct(rig: Any, kd: float) -> float:
    A0, A1 = rig.kd_affine()
    p = tool_pole(A0 + kd * A1)
    return -p.real / abs(p)


def re_g_direct(rig: Any, kd: float, omega: np.ndarray, out: int = 1, inp: int = 1) -> np.ndarray:
    A0, A1 = rig.kd_affine()
    A = A0 + kd * A1
    m = rig.model
    s = 1j * np.atleast_1d(omega)
    X = np.linalg.solve(s[:, None, None] * np.eye(4)[None] - A[None], np.broadcast_to(m.B[:, inp], (s.size, 4))[..., None])
    return (X[..., 0] @ m.C[out]).real + m.D[out, inp]


def b_max_direct(rig: Any, kd: float) -> tuple[float, float]:
    """(-1 / (2 min Re G), omega at the minimum) by a dense grid and a bounded refinement."""
    w = np.linspace(1.0, 3000.0, 6000)
    re = re_g_direct(rig, kd, w)
    j = int(np.argmin(re))
    res = scipy.optimize.minimize_scalar(lambda x: float(re_g_direct(rig, kd, np.array([x]))[0]),
                                         bounds=(w[j - 1], w[j + 1]), method="bounded", options={"xatol": 1e-10})
    return -1.0 / (2.0 * float(res.fun)), float(res.x)


@pytest.fixture(scope="module")
def rig() -> Any:
    return two_mass()


@pytest.fixture(scope="module")
def opt(rig: Any) -> Any:
    return pd_optimum(rig, points=11)


def test_range_is_extended_while_the_maximum_sits_at_its_end(opt: Any) -> None:
    # 2 % and 5 x of the base 20 N s/m; the damping still rises at 100, so x 3 once
    assert opt.kd_range == (0.4, 300.0)
    np.testing.assert_array_equal(opt.curve_kd, np.linspace(0.4, 300.0, 11))
    assert opt.interior_damping_maximum
    assert opt.kd_base == 20.0


def test_optimal_damping_against_direct_eig(rig: Any, opt: Any) -> None:
    res = scipy.optimize.minimize_scalar(lambda k: -zeta_direct(rig, k), bounds=(200.0, 300.0), method="bounded",
                                         options={"xatol": 1e-10})
    np.testing.assert_allclose(opt.kd_opt, res.x, rtol=1e-5)
    np.testing.assert_allclose(opt.zeta_opt, -res.fun, rtol=1e-10)
    A0, A1 = rig.kd_affine()
    np.testing.assert_allclose(opt.pole_opt, tool_pole(A0 + opt.kd_opt * A1), rtol=1e-10)
    np.testing.assert_allclose(opt.zeta_base, zeta_direct(rig, 20.0), rtol=1e-10)
    np.testing.assert_allclose(opt.curve_zeta, [zeta_direct(rig, k) for k in opt.curve_kd], rtol=1e-10)


def test_b_max_figures_against_direct_solves(rig: Any, opt: Any) -> None:
    for kd, b, wc in ((opt.kd_opt, opt.b_max_at_opt, opt.chatter_frequency_at_opt_rad_s),
                      (20.0, opt.b_max_base, opt.chatter_frequency_base_rad_s)):
        b_ref, w_ref = b_max_direct(rig, kd)
        np.testing.assert_allclose(b, b_ref, rtol=1e-9)
        np.testing.assert_allclose(wc, w_ref, rtol=1e-6)
    np.testing.assert_allclose(opt.curve_b_max, [b_max_direct(rig, k)[0] for k in opt.curve_kd], rtol=1e-9)
    assert opt.ratio_opt_to_base == opt.b_max_at_opt / opt.b_max_base
    # the b_max optimum over K_D, by a bounded search on the direct b_max
    res = scipy.optimize.minimize_scalar(lambda k: -b_max_direct(rig, k)[0], bounds=(180.0, 270.0),
                                         method="bounded", options={"xatol": 1e-6})
    np.testing.assert_allclose(opt.b_max_max, -res.fun, rtol=1e-9)
    np.testing.assert_allclose(opt.kd_for_max_b_max, res.x, rtol=1e-3)
    assert opt.b_max_max > opt.curve_b_max.max()


def test_pinning_zero_is_m2_on_k2_with_m1_held(rig: Any, opt: Any) -> None:
    sigma = C2 / (2 * M2)
    zero = complex(-sigma, np.sqrt(K2 / M2 - sigma**2))
    assert opt.pinning_zero == pytest.approx(zero, rel=1e-10)
    assert opt.pinning_kd == pytest.approx(1000.0 * 300.0, rel=1e-14)
    A0, A1 = rig.kd_affine()
    lam = np.linalg.eigvals(A0 + opt.pinning_kd * A1)
    np.testing.assert_allclose(opt.pinning_distance, np.min(np.abs(lam - zero)), rtol=1e-6)
    assert opt.pinning_distance < 0.05


def test_to_dict_carries_every_figure_and_the_unit_conversion(opt: Any) -> None:
    d = opt.to_dict()
    assert d["kd_opt"] == opt.kd_opt and d["zeta_opt"] == opt.zeta_opt
    assert d["pole_opt"] == {"real": opt.pole_opt.real, "imag": opt.pole_opt.imag}
    assert d["b_max_at_opt"] == opt.b_max_at_opt and d["b_max_base"] == opt.b_max_base
    assert (d["kd_base"], d["zeta_base"]) == (20.0, opt.zeta_base)
    assert (d["kd_for_max_b_max"], d["b_max_max"]) == (opt.kd_for_max_b_max, opt.b_max_max)
    assert (d["b_max_unit"], d["kd_unit"]) == ("N/m", "N s/m")
    assert d["ratio_opt_to_base"] == opt.b_max_at_opt / opt.b_max_base
    assert d["kd_difference_b_max_vs_damping"] == opt.kd_for_max_b_max - opt.kd_opt
    assert d["chatter_frequency_at_opt_rad_s"] == opt.chatter_frequency_at_opt_rad_s
    assert d["chatter_frequency_base_rad_s"] == opt.chatter_frequency_base_rad_s
    assert d["curve"] == {"kd": list(opt.curve_kd), "zeta": list(opt.curve_zeta), "b_max": list(opt.curve_b_max)}
    assert d["interior_damping_maximum"] is True
    assert d["pinning"] == {"zero": {"real": opt.pinning_zero.real, "imag": opt.pinning_zero.imag},
                            "kd": opt.pinning_kd, "distance_rad_s": opt.pinning_distance}
    assert d["kd_range"] == [0.4, 300.0]
    pub = d["published"]
    assert (pub["b_max_base_N_per_mm"], pub["b_max_opt_N_per_mm"]) == (180.0, 339.0)
    assert (PUBLISHED_B_MAX_BASE_N_PER_MM, PUBLISHED_B_MAX_OPT_N_PER_MM) == (180.0, 339.0)
    assert pub["ratio"] == 339.0 / 180.0
    np.testing.assert_allclose(pub["b_max_base_here_N_per_mm"], opt.b_max_base / 1000.0, rtol=1e-15)
    np.testing.assert_allclose(pub["b_max_opt_here_N_per_mm"], opt.b_max_at_opt / 1000.0, rtol=1e-15)
    arrays = curve_arrays(opt)
    assert arrays["kd"] is opt.curve_kd and arrays["zeta"] is opt.curve_zeta and arrays["b_max"] is opt.curve_b_max


def test_no_pinning_zero_in_the_answer_is_null(opt: Any) -> None:
    from dataclasses import replace

    d = replace(opt, pinning_zero=None).to_dict()
    assert d["pinning"]["zero"] is None


@pytest.mark.parametrize("unit, factor", [("N/m", 1e-3), ("N/mm", 1.0), ("kN/mm", 1e3), ("kN/m", 1.0),
                                          ("N", None), ("N/furlong", None), ("a/b/c", None)])
def test_force_per_length_to_n_per_mm(unit: str, factor: float | None) -> None:
    got = _to_n_per_mm(unit)
    if factor is None:
        assert got is None
    else:
        assert got == pytest.approx(factor, rel=1e-15)


def test_model_in_kn_and_mm_reports_its_own_unit() -> None:
    # the same chain in kN and mm: G in mm/kN is G in m/N times 1e3 / 1e-3 = 1e6 ... but the
    # state-space here is written in SI numbers, so only the labels and the conversion differ
    opt = pd_optimum(two_mass(units={"force": "kN", "length": "mm"}), points=5)
    assert opt.b_max_unit == "kN/mm"
    pub = opt.to_dict()["published"]
    np.testing.assert_allclose(pub["b_max_base_here_N_per_mm"], opt.b_max_base * 1e3, rtol=1e-15)


def test_feedthrough_enters_the_real_part_minimum() -> None:
    rig = two_mass(d=1e-4)
    opt = pd_optimum(rig, points=5)
    for kd, b, wc in ((opt.kd_opt, opt.b_max_at_opt, opt.chatter_frequency_at_opt_rad_s),
                      (20.0, opt.b_max_base, opt.chatter_frequency_base_rad_s)):
        b_ref, w_ref = b_max_direct(rig, kd)
        np.testing.assert_allclose(b, b_ref, rtol=1e-9)
        np.testing.assert_allclose(wc, w_ref, rtol=1e-6)


def test_given_range_is_not_extended_and_its_end_maximum_is_not_interior(rig: Any) -> None:
    opt = pd_optimum(rig, kd_min=5.0, kd_max=100.0, points=7)
    assert opt.kd_range == (5.0, 100.0)
    assert not opt.interior_damping_maximum
    np.testing.assert_allclose(opt.kd_opt, 100.0, rtol=1e-7)
    np.testing.assert_allclose(opt.zeta_opt, zeta_direct(rig, 100.0), rtol=1e-9)
    # b_max still rises at 100: its optimum is the end of the grid
    np.testing.assert_allclose(opt.kd_for_max_b_max, 100.0, rtol=1e-6)
    np.testing.assert_allclose(opt.b_max_max, b_max_direct(rig, 100.0)[0], rtol=1e-9)


def test_extension_stops_after_three_times() -> None:
    # base 0.5: 0.01 to 2.5, x 3 three times is 67.5, where the damping still rises
    opt = pd_optimum(two_mass(kd_base=0.5), points=5)
    assert opt.kd_range == (0.01, pytest.approx(2.5 * 27, rel=1e-14))
    assert not opt.interior_damping_maximum


def test_three_points_are_enough_and_the_base_gain_joins_the_range() -> None:
    # the grid holds the base K_D (20) as well, so the range reaches down to it
    opt = pd_optimum(two_mass(), kd_min=150.0, kd_max=400.0, points=3)
    assert opt.kd_range == (20.0, 400.0)
    np.testing.assert_array_equal(opt.curve_kd, [20.0, 210.0, 400.0])
    assert opt.interior_damping_maximum
    np.testing.assert_allclose(opt.zeta_opt, max(zeta_direct(two_mass(), k) for k in np.linspace(270, 290, 201)),
                               rtol=1e-6)


@pytest.mark.parametrize("kw, field", [
    ({"points": 2}, "points"), ({"points": 2002}, "points"),
    ({"kd_min": -1.0}, "kd_max"), ({"kd_min": 50.0, "kd_max": 50.0}, "kd_max"),
    ({"kd_max": 2e12}, "kd_max"), ({"kd_min": np.nan}, "kd_max"),
])
def test_bad_requests_are_refused(rig: Any, kw: dict, field: str) -> None:
    with pytest.raises(InvalidParameterError) as err:
        pd_optimum(rig, **kw)
    assert err.value.field == field


def test_rig_without_a_tool_mode_or_rank_one_loop_is_refused() -> None:
    with pytest.raises(InvalidParameterError) as err:
        pd_optimum(two_mass(tool=False))
    assert err.value.field == "mode_criterion"
    with pytest.raises(InvalidParameterError) as err:
        pd_optimum(two_mass(rank_two=True))
    assert err.value.field == "actuators[0]"


def test_a_passive_channel_has_no_b_max(rig: Any) -> None:
    # the driving-point mobility (velocity of m2 per force on m2) of a passive chain is
    # positive real: Re G >= 0 everywhere, so no finite b_max
    with pytest.raises(InvalidParameterError) as err:
        pd_optimum(rig, output="dy_t", points=5)
    assert err.value.field == "output"


def test_an_unstable_end_of_the_range_is_named() -> None:
    # negative damping on m1 (c1 = -3): unstable below K_D = 3 N s/m
    with pytest.raises(UnstableModelError) as err:
        pd_optimum(two_mass(kd_base=20.0, c1=-3.0), kd_min=1.0, kd_max=100.0, points=5)
    assert err.value.field == "kd_min"


@pytest.mark.parametrize("lo, hi, ok", [
    (0.0, 1e-6, True), (0.0, 0.99e-6, False), (1.0, 1e12, True), (1.0, 1.0000001e12, False),
    (-1e-300, 1.0, False), (0.0, np.inf, False), (np.inf, np.inf, False), (3.0, 2.0, False),
])
def test_kd_range_bounds(lo: float, hi: float, ok: bool) -> None:
    rig = SimpleNamespace(kd_base_Ns_per_m=10.0)
    if ok:
        assert kd_range(rig, lo, hi) == (lo, hi)
    else:
        with pytest.raises(InvalidParameterError) as err:
            kd_range(rig, lo, hi)
        assert err.value.field == "kd_max"


def test_kd_range_defaults() -> None:
    assert kd_range(SimpleNamespace(kd_base_Ns_per_m=10.0)) == (pytest.approx(0.2, rel=1e-15), 50.0)
    assert kd_range(SimpleNamespace(kd_base_Ns_per_m=10.0), kd_min=1.0) == (1.0, 50.0)
    assert kd_range(SimpleNamespace(kd_base_Ns_per_m=10.0), kd_max=7.0) == (pytest.approx(0.2, rel=1e-15), 7.0)
    with pytest.raises(InvalidParameterError):
        kd_range(SimpleNamespace(kd_base_Ns_per_m=None))


def test_fast_channel_equals_a_direct_solve_and_its_derivative(rig: Any) -> None:
    A0, A1 = rig.kd_affine()
    b, c = np.array([0, 0, -1.0, 0]), np.array([0, 0, 1.0, 0])
    m = rig.model
    ch = _KdChannel(A0, b, c, m.B[:, 1], m.C[1], 3e-5)
    w = np.array([50.0, 176.0, 359.0, 1000.0])
    g, dg = ch.sums(w)
    for K in (0.0, 20.0, 280.0):
        G, dG = _KdChannel.closed(K, g, dg, ch.d)
        ref = np.array([ch.direct(K, x) for x in w])
        np.testing.assert_allclose(G, ref, rtol=1e-10)
        np.testing.assert_allclose(G.real, re_g_direct(rig, K, w) + 3e-5, rtol=1e-10)
        h = 1e-6 * w
        fd = (np.array([ch.direct(K, x) for x in w + h]) - np.array([ch.direct(K, x) for x in w - h])) / (2 * h)
        np.testing.assert_allclose(dG, fd, rtol=1e-6)
    # many frequencies, more than one chunk (400000 / n frequencies each)
    wl = np.linspace(1.0, 2000.0, 100_001 + 7)
    gl, _ = ch.sums(wl)
    idx = [0, 99_999, 100_000, 100_001, wl.size - 1]
    np.testing.assert_allclose(gl[1, 1, idx], [ch.direct(0.0, x) - 3e-5 for x in wl[idx]], rtol=1e-10)


def test_verification_of_b_max_refuses_a_disagreement(rig: Any) -> None:
    A0, _ = rig.kd_affine()
    m = rig.model
    ch = _KdChannel(A0, np.array([0, 0, -1.0, 0]), np.array([0, 0, 1.0, 0]), m.B[:, 1], m.C[1], 0.0)
    ref = ch.direct(20.0, 360.0)
    _verify_b(ch, 20.0, 360.0, ref.real + 5e-8 * abs(ref))
    with pytest.raises(NotConvergedError) as err:
        _verify_b(ch, 20.0, 360.0, ref.real + 2e-7 * abs(ref))
    assert err.value.field == "model"
    with pytest.raises(NotConvergedError):
        _verify_b(ch, 20.0, 360.0, ref.real - 2e-7 * abs(ref))


def test_single_pole_converges_to_the_eigenvalue(rig: Any) -> None:
    from app.engine.stability.rootlocus import RankOneLoop

    A0, A1 = rig.kd_affine()
    b, c = np.array([0, 0, -1.0, 0]), np.array([0, 0, 1.0, 0])
    loop = RankOneLoop.build(A0, b, c)
    p0 = tool_pole(A0 + 100.0 * A1)
    p = pdm._single_pole(loop, p0, 120.0)
    np.testing.assert_allclose(p, tool_pole(A0 + 120.0 * A1), rtol=1e-12)


def test_an_unknown_unit_gives_no_published_comparison(opt: Any) -> None:
    from dataclasses import replace

    pub = replace(opt, b_max_unit="lb/furlong").to_dict()["published"]
    assert pub["b_max_base_here_N_per_mm"] is None and pub["b_max_opt_here_N_per_mm"] is None


def test_default_curve_has_41_points(rig: Any) -> None:
    assert pd_optimum(rig).curve_kd.size == 41


def test_an_unstable_upper_end_is_named() -> None:
    # K_D feeding velocity back with the wrong sign: unstable above about 2.1 N s/m, so only
    # the last gain of the grid (2.5) is unstable
    rig = two_mass(kd_base=0.5, a1_sign=1.0)
    A0, A1 = rig.kd_affine()
    assert np.linalg.eigvals(A0 + 1.9 * A1).real.max() < 0 < np.linalg.eigvals(A0 + 2.5 * A1).real.max()
    with pytest.raises(UnstableModelError) as err:
        pd_optimum(rig, kd_min=0.1, kd_max=2.5, points=5)
    assert err.value.field == "kd_max"


def test_maximum_at_the_second_gain_is_interior() -> None:
    # gains 20 (the base), 270, 435, 600: the damping peaks at 270 of them
    rig = two_mass()
    opt = pd_optimum(rig, kd_min=270.0, kd_max=600.0, points=3)
    assert opt.interior_damping_maximum
    res = scipy.optimize.minimize_scalar(lambda k: -zeta_direct(rig, k), bounds=(200.0, 300.0), method="bounded",
                                         options={"xatol": 1e-10})
    np.testing.assert_allclose(opt.kd_opt, res.x, rtol=1e-5)


def test_maximum_at_the_first_gain_is_that_gain() -> None:
    # the base K_D 300 is above the optimum (about 280): the damping falls over 300..900 and
    # the optimum is the lower end itself (bounded Brent never evaluates it)
    rig = two_mass(kd_base=300.0)
    opt = pd_optimum(rig, kd_min=300.0, kd_max=900.0, points=3)
    assert not opt.interior_damping_maximum
    assert opt.kd_opt == 300.0
    np.testing.assert_allclose(opt.zeta_opt, zeta_direct(rig, 300.0), rtol=1e-10)


def test_results_do_not_depend_on_the_state_scaling(opt: Any) -> None:
    # the same chain with its states in other units (x1 in mm, v1 in hm/s): the balancing
    # inside the fast channel must undo it exactly
    base = two_mass()
    A0, A1 = base.kd_affine()
    T = np.diag([1e3, 1.0, 1e-2, 1.0])
    Ti = np.linalg.inv(T)
    m = base.model
    model = type(m).from_arrays(T @ m.A @ Ti, T @ m.B, m.C @ Ti, m.D, inputs=m.inputs, outputs=m.outputs)
    scaled = SimpleNamespace(kd_affine=lambda: (T @ A0 @ Ti, T @ A1 @ Ti), tool_mode_index=1, kd_base_Ns_per_m=20.0,
                             model=model, tool_mode=base.tool_mode)
    s = pd_optimum(scaled, points=11)
    np.testing.assert_allclose(s.kd_opt, opt.kd_opt, rtol=1e-7)
    np.testing.assert_allclose([s.b_max_at_opt, s.b_max_base, s.b_max_max], [opt.b_max_at_opt, opt.b_max_base,
                                                                              opt.b_max_max], rtol=1e-9)
    np.testing.assert_allclose(s.curve_b_max, opt.curve_b_max, rtol=1e-9)
    assert s.pinning_zero == pytest.approx(opt.pinning_zero, rel=1e-9)


@pytest.mark.parametrize("which", ["base", "curve", "opt", "best"])
def test_every_reported_b_max_is_checked_by_a_direct_solve(monkeypatch: pytest.MonkeyPatch, rig: Any, opt: Any,
                                                           which: str) -> None:
    # a direct solve that disagrees (by 1e-6) at one of the reported gains must be noticed
    target = {"base": 20.0, "curve": float(opt.curve_kd[3]), "opt": opt.kd_opt, "best": opt.kd_for_max_b_max}[which]
    real = _KdChannel.direct

    def direct(self: Any, K: float, omega: float) -> complex:
        ref = real(self, K, omega)
        return ref + 1e-6 * abs(ref) if abs(K - target) <= 1e-12 * target else ref

    monkeypatch.setattr(_KdChannel, "direct", direct)
    with pytest.raises(NotConvergedError) as err:
        pd_optimum(rig, points=11)
    assert err.value.field == "model"


@pytest.mark.parametrize("error, refused", [(2e-9, True), (1e-10, False)])
def test_the_optimal_pole_is_checked_by_a_direct_eig(monkeypatch: pytest.MonkeyPatch, rig: Any, error: float,
                                                    refused: bool) -> None:
    real = pdm._single_pole
    monkeypatch.setattr(pdm, "_single_pole", lambda loop, s0, k: real(loop, s0, k) * (1 + error))
    if refused:
        with pytest.raises(NotConvergedError) as err:
            pd_optimum(rig, points=11)
        assert err.value.field == "model"
    else:
        pd_optimum(rig, points=11)


def test_fast_minimum_of_a_monotone_channel_is_the_first_grid_point() -> None:
    # G = -1 / (s + 1): Re G = -1 / (1 + omega^2) rises monotonically, so no bracket exists and
    # the minimum is the grid's first point
    from app.engine.stability.pdopt import _b_max_fast

    ch = _KdChannel(np.array([[-1.0]]), np.zeros(1), np.zeros(1), np.ones(1), -np.ones(1), 0.0)
    w = np.geomspace(0.01, 100.0, 200)
    g, dg = ch.sums(w)
    m, wc = _b_max_fast(ch, 0.0, w, g, dg)
    assert wc == 0.01 and m == pytest.approx(-1.0 / (1.0 + 1e-4), rel=1e-14)


def test_fast_minimum_of_a_single_mode_against_the_closed_form() -> None:
    # Re of 1 / (k - m w^2 + j c w) is least above the resonance; its minimum from the formula
    from app.engine.stability.pdopt import _b_max_fast

    m_, c_, k_ = 0.5, 2.0, 2e4
    A0 = np.array([[0.0, 1.0], [-k_ / m_, -c_ / m_]])
    ch = _KdChannel(A0, np.zeros(2), np.zeros(2), np.array([0.0, 1 / m_]), np.array([1.0, 0.0]), 0.0)
    w = np.geomspace(10.0, 2000.0, 400)
    g, dg = ch.sums(w)
    got, wc = _b_max_fast(ch, 0.0, w, g, dg)

    def re(x: float) -> float:
        return (k_ - m_ * x * x) / ((k_ - m_ * x * x) ** 2 + (c_ * x) ** 2)

    res = scipy.optimize.minimize_scalar(re, bounds=(200.0, 210.0), method="bounded", options={"xatol": 1e-12})
    np.testing.assert_allclose(got, res.fun, rtol=1e-12)
    np.testing.assert_allclose(wc, res.x, rtol=1e-8)
    with pytest.raises(InvalidParameterError) as err:
        pos = _KdChannel(A0, np.zeros(2), np.zeros(2), np.array([0.0, 1 / m_]), np.array([0.0, 1.0]), 0.0)
        gp, dgp = pos.sums(w)
        _b_max_fast(pos, 0.0, w, gp, dgp)  # a velocity per force: Re >= 0
    assert err.value.field == "output"


def test_pinning_follows_the_branch_to_1000_times_a_small_last_gain() -> None:
    opt = pd_optimum(two_mass(kd_base=1e-4), points=5)
    assert opt.kd_range[1] < 1.0
    assert opt.pinning_kd == pytest.approx(1000.0 * opt.kd_range[1], rel=1e-14)
