"""The augmented model (app/engine/diagnose/augment.py) on a small two-mode, two-input, two-output model.

Every realisation is checked against direct solves ``C (sI - A)^-1 B + D`` (numpy) of the returned
state space, compared with the response written out here: the model's own response (direct solve),
the gains and first-order lags as factors, the delays as ``exp(-j w tau)`` (exact) or as the
[n/n] Pade approximant from its closed-form coefficients (Baker), the shifted and the unmodelled
modes as ``R / (s - lambda) + conj`` with residues from numpy's eigen-decomposition.
"""

from __future__ import annotations

import importlib
from math import factorial

import numpy as np
import pytest

from app.engine.core.errors import InvalidParameterError, NotConvergedError
from app.engine.core.statespace import StateSpace
from app.engine.diagnose.base import Effect
from app.engine.diagnose.residual import NoiseLevel, Shared

am = importlib.import_module("app.engine.diagnose.augment")

W1, Z1, W2, Z2 = 200.0, 0.03, 520.0, 0.02
FACTOR = 1e3  # model units to measurement units


def _model(k2: float = 1.0, states=None, D=None) -> StateSpace:
    A = np.zeros((4, 4))
    A[0:2, 0:2] = [[0.0, 1.0], [-W1**2, -2 * Z1 * W1]]
    A[2:4, 2:4] = [[0.0, 1.0], [-k2 * W2**2, -2 * Z2 * W2]]
    B = np.array([[0.0, 0.0], [1.0, 0.3], [0.0, 0.0], [0.5, 1.0]])
    C = np.array([[1.0, 0.0, 0.4, 0.0], [0.2, 0.0, 1.0, 0.0]])
    D = np.array([[1e-7, 0.0], [0.0, 2e-7]]) if D is None else D
    return StateSpace.from_arrays(A, B, C, D, ["u1", "u2"], ["y1", "y2"], None, states)


def direct(A, B, C, D, w) -> np.ndarray:
    """G(j w) of shape (p, m, F) by one linear solve per frequency."""
    n = A.shape[0]
    return np.stack([C @ np.linalg.solve(1j * x * np.eye(n) - A, B) + D for x in w], axis=-1)


def ss_direct(ss: StateSpace, w) -> np.ndarray:
    return direct(ss.A, ss.B, ss.C, ss.D, w)


#: two excitation levels on different, overlapping grids; channels in another order than the model's
LEVEL_GRIDS = (np.geomspace(100.0, 900.0, 21), np.geomspace(150.0, 1000.0, 17))
CHANNELS = (("y2", "u1"), ("y1", "u2"), ("y2", "u2"), ("y1", "u1"))
OUTS, INS = ("y2", "y1"), ("u2", "u1")


def shared(model: StateSpace, grids=LEVEL_GRIDS, channels=CHANNELS, outs=OUTS, ins=INS) -> Shared:
    s_, o_, i_, c_, l_, segs = [], [], [], [], [], []
    start = 0
    for lev, w in enumerate(grids):
        for k, (o, i) in enumerate(channels):
            s_.append(1j * w)
            o_.append(np.full(w.size, outs.index(o)))
            i_.append(np.full(w.size, ins.index(i)))
            c_.append(np.full(w.size, k))
            l_.append(np.full(w.size, lev))
            segs.append((start, start + w.size))
            start += w.size
    s = np.concatenate(s_)
    out_idx, in_idx = np.concatenate(o_), np.concatenate(i_)
    G0 = FACTOR * point_response(model, s.imag, out_idx, in_idx, outs, ins)
    return Shared(s, s.imag.copy(), G0.copy(), G0, out_idx, in_idx, np.concatenate(c_), np.concatenate(l_),
                  channels, tuple(range(len(grids))), outs, ins, tuple(segs), FACTOR,
                  NoiseLevel(1e-3 * np.abs(G0), "std", float("inf")))


def point_response(model: StateSpace, w, out_idx, in_idx, outs, ins) -> np.ndarray:
    G = ss_direct(model, w)
    o = np.array([model.output_index(x) for x in outs])[out_idx]
    i = np.array([model.input_index(x) for x in ins])[in_idx]
    return G[o, i, np.arange(w.size)]


def pade_closed_form(x: np.ndarray, tau: float, n: int) -> np.ndarray:
    """[n/n] Pade approximant of exp(-s tau) at s = j x: N(-s tau) / N(s tau),
    N(z) = sum_k (2n - k)! n! / ((2n)! k! (n - k)!) z^k."""
    s = 1j * np.asarray(x) * tau
    coef = [factorial(2 * n - k) * factorial(n) / (factorial(2 * n) * factorial(k) * factorial(n - k))
            for k in range(n + 1)]
    num = sum(c * (-s) ** k for k, c in enumerate(coef))
    den = sum(c * s**k for k, c in enumerate(coef))
    return num / den


