"""Modal form and reduction behaviours found unpinned by mutation testing (issue 18).

The models are built here in modal coordinates by hand (a real pole and three oscillators,
eq. 5.11 blocks [[sigma, omega], [-omega, sigma]]) and hidden behind a known similarity
transform, so the modal form, the truncation (eq. 5.12), its DC correction and the error
report have independent references: the hand-built blocks, their truncation and
-C2 A22^-1 B2, dense direct solves on the documented grid. The measured-state form (eq. 5.13)
of a two-mass chain measured by all of its states must give back the physical matrices.
Small models only: fast, unlike the 186-state seed rig of test_modal.py.
"""

from __future__ import annotations

import numpy as np
import pytest

import app.engine.structure.modal as modal
from app.engine.core.errors import InvalidParameterError, NotConvergedError, UnknownChannelError
from app.engine.core.frequency import direct_response
from app.engine.core.statespace import StateSpace
from app.engine.structure.modal import error_report, measured_state_form, modal_form, reduce

MODES = [(10.0, 0.05), (100.0, 0.02), (1000.0, 0.01)]  # (omega_n rad/s, zeta)
REAL_POLE = -3.0


def osc(wn: float, zeta: float) -> np.ndarray:
    s, w = -zeta * wn, wn * np.sqrt(1 - zeta**2)
    return np.array([[s, w], [-w, s]])


