"""The proposals the fast effect tests did not reach: ``modal_data`` and ``propose_unmodeled``
(modes.py), ``propose_participation`` (participation.py), ``propose_nonlinearity`` (nonlinear.py).

Small models (two or three modes, four to six states) and measured data made here from known
effects: the modal data against the modal sum ``sum_k C v_k w_k B / (s - lambda_k) = C (sI - A)^-1 B``
(direct solves), the unmodelled-mode guess against a brute-force search of the same frequency and
damping grid with per-channel least squares (numpy.linalg.lstsq) and an SVD rank-one factorisation,
the per-level guesses against the truth of each level.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.core.statespace import StateSpace
from app.engine.diagnose import modes
from app.engine.diagnose.base import Parts
from app.engine.diagnose.nonlinear import propose_nonlinearity
from app.engine.diagnose.participation import propose_participation
from app.engine.diagnose.residual import NoiseLevel, Shared

FACTOR = 1e3


def block(w, z):
    return np.array([[0.0, 1.0], [-w * w, -2 * z * w]])


def model(wz=((520.0, 0.02), (200.0, 0.03)), real_pole=None, outputs=("y_a", "y_t"), inputs=("u", "w"),
          B=None, C=None) -> StateSpace:
    """Modes in the order given (not sorted), optionally a real pole; rank-one residues per mode."""
    n = 2 * len(wz) + (1 if real_pole is not None else 0)
    A = np.zeros((n, n))
    for k, (w, z) in enumerate(wz):
        A[2 * k:2 * k + 2, 2 * k:2 * k + 2] = block(w, z)
    if real_pole is not None:
        A[-1, -1] = real_pole
    rng = np.random.default_rng(11)
    if B is None:
        B = np.zeros((n, 2))
        for k in range(len(wz)):
            B[2 * k + 1] = [1.0, 0.4 + 0.3 * k]
        if real_pole is not None:
            B[-1] = [50.0, 20.0]
    if C is None:
        C = np.zeros((2, n))
        for k in range(len(wz)):
            C[:, 2 * k] = [1.0, 0.6 - 0.9 * k]
        if real_pole is not None:
            C[:, -1] = [1.0, 1.0]
    assert rng is not None
    return StateSpace.from_arrays(A, B, C, None, list(inputs), list(outputs))


def direct(A, B, C, w):
    n = A.shape[0]
    return np.stack([C @ np.linalg.solve(1j * x * np.eye(n) - A, B) for x in w], axis=-1)


def upper(w, z):
    return complex(-z * w, w * np.sqrt(1 - z * z))


def pair(R, lam, s):
    return R / (s - lam) + np.conj(R) / (s - np.conj(lam))


def shared(m: StateSpace, grids, G_extra=None, rel=0.0, seed=0, outs=None, ins=None, levels=None,
           sigma_rel=0.01) -> Shared:
    """The flat comparison of every channel of ``m`` on each level's grid; the measurement is the model's
    response plus ``G_extra(level, w)`` (shape (p, m, F), measurement units) plus complex noise of
    std ``rel`` |G|."""
    outs = tuple(m.outputs) if outs is None else outs
    ins = tuple(m.inputs) if ins is None else ins
    channels = tuple((o, i) for o in outs for i in ins)
    rng = np.random.default_rng(seed)
    s_, gm_, g0_, o_, i_, c_, l_, segs = [], [], [], [], [], [], [], []
    start = 0
    for lev, w in enumerate(grids):
        G = FACTOR * direct(m.A, m.B, m.C, w)
        Gm = G + (0.0 if G_extra is None else G_extra(lev, w))
        for k, (o, i) in enumerate(channels):
            oi, ii = m.output_index(o), m.input_index(i)
            s_.append(1j * w)
            g0_.append(G[oi, ii])
            gm_.append(Gm[oi, ii])
            o_.append(np.full(w.size, outs.index(o)))
            i_.append(np.full(w.size, ins.index(i)))
            c_.append(np.full(w.size, k))
            l_.append(np.full(w.size, lev))
            segs.append((start, start + w.size))
            start += w.size
    G0, Gm = np.concatenate(g0_), np.concatenate(gm_)
    sig = sigma_rel * np.abs(Gm) + 1e-3 * np.abs(Gm).max()
    if rel:
        Gm = Gm + sig / np.sqrt(2) * (rng.standard_normal(Gm.size) + 1j * rng.standard_normal(Gm.size))
    s = np.concatenate(s_)
    lv = tuple(range(len(grids))) if levels is None else levels
    return Shared(s, s.imag.copy(), Gm, G0, np.concatenate(o_), np.concatenate(i_), np.concatenate(c_),
                  np.concatenate(l_), channels, lv, outs, ins, tuple(segs), FACTOR,
                  NoiseLevel(sig, "std", float("inf")))


GRID = np.geomspace(100.0, 1000.0, 81)


# --------------------------------------------------------------------------------------------
# modal_data


def test_modal_data_is_the_modal_sum_restricted_to_the_shared_channels() -> None:
    m = model(real_pole=-80.0, outputs=("q", "p"))
    # the comparison holds the outputs and inputs in another order than the model
    sh = shared(m, [GRID], outs=("p", "q"), ins=("w", "u"))
    md = modes.modal_data(m, sh)
    assert sh.extra["modal"] is md
    lam = md["lam"]
    # the modal sum of the residues left[:, k] right[k, :] is the response on the comparison's channels
    w = np.geomspace(50.0, 2000.0, 30)
    G = direct(m.A, m.B, m.C, w)
    want = G[np.ix_([1, 0], [1, 0])]
    got = np.einsum("ok,ki,kf->oif", md["left"], md["right"], 1.0 / (1j * w[None, :] - lam[:, None]))
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * np.abs(want).max())
    np.testing.assert_allclose(md["V"] @ np.diag(lam) @ md["W"], m.A, atol=1e-8 * np.abs(m.A).max())
    np.testing.assert_allclose(md["W"] @ md["V"], np.eye(5), atol=1e-10)
    # the oscillatory modes' upper poles by natural frequency; the real pole is none of them
    assert len(md["modes"]) == 2
    ups = [lam[k] for k in md["modes"]]
    np.testing.assert_allclose(ups, [upper(200.0, 0.03), upper(520.0, 0.02)], rtol=1e-12)
    assert md["omega_zeta"] == [pytest.approx((200.0, 0.03), rel=1e-12), pytest.approx((520.0, 0.02), rel=1e-12)]
    assert all(isinstance(k, int) for k in md["modes"])
    assert md["names"] == ["mode_1", "mode_2"]  # without y_a and y_t: by natural frequency
    assert modes.modal_data(m, sh) is md  # once per diagnosis


def test_modal_data_names_by_participation() -> None:
    m = model(outputs=("y_a", "y_t"))
    from app.engine.core import modes as core_modes

    sh = shared(m, [GRID])
    md = modes.modal_data(m, sh)
    named = core_modes.name_by_participation(m.A, m.B, {o: m.C[i] for i, o in enumerate(m.outputs)})
    want = [named.name_of(complex(md["lam"][k])) for k in md["modes"]]
    assert md["names"] == [x.name if x is not None else f"mode_{i + 1}" for i, x in enumerate(want)]
    m2 = model(outputs=("p", "q"))
    md2 = modes.modal_data(m2, shared(m2, [GRID]))
    assert md2["names"] == ["mode_1", "mode_2"]


def test_modal_data_of_nearly_defective_eigenvectors_is_none() -> None:
    A = np.zeros((4, 4))
    A[:2, :2] = block(300.0, 0.02)
    A[2:, 2:] = [[-5.0, 1.0], [0.0, -5.0 - 1e-12]]  # a Jordan-like pair: eigenvectors nearly parallel
    m = StateSpace.from_arrays(A, np.ones((4, 1)), np.ones((1, 4)), None, ["u"], ["y"])
    sh = shared(m, [GRID])
    assert np.linalg.cond(np.linalg.eig(A)[1]) > 1e10
    assert modes.modal_data(m, sh) is None and sh.extra["modal"] is None
    # a merely poorly conditioned one is kept
    A[2:, 2:] = [[-5.0, 1.0], [0.0, -5.0 - 1e-3]]
    m = StateSpace.from_arrays(A, np.ones((4, 1)), np.ones((1, 4)), None, ["u"], ["y"])
    assert 1e2 < np.linalg.cond(np.linalg.eig(A)[1]) < 1e10
    assert modes.modal_data(m, shared(m, [GRID])) is not None


def test_modal_data_threshold_of_an_oscillatory_pole() -> None:
    # a pole pair with imaginary part 1e-6 at |lambda| ~ 5 (above 1e-9 max(|lambda|, 1)): oscillatory;
    # imaginary parts below it count as real
    A = np.zeros((4, 4))
    A[:2, :2] = block(300.0, 0.02)
    A[2:, 2:] = [[-5.0, 1e-6], [-1e-6, -5.0]]
    m = StateSpace.from_arrays(A, np.ones((4, 1)), np.ones((1, 4)), None, ["u"], ["y"])
    md = modes.modal_data(m, shared(m, [GRID]))
    assert len(md["modes"]) == 2 and abs(md["lam"][md["modes"][0]]) == pytest.approx(5.0, rel=1e-9)
    for im in (1e-10, 1.5e-9):  # below 5e-9
        A[2:, 2:] = [[-5.0, im], [-im, -5.0]]
        m = StateSpace.from_arrays(A, np.ones((4, 1)), np.ones((1, 4)), None, ["u"], ["y"])
        md = modes.modal_data(m, shared(m, [GRID]))
        assert len(md["modes"]) == 1
    # 1e-7 at 5 rad/s is oscillatory here, but not for the participation naming (1e-9 of the largest
    # |lambda|, 300): it gets the fallback name by its position
    A[2:, 2:] = [[-5.0, 1e-7], [-1e-7, -5.0]]
    m = StateSpace.from_arrays(A, np.ones((4, 1)), np.ones((1, 4)), None, ["u"], ["y"])
    md = modes.modal_data(m, shared(m, [GRID]))
    assert len(md["modes"]) == 2 and md["names"][0] == "mode_1"
    # for |lambda| < 1 the threshold is 1e-9 absolute
    A[2:, 2:] = [[-0.5, 1.5e-9], [-1.5e-9, -0.5]]
    m = StateSpace.from_arrays(A, np.ones((4, 1)), np.ones((1, 4)), None, ["u"], ["y"])
    md = modes.modal_data(m, shared(m, [GRID]))
    assert len(md["modes"]) == 2


# --------------------------------------------------------------------------------------------
# propose_unmodeled


C_TRUE = np.array([2.0 + 1.0j, -0.5 + 0.8j])  # over (y_a, y_t)
B_TRUE = np.array([0.7 - 0.2j, 1.0])  # over (u, w)
W_U, Z_U = 710.0, 0.02


def extra_mode(lev, w):
    R = FACTOR * np.outer(C_TRUE, B_TRUE) * 1e-2
    return pair(R[:, :, None], upper(W_U, Z_U), 1j * w[None, None, :])


def brute_force(sh, parts, R, w0):
    """The (w, z) of the 5 x 5 grid about w0 with the smallest chi-square of per-channel weighted least
    squares of a real mode's two residue components, and those residues."""
    best = None
    oi = parts.out_mult * parts.in_mult
    for w in w0 * np.array([0.97, 0.985, 1.0, 1.015, 1.03]):
        for z in (0.003, 0.01, 0.03, 0.1, 0.3):
            lam = upper(w, z)
            b1 = oi * (1 / (sh.s - lam) + 1 / (sh.s - np.conj(lam)))
            b2 = oi * (1j / (sh.s - lam) - 1j / (sh.s - np.conj(lam)))
            chi, Rk = 0.0, []
            for k in range(len(sh.channels)):
                msk = sh.chan_idx == k
                wt = 1.0 / sh.sigma[msk]
                M = np.column_stack([b1[msk] * wt, b2[msk] * wt])
                Mr = np.vstack([M.real, M.imag])
                y = R[msk] * wt
                yr = np.r_[y.real, y.imag]
                x, *_ = np.linalg.lstsq(Mr, yr, rcond=None)
                e = yr - Mr @ x
                chi += 2 * float(e @ e)
                Rk.append(x[0] + 1j * x[1])
            if best is None or chi < best[0]:
                best = (chi, w, z, np.array(Rk))
    return best


