"""The cost estimators follow the forms stated in app.engine.core.cost (mutation tests).

Each estimate is recomputed here from the module's documented construction (the sizes it
names: n x n complex decompositions, an n x F resolvent per input, four Python floats of
32 bytes per channel and frequency, n**3 per eigenproblem, ...) and its published constants,
at sizes where every term matters (the terms differ in their powers of the sizes, so one
wrong term changes the total). The memory is checked per term by differences in one size.
"""

from __future__ import annotations

import pytest

from app.engine.core import cost as C

MB = 2.0**20
C16 = 16.0 / MB


def close(a: float, b: float) -> bool:
    return a == pytest.approx(b, rel=1e-12, abs=0.0)


def total(memory: float, seconds: float) -> tuple[float, float]:
    return C.SAFETY * (C.BASE_MB + memory), C.SAFETY * seconds


SIZES = [(3, 7, 2, 5), (40, 1000, 4, 2), (150, 20, 1, 1)]


@pytest.mark.parametrize("n,F,o,i", SIZES)
def test_frequency_response(n: int, F: int, o: int, i: int) -> None:
    k = o * i
    mem = C16 * (8 * n * n + n * F * i) + 4 * 32 * F * k / MB
    sec = 0.01 + C.EIG_S_PER_N3 * n**3 + C.FRF_S_PER_POINT * n * F * (o + i) + 2e-6 * F * k
    c = C.frequency_response(n, F, o, i)
    want = total(mem, sec)
    assert isinstance(c, C.Cost) and close(c.memory_mb, want[0]) and close(c.seconds, want[1])
    # one more frequency: an n-vector per input (complex) and four floats per channel
    d = C.frequency_response(n, F + 1, o, i).memory_mb - c.memory_mb
    assert d == pytest.approx(C.SAFETY * (16 * n * i + 128 * k) / MB, rel=1e-9)
    assert str(n) in c.what and str(F) in c.what


@pytest.mark.parametrize("n,pts,lobes", [(4, 500, 0), (30, 200, 40), (120, 7, 3)])
def test_stability(n: int, pts: int, lobes: int) -> None:
    mem = C.STABILITY_MB_FIXED + C.STABILITY_MB_PER_N * n + C16 * 12 * n * n + 32 * (lobes + 1) * pts * 4 / MB
    sec = 0.05 + C.STABILITY_S_PER_N2 * n**2 + C.EIG_S_PER_N3 * n**3 + 1e-5 * (lobes + 1) * pts
    c = C.stability(n, pts, lobes)
    want = total(mem, sec)
    assert close(c.memory_mb, want[0]) and close(c.seconds, want[1])
    assert str(n) in c.what


def test_stability_defaults_are_500_envelope_points_and_no_lobes() -> None:
    assert C.stability(10) == C.stability(10, 500, 0)
    assert C.stability(10).seconds != C.stability(10, 499, 0).seconds
    assert C.stability(10).seconds != C.stability(10, 500, 1).seconds


@pytest.mark.parametrize("n,pts", [(4, 200), (60, 31), (186, 3)])
def test_root_locus_and_the_rig_estimates(n: int, pts: int) -> None:
    rl = C.root_locus(n, pts)
    want = total(C16 * (10 * n * n + 4 * pts * n), pts * (C.LOCUS_S_PER_N3 * n**3 + C.LOCUS_S_PER_POINT))
    assert close(rl.memory_mb, want[0]) and close(rl.seconds, want[1])
    red = C.reduce(n)
    want = total(C16 * 12 * n * n, 0.1 + C.REDUCE_S_PER_N3 * n**3)
    assert close(red.memory_mb, want[0]) and close(red.seconds, want[1])
    b = C.rig_build(n)
    want_b = total(C16 * 24 * n * n, C.BUILD_S_PER_N3 * n**3)
    assert close(b.memory_mb, want_b[0]) and close(b.seconds, want_b[1])
    rr = C.rig_root_locus(n, pts)
    assert close(rr.memory_mb, max(want_b[0], rl.memory_mb)) and close(rr.seconds, want_b[1] + rl.seconds)
    pd = C.pd_optimum(n, pts)
    pd_mem = C.SAFETY * (C.BASE_MB + C16 * (16 * n * n + 4 * pts * n))
    assert close(pd.memory_mb, max(want_b[0], pd_mem))
    assert close(pd.seconds, want_b[1] + C.SAFETY * C.PD_S_PER_N3 * pts * n**3)
    kd = C.kd_sweep(n, pts)
    assert close(kd.memory_mb, pd.memory_mb) and close(kd.seconds, pd.seconds)
    for c in (rl, red, b, rr, pd, kd):
        assert str(n) in c.what


