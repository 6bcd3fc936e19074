"""The approval checks' mode lookup on block-diagonal models whose poles are set by hand
(issue 18: mutation testing found the pole selection's bound, the order and the
refusals' fields unpinned)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from app.engine.approval.modes import find_mode, oscillatory_poles
from app.engine.core.errors import InvalidParameterError
from app.engine.core.statespace import StateSpace


def pair(sigma: float, omega: float) -> np.ndarray:
    """The real 2x2 block with eigenvalues sigma +- j omega."""
    return np.array([[sigma, omega], [-omega, sigma]])


def model(*blocks: np.ndarray, outputs: dict[str, list[float]] | None = None) -> StateSpace:
    A = scipy.linalg.block_diag(*blocks)
    n = A.shape[0]
    outputs = outputs or {"y": [1.0] * n}
    return StateSpace.from_arrays(A, np.ones((n, 1)), np.array(list(outputs.values())), None,
                                  ["w"], list(outputs))


def test_oscillatory_poles_are_the_upper_half_sorted_by_modulus() -> None:
    sys = model(pair(-3.0, 40.0), np.array([[-7.0]]), pair(-1.0, 10.0), pair(-2.0, 25.0))
    got = oscillatory_poles(sys)
    np.testing.assert_allclose(got, [-1 + 10j, -2 + 25j, -3 + 40j], rtol=1e-12)


def test_the_imaginary_part_bound_is_relative_to_the_largest_pole_but_at_least_one() -> None:
    # |p| max 10: the bound is 1e-8; a pair at 5e-9 is not oscillatory, one at 2e-8 is
    sys = model(pair(-1.0, 10.0), pair(-0.5, 5e-9), pair(-0.25, 2e-8))
    np.testing.assert_allclose(np.sort(oscillatory_poles(sys).imag), [2e-8, 10.0], rtol=1e-6)
    # every |p| below 1: the bound is 1e-9 (the scale never below 1), so 1.5e-9 counts
    sys = model(pair(-0.2, 0.5), pair(-0.1, 1.5e-9))
    np.testing.assert_allclose(np.sort(oscillatory_poles(sys).imag), [1.5e-9, 0.5], rtol=1e-6)


def test_by_frequency_within_the_default_five_percent() -> None:
    sys = model(pair(-1.0, 100.0))
    m = find_mode(sys, omega_rad_s=104.0)
    assert m.pole == pytest.approx(-1 + 100j) and m.omega_n_rad_s == pytest.approx(np.hypot(1, 100))
    assert m.zeta == pytest.approx(1 / np.hypot(1, 100))
    assert "104" in m.rule and "0.05" in m.rule
    with pytest.raises(InvalidParameterError) as err:
        find_mode(sys, omega_rad_s=110.0)
    assert err.value.field == "omega_rad_s"
    assert find_mode(sys, omega_rad_s=110.0, tolerance=0.2).pole == pytest.approx(-1 + 100j)
    with pytest.raises(InvalidParameterError) as err:
        find_mode(model(np.array([[-1.0]])), omega_rad_s=1.0)
    assert err.value.field == "omega_rad_s"
    with pytest.raises(InvalidParameterError) as err:
        find_mode(sys)
    assert err.value.field == "mode"


@pytest.mark.parametrize("index", [0, 3, True, "1", 1.0])
def test_a_stored_index_the_model_does_not_have_is_refused(index: object) -> None:
    sys = model(pair(-1.0, 10.0), pair(-2.0, 25.0), outputs={"y_t": [1, 0, 0, 0], "y_a": [0, 0, 1, 0]})
    with pytest.raises(InvalidParameterError) as err:
        find_mode(sys, "tool", meta={"tool_mode_index": index})
    assert err.value.field == "mode"


def test_a_stored_index_names_the_mode() -> None:
    sys = model(pair(-1.0, 10.0), pair(-2.0, 25.0), outputs={"y_t": [1, 0, 0, 0], "y_a": [0, 0, 1, 0]})
    m = find_mode(sys, "tool", meta={"tool_mode_index": 2})
    assert m.pole == pytest.approx(-2 + 25j) and "tool_mode_index = 2" in m.rule


def test_by_participation_and_without_the_outputs_to_name_by() -> None:
    # mode 1 (10 rad/s) drives only y_t, mode 2 (25 rad/s) only y_a
    sys = model(pair(-1.0, 10.0), pair(-2.0, 25.0), outputs={"y_t": [1, 0, 0, 0], "y_a": [0, 0, 1, 0]})
    tool = find_mode(sys, "tool")
    assert tool.pole == pytest.approx(-1 + 10j) and "tool" in tool.rule
    assert find_mode(sys, "pitching").pole == pytest.approx(-2 + 25j)
    with pytest.raises(InvalidParameterError) as err:
        find_mode(model(pair(-1.0, 10.0)), "tool")
    assert err.value.field == "mode"
