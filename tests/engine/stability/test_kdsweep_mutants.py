"""The design page's K_D sweep (app/engine/stability/kdsweep.py) pinned against independent
computations (issue 18, docs/testing.md): a direct eig of A0 + K A1 at every gain, the
generic b_max and frequency response of rig.with_kd(K), the open-loop poles eig(A0) and the
loop's transmission zeros (a generalized eigenvalue problem of the rank-one K_D term), the
documented grids (the K_D grid, the FRF's log grid, the lobe speed range) and the refusals.
One small sweep (4 gains plus the three named ones) keeps every mutant's run short.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg

from app.engine.core.errors import InvalidParameterError
from app.engine.core.frequency import frequency_response
from app.engine.stability import kdsweep
from app.engine.stability.bmax import b_max
from app.engine.stability.kdsweep import KDSweep, kd_sweep
from app.engine.stability.pdopt import pd_optimum
from app.engine.structure.rig import RigModel, build_rig, load_preset
from tests.engine.stability.lobe_reference import brute_force_turning_boundary

POINTS, FRF_POINTS, LOBE_POINTS = 4, 12, 15


@pytest.fixture(scope="module")
def rig() -> RigModel:
    return build_rig(load_preset("seed-rig"))


@pytest.fixture(scope="module")
def sweep(rig: RigModel) -> KDSweep:
    return kd_sweep(rig, points=POINTS, frf_points=FRF_POINTS, lobe_points=LOBE_POINTS)


@pytest.mark.parametrize(("kw", "field", "msg"), [
    ({"points": 2}, "points", "points must be between 3 and 401"),
    ({"points": 402}, "points", "points must be between 3 and 401"),
    ({"frf_points": 9}, "frf_points", "frf_points must be between 10 and 2000"),
    ({"frf_points": 2001}, "frf_points", "frf_points must be between 10 and 2000"),
    ({"lobe_points": 9}, "lobe_points", "lobe_points must be between 10 and 2000"),
    ({"lobe_points": 2001}, "lobe_points", "lobe_points must be between 10 and 2000"),
])
def test_refusals_of_the_sizes(kw: dict, field: str, msg: str) -> None:
    # refused before any computation: no rig needed
    with pytest.raises(InvalidParameterError) as e:
        kd_sweep(None, **kw)
    assert e.value.field == field and str(e.value) == msg
    assert kdsweep.MAX_POINTS == 401


def test_every_check_of_the_sweep(rig: RigModel, sweep: KDSweep) -> None:
    """All the checks below at once: mutmut attributes a module fixture's call of kd_sweep to
    the first test that uses it and runs only that test against kd_sweep's mutants."""
    test_grid_is_the_even_grid_plus_the_named_gains(rig, sweep)
    test_poles_zeros_and_open_loop_poles_in_the_default_radius(rig, sweep)
    test_frf_grid(sweep)
    test_to_dict(sweep)
    test_to_dict_of_an_infinite_boundary_and_no_pinning_zero(sweep)
    test_lobe_envelope_bounds_and_speeds(sweep)
    test_lobe_envelope_against_a_brute_force_scan(rig, sweep)
    for which in ("first", "last"):
        test_b_max_and_frf_against_the_closed_loop(rig, sweep, which)


@pytest.mark.parametrize("radius", [0.0, float("nan")])
def test_refusal_of_the_radius(rig: RigModel, radius: float) -> None:
    with pytest.raises(InvalidParameterError) as e:
        kd_sweep(rig, points=3, frf_points=10, lobe_points=10, radius_rad_s=radius)
    assert e.value.field == "radius_rad_s" and str(e.value) == "radius_rad_s must be > 0"


def test_grid_is_the_even_grid_plus_the_named_gains(rig: RigModel, sweep: KDSweep) -> None:
    opt = pd_optimum(rig)
    lo, hi = opt.kd_range
    expected = np.unique(np.concatenate([np.linspace(lo, hi, POINTS), [opt.kd_base, opt.kd_opt,
                                                                         opt.kd_for_max_b_max]]))
    np.testing.assert_array_equal(sweep.kd_Ns_per_m, expected)
    assert (sweep.kd_base, sweep.kd_opt, sweep.kd_for_max_b_max, sweep.zeta_opt) == (
        opt.kd_base, opt.kd_opt, opt.kd_for_max_b_max, opt.zeta_opt)
    assert sweep.pinning_zero == opt.pinning_zero
    kd = list(sweep.kd_Ns_per_m)
    assert sweep.b_max_base == sweep.b_max[kd.index(opt.kd_base)]
    assert sweep.b_max_at_opt == sweep.b_max[kd.index(opt.kd_opt)]
    assert sweep.b_max_max == sweep.b_max[kd.index(opt.kd_for_max_b_max)]
    np.testing.assert_allclose([sweep.b_max_base, sweep.b_max_at_opt, sweep.b_max_max],
                               [opt.b_max_base, opt.b_max_at_opt, opt.b_max_max], rtol=1e-9)


