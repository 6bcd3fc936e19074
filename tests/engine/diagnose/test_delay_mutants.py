"""``time_delay`` (app/engine/diagnose/delay.py): the factor, its limits and the initial guess.

The measurements are the hand-written model response times ``exp(-j omega tau)`` (the definition of
a pure delay); the weighted phase slope is checked against a weighted least-squares solve (numpy).
"""

from __future__ import annotations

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