def excess_peaks(sh, parts):
    """Frequencies of the local maxima of the 3-point mean of the per-frequency excess power, strongest first."""
    R = sh.Gm - parts.response(sh.G0)
    wu = np.unique(sh.omega_rad_s)
    ex = np.array([np.mean(np.abs(R[sh.omega_rad_s == x] / sh.sigma[sh.omega_rad_s == x]) ** 2) - 1 for x in wu])
    pad = np.r_[0.0, ex, 0.0]
    sm = (pad[:-2] + pad[1:-1] + pad[2:]) / 3.0
    ext = np.r_[-np.inf, sm, -np.inf]
    pk = [k - 1 for k in range(1, ext.size - 1) if ext[k] > ext[k - 1] and ext[k] > ext[k + 1]]
    pk.sort(key=lambda k: -sm[k])
    return wu, sm, pk


def residue_matrix(eff):
    w, z, c, b = modes._unpack(eff, np.asarray(eff.theta))
    return np.outer(c, b)


def test_unmodelled_mode_guess_against_brute_force() -> None:
    m = model()
    sh = shared(m, [GRID], G_extra=extra_mode, rel=1.0, seed=4)
    parts = Parts.identity(sh.n)
    got = modes.propose_unmodeled(sh, parts, n_peaks=2, model_modes=[(200.0, 0.03), (520.0, 0.02)])
    assert len(got) == 2
    wu, sm, pk = excess_peaks(sh, parts)
    R = sh.Gm - sh.G0
    for e, k in zip(got, pk[:2], strict=True):
        chi, w, z, Rk = brute_force(sh, parts, R, wu[k])
        assert e.theta[0] == pytest.approx(w, rel=1e-12) and e.theta[1] == z
        # the rank-one factorisation of the per-channel residues (all four measured: the SVD's)
        M = Rk.reshape(2, 2)
        U, S, Vh = np.linalg.svd(M)
        np.testing.assert_allclose(residue_matrix(e), S[0] * np.outer(U[:, 0], Vh[0]), rtol=1e-6,
                                   atol=1e-9 * np.abs(M).max())
        assert e.kind == "unmodeled_mode" and e.target == {}
        assert e.data["p"] == 2 and e.data["m"] == 2 and e.data["outputs"] == ("y_a", "y_t")
        assert e.data["inputs"] == ("u", "w") and e.data["model_modes"] == [(200.0, 0.03), (520.0, 0.02)]
        g = e.data["gauge"]
        b = modes._unpack(e, np.asarray(e.theta))[3]
        assert b[g] == 1.0 and np.all(np.abs(b) <= 1.0 + 1e-12)
    # the strongest peak is the unmodelled mode, its residue the truth's to the noise
    first = got[0]
    assert first.theta[0] == pytest.approx(W_U, rel=0.016)
    R_true = FACTOR * 1e-2 * np.outer(C_TRUE, B_TRUE)
    np.testing.assert_allclose(residue_matrix(first), R_true, rtol=0.5, atol=0.3 * np.abs(R_true).max())
    assert first.data["gauge"] == 1  # |b_w| = 1 > |b_u|
    assert len(first.theta) == 2 + 4 + 2