def test_poles_zeros_and_open_loop_poles_in_the_default_radius(rig: RigModel, sweep: KDSweep) -> None:
    A0, A1 = rig.kd_affine()
    tool = abs(rig.tool_mode.pole)
    assert sweep.radius_rad_s == pytest.approx(4.0 * tool, rel=1e-12)
    r = sweep.radius_rad_s
    assert sweep.n_branches_total == A0.shape[0]
    for i, K in enumerate(sweep.kd_Ns_per_m):
        A = A0 + K * A1
        eig = np.linalg.eigvals(A)
        band = eig[np.abs(eig) <= r]
        got = sweep.poles[i]
        assert got.size == band.size
        tol = 10 * np.finfo(float).eps * np.linalg.norm(A, 2)
        for p in got:
            assert np.min(np.abs(eig - p)) <= max(1e-8 * abs(p), tol)
        j = sweep.labels.index("tool_bending")
        assert sweep.tool_zeta[i] == pytest.approx(-got[j].real / abs(got[j]), rel=1e-12)
    # the tool branch at the base K_D is the rig's tool mode
    ib = list(sweep.kd_Ns_per_m).index(sweep.kd_base)
    j = sweep.labels.index("tool_bending")
    tp = rig.tool_mode.pole
    assert abs(sweep.poles[ib, j] - complex(tp.real, abs(tp.imag))) <= 1e-7 * tool
    assert sorted(x for x in sweep.labels if x) == ["pitching", "pitching_conjugate", "tool_bending",
                                                    "tool_bending_conjugate"]
    # open-loop poles: eig(A0) within the radius
    e0 = np.linalg.eigvals(A0)
    e0 = e0[np.abs(e0) <= r]
    assert sweep.open_loop_poles.size == e0.size
    for p in sweep.open_loop_poles:
        assert np.min(np.abs(e0 - p)) <= 1e-8 * max(abs(p), 1.0)
    # zeros: A1 = b c^T; the finite z with det [[A0 - z I, b], [c^T, 0]] = 0, within the radius
    U, s, Vt = np.linalg.svd(A1)
    b, c = U[:, 0] * s[0], Vt[0]
    n = A0.shape[0]
    Mm = np.block([[A0, b[:, None]], [c[None, :], np.zeros((1, 1))]])
    Nn = np.block([[np.eye(n), np.zeros((n, 1))], [np.zeros((1, n + 1))]])
    z = scipy.linalg.eigvals(Mm, Nn)
    z = z[np.isfinite(z)]
    z = z[np.abs(z) <= r]
    assert sweep.zeros.size == z.size and sweep.zeros.size > 0
    for q in sweep.zeros:
        assert np.min(np.abs(z - q)) <= 1e-5 * max(abs(q), 1.0)
    assert sweep.direct_check_gains == 12 and sweep.direct_check_max_rel_error < 1e-6


@pytest.mark.parametrize("which", ["first", "last"])
def test_b_max_and_frf_against_the_closed_loop(rig: RigModel, sweep: KDSweep, which: str) -> None:
    i = 0 if which == "first" else sweep.kd_Ns_per_m.size - 1
    sys = rig.with_kd(float(sweep.kd_Ns_per_m[i]))
    ref = b_max(sys, "y_t", "w")
    assert sweep.b_max[i] == pytest.approx(ref.b_max, rel=1e-7)
    assert sweep.chatter_frequency_rad_s[i] == pytest.approx(ref.chatter_frequency_rad_s, rel=1e-5)
    G = frequency_response(sys, sweep.frf_omega_rad_s, outputs=["y_t"], inputs=["w"])[0, 0]
    np.testing.assert_allclose(sweep.frf[i], G, rtol=1e-8, atol=1e-12 * np.max(np.abs(G)))
    assert sweep.b_max_unit == "N/m" and sweep.frf_unit == "m/N"
    assert (sweep.output, sweep.input) == ("y_t", "w")