def eff(kind, target, *theta, **data) -> Effect:
    return Effect(kind, target, tuple(float(v) for v in theta), data)


W = np.geomspace(80.0, 1200.0, 40)


def check(aug, want_free, want_pade=None, want_exact=None, rtol=1e-9) -> None:
    """Compare the realisations with the expected (p, m, F) responses in the model's channel order."""
    scale = np.abs(want_free).max()
    np.testing.assert_allclose(ss_direct(aug.delay_free, W), want_free, rtol=rtol, atol=rtol * scale)
    np.testing.assert_allclose(ss_direct(aug.model, W), want_free if want_pade is None else want_pade,
                               rtol=rtol, atol=rtol * scale)
    np.testing.assert_allclose(aug.frequency_response(W), want_free if want_exact is None else want_exact,
                               rtol=rtol, atol=rtol * scale)


def lag(w, wb):
    return 1.0 / (1.0 + 1j * w / wb)


# --------------------------------------------------------------------------------------------
# no effect, gains, lags, delays


def test_no_effect_is_the_model_itself() -> None:
    m = _model()
    aug = am.augment(m, [], shared(m))
    check(aug, ss_direct(m, W))
    assert aug.model.n_states == 4 and aug.delay_free.n_states == 4
    assert aug.model.states == ("x1", "x2", "x3", "x4") and aug.input_delays_s == {}
    assert aug.pade_max_phase_error_deg == 0.0 and aug.left_out == () and aug.pade_order == 4
    assert aug.model.inputs == ("u1", "u2") and aug.model.outputs == ("y1", "y2")
    d = aug.to_dict()
    assert d["n_states"] == 4 and d["pade_order"] == 4 and d["left_out"] == [] and d["input_delays_s"] == {}
    assert d["pade_max_phase_error_deg"] == 0.0
    assert StateSpace.from_dict(d["model"]).n_states == 4


def test_gains_multiply_a_column_and_a_row_including_d() -> None:
    m = _model()
    effects = [eff("input_gain", {"input": "u2"}, 1.7), eff("sensor_gain", {"output": "y1"}, -0.6),
               eff("input_gain", {"input": "u2"}, 0.5),  # two gains on one input multiply
               eff("sensor_gain", {"output": "y1"}, 1.5)]  # and on one output
    aug = am.augment(m, effects, shared(m))
    G = ss_direct(m, W)
    G[:, 1, :] *= 1.7 * 0.5
    G[0, :, :] *= -0.6 * 1.5
    check(aug, G)
    assert aug.model.n_states == 4


def test_actuator_and_sensor_lags_are_one_state_each_named() -> None:
    m = _model(states=("a", "b", "c", "d"))
    wa, ws = 900.0, 1500.0
    effects = [eff("actuator_lag", {"input": "u1"}, np.log(wa)), eff("sensor_lag", {"output": "y2"}, np.log(ws))]
    aug = am.augment(m, effects, shared(m))
    G = ss_direct(m, W)
    G[:, 0, :] *= lag(W, wa)
    G[1, :, :] *= lag(W, ws)
    check(aug, G)
    assert aug.model.states == ("a", "b", "c", "d", "lag_u1", "lag_y2")
    # the plant's states come first, unchanged
    np.testing.assert_array_equal(aug.model.A[:4, :4], m.A)


def test_lags_on_both_inputs_and_outputs() -> None:
    m = _model()
    effects = [eff("actuator_lag", {"input": "u1"}, np.log(700.0)), eff("actuator_lag", {"input": "u2"}, np.log(400.0)),
               eff("sensor_lag", {"output": "y1"}, np.log(2000.0)), eff("input_gain", {"input": "u1"}, 1.3)]
    aug = am.augment(m, effects, shared(m))
    G = ss_direct(m, W)
    G[:, 0, :] *= 1.3 * lag(W, 700.0)
    G[:, 1, :] *= lag(W, 400.0)
    G[0, :, :] *= lag(W, 2000.0)
    check(aug, G)
    assert aug.model.states == ("x1", "x2", "x3", "x4", "lag_u1", "lag_u2", "lag_y1")


def test_two_lags_on_one_input_are_refused() -> None:
    m = _model()
    effects = [eff("actuator_lag", {"input": "u1"}, np.log(700.0)), eff("actuator_lag", {"input": "u1"}, np.log(900.0))]
    with pytest.raises(InvalidParameterError) as e:
        am.augment(m, effects, shared(m))
    assert e.value.field == "effects"