def test_unmodelled_mode_exact_data_one_peak_and_the_grid_point() -> None:
    m = model()
    # the mode sits exactly on a grid frequency and damping: the guess is the truth
    w_grid = GRID[np.argmin(np.abs(GRID - 700.0))]

    def exact(lev, w):
        R = FACTOR * np.outer(C_TRUE, B_TRUE) * 1e-2
        return pair(R[:, :, None], upper(w_grid, 0.01), 1j * w[None, None, :])

    sh = shared(m, [GRID], G_extra=exact)
    got = modes.propose_unmodeled(sh, Parts.identity(sh.n), n_peaks=1)
    assert len(got) == 1
    e = got[0]
    assert e.theta[0] == pytest.approx(w_grid, rel=1e-12) and e.theta[1] == 0.01
    R_true = FACTOR * 1e-2 * np.outer(C_TRUE, B_TRUE)
    np.testing.assert_allclose(residue_matrix(e), R_true, rtol=1e-8)
    np.testing.assert_allclose(modes._unpack(e, np.asarray(e.theta))[3], B_TRUE / B_TRUE[1], rtol=1e-8)
    assert e.data["model_modes"] == []


def test_unmodelled_mode_through_the_accepted_factors() -> None:
    """With an input gain accepted, the residual and the basis go through it."""
    m = model()
    gain = 1.3
    w_grid = GRID[np.argmin(np.abs(GRID - 700.0))]

    def with_gain(lev, w):
        G = FACTOR * direct(m.A, m.B, m.C, w)
        R = FACTOR * np.outer(C_TRUE, B_TRUE) * 1e-2
        out = G + pair(R[:, :, None], upper(w_grid, 0.03), 1j * w[None, None, :])
        out[:, 1, :] *= gain
        return out - G

    sh = shared(m, [GRID], G_extra=with_gain)
    in_mult = np.where(sh.in_idx == 1, gain, 1.0).astype(complex)
    parts = Parts(in_mult, np.ones(sh.n, complex), np.zeros(sh.n, complex))
    e = modes.propose_unmodeled(sh, parts, n_peaks=1)[0]
    assert e.theta[0] == pytest.approx(w_grid, rel=1e-12) and e.theta[1] == 0.03
    np.testing.assert_allclose(residue_matrix(e), FACTOR * 1e-2 * np.outer(C_TRUE, B_TRUE), rtol=1e-8)


