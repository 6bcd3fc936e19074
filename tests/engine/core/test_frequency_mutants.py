"""Frequency-response behaviours found unpinned by mutation testing (issue 18, docs/testing.md):
channel selection, refusals with their messages and fields, the response's JSON shape, and
which frequency a non-finite response is reported at. Responses are checked against the
closed form of one two-input, two-output mode.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.core.errors import InvalidParameterError, NonFiniteError
from app.engine.core.frequency import frequency_grid, frequency_response, response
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
    with pytest.raises(NonFiniteError, match="^omega_rad_s entries must be finite$"):
        frequency_response(two_by_two(), [np.nan])
    with pytest.raises(InvalidParameterError, match="^omega_rad_s must be a list of numbers$"):
        frequency_response(two_by_two(), [[1.0, 2.0]])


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