def test_the_rig_locus_takes_the_larger_memory_of_build_and_locus() -> None:
    # few gains: the build's 24 n^2 dominates the locus's 10 n^2 + 4 F n; many gains: the locus
    n = 10
    assert close(C.rig_root_locus(n, 2).memory_mb, C.rig_build(n).memory_mb)
    assert close(C.rig_root_locus(n, 10**4).memory_mb, C.root_locus(n, 10**4).memory_mb)
    assert close(C.pd_optimum(n, 2).memory_mb, C.rig_build(n).memory_mb)
    assert C.pd_optimum(n, 10**4).memory_mb > C.rig_build(n).memory_mb


@pytest.mark.parametrize("n,ev,pts,ch", [(20, 30, 0, 0), (186, 200, 600, 4), (7, 3, 5, 2)])
def test_calibrate(n: int, ev: int, pts: int, ch: int) -> None:
    b = C.rig_build(n)
    per = C.SAFETY * (C.CALIBRATE_S_PER_N3 * n**3 + 5e-3)
    mem = b.memory_mb
    if pts:
        frf = C.frequency_response(n, pts, ch, 1)
        per += frf.seconds
        mem += frf.memory_mb
    c = C.calibrate(n, ev, pts, ch)
    assert close(c.memory_mb, mem) and close(c.seconds, b.seconds + per * (ev + 1))
    assert str(n) in c.what and str(ev) in c.what


def test_calibrate_defaults_to_a_modal_calibration() -> None:
    assert C.calibrate(20, 30) == C.calibrate(20, 30, 0, 0)
    assert C.calibrate(20, 30).seconds < C.calibrate(20, 30, 1, 1).seconds


@pytest.mark.parametrize("order,pts,ch,auto", [(6, 400, 4, False), (12, 2000, 4, True), (3, 50, 1, False)])
def test_identify(order: int, pts: int, ch: int, auto: bool) -> None:
    cols, rows = order * (ch + 1), pts * ch
    mem = 16 * rows * cols * 3 / MB
    sec = (C.AUTO_FITS if auto else 1.0) * (0.05 + C.IDENTIFY_S_PER_UNIT * rows * cols**2)
    c = C.identify(order, pts, ch, auto)
    want = total(mem, sec)
    assert close(c.memory_mb, want[0]) and close(c.seconds, want[1])
    assert str(order) in c.what and str(pts) in c.what


def test_identify_is_one_fit_unless_auto() -> None:
    one, auto = C.identify(8, 600, 2), C.identify(8, 600, 2, auto=True)
    assert one == C.identify(8, 600, 2, False)
    assert close(auto.seconds, C.AUTO_FITS * one.seconds) and close(auto.memory_mb, one.memory_mb)
    assert auto.what != one.what


@pytest.mark.parametrize("n,pts,ch", [(20, 400, 4), (6, 2000, 1), (60, 10, 2)])
def test_diagnose(n: int, pts: int, ch: int) -> None:
    k = pts * ch
    mem = C.DIAGNOSE_MB_PER_POINT * k + C16 * 24 * n * n
    sec = (C.DIAGNOSE_S_FIXED + C.DIAGNOSE_S_PER_POINT * k + C.DIAGNOSE_S_PER_STATE_POINT * n * k
           + C.DIAGNOSE_S_PER_N3 * n**3)
    c = C.diagnose(n, pts, ch)
    want = total(mem, sec)
    assert close(c.memory_mb, want[0]) and close(c.seconds, want[1])
    assert str(n) in c.what and str(pts) in c.what


def test_the_estimates_cover_the_measurements_stated_in_the_module() -> None:
    # the module's measured figures (one thread): every estimate is above them
    assert C.frequency_response(120, 1000, 4, 1).seconds > 0.057
    assert C.frequency_response(120, 10000, 4, 1).seconds > 0.27
    assert C.stability(40).seconds > 0.60 and C.stability(120).seconds > 6.4
    assert C.rig_build(186).seconds > 0.086 and C.rig_build(370).seconds > 0.29
    assert C.reduce(40).seconds > 0.15 and C.reduce(120).seconds > 0.51
    assert C.root_locus(40, 1).seconds > 2.2e-3 and C.root_locus(120, 1).seconds > 6.8e-3
    assert C.pd_optimum(186, 21).seconds > 3.3 and C.pd_optimum(370, 21).seconds > 17
    assert C.calibrate(186, 29).seconds > 0.48 and C.calibrate(370, 29).seconds > 1.4
    assert C.identify(12, 2000, 4).seconds > 10.7 and C.identify(6, 400, 4).seconds > 0.35
    assert C.diagnose(20, 400, 4).seconds > 0.31 and C.diagnose(20, 2000, 4).seconds > 0.92
    assert C.diagnose(60, 400, 4).seconds > 0.47
    assert C.diagnose(20, 1600, 1).memory_mb > 8.8 and C.diagnose(20, 8000, 1).memory_mb > 44
