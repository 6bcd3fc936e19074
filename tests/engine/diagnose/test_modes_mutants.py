"""Mode effects (app/engine/diagnose/modes.py): the pole, the modal sum, the unmodelled mode and
the mode shift, their limits, the per-channel residue fit and the rank-one factorisation.

Checked against the definitions written out here (the upper pole of ``s^2 + 2 zeta w s + w^2``,
``R / (s - p) + conj``), weighted least squares (numpy.linalg.lstsq) and exact rank-one data.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.diagnose import modes
from app.engine.diagnose.base import KINDS, Effect, Parts
from tests.engine.diagnose._flat import CHANNELS, flat

OMEGA = np.geomspace(100.0, 1000.0, 25)
W0, Z0 = 300.0, 0.02


def pair(R, lam, s):
    return R / (s - lam) + np.conj(R) / (s - np.conj(lam))


def test_pole_is_the_upper_root() -> None:
    p = modes.pole(250.0, 0.1)
    assert abs(p**2 + 2 * 0.1 * 250.0 * p + 250.0**2) < 1e-9 * 250.0**2 and p.imag > 0
    assert p == pytest.approx(complex(-25.0, 250.0 * np.sqrt(0.99)), rel=1e-15)
    assert modes.pole(10.0, 1.2) == complex(-12.0, 0.0)


def test_pair_term_is_a_real_systems_mode() -> None:
    s = 1j * OMEGA
    got = modes.pair_term(2.0 - 3.0j, complex(-5.0, 300.0), s)
    np.testing.assert_allclose(got, pair(2.0 - 3.0j, complex(-5.0, 300.0), s), rtol=1e-15)
    # real impulse response: G(-jw) = conj G(jw)
    np.testing.assert_allclose(modes.pair_term(2.0 - 3.0j, complex(-5.0, 300.0), -s), np.conj(got), rtol=1e-14)


def unmodeled(theta, gauge=0, model_modes=None) -> Effect:
    data = {"p": 2, "m": 2, "gauge": gauge, "outputs": ("y1", "y2"), "inputs": ("u1", "u2")}
    if model_modes is not None:
        data["model_modes"] = model_modes
    return Effect("unmodeled_mode", {}, tuple(float(v) for v in theta), data)


TH = [420.0, 0.03, 1.0, -2.0, 0.5, 0.25, 0.7, -0.4]  # w, z, Re c (2), Im c (2), Re b2, Im b2


def test_unpack_and_components() -> None:
    w, z, c, b = modes._unpack(unmodeled(TH), np.array(TH))
    assert (w, z) == (420.0, 0.03)
    np.testing.assert_array_equal(c, [1.0 + 0.5j, -2.0 + 0.25j])
    np.testing.assert_array_equal(b, [1.0, 0.7 - 0.4j])
    _, _, _, b1 = modes._unpack(unmodeled(TH, gauge=1), np.array(TH))
    np.testing.assert_array_equal(b1, [0.7 - 0.4j, 1.0])
    sh = flat(OMEGA)
    comp = KINDS["unmodeled_mode"].components(unmodeled(TH), np.array(TH), sh)
    R = c[sh.out_idx] * b[sh.in_idx]
    np.testing.assert_allclose(comp.add, pair(R, complex(-0.03 * 420, 420 * np.sqrt(1 - 0.03**2)), sh.s), rtol=1e-13)


def test_unpack_with_one_input() -> None:
    eff = Effect("unmodeled_mode", {}, (420.0, 0.03, 1.0, 2.0), {"p": 1, "m": 1, "gauge": 0})
    _, _, c, b = modes._unpack(eff, np.array(eff.theta))
    np.testing.assert_array_equal(c, [1.0 + 2.0j])
    np.testing.assert_array_equal(b, [1.0])


def test_unmodeled_bounds_parameters_texts() -> None:
    sh = flat(OMEGA)
    k = KINDS["unmodeled_mode"]
    lo, hi = k.bounds(unmodeled(TH), sh)
    assert lo[:2].tolist() == [50.0, 1e-5] and hi[:2].tolist() == [2000.0, 0.95]
    assert np.all(lo[2:] == -np.inf) and np.all(hi[2:] == np.inf) and lo.size == len(TH)
    p = k.parameters(unmodeled(TH), np.array(TH))
    assert p["omega_rad_s"] == 420.0 and p["zeta"] == 0.03
    r = {(d["output"], d["input"]): complex(d["real"], d["imag"]) for d in p["residues"]}
    assert r == {("y1", "u1"): 1.0 + 0.5j, ("y1", "u2"): (1.0 + 0.5j) * (0.7 - 0.4j),
                 ("y2", "u1"): -2.0 + 0.25j, ("y2", "u2"): (-2.0 + 0.25j) * (0.7 - 0.4j)}
    assert k.evidence(unmodeled(TH), sh) == ("the residual has a resonance at 420 rad/s (zeta 0.03) for which "
                                             "the model has no pole")


@pytest.mark.parametrize(("w", "z", "mm", "bad"), [
    (100.0, 0.03, None, None), (1000.0, 0.03, None, None), (99.0, 0.03, None, "outside the measured band"),
    (1001.0, 0.03, None, "outside the measured band"), (420.0, 0.5, None, None),
    (420.0, 0.51, None, "is above 0.5: not a resonance"),
    (420.0, 0.03, [(300.0, 0.01), (430.0, 0.01)], "mode 1 at 430 rad/s"),
    (420.0, 0.03, [(420.0 / 1.029, 0.01)], "mode 0"), (420.0, 0.03, [(420.0 / 1.031, 0.01)], None),
    (420.0, 0.03, [(400.0, 0.06)], "a misfit of that mode"), (420.0, 0.03, [(400.0, 0.049)], None)])
def test_unmodeled_plausibility(w, z, mm, bad) -> None:
    th = [w, z] + TH[2:]
    msg = KINDS["unmodeled_mode"].plausibility(unmodeled(th, model_modes=mm), flat(OMEGA))
    assert msg is None if bad is None else (msg is not None and bad in msg)


def test_mode_basis_through_the_parts() -> None:
    sh = flat(OMEGA)
    parts = Parts(np.full(sh.n, 0.5 + 0.5j), np.full(sh.n, 2.0 + 0j), np.zeros(sh.n, complex))
    lam = complex(-6.0, 299.0)
    b1, b2 = modes._mode_basis(sh, parts, lam)
    np.testing.assert_allclose(b1, (1.0 + 1.0j) * pair(1.0, lam, sh.s), rtol=1e-14)
    np.testing.assert_allclose(b2, (1.0 + 1.0j) * pair(1.0j, lam, sh.s), rtol=1e-14)


def test_channel_residues_are_weighted_least_squares() -> None:
    sh0 = flat(OMEGA)
    rng = np.random.default_rng(2)
    sig = np.abs(sh0.G0) * rng.uniform(0.01, 0.1, sh0.n)
    sh = flat(OMEGA, sigma=sig)
    lam = complex(-6.0, 299.0)
    b1, b2 = modes._mode_basis(sh, Parts.identity(sh.n), lam)
    R = sh0.G0 * (1 + 0.3 * rng.standard_normal(sh.n))
    Rk, chi = modes._channel_residues(sh, R, b1, b2)
    total = 0.0
    for k in range(len(CHANNELS)):
        m = sh.chan_idx == k
        a = np.column_stack([b1[m], b2[m]]) / sig[m, None]
        A = np.vstack([a.real, a.imag])
        y = np.concatenate([(R[m] / sig[m]).real, (R[m] / sig[m]).imag])
        xy, res, *_ = np.linalg.lstsq(A, y, rcond=None)
        assert Rk[k] == pytest.approx(xy[0] + 1j * xy[1], rel=1e-9)
        total += float(np.sum((y - A @ xy) ** 2))
    assert chi == pytest.approx(2.0 * total, rel=1e-8)


def test_channel_residues_of_a_degenerate_basis_stay_finite() -> None:
    sh = flat(OMEGA)
    z = np.zeros(sh.n, complex)
    Rk, chi = modes._channel_residues(sh, sh.G0, z, z)
    assert np.all(Rk == 0) and chi == pytest.approx(2.0 * np.sum(np.abs(sh.G0 / sh.sigma) ** 2), rel=1e-12)


def test_rank_one_recovers_c_b_with_the_gauge_at_the_largest_input() -> None:
    sh = flat(OMEGA)
    c = np.array([2.0 - 1.0j, 0.5 + 3.0j])
    b = np.array([0.3 + 0.1j, -1.5 + 0.5j])
    Rk = np.array([c[sh.outputs.index(o)] * b[sh.inputs.index(i)] for o, i in sh.channels])
    cc, bb, g = modes._rank_one(sh, Rk)
    assert g == 1
    np.testing.assert_allclose(bb, b / b[1], rtol=1e-12)
    np.testing.assert_allclose(cc, c * b[1], rtol=1e-12)


def test_rank_one_of_zero_residues() -> None:
    sh = flat(OMEGA)
    cc, bb, g = modes._rank_one(sh, np.zeros(4, complex))
    assert g == 0 and bb[0] == 1.0 and np.all(cc == 0)


def shift(theta, name="first") -> Effect:
    sh = flat(OMEGA)
    data = {"Rpt": 1e-2 * sh.G0, "lam": modes.pole(W0, Z0), "omega_model_rad_s": W0, "zeta_model": Z0}
    if name is not None:
        data["mode_name"] = name
    return Effect("mode_shift", {"mode_index": 1}, tuple(theta), data)


def test_mode_shift_components_bounds_parameters() -> None:
    sh = flat(OMEGA)
    k = KINDS["mode_shift"]
    eff = shift((310.0, 0.03))
    c = k.components(eff, np.array([310.0, 0.03]), sh)
    R = eff.data["Rpt"]
    new = complex(-0.03 * 310, 310 * np.sqrt(1 - 0.03**2))
    np.testing.assert_allclose(c.add, pair(R, new, sh.s) - pair(R, complex(-Z0 * W0, W0 * np.sqrt(1 - Z0**2)), sh.s),
                               rtol=1e-10, atol=1e-13 * np.abs(R).max())
    lo, hi = k.bounds(eff, sh)
    np.testing.assert_allclose(lo, [90.0, 1e-5], rtol=1e-15)
    np.testing.assert_allclose(hi, [900.0, 0.95], rtol=1e-15)
    assert k.parameters(eff, np.array([310.0, 0.03])) == {"mode_index": 1, "mode": "first", "omega_rad_s": 310.0,
                                                          "zeta": 0.03, "omega_model_rad_s": W0, "zeta_model": Z0}
    assert k.parameters(shift((310.0, 0.03), None), np.array([310.0, 0.03]))["mode"] == ""


@pytest.mark.parametrize(("w", "z", "bad"), [(150.0, 0.02, None), (600.0, 0.02, None), (149.0, 0.02, "factor 2"),
                                             (601.0, 0.02, "factor 2"), (300.0, 0.5, None),
                                             (300.0, 0.51, "zeta = 0.51 is above 0.5")])
def test_mode_shift_plausibility(w, z, bad) -> None:
    msg = KINDS["mode_shift"].plausibility(shift((w, z)), flat(OMEGA))
    assert msg is None if bad is None else (msg is not None and bad in msg)


def test_mode_shift_evidence() -> None:
    ev = KINDS["mode_shift"].evidence(shift((315.0, 0.025)), flat(OMEGA))
    assert ev == ("mode 1 (first) of the model at 300 rad/s (zeta 0.02) appears in the measurement at 315 rad/s "
                  "(zeta 0.025): a +5 % frequency error (stiffness, mass, dimension or material)")
    assert "mode 1 () of the model" in KINDS["mode_shift"].evidence(shift((315.0, 0.025), None), flat(OMEGA))


def modal(lam: complex, left: np.ndarray, right: np.ndarray, names=None) -> dict:
    """Hand-made modal data of one oscillatory mode (upper pole index 0, its conjugate index 1)."""
    md = {"lam": np.array([lam, np.conj(lam)]), "left": np.column_stack([left, np.conj(left)]),
          "right": np.vstack([right, np.conj(right)]), "modes": [0]}
    if names is not None:
        md["names"] = names
    return md


LEFT = np.array([2.0 + 1.0j, -0.5 + 0.2j])
RIGHT = np.array([1.0 - 0.5j, 0.3 + 0.4j])


def test_mode_residue_points_and_the_shift_effect() -> None:
    sh = flat(OMEGA)
    lam = modes.pole(W0, Z0)
    md = modal(lam, LEFT, RIGHT, names=["tool"])
    R = modes.mode_residue_points(sh, md, 0)
    np.testing.assert_array_equal(R, LEFT[sh.out_idx] * RIGHT[sh.in_idx] * sh.factor)
    eff = modes.mode_shift_effect(sh, md, 0, 0)
    assert eff.theta == pytest.approx((W0, Z0), rel=1e-14)
    assert eff.data["mode_name"] == "tool" and eff.data["pole_index"] == 0
    assert eff.data["zeta_model"] == pytest.approx(Z0, rel=1e-12)
    undamped = modes.mode_shift_effect(sh, modal(complex(0.0, W0), LEFT, RIGHT), 0, 0)
    assert undamped.theta == (W0, 1e-5) and undamped.data["zeta_model"] == 0.0


def test_mode_name() -> None:
    md = {"names": ["tool", "pitching"]}
    assert modes.mode_name(md, 1) == "pitching"
    assert modes.mode_name(md, 2) == "mode_3" and modes.mode_name(md, -1) == "mode_0"
    assert modes.mode_name({}, 0) == "mode_1"


def test_mode_shift_proposal_lands_on_its_scan_point() -> None:
    """The measurement has the mode at the scan's point (w0 e^{0.1}, 2 zeta0): found exactly, also
    through a gain already on the response and on one level's mask."""
    sh0 = flat(OMEGA)
    lam = modes.pole(W0, Z0)
    md = modal(lam, 50.0 * LEFT, 50.0 * RIGHT)
    R = modes.mode_residue_points(sh0, md, 0)
    w_true = W0 * np.exp(np.linspace(-0.25, 0.25, 51)[35])
    gain = 1.2
    Gm = gain * (sh0.G0 + pair(R, modes.pole(w_true, 2 * Z0), sh0.s) - pair(R, lam, sh0.s))
    sh = flat(OMEGA, Gm=Gm)
    parts = Parts(np.full(sh.n, gain + 0j), np.ones(sh.n, complex), np.zeros(sh.n, complex))
    eff = modes.propose_mode_shift(sh, parts, md, 0, 0)
    assert eff.theta == pytest.approx((w_true, 2 * Z0), rel=1e-12)
    mask = sh.chan_idx == 2
    eff = modes.propose_mode_shift(sh, parts, md, 0, 0, mask)
    assert eff.theta == pytest.approx((w_true, 2 * Z0), rel=1e-12)


