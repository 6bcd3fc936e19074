"""Gains and first-order lags on one column or row (app/engine/diagnose/dynamics.py).

The factors are checked against their definitions (a constant ratio; ``1 / (1 + s / omega_b)``,
-45 degrees at omega_b); the gain proposal against a weighted least-squares solve (numpy) on data
with noise; the lag proposal on measurements built with a lag at a known bandwidth.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.diagnose import dynamics
from app.engine.diagnose.base import KINDS, Effect, Parts
from tests.engine.diagnose._flat import flat

OMEGA = np.geomspace(20.0, 2000.0, 40)
LO, HI = 20.0, 2000.0


def lag(s: np.ndarray, wb: float) -> np.ndarray:
    return 1.0 / (1.0 + s / wb)


def test_lag_is_minus_45_degrees_and_1_over_sqrt2_at_its_bandwidth() -> None:
    h = dynamics._lag(np.array([1j * 70.0, 0.0, 1j * 7e6]), 70.0)
    assert h[0] == pytest.approx(0.5 - 0.5j, rel=1e-15)
    assert h[1] == 1.0 and abs(h[2]) < 1.1e-5


@pytest.mark.parametrize(("kind", "target", "side"), [
    ("input_gain", {"input": "u2"}, "in"), ("sensor_gain", {"output": "y1"}, "out")])
def test_gain_factor_on_its_column_or_row_only(kind: str, target: dict, side: str) -> None:
    sh = flat(OMEGA)
    c = KINDS[kind].components(Effect(kind, target, (1.3,)), np.array([1.3]), sh)
    f = c.in_mult if side == "in" else c.out_mult
    other = c.out_mult if side == "in" else c.in_mult
    on = (sh.in_idx == 1) if side == "in" else (sh.out_idx == 0)
    assert other is None and c.add is None
    assert f.dtype == np.complex128
    assert np.all(f[on] == 1.3) and np.all(f[~on] == 1.0)


@pytest.mark.parametrize(("kind", "target", "side"), [
    ("actuator_lag", {"input": "u1"}, "in"), ("sensor_lag", {"output": "y2"}, "out")])
def test_lag_factor_on_its_column_or_row_only(kind: str, target: dict, side: str) -> None:
    sh = flat(OMEGA)
    c = KINDS[kind].components(Effect(kind, target, (np.log(150.0),)), np.array([np.log(150.0)]), sh)
    f = c.in_mult if side == "in" else c.out_mult
    other = c.out_mult if side == "in" else c.in_mult
    on = (sh.in_idx == 0) if side == "in" else (sh.out_idx == 1)
    assert other is None and c.add is None
    np.testing.assert_allclose(f[on], lag(sh.s[on], 150.0), rtol=1e-13)
    assert np.all(f[~on] == 1.0)


def test_bounds_and_parameters() -> None:
    sh = flat(OMEGA)
    g, lg = KINDS["input_gain"], KINDS["sensor_lag"]
    lo, hi = g.bounds(Effect("input_gain", {"input": "u1"}, (1.0,)), sh)
    assert lo.tolist() == [-50.0] and hi.tolist() == [50.0]
    lo, hi = lg.bounds(Effect("sensor_lag", {"output": "y1"}, (0.0,)), sh)
    assert lo[0] == pytest.approx(np.log(0.2), rel=1e-14) and hi[0] == pytest.approx(np.log(2e6), rel=1e-14)
    assert g.parameters(Effect("input_gain", {"input": "u1"}, (1.2,)), np.array([1.2])) == {"input": "u1", "gain": 1.2}
    assert KINDS["sensor_gain"].parameters(Effect("sensor_gain", {"output": "y2"}, (0.8,)), np.array([0.8])) == {
        "output": "y2", "gain": 0.8}
    p = lg.parameters(Effect("sensor_lag", {"output": "y2"}, (np.log(40.0),)), np.array([np.log(40.0)]))
    assert p["output"] == "y2" and p["bandwidth_rad_s"] == pytest.approx(40.0, rel=1e-14)
    p = KINDS["actuator_lag"].parameters(Effect("actuator_lag", {"input": "u1"}, (0.0,)), np.array([0.0]))
    assert p == {"input": "u1", "bandwidth_rad_s": 1.0}


@pytest.mark.parametrize(("g", "bad"), [(5.0, False), (5.4, True), (-5.4, True), (-2.0, False),
                                        (0.2, False), (0.19, True), (-0.19, True), (1.0, False)])
def test_gain_plausibility_is_the_band_1_over_5_to_5(g: float, bad: bool) -> None:
    msg = KINDS["input_gain"].plausibility(Effect("input_gain", {"input": "u1"}, (g,)), flat(OMEGA))
    if bad:
        assert msg is not None and "not a calibration error" in msg and "[1/5, 5]" in msg
    else:
        assert msg is None


@pytest.mark.parametrize(("wb", "bad"), [(0.0995 * LO, "a decade below"), (0.1005 * LO, None), (LO, None),
                                         (99.5 * HI, None), (100.5 * HI, "two decades above")])
def test_lag_plausibility_is_a_decade_below_to_two_above_the_band(wb: float, bad: str | None) -> None:
    msg = KINDS["actuator_lag"].plausibility(Effect("actuator_lag", {"input": "u1"}, (np.log(wb),)), flat(OMEGA))
    if bad is None:
        assert msg is None
    else:
        assert msg is not None and bad in msg


def test_evidence_texts() -> None:
    sh = flat(OMEGA)
    ev = KINDS["input_gain"].evidence(Effect("input_gain", {"input": "u2"}, (1.1,)), sh)
    assert "input u2's column" in ev and "1.1 times" in ev and "+10 %" in ev and "polarity" not in ev
    ev = KINDS["sensor_gain"].evidence(Effect("sensor_gain", {"output": "y1"}, (-0.9,)), sh)
    assert "output y1's row" in ev and "-190 %" in ev and "the sign is reversed (check the polarity)" in ev
    ev = KINDS["actuator_lag"].evidence(Effect("actuator_lag", {"input": "u1"}, (np.log(250.0),)), sh)
    assert "input u1's column" in ev and "45 degrees at 250 rad/s" in ev and "actuator or amplifier" in ev
    ev = KINDS["sensor_lag"].evidence(Effect("sensor_lag", {"output": "y2"}, (np.log(250.0),)), sh)
    assert "output y2's row" in ev and "sensor or filter dynamics with bandwidth 250 rad/s" in ev


def _lstsq_gain(G: np.ndarray, Gm: np.ndarray, sig: np.ndarray) -> float:
    a = np.concatenate([G.real / sig, G.imag / sig])[:, None]
    b = np.concatenate([Gm.real / sig, Gm.imag / sig])
    return float(np.linalg.lstsq(a, b, rcond=None)[0][0])


@pytest.mark.parametrize(("kind", "target", "g"), [("input_gain", {"input": "u1"}, 1.25),
                                                   ("sensor_gain", {"output": "y2"}, -0.7)])
def test_gain_proposal_is_the_weighted_least_squares_gain(kind: str, target: dict, g: float) -> None:
    sh0 = flat(OMEGA)
    on = (sh0.in_idx == 0) if "input" in target else (sh0.out_idx == 1)
    rng = np.random.default_rng(7)
    sig = np.abs(sh0.G0) * rng.uniform(0.01, 0.2, sh0.n)
    Gm = np.where(on, g, 1.0) * sh0.G0 + sig * (rng.standard_normal(sh0.n) + 1j * rng.standard_normal(sh0.n))
    sh = flat(OMEGA, Gm=Gm, sigma=sig)
    parts = Parts(np.full(sh.n, 0.9 + 0.1j), np.ones(sh.n, complex), np.zeros(sh.n, complex))
    eff = dynamics.propose_gain(sh, parts, kind, target)
    G = parts.response(sh.G0)
    assert eff.kind == kind and eff.target == target
    assert eff.theta[0] == pytest.approx(_lstsq_gain(G[on], Gm[on], sig[on]), rel=1e-10)
    assert abs(eff.theta[0] - g) < 0.2


def test_gain_proposal_clips_at_ten_times_the_limit_and_falls_back_without_signal() -> None:
    sh0 = flat(OMEGA)
    on = sh0.in_idx == 1
    sh = flat(OMEGA, Gm=np.where(on, 80.0, 1.0) * sh0.G0)
    assert dynamics.propose_gain(sh, Parts.identity(sh.n), "input_gain", {"input": "u2"}).theta[0] == 50.0
    sh = flat(OMEGA, Gm=np.where(on, -80.0, 1.0) * sh0.G0)
    assert dynamics.propose_gain(sh, Parts.identity(sh.n), "input_gain", {"input": "u2"}).theta[0] == -50.0
    zero = Parts(np.zeros(sh.n, complex), np.ones(sh.n, complex), np.zeros(sh.n, complex))
    assert dynamics.propose_gain(sh, zero, "input_gain", {"input": "u2"}).theta[0] == 1.0


@pytest.mark.parametrize(("kind", "target", "k"), [("actuator_lag", {"input": "u2"}, 25),
                                                   ("sensor_lag", {"output": "y1"}, 3),
                                                   ("actuator_lag", {"input": "u1"}, 0),
                                                   ("sensor_lag", {"output": "y2"}, 60)])
def test_lag_proposal_finds_the_bandwidth_on_its_scan(kind: str, target: dict, k: int) -> None:
    """A lag at the k-th of 61 log-spaced bandwidths from a decade below to two above the band is
    found exactly there (the measurement is noise-free, the other channels are the model)."""
    wb = float(np.geomspace(LO / 10.0, HI * 100.0, 61)[k])
    sh0 = flat(OMEGA)
    on = (sh0.in_idx == INPUT[target.get("input")]) if "input" in target else (sh0.out_idx == OUTPUT[target["output"]])
    sh = flat(OMEGA, Gm=np.where(on, lag(sh0.s, wb), 1.0) * sh0.G0)
    eff = dynamics.propose_lag(sh, Parts.identity(sh.n), kind, target)
    assert eff.kind == kind and eff.target == target
    assert np.exp(eff.theta[0]) == pytest.approx(wb, rel=1e-12)


INPUT = {"u1": 0, "u2": 1}
OUTPUT = {"y1": 0, "y2": 1}


def test_lag_proposal_between_scan_points_takes_the_nearest() -> None:
    grid = np.geomspace(LO / 10.0, HI * 100.0, 61)
    wb = float(np.sqrt(grid[30] * grid[31]) * 1.02)  # just nearer grid[31] in log
    sh0 = flat(OMEGA)
    on = sh0.in_idx == 0
    sh = flat(OMEGA, Gm=np.where(on, lag(sh0.s, wb), 1.0) * sh0.G0)
    eff = dynamics.propose_lag(sh, Parts.identity(sh.n), "actuator_lag", {"input": "u1"})
    assert np.exp(eff.theta[0]) == pytest.approx(grid[31], rel=1e-12)


@pytest.mark.parametrize(("g", "pol"), [(0.9, False), (0.0, False), (-0.01, True)])
def test_polarity_note_only_for_a_negative_gain(g: float, pol: bool) -> None:
    ev = KINDS["input_gain"].evidence(Effect("input_gain", {"input": "u1"}, (g,)), flat(OMEGA))
    assert ev.endswith("; the sign is reversed (check the polarity)") is pol
    if not pol:
        assert ev.endswith(" %")


def test_evidence_texts_in_full() -> None:
    sh = flat(OMEGA)
    ev = KINDS["sensor_gain"].evidence(Effect("sensor_gain", {"output": "y1"}, (-0.5,)), sh)
    assert ev == ("output y1's row of G_meas is -0.5 times the model's at every frequency: a calibration "
                  "error of -150 %; the sign is reversed (check the polarity)")
    ev = KINDS["actuator_lag"].evidence(Effect("actuator_lag", {"input": "u1"}, (np.log(250.0),)), sh)
    assert ev == ("input u1's column rolls off with a shared first-order phase lag (45 degrees at 250 rad/s): "
                  "actuator or amplifier dynamics with bandwidth 250 rad/s")


def test_lag_plausibility_at_its_bounds_is_accepted() -> None:
    """Bandwidths exactly a decade below and two decades above the band are still plausible."""
    k = KINDS["sensor_lag"]
    for om, wb in ((np.array([20.0, 30.0, 40.0]), 2.0), (np.array([0.01, 0.02, 0.04]), 4.0)):
        assert float(np.exp(np.log(wb))) == wb  # the premise: an exact round trip
        assert wb in (om.min() / 10.0, 100.0 * om.max())
        assert k.plausibility(Effect("sensor_lag", {"output": "y1"}, (np.log(wb),)), flat(om)) is None


def test_gain_proposal_with_a_small_weighted_sum() -> None:
    """Noise ten times the response: the normal equation's sum is below 1, the gain is still the
    least-squares one."""
    sh0 = flat(OMEGA)
    on = sh0.in_idx == 0
    rng = np.random.default_rng(3)
    sig = 10.0 * np.abs(sh0.G0)
    Gm = np.where(on, 1.3, 1.0) * sh0.G0 + sig * (rng.standard_normal(sh0.n) + 1j * rng.standard_normal(sh0.n))
    sh = flat(OMEGA, Gm=Gm, sigma=sig)
    assert np.sum(np.abs(sh0.G0[on] / sig[on]) ** 2) < 1.0  # the premise
    eff = dynamics.propose_gain(sh, Parts.identity(sh.n), "input_gain", {"input": "u1"})
    assert eff.theta[0] == pytest.approx(_lstsq_gain(sh0.G0[on], Gm[on], sig[on]), rel=1e-10)


def test_lag_proposal_takes_the_least_chi_square_bandwidth() -> None:
    """The two rows of input u1's column have lags of different bandwidths and the noise, in
    several ratios, decides: the proposal is the scan's bandwidth of least chi-square (here)."""
    sh0 = flat(OMEGA)
    on = sh0.in_idx == 0
    wbs = np.where(sh0.out_idx == 0, 60.0, 900.0)
    Gm = np.where(on, lag(sh0.s, wbs), 1.0) * sh0.G0
    grid = np.geomspace(LO / 10.0, HI * 100.0, 61)
    picked = set()
    for ratio in np.geomspace(0.1, 10.0, 15):
        sig = np.abs(sh0.G0) * np.where(sh0.out_idx == 0, 1.0, ratio) * np.geomspace(0.5, 2.0, sh0.n)
        sh = flat(OMEGA, Gm=Gm, sigma=sig)
        chi = [np.sum(np.abs((Gm[on] - sh0.G0[on] * lag(sh0.s[on], w)) / sig[on]) ** 2) for w in grid]
        eff = dynamics.propose_lag(sh, Parts.identity(sh.n), "actuator_lag", {"input": "u1"})
        assert np.exp(eff.theta[0]) == pytest.approx(grid[int(np.argmin(chi))], rel=1e-12)
        picked.add(int(np.argmin(chi)))
    assert len(picked) >= 2  # the premise: the noise ratio decides