def test_unmodelled_mode_peaks_in_order_and_limited() -> None:
    m = model()

    def two(lev, w):
        s = 1j * w[None, None, :]
        R1 = FACTOR * 1e-2 * np.outer(C_TRUE, B_TRUE)
        return pair(R1[:, :, None], upper(700.0, 0.01), s) + pair(0.3 * R1[:, :, None], upper(300.0, 0.01), s)

    sh = shared(m, [GRID], G_extra=two)
    parts = Parts.identity(sh.n)
    wu, sm, pk = excess_peaks(sh, parts)
    got = modes.propose_unmodeled(sh, parts, n_peaks=3)
    assert len(got) == min(3, len(pk))
    assert got[0].theta[0] == pytest.approx(700.0, rel=0.02)
    assert abs(got[1].theta[0] - 300.0) < 0.02 * 300.0
    for e, k in zip(got, pk, strict=False):
        assert brute_force(sh, parts, sh.Gm - sh.G0, wu[k])[1] == pytest.approx(e.theta[0], rel=1e-12)
    assert len(modes.propose_unmodeled(sh, parts, n_peaks=1)) == 1
    assert modes.propose_unmodeled(sh, parts)[0].theta == got[0].theta  # n_peaks defaults to 3
    assert len(modes.propose_unmodeled(sh, parts)) == len(got)


