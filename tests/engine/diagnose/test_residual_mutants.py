"""The flat comparison, noise level, residual tests and error figures (app/engine/diagnose/residual.py).

Small models (two states per channel) and synthetic measurements made in the tests. Checked against
direct solves ``C (sI - A)^-1 B + D``, the closed forms of the chi-square, the second divided
difference and the lag-one correlation score written out point by point, brute-force running medians,
scipy's chi-square and normal tails, and the error figures summed by hand.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from app.engine.core.errors import InvalidParameterError, UnknownChannelError
from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import StateSpace
from app.engine.diagnose import residual as rs
from app.engine.diagnose.residual import NoiseLevel, ResidualTest, Shared

OMEGA = np.geomspace(50.0, 2000.0, 24)


def two_mode_model(units=None) -> StateSpace:
    """Two decoupled modes, two inputs, three outputs (y3 = y1 + y2), a feedthrough on y3/u2."""
    w1, z1, w2, z2 = 300.0, 0.05, 900.0, 0.03
    A = np.zeros((4, 4))
    A[0, 1] = A[2, 3] = 1.0
    A[1] = [-w1**2, -2 * z1 * w1, 0, 0]
    A[3] = [0, 0, -w2**2, -2 * z2 * w2]
    B = np.array([[0, 0], [2.0e4, -5.0e3], [0, 0], [7.0e3, 1.2e4]])
    C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0], [1.0, 0, 1.0, 0]])
    D = np.array([[0, 0], [0, 0], [0, 1e-3]])
    return StateSpace.from_arrays(A, B, C, D, ["u1", "u2"], ["y1", "y2", "y3"], units)


def direct(sys: StateSpace, o: str, i: str, omega: np.ndarray) -> np.ndarray:
    """``C (sI - A)^-1 B + D`` by a dense solve at every frequency."""
    oi, ii = sys.outputs.index(o), sys.inputs.index(i)
    n = sys.A.shape[0]
    return np.array([sys.C[oi] @ np.linalg.solve(1j * w * np.eye(n) - sys.A, sys.B[:, ii]) + sys.D[oi, ii]
                     for w in omega])


def noise(rng, sigma):
    sigma = np.asarray(sigma, dtype=float)
    return sigma / np.sqrt(2.0) * (rng.standard_normal(sigma.shape) + 1j * rng.standard_normal(sigma.shape))


# --- channels, flat model response, the Shared record ---------------------------------------------------

def test_unit_factor_closed_form() -> None:
    assert rs.unit_factor({"length": "mm", "force": "N"}, {"length": "m", "force": "N"}) == pytest.approx(1e-3)
    assert rs.unit_factor({"length": "m", "force": "N"}, {"length": "mm", "force": "kN"}) == pytest.approx(1e6)
    assert rs.unit_factor({"length": "um", "force": "kN"}, {"length": "m", "force": "N"}) == pytest.approx(1e-9)


def test_shared_channels_in_measurement_order_without_duplicates() -> None:
    sys = two_mode_model()
    fd1 = FrequencyData(OMEGA, (("y2", "u2"), ("zz", "u1"), ("y1", "u1"), ("y1", "q")), np.ones((4, OMEGA.size)))
    fd2 = FrequencyData(OMEGA, (("y1", "u1"), ("y3", "u2")), np.ones((2, OMEGA.size)))
    assert rs.shared_channels(sys, [fd1, fd2]) == [("y2", "u2"), ("y1", "u1"), ("y3", "u2")]
    assert rs.shared_channels(sys, []) == []


def test_model_response_flat_against_a_direct_solve() -> None:
    sys = two_mode_model()
    om2 = np.geomspace(80.0, 1500.0, 7)
    fd1 = FrequencyData(OMEGA, (("y3", "u2"), ("y1", "u1"), ("y2", "u1")), np.ones((3, OMEGA.size)))
    fd2 = FrequencyData(om2, (("y2", "u1"), ("y9", "u1"), ("y3", "u2")), np.ones((3, om2.size)))
    chans = [("y3", "u2"), ("y2", "u1")]
    got = rs.model_response_flat(sys, [fd1, fd2], chans)
    want = np.concatenate([direct(sys, "y3", "u2", OMEGA), direct(sys, "y2", "u1", OMEGA),
                           direct(sys, "y2", "u1", om2), direct(sys, "y3", "u2", om2)])
    np.testing.assert_allclose(got, want, rtol=1e-10)
    z = rs.model_response_flat(sys, [], chans)
    assert z.shape == (0,) and z.dtype == np.complex128


def test_build_shared_flattens_two_levels_with_std() -> None:
    sys = two_mode_model(units={"length": "mm"})
    rng = np.random.default_rng(1)
    om2 = np.geomspace(60.0, 1800.0, 11)
    ch1 = (("y1", "u1"), ("zz", "u1"), ("y2", "u2"))
    ch2 = (("y2", "u2"), ("y1", "u2"))
    G1 = np.array([1e-3 * direct(sys, o, i, OMEGA) if o != "zz" else np.ones(OMEGA.size) for o, i in ch1])
    G2 = np.array([1e-3 * direct(sys, o, i, om2) for o, i in ch2])
    S1 = 0.01 * np.abs(G1) + 1e-9
    S2 = 0.02 * np.abs(G2) + 1e-9
    M1, M2 = G1 + noise(rng, S1), G2 + noise(rng, S2)
    fd0 = FrequencyData(OMEGA, (("nope", "u1"),), np.ones((1, OMEGA.size)), std=np.ones((1, OMEGA.size)),
                        excitation_level=0.5)
    fd1 = FrequencyData(OMEGA, ch1, M1, std=S1, excitation_level=1.0)
    fd2 = FrequencyData(om2, ch2, M2, std=S2, excitation_level=2.0)
    sh = rs.build_shared(sys, [fd0, fd1, fd2])
    assert sh.factor == pytest.approx(1e-3)
    assert sh.channels == (("y1", "u1"), ("y2", "u2"), ("y1", "u2"))
    assert sh.outputs == ("y1", "y2") and sh.inputs == ("u1", "u2")
    assert sh.levels == (1.0, 2.0)  # the level without a shared channel is left out
    F, F2 = OMEGA.size, om2.size
    assert sh.segments == ((0, F), (F, 2 * F), (2 * F, 2 * F + F2), (2 * F + F2, 2 * F + 2 * F2))
    assert sh.n == 2 * F + 2 * F2
    w = np.concatenate([OMEGA, OMEGA, om2, om2])
    np.testing.assert_array_equal(sh.s, 1j * w)
    np.testing.assert_array_equal(sh.omega_rad_s, w)
    assert sh.s.dtype == np.complex128 and sh.Gm.dtype == np.complex128
    np.testing.assert_array_equal(sh.Gm, np.concatenate([M1[0], M1[2], M2[0], M2[1]]))
    G0 = 1e-3 * np.concatenate([direct(sys, "y1", "u1", OMEGA), direct(sys, "y2", "u2", OMEGA),
                                direct(sys, "y2", "u2", om2), direct(sys, "y1", "u2", om2)])
    np.testing.assert_allclose(sh.G0, G0, rtol=1e-10)
    rep = lambda vals, ns: np.concatenate([np.full(n, v) for v, n in zip(vals, ns, strict=True)])  # noqa: E731
    ns = [F, F, F2, F2]
    np.testing.assert_array_equal(sh.out_idx, rep([0, 1, 1, 0], ns))
    np.testing.assert_array_equal(sh.in_idx, rep([0, 1, 1, 1], ns))
    np.testing.assert_array_equal(sh.chan_idx, rep([0, 1, 1, 2], ns))
    np.testing.assert_array_equal(sh.level_idx, rep([0, 0, 1, 1], ns))
    for a in (sh.out_idx, sh.in_idx, sh.chan_idx, sh.level_idx):
        assert a.dtype == np.int64
    std = np.concatenate([S1[0], S1[2], S2[0], S2[1]])
    np.testing.assert_array_equal(sh.std, std)
    assert sh.coherence is None
    assert sh.noise.source == "std" and sh.noise.dof == np.inf
    np.testing.assert_allclose(sh.sigma, std, rtol=1e-12)  # above estimate_noise's floor
    # the floor: 1e-9 (|Gm| + 1e-3 max |Gm| of the channel run)
    fl = np.concatenate([1e-9 * (np.abs(sh.Gm[a:b]) + 1e-3 * np.max(np.abs(sh.Gm[a:b]))) for a, b in sh.segments])
    np.testing.assert_allclose(sh.extra["sigma_floor"], fl, rtol=1e-13)
    assert sh.model_output_index(1) == "y2"


def test_build_shared_coherence_and_estimated_noise() -> None:
    sys = two_mode_model()
    rng = np.random.default_rng(2)
    ch = (("y1", "u1"), ("y2", "u2"))
    G = np.array([direct(sys, o, i, OMEGA) for o, i in ch])
    coh = np.clip(0.9 + 0.05 * np.cos(np.arange(OMEGA.size))[None, :] * np.ones((2, 1)), 0, 1)
    M = G + noise(rng, 0.01 * np.abs(G))
    fd = FrequencyData(OMEGA, ch, M, coherence=coh)
    sh = rs.build_shared(sys, [fd], n_averages=8)
    assert sh.noise.source == "coherence" and sh.noise.dof == np.inf
    want = np.sqrt(np.abs(M) ** 2 * (1 - coh) / coh / 8).ravel()
    np.testing.assert_allclose(sh.sigma, want, rtol=1e-12)
    np.testing.assert_array_equal(sh.coherence, coh.ravel())
    assert sh.std is None
    # without the number of averages: estimated from the roughness of Gm - G0
    she = rs.build_shared(sys, [fd])
    assert she.noise.source == "estimated"
    sig, used = rs.roughness_sigma(M.ravel() - she.G0, np.tile(OMEGA, 2), she.segments, she.extra["sigma_floor"])
    np.testing.assert_allclose(she.sigma, sig, rtol=1e-13)
    assert she.noise.dof == used == 2 * (OMEGA.size - 2)
    # the model's own response as the measurement: the roughness is rounding, the floor holds
    G_exact = np.array([direct(sys, o, i, OMEGA) for o, i in ch])
    sh0 = rs.build_shared(sys, [FrequencyData(OMEGA, ch, G_exact)])
    np.testing.assert_allclose(sh0.sigma, sh0.extra["sigma_floor"], rtol=1e-12)
    # a std column on only one of two levels: the noise is estimated
    fd_s = FrequencyData(OMEGA, ch, M, std=0.01 * np.abs(G), excitation_level=1.0)
    fd_n = FrequencyData(OMEGA, ch, M, excitation_level=2.0)
    assert rs.build_shared(sys, [fd_s, fd_n]).noise.source == "estimated"
    assert rs.build_shared(sys, [fd_s, fd_n]).std is None


def test_build_shared_refuses() -> None:
    sys = two_mode_model()
    ch = (("y1", "u1"),)
    G = direct(sys, "y1", "u1", OMEGA)[None, :]
    with pytest.raises(InvalidParameterError, match="^the measurement holds no data$") as e:
        rs.build_shared(sys, [])
    assert e.value.field == "measurement_id"
    with pytest.raises(UnknownChannelError) as e2:
        rs.build_shared(sys, [FrequencyData(OMEGA, (("q", "u1"), ("y1", "r")), np.ones((2, OMEGA.size)))])
    assert e2.value.field == "measurement_id" and "q/u1" in str(e2.value) and "y1/r" in str(e2.value)
    fa = FrequencyData(OMEGA, ch, G, std=np.ones_like(G.real), excitation_level=1.0)
    fb = FrequencyData(OMEGA, ch, G, std=np.ones_like(G.real), excitation_level=2.0, units={"length": "mm"})
    with pytest.raises(InvalidParameterError, match="^all excitation levels must use the same units$") as e3:
        rs.build_shared(sys, [fa, fb])
    assert e3.value.field == "units"
    fz = FrequencyData(OMEGA, ch, np.zeros_like(G), std=np.ones_like(G.real))
    with pytest.raises(InvalidParameterError, match="^the measured response is zero on every shared channel$") as e4:
        rs.build_shared(sys, [fz])
    assert e4.value.field == "measurement_id"
    # one nonzero point is enough
    G1 = np.zeros_like(G)
    G1[0, 3] = 1e-9
    assert rs.build_shared(sys, [FrequencyData(OMEGA, ch, G1, std=np.ones_like(G.real))]).n == OMEGA.size
    short = np.geomspace(100, 200, 4)
    with pytest.raises(InvalidParameterError) as e5:
        rs.build_shared(sys, [FrequencyData(short, ch, direct(sys, "y1", "u1", short)[None, :])])
    assert e5.value.field == "std"


def test_shared_accessors_and_with_G0() -> None:
    sys = two_mode_model()
    ch = (("y1", "u1"),)
    G = direct(sys, "y1", "u1", OMEGA)[None, :]
    sh = rs.build_shared(sys, [FrequencyData(OMEGA, ch, 1.1 * G, std=0.01 * np.abs(G),
                                             coherence=np.full(G.shape, 0.9))])
    assert sh.coherence is not None and sh.std is not None
    sh.extra["x"] = 1
    G1 = 3.0 * sh.G0
    sh2 = sh.with_G0(G1)
    assert sh2.G0 is G1 and sh2.Gm is sh.Gm and sh2.noise is sh.noise and sh2.segments == sh.segments
    for f in ("s", "omega_rad_s", "out_idx", "in_idx", "chan_idx", "level_idx", "channels", "levels",
              "outputs", "inputs", "factor", "std", "coherence"):
        assert getattr(sh2, f) is getattr(sh, f)
    assert sh2.extra == sh.extra and sh2.extra is not sh.extra
    assert sh.sigma is sh.noise.sigma and sh.n == OMEGA.size and isinstance(sh.n, int)


# --- the noise estimator --------------------------------------------------------------------------------

def test_second_difference_weights_closed_form() -> None:
    w = np.array([1.0, 2.0, 3.0, 5.0, 9.0])
    W = rs._second_difference_weights(w)
    assert W.shape == (3, 3)
    np.testing.assert_allclose(W[:, 0], np.array([1.0, -2.0, 1.0]) / np.sqrt(6.0), rtol=1e-13)
    for k in range(3):
        x = w[k:k + 3]
        # the unit vector orthogonal to 1 and x (up to sign): the second divided difference
        v = np.cross(np.ones(3), x)
        v /= np.linalg.norm(v)
        assert abs(abs(W[:, k] @ v) - 1.0) < 1e-12
        assert W[1, k] < 0 < W[0, k] and W[2, k] > 0
        np.testing.assert_allclose(np.linalg.norm(W[:, k]), 1.0, rtol=1e-13)
        assert abs(W[:, k] @ (3.0 - 2.0 * x)) < 1e-12


def _brute_median(x: np.ndarray, window: int) -> np.ndarray:
    if x.size <= window:
        return np.full(x.size, np.median(x))
    h = window // 2
    pad = np.concatenate([np.full(h, x[0]), x, np.full(h, x[-1])])
    return np.array([np.median(pad[k:k + window]) for k in range(x.size)])


def test_running_median_against_brute_force() -> None:
    rng = np.random.default_rng(3)
    for n in (5, 15, 16, 40):
        x = rng.standard_normal((2, n))
        got = rs._running_median(x, 15)
        assert got.shape == x.shape
        for k in range(2):
            np.testing.assert_allclose(got[k], _brute_median(x[k], 15), rtol=1e-14)
    x = rng.standard_normal(7)
    y = rs._running_median(x, 15)
    y[0] = 99.0  # a copy, not a read-only broadcast view
    np.testing.assert_allclose(rs._running_median(np.arange(9.0), 3), [0, 1, 2, 3, 4, 5, 6, 7, 8])
    np.testing.assert_allclose(rs._running_median(np.array([5.0, 0, 0, 9, 1]), 3), [5, 0, 0, 1, 1])


def _brute_sigma(R: np.ndarray, w: np.ndarray) -> np.ndarray:
    d = []
    for k in range(R.size - 2):
        v = np.cross(np.ones(3), w[k:k + 3])
        v /= np.linalg.norm(v)
        d.append(v @ R[k:k + 3])
    med = _brute_median(np.abs(np.array(d)) ** 2, rs.ROUGHNESS_WINDOW) / np.log(2.0)
    var = np.concatenate([med[:1], med, med[-1:]])
    return np.sqrt(np.maximum(var, 1e-300))


def test_roughness_sigma_against_the_construction() -> None:
    rng = np.random.default_rng(4)
    om = np.concatenate([np.geomspace(10, 100, 40), np.geomspace(10, 100, 8)])
    sig_true = np.concatenate([np.linspace(1, 3, 40), np.full(8, 0.5)])
    R = noise(rng, sig_true) + (2.0 + 1j) * om  # a linear trend is annihilated
    segs = ((0, 40), (40, 48))
    sig, used = rs.roughness_sigma(R, om, segs)
    assert used == 38 + 6 and isinstance(used, float)
    np.testing.assert_allclose(sig[:40], _brute_sigma(R[:40], om[:40]), rtol=1e-9)
    np.testing.assert_allclose(sig[40:], _brute_sigma(R[40:], om[40:]), rtol=1e-9)
    # batch axes: each row on its own
    RR = np.stack([R, 2 * R])
    sb, _ = rs.roughness_sigma(RR, om, segs)
    np.testing.assert_allclose(sb[0], sig, rtol=1e-12)
    np.testing.assert_allclose(sb[1], 2 * sig, rtol=1e-9)
    # the floor, and the 1e-150 guard for an exactly linear residual
    fl = np.full(48, 1.7)
    sf, _ = rs.roughness_sigma(R, om, segs, fl)
    np.testing.assert_allclose(sf, np.maximum(sig, 1.7))
    lin = (1.0 + 0.5j) * np.arange(10.0)
    s0, _ = rs.roughness_sigma(lin, np.arange(10.0) + 1.0, ((0, 10),))
    assert np.all(s0 <= 1e-13) and np.all(s0 > 0)
    s00, _ = rs.roughness_sigma(np.zeros(10, complex), np.arange(10.0) + 1.0, ((0, 10),))
    np.testing.assert_allclose(s00, 1e-150)
    # white noise of a known level: the median estimator is close (large sample)
    om3 = np.geomspace(1, 1000, 4000)
    s3, _ = rs.roughness_sigma(noise(rng, np.full(4000, 2.0)), om3, ((0, 4000),))
    assert np.median(s3) == pytest.approx(2.0, rel=0.05)
    with pytest.raises(InvalidParameterError, match=r"^estimating the noise from the data needs at least 5 "
                       r"frequencies per channel; give a std column instead$") as e:
        rs.roughness_sigma(np.ones(4, complex), np.arange(4.0) + 1, ((0, 4),))
    assert e.value.field == "std"
    rs.roughness_sigma(np.ones(5, complex) * np.arange(5), np.arange(5.0) + 1, ((0, 5),))


def test_given_noise_from_std_with_the_floor() -> None:
    ch = (("y1", "u1"), ("q", "u1"), ("y2", "u1"))
    G = np.array([np.full(OMEGA.size, 1.0 + 0j), np.full(OMEGA.size, 5.0 + 0j), np.full(OMEGA.size, 2.0 + 0j)])
    std = np.array([np.full(OMEGA.size, 0.1), np.full(OMEGA.size, 0.2), np.full(OMEGA.size, 1e-12)])
    fd = FrequencyData(OMEGA, ch, G, std=std)
    nl = rs._given_noise([fd, fd], [("y1", "u1"), ("y2", "u1")], None)
    assert nl.source == "std" and nl.dof == np.inf and nl.sigma.dtype == np.float64
    want = np.concatenate([np.full(OMEGA.size, 0.1), np.full(OMEGA.size, 2e-9)] * 2)
    np.testing.assert_allclose(nl.sigma, want, rtol=1e-12)


# --- the residual tests ---------------------------------------------------------------------------------

def _flat_shared(omega_runs, Gm, G0, sigma, source="std", floor=None) -> Shared:
    w = np.concatenate(omega_runs)
    segs, a = [], 0
    for o in omega_runs:
        segs.append((a, a + o.size))
        a += o.size
    n = w.size
    chan = np.concatenate([np.full(o.size, k) for k, o in enumerate(omega_runs)])
    chans = tuple((f"y{k}", "u") for k in range(len(omega_runs)))
    extra = {} if floor is None else {"sigma_floor": floor}
    return Shared(1j * w, w, np.asarray(Gm, complex), np.asarray(G0, complex), chan, np.zeros(n, int), chan,
                  np.zeros(n, int), chans, (None,), tuple(c[0] for c in chans), ("u",), tuple(segs), 1.0,
                  NoiseLevel(np.asarray(sigma, float), source, np.inf), extra=extra)


def _brute_whiteness(r: np.ndarray, segs) -> tuple[float, float]:
    num = den = 0.0
    for a, b in segs:
        for f in range(a, b - 1):
            num += (r[f] * np.conj(r[f + 1])).real
            den += abs(r[f]) ** 2 * abs(r[f + 1]) ** 2 / 2
    return num, den


def test_chi_square_and_whiteness_closed_forms() -> None:
    rng = np.random.default_rng(5)
    R = rng.standard_normal(30) + 1j * rng.standard_normal(30)
    sig = rng.uniform(0.5, 2.0, 30)
    assert rs.chi_square(R, sig) == pytest.approx(2 * np.sum(np.abs(R / sig) ** 2), rel=1e-13)
    segs = ((0, 12), (12, 13), (13, 15), (15, 30))
    num, den = _brute_whiteness(R / sig, segs)
    z, p = rs.whiteness(R, sig, segs)
    assert z == pytest.approx(num / np.sqrt(den), rel=1e-12)
    assert p == pytest.approx(stats.norm.sf(num / np.sqrt(den)), rel=1e-12)
    n2, d2 = rs._whiteness_parts(R / sig, segs)
    assert float(n2) == pytest.approx(num, rel=1e-12) and float(d2) == pytest.approx(den, rel=1e-12)
    # batch axis
    nb, db = rs._whiteness_parts(np.stack([R / sig, 2 * R / sig]), segs)
    np.testing.assert_allclose(nb, [num, 4 * num], rtol=1e-12)
    np.testing.assert_allclose(db, [den, 16 * den], rtol=1e-12)
    # a smooth residual correlates positively, an alternating one negatively
    zs, ps = rs.whiteness(np.ones(20, complex), np.ones(20), ((0, 20),))
    assert zs == pytest.approx(19 / np.sqrt(19 / 2)) and ps < 1e-3
    za, pa = rs.whiteness((-1.0) ** np.arange(20) + 0j, np.ones(20), ((0, 20),))
    assert za == pytest.approx(-19 / np.sqrt(19 / 2)) and pa > 0.999
    # a small residual (den < 1) is scored all the same
    zsm, _ = rs.whiteness(np.full(20, 0.1 + 0j), np.ones(20), ((0, 20),))
    assert zsm == pytest.approx(19 * 0.01 / np.sqrt(19 * 1e-4 / 2), rel=1e-12)
    # nothing to correlate: (0, 1/2)
    assert rs.whiteness(np.ones(3, complex), np.ones(3), ((0, 1), (1, 2), (2, 3))) == (0.0, 0.5)
    assert rs.whiteness(np.zeros(5, complex), np.ones(5), ((0, 5),)) == (0.0, 0.5)


def test_residual_test_with_a_given_noise_level() -> None:
    rng = np.random.default_rng(6)
    om = np.geomspace(10, 1000, 40)
    G0 = 1.0 / (1 + 1j * om / 100)
    sig = np.full(80, 0.01)
    # noise only: explained
    R = noise(rng, sig)
    sh = _flat_shared([om, om], G0.repeat(1).tolist() * 2, np.tile(G0, 2), sig)
    t = rs.residual_test(R, sh)
    chi = 2 * np.sum(np.abs(R / sig) ** 2)
    assert t.dof == 160 and t.chi_square == pytest.approx(chi, rel=1e-12)
    assert t.statistic == pytest.approx(chi / 160, rel=1e-12)
    assert t.p_value == pytest.approx(stats.chi2.sf(chi, 160), rel=1e-10)
    num, den = _brute_whiteness(R / sig, sh.segments)
    assert t.whiteness_z == pytest.approx(num / np.sqrt(den), rel=1e-12)
    assert t.whiteness_p_value == pytest.approx(stats.norm.sf(num / np.sqrt(den)), rel=1e-10)
    assert t.alpha == rs.ALPHA_RESIDUAL and t.explained == (t.p_value >= 0.01 and t.whiteness_p_value >= 0.01)
    assert t.explained
    # a missing gain: large and smooth
    t2 = rs.residual_test(R + 0.05 * np.tile(G0, 2), sh)
    assert t2.p_value < 1e-6 and t2.whiteness_p_value < 1e-6 and not t2.explained
    # large but white: the size test fails only
    t3 = rs.residual_test(3 * R, sh)
    assert t3.p_value < 1e-6 and t3.whiteness_p_value >= 0.01 and not t3.explained
    # smooth but small in size: the whiteness test fails only
    Rs = 0.006 * np.exp(1j * np.linspace(0, 1, 80))
    t4 = rs.residual_test(Rs, sh)
    assert t4.p_value >= 0.01 and t4.whiteness_p_value < 0.01 and not t4.explained
    # alpha is the threshold of both tests
    for a in (t.p_value * 0.999, t.p_value * 1.001):
        ta = rs.residual_test(R, sh, alpha=a)
        assert ta.alpha == a and ta.explained == (min(t.p_value, t.whiteness_p_value) >= a)
    # a p-value equal to alpha passes (p >= alpha), for either test
    found = set()
    for seed in range(40):
        Rk = noise(np.random.default_rng(1000 + seed), sig)
        tk = rs.residual_test(Rk, sh)
        if min(tk.p_value, tk.whiteness_p_value) < 0.05:
            continue
        which = "size" if tk.p_value < tk.whiteness_p_value else "white"
        if which in found:
            continue
        found.add(which)
        te = rs.residual_test(Rk, sh, alpha=min(tk.p_value, tk.whiteness_p_value))
        assert te.explained
        assert not rs.residual_test(Rk, sh, alpha=min(tk.p_value, tk.whiteness_p_value) * (1 + 1e-9)).explained
    assert found == {"size", "white"}
    # within ten times the resolution of the numbers: explained whatever its pattern
    shf = _flat_shared([om, om], np.tile(G0, 2), np.tile(G0, 2), np.full(80, 1e-12), floor=np.full(80, 1e-10))
    tf = rs.residual_test(np.full(80, 0.99e-9 + 0j), shf)
    assert tf.p_value < 1e-6 and tf.explained
    fl = np.full(80, 1e-10)
    assert rs.residual_test((10.0 * fl).astype(complex), shf).explained  # at the bound: |R| <= 10 floor
    tg = rs.residual_test(np.full(80, 0.99e-9 + 0j) * np.r_[np.ones(79), 1.03], shf)
    assert not tg.explained
    assert not rs.residual_test(np.full(80, 0.99e-9 + 0j), _flat_shared([om, om], G0, G0, np.full(80, 1e-12))).explained


def test_residual_test_with_an_estimated_noise_level_uses_the_bootstrap_moments() -> None:
    rng = np.random.default_rng(7)
    om = np.geomspace(10, 1000, 30)
    sig = np.full(60, 0.02)
    R = noise(rng, sig) + 0.01 * np.exp(1j * np.tile(om, 2) / 300)
    sh = _flat_shared([om, om], np.ones(60), np.ones(60), sig, source="estimated", floor=np.full(60, 1e-6))
    sh.extra["null_moments"] = (0.8, 0.1, 0.3, 1.5)
    t = rs.residual_test(R, sh)
    sg, _ = rs.roughness_sigma(R, np.concatenate([om, om]), sh.segments, np.full(60, 1e-6))
    chi = 2 * np.sum(np.abs(R / sg) ** 2)
    assert t.chi_square == pytest.approx(chi, rel=1e-12) and t.statistic == pytest.approx(chi / 120, rel=1e-12)
    num, den = _brute_whiteness(R / sg, sh.segments)
    z = num / np.sqrt(den)
    assert t.p_value == pytest.approx(stats.norm.sf((chi / 120 - 0.8) / 0.1), rel=1e-9)
    assert t.whiteness_z == pytest.approx((z - 0.3) / 1.5, rel=1e-12)
    assert t.whiteness_p_value == pytest.approx(stats.norm.sf((z - 0.3) / 1.5), rel=1e-9)
    # the floor of the comparison bounds the re-estimated sigma
    shf = _flat_shared([om, om], np.ones(60), np.ones(60), sig, source="estimated", floor=np.full(60, 0.5))
    shf.extra["null_moments"] = (0.8, 0.1, 0.3, 1.5)
    tf = rs.residual_test(R, shf)
    assert tf.chi_square == pytest.approx(2 * np.sum(np.abs(R / 0.5) ** 2), rel=1e-12)


def test_null_moments_the_documented_bootstrap() -> None:
    om = np.geomspace(10, 1000, 20)
    sig = np.concatenate([np.full(20, 0.5), np.full(20, 2.0)])
    floor = np.full(40, 1e-3)
    sh = _flat_shared([om, om], np.ones(40), np.ones(40), sig, source="estimated", floor=floor)
    mom = rs._null_moments(sh)
    rng = np.random.default_rng(20260613)
    shape = (rs.BOOTSTRAP_REPLICATES, 40)
    n = sig / np.sqrt(2.0) * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape))
    st, zz = [], []
    for row in n:
        s1, _ = rs.roughness_sigma(row, sh.omega_rad_s, sh.segments, floor)
        st.append(rs.chi_square(row, s1) / 80)
        num, den = _brute_whiteness(row / s1, sh.segments)
        zz.append(num / np.sqrt(den))
    want = (np.mean(st), np.std(st, ddof=1), np.mean(zz), np.std(zz, ddof=1))
    np.testing.assert_allclose(mom, want, rtol=1e-9)
    assert sh.extra["null_moments"] == mom
    # cached: the stored moments are returned as they are
    sh.extra["null_moments"] = (1.0, 2.0, 3.0, 4.0)
    assert rs._null_moments(sh) == (1.0, 2.0, 3.0, 4.0)
    # five-point runs: some replicates have a whiteness denominator below 1
    om5 = np.geomspace(10, 1000, 5)
    sh5 = _flat_shared([om5, om5], np.ones(10), np.ones(10), np.ones(10), source="estimated", floor=np.full(10, 1e-3))
    m5 = rs._null_moments(sh5)
    rng = np.random.default_rng(20260613)
    n5 = 1 / np.sqrt(2.0) * (rng.standard_normal((rs.BOOTSTRAP_REPLICATES, 10))
                             + 1j * rng.standard_normal((rs.BOOTSTRAP_REPLICATES, 10)))
    z5, dens = [], []
    for row in n5:
        s1, _ = rs.roughness_sigma(row, sh5.omega_rad_s, sh5.segments, np.full(10, 1e-3))
        num, den = _brute_whiteness(row / s1, sh5.segments)
        z5.append(num / np.sqrt(den))
        dens.append(den)
    assert min(dens) < 1.0
    assert m5[2] == pytest.approx(np.mean(z5), rel=1e-9) and m5[3] == pytest.approx(np.std(z5, ddof=1), rel=1e-9)
    # the floor is used when there is one: a large floor makes every sigma the floor
    sh2 = _flat_shared([om, om], np.ones(40), np.ones(40), sig, source="estimated", floor=np.full(40, 100.0))
    m2 = rs._null_moments(sh2)
    rng = np.random.default_rng(20260613)
    n = sig / np.sqrt(2.0) * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape))
    st2 = np.mean(np.abs(n / 100.0) ** 2, axis=-1)
    assert m2[0] == pytest.approx(np.mean(st2), rel=1e-9) and m2[1] == pytest.approx(np.std(st2, ddof=1), rel=1e-9)
    # without a floor
    sh3 = _flat_shared([om, om], np.ones(40), np.ones(40), sig, source="estimated")
    m3 = rs._null_moments(sh3)
    assert m3[0] == pytest.approx(want[0], rel=0.5) and m3[0] != pytest.approx(m2[0], rel=0.5)


def test_estimated_noise_does_not_raise_false_alarms_and_sees_a_smooth_effect() -> None:
    om = np.geomspace(50, 2000, 60)
    G0 = 1.0 / (1 - (om / 600) ** 2 + 0.1j * om / 600)
    alarms = 0
    for seed in range(6):
        rng = np.random.default_rng(100 + seed)
        Gm = G0 + noise(rng, 0.01 * np.abs(G0))
        sh = _flat_shared([om], Gm, G0, np.ones(60), source="estimated", floor=1e-9 * np.abs(Gm))
        sig, _ = rs.roughness_sigma(Gm - G0, om, sh.segments, sh.extra["sigma_floor"])
        sh = _flat_shared([om], Gm, G0, sig, source="estimated", floor=1e-9 * np.abs(Gm))
        t = rs.residual_test(Gm - G0, sh)
        alarms += not t.explained
        t2 = rs.residual_test(Gm - 0.9 * G0, sh)
        assert not t2.explained and t2.whiteness_p_value < 1e-3
    assert alarms <= 1


def test_white_but_large() -> None:
    om = np.geomspace(10, 100, 12)
    sh = _flat_shared([om, om], np.ones(24), np.ones(24), np.ones(24))
    mk = lambda explained, pw: ResidualTest(5.0, 10.0, 48, 0.0, 0.0, pw, 0.01, explained)  # noqa: E731
    assert rs.white_but_large(mk(False, 0.5), sh)
    assert rs.white_but_large(mk(False, 0.01), sh)
    assert not rs.white_but_large(mk(False, 0.0099), sh)
    assert not rs.white_but_large(mk(True, 0.5), sh)
    sh10 = _flat_shared([om[:10], om], np.ones(22), np.ones(22), np.ones(22))
    assert rs.white_but_large(mk(False, 0.5), sh10)
    sh9 = _flat_shared([om, om[:9]], np.ones(21), np.ones(21), np.ones(21))
    assert not rs.white_but_large(mk(False, 0.5), sh9)


def test_residual_test_to_dict() -> None:
    t = ResidualTest(1.5, 30.0, 20, 0.04, 1.2, 0.11, 0.01, True)
    assert t.to_dict() == {"statistic": 1.5, "p_value": 0.04, "whiteness_p_value": 0.11, "explained": True,
                           "chi_square": 30.0, "dof": 20, "whiteness_z": 1.2, "alpha": 0.01}


# --- error figures --------------------------------------------------------------------------------------

def _two_level_shared():
    rng = np.random.default_rng(8)
    om = np.geomspace(50, 2000, 15)
    chans = (("y1", "u"), ("y2", "u"))
    Gm = {}
    for lev in range(2):
        for k in range(2):
            Gm[lev, k] = (1 + k) / (1 + 1j * om / 500) + 0.05 * noise(rng, np.ones(15)) + 0.3 * lev
    w = np.tile(om, 4)
    order = [(0, 0), (0, 1), (1, 0), (1, 1)]
    gm = np.concatenate([Gm[o] for o in order])
    segs = tuple((15 * j, 15 * j + 15) for j in range(4))
    chan = np.repeat([0, 1, 0, 1], 15)
    lev = np.repeat([0, 0, 1, 1], 15)
    sh = Shared(1j * w, w, gm, gm.copy(), chan, np.zeros(60, int), chan, lev, chans, (0.5, 2.0),
                ("y1", "y2"), ("u",), segs, 1.0, NoiseLevel(np.full(60, 0.05), "std", np.inf))
    return sh, om, Gm, order


def test_error_figures_pooled_over_levels_by_hand() -> None:
    sh, om, Gm, order = _two_level_shared()
    rng = np.random.default_rng(9)
    G = sh.Gm * (1.1 * np.exp(0.2j)) + 0.01 * noise(rng, np.ones(60))
    out = rs.error_figures(sh, G)
    e = sh.Gm - G
    assert out["nrmse"] == pytest.approx(np.sqrt(np.sum(np.abs(e) ** 2) / np.sum(np.abs(sh.Gm) ** 2)), rel=1e-10)
    yc = sum(np.sum(np.abs(sh.Gm[a:b] - sh.Gm[a:b].mean()) ** 2) for a, b in sh.segments)
    assert out["fit_percent"] == pytest.approx(100 * (1 - np.sqrt(np.sum(np.abs(e) ** 2) / yc)), rel=1e-10)
    db = 20 * np.log10(np.abs(G) / np.abs(sh.Gm))
    ph = np.degrees(np.angle(G / sh.Gm))
    assert out["db_rms"] == pytest.approx(np.sqrt(np.mean(db**2)), rel=1e-10)
    assert out["phase_rms_deg"] == pytest.approx(np.sqrt(np.mean(ph**2)), rel=1e-10)
    rows = out["per_channel"]
    assert [(r["output"], r["excitation_level"]) for r in rows] == [("y1", 0.5), ("y2", 0.5), ("y1", 2.0), ("y2", 2.0)]
    for r, (a, b) in zip(rows, sh.segments, strict=True):
        assert r["nrmse"] == pytest.approx(np.sqrt(np.sum(np.abs(e[a:b]) ** 2) / np.sum(np.abs(sh.Gm[a:b]) ** 2)),
                                           rel=1e-10)
    # the level views are built once and kept
    views = sh.extra["level_views"]
    assert len(views) == 2 and views[1][1] == [(30, 45), (45, 60)]
    fd1 = views[1][0]
    assert fd1.excitation_level == 2.0 and fd1.channels == (("y1", "u"), ("y2", "u"))
    np.testing.assert_array_equal(fd1.omega_rad_s, om)
    np.testing.assert_array_equal(fd1.response, np.array([Gm[1, 0], Gm[1, 1]]))
    assert rs._level_views(sh) is views


def test_error_figures_of_small_responses() -> None:
    sh, om, Gm, order = _two_level_shared()
    small = Shared(sh.s, sh.omega_rad_s, 1e-4 * sh.Gm, sh.G0, sh.out_idx, sh.in_idx, sh.chan_idx, sh.level_idx,
                   sh.channels, sh.levels, sh.outputs, sh.inputs, sh.segments, 1.0, sh.noise)
    G = 1.1e-4 * sh.Gm
    out = rs.error_figures(small, G)
    assert out["nrmse"] == pytest.approx(0.1, rel=1e-9)
    yc = sum(np.sum(np.abs(small.Gm[a:b] - small.Gm[a:b].mean()) ** 2) for a, b in sh.segments)
    assert out["fit_percent"] == pytest.approx(100 * (1 - np.sqrt(np.sum(np.abs(0.1e-4 * sh.Gm) ** 2) / yc)), rel=1e-9)


def test_error_figures_one_level_and_non_finite_figures() -> None:
    om = np.geomspace(50, 2000, 10)
    g = 1 / (1 + 1j * om / 300)
    gm = np.concatenate([g, np.zeros(10)])
    w = np.tile(om, 2)
    chan = np.repeat([0, 1], 10)
    sh = Shared(1j * w, w, gm, gm, chan, np.zeros(20, int), chan, np.zeros(20, int), (("a", "u"), ("b", "u")),
                (None,), ("a", "b"), ("u",), ((0, 10), (10, 20)), 1.0, NoiseLevel(np.full(20, 0.1), "std", np.inf))
    G = np.concatenate([1.2 * g, 0.1 * g])
    out = rs.error_figures(sh, G)
    assert out["nrmse"] == pytest.approx(np.sqrt(np.sum(np.abs(0.2 * g) ** 2 + np.abs(0.1 * g) ** 2) /
                                                 np.sum(np.abs(g) ** 2)), rel=1e-10)
    assert "excitation_level" not in out["per_channel"][0]
    assert out["per_channel"][1]["nrmse"] is None and out["per_channel"][0]["nrmse"] == pytest.approx(0.2)
    # all-zero measurement: no nrmse, no fit
    sh0 = Shared(1j * om, om, np.zeros(10, complex), g, np.zeros(10, int), np.zeros(10, int), np.zeros(10, int),
                 np.zeros(10, int), (("a", "u"),), (None,), ("a",), ("u",), ((0, 10),), 1.0,
                 NoiseLevel(np.full(10, 0.1), "std", np.inf))
    o0 = rs.error_figures(sh0, g)
    assert o0["nrmse"] is None and o0["fit_percent"] is None
    # a constant channel: fit percent undefined
    shc = Shared(1j * om, om, np.ones(10, complex), g, np.zeros(10, int), np.zeros(10, int), np.zeros(10, int),
                 np.zeros(10, int), (("a", "u"),), (None,), ("a",), ("u",), ((0, 10),), 1.0,
                 NoiseLevel(np.full(10, 0.1), "std", np.inf))
    oc = rs.error_figures(shc, g)
    assert oc["fit_percent"] is None and oc["nrmse"] == pytest.approx(np.sqrt(np.mean(np.abs(1 - g) ** 2)))


def test_finite_and_noise_nrmse() -> None:
    assert rs._finite({"a": float("inf"), "b": float("nan"), "c": 1.5, "d": "x", "e": None, "f": 3}) == \
        {"a": None, "b": None, "c": 1.5, "d": "x", "e": None, "f": 3}
    om = np.geomspace(10, 100, 6)
    gm = np.arange(1, 7) * (1 + 1j)
    sig = np.arange(6) * 0.1
    sh = _flat_shared([om], gm, gm, sig)
    assert rs.noise_nrmse(sh) == pytest.approx(np.sqrt(np.sum(sig**2) / np.sum(np.abs(gm) ** 2)), rel=1e-13)
