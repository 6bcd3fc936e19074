"""Mutation-driven tests of app.engine.synthesis.discrete (docs/testing.md).

First-order controllers and plants, whose Tustin, prewarped Tustin and zero-order-hold
equivalents have closed forms (Franklin, Powell and Workman 1998, ch. 6): Ad, Bd, Cd, Dd
entry by entry, the impulse response c Ad^(k-1) Bd, the z-domain response; the sampled
loop of a first-order plant under a static gain, whose closed-loop matrix is written out
by hand; Tlusty's limit of the sampled channel against a dense scan.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from app.engine.core.errors import (
    DimensionMismatchError,
    InvalidParameterError,
    NonFiniteError,
    UnknownChannelError,
    UnstableModelError,
)
from app.engine.core.statespace import StateSpace
from app.engine.stability.bmax import NoStabilityLimitError
from app.engine.synthesis import discrete as D
from app.engine.synthesis.discrete import DiscreteController, discretize

A_, B_, C_, D_ = -30.0, 2.0, 5.0, 0.25   # k(s) = 10 / (s + 30) + 0.25


def _first(method: str, T: float = 0.01, w0: float | None = None) -> DiscreteController:
    return discretize([[A_]], [[B_]], [[C_]], [[D_]], T, method, w0, ["y"], ["u"])


@pytest.mark.parametrize("method,w0", [("tustin", None), ("prewarp", 40.0)])
def test_tustin_of_a_first_order_controller(method: str, w0: float | None) -> None:
    T = 0.01
    Tw = T if w0 is None else 2.0 * math.tan(w0 * T / 2.0) / w0
    dc = _first(method, T, w0)
    q = 1.0 / (1.0 - A_ * Tw / 2.0)
    np.testing.assert_allclose(dc.A, [[q * (1.0 + A_ * Tw / 2.0)]], rtol=1e-14)
    np.testing.assert_allclose(dc.B, [[q * B_ * Tw]], rtol=1e-14)
    np.testing.assert_allclose(dc.C, [[C_ * q]], rtol=1e-14)
    np.testing.assert_allclose(dc.D, [[D_ + C_ * q * B_ * Tw / 2.0]], rtol=1e-14)
    assert dc.sample_time_s == T and dc.method == method and dc.prewarp_rad_s == w0
    assert dc.inputs == ("y",) and dc.outputs == ("u",) and dc.order == 1
    # the bilinear map: the response at z = e^{j w T} is k(s) at s = (2 / Tw) (z - 1) / (z + 1)
    for w in (3.0, 40.0, 150.0):
        z = np.exp(1j * w * T)
        s = (2.0 / Tw) * (z - 1.0) / (z + 1.0)
        np.testing.assert_allclose(dc.frequency_response([w])[0, 0, 0], C_ * B_ / (s - A_) + D_, rtol=1e-12)
    if w0 is not None:   # exact at the prewarp frequency
        np.testing.assert_allclose(dc.frequency_response(w0)[0, 0, 0], C_ * B_ / (1j * w0 - A_) + D_, rtol=1e-12)


def test_zoh_of_a_first_order_controller() -> None:
    T = 0.02
    dc = _first("zoh", T)
    e = math.exp(A_ * T)
    np.testing.assert_allclose(dc.A, [[e]], rtol=1e-14)
    np.testing.assert_allclose(dc.B, [[B_ * (e - 1.0) / A_]], rtol=1e-13)
    np.testing.assert_array_equal(dc.C, [[C_]])
    np.testing.assert_array_equal(dc.D, [[D_]])
    assert dc.prewarp_rad_s is None


def test_zoh_with_two_inputs_and_two_states() -> None:
    # a double integrator with two inputs: e^{A T} = [[1, T], [0, 1]], Gamma = [[T^2/2, T], [T, 0]] B columns
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0, 1.0], [1.0, 0.0]])
    T = 0.1
    dc = discretize(A, B, np.eye(2), np.zeros((2, 2)), T, "zoh")
    np.testing.assert_allclose(dc.A, [[1.0, T], [0.0, 1.0]], rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(dc.B, [[T * T / 2.0, T], [T, 0.0]], rtol=1e-13, atol=1e-16)
    Phi, Gam = D.zoh_plant(A, B, T)
    np.testing.assert_allclose(Phi, dc.A, rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(Gam, dc.B, rtol=1e-14, atol=1e-16)
    assert dc.inputs == ("y1", "y2") and dc.outputs == ("u1", "u2")


def test_tustin_with_more_inputs_than_outputs() -> None:
    A = np.array([[-1.0, 2.0], [0.0, -3.0]])
    B = np.array([[1.0, 0.0, 2.0], [0.0, 1.0, 1.0]])
    C = np.array([[1.0, -1.0]])
    Dk = np.array([[0.5, 0.0, 1.0]])
    T = 0.05
    dc = discretize(A, B, C, Dk, T, "tustin")
    for w in (1.0, 10.0):
        z = np.exp(1j * w * T)
        s = (2.0 / T) * (z - 1.0) / (z + 1.0)
        np.testing.assert_allclose(dc.frequency_response(w)[:, :, 0], C @ np.linalg.solve(s * np.eye(2) - A, B) + Dk,
                                   rtol=1e-12)


def test_static_gain_is_kept() -> None:
    K = np.array([[1.0, -2.0]])
    for method, w0 in (("tustin", None), ("zoh", None), ("prewarp", 10.0)):
        dc = discretize(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)), K, 0.01, method, w0)
        assert dc.order == 0 and dc.A.shape == (0, 0) and dc.B.shape == (0, 2) and dc.C.shape == (1, 0)
        np.testing.assert_array_equal(dc.D, K)
        assert dc.poles().size == 0 and dc.poles().dtype == np.complex128
        np.testing.assert_array_equal(dc.frequency_response([1.0, 2.0])[:, :, 1], K)
        np.testing.assert_array_equal(dc.simulate(np.array([[1.0, 1.0], [2.0, 0.0]])), [[-1.0], [2.0]])


def test_impulse_response_and_initial_state() -> None:
    dc = _first("tustin")
    N = 12
    y = np.zeros(N)
    y[0] = 1.0
    u = dc.simulate(y)
    assert u.shape == (N, 1)
    a, b, c, d = dc.A[0, 0], dc.B[0, 0], dc.C[0, 0], dc.D[0, 0]
    np.testing.assert_allclose(u[0, 0], d, rtol=1e-15)
    for k in range(1, N):
        np.testing.assert_allclose(u[k, 0], c * a ** (k - 1) * b, rtol=1e-12)
    # from x0: the free response c a^k x0
    u0 = dc.simulate(np.zeros((5, 1)), x0=[2.0])
    np.testing.assert_allclose(u0[:, 0], [c * a ** k * 2.0 for k in range(5)], rtol=1e-12)
    # a 2-D input of the right width is accepted; a wrong one refused
    with pytest.raises(DimensionMismatchError) as exc:
        dc.simulate(np.zeros((3, 2)))
    assert exc.value.field == "y" and "y must be (N, 1), got (3, 2)" in exc.value.detail
    with pytest.raises(DimensionMismatchError):
        dc.simulate(np.zeros((2, 1, 1)))


def test_simulate_does_not_change_x0() -> None:
    dc = _first("zoh")
    x0 = np.array([1.0])
    dc.simulate(np.ones((3, 1)), x0)
    assert x0[0] == 1.0


def test_poles_sorted_by_s_plane_magnitude() -> None:
    A = np.diag([0.5, 0.99, -0.9, 0.0])
    dc = DiscreteController(A, np.ones((4, 1)), np.ones((1, 4)), np.zeros((1, 1)), 0.1, "tustin", None, ("y",),
                            ("u",))
    z = dc.poles()
    # |ln z|: 0.99 -> 0.01, -0.9 -> |ln 0.9 + j pi| ~ 3.14, 0.5 -> 0.69, 0 -> inf (placed last)
    np.testing.assert_array_equal(z, np.array([0.99, 0.5, -0.9, 0.0], dtype=complex))


def test_to_dict_and_mat_variables() -> None:
    dc = _first("prewarp", 0.01, 40.0)
    d = dc.to_dict()
    assert d == {"A": dc.A.tolist(), "B": dc.B.tolist(), "C": dc.C.tolist(), "D": dc.D.tolist(),
                 "sample_time_s": 0.01, "method": "prewarp", "prewarp_rad_s": 40.0, "inputs": ["y"], "outputs": ["u"]}
    m = dc.mat_variables()
    assert set(m) == {"A", "B", "C", "D", "Ts", "method", "prewarp_rad_s", "inputs", "outputs"}
    assert m["Ts"] == 0.01 and m["method"] == "prewarp" and m["prewarp_rad_s"] == 40.0
    assert m["inputs"].shape == (1, 1) and m["inputs"].dtype == object and m["inputs"][0, 0] == "y"
    assert m["outputs"][0, 0] == "u"
    np.testing.assert_array_equal(m["A"], dc.A)
    two = discretize([[-1.0]], [[1.0, 2.0]], [[1.0], [3.0]], np.zeros((2, 2)), 0.1, "zoh", None, ["a", "b"],
                     ["p", "q"])
    mv = two.mat_variables()
    assert np.isnan(mv["prewarp_rad_s"])
    assert mv["inputs"].shape == (2, 1) and list(mv["inputs"][:, 0]) == ["a", "b"]
    assert list(mv["outputs"][:, 0]) == ["p", "q"]


# --------------------------------------------------------------------------- refusals

@pytest.mark.parametrize("T,method,w0,field,text", [
    (0.0, "tustin", None, "sample_time_s", "sample_time_s must be > 0, got 0"),
    (-1e-3, "tustin", None, "sample_time_s", "must be > 0"),
    (float("inf"), "tustin", None, "sample_time_s", "sample_time_s must be a finite number of seconds"),
    ("0.1", "tustin", None, "sample_time_s", "finite number"),
    (1e-3, "euler", None, "method", "method must be one of ['tustin', 'zoh', 'prewarp'], not 'euler'"),
    (1e-3, "prewarp", None, "prewarp_rad_s", "the prewarp method needs prewarp_rad_s"),
    (1e-3, "prewarp", 0.0, "prewarp_rad_s", "prewarp_rad_s must lie in (0, pi / sample_time_s) = (0, 3141.59)"),
    (1e-3, "prewarp", -5.0, "prewarp_rad_s", "below the Nyquist"),
    (1e-3, "prewarp", math.pi / 1e-3, "prewarp_rad_s", "got 3141.59"),
    (1e-3, "prewarp", float("nan"), "prewarp_rad_s", "must lie in"),
    (1e-3, "tustin", 10.0, "prewarp_rad_s", "prewarp_rad_s applies to the prewarp method only, not tustin"),
    (1e-3, "zoh", 10.0, "prewarp_rad_s", "not zoh"),
])
def test_sample_refusals(T: Any, method: str, w0: float | None, field: str, text: str) -> None:
    with pytest.raises((InvalidParameterError, NonFiniteError)) as exc:
        discretize([[A_]], [[B_]], [[C_]], [[D_]], T, method, w0)
    assert exc.value.field == field
    assert text in exc.value.detail


def test_prewarp_just_below_nyquist_and_integer_sample_time() -> None:
    dc = discretize([[A_]], [[B_]], [[C_]], [[D_]], 1e-3, "prewarp", 0.999 * math.pi / 1e-3)
    assert np.isfinite(dc.A).all()
    assert discretize([[A_]], [[B_]], [[C_]], [[D_]], 1, "zoh").sample_time_s == 1.0


def test_tustin_singular_at_a_controller_pole_at_2_over_t() -> None:
    T = 0.01
    with pytest.raises(InvalidParameterError) as exc:
        discretize([[2.0 / T]], [[1.0]], [[1.0]], [[0.0]], T, "tustin")
    assert exc.value.field == "sample_time_s" and "a pole at 2/T = 200 rad/s" in exc.value.detail
    # near it but not at it: fine
    discretize([[2.0 / T * (1 + 1e-6)]], [[1.0]], [[1.0]], [[0.0]], T, "tustin")


def test_overflow_is_refused() -> None:
    with pytest.raises(NonFiniteError) as exc, np.errstate(all="ignore"):
        discretize([[800.0]], [[1.0]], [[1.0]], [[0.0]], 1.0, "zoh")
    assert exc.value.field == "sample_time_s" and "the discrete A overflows at sample_time_s = 1" in exc.value.detail


# --------------------------------------------------------------------------- continuous_controller

def test_continuous_controller_forms() -> None:
    A, B, C, Dk, ins, outs = D.continuous_controller({"K": [[1.0, 2.0]]})
    assert A.shape == (0, 0) and B.shape == (0, 2) and C.shape == (1, 0)
    np.testing.assert_array_equal(Dk, [[1.0, 2.0]])
    assert ins == ("y1", "y2") and outs == ("u1",)
    A, B, C, Dk, ins, outs = D.continuous_controller({"K": [[1.0, 2.0]], "inputs": ["a", "b"], "outputs": ["u"]})
    assert ins == ("a", "b") and outs == ("u",)
    A, B, C, Dk, ins, outs = D.continuous_controller({"A": [[-1.0]], "B": [[1.0, 0.0]], "C": [[2.0], [1.0]],
                                                      "D": [[0.0, 0.0], [1.0, 1.0]]})
    assert ins == ("y1", "y2") and outs == ("u1", "u2") and A.shape == (1, 1) and C.shape == (2, 1)


@pytest.mark.parametrize("data,field,text", [
    ({"K": [[1.0, "x"]]}, "controller.K", "K must be a matrix of numbers"),
    ({"K": [1.0, 2.0]}, "controller.K", "K must be 2-D, got 1-D"),
    ({"K": [[1.0, 2.0]], "inputs": ["a"]}, "controller.K", "K is 1x2, expected Nonex1"),
    ({"K": [[1.0, 2.0]], "outputs": ["a", "b"]}, "controller.K", "K is 1x2, expected 2xNone"),
    ({"K": [[1.0, float("nan")]]}, "controller.K", "K entries must be finite"),
    ({"A": [[1.0]], "B": [[1.0]], "C": [[1.0]]}, "controller.D", "the controller needs D (or a static gain K)"),
    ({"B": [[1.0]], "C": [[1.0]], "D": [[1.0]]}, "controller.A", "needs A"),
    ({"A": [[1.0, 0.0]], "B": [[1.0]], "C": [[1.0]], "D": [[1.0]]}, "controller.A", "A must be square"),
    ({"A": [[1.0]], "B": [[1.0], [2.0]], "C": [[1.0]], "D": [[1.0]]}, "controller.B", "B is 2x1, expected 1xNone"),
    ({"A": [[1.0]], "B": [[1.0]], "C": [[1.0, 2.0]], "D": [[1.0]]}, "controller.C", "C is 1x2, expected Nonex1"),
    ({"A": [[1.0]], "B": [[1.0]], "C": [[1.0]], "D": [[1.0, 2.0]]}, "controller.D", "D is 1x2, expected 1x1"),
    ({"A": [[1.0]], "B": [[1.0]], "C": [[1.0]], "D": [[1.0]], "inputs": ["a", "b"]}, "controller.inputs",
     "the controller has 1 inputs and 1 outputs but 2 and 1 names"),
    ({"A": [[1.0]], "B": [[1.0]], "C": [[1.0]], "D": [[1.0]], "outputs": ["a", "b"]}, "controller.inputs",
     "but 1 and 2 names"),
])
def test_continuous_controller_refusals(data: dict[str, Any], field: str, text: str) -> None:
    with pytest.raises((DimensionMismatchError, NonFiniteError)) as exc:
        D.continuous_controller(data)
    assert exc.value.field == field
    assert text in exc.value.detail


# --------------------------------------------------------------------------- the sampled loop

P_ = 50.0   # plant x' = -P x + u + 2 w, y_t = x, y = x


def _plant(d_yt_w: float = 0.0) -> StateSpace:
    return StateSpace.from_arrays([[-P_]], [[1.0, 2.0]], [[1.0], [1.0]], [[0.0, 0.0], [0.0, d_yt_w]],
                                  ["u", "w"], ["y", "y_t"], {"length": "mm"})


def _gain(K: float, T: float) -> DiscreteController:
    return discretize(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[K]], T, "zoh", None, ["y"], ["u"])


def test_sampled_loop_of_a_first_order_plant_with_delay() -> None:
    T, K = 0.01, -20.0
    loop = D.sampled_loop(_plant(), _gain(K, T))
    phi = math.exp(-P_ * T)
    gam = (1.0 - phi) / P_
    # state [x; u_held]: x+ = phi x + gam u_held + 2 gam w, u_held+ = K y = K x
    np.testing.assert_allclose(loop.A, [[phi, gam], [K, 0.0]], rtol=1e-13)
    np.testing.assert_allclose(loop.B, [[2.0 * gam], [0.0]], rtol=1e-13)
    np.testing.assert_array_equal(loop.C, [[1.0, 0.0]])
    np.testing.assert_array_equal(loop.D, [[0.0]])
    assert loop.delay_samples == 1 and loop.sample_time_s == T and loop.output == "y_t" and loop.input == "w"
    lam = np.linalg.eigvals(loop.A)
    np.testing.assert_allclose(np.sort_complex(loop.poles), np.sort_complex(lam), rtol=1e-12)
    np.testing.assert_allclose(loop.spectral_radius, np.max(np.abs(lam)), rtol=1e-14)
    assert loop.stable is bool(np.max(np.abs(lam)) < 1.0) and loop.stable
    assert loop.units == {"length": "mm", "force": "N", "time": "s"}
    # the response: G_d(z) = C (zI - A)^-1 B, and the modal sum agrees
    w = np.array([1.0, 30.0, 200.0])
    z = np.exp(1j * w * T)
    want = np.array([(loop.C @ np.linalg.solve(zk * np.eye(2) - loop.A, loop.B))[0, 0] for zk in z])
    np.testing.assert_allclose(loop.response(w), want, rtol=1e-12)
    np.testing.assert_allclose(loop.fast_response(w), want, rtol=1e-10)


def test_sampled_loop_without_delay() -> None:
    T, K = 0.01, -20.0
    loop = D.sampled_loop(_plant(0.5), _gain(K, T), delay_samples=0)
    phi = math.exp(-P_ * T)
    gam = (1.0 - phi) / P_
    # u = K y at once: x+ = (phi + gam K) x + 2 gam w
    np.testing.assert_allclose(loop.A, [[phi + gam * K]], rtol=1e-13)
    np.testing.assert_allclose(loop.B, [[2.0 * gam]], rtol=1e-13)
    np.testing.assert_allclose(loop.C, [[1.0]], rtol=0)
    np.testing.assert_allclose(loop.D, [[0.5]], rtol=0)
    assert loop.delay_samples == 0


def test_sampled_loop_with_a_dynamic_controller_and_feedthrough() -> None:
    # the controller state enters: compare with the loop assembled by hand
    T = 0.005
    dc = discretize([[-10.0]], [[1.0]], [[3.0]], [[-2.0]], T, "tustin", None, ["y"], ["u"])
    sys_ = StateSpace.from_arrays([[-P_]], [[1.0, 2.0]], [[1.0], [1.0]], [[0.1, 0.3], [0.2, 0.4]], ["u", "w"],
                                  ["y", "y_t"])
    Phi, Gam = D.zoh_plant(sys_.A, sys_.B, T)
    Gu, Gw = Gam[:, [0]], Gam[:, [1]]
    Ad, Bd, Cd, Dd = dc.A, dc.B, dc.C, dc.D
    Dyu, Dyw, Dcu, Dcw = 0.1, 0.3, 0.2, 0.4
    for delay in (1, 0):
        loop = D.sampled_loop(sys_, dc, delay_samples=delay)
        if delay == 1:
            A = np.block([[Phi, np.zeros((1, 1)), Gu], [Bd @ [[1.0]], Ad, Bd * Dyu], [Dd, Cd, Dd * Dyu]])
            B = np.vstack([Gw, Bd * Dyw, Dd * Dyw])
            C = np.array([[1.0, 0.0, Dcu]])
            Dm = np.array([[Dcw]])
        else:
            m = 1.0 / (1.0 - Dd[0, 0] * Dyu)
            ux, uk, uw = m * Dd[0, 0], m * Cd[0, 0], m * Dd[0, 0] * Dyw
            A = np.array([[Phi[0, 0] + Gu[0, 0] * ux, Gu[0, 0] * uk],
                          [Bd[0, 0] * (1.0 + Dyu * ux), Ad[0, 0] + Bd[0, 0] * Dyu * uk]])
            B = np.array([[Gw[0, 0] + Gu[0, 0] * uw], [Bd[0, 0] * (Dyw + Dyu * uw)]])
            C = np.array([[1.0 + Dcu * ux, Dcu * uk]])
            Dm = np.array([[Dcw + Dcu * uw]])
        np.testing.assert_allclose(loop.A, A, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(loop.B, B, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(loop.C, C, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(loop.D, Dm, rtol=1e-12, atol=1e-15)


def test_sampled_loop_refusals() -> None:
    sys_ = _plant()
    g = _gain(-1.0, 0.01)
    with pytest.raises(InvalidParameterError) as exc:
        D.sampled_loop(sys_, g, delay_samples=2)
    assert exc.value.field == "delay_samples" and "delay_samples must be 0 or 1" in exc.value.detail
    bad_u = discretize(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[1.0]], 0.01, "zoh", None, ["y"], ["f"])
    with pytest.raises(UnknownChannelError) as exc2:
        D.sampled_loop(sys_, bad_u)
    assert exc2.value.field == "model" and "the controller commands 'f', which is not an input" in exc2.value.detail
    bad_y = discretize(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[1.0]], 0.01, "zoh", None, ["q"], ["u"])
    with pytest.raises(UnknownChannelError) as exc2:
        D.sampled_loop(sys_, bad_y)
    assert exc2.value.field == "model" and "the controller reads 'q', which is not an output" in exc2.value.detail
    with pytest.raises(UnknownChannelError) as exc2:
        D.sampled_loop(sys_, g, cutting_output="y_x")
    assert exc2.value.field == "cutting_output" and "cutting_output 'y_x' is not an output" in exc2.value.detail
    with pytest.raises(UnknownChannelError) as exc2:
        D.sampled_loop(sys_, g, cutting_input="v")
    assert exc2.value.field == "cutting_input" and "cutting_input 'v' is not an input" in exc2.value.detail
    with pytest.raises(InvalidParameterError) as exc:
        D.sampled_loop(sys_, g, cutting_input="u")
    assert exc.value.field == "cutting_input" and "cannot also be the control" in exc.value.detail
    # an ill-posed loop without delay: I - Dd Dyu = 0
    sys2 = StateSpace.from_arrays([[-P_]], [[1.0, 2.0]], [[1.0], [1.0]], [[0.5, 0.0], [0.0, 0.0]], ["u", "w"],
                                  ["y", "y_t"])
    with pytest.raises(InvalidParameterError) as exc:
        D.sampled_loop(sys2, _gain(2.0, 0.01), delay_samples=0)
    assert exc.value.field == "delay_samples" and "ill-posed" in exc.value.detail
    # the same with the delay is fine
    D.sampled_loop(sys2, _gain(2.0, 0.01), delay_samples=1)


def _dense_b_max(loop: D.SampledLoop) -> tuple[float, float]:
    T = loop.sample_time_s
    w = np.linspace(1e-3, math.pi / T, 400001)
    re = loop.response(w[::100]).real
    k = int(np.argmin(re)) * 100
    fine = np.linspace(w[max(k - 200, 0)], w[min(k + 200, w.size - 1)], 40001)
    rf = loop.response(fine).real
    j = int(np.argmin(rf))
    return -1.0 / (2.0 * float(rf[j])), float(fine[j])


def test_sampled_b_max_is_tlustys_limit_of_the_discrete_channel() -> None:
    # a lightly damped mode sampled fast enough, with a velocity feedback
    sys_ = StateSpace.from_arrays([[0.0, 1.0], [-1e4, -4.0]], [[0.0, 0.0], [1.0, 1.0]], [[0.0, 1.0], [1.0, 0.0]],
                                  None, ["u", "w"], ["v", "y_t"], {"length": "mm", "force": "N"})
    dc = discretize(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[-5.0]], 1e-3, "zoh", None, ["v"], ["u"])
    loop = D.sampled_loop(sys_, dc)
    sb = D.sampled_b_max(loop)
    b, w = _dense_b_max(loop)
    np.testing.assert_allclose(sb.b_max, b, rtol=1e-7)
    assert sb.b_max <= b * (1 + 1e-12)
    np.testing.assert_allclose(sb.chatter_frequency_rad_s, w, rtol=1e-4)
    np.testing.assert_allclose(sb.min_real_part, -1.0 / (2.0 * sb.b_max), rtol=1e-14)
    assert sb.nyquist_rad_s == math.pi / 1e-3
    assert sb.b_max_unit == "N/mm"
    assert sb.to_dict() == {"b_max": sb.b_max, "b_max_unit": "N/mm", "chatter_frequency_rad_s":
                            sb.chatter_frequency_rad_s, "min_real_part": sb.min_real_part, "nyquist_rad_s": sb.nyquist_rad_s}
    # and it approaches the continuous limit as T -> 0 (error of order T)
    bc = D.continuous_b_max(sys_, np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[-5.0]]), ["v"],
                            ["u"])
    assert bc is not None
    errs = []
    for T in (1e-3, 1e-4):
        d2 = discretize(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[-5.0]], T, "zoh", None, ["v"], ["u"])
        errs.append(abs(D.sampled_b_max(D.sampled_loop(sys_, d2)).b_max / bc - 1.0))
    assert errs[1] < 0.2 * errs[0]


def test_continuous_b_max_is_the_closed_loop_limit() -> None:
    # u = -5 v adds damping 5: g = 1 / (s^2 + 9 s + 1e4), min Re g = -1/(2 * 9 * w) near w = 100
    sys_ = StateSpace.from_arrays([[0.0, 1.0], [-1e4, -4.0]], [[0.0, 0.0], [1.0, 1.0]], [[0.0, 1.0], [1.0, 0.0]],
                                  None, ["u", "w"], ["v", "y_t"])
    bc = D.continuous_b_max(sys_, np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[-5.0]]), ["v"],
                            ["u"])
    w = np.linspace(90.0, 110.0, 200001)
    re = (1.0 / (1e4 - w ** 2 + 9j * w)).real
    np.testing.assert_allclose(bc, -1.0 / (2.0 * re.min()), rtol=1e-8)
    # a dynamic controller: the same gain through a first-order low-pass far above the mode is nearly the same
    bd = D.continuous_b_max(sys_, np.array([[-1e6]]), np.array([[1e6]]), np.array([[-5.0]]), np.zeros((1, 1)),
                            ["v"], ["u"])
    np.testing.assert_allclose(bd, bc, rtol=1e-3)
    # Re g never negative: None
    pos = StateSpace.from_arrays([[-1.0]], [[1.0, 1.0]], [[1.0], [1.0]], None, ["u", "w"], ["v", "y_t"])
    assert D.continuous_b_max(pos, np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.zeros((1, 1)), ["v"],
                              ["u"]) is None


def test_sampled_b_max_refusals() -> None:
    unstable = D.sampled_loop(_plant(), _gain(-1e4, 0.01))   # |K gam| large: unstable
    assert not unstable.stable
    with pytest.raises(UnstableModelError) as exc:
        D.sampled_b_max(unstable)
    assert exc.value.field == "sample_time_s" and "the sampled loop is unstable" in exc.value.detail
    # a first-order channel with a positive real part: no limit
    pos = D.sampled_loop(_plant(5.0), _gain(0.0, 0.01))
    with pytest.raises(NoStabilityLimitError) as exc2:
        D.sampled_b_max(pos)
    assert exc2.value.field == "output" and "never negative" in exc2.value.detail


def test_modal_and_direct_response_agree_and_fall_back() -> None:
    loop = D.sampled_loop(_plant(), _gain(-20.0, 0.01))
    assert loop._modal is not None
    lam, res = loop._modal
    np.testing.assert_allclose(np.sort_complex(lam), np.sort_complex(np.linalg.eigvals(loop.A)), rtol=1e-12)
    # a defective closed loop: Jordan block, no modal form; the fast response is the direct one
    J = D.SampledLoop(np.array([[0.5, 1.0], [0.0, 0.5]]), np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]),
                      np.zeros((1, 1)), 0.01, np.array([0.5, 0.5], dtype=complex), 0.5, 1, {}, "y_t", "w")
    assert J._modal is None
    w = np.array([1.0, 100.0])
    np.testing.assert_allclose(J.fast_response(w), J.response(w), rtol=0)
    z = np.exp(1j * w * 0.01)
    np.testing.assert_allclose(J.response(w), 1.0 / (z - 0.5) ** 2, rtol=1e-12)


def test_pole_list() -> None:
    T = 0.1
    z = np.array([0.0, np.exp((-1.0 + 2.0j) * T), np.exp((-1.0 - 2.0j) * T), 0.5])
    out = D.pole_list(z, T)
    # sorted by |ln z|: the pair (|ln z| = sqrt(5) T), 0.5 (ln 2), then 0 (inf)
    assert [round(p["abs"], 12) for p in out] == [round(math.exp(-T), 12)] * 2 + [0.5, 0.0]
    p = out[0]
    np.testing.assert_allclose(p["omega_n_rad_s"], math.sqrt(5.0), rtol=1e-12)
    np.testing.assert_allclose(p["zeta"], 1.0 / math.sqrt(5.0), rtol=1e-12)
    np.testing.assert_allclose(abs(p["imag"]), math.exp(-T) * math.sin(2.0 * T), rtol=1e-12)
    np.testing.assert_allclose(p["real"], math.exp(-T) * math.cos(2.0 * T), rtol=1e-12)
    np.testing.assert_allclose(out[2]["omega_n_rad_s"], math.log(2.0) / T, rtol=1e-12)
    np.testing.assert_allclose(out[2]["zeta"], 1.0, rtol=1e-12)
    assert out[3] == {"real": 0.0, "imag": 0.0, "abs": 0.0, "omega_n_rad_s": None, "zeta": None}
    # z = 1: omega_n = 0, zeta undefined
    one = D.pole_list(np.array([1.0 + 0.0j]), T)[0]
    assert one["omega_n_rad_s"] == 0.0 and one["zeta"] is None


def test_discretization_report() -> None:
    sys_ = StateSpace.from_arrays([[0.0, 1.0], [-1e4, -4.0]], [[0.0, 0.0], [1.0, 1.0]], [[0.0, 1.0], [1.0, 0.0]],
                                  None, ["u", "w"], ["v", "y_t"], {"length": "mm"})
    ctrl = {"K": [[-5.0]], "inputs": ["v"], "outputs": ["u"]}
    rep, dc = D.discretization_report(ctrl, 1e-3, "zoh", model=sys_, prefix="my_c")
    assert rep["sample_time_s"] == 1e-3 and rep["method"] == "zoh" and rep["prewarp_rad_s"] is None
    assert rep["controller"] == dc.to_dict() and rep["poles"] == [] and rep["controller_stable"] is True
    assert rep["code"]["prefix"] == "my_c" and rep["code"]["header_name"] == "my_c.h"
    cl = rep["closed_loop"]
    loop = D.sampled_loop(sys_, dc)
    sb = D.sampled_b_max(loop)
    assert cl["delay_samples"] == 1 and cl["stable"] is True and cl["output"] == "y_t" and cl["input"] == "w"
    np.testing.assert_allclose(cl["spectral_radius"], loop.spectral_radius, rtol=1e-14)
    assert cl["poles"] == D.pole_list(loop.poles, 1e-3)
    np.testing.assert_allclose(cl["b_max"], sb.b_max, rtol=1e-12)
    np.testing.assert_allclose(cl["chatter_frequency_rad_s"], sb.chatter_frequency_rad_s, rtol=1e-12)
    assert cl["b_max_unit"] == "N/mm" and cl["nyquist_rad_s"] == math.pi / 1e-3 and cl["note"] is None
    bc = D.continuous_b_max(sys_, np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[-5.0]]), ["v"],
                            ["u"])
    np.testing.assert_allclose(cl["b_max_continuous"], bc, rtol=1e-12)
    np.testing.assert_allclose(cl["b_max_relative_change"], sb.b_max / bc - 1.0, rtol=1e-12)
    # without a model: no closed loop; a dynamic unstable controller is reported so
    rep2, _ = D.discretization_report({"A": [[1.0]], "B": [[1.0]], "C": [[1.0]], "D": [[0.0]]}, 0.01, "tustin")
    assert rep2["closed_loop"] is None and rep2["controller_stable"] is False
    assert rep2["code"]["prefix"] == "hilstab_ctrl" and len(rep2["poles"]) == 1
    rep3, _ = D.discretization_report({"A": [[-1.0]], "B": [[1.0]], "C": [[1.0]], "D": [[0.0]]}, 0.01, "prewarp", 5.0)
    assert rep3["controller_stable"] is True and rep3["prewarp_rad_s"] == 5.0 and rep3["method"] == "prewarp"


def test_discretization_report_notes() -> None:
    # unstable sampled loop (a long sample time with a strong gain)
    sys_ = StateSpace.from_arrays([[0.0, 1.0], [-1e4, -4.0]], [[0.0, 0.0], [1.0, 1.0]], [[0.0, 1.0], [1.0, 0.0]],
                                  None, ["u", "w"], ["v", "y_t"])
    rep, _ = D.discretization_report({"K": [[-300.0]], "inputs": ["v"], "outputs": ["u"]}, 1e-2, "zoh", model=sys_)
    cl = rep["closed_loop"]
    assert cl["stable"] is False and cl["b_max"] is None and cl["b_max_relative_change"] is None
    assert cl["note"].startswith("the sampled loop is unstable (largest |z| = ")
    assert "shorten the sample time" in cl["note"]
    # a channel never negative: the note says so, and the continuous loop has no limit either
    pos = StateSpace.from_arrays([[-1.0]], [[1.0, 1.0]], [[1.0], [1.0]], [[0.0, 0.0], [0.0, 3.0]], ["u", "w"],
                                 ["v", "y_t"])
    rep2, _ = D.discretization_report({"K": [[0.0]], "inputs": ["v"], "outputs": ["u"]}, 1e-2, "zoh", model=pos)
    cl2 = rep2["closed_loop"]
    assert cl2["note"] == "Re G_d is never negative: no chatter limit at this sample time"
    assert cl2["b_max"] is None and cl2["b_max_continuous"] is None and cl2["b_max_relative_change"] is None
    # an unstable continuous loop: its error is appended to the note
    rep3, _ = D.discretization_report({"K": [[300.0]], "inputs": ["v"], "outputs": ["u"]}, 1e-5, "zoh", model=sys_)
    cl3 = rep3["closed_loop"]
    assert "continuous loop: " in cl3["note"] and cl3["b_max_continuous"] is None
    assert cl3["note"].startswith("the sampled loop is unstable") and "; continuous loop: " in cl3["note"]


def test_defaults_and_integer_input() -> None:
    dc = discretize([[-1]], [[1]], [[1]], [[0]], 0.1)
    assert dc.method == "tustin" and dc.prewarp_rad_s is None
    np.testing.assert_allclose(dc.A, [[(1 - 0.05) / (1 + 0.05)]], rtol=1e-15)
    st = discretize(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[2]], 0.1)
    assert st.D.dtype == np.float64 and st.A.dtype == np.float64


def test_prewarp_below_one_rad_per_second() -> None:
    dc = discretize([[A_]], [[B_]], [[C_]], [[D_]], 0.01, "prewarp", 0.5)
    np.testing.assert_allclose(dc.frequency_response(0.5)[0, 0, 0], C_ * B_ / (0.5j - A_) + D_, rtol=1e-12)


def test_controller_a_named_in_its_refusal() -> None:
    with pytest.raises(DimensionMismatchError) as exc:
        D.continuous_controller({"A": [["x"]], "B": [[1.0]], "C": [[1.0]], "D": [[0.0]]})
    assert exc.value.field == "controller.A" and exc.value.detail.startswith("A must be a matrix")


def test_pole_list_damping_of_a_slow_pole() -> None:
    # s = ln(z) / T = -0.5: omega_n 0.5 (below 1), zeta 1
    p = D.pole_list(np.array([math.exp(-0.05) + 0j]), 0.1)[0]
    np.testing.assert_allclose(p["omega_n_rad_s"], 0.5, rtol=1e-12)
    np.testing.assert_allclose(p["zeta"], 1.0, rtol=1e-12)


# --------------------------------------------------------------------------- feedthrough and the report's cases

MODE_A = np.array([[0.0, 1.0], [-1e4, -4.0]])   # x'' + 4 x' + 1e4 x = u + w; v = x', y_t = x
MODE_B = np.array([[0.0, 0.0], [1.0, 1.0]])
MODE_C = np.array([[0.0, 1.0], [1.0, 0.0]])
#: [[Dyu, Dyw], [Dcu, Dcw]]: every feedthrough of the loop non-zero
MODE_D = np.array([[0.1, 0.3], [1e-6, -2e-5]])
#: a dynamic controller with feedthrough: k(s) = -600 / (s + 200) - 2
K_A, K_B, K_C, K_D = np.array([[-200.0]]), np.array([[1.0]]), np.array([[-600.0]]), np.array([[-2.0]])


def _mode(d: np.ndarray | None = None, w_name: str = "w") -> StateSpace:
    return StateSpace.from_arrays(MODE_A, MODE_B, MODE_C, d, ["u", w_name], ["v", "y_t"], {"length": "mm"})


def _lft_response(w: np.ndarray, d: np.ndarray, k: tuple[np.ndarray, ...]) -> np.ndarray:
    """The continuous closed-loop cutting channel formed by hand from the transfer functions.

    P(s) = C (sI - A)^-1 B + D of the plant, k(s) of the controller; u = k y and
    y = P_yu u + P_yw w give y_t = (P_cw + P_cu k P_yw / (1 - k P_yu)) w.
    """
    s = 1j * np.asarray(w, dtype=float)
    res = np.linalg.solve(s[:, None, None] * np.eye(2) - MODE_A, np.broadcast_to(MODE_B, (s.size, 2, 2)))
    P = np.einsum("ij,fjk->fik", MODE_C, res) + d
    kd = float(k[3][0, 0])
    kk = k[2][0, 0] * k[1][0, 0] / (s - k[0][0, 0]) + kd if k[0].size else np.full(s.size, kd, dtype=complex)
    return P[:, 1, 1] + P[:, 1, 0] * kk * P[:, 0, 1] / (1.0 - kk * P[:, 0, 0])


def _dense_min_re(d: np.ndarray, k: tuple[np.ndarray, ...]) -> float:
    w = np.linspace(1.0, 2000.0, 40001)
    re = _lft_response(w, d, k).real
    j = int(np.argmin(re))
    fine = np.linspace(w[max(j - 1, 0)], w[min(j + 1, w.size - 1)], 20001)
    return float(_lft_response(fine, d, k).real.min())


def test_continuous_b_max_with_every_feedthrough() -> None:
    k = (K_A, K_B, K_C, K_D)
    bc = D.continuous_b_max(_mode(MODE_D), *k, ["v"], ["u"])
    assert bc is not None
    np.testing.assert_allclose(bc, -1.0 / (2.0 * _dense_min_re(MODE_D, k)), rtol=1e-8)
    # each feedthrough alone changes the limit, and the construction follows it
    for i, j in ((0, 0), (0, 1), (1, 0), (1, 1)):
        d = MODE_D.copy()
        d[i, j] = 0.0
        want = -1.0 / (2.0 * _dense_min_re(d, k))
        assert abs(want / bc - 1.0) > 1e-5
        np.testing.assert_allclose(D.continuous_b_max(_mode(d), *k, ["v"], ["u"]), want, rtol=1e-8)
    # a static gain with feedthrough: u = -5 v
    st = (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[-5.0]]))
    np.testing.assert_allclose(D.continuous_b_max(_mode(MODE_D), *st, ["v"], ["u"]),
                               -1.0 / (2.0 * _dense_min_re(MODE_D, st)), rtol=1e-8)


def test_report_default_method_is_tustin() -> None:
    rep, dc = D.discretization_report({"A": [[A_]], "B": [[B_]], "C": [[C_]], "D": [[D_]]}, 0.01)
    assert rep["method"] == "tustin" and dc.method == "tustin"
    q = 1.0 / (1.0 - A_ * 0.01 / 2.0)
    np.testing.assert_allclose(dc.A, [[q * (1.0 + A_ * 0.01 / 2.0)]], rtol=1e-14)
    np.testing.assert_allclose(dc.D, [[D_ + C_ * q * B_ * 0.01 / 2.0]], rtol=1e-14)


CLOSED_KEYS = {"delay_samples", "stable", "spectral_radius", "poles", "output", "input", "b_max", "b_max_unit",
               "chatter_frequency_rad_s", "nyquist_rad_s", "b_max_continuous", "b_max_relative_change", "note"}


def test_report_unstable_loop_has_every_key() -> None:
    rep, _ = D.discretization_report({"K": [[-300.0]], "inputs": ["v"], "outputs": ["u"]}, 1e-2, "zoh",
                                     model=_mode())
    cl = rep["closed_loop"]
    assert cl["stable"] is False
    assert set(cl) == CLOSED_KEYS
    assert cl["chatter_frequency_rad_s"] is None and cl["b_max"] is None


def test_report_dynamic_controller_with_feedthrough_and_a_named_cutting_input() -> None:
    # the continuous b_max of a dynamic controller, the cutting force named "f"
    ctrl = {"A": K_A.tolist(), "B": K_B.tolist(), "C": K_C.tolist(), "D": K_D.tolist(), "inputs": ["v"],
            "outputs": ["u"]}
    rep, _ = D.discretization_report(ctrl, 1e-4, "tustin", model=_mode(MODE_D, "f"), cutting_input="f")
    cl = rep["closed_loop"]
    assert cl["input"] == "f" and cl["stable"] is True and set(cl) == CLOSED_KEYS
    np.testing.assert_allclose(cl["b_max_continuous"], -1.0 / (2.0 * _dense_min_re(MODE_D, (K_A, K_B, K_C, K_D))),
                               rtol=1e-8)
    # sampled fast, the sampled limit is close to it (error of order T)
    assert abs(cl["b_max"] / cl["b_max_continuous"] - 1.0) < 0.05
    np.testing.assert_allclose(cl["b_max_relative_change"], cl["b_max"] / cl["b_max_continuous"] - 1.0, rtol=1e-12)


def test_report_without_delay() -> None:
    # x' = -P x + u + 2 w, u = K y at once: the single pole phi + gam K (the zero-order hold in closed form)
    T, K = 0.01, -20.0
    rep, _ = D.discretization_report({"K": [[K]], "inputs": ["y"], "outputs": ["u"]}, T, "zoh", model=_plant(),
                                     delay_samples=0)
    cl = rep["closed_loop"]
    phi = math.exp(-P_ * T)
    z = phi + (1.0 - phi) / P_ * K
    assert cl["delay_samples"] == 0 and len(cl["poles"]) == 1
    np.testing.assert_allclose(cl["poles"][0]["real"], z, rtol=1e-13)
    np.testing.assert_allclose(cl["spectral_radius"], abs(z), rtol=1e-13)


def test_report_note_when_only_the_continuous_loop_fails() -> None:
    # u = +8 v: the continuous loop has damping 4 - 8 < 0 (poles 2 +- j 99.98, unstable); sampled at T = 0.02 the
    # hold and the delay turn the feedback's phase round and the sampled loop is stable with a limit
    lam = np.roots([1.0, 4.0 - 8.0, 1e4])
    assert np.all(lam.real > 0)
    rep, _ = D.discretization_report({"K": [[8.0]], "inputs": ["v"], "outputs": ["u"]}, 0.02, "zoh", model=_mode())
    cl = rep["closed_loop"]
    assert cl["stable"] is True and cl["b_max"] is not None and cl["b_max"] > 0
    assert cl["b_max_continuous"] is None and cl["b_max_relative_change"] is None
    assert cl["note"].startswith("continuous loop: ") and "; " not in cl["note"][:20]


@pytest.mark.parametrize("method", ["zoh", "tustin"])
def test_report_integrator_is_not_stable(method: str) -> None:
    # k(s) = 1/s: the pole s = 0 maps to z = 1 exactly (e^0; (1 + 0)/(1 - 0)): not asymptotically stable
    rep, dc = D.discretization_report({"A": [[0.0]], "B": [[1.0]], "C": [[1.0]], "D": [[0.0]]}, 0.01, method)
    assert dc.A[0, 0] == 1.0
    assert rep["controller_stable"] is False


# --------------------------------------------------------------------------- ties in the pole order, the refusals' texts

# five conjugate pairs at T = 0.1: |ln z| = |s| T ties exactly within each pair
S_PAIRS = [-1 + 2j, -0.5 + 1j, -3 + 0.5j, -2 + 4j, -0.2 + 0.1j]


def test_pole_order_keeps_ties_in_input_order() -> None:
    # sorted by |ln z| with a stable sort: each pair stays as given (+imag first); Python's sorted is stable
    T = 0.1
    z = np.exp(np.array([p for s in S_PAIRS for p in (s, s.conjugate())]) * T)
    want = sorted(z, key=lambda p: abs(np.log(p)))
    out = D.pole_list(z, T)
    assert [complex(p["real"], p["imag"]) for p in out] == [complex(float(p.real), float(p.imag)) for p in want]
    assert [p["imag"] > 0 for p in out] == [True, False] * 5
    # the controller's poles: a block-diagonal Ad with the same pairs, ordered likewise from the eigenvalues
    A = np.zeros((10, 10))
    for k, s in enumerate(S_PAIRS):
        p = np.exp(s * T)
        A[2 * k:2 * k + 2, 2 * k:2 * k + 2] = [[p.real, p.imag], [-p.imag, p.real]]
    dc = DiscreteController(A, np.ones((10, 1)), np.ones((1, 10)), np.zeros((1, 1)), T, "tustin", None, ("y",),
                            ("u",))
    ev = np.linalg.eigvals(A)
    np.testing.assert_array_equal(dc.poles(), np.array(sorted(ev, key=lambda p: abs(np.log(p)))))


@pytest.mark.parametrize("name,a,b,c,d,T", [
    # Q = 1/(1 + 50): Bd = Q 1e308 100 = 1.96e308 overflows, Ad = -49/51 does not
    ("B", -1.0, 1e308, 1.0, 0.0, 100.0),
    # Q = 1/(1 - 1/2) = 2: Cd = 2e308 overflows, Ad = 3 and Bd = 2 do not
    ("C", 1.0, 1.0, 1e308, 0.0, 1.0),
    # A = 0: Ad = 1, Bd = Cd = 1e154, Dd = 1.5e308 + 1e308 / 2 overflows
    ("D", 0.0, 1e154, 1e154, 1.5e308, 1.0),
])
def test_overflow_names_the_matrix(name: str, a: float, b: float, c: float, d: float, T: float) -> None:
    with pytest.raises(NonFiniteError) as exc, np.errstate(all="ignore"):
        discretize([[a]], [[b]], [[c]], [[d]], T, "tustin")
    assert exc.value.field == "sample_time_s"
    assert exc.value.detail == f"the discrete {name} overflows at sample_time_s = {T:g}"


def test_refusal_texts_in_full() -> None:
    with pytest.raises(DimensionMismatchError) as e1:
        D.continuous_controller({"A": [[1.0, 0.0]], "B": [[1.0]], "C": [[1.0]], "D": [[1.0]]})
    assert e1.value.detail == "A must be square"
    with pytest.raises(NonFiniteError) as e2:
        discretize([[A_]], [[B_]], [[C_]], [[D_]], float("nan"))
    assert e2.value.detail == "sample_time_s must be a finite number of seconds"
    with pytest.raises(InvalidParameterError) as e3:
        discretize([[A_]], [[B_]], [[C_]], [[D_]], 0.01, "prewarp")
    assert e3.value.detail == "the prewarp method needs prewarp_rad_s"
    g = _gain(-1.0, 0.01)
    with pytest.raises(InvalidParameterError) as e4:
        D.sampled_loop(_plant(), g, delay_samples=-1)
    assert e4.value.detail == "delay_samples must be 0 or 1"
    with pytest.raises(InvalidParameterError) as e5:
        D.sampled_loop(_plant(), g, cutting_input="u")
    assert e5.value.detail == "the cutting input cannot also be the control"
    sys2 = StateSpace.from_arrays([[-P_]], [[1.0, 2.0]], [[1.0], [1.0]], [[0.5, 0.0], [0.0, 0.0]], ["u", "w"],
                                  ["y", "y_t"])
    with pytest.raises(InvalidParameterError) as e6:
        D.sampled_loop(sys2, _gain(2.0, 0.01), delay_samples=0)
    assert e6.value.detail == "the loop without delay is ill-posed (I - Dd Dyu singular)"


@pytest.mark.parametrize("alpha", [1e12, 1e-12])
def test_sampled_b_max_of_a_very_compliant_or_very_stiff_channel(alpha: float) -> None:
    # y_t scaled by alpha (another length unit, or a much more compliant or stiffer structure): G_d -> alpha G_d,
    # so b_max -> b_max / alpha; the noise floor and the modal/direct check are relative to max |G_d|
    def loop_of(a: float) -> D.SampledLoop:
        sys_ = StateSpace.from_arrays([[0.0, 1.0], [-1e4, -4.0]], [[0.0, 0.0], [1.0, 1.0]], [[0.0, 1.0], [a, 0.0]],
                                      None, ["u", "w"], ["v", "y_t"])
        dc = discretize(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[-5.0]], 1e-3, "zoh", None, ["v"],
                        ["u"])
        return D.sampled_loop(sys_, dc)

    b1, w1 = _dense_b_max(loop_of(1.0))
    sb = D.sampled_b_max(loop_of(alpha))
    np.testing.assert_allclose(sb.b_max * alpha, b1, rtol=1e-7)
    np.testing.assert_allclose(sb.chatter_frequency_rad_s, w1, rtol=1e-4)


def test_sampled_b_max_of_a_pure_one_sample_delay() -> None:
    # a deadbeat loop (its only pole at z = 0) with G_d(z) = 1/z: Re G_d = cos(omega T) >= -1, reached at
    # Nyquist, so b_max = 1/2 there
    T = 0.01
    loop = D.SampledLoop(np.zeros((1, 1)), np.ones((1, 1)), np.ones((1, 1)), np.zeros((1, 1)), T,
                         np.zeros(1, dtype=complex), 0.0, 1, {}, "y_t", "w")
    sb = D.sampled_b_max(loop)
    np.testing.assert_allclose(sb.b_max, 0.5, rtol=1e-12)
    np.testing.assert_allclose(sb.chatter_frequency_rad_s, math.pi / T, rtol=1e-6)
    assert sb.chatter_frequency_rad_s <= sb.nyquist_rad_s