def test_mode_shift_proposal_clips_the_damping() -> None:
    sh0 = flat(OMEGA)
    lam = modes.pole(W0, 0.3)
    md = modal(lam, 50.0 * LEFT, 50.0 * RIGHT)
    R = modes.mode_residue_points(sh0, md, 0)
    Gm = sh0.G0 + pair(R, modes.pole(W0, 0.9), sh0.s) - pair(R, lam, sh0.s)
    eff = modes.propose_mode_shift(flat(OMEGA, Gm=Gm), Parts.identity(sh0.n), md, 0, 0)
    assert eff.theta == pytest.approx((W0, 0.9), rel=1e-12)


def test_candidate_modes_visibility() -> None:
    """Peak contribution |R| / |Re lambda| against three times the median noise, and the band
    widened by 1.5 either side."""
    sh = flat(OMEGA, sigma=np.full(4 * OMEGA.size, 1.0))
    lam = modes.pole(W0, Z0)  # |Re| = 6
    md = modal(lam, LEFT, RIGHT)
    peak = np.abs(np.outer(LEFT, RIGHT)).max() / 6.0
    assert modes.candidate_modes(sh, md) == ([(0, 0)] if peak > 3.0 else [])
    for scale, seen in ((3.05 / peak, True), (2.95 / peak, False)):
        assert modes.candidate_modes(sh, modal(lam, scale * LEFT, RIGHT)) == ([(0, 0)] if seen else [])
    for w, seen in ((100.0 / 1.5 * 1.001, True), (100.0 / 1.5 * 0.999, False), (1500.0 * 0.999, True),
                    (1500.0 * 1.001, False)):
        lw = modes.pole(w, Z0)
        big = 100.0 / (np.abs(np.outer(LEFT, RIGHT)).max() / abs(lw.real))
        assert modes.candidate_modes(sh, modal(lw, big * LEFT, RIGHT)) == ([(0, 0)] if seen else [])