@pytest.mark.parametrize("order", [1, 3])
def test_delay_on_one_input_pade_and_exact(order) -> None:
    m = _model()
    tau = 1.2e-3
    effects = [eff("time_delay", {"input": "u2"}, tau), eff("sensor_gain", {"output": "y2"}, 2.0)]
    aug = am.augment(m, effects, shared(m), pade_order=order)
    G = ss_direct(m, W)
    G[1, :, :] *= 2.0
    Gp, Ge = G.copy(), G.copy()
    Gp[:, 1, :] *= pade_closed_form(W, tau, order)
    Ge[:, 1, :] *= np.exp(-1j * W * tau)
    check(aug, G, Gp, Ge, rtol=1e-8)
    assert aug.model.n_states == 4 + order and aug.delay_free.n_states == 4
    assert aug.model.states == ("x1", "x2", "x3", "x4") + tuple(f"pade_u2_{k + 1}" for k in range(order))
    assert aug.input_delays_s == {"u2": tau} and aug.pade_order == order
    band = np.unique(np.concatenate(LEVEL_GRIDS))
    if order == 1:  # (1 - s tau / 2) / (1 + s tau / 2): phase -2 atan(w tau / 2)
        want = np.degrees(np.max(np.abs(band * tau - 2 * np.arctan(band * tau / 2))))
    else:
        want = np.degrees(np.max(np.abs(np.angle(pade_closed_form(band, tau, order) * np.exp(1j * band * tau)))))
    assert aug.pade_max_phase_error_deg == pytest.approx(want, rel=1e-9)
    assert aug.to_dict()["input_delays_s"] == {"u2": tau}


def test_a_delay_on_all_inputs_adds_to_an_input_delay_and_a_lag_with_it() -> None:
    m = _model()
    t_all, t1 = 4e-4, 1e-3
    effects = [eff("time_delay", {}, t_all), eff("time_delay", {"input": "u1"}, t1),
               eff("actuator_lag", {"input": "u1"}, np.log(800.0))]
    aug = am.augment(m, effects, shared(m), pade_order=2)
    G = ss_direct(m, W)
    G[:, 0, :] *= lag(W, 800.0)
    Gp, Ge = G.copy(), G.copy()
    Gp[:, 0, :] *= pade_closed_form(W, t_all + t1, 2)
    Gp[:, 1, :] *= pade_closed_form(W, t_all, 2)
    Ge[:, 0, :] *= np.exp(-1j * W * (t_all + t1))
    Ge[:, 1, :] *= np.exp(-1j * W * t_all)
    check(aug, G, Gp, Ge, rtol=1e-8)
    assert aug.input_delays_s == pytest.approx({"u1": t_all + t1, "u2": t_all}, rel=1e-15)
    assert aug.model.states == ("x1", "x2", "x3", "x4", "lag_u1", "pade_u1_1", "pade_u1_2", "pade_u2_1", "pade_u2_2")
    assert aug.delay_free.states == ("x1", "x2", "x3", "x4", "lag_u1")
    band = np.unique(np.concatenate(LEVEL_GRIDS))
    errs = [np.degrees(np.max(np.abs(np.angle(pade_closed_form(band, t, 2) * np.exp(1j * band * t)))))
            for t in (t_all + t1, t_all)]
    assert aug.pade_max_phase_error_deg == pytest.approx(max(errs), rel=1e-9)


def test_negative_delay_is_refused() -> None:
    m = _model()
    with pytest.raises(InvalidParameterError) as e:
        am.augment(m, [eff("time_delay", {"input": "u1"}, -1e-4)], shared(m))
    assert e.value.field == "effects" and "u1" in str(e.value)


@pytest.mark.parametrize("order", [0, 11, -1])
def test_pade_order_outside_1_to_10_is_refused(order) -> None:
    m = _model()
    with pytest.raises(InvalidParameterError) as e:
        am.augment(m, [], shared(m), pade_order=order)
    assert e.value.field == "pade_order"


def test_pade_order_10_is_accepted() -> None:
    m = _model()
    tau = 2e-4
    aug = am.augment(m, [eff("time_delay", {"input": "u1"}, tau)], shared(m), pade_order=10)
    assert aug.model.n_states == 14 and aug.pade_order == 10
    G = ss_direct(m, W)
    Gp = G.copy()
    Gp[:, 0, :] *= pade_closed_form(W, tau, 10)
    np.testing.assert_allclose(ss_direct(aug.model, W), Gp, rtol=1e-6, atol=1e-6 * np.abs(G).max())