def test_frf_grid(sweep: KDSweep) -> None:
    w = sweep.frf_omega_rad_s
    assert w.size == FRF_POINTS and sweep.frf.shape == (sweep.kd_Ns_per_m.size, FRF_POINTS)
    # log-spaced from a fifth of the slowest nonzero pole of the band at the lowest K_D ...
    near = np.abs(sweep.poles[0])
    assert w[0] == pytest.approx(0.2 * np.min(near[near > 0]), rel=1e-12)
    # ... to the radius (4 |tool| < 10 |tool|)
    assert w[-1] == pytest.approx(sweep.radius_rad_s, rel=1e-12)
    np.testing.assert_allclose(np.diff(np.log(w)), np.log(w[-1] / w[0]) / (FRF_POINTS - 1), rtol=1e-9)


def test_lobe_envelope_bounds_and_speeds(sweep: KDSweep) -> None:
    speeds = sweep.lobe_speed_rpm
    assert speeds.size == LOBE_POINTS and sweep.lobe_b_lim.shape == (sweep.kd_Ns_per_m.size, LOBE_POINTS)
    assert np.all(np.diff(speeds) > 0)
    for i in range(sweep.kd_Ns_per_m.size):
        env = sweep.lobe_b_lim[i]
        # the envelope is a stability boundary: never below b_max, and it reaches it (within
        # the speed grid's resolution) where a lobe's minimum falls
        assert np.all(env >= sweep.b_max[i] * (1 - 1e-9))
        assert np.min(env) <= 1.1 * sweep.b_max[i]


def brute_force_envelope(sys, speeds_rpm: np.ndarray, radius: float) -> np.ndarray:  # noqa: ANN001
    """The turning boundary of g_yt,w from its definition on a dense grid (0.002 rad/s within
    8 rad/s of every closed-loop pole in the band, 0.05 rad/s elsewhere up to the band's
    radius): the smallest -1 / (2 Re G) where omega 60 / n - epsilon crosses a multiple of 2 pi
    with Re G < 0 (epsilon's own 2 pi wraps excluded)."""
    lam = np.linalg.eigvals(sys.A)
    lam = lam[(lam.imag > 0) & (np.abs(lam) < radius)]
    w = np.concatenate([np.linspace(1.0, radius, 40001)]
                       + [np.arange(abs(p) - 8.0, abs(p) + 8.0, 0.002) for p in lam])
    w = np.unique(w[(w > 0) & (w <= radius)])
    return brute_force_turning_boundary(w, frequency_response(sys, w, ["y_t"], ["w"]).reshape(-1), speeds_rpm)


def test_lobe_envelope_against_a_brute_force_scan(rig: RigModel, sweep: KDSweep) -> None:
    """The envelope of every K_D against the definition (it read 12 and 22 times too high at
    two speeds of the lowest K_D before lobes.py kept the crossings next to a resonance)."""
    for i, kd in enumerate(sweep.kd_Ns_per_m):
        exact = brute_force_envelope(rig.with_kd(float(kd)), sweep.lobe_speed_rpm, sweep.radius_rad_s)
        assert np.all(np.isfinite(exact)) and np.all(np.isfinite(sweep.lobe_b_lim[i]))
        ratio = sweep.lobe_b_lim[i] / exact
        # the lowest K_D's 0.15 % mode is the hardest for the 41-points-per-mode grid (1.08 at
        # a lobe's flank); every other gain is within 0.5 %
        assert 0.99 < ratio.min() and ratio.max() < (1.1 if i == 0 else 1.01), (kd, ratio)


def test_to_dict(sweep: KDSweep) -> None:
    d = sweep.to_dict()
    json.dumps(d, allow_nan=False)
    assert d["kd_unit"] == "N s/m" and d["b_max_verify_rtol"] == 1e-7 == kdsweep.B_MAX_VERIFY_RTOL
    assert d["kd_Ns_per_m"] == sweep.kd_Ns_per_m.tolist()
    for key in ("kd_base", "kd_opt", "kd_for_max_b_max", "zeta_opt", "b_max_base", "b_max_at_opt", "b_max_max",
                "b_max_unit", "n_branches_total", "radius_rad_s", "direct_check_max_rel_error",
                "direct_check_gains"):
        assert d[key] == getattr(sweep, key), key
    assert d["tool_zeta"] == sweep.tool_zeta.tolist() and d["b_max"] == sweep.b_max.tolist()
    assert d["chatter_frequency_rad_s"] == sweep.chatter_frequency_rad_s.tolist()
    assert len(d["branches"]) == sweep.poles.shape[1]
    for j, br in enumerate(d["branches"]):
        assert br == {"label": sweep.labels[j], "real": sweep.poles[:, j].real.tolist(),
                      "imag": sweep.poles[:, j].imag.tolist()}
    assert d["zeros"] == [{"real": float(z.real), "imag": float(z.imag)} for z in sweep.zeros]
    assert d["open_loop_poles"] == [{"real": float(z.real), "imag": float(z.imag)} for z in sweep.open_loop_poles]
    assert d["pinning_zero"] == {"real": sweep.pinning_zero.real, "imag": sweep.pinning_zero.imag}
    assert d["frf"] == {"output": "y_t", "input": "w", "unit": "m/N", "omega_rad_s": sweep.frf_omega_rad_s.tolist(),
                        "real": sweep.frf.real.tolist(), "imag": sweep.frf.imag.tolist()}
    assert d["lobes"]["spindle_speed_rpm"] == sweep.lobe_speed_rpm.tolist()
    assert d["lobes"]["b_lim_unit"] == "N/m"
    for row, ref in zip(d["lobes"]["b_lim"], sweep.lobe_b_lim, strict=True):
        assert row == [None if not np.isfinite(v) else float(v) for v in ref]