def test_unmodelled_mode_on_two_and_one_frequencies() -> None:
    m = model()
    for grid in (np.array([690.0, 710.0]), np.array([700.0])):
        sh = shared(m, [grid], G_extra=extra_mode)
        parts = Parts.identity(sh.n)
        got = modes.propose_unmodeled(sh, parts, n_peaks=3)
        R = sh.Gm - sh.G0
        ex = [np.mean(np.abs(R[sh.omega_rad_s == x] / sh.sigma[sh.omega_rad_s == x]) ** 2) - 1 for x in grid]
        k = int(np.argmax(ex))  # fewer than three points: no smoothing
        assert len(got) == 1
        if grid.size == 2:
            assert got[0].theta[0] == pytest.approx(brute_force(sh, parts, R, grid[k])[1], rel=1e-12)
        else:  # one point per channel fits every pole of the grid exactly: any of them
            assert 0.97 * 700.0 - 1e-9 <= got[0].theta[0] <= 1.03 * 700.0 + 1e-9


def test_unmodelled_mode_one_input_one_output() -> None:
    A = block(300.0, 0.02)
    m = StateSpace.from_arrays(A, [[0.0], [1.0]], [[1.0, 0.0]], None, ["u"], ["y"])
    w_grid = GRID[np.argmin(np.abs(GRID - 700.0))]

    def ex(lev, w):
        return pair(np.array([[5.0 - 2.0j]])[:, :, None], upper(w_grid, 0.1), 1j * w[None, None, :])

    sh = shared(m, [GRID], G_extra=ex)
    e = modes.propose_unmodeled(sh, Parts.identity(sh.n), n_peaks=1)[0]
    assert e.theta[:2] == pytest.approx((w_grid, 0.1), rel=1e-12)
    assert e.data["gauge"] == 0 and len(e.theta) == 4
    np.testing.assert_allclose(e.theta[2:], [5.0, -2.0], rtol=1e-8)