def test_candidate_modes_order_and_limit() -> None:
    sh = flat(OMEGA, sigma=np.full(4 * OMEGA.size, 1.0))
    lams = [modes.pole(w, 0.02) for w in (200.0, 300.0, 400.0)]
    lam = np.array([lams[0], np.conj(lams[0]), lams[1], np.conj(lams[1]), lams[2], np.conj(lams[2])])
    sizes = [50.0, 400.0, 120.0]
    left = np.column_stack([v for s_ in sizes for v in (s_ * LEFT, s_ * np.conj(LEFT))])
    right = np.vstack([v for v in (RIGHT, np.conj(RIGHT))] * 3)
    md = {"lam": lam, "left": left, "right": right, "modes": [0, 2, 4]}
    # visibility per unit |Re lambda|: sizes / (0.02 w)
    vis = [s_ / (0.02 * w) for s_, w in zip(sizes, (200.0, 300.0, 400.0), strict=True)]
    order = sorted(range(3), key=lambda i: -vis[i])
    assert modes.candidate_modes(sh, md) == [(i, 2 * i) for i in order]
    assert modes.candidate_modes(sh, md, limit=2) == [(i, 2 * i) for i in order[:2]]


def test_unpack_with_three_inputs() -> None:
    th = np.array([420.0, 0.03, 1.0, 2.0, 0.0, 0.0, 0.1, 0.2, 0.3, 0.4])  # b others: Re (2), Im (2)
    eff = Effect("unmodeled_mode", {}, tuple(th), {"p": 2, "m": 3, "gauge": 1})
    _, _, _, b = modes._unpack(eff, th)
    np.testing.assert_array_equal(b, [0.1 + 0.3j, 1.0, 0.2 + 0.4j])


