"""``time_delay`` (app/engine/diagnose/delay.py): the factor, its limits and the initial guess.

The measurements are the hand-written model response times ``exp(-j omega tau)`` (the definition of
a pure delay); the weighted phase slope is checked against a weighted least-squares solve (numpy).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from app.engine.diagnose import delay
from app.engine.diagnose.base import KINDS, Effect, Parts
from tests.engine.diagnose._flat import flat

OMEGA = np.geomspace(20.0, 2000.0, 40)


def delayed(sh, tau: float, mask=None) -> np.ndarray:
    f = np.exp(-1j * sh.omega_rad_s * tau)
    if mask is not None:
        f = np.where(mask, f, 1.0)
    return sh.G0 * f


def test_factor_on_every_channel_is_the_delay() -> None:
    sh = flat(OMEGA)
    c = KINDS["time_delay"].components(Effect("time_delay", {}, (3e-3,)), np.array([3e-3]), sh)
    np.testing.assert_allclose(c.in_mult, np.exp(-1j * sh.omega_rad_s * 3e-3), rtol=1e-14)
    assert c.out_mult is None and c.add is None


def test_factor_on_one_input_leaves_the_other_column() -> None:
    sh = flat(OMEGA)
    c = KINDS["time_delay"].components(Effect("time_delay", {"input": "u2"}, (3e-3,)), np.array([3e-3]), sh)
    on = sh.in_idx == 1
    np.testing.assert_allclose(c.in_mult[on], np.exp(-1j * sh.omega_rad_s[on] * 3e-3), rtol=1e-14)
    assert np.all(c.in_mult[~on] == 1.0)


def test_bounds_parameters_and_texts() -> None:
    sh = flat(OMEGA)
    k = KINDS["time_delay"]
    lo, hi = k.bounds(Effect("time_delay", {}, (0.0,)), sh)
    assert lo.tolist() == [-0.05] and hi.tolist() == [0.05]
    assert k.parameters(Effect("time_delay", {}, (2e-3,)), np.array([2e-3])) == {"tau_s": 2e-3, "input": "all"}
    assert k.parameters(Effect("time_delay", {"input": "u1"}, (2e-3,)), np.array([2e-3])) == {
        "tau_s": 2e-3, "input": "u1"}
    assert "every channel" in k.evidence(Effect("time_delay", {}, (2e-3,)), sh)
    ev = k.evidence(Effect("time_delay", {"input": "u1"}, (2e-3,)), sh)
    assert "input u1's column" in ev and "a delay of 2 ms" in ev and "falls linearly" in ev


@pytest.mark.parametrize(("tau", "bad"), [(0.0, "not causal"), (-1e-4, "not causal"), (1e-3, None),
                                          (0.999 * 0.05, "search limit"), (0.04994, None), (0.0501, "search limit")])
def test_plausibility_refuses_acausal_and_limit_delays(tau: float, bad: str | None) -> None:
    msg = KINDS["time_delay"].plausibility(Effect("time_delay", {}, (tau,)), flat(OMEGA))
    if bad is None:
        assert msg is None
    else:
        assert msg is not None and bad in msg


@pytest.mark.parametrize("tau", [3e-3, -4e-3, 1.2e-4])
def test_proposal_recovers_a_delay_on_every_channel(tau: float) -> None:
    sh = flat(OMEGA)
    sh = flat(OMEGA, Gm=delayed(sh, tau))
    (eff,) = delay.propose_delays(sh, Parts.identity(sh.n), [{}])
    assert eff.kind == "time_delay" and eff.target == {}
    assert eff.theta[0] == pytest.approx(tau, rel=1e-9)


def test_proposal_per_input_finds_the_delayed_column_only() -> None:
    sh = flat(OMEGA)
    sh = flat(OMEGA, Gm=delayed(sh, 2.5e-3, sh.in_idx == 0))
    e1, e2 = delay.propose_delays(sh, Parts.identity(sh.n), [{"input": "u1"}, {"input": "u2"}])
    assert e1.target == {"input": "u1"} and e1.theta[0] == pytest.approx(2.5e-3, rel=1e-9)
    assert abs(e2.theta[0]) < 1e-12


def test_proposal_uses_the_accumulated_parts() -> None:
    """With a gain already on the response, the proposal still sees only the delay's phase."""
    sh = flat(OMEGA)
    parts = Parts(np.full(sh.n, 0.5 + 0j), np.ones(sh.n, complex), np.zeros(sh.n, complex))
    sh = flat(OMEGA, Gm=0.5 * delayed(sh, 1.5e-3))
    (eff,) = delay.propose_delays(sh, parts, [{}])
    assert eff.theta[0] == pytest.approx(1.5e-3, rel=1e-9)