# --------------------------------------------------------------------------------------------
# propose_participation


def test_participation_guess() -> None:
    # the second input excites the 520 rad/s mode more than the first: the gauge is on it
    B = np.zeros((4, 2))
    B[1] = [0.3, 1.0]  # the first block: the 520 rad/s mode
    B[3] = [1.0, 0.4]  # the 200 rad/s mode
    m = model(B=B)
    sh = shared(m, [GRID], rel=1.0, seed=2)
    parts = Parts.identity(sh.n)
    md = modes.modal_data(m, sh)
    mi = 1
    k = md["modes"][mi]
    assert abs(md["lam"][k]) == pytest.approx(520.0)
    e = propose_participation(sh, parts, md, mi, k)
    start = modes.propose_mode_shift(sh, parts, md, mi, k)
    assert e.kind == "mode_participation" and e.target == {"mode_index": 1}
    assert e.theta == (start.theta[0], start.theta[1], 1.0, 1.0, 1.0)
    assert e.theta[0] == pytest.approx(520.0, rel=0.006)  # the scan's 1 % steps about the model's mode
    d = e.data
    assert d["lam"] == md["lam"][k] and d["pole_index"] == k and d["mode_name"] == md["names"][mi]
    assert d["omega_model_rad_s"] == pytest.approx(520.0, rel=1e-12)
    assert d["zeta_model"] == pytest.approx(0.02, rel=1e-9)
    assert d["p"] == 2 and d["m"] == 2 and d["gauge"] == 1
    assert d["outputs"] == ("y_a", "y_t") and d["inputs"] == ("u", "w")
    # the residue at every point: C v_k w_k B at the point's output and input, measurement units
    lam, V = np.linalg.eig(m.A)
    j = int(np.argmin(np.abs(lam - md["lam"][k])))
    Rm = np.outer(m.C @ V[:, j], np.linalg.inv(V)[j] @ m.B)
    np.testing.assert_allclose(d["Rpt"], FACTOR * Rm[sh.out_idx, sh.in_idx], rtol=1e-9)
    # the first mode is excited most by the first input
    e0 = propose_participation(sh, parts, md, 0, md["modes"][0])
    assert e0.data["gauge"] == 0 and e0.target == {"mode_index": 0}
    assert e0.theta[0] == pytest.approx(200.0, rel=0.006)