def test_pade_ss_against_the_closed_form() -> None:
    for tau, order in ((1e-3, 1), (3e-3, 2), (5e-4, 5)):
        A, B, C, D = am._pade_ss(tau, order)
        assert A.shape == (order, order)
        got = direct(A, B, C, D, W)[0, 0]
        np.testing.assert_allclose(got, pade_closed_form(W, tau, order), rtol=1e-9)


def test_pade_phase_error_closed_form_and_empty_band() -> None:
    w = np.geomspace(10.0, 5000.0, 30)
    tau = 1e-3
    want = np.degrees(np.max(np.abs(w * tau - 2 * np.arctan(w * tau / 2))))
    assert am.pade_phase_error_deg(tau, 1, w) == pytest.approx(want, rel=1e-9)
    assert am.pade_phase_error_deg(tau, 1, np.zeros(0)) == 0.0


def test_series_orders_the_states_as_asked() -> None:
    first = (np.array([[-1.0]]), np.array([[2.0]]), np.array([[3.0]]), np.array([[0.5]]))
    second = (np.array([[-4.0, 1.0], [0.0, -5.0]]), np.array([[1.0], [2.0]]), np.array([[1.0, -1.0]]),
              np.array([[0.25]]))
    want = direct(*first, W)[0, 0] * direct(*second, W)[0, 0]
    for flag in (True, False):
        A, B, C, D = am._series(first, second, flag)
        np.testing.assert_allclose(direct(A, B, C, D, W)[0, 0], want, rtol=1e-12)
    A, B, C, D = am._series(first, second, True)
    assert A[2, 2] == -1.0 and A[0, 0] == -4.0  # the second's states first
    A, B, C, D = am._series(first, second, False)
    assert A[0, 0] == -1.0 and A[1, 1] == -4.0


def test_bank_is_block_diagonal() -> None:
    chains = [am._siso_chain(2.0, 100.0, 0.0, 4), am._siso_chain(-3.0, None, 0.0, 4), am._siso_chain(0.5, 50.0, 0.0, 4)]
    A, B, C, D = am._bank(chains)
    G = direct(A, B, C, D, W)
    want = [2.0 * lag(W, 100.0), -3.0 + 0 * W, 0.5 * lag(W, 50.0)]
    for j in range(3):
        for k in range(3):
            np.testing.assert_allclose(G[j, k], want[j] if j == k else 0.0, rtol=1e-12, atol=1e-14)


def test_unique_numbers_repeated_names() -> None:
    assert am._unique(["a", "b", "a", "a", "b", "c"]) == ["a", "b", "a_1", "a_2", "b_1", "c"]


def test_a_state_name_taken_by_the_model_is_numbered() -> None:
    m = _model(states=("lag_u1", "b", "c", "d"))
    aug = am.augment(m, [eff("actuator_lag", {"input": "u1"}, np.log(900.0))], shared(m))
    assert aug.model.states == ("lag_u1", "b", "c", "d", "lag_u1_1")


def test_frequency_response_applies_the_exact_delays_per_input() -> None:
    m = _model()
    aug = am.AugmentedModel(m, m, {"u2": 2e-3}, 4, 0.0)
    G = ss_direct(m, W)
    G[:, 1, :] *= np.exp(-1j * W * 2e-3)
    np.testing.assert_allclose(aug.frequency_response(W), G, rtol=1e-12)
    one = aug.frequency_response(300.0)  # a scalar frequency
    assert one.shape == (2, 2, 1)
    np.testing.assert_allclose(aug.frequency_response([300]), one, rtol=1e-15)
    d = am.AugmentedModel(m, m, {"u1": 1e-3}, 3, 1.5, ("nonlinearity(mode_index=1)",)).to_dict()
    assert d["left_out"] == ["nonlinearity(mode_index=1)"] and d["pade_order"] == 3
    assert d["pade_max_phase_error_deg"] == 1.5 and d["input_delays_s"] == {"u1": 1e-3} and d["n_states"] == 4
    assert set(d) == {"model", "input_delays_s", "pade_order", "pade_max_phase_error_deg", "n_states", "left_out"}


# --------------------------------------------------------------------------------------------
# modes


def _eig_mode(model: StateSpace, wn: float):
    """The upper pole near wn and its residue matrix C v w^T B (numpy's eigen-decomposition)."""
    lam, V = np.linalg.eig(model.A)
    Wl = np.linalg.inv(V)
    k = int(np.argmin(np.abs(lam - complex(0.0, wn)) + 1e9 * (lam.imag <= 0)))
    return lam[k], np.outer(model.C @ V[:, k], Wl[k, :] @ model.B)