def test_scan_corrects_a_phase_slope_misled_by_wrapping() -> None:
    """Incommensurate points with more than pi of phase between neighbours: unwrapping fails, the
    scan of +/- 5 turns in eighth-turn steps lands within half a step of the truth."""
    om = np.array([600.0, 830.0, 1010.0, 1270.0, 1400.0])
    tau = 0.0131
    sh = flat(om)
    sh = flat(om, Gm=delayed(sh, tau))
    slope = delay._phase_slope(sh, sh.G0, np.ones(sh.n, bool))
    assert abs(slope - tau) > 1e-3  # the premise: the slope alone is wrong
    (eff,) = delay.propose_delays(sh, Parts.identity(sh.n), [{}])
    assert abs(eff.theta[0] - tau) <= np.pi / (8 * 1400.0) + 1e-15


def test_scan_grid_reaches_five_turns_at_the_top_frequency() -> None:
    """A delay of 4.7 turns at the top frequency (within the scan, outside a narrower one)."""
    om = np.array([600.0, 830.0, 1010.0, 1270.0, 1400.0])
    tau = 4.7 * 2 * np.pi / 1400.0
    sh = flat(om)
    sh = flat(om, Gm=delayed(sh, tau))
    (eff,) = delay.propose_delays(sh, Parts.identity(sh.n), [{}])
    assert abs(eff.theta[0] - tau) <= np.pi / (8 * 1400.0) + 1e-12


def test_delay_beyond_the_limit_is_clipped() -> None:
    om = np.geomspace(1.0, 40.0, 30)
    sh = flat(om)
    sh = flat(om, Gm=delayed(sh, 0.08))
    (eff,) = delay.propose_delays(sh, Parts.identity(sh.n), [{}])
    assert eff.theta[0] == 0.05
    sh = flat(om, Gm=delayed(flat(om), -0.08))
    (eff,) = delay.propose_delays(sh, Parts.identity(sh.n), [{}])
    assert eff.theta[0] == -0.05


def _lstsq_slope(sh, tau_per_point: np.ndarray, keep: np.ndarray) -> float:
    """Weighted least squares of phase = -omega tau through the origin (weights snr^2), numpy."""
    w = sh.omega_rad_s[keep]
    wt = (np.abs(sh.G0) / sh.sigma)[keep]
    ph = -w * tau_per_point[keep]
    return float(np.linalg.lstsq((wt * w)[:, None], -wt * ph, rcond=None)[0][0])


def test_phase_slope_is_the_snr_weighted_least_squares_slope() -> None:
    """A phase that is not exactly linear: the weights matter; every point has SNR above 3."""
    sh = flat(OMEGA)
    rng = np.random.default_rng(4)
    tau_pt = 2e-3 * (1 + 0.2 * rng.standard_normal(sh.n))
    sig = np.abs(sh.G0) / rng.uniform(4.0, 400.0, sh.n)
    sh = flat(OMEGA, Gm=sh.G0 * np.exp(-1j * sh.omega_rad_s * tau_pt), sigma=sig)
    got = delay._phase_slope(sh, sh.G0, np.ones(sh.n, bool))
    assert got == pytest.approx(_lstsq_slope(sh, tau_pt, np.ones(sh.n, bool)), rel=1e-10)