def test_shift_effect_kind_and_keys() -> None:
    sh = flat(OMEGA)
    eff = modes.mode_shift_effect(sh, modal(modes.pole(W0, Z0), LEFT, RIGHT), 0, 0)
    assert eff.kind == "mode_shift" and eff.target == {"mode_index": 0}
    assert eff.data["omega_model_rad_s"] == pytest.approx(W0, rel=1e-14)
    assert KINDS[eff.kind].bounds(eff, sh)[1][0] == pytest.approx(3 * W0, rel=1e-14)


def _shifted(w, z, chans=None):
    sh0 = flat(OMEGA)
    lam = modes.pole(W0, Z0)
    md = modal(lam, 50.0 * LEFT, 50.0 * RIGHT)
    R = modes.mode_residue_points(sh0, md, 0)
    d = pair(R, modes.pole(w, z), sh0.s) - pair(R, lam, sh0.s)
    if chans is not None:
        d = np.where(np.isin(sh0.chan_idx, chans), d, 0.0)
    return sh0, md, sh0.G0 + d


@pytest.mark.parametrize("f", [0.25, 0.5, 1.0, 4.0])
def test_shift_scan_damping_factors(f: float) -> None:
    w = W0 * np.exp(np.linspace(-0.25, 0.25, 51)[10])
    sh0, md, Gm = _shifted(w, f * Z0)
    eff = modes.propose_mode_shift(flat(OMEGA, Gm=Gm), Parts.identity(sh0.n), md, 0, 0)
    assert eff.theta == pytest.approx((w, f * Z0), rel=1e-12)