def pair(R, lam, s):
    return R / (s - lam) + np.conj(R) / (s - np.conj(lam))


def _shift(model, sh, wn, w_new, z_new):
    lam, R = _eig_mode(model, wn)
    o = np.array([model.output_index(x) for x in sh.outputs])[sh.out_idx]
    i = np.array([model.input_index(x) for x in sh.inputs])[sh.in_idx]
    Rpt = FACTOR * R[o, i]
    return eff("mode_shift", {"mode_index": 1}, w_new, z_new, lam=lam, Rpt=Rpt, omega_model_rad_s=abs(lam),
               zeta_model=-lam.real / abs(lam)), lam, R


def upper(w, z):
    return complex(-z * w, w * np.sqrt(1 - z * z))


def test_mode_shift_moves_one_pole_and_keeps_its_residue() -> None:
    m = _model()
    sh = shared(m)
    e, lam, R = _shift(m, sh, W2, 560.0, 0.035)
    aug = am.augment(m, [e], sh)
    new = upper(560.0, 0.035)
    G = ss_direct(m, W) + (pair(R[:, :, None], new, 1j * W) - pair(R[:, :, None], lam, 1j * W))
    check(aug, G, rtol=1e-8)
    got = np.sort_complex(np.linalg.eigvals(aug.model.A))
    lam1 = upper(W1, Z1)
    want = np.sort_complex(np.array([lam1, np.conj(lam1), new, np.conj(new)]))
    np.testing.assert_allclose(got, want, rtol=1e-9)


def test_two_mode_shifts_at_once() -> None:
    m = _model()
    sh = shared(m)
    e1, lam1, R1 = _shift(m, sh, W1, 190.0, 0.05)
    e2, lam2, R2 = _shift(m, sh, W2, 500.0, 0.01)
    aug = am.augment(m, [e2, e1], sh)
    s = 1j * W
    G = ss_direct(m, W)
    for R, old, new in ((R1, lam1, upper(190.0, 0.05)), (R2, lam2, upper(500.0, 0.01))):
        G = G + pair(R[:, :, None], new, s) - pair(R[:, :, None], old, s)
    check(aug, G, rtol=1e-8)


def _unmodeled(theta, outputs=("y1", "y2"), inputs=("u1", "u2"), gauge=0):
    return Effect("unmodeled_mode", {}, tuple(float(v) for v in theta),
                  {"p": len(outputs), "m": len(inputs), "gauge": gauge, "outputs": outputs, "inputs": inputs})


def test_unmodelled_mode_is_a_two_state_block_in_model_units() -> None:
    m = _model()
    sh = shared(m)
    wm, zm = 350.0, 0.04
    # c = (2 + 1j, -0.5 + 3j) on (y2, y1); b = (1, 0.4 - 0.2j) on (u2, u1) with the gauge on u2
    th = [wm, zm, 2.0, -0.5, 1.0, 3.0, 0.4, -0.2]
    e = _unmodeled(th, outputs=("y2", "y1"), inputs=("u2", "u1"), gauge=0)
    aug = am.augment(m, [e], sh)
    c = {"y2": 2.0 + 1.0j, "y1": -0.5 + 3.0j}
    b = {"u2": 1.0, "u1": 0.4 - 0.2j}
    R = np.array([[c[o] * b[i] for i in ("u1", "u2")] for o in ("y1", "y2")]) / FACTOR
    G = ss_direct(m, W) + pair(R[:, :, None], upper(wm, zm), 1j * W)
    check(aug, G, rtol=1e-8)
    assert aug.model.states == ("x1", "x2", "x3", "x4", "mode1_re", "mode1_im")


def test_unmodelled_mode_seen_on_one_output_only() -> None:
    m = _model()
    sh = shared(m)
    th = [700.0, 0.02, 1.5, -2.0, 0.3, 0.1]  # one output (y1), inputs (u1, u2): b = (1, 0.3 + 0.1j)
    e = _unmodeled(th, outputs=("y1",), inputs=("u1", "u2"))
    # the measurement carries it on y1 only: a shared comparison of y1's channels
    sh1 = shared(m, channels=(("y1", "u1"), ("y1", "u2")), outs=("y1",), ins=("u1", "u2"))
    aug = am.augment(m, [e], sh1)
    R = np.zeros((2, 2), dtype=complex)
    R[0] = (1.5 - 2.0j) * np.array([1.0, 0.3 + 0.1j]) / FACTOR
    G = ss_direct(m, W) + pair(R[:, :, None], upper(700.0, 0.02), 1j * W)
    check(aug, G, rtol=1e-8)
    assert sh is not None