def test_participation_with_three_inputs_and_one_output() -> None:
    A = np.zeros((4, 4))
    A[:2, :2] = block(200.0, 0.03)
    A[2:, 2:] = block(520.0, 0.02)
    B = np.zeros((4, 3))
    B[1] = [0.2, 0.1, 1.0]
    B[3] = [1.0, 0.5, 0.2]
    m = StateSpace.from_arrays(A, B, [[1.0, 0.0, 1.0, 0.0]], None, ["a", "b", "c"], ["y"])
    sh = shared(m, [GRID])
    md = modes.modal_data(m, sh)
    e = propose_participation(sh, Parts.identity(sh.n), md, 0, md["modes"][0])
    assert e.data["gauge"] == 2 and e.data["p"] == 1 and e.data["m"] == 3 and len(e.theta) == 2 + 1 + 2
    assert e.theta[2:] == (1.0, 1.0, 1.0)
    # noise-free, the model's own response: the scan stays on the model's pole
    assert e.theta[0] == pytest.approx(200.0, rel=1e-12) and e.theta[1] == pytest.approx(0.03, rel=1e-9)


# --------------------------------------------------------------------------------------------
# propose_nonlinearity


def level_shift(wlev):
    """The 520 rad/s mode of model() at wlev[level] on each level (residues kept)."""
    m = model()
    lam, V = np.linalg.eig(m.A)
    j = int(np.argmin(np.abs(lam - upper(520.0, 0.02))))
    R = FACTOR * np.outer(m.C @ V[:, j], np.linalg.inv(V)[j] @ m.B)

    def f(lev, w):
        s = 1j * w[None, None, :]
        return pair(R[:, :, None], upper(wlev[lev], 0.02), s) - pair(R[:, :, None], lam[j], s)
    return m, f


def test_nonlinearity_guess_per_level() -> None:
    wlev = [520.0 * np.exp(-0.1), 520.0, 520.0 * np.exp(0.15)]  # on the scan's grid of each level
    m, f = level_shift(wlev)
    grids = [GRID, GRID[::2], np.geomspace(150.0, 900.0, 61)]
    sh = shared(m, grids, G_extra=f, levels=(0.5, 1.0, None))
    parts = Parts.identity(sh.n)
    md = modes.modal_data(m, sh)
    mi = 1
    k = md["modes"][mi]
    e = propose_nonlinearity(sh, parts, md, mi, k)
    assert e.kind == "nonlinearity" and e.target == {"mode_index": 1}
    assert len(e.theta) == 6
    np.testing.assert_allclose(e.theta[0::2], wlev, rtol=1e-9)
    np.testing.assert_allclose(e.theta[1::2], [0.02, 0.02, 0.02], rtol=1e-9)
    # a level without a value is numbered by its position
    assert e.data["levels"] == [0.5, 1.0, 2.0]
    assert all(isinstance(v, float) for v in e.data["levels"])
    base = modes.mode_shift_effect(sh, md, mi, k)
    for key in ("omega_model_rad_s", "zeta_model", "pole_index", "mode_name"):
        assert e.data[key] == base.data[key]
    assert e.data["lam"] == md["lam"][k]
    np.testing.assert_array_equal(e.data["Rpt"], base.data["Rpt"])
    # the per-level starts are each level's own scan
    for lev in range(3):
        got = modes.propose_mode_shift(sh, parts, md, mi, k, sh.level_idx == lev).theta
        assert e.theta[2 * lev:2 * lev + 2] == got


def test_nonlinearity_guess_with_one_level() -> None:
    m, f = level_shift([500.0])
    sh = shared(m, [GRID], G_extra=f, levels=(None,))
    md = modes.modal_data(m, sh)
    e = propose_nonlinearity(sh, Parts.identity(sh.n), md, 1, md["modes"][1])
    assert len(e.theta) == 2 and e.data["levels"] == [0.0]
    assert e.theta[0] == pytest.approx(500.0, rel=0.006)