def test_phase_slope_drops_points_at_or_below_snr_3_and_short_runs() -> None:
    sh = flat(OMEGA)
    n = OMEGA.size
    tau_pt = np.full(sh.n, 2e-3)
    snr = np.full(sh.n, 50.0)
    # channel 0: every other point at SNR exactly 3 with a wrong phase (dropped)
    snr[0:n:2] = 3.0
    tau_pt[0:n:2] = -1e-3
    # channel 1: only two points above SNR 3 (the run is dropped), and they are wrong
    snr[n:2 * n] = 1.0
    snr[n + 5], snr[n + 9] = 100.0, 100.0
    tau_pt[n:2 * n] = 9e-3
    # channel 2: exactly three points above SNR 3 (kept)
    snr[2 * n:3 * n] = 2.0
    snr[2 * n + 3], snr[2 * n + 4], snr[2 * n + 6] = 40.0, 40.0, 40.0
    tau_pt[2 * n:3 * n] = 3e-3
    sig = np.abs(sh.G0) / snr
    sh = flat(OMEGA, Gm=sh.G0 * np.exp(-1j * sh.omega_rad_s * tau_pt), sigma=sig)
    keep = snr > 3.0
    keep[n:2 * n] = False
    got = delay._phase_slope(sh, sh.G0, np.ones(sh.n, bool))
    assert got == pytest.approx(_lstsq_slope(sh, tau_pt, keep), rel=1e-10)


def test_phase_slope_without_usable_points_is_zero() -> None:
    sh = flat(OMEGA, sigma=np.abs(flat(OMEGA).G0))  # SNR 1 everywhere
    assert delay._phase_slope(sh, sh.G0, np.ones(sh.n, bool)) == 0.0


def test_phase_slope_unwraps_each_channel_run_separately() -> None:
    """A delay whose phase passes pi inside every run: each run's phase is unwrapped on its own."""
    sh = flat(OMEGA)
    tau_pt = np.repeat([4e-3, 1e-3, 4e-3, 1e-3], OMEGA.size)
    sh = flat(OMEGA, Gm=sh.G0 * np.exp(-1j * sh.omega_rad_s * tau_pt))
    got = delay._phase_slope(sh, sh.G0, np.ones(sh.n, bool))
    assert got == pytest.approx(_lstsq_slope(sh, tau_pt, np.ones(sh.n, bool)), rel=1e-10)


def test_evidence_on_every_channel_reads_in_full() -> None:
    ev = KINDS["time_delay"].evidence(Effect("time_delay", {}, (2e-3,)), flat(OMEGA))
    assert ev == "the phase of G_meas / G_model on every channel falls linearly with frequency: a delay of 2 ms"


def test_proposal_for_an_input_without_channels_is_zero() -> None:
    """An input of the model that no measured channel has: no points, no delay."""
    sh = dataclasses.replace(flat(OMEGA), inputs=("u1", "u2", "u3"))
    (eff,) = delay.propose_delays(sh, Parts.identity(sh.n), [{"input": "u3"}])
    assert eff.theta[0] == 0.0


TOP = 1400.0
SPARSE = np.array([600.0, 830.0, 1010.0, 1270.0, TOP])
STEP = np.pi / (4 * TOP)


def _misled(tau: float):
    sh = flat(SPARSE)
    sh = flat(SPARSE, Gm=delayed(sh, tau))
    assert abs(delay._phase_slope(sh, sh.G0, np.ones(sh.n, bool)) - tau) > 2 * STEP  # the premise
    return delay.propose_delays(sh, Parts.identity(sh.n), [{}])[0].theta[0]


def test_scan_points_are_eighth_turn_steps_from_minus_five_turns() -> None:
    got = _misled(0.0131)
    k = (got + 10 * np.pi / TOP) / STEP
    assert abs(k - round(k)) < 1e-6


def test_scan_includes_its_upper_end() -> None:
    """A delay of exactly five turns at the top frequency is the scan's last point."""
    tau = 10 * np.pi / TOP
    assert abs(_misled(tau) - tau) <= 1e-12