def test_participation_then_unmodelled_blocks_are_numbered_in_order() -> None:
    m = _model()
    sh = shared(m)
    lam, R = _eig_mode(m, W2)
    o = np.array([m.output_index(x) for x in sh.outputs])[sh.out_idx]
    i = np.array([m.input_index(x) for x in sh.inputs])[sh.in_idx]
    # beta on (y2, y1) = (1.3, 0.8); alpha on (u2, u1) = (1, 1.5), gauge u2
    part = Effect("mode_participation", {"mode_index": 1}, (540.0, 0.03, 1.3, 0.8, 1.5), {
        "lam": lam, "Rpt": FACTOR * R[o, i], "omega_model_rad_s": abs(lam), "zeta_model": -lam.real / abs(lam),
        "p": 2, "m": 2, "gauge": 0, "outputs": ("y2", "y1"), "inputs": ("u2", "u1")})
    # c = (1, 2) on (y2, y1), b = (1, 0.5) on (u2, u1): the comparison's order, as propose_unmodeled makes it
    um = _unmodeled([800.0, 0.05, 1.0, 2.0, 0.0, 0.0, 0.5, 0.0], outputs=("y2", "y1"), inputs=("u2", "u1"))
    aug = am.augment(m, [um, part], sh)
    scale = np.array([[0.8 * 1.5, 0.8], [1.3 * 1.5, 1.3]])  # (y1, y2) x (u1, u2)
    Ru = np.array([[2.0 * 0.5, 2.0], [0.5, 1.0]]) / FACTOR
    s = 1j * W
    G = (ss_direct(m, W) - pair(R[:, :, None], lam, s) + pair((scale * R)[:, :, None], upper(540.0, 0.03), s)
         + pair(Ru[:, :, None], upper(800.0, 0.05), s))
    check(aug, G, rtol=1e-8)
    assert aug.model.states == ("x1", "x2", "x3", "x4", "mode1_re", "mode1_im", "mode2_re", "mode2_im")
    # the participation block (540 rad/s) comes first
    np.testing.assert_allclose(abs(complex(aug.model.A[4, 4], aug.model.A[5, 4])), 540.0, rtol=1e-12)
    np.testing.assert_allclose(abs(complex(aug.model.A[6, 6], aug.model.A[7, 6])), 800.0, rtol=1e-12)


def test_append_block() -> None:
    A, B, C = np.eye(2), np.ones((2, 1)), np.ones((1, 2))
    A2, B2, C2 = am._append_block(A, B, C, 3 * np.eye(3), 2 * np.ones((3, 1)), 5 * np.ones((1, 3)))
    assert A2.shape == (5, 5) and B2.shape == (5, 1) and C2.shape == (1, 5)
    np.testing.assert_array_equal(A2, np.diag([1.0, 1.0, 3.0, 3.0, 3.0]))
    np.testing.assert_array_equal(B2[:, 0], [1, 1, 2, 2, 2])
    np.testing.assert_array_equal(C2[0], [1, 1, 5, 5, 5])


# --------------------------------------------------------------------------------------------
# the rebuilt rig, the effects left out, the verification


class _FakeRig:
    """Stands in for RigResponses: the rig rebuilt with the given values is the stiffer model."""

    def __init__(self, model: StateSpace) -> None:
        self.model_ = model
        self.asked: list[dict] = []

    def model(self, values):
        self.asked.append(dict(values))
        return self.model_


def test_parameter_error_uses_the_rebuilt_rig_as_the_plant() -> None:
    m, stiff = _model(), _model(k2=1.1)
    sh = shared(m)
    rig = _FakeRig(stiff)
    o = sh.out_idx
    add = FACTOR * point_response(stiff, sh.omega_rad_s, o, sh.in_idx, OUTS, INS) - sh.G0
    pe = Effect("parameter_error", {"parameter": "k2"}, (1.1,), {"rig": rig, "initial_value": 1.0, "add": add})
    aug = am.augment(m, [pe, eff("input_gain", {"input": "u1"}, 0.9)], sh)
    G = ss_direct(stiff, W)
    G[:, 0, :] *= 0.9
    check(aug, G, rtol=1e-8)
    assert rig.asked == [{"k2": 1.1}]


def test_the_realisable_kinds() -> None:
    assert am.REALISABLE == {"time_delay", "actuator_lag", "sensor_lag", "input_gain", "sensor_gain",
                             "unmodeled_mode", "mode_shift", "parameter_error", "mode_participation"}