def test_shift_scan_on_the_masked_points_only() -> None:
    w = W0 * np.exp(np.linspace(-0.25, 0.25, 51)[40])
    sh0, md, Gm = _shifted(w, 0.5 * Z0, chans=[1])
    sh = flat(OMEGA, Gm=Gm)
    eff = modes.propose_mode_shift(sh, Parts.identity(sh0.n), md, 0, 0, sh.chan_idx == 1)
    assert eff.theta == pytest.approx((w, 0.5 * Z0), rel=1e-12)


def test_shift_scan_damping_floor() -> None:
    """An undamped model mode starts from zeta 1e-5; the scan's damping never goes below it."""
    sh0 = flat(OMEGA)
    lam = complex(0.0, W0)
    md = modal(lam, 50.0 * LEFT, 50.0 * RIGHT)
    R = modes.mode_residue_points(sh0, md, 0)
    Gm = sh0.G0 + pair(R, modes.pole(W0, 2.5e-6), sh0.s) - pair(R, lam, sh0.s)
    eff = modes.propose_mode_shift(flat(OMEGA, Gm=Gm), Parts.identity(sh0.n), md, 0, 0)
    assert eff.theta[1] == 1e-5


def test_shift_scan_takes_the_least_chi_square_point() -> None:
    """Channels 0 and 3 have the mode at two different scan points; the noise ratio decides, the
    chi-square is computed here directly over the 51 x 5 scan."""
    grid_w = W0 * np.exp(np.linspace(-0.25, 0.25, 51))
    sh0, md, G1 = _shifted(grid_w[12], 2 * Z0, chans=[0])
    _, _, G2 = _shifted(grid_w[38], 0.5 * Z0, chans=[3])
    Gm = np.where(sh0.chan_idx == 0, G1, G2)
    R = modes.mode_residue_points(sh0, md, 0)
    base = Gm - (sh0.G0 - pair(R, md["lam"][0], sh0.s))
    picked = set()
    for ratio in np.geomspace(0.05, 20.0, 13):
        sig = np.abs(sh0.G0) * np.where(sh0.chan_idx == 0, 1.0, ratio) * np.geomspace(0.3, 3.0, sh0.n)
        best, cands = np.inf, None
        for w in grid_w:
            for z in Z0 * np.array([0.25, 0.5, 1.0, 2.0, 4.0]):
                chi = np.sum(np.abs((base - pair(R, modes.pole(w, z), sh0.s)) / sig) ** 2)
                if chi < best:
                    best, cands = chi, (w, z)
        eff = modes.propose_mode_shift(flat(OMEGA, Gm=Gm, sigma=sig), Parts.identity(sh0.n), md, 0, 0)
        assert eff.theta == pytest.approx(cands, rel=1e-12)
        picked.add(cands)
    assert len(picked) >= 2  # the premise