def test_scan_does_not_reach_beyond_five_turns() -> None:
    """5.3 turns at the top frequency lie outside the documented scan (+/- 5 turns): with a
    misleading phase slope the proposal cannot land on them."""
    tau = 5.3 * 2 * np.pi / TOP
    assert abs(_misled(tau) - tau) > STEP / 2


def test_scan_takes_the_least_chi_square_delay() -> None:
    """Two columns with different delays and noise levels in several ratios: the proposal is the
    delay of least chi-square (computed here directly) among the scan's points and the slope's guess."""
    sh0 = flat(SPARSE)
    tau_pt = np.where(sh0.in_idx == 0, 0.0131, 0.0052)
    rng = np.random.default_rng(11)
    spread = rng.uniform(0.5, 2.0, sh0.n)
    span = 10 * np.pi / TOP
    picked = set()
    for ratio in np.geomspace(0.3, 3.0, 15):
        sig = np.abs(sh0.G0) * np.where(sh0.in_idx == 0, 1.0, ratio) * spread
        Gm = sh0.G0 * np.exp(-1j * sh0.omega_rad_s * tau_pt)
        sh = flat(SPARSE, Gm=Gm, sigma=sig)
        guess = delay._phase_slope(sh, sh.G0, np.ones(sh.n, bool))
        cand = np.r_[guess, -span + STEP * np.arange(81)]
        chi = [np.sum(np.abs((sh.Gm - sh.G0 * np.exp(-1j * sh.omega_rad_s * t)) / sig) ** 2) for t in cand]
        got = delay.propose_delays(sh, Parts.identity(sh.n), [{}])[0].theta[0]
        assert got == pytest.approx(cand[int(np.argmin(chi))], abs=1e-12)
        picked.add(round(got, 9))
    assert len(picked) >= 2  # the premise: the noise ratio decides between the columns


def test_phase_slope_of_a_small_low_frequency_sum() -> None:
    """Three points below 0.1 rad/s at SNR 3.5: the normal equation's sum is below 1."""
    om = np.array([0.05, 0.07, 0.1])
    sh = flat(om)
    tau_pt = 2e-3 * np.array([1.0, 1.3, 0.8] * 4)
    sh = flat(om, Gm=sh.G0 * np.exp(-1j * sh.omega_rad_s * tau_pt), sigma=np.abs(sh.G0) / 3.5)
    got = delay._phase_slope(sh, sh.G0, np.ones(sh.n, bool))
    assert got == pytest.approx(_lstsq_slope(sh, tau_pt, np.ones(sh.n, bool)), rel=1e-10)


def test_phase_slope_keeps_points_just_above_snr_3() -> None:
    sh = flat(OMEGA)
    tau_pt = np.where(sh.in_idx == 0, 2e-3, 5e-3)
    snr = np.where(sh.in_idx == 0, 50.0, 3.5)
    sh = flat(OMEGA, Gm=sh.G0 * np.exp(-1j * sh.omega_rad_s * tau_pt), sigma=np.abs(sh.G0) / snr)
    got = delay._phase_slope(sh, sh.G0, np.ones(sh.n, bool))
    assert got == pytest.approx(_lstsq_slope(sh, tau_pt, np.ones(sh.n, bool)), rel=1e-10)


def test_phase_slope_on_one_input_skips_the_other_columns_runs() -> None:
    """The mask of input u2 is empty on the first run (y1, u1): the later runs still count."""
    sh = flat(OMEGA)
    sh = flat(OMEGA, Gm=delayed(sh, 2.5e-3, sh.in_idx == 1))
    assert delay._phase_slope(sh, sh.G0, sh.in_idx == 1) == pytest.approx(2.5e-3, rel=1e-12)


def test_phase_slope_when_the_first_point_lies_near_minus_pi() -> None:
    """The phase starts at -3 rad and passes -pi at the second point: the unwrapped phase is
    continuous from the first point's principal value."""
    om = np.geomspace(1000.0, 2000.0, 10)
    sh = flat(om)
    sh = flat(om, Gm=delayed(sh, 3e-3))
    assert delay._phase_slope(sh, sh.G0, np.ones(sh.n, bool)) == pytest.approx(3e-3, rel=1e-12)