def test_a_left_out_nonlinearity_is_named() -> None:
    from app.engine.diagnose import nonlinear  # registers the kind

    m = _model()
    sh = shared(m)
    kinds = [k for k in am.REALISABLE]
    assert "nonlinearity" not in kinds
    e = Effect("nonlinearity", {"mode_index": 1}, (1.0,), {"fake": True})
    # the verification uses only the realisable effects: the nonlinearity's components are never asked for
    aug = am.augment(m, [eff("sensor_gain", {"output": "y1"}, 1.5), e], sh)
    assert aug.left_out == ("nonlinearity(mode_index=1)",)
    assert aug.to_dict()["left_out"] == ["nonlinearity(mode_index=1)"]
    G = ss_direct(m, W)
    G[0] *= 1.5
    check(aug, G)
    assert nonlinear is not None


def _bad_shift(m, sh, rel):
    """A mode shift whose residue at the flat points is off by ``rel``: the realisation (which uses the
    model's own eigenvectors) then departs from the fitted response."""
    e, lam, R = _shift(m, sh, W2, 560.0, 0.035)
    return Effect(e.kind, e.target, e.theta, {**e.data, "Rpt": e.data["Rpt"] * (1.0 + rel)})


def test_a_realisation_that_departs_from_the_fit_is_refused() -> None:
    m = _model()
    sh = shared(m)
    with pytest.raises(NotConvergedError) as e:
        am.augment(m, [_bad_shift(m, sh, 1e-3)], sh)
    assert e.value.field == "effects"
    # the tolerance is 1e-6 of the largest fitted response: a departure of ~3e-6 of it is refused,
    # one of ~1e-9 (rounding level of the eigenvectors) is not
    with pytest.raises(NotConvergedError):
        am.augment(m, [_bad_shift(m, sh, 3e-5)], sh)
    am.augment(m, [_bad_shift(m, sh, 1e-9)], sh)


def test_verification_on_each_level_separately() -> None:
    """A gain applied only on the second level's points (a per-point factor the realisation cannot
    have): the verification must compare that level too."""
    m = _model()
    sh = shared(m)
    e = eff("input_gain", {"input": "u1"}, 1.2)
    from app.engine.diagnose.base import KINDS, Components, Kind, register

    class _LevelTwoGain(Kind):
        kind = "input_gain_level_two_test"

        def components(self, eff_, theta, sh_):
            f = np.where((sh_.in_idx == sh_.inputs.index("u1")) & (sh_.level_idx == 1), theta[0], 1.0)
            return Components(in_mult=f.astype(np.complex128))

    register(_LevelTwoGain())
    try:
        am.REALISABLE.add("input_gain_level_two_test")
        with pytest.raises(NotConvergedError):
            am.augment(m, [Effect("input_gain_level_two_test", {"input": "u1"}, (1.2,))], sh)

        class _LevelOneGain(_LevelTwoGain):
            kind = "input_gain_level_one_test"

            def components(self, eff_, theta, sh_):
                f = np.where((sh_.in_idx == sh_.inputs.index("u1")) & (sh_.level_idx == 0), theta[0], 1.0)
                return Components(in_mult=f.astype(np.complex128))

        register(_LevelOneGain())
        am.REALISABLE.add("input_gain_level_one_test")
        with pytest.raises(NotConvergedError):
            am.augment(m, [Effect("input_gain_level_one_test", {"input": "u1"}, (1.2,))], sh)
    finally:
        am.REALISABLE.discard("input_gain_level_two_test")
        am.REALISABLE.discard("input_gain_level_one_test")
        KINDS.pop("input_gain_level_two_test", None)
        KINDS.pop("input_gain_level_one_test", None)
    am.augment(m, [e], sh)  # the real gain on both levels is realised


def test_verify_compares_every_channel_in_the_shared_order() -> None:
    """_verify directly: a model that differs from the fit on one channel only is refused."""
    m = _model()
    sh = shared(m)
    aug = am.augment(m, [], sh)
    am._verify(aug, [], sh)
    for o, i in CHANNELS:
        D = np.array(m.D, dtype=float).copy()
        D[m.output_index(o), m.input_index(i)] += 1e-3 * np.abs(sh.G0).max() / FACTOR
        bad = StateSpace.from_arrays(m.A, m.B, m.C, D, m.inputs, m.outputs)
        with pytest.raises(NotConvergedError):
            am._verify(am.AugmentedModel(bad, bad, {}, 4, 0.0), [], sh)
    # a non-finite departure is refused too
    nan_sh = Shared(sh.s, sh.omega_rad_s, sh.Gm, sh.G0 * np.nan, sh.out_idx, sh.in_idx, sh.chan_idx, sh.level_idx,
                    sh.channels, sh.levels, sh.outputs, sh.inputs, sh.segments, sh.factor, sh.noise)
    with pytest.raises(NotConvergedError):
        am._verify(aug, [], nan_sh)