def hand_modal() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(Am, Bm, Cm, D) in ascending |lambda|: the real pole, then the three oscillators."""
    Am = np.zeros((7, 7))
    Am[0, 0] = REAL_POLE
    for k, (wn, z) in enumerate(MODES):
        Am[1 + 2 * k:3 + 2 * k, 1 + 2 * k:3 + 2 * k] = osc(wn, z)
    rng = np.random.default_rng(11)
    Bm = rng.standard_normal((7, 2)) * np.array([1, 10, 10, 100, 100, 1000, 1000])[:, None]
    Cm = rng.standard_normal((2, 7))
    D = np.array([[0.01, 0.0], [0.0, -0.02]])
    return Am, Bm, Cm, D


def hidden(P: np.ndarray | None = None) -> tuple[StateSpace, np.ndarray]:
    """The hand model in other coordinates x = P x_m, with the states in another order."""
    Am, Bm, Cm, D = hand_modal()
    if P is None:
        rng = np.random.default_rng(4)
        P = rng.standard_normal((7, 7)) + 3 * np.eye(7)
    Pi = np.linalg.inv(P)
    sys = StateSpace.from_arrays(P @ Am @ Pi, P @ Bm, Cm @ Pi, D, inputs=["u", "w"], outputs=["y1", "y2"],
                                 units={"length": "mm"})
    return sys, P


def G(sys: StateSpace, w: float) -> np.ndarray:
    return direct_response(sys, 1j * w)


def hand_reduced(keep: list[int], dc: bool) -> StateSpace:
    Am, Bm, Cm, D = hand_modal()
    rest = [i for i in range(7) if i not in keep]
    Dr = D - Cm[:, rest] @ np.linalg.solve(Am[np.ix_(rest, rest)], Bm[rest]) if dc and rest else D
    return StateSpace.from_arrays(Am[np.ix_(keep, keep)], Bm[keep], Cm[:, keep], Dr)


W_CHECK = [0.0, 0.5, 3.0, 10.0, 99.0, 150.0, 700.0, 1000.0, 5000.0]


def test_modal_form_recovers_the_hand_built_blocks_in_order() -> None:
    sys, _ = hidden()
    mf = modal_form(sys)
    assert mf.blocks == ((0, 1), (1, 2), (3, 2), (5, 2))
    Am = hand_modal()[0]
    np.testing.assert_allclose(mf.model.A, Am, rtol=1e-9, atol=1e-9 * 1000)
    for (s, k), ev in zip(mf.blocks, mf.block_eigenvalues, strict=True):
        np.testing.assert_allclose(np.sort_complex(ev), np.sort_complex(np.linalg.eigvals(Am[s:s + k, s:s + k])),
                                   rtol=1e-10)
        if k == 2:  # [[sigma, omega], [-omega, sigma]] with omega > 0, exactly
            blk = mf.model.A[s:s + 2, s:s + 2]
            assert blk[0, 1] > 0 and blk[0, 0] == blk[1, 1]
            assert blk[0, 1] == pytest.approx(-blk[1, 0], rel=1e-14)
    # the transform is what it says: A_hat = T A T^-1, B_hat = T B, C_hat = C T^-1
    np.testing.assert_allclose(mf.T @ mf.T_inv, np.eye(7), atol=1e-10)
    np.testing.assert_allclose(mf.T @ sys.A @ mf.T_inv, mf.model.A, atol=1e-8 * 1000)
    np.testing.assert_allclose(mf.model.B, mf.T @ sys.B, rtol=1e-12, atol=1e-12 * np.abs(sys.B).max())
    np.testing.assert_allclose(mf.model.C, sys.C @ mf.T_inv, rtol=1e-12, atol=1e-12 * np.abs(sys.C).max())
    np.testing.assert_array_equal(mf.model.D, sys.D)
    assert mf.model.states == tuple(f"q{k}" for k in range(1, 8))
    assert (mf.model.inputs, mf.model.outputs, dict(mf.model.units)) == (sys.inputs, sys.outputs, dict(sys.units))
    for w in W_CHECK:
        np.testing.assert_allclose(G(mf.model, w), G(sys, w), rtol=1e-8)
    assert mf.condition_number == pytest.approx(np.linalg.norm(mf.T, 1) * np.linalg.norm(mf.T_inv, 1), rel=1e-12)
    d = mf.to_dict()
    assert d == {"blocks": [[0, 1], [1, 2], [3, 2], [5, 2]], "condition_number": mf.condition_number,
                 "condition_number_balanced": mf.condition_number_balanced, "max_block_size": 2}


def test_complex_blocks_with_either_sign_are_standardised() -> None:
    # the same oscillator written with omega in the lower-left, and a slow and a fast real pole
    A = np.zeros((4, 4))
    A[:2, :2] = osc(50.0, 0.1).T * np.array([[1, 4.0], [0.25, 1]])
    A[2, 2], A[3, 3] = -7.0, -0.5
    sys = StateSpace.from_arrays(A, np.ones((4, 1)), np.ones((1, 4)))
    mf = modal_form(sys)
    assert mf.blocks == ((0, 1), (1, 1), (2, 2))
    np.testing.assert_allclose(np.diag(mf.model.A)[:2], [-0.5, -7.0], rtol=1e-14)
    np.testing.assert_allclose(mf.model.A[2:, 2:], osc(50.0, 0.1), rtol=1e-12)
    for w in (0.1, 5.0, 50.0):
        np.testing.assert_allclose(G(mf.model, w), G(sys, w), rtol=1e-10)


def test_condition_numbers_of_a_normal_and_of_a_badly_scaled_model() -> None:
    # an orthogonal P keeps A normal: no balancing, an orthogonal modal basis (cond_1 <= n)
    Q, _ = np.linalg.qr(np.random.default_rng(2).standard_normal((7, 7)))
    sys, _ = hidden(Q)
    mf = modal_form(sys)
    assert mf.condition_number == pytest.approx(mf.condition_number_balanced, rel=1e-12)
    assert mf.condition_number <= 7.0 + 1e-9
    # the same model with its states scaled by 2^-10 .. 2^10: the balancing undoes the
    # scaling, so only the unbalanced figure grows
    Dg = np.diag(2.0 ** np.array([-10, -6, -3, 0, 3, 6, 10]))
    scaled, _ = hidden(Dg @ Q)
    ms = modal_form(scaled)
    assert ms.condition_number > 1e4 * ms.condition_number_balanced
    assert ms.condition_number_balanced < 100.0
    assert ms.condition_number == pytest.approx(np.linalg.norm(ms.T, 1) * np.linalg.norm(ms.T_inv, 1), rel=1e-12)


@pytest.mark.parametrize("delta, merged", [(1e-4, False), (1e-11, True)])
def test_close_poles_are_split_or_kept_as_a_cluster(delta: float, merged: bool) -> None:
    # two real poles delta apart with a unit coupling: the decoupling X is about 1 / delta,
    # beyond MAX_COUPLING = 1e7 the pair stays one block
    A = np.array([[-3.0, 1.0, 0.0], [0.0, -3.0 - delta, 0.0], [0.0, 0.0, -40.0]])
    sys = StateSpace.from_arrays(A, [[1.0], [1.0], [1.0]], [[1.0, 2.0, 3.0]])
    mf = modal_form(sys)
    assert mf.blocks == (((0, 2), (2, 1)) if merged else ((0, 1), (1, 1), (2, 1)))
    assert modal.MAX_COUPLING == 1e7
    for w in (0.0, 3.0, 40.0):
        np.testing.assert_allclose(G(mf.model, w), G(sys, w), rtol=1e-6)


@pytest.mark.parametrize("method, keep", [("modal", [0, 1, 2, 3, 4]), ("modal_dc", [0, 1, 2, 3, 4])])
def test_truncation_is_the_hand_truncation(method: str, keep: list[int]) -> None:
    sys, _ = hidden()
    res = reduce(sys, radius_rad_s=200.0, method=method)  # type: ignore[arg-type]
    ref = hand_reduced(keep, dc=method == "modal_dc")
    assert res.model.n_states == 5 and res.full_n_states == 7
    assert res.method == method and res.radius_rad_s == 200.0 and res.states_as_outputs is None
    assert res.model.states == ("q1", "q2", "q3", "q4", "q5")
    assert (res.model.inputs, res.model.outputs, dict(res.model.units)) == (sys.inputs, sys.outputs, dict(sys.units))
    for w in W_CHECK:
        np.testing.assert_allclose(G(res.model, w), G(ref, w), rtol=1e-8, atol=1e-12)
    lam = np.linalg.eigvals(hand_modal()[0][np.ix_(keep, keep)])
    np.testing.assert_allclose(res.kept_eigenvalues, np.sort_complex(lam), rtol=1e-10)
    assert res.modal_condition_number == modal_form(sys).condition_number
    if method == "modal_dc":
        np.testing.assert_allclose(G(res.model, 0.0), G(sys, 0.0), rtol=1e-9)


def test_radius_keeps_a_block_by_its_smallest_modulus_and_all_when_large() -> None:
    sys, _ = hidden()
    assert reduce(sys, radius_rad_s=3.000001).model.n_states == 1
    # an oscillator's block is kept by |lambda| = omega_n = 10, not by its imaginary part
    assert reduce(sys, radius_rad_s=10.0 * (1 + 1e-9)).model.n_states == 3
    assert reduce(sys, radius_rad_s=9.99).model.n_states == 1
    full = reduce(sys, radius_rad_s=1e6, method="modal_dc")
    assert full.model.n_states == 7
    for w in W_CHECK:
        np.testing.assert_allclose(G(full.model, w), G(sys, w), rtol=1e-8)
    assert full.error_report.channel("y1", "u").max_relative < 1e-8


def test_error_report_on_the_documented_grid() -> None:
    sys, _ = hidden()
    red = reduce(sys, radius_rad_s=200.0, method="modal").model
    rep = error_report(sys, red, 150.0, points=50)
    # band / 1000 to the band, 50 log points, plus the in-band resonances (imag of 10 and 100)
    Am = hand_modal()[0]
    lam = np.linalg.eigvals(Am)
    res_w = np.abs(lam.imag[(lam.imag > 0) & (np.abs(lam) <= 150.0)])
    grid = np.unique(np.concatenate([np.geomspace(0.15, 150.0, 50), res_w]))
    assert rep.n_frequencies == grid.size == 52 and rep.band_rad_s == 150.0
    g = np.array([G(sys, w) for w in grid])
    gr = np.array([G(red, w) for w in grid])
    assert [(c.output, c.input) for c in rep.channels] == [("y1", "u"), ("y1", "w"), ("y2", "u"), ("y2", "w")]
    for c in rep.channels:
        i, j = sys.outputs.index(c.output), sys.inputs.index(c.input)
        diff = np.abs(gr[:, i, j] - g[:, i, j])
        rel = diff / np.abs(g[:, i, j])
        np.testing.assert_allclose(c.max_relative, rel.max(), rtol=1e-6)
        np.testing.assert_allclose(c.rms_relative, np.sqrt(np.mean(rel**2)), rtol=1e-6)
        np.testing.assert_allclose(c.max_relative_to_peak, diff.max() / np.abs(g[:, i, j]).max(), rtol=1e-6)
        assert c.max_relative > 1e-4  # a real truncation error, not round-off
    assert rep.channel("y2", "w") is rep.channels[3]
    with pytest.raises(UnknownChannelError) as err:
        rep.channel("y2", "y1")
    assert err.value.field == "channel"
    d = rep.to_dict()
    assert d["band_rad_s"] == 150.0 and d["n_frequencies"] == 52
    assert d["channels"][1] == {"output": "y1", "input": "w", "max_relative": rep.channels[1].max_relative,
                                "rms_relative": rep.channels[1].rms_relative,
                                "max_relative_to_peak": rep.channels[1].max_relative_to_peak}
    # the default band is the radius, 400 points
    res = reduce(sys, radius_rad_s=200.0)
    assert res.error_report.band_rad_s == 200.0 and res.error_report.n_frequencies == 402
    assert reduce(sys, radius_rad_s=200.0, band_rad_s=50.0).error_report.band_rad_s == 50.0


def test_error_report_of_a_dead_channel_and_a_zero_point() -> None:
    # y2 sees nothing (peak 0: the absolute error), y1 has a zero at omega = 0 (C of a velocity)
    A = np.array([[0.0, 1.0, 0.0], [-100.0, -2.0, 0.0], [0.0, 0.0, -5000.0]])
    sys = StateSpace.from_arrays(A, [[0.0], [1.0], [1.0]], [[0.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    res = reduce(sys, radius_rad_s=50.0)
    dead = res.error_report.channels[1]
    assert (dead.max_relative, dead.rms_relative, dead.max_relative_to_peak) == (0.0, 0.0, 0.0)
    live = res.error_report.channels[0]
    # the dropped pole's 1 / (s + 5000) against the peak of the kept resonance
    w = np.append(np.geomspace(0.05, 50.0, 400), 10.0 * np.sqrt(0.99))
    err = np.abs(1.0 / (1j * w + 5000.0))
    peak = max(np.abs(G(sys, x)[0, 0]) for x in w)
    np.testing.assert_allclose(live.max_relative_to_peak, err.max() / peak, rtol=1e-4)
    assert np.isfinite(live.max_relative)


def test_an_all_zero_reference_counts_the_absolute_error() -> None:
    full = StateSpace.from_arrays([[-1.0]], [[1.0]], [[0.0]])
    red = StateSpace.from_arrays([[-1.0]], [[1.0]], [[0.0]], [[0.25]])
    rep = error_report(full, red, 10.0, points=20)
    c = rep.channels[0]
    assert (c.max_relative, c.rms_relative, c.max_relative_to_peak) == (0.25, 0.25, 0.25)


def test_an_overflowing_band_is_refused_naming_the_field() -> None:
    sys = StateSpace.from_arrays([[0.0, 1.0], [0.0, -1.0]], [[0.0], [1.0]], [[1.0, 0.0]])
    with pytest.raises(InvalidParameterError) as err:
        reduce(sys, radius_rad_s=1e-300, band_rad_s=1e-320)
    assert err.value.field == "band_rad_s"
    with pytest.raises(InvalidParameterError) as err:
        reduce(sys, radius_rad_s=1e-320)
    assert err.value.field == "radius_rad_s"
    with pytest.raises(InvalidParameterError) as err:
        error_report(sys, sys, 1e-320)
    assert err.value.field == "band_rad_s"


def two_mass_physical(d: float = 0.0) -> StateSpace:
    m1, m2, k1, k2, c1, c2 = 1.0, 0.2, 4e4, 2e4, 30.0, 0.5
    Mi = np.diag([1 / m1, 1 / m2])
    K = np.array([[k1 + k2, -k2], [-k2, k2]])
    C = np.array([[c1 + c2, -c2], [-c2, c2]])
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Mi @ K, -Mi @ C]])
    B = np.array([[0.0, 0.0], [0.0, 0.0], [1 / m1, 0.0], [0.0, 1 / m2]])
    D = np.zeros((5, 2))
    D[1, 1] = d
    Cm = np.vstack([np.eye(4), [[1.0, -1.0, 0.0, 0.0]]])
    return StateSpace.from_arrays(A, B, Cm, D, inputs=["u", "w"], outputs=["y_a", "y_t", "dy_a", "dy_t", "gap"])


def test_measured_state_form_gives_back_the_physical_matrices() -> None:
    phys = two_mass_physical(d=0.003)
    res = reduce(phys, radius_rad_s=1e4, states_as_outputs=["y_a", "y_t", "dy_a", "dy_t"])
    m = res.model
    np.testing.assert_allclose(m.A, phys.A, rtol=1e-9, atol=1e-9 * np.abs(phys.A).max())
    np.testing.assert_allclose(m.B, phys.B, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(m.C[:4], np.eye(4))
    np.testing.assert_allclose(m.C[4], [1.0, -1.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_array_equal(m.D, phys.D)
    assert m.states == ("y_a", "y_t", "dy_a", "dy_t")
    assert res.states_as_outputs == ("y_a", "y_t", "dy_a", "dy_t")
    # another order of the measured states: a permutation of the same matrices
    other = measured_state_form(reduce(phys, radius_rad_s=1e4).model, ["dy_t", "y_a", "y_t", "dy_a"])
    p = [3, 0, 1, 2]
    np.testing.assert_allclose(other.A, phys.A[np.ix_(p, p)], rtol=1e-9, atol=1e-9 * np.abs(phys.A).max())
    np.testing.assert_array_equal(other.C[[3, 0, 1, 2]], np.eye(4))


@pytest.mark.parametrize("names, exc", [
    (["y_a", "y_t", "dy_a"], InvalidParameterError),
    (["y_a", "y_t", "dy_a", "dy_t", "gap"], InvalidParameterError),
    (["y_a", "y_t", "gap", "dy_a"], InvalidParameterError),  # gap = y_a - y_t: singular
    (["y_a", "y_t", "dy_a", "nope"], UnknownChannelError),
])
def test_measured_state_form_refusals(names: list[str], exc: type) -> None:
    model = reduce(two_mass_physical(), radius_rad_s=1e4).model
    with pytest.raises(exc) as err:
        measured_state_form(model, names)
    assert err.value.field == "states_as_outputs"


def test_nearly_singular_measured_outputs_are_refused_at_1e12() -> None:
    A = np.diag([-1.0, -2.0])
    for eps, ok in ((1e-10, True), (1e-14, False)):
        sys = StateSpace.from_arrays(A, np.ones((2, 1)), [[1.0, 0.0], [1.0, eps]], outputs=["a", "b"])
        if ok:
            out = measured_state_form(sys, ["a", "b"])
            np.testing.assert_array_equal(out.C, np.eye(2))
        else:
            with pytest.raises(InvalidParameterError):
                measured_state_form(sys, ["a", "b"])


@pytest.mark.parametrize("kw, field", [
    ({"radius_rad_s": -1.0}, "radius_rad_s"), ({"radius_rad_s": np.nan}, "radius_rad_s"),
    ({"radius_rad_s": np.inf}, "radius_rad_s"), ({"radius_rad_s": 2.0}, "radius_rad_s"),
    ({"band_rad_s": 0.0}, "band_rad_s"), ({"band_rad_s": np.inf}, "band_rad_s"),
    ({"band_rad_s": np.nan}, "band_rad_s"), ({"method": "Modal"}, "method"),
])
def test_reduce_refusals(kw: dict, field: str) -> None:
    sys, _ = hidden()
    with pytest.raises(InvalidParameterError) as err:
        reduce(sys, **kw)
    assert err.value.field == field
    if kw.get("radius_rad_s") == 2.0:
        assert "the slowest is 3 rad/s" in str(err.value)


def test_balanced_truncation_to_the_kept_order() -> None:
    sys, _ = hidden()
    res = reduce(sys, radius_rad_s=200.0, method="balanced")
    assert res.model.n_states == 5 and res.modal_condition_number is None and res.method == "balanced"
    np.testing.assert_allclose(res.kept_eigenvalues, np.sort_complex(np.linalg.eigvals(res.model.A)), rtol=1e-12)
    # Hankel singular values from the gramians: the truncated model keeps the five largest,
    # and its error is below twice the sum of the two discarded ones at every frequency
    import scipy.linalg

    def hsv(m: StateSpace) -> np.ndarray:
        P = scipy.linalg.solve_continuous_lyapunov(m.A, -m.B @ m.B.T)
        Q = scipy.linalg.solve_continuous_lyapunov(m.A.T, -m.C.T @ m.C)
        return np.sort(np.sqrt(np.abs(np.linalg.eigvals(P @ Q))))[::-1]

    full = hsv(sys)
    np.testing.assert_allclose(hsv(res.model), full[:5], rtol=1e-6)
    bound = 2 * full[5:].sum()
    for w in (0.0, 0.5, 10.0, 99.0, 150.0, 1000.0, 1e4):
        assert np.linalg.norm(G(res.model, w) - G(sys, w), 2) <= bound * (1 + 1e-6)
    with pytest.raises(InvalidParameterError) as err:
        reduce(StateSpace.from_arrays([[1.0, 0.0], [0.0, -2.0]], np.ones((2, 1)), np.ones((1, 2))),
               radius_rad_s=1.5, method="balanced")
    assert err.value.field == "method"


@pytest.mark.parametrize("message, shown", [("ab09ad: info 1\nmore", "(ab09ad: info 1)"), ("", "(ValueError)")])
def test_a_failing_balanced_truncation_is_named(monkeypatch: pytest.MonkeyPatch, message: str, shown: str) -> None:
    import control

    def fail(*args: object, **kw: object) -> None:
        raise ValueError(message)

    monkeypatch.setattr(control, "balred", fail)
    sys, _ = hidden()
    with pytest.raises(NotConvergedError) as err:
        reduce(sys, radius_rad_s=200.0, method="balanced")
    assert err.value.field == "method" and shown in str(err.value)


def test_reduction_result_to_dict() -> None:
    phys = two_mass_physical()
    res = reduce(phys, radius_rad_s=1e4, states_as_outputs=["y_a", "y_t", "dy_a", "dy_t"])
    d = res.to_dict()
    assert d["model"] == res.model.to_dict() and d["method"] == "modal" and d["radius_rad_s"] == 1e4
    assert (d["n_states"], d["full_n_states"]) == (4, 4)
    assert d["kept_eigenvalues"] == [[float(z.real), float(z.imag)] for z in res.kept_eigenvalues]
    assert d["error_report"] == res.error_report.to_dict()
    assert d["modal_condition_number"] == res.modal_condition_number
    assert d["states_as_outputs"] == ["y_a", "y_t", "dy_a", "dy_t"]
    assert reduce(phys, radius_rad_s=1e4).to_dict()["states_as_outputs"] is None


def test_blocks_are_ordered_by_modulus_not_by_frequency() -> None:
    # heavily damped fast modes (small imaginary part, or sigma = omega) among lightly damped
    # slow ones: the order is by |lambda|
    poles = [(-90.0, 10.0), (-1.0, 50.0), (-50.0, 50.0), (-1.0, 30.0), (-0.5, 120.0)]
    n = 2 * len(poles)
    Am = np.zeros((n, n))
    for k, (s, w) in enumerate(poles):
        Am[2 * k:2 * k + 2, 2 * k:2 * k + 2] = [[s, w], [-w, s]]
    rng = np.random.default_rng(8)
    P = rng.standard_normal((n, n)) + 4 * np.eye(n)
    sys = StateSpace.from_arrays(P @ Am @ np.linalg.inv(P), rng.standard_normal((n, 1)),
                                 rng.standard_normal((1, n)))
    mf = modal_form(sys)
    mags = [float(np.abs(ev).min()) for ev in mf.block_eigenvalues]
    np.testing.assert_allclose(mags, sorted(abs(complex(s, w)) for s, w in poles), rtol=1e-10)
    for w in (1.0, 40.0, 100.0):
        np.testing.assert_allclose(G(mf.model, w), G(sys, w), rtol=1e-8)


def test_a_model_the_balancing_would_permute() -> None:
    # a zero pattern LAPACK's gebal would permute (the modal form balances by scaling only)
    A = np.array([[-1.0, 2.0, 3.0], [0.0, -5.0, 0.0], [0.0, 4.0, -7.0]])
    sys = StateSpace.from_arrays(A, [[1.0], [2.0], [3.0]], [[1.0, -1.0, 0.5]])
    mf = modal_form(sys)
    np.testing.assert_allclose(mf.T @ A @ mf.T_inv, mf.model.A, atol=1e-12)
    for w in (0.0, 1.0, 6.0, 50.0):
        np.testing.assert_allclose(G(mf.model, w), G(sys, w), rtol=1e-12)


@pytest.mark.parametrize("coupling, delta, merged", [
    (1e3, 1e-5, False),  # X = 1e8, below 1e7 x |T12| = 1e10
    (1.0, 1 / 1.5e7, True),  # X = 1.5e7, above 1e7 x max(1, |T12|)
    (1.0, 1 / 0.5e7, False),  # X = 5e6
])
def test_the_coupling_bound_is_relative_to_the_coupling(coupling: float, delta: float, merged: bool) -> None:
    # upper triangular with a zero first column: no balancing, Schur form = A, X = -T12 / delta
    A = np.array([[-3.0, coupling], [0.0, -3.0 - delta]])
    mf = modal_form(StateSpace.from_arrays(A, [[1.0], [1.0]], [[1.0, 1.0]]))
    assert mf.blocks == (((0, 2),) if merged else ((0, 1), (1, 1)))


def test_a_cluster_merged_after_a_first_block() -> None:
    # a distinct slow pole, then a near-defective pair: the merge starts at the second block
    A = np.array([[-0.5, 0.3, 0.2], [0.0, -3.0, 1.0], [0.0, 0.0, -3.0 - 1e-11]])
    sys = StateSpace.from_arrays(A, [[1.0], [1.0], [1.0]], [[1.0, 2.0, 3.0]])
    mf = modal_form(sys)
    assert mf.blocks == ((0, 1), (1, 2))
    for w in (0.0, 3.0, 40.0):
        np.testing.assert_allclose(G(mf.model, w), G(sys, w), rtol=1e-6)


@pytest.mark.parametrize("s, w", [(-0.01, 0.3), (-0.01, -0.3), (-2.0, 0.9)])
def test_slow_oscillators_are_standardised_with_a_positive_omega(s: float, w: float) -> None:
    A = np.array([[s, w], [-w, s]]) * np.array([[1.0, 0.5], [2.0, 1.0]])
    sys = StateSpace.from_arrays(A, [[1.0], [0.0]], [[0.0, 1.0]])
    blk = modal_form(sys).model.A
    om = abs(np.linalg.eigvals(A)[0].imag)
    np.testing.assert_allclose(blk, [[s, om], [-om, s]], rtol=1e-12)


def test_names_and_units_survive_every_path() -> None:
    Am, Bm, Cm, D = hand_modal()
    sys = StateSpace.from_arrays(Am, Bm, Cm, D, inputs=["force", "cut"], outputs=["tip", "base"],
                                 units={"length": "mm", "force": "kN"})
    for method in ("modal", "modal_dc", "balanced"):
        red = reduce(sys, radius_rad_s=200.0, method=method).model  # type: ignore[arg-type]
        assert (red.inputs, red.outputs, dict(red.units)) == (("force", "cut"), ("tip", "base"), dict(sys.units))
    assert modal_form(sys).model.outputs == ("tip", "base")
    bal = reduce(sys, radius_rad_s=200.0, method="balanced").model
    np.testing.assert_array_equal(bal.D, D)  # truncation keeps the feedthrough
    phys = two_mass_physical()
    withunits = StateSpace.from_arrays(phys.A, phys.B, phys.C, phys.D, phys.inputs, phys.outputs, {"length": "mm"})
    out = measured_state_form(withunits, ["y_a", "y_t", "dy_a", "dy_t"])
    assert dict(out.units) == dict(withunits.units)


def test_default_radius_is_700_rad_s() -> None:
    A = np.diag([-3.0, -700.5, -699.5])
    sys = StateSpace.from_arrays(A, np.ones((3, 1)), np.ones((1, 3)))
    res = reduce(sys)
    assert res.radius_rad_s == 700.0 and res.model.n_states == 2


def test_a_zero_radius_is_refused_even_with_a_pole_at_zero_and_a_small_band_is_fine() -> None:
    A = np.diag([0.0, -5.0])
    sys = StateSpace.from_arrays(A, np.ones((2, 1)), np.ones((1, 2)))
    with pytest.raises(InvalidParameterError) as err:
        reduce(sys, radius_rad_s=0.0)
    assert err.value.field == "radius_rad_s" and "positive" in str(err.value)
    lag, _ = hidden()
    assert reduce(lag, radius_rad_s=200.0, band_rad_s=0.5).error_report.band_rad_s == 0.5


def test_slow_resonances_below_1_rad_s_join_the_grid() -> None:
    A = np.zeros((4, 4))
    A[:2, :2] = osc(0.5, 0.01)
    A[2:, 2:] = osc(400.0, 0.05)
    sys = StateSpace.from_arrays(A, np.ones((4, 1)), np.ones((1, 4)))
    rep = reduce(sys, radius_rad_s=10.0).error_report
    # 400 log points plus the in-band resonance at 0.5 sqrt(1 - 1e-4) rad/s
    assert rep.n_frequencies == 401


def test_a_resonance_on_the_axis_is_refused_not_a_division_warning() -> None:
    # an undamped mode: the grid holds its frequency, where G is infinite
    A = np.zeros((4, 4))
    A[:2, :2] = [[0.0, 10.0], [-10.0, 0.0]]
    A[2:, 2:] = osc(100.0, 0.01)
    sys = StateSpace.from_arrays(A, np.ones((4, 1)), np.ones((1, 4)))
    with pytest.raises(InvalidParameterError) as err:
        reduce(sys, radius_rad_s=50.0)
    assert err.value.field == "radius_rad_s"


def test_an_overflowing_reduced_model_alone_is_refused() -> None:
    lag = StateSpace.from_arrays([[-1.0]], [[1.0]], [[1.0]])
    integrator = StateSpace.from_arrays([[0.0]], [[1.0]], [[1.0]])
    with pytest.raises(InvalidParameterError):
        error_report(lag, integrator, 1e-320)
    with pytest.raises(InvalidParameterError):
        error_report(integrator, lag, 1e-320)


def test_relative_errors_of_a_channel_with_a_small_gain() -> None:
    # peak |G| well below 1: the errors are still relative to |G| itself
    sys, _ = hidden()
    small = StateSpace.from_arrays(sys.A, sys.B * 1e-6, sys.C, sys.D * 1e-6)
    red = reduce(small, radius_rad_s=200.0).model
    rep = error_report(small, red, 150.0, points=30)
    lam = np.linalg.eigvals(small.A)
    grid = np.unique(np.concatenate([np.geomspace(0.15, 150.0, 30),
                                     np.abs(lam.imag[(lam.imag > 0) & (np.abs(lam) <= 150.0)])]))
    g = np.array([G(small, w)[0, 0] for w in grid])
    gr = np.array([G(red, w)[0, 0] for w in grid])
    assert np.abs(g).max() < 1.0
    np.testing.assert_allclose(rep.channels[0].max_relative, np.max(np.abs(gr - g) / np.abs(g)), rtol=1e-6)


def test_real_poles_given_in_descending_order_come_out_ascending() -> None:
    rng = np.random.default_rng(21)
    P = rng.standard_normal((5, 5)) + 3 * np.eye(5)
    A = P @ np.diag([-9.0, -7.0, -5.0, -3.0, -1.0]) @ np.linalg.inv(P)
    mf = modal_form(StateSpace.from_arrays(A, np.ones((5, 1)), np.ones((1, 5))))
    np.testing.assert_allclose(np.diag(mf.model.A), [-1.0, -3.0, -5.0, -7.0, -9.0], rtol=1e-10)


def test_an_oscillator_after_a_merged_real_pair_is_still_standardised() -> None:
    # the merged near-defective pair (real, b c >= 0) is left as it is; the faster oscillator
    # behind it still gets its [[sigma, omega], [-omega, sigma]] form
    A = np.zeros((4, 4))
    A[:2, :2] = [[-3.0, 1.0], [0.0, -3.0 - 1e-11]]
    P = np.array([[1.0, 0.7], [-0.4, 2.0]])
    A[2:, 2:] = P @ osc(50.0, 0.1) @ np.linalg.inv(P)
    sys = StateSpace.from_arrays(A, np.ones((4, 1)), np.ones((1, 4)))
    mf = modal_form(sys)
    assert mf.blocks == ((0, 2), (2, 2))
    np.testing.assert_allclose(mf.model.A[2:, 2:], osc(50.0, 0.1), rtol=1e-10)