def test_to_dict_of_an_infinite_boundary_and_no_pinning_zero(sweep: KDSweep) -> None:
    import dataclasses

    lob = sweep.lobe_b_lim.copy()
    lob[0, 1] = np.inf
    s = dataclasses.replace(sweep, lobe_b_lim=lob, pinning_zero=None)
    d = s.to_dict()
    json.dumps(d, allow_nan=False)
    assert d["pinning_zero"] is None
    assert d["lobes"]["b_lim"][0][1] is None and d["lobes"]["b_lim"][0][0] == float(lob[0, 0])
    assert all(v is not None for v in d["lobes"]["b_lim"][1])


def test_a_radius_beyond_ten_tool_poles(rig: RigModel) -> None:
    # the FRF ends at 10 |tool| when the radius is larger; the branches are those within it
    s = kd_sweep(rig, points=3, frf_points=10, lobe_points=10, radius_rad_s=8000.0)
    tool = abs(rig.tool_mode.pole)
    assert s.radius_rad_s == 8000.0 and 10 * tool < 8000.0
    assert s.frf_omega_rad_s[-1] == pytest.approx(10.0 * tool, rel=1e-12)
    A0, A1 = rig.kd_affine()
    eig = np.linalg.eigvals(A0 + s.kd_Ns_per_m[0] * A1)
    assert s.poles.shape[1] == np.count_nonzero(np.abs(eig) <= 8000.0)


def test_lobe_speed_range_from_the_base_design(rig: RigModel, sweep: KDSweep) -> None:
    """The documented range of lobes_from_mu (turning, one tooth, 12 lobes) at the base K_D,
    from a dense scan of G = frequency_response(rig.with_kd(base)) up to the radius: from the
    lowest speed of lobe 11 to 1.2 x the highest of lobe 0, over the chatter frequencies with
    Re G < 0 and depth -1 / (2 Re G) within 20 x its minimum; 2 % for the grids' resolution."""
    w = np.linspace(1.0, sweep.radius_rad_s, 40001)
    G = frequency_response(rig.with_kd(sweep.kd_base), w, outputs=["y_t"], inputs=["w"])[0, 0]
    neg = G.real < 0
    depth = np.where(neg, -1.0 / (2 * np.where(neg, G.real, -1.0)), np.inf)
    phase = np.mod(np.pi + 2 * np.angle(-G), 2 * np.pi)
    keep = neg & (phase > 1e-9) & (depth <= 20 * np.min(depth))
    hi = 1.2 * np.max(60 * w[keep] / phase[keep])
    lo = np.min(60 * w[keep] / (2 * np.pi * 11 + phase[keep]))
    assert sweep.lobe_speed_rpm[0] == pytest.approx(lo, rel=0.02)
    assert sweep.lobe_speed_rpm[-1] == pytest.approx(hi, rel=0.02)
    # log spaced
    np.testing.assert_allclose(np.diff(np.log(sweep.lobe_speed_rpm)),
                               np.log(sweep.lobe_speed_rpm[-1] / sweep.lobe_speed_rpm[0]) / (LOBE_POINTS - 1),
                               rtol=1e-9)


def test_range_is_passed_to_the_pd_optimum(rig: RigModel) -> None:
    s = kd_sweep(rig, 50.0, 600.0, 3, "y_t", "u", frf_points=10, lobe_points=10)
    opt = pd_optimum(rig, 50.0, 600.0, 41, "y_t", "u")
    lo, hi = opt.kd_range
    expected = np.unique(np.concatenate([np.linspace(lo, hi, 3), [opt.kd_base, opt.kd_opt, opt.kd_for_max_b_max]]))
    np.testing.assert_array_equal(s.kd_Ns_per_m, expected)
    assert s.input == "u" and s.b_max_max == pytest.approx(opt.b_max_max, rel=1e-9)