def test_candidate_modes_default_limit_is_eight_and_out_of_band_modes_are_skipped() -> None:
    sh = flat(OMEGA, sigma=np.full(4 * OMEGA.size, 2.0))
    ws = [50.0] + list(np.linspace(150.0, 900.0, 9))  # the first lies below the widened band
    lam = np.array([v for w in ws for v in (modes.pole(w, 0.02), np.conj(modes.pole(w, 0.02)))])
    sizes = [1e3] + [10.0 * (k + 1) for k in range(9)]
    left = np.column_stack([v for s_ in sizes for v in (s_ * LEFT, s_ * np.conj(LEFT))])
    right = np.vstack([RIGHT, np.conj(RIGHT)] * len(ws))
    md = {"lam": lam, "left": left, "right": right, "modes": list(range(0, 2 * len(ws), 2))}
    got = modes.candidate_modes(sh, md)
    vis = {i: sizes[i] / (0.02 * ws[i]) for i in range(1, len(ws))}
    order = sorted(vis, key=lambda i: -vis[i])
    assert got == [(i, 2 * i) for i in order[:8]]


def test_candidate_modes_threshold_scales_with_the_noise() -> None:
    sh = flat(OMEGA, sigma=np.full(4 * OMEGA.size, 2.0))
    lam = modes.pole(W0, Z0)
    peak = np.abs(np.outer(LEFT, RIGHT)).max() / abs(lam.real)
    assert modes.candidate_modes(sh, modal(lam, 6.1 / peak * LEFT, RIGHT)) == [(0, 0)]
    assert modes.candidate_modes(sh, modal(lam, 5.9 / peak * LEFT, RIGHT)) == []