def _participation(m, sh, wn, theta):
    lam, R = _eig_mode(m, wn)
    o = np.array([m.output_index(x) for x in sh.outputs])[sh.out_idx]
    i = np.array([m.input_index(x) for x in sh.inputs])[sh.in_idx]
    return Effect("mode_participation", {"mode_index": 1}, tuple(float(v) for v in theta), {
        "lam": lam, "Rpt": FACTOR * R[o, i], "omega_model_rad_s": abs(lam), "zeta_model": -lam.real / abs(lam),
        "p": 2, "m": 2, "gauge": 0, "outputs": sh.outputs, "inputs": sh.inputs}), lam, R


def test_two_participation_blocks_and_a_later_unmodelled_mode() -> None:
    """Effects in any order: a gain and participations before the unmodelled mode, one comparison level."""
    m = _model()
    sh = shared(m, grids=(np.geomspace(100.0, 1000.0, 31),))
    p1, lam1, R1 = _participation(m, sh, W1, (210.0, 0.04, 1.2, 0.9, 1.1))
    p2, lam2, R2 = _participation(m, sh, W2, (530.0, 0.025, 0.7, 1.4, 0.8))
    um = _unmodeled([800.0, 0.05, 1.0, 2.0, 0.0, 0.0, 0.5, 0.0], outputs=OUTS, inputs=INS)
    aug = am.augment(m, [eff("sensor_gain", {"output": "y2"}, 1.1), p1, p2, um], sh)
    s = 1j * W
    # (y1, y2) x (u1, u2): beta on OUTS = (y2, y1), alpha on INS = (u2, u1)
    sc1 = np.array([[0.9 * 1.1, 0.9], [1.2 * 1.1, 1.2]])
    sc2 = np.array([[1.4 * 0.8, 1.4], [0.7 * 0.8, 0.7]])
    Ru = np.array([[2.0 * 0.5, 2.0], [0.5, 1.0]]) / FACTOR
    G = (ss_direct(m, W) - pair(R1[:, :, None], lam1, s) + pair((sc1 * R1)[:, :, None], upper(210.0, 0.04), s)
         - pair(R2[:, :, None], lam2, s) + pair((sc2 * R2)[:, :, None], upper(530.0, 0.025), s)
         + pair(Ru[:, :, None], upper(800.0, 0.05), s))
    G[1] *= 1.1
    check(aug, G, rtol=1e-8)
    assert aug.model.states == ("x1", "x2", "x3", "x4") + tuple(f"mode{k}_{p}" for k in (1, 2, 3) for p in ("re", "im"))


def test_names_units_and_the_chains_state_order() -> None:
    """The model's own channel names and units are kept; in an input chain the lag's state comes before
    the Pade states (as the names say)."""
    m0 = _model()
    m = StateSpace.from_arrays(m0.A, m0.B, m0.C, m0.D, ["force", "shaker"], ["tip", "base"],
                               {"length": "mm", "force": "N", "time": "s"})
    ren = {"y1": "tip", "y2": "base", "u1": "force", "u2": "shaker"}
    chans = tuple((ren[o], ren[i]) for o, i in CHANNELS)
    sh = shared(m, channels=chans, outs=tuple(ren[o] for o in OUTS), ins=tuple(ren[i] for i in INS))
    effects = [eff("actuator_lag", {"input": "force"}, np.log(800.0)), eff("time_delay", {"input": "force"}, 1e-3)]
    aug = am.augment(m, effects, sh, pade_order=2)
    for ss in (aug.model, aug.delay_free):
        assert ss.inputs == ("force", "shaker") and ss.outputs == ("tip", "base")
        assert ss.units == {"length": "mm", "force": "N", "time": "s"}
    st = aug.model.states
    assert st == ("x1", "x2", "x3", "x4", "lag_force", "pade_force_1", "pade_force_2")
    k = st.index("lag_force")
    # the lag's state: dx = -wb x + wb u, driven by the input itself
    assert aug.model.A[k, k] == pytest.approx(-800.0) and aug.model.B[k].tolist() == pytest.approx([800.0, 0.0])
    assert np.all(aug.model.A[k, 4:][np.arange(3) != 0] == 0.0)
    # the Pade states are driven by the lag's state, not by the input
    assert np.all(aug.model.B[5:] == 0.0) and np.any(aug.model.A[5:, k] != 0.0)
