"""Frequency-response behaviours found unpinned by mutation testing (issue 18, docs/testing.md):
channel selection, refusals with their messages and fields, the response's JSON shape, and
which frequency a non-finite response is reported at. Responses are checked against the
closed form of one two-input, two-output mode.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

import app.engine.core.frequency as fr
from app.engine.core.errors import InvalidParameterError, NonFiniteError
from app.engine.core.frequency import (
    FrequencyEvaluator,
    balanced,
    evaluator,
    frequency_grid,
    frequency_response,
    response,
)
from app.engine.core.statespace import StateSpace

W = np.array([1.0, 99.0, 100.0, 400.0])


def two_by_two() -> StateSpace:
    """x'' + 2 x' + 1e4 x = 3 u1 - 2 u2; y1 = x, y2 = x'."""
    return StateSpace.from_arrays([[0.0, 1.0], [-1e4, -2.0]], [[0.0, 0.0], [3.0, -2.0]], [[1.0, 0.0], [0.0, 1.0]],
                                  inputs=["u1", "u2"], outputs=["y1", "y2"])


def closed_form() -> np.ndarray:
    s = 1j * W
    x = 1.0 / (s**2 + 2 * s + 1e4)
    return np.array([[3 * x, -2 * x], [3 * s * x, -2 * s * x]])


@pytest.mark.parametrize(("outputs", "inputs", "rows", "cols"), [
    (None, None, [0, 1], [0, 1]),
    (["y2"], None, [1], [0, 1]),
    (None, ["u2"], [0, 1], [1]),
    (["y2", "y1"], ["u2"], [1, 0], [1]),
])
def test_channel_selection(outputs, inputs, rows, cols) -> None:  # noqa: ANN001
    ref = closed_form()[np.ix_(rows, cols)]
    np.testing.assert_allclose(frequency_response(two_by_two(), W, outputs, inputs), ref, rtol=1e-10)
    r = response(two_by_two(), W, outputs, inputs)
    np.testing.assert_allclose(r.response, ref, rtol=1e-10)
    assert list(r.outputs) == [["y1", "y2"][k] for k in rows]
    assert list(r.inputs) == [["u1", "u2"][k] for k in cols]


def test_frequency_response_refuses_negative_and_non_finite_frequencies() -> None:
    with pytest.raises(InvalidParameterError, match="^omega_rad_s entries must be >= 0$") as exc:
        frequency_response(two_by_two(), [1.0, -2.0])
    assert exc.value.field == "omega_rad_s"
    with pytest.raises(NonFiniteError, match="^omega_rad_s entries must be finite$") as exc:
        frequency_response(two_by_two(), [np.nan])
    assert exc.value.field == "omega_rad_s"
    with pytest.raises(InvalidParameterError, match="^omega_rad_s must be a list of numbers$") as exc:
        frequency_response(two_by_two(), [[1.0, 2.0]])
    assert exc.value.field == "omega_rad_s"


def test_two_point_log_grid_ends_exactly_at_omega_max() -> None:
    assert 10 ** np.log10(700.7) != 700.7  # so the end must be set, not computed
    assert frequency_grid(1.0, 700.7, 2).tolist() == [1.0, 700.7]


def many_modes() -> tuple[StateSpace, np.ndarray, np.ndarray, np.ndarray]:
    """100 decoupled modes (200 states): G = sum_k r_k / (s^2 + 2 zeta_k w_k s + w_k^2)."""
    wk = np.linspace(10.0, 1000.0, 100)
    zk = np.full(100, 0.02)
    rk = np.linspace(1.0, 2.0, 100)
    A = np.zeros((200, 200))
    B = np.zeros((200, 1))
    C = np.zeros((1, 200))
    for k in range(100):
        A[2 * k, 2 * k + 1] = 1.0
        A[2 * k + 1, 2 * k], A[2 * k + 1, 2 * k + 1] = -wk[k] ** 2, -2 * zk[k] * wk[k]
        B[2 * k + 1, 0], C[0, 2 * k] = rk[k], 1.0
    return StateSpace.from_arrays(A, B, C), wk, zk, rk


def test_long_frequency_lists_are_evaluated_in_chunks_without_loss() -> None:
    """200 states: the modal path works through 2e6 / 200 = 10^4 frequencies at a time, so
    25,001 frequencies take three chunks, the last one short."""
    sys, wk, zk, rk = many_modes()
    ev = evaluator(sys, "modal")
    w = np.linspace(0.0, 1200.0, 25_001)
    got = ev.at(w)[0, 0]
    s = 1j * w[:, None]
    ref = np.sum(rk / (s**2 + 2 * zk * wk * s + wk**2), axis=1)
    np.testing.assert_allclose(got, ref, rtol=1e-8)


def near_defective() -> StateSpace:
    # A = [[-1, 1], [0, -1 - 1e-9]]: cond(V) ~ 2e9, beyond the modal cut-off
    return StateSpace.from_arrays([[-1.0, 1.0], [0.0, -1.0 - 1e-9]], [[0.0], [1.0]], [[1.0, 0.0]])


def test_forced_modal_path_is_kept_even_when_ill_conditioned() -> None:
    """method="modal" forces the modal form (no conditioning cut-off, no spot check)."""
    ev = evaluator(near_defective(), "modal")
    assert ev.method == "modal" and ev.poles is not None and ev.poles.size == 2
    assert evaluator(near_defective()).method == "schur"
    assert evaluator(near_defective(), "schur").method == "schur"
    assert evaluator(two_by_two(), "modal").method == "modal"


def test_spot_check_is_relative_to_a_small_response() -> None:
    """A model in m/N has |G| ~ 1e-12: a modal form off by 1e-6 (relative) is still wrong."""
    base = two_by_two()
    sys = StateSpace.from_arrays(base.A, base.B * 1e-8, base.C * 1e-4, inputs=base.inputs, outputs=base.outputs)
    lam, V = np.linalg.eig(sys.A)
    right = np.linalg.solve(V, sys.B.astype(complex))
    good = FrequencyEvaluator("modal", sys.D, poles=lam, left=sys.C @ V, right=right)
    bad = FrequencyEvaluator("modal", sys.D, poles=lam, left=sys.C @ V * (1 + 1e-6), right=right)
    assert fr._modal_is_accurate(sys, good)
    assert not fr._modal_is_accurate(sys, bad)


def test_balanced_model_keeps_names_and_units_and_does_not_permute() -> None:
    # upper triangular (reducible): balancing with permutation would isolate the eigenvalues
    # and not scale at all; the engine scales without permuting
    A = np.array([[-1.0, 1e6, 0.0], [0.0, -2.0, 1e6], [0.0, 0.0, -3.0]])
    sys = StateSpace.from_arrays(A, [[0.0], [0.0], [1.0]], [[1.0, 0.0, 0.0]], inputs=["f"], outputs=["d"],
                                 units={"length": "mm", "force": "kN"})
    bal = balanced(sys)
    ref, (scale, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    assert not np.all(scale == 1.0)
    np.testing.assert_allclose(bal.A, ref, rtol=1e-15)
    assert bal.inputs == ("f",) and bal.outputs == ("d",)
    assert bal.units == sys.units


@pytest.mark.parametrize(("omega", "error", "message"), [
    ([], InvalidParameterError, "^omega_rad_s must be a non-empty list of numbers$"),
    ([[1.0]], InvalidParameterError, "^omega_rad_s must be a non-empty list of numbers$"),
    ([1.0, np.inf], NonFiniteError, "^omega_rad_s entries must be finite$"),
    ([-1.0], InvalidParameterError, "^omega_rad_s entries must be >= 0$"),
])
def test_response_refusal_messages(omega, error, message) -> None:  # noqa: ANN001
    with pytest.raises(error, match=message) as exc:
        response(two_by_two(), omega)
    assert exc.value.field == "omega_rad_s"


def test_non_finite_response_names_the_frequency_where_it_happens() -> None:
    # an integrator in one channel of two: G is infinite at omega = 0 only there
    sys = StateSpace.from_arrays([[0.0, 0.0], [0.0, -1.0]], [[1.0], [1.0]], [[0.0, 1.0], [1.0, 0.0]],
                                 inputs=["u"], outputs=["lag", "int"])
    with pytest.raises(InvalidParameterError, match=r"at omega = 0 rad/s") as exc:
        response(sys, [2.0, 5.0, 0.0, 7.0])
    assert exc.value.field == "omega_rad_s"


def test_response_json_shape() -> None:
    r = response(two_by_two(), W, ["y2"], ["u1"])
    d = r.to_dict()
    assert set(d) == {"omega_rad_s", "method", "channels"}
    assert d["omega_rad_s"] == W.tolist() and d["method"] == r.method
    (ch,) = d["channels"]
    assert set(ch) == {"output", "input", "real", "imag", "magnitude", "phase_deg"}
    assert (ch["output"], ch["input"]) == ("y2", "u1")
    g = closed_form()[1, 0]
    tiny = 1e-12 * float(np.abs(g).max())  # Re G is 0 at the resonance
    np.testing.assert_allclose(ch["real"], g.real, rtol=1e-9, atol=tiny)
    np.testing.assert_allclose(ch["imag"], g.imag, rtol=1e-9, atol=tiny)
    np.testing.assert_allclose(ch["magnitude"], np.abs(g), rtol=1e-9)
    np.testing.assert_allclose(ch["phase_deg"], np.degrees(np.angle(g)), rtol=1e-9, atol=1e-8)


@pytest.mark.parametrize(("args", "error", "field", "message"), [
    ((1.0, float("inf"), 3), NonFiniteError, "omega_max", "^omega_max must be finite$"),
    ((float("nan"), 2.0, 3), NonFiniteError, "omega_min", "^omega_min must be finite$"),
    ((1.0, 2.0, 0), InvalidParameterError, "points", "^points must be at least 1$"),
    ((0.0, 2.0, 3), InvalidParameterError, "omega_min", "^omega_min must be > 0 for log spacing$"),
    ((3.0, 3.0, 2), InvalidParameterError, "omega_max", "^omega_max must be greater than omega_min$"),
    ((3.0, 2.0, 1), InvalidParameterError, "omega_max", "^omega_max must be greater than omega_min$"),
])
def test_frequency_grid_refusals(args, error, field, message) -> None:  # noqa: ANN001
    with pytest.raises(error, match=message) as exc:
        frequency_grid(*args)
    assert exc.value.field == field


def test_frequency_grid_spacing_refusal_names_the_value() -> None:
    with pytest.raises(InvalidParameterError, match=r"^spacing must be 'log' or 'linear', not 'cubic'$") as exc:
        frequency_grid(1.0, 2.0, 3, "cubic")  # type: ignore[arg-type]
    assert exc.value.field == "spacing"


@pytest.mark.parametrize("spacing", ["log", "linear"])
def test_one_point_grid_is_omega_min_on_either_spacing(spacing: str) -> None:
    """The documented convention (numpy's linspace/logspace): one point is omega_min."""
    assert frequency_grid(2.0, 7.0, 1, spacing).tolist() == [2.0]  # type: ignore[arg-type]
    assert frequency_grid(2.0, 2.0, 1, spacing).tolist() == [2.0]  # type: ignore[arg-type]


def test_linear_grid_ends_and_refusal() -> None:
    grid = frequency_grid(0.3, 1.7, 8, "linear")
    np.testing.assert_allclose(np.diff(grid), 0.2, rtol=1e-12)
    assert grid[0] == 0.3 and grid[-1] == 1.7
    assert frequency_grid(0.0, 2.0, 3, "linear").tolist() == [0.0, 1.0, 2.0]
    with pytest.raises(InvalidParameterError, match="^omega_min must be >= 0$") as exc:
        frequency_grid(-1.0, 2.0, 3, "linear")
    assert exc.value.field == "omega_min"