def test_channel_residues_with_a_tiny_normal_matrix() -> None:
    """Noise 1e6 times the response: the 2 x 2 determinant is far below 1, the solve still exact."""
    sh0 = flat(OMEGA)
    sh = flat(OMEGA, sigma=1e6 * np.abs(sh0.G0))
    lam = complex(-6.0, 299.0)
    b1, b2 = modes._mode_basis(sh, Parts.identity(sh.n), lam)
    want = np.array([2.0 - 1.0j, 0.5j, -3.0, 1.0 + 1.0j])
    R = want.real[sh.chan_idx] * b1 + want.imag[sh.chan_idx] * b2
    Rk, chi = modes._channel_residues(sh, R, b1, b2)
    np.testing.assert_allclose(Rk, want, rtol=1e-9)


def _partial(channels, outputs=("y1", "y2"), inputs=("u1", "u2")):
    import dataclasses
    return dataclasses.replace(flat(OMEGA), channels=tuple(channels), outputs=outputs, inputs=inputs)


def test_rank_one_from_three_of_four_entries() -> None:
    c = np.array([2.0 - 1.0j, 0.5 + 3.0j])
    b = np.array([0.3 + 0.1j, -1.5 + 0.5j])
    chans = CHANNELS[:3]
    sh = _partial(chans)
    Rk = np.array([c[sh.outputs.index(o)] * b[sh.inputs.index(i)] for o, i in chans])
    cc, bb, g = modes._rank_one(sh, Rk)
    M = np.outer(cc, bb)
    for o, i in chans:
        k, j = sh.outputs.index(o), sh.inputs.index(i)
        assert M[k, j] == pytest.approx(c[k] * b[j], rel=1e-4)  # 20 alternating steps, not to rounding
    assert g == 1 and bb[1] == pytest.approx(1.0, rel=1e-15)


def test_rank_one_of_small_residues_with_an_unmeasured_output_and_input() -> None:
    """Residues of order 1e-3; an output and an input of the model with no measured channel get 0."""
    c = 1e-3 * np.array([2.0 - 1.0j, 0.5 + 3.0j, 0.0])
    b = 1e-2 * np.array([0.3 + 0.1j, -1.5 + 0.5j, 0.0])
    sh = _partial(CHANNELS, outputs=("y1", "y2", "y3"), inputs=("u1", "u2", "u3"))
    Rk = np.array([c[sh.outputs.index(o)] * b[sh.inputs.index(i)] for o, i in CHANNELS])
    cc, bb, g = modes._rank_one(sh, Rk)
    assert g == 1 and cc[2] == 0 and bb[2] == 0
    np.testing.assert_allclose(bb[:2], b[:2] / b[1], rtol=1e-9)
    np.testing.assert_allclose(cc[:2], c[:2] * b[1], rtol=1e-9)