def power_profile(P, n_inputs: int) -> Shared:
    """One output, ``n_inputs`` inputs, frequencies 1.58 apart; the residual's power per frequency
    (summed over the channels, sigma 1) is ``P``: the excess per frequency is ``P / n_inputs - 1``."""
    wu = np.geomspace(100.0, 1000.0, len(P))
    F, K = wu.size, n_inputs
    chans = tuple(("y", f"u{i}") for i in range(K))
    r = np.sqrt(np.asarray(P, dtype=float) / K)
    G0 = np.ones(F * K, dtype=complex)
    Gm = G0 + np.tile(r, K) * np.exp(0.3j)
    s = np.tile(1j * wu, K)
    return Shared(s, s.imag.copy(), Gm, G0, np.zeros(F * K, dtype=int), np.repeat(np.arange(K), F),
                  np.repeat(np.arange(K), F), np.zeros(F * K, dtype=int), chans, (None,), ("y",),
                  tuple(f"u{i}" for i in range(K)), tuple((k * F, (k + 1) * F) for k in range(K)), 1.0,
                  NoiseLevel(np.ones(F * K), "std", float("inf")))


def _first_peak(P, n_inputs):
    sh = power_profile(P, n_inputs)
    got = modes.propose_unmodeled(sh, Parts.identity(sh.n), n_peaks=1)
    wu = np.unique(sh.omega_rad_s)
    k = int(np.argmin(np.abs(np.log(got[0].theta[0] / wu))))
    assert 0.97 - 1e-12 <= got[0].theta[0] / wu[k] <= 1.03 + 1e-12
    return k


def test_excess_power_its_mean_over_channels_and_the_edges() -> None:
    """The 3-point mean of the excess ``power / count - 1`` pads with zeros: an edge is a local maximum
    when the excess two points in is negative; so the offset 1 and the mean over the channels matter."""
    # two channels, excess P / 2 - 1 = [0, 0, 0, -0.5, 14, 19]: the mean is 11 at the top edge, 10.83 next to it
    assert _first_peak([2.0, 2.0, 2.0, 1.0, 30.0, 40.0], 2) == 5
    # one channel, excess [39, 29, 0.5, 1, 1, 1]: 22.83 next to the bottom edge's 22.67
    assert _first_peak([40.0, 30.0, 1.5, 2.0, 2.0, 2.0], 1) == 1
    # three frequencies are smoothed: excess [10, 0, 9] has its mean's peak in the middle
    assert _first_peak([11.0, 1.0, 10.0], 1) == 1
    # two are not: the larger one
    assert _first_peak([11.0, 10.0], 1) == 0


def test_unmodelled_mode_guesses_default_to_three() -> None:
    m = model()
    sh = shared(m, [GRID], rel=1.0, seed=8)  # noise only: many small peaks
    parts = Parts.identity(sh.n)
    assert len(excess_peaks(sh, parts)[2]) > 4
    assert len(modes.propose_unmodeled(sh, parts)) == 3
    assert len(modes.propose_unmodeled(sh, parts, n_peaks=5)) == 5


def test_unmodelled_mode_at_the_grids_lowest_damping() -> None:
    z = 0.003
    m = model()
    w_grid = GRID[np.argmin(np.abs(GRID - 700.0))]

    def exact(lev, w):
        R = FACTOR * np.outer(C_TRUE, B_TRUE) * 1e-4
        return pair(R[:, :, None], upper(w_grid, z), 1j * w[None, None, :])

    sh = shared(m, [GRID], G_extra=exact)
    e = modes.propose_unmodeled(sh, Parts.identity(sh.n), n_peaks=1)[0]
    assert e.theta[0] == pytest.approx(w_grid, rel=1e-12) and e.theta[1] == z
