"""StateSpace: validation, selection, similarity transforms, poles, dict round trip."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.engine.core.errors import (
    DimensionMismatchError,
    InvalidParameterError,
    NonFiniteError,
    UnknownChannelError,
)
from app.engine.core.frequency import direct_response
from app.engine.core.statespace import (
    StateSpace,
    natural_frequency_damping,
    pole_table,
    sort_poles,
    validate_units,
)


def two_mass() -> StateSpace:
    A = [[0, 0, 1, 0], [0, 0, 0, 1], [-200.0, 100.0, -0.2, 0.1], [100.0, -100.0, 0.1, -0.1]]
    B = [[0, 0], [0, 0], [1.0, 0], [0, 1.0]]
    C = [[1.0, 0, 0, 0], [0, 1.0, 0, 0]]
    return StateSpace.from_arrays(A, B, C, None, ["u", "w"], ["y_a", "y_t"], {"length": "mm"})


def test_defaults_fill_D_names_and_units() -> None:
    sys = StateSpace.from_arrays([[-1.0]], [[1.0, 2.0]], [[3.0]])
    assert sys.D.shape == (1, 2) and not sys.D.any()
    assert sys.inputs == ("u1", "u2") and sys.outputs == ("y1",)
    assert sys.units == {"length": "m", "force": "N", "time": "s"}
    assert sys.n_states == 1 and sys.states is None


def test_matrices_are_read_only_float64() -> None:
    sys = two_mass()
    assert sys.A.dtype == np.float64
    with pytest.raises(ValueError):
        sys.A[0, 0] = 1.0


@pytest.mark.parametrize("kwargs,error,field", [
    ({"A": [[1.0, 2.0]]}, DimensionMismatchError, "A"),
    ({"A": [[1.0, 2.0], [3.0]]}, DimensionMismatchError, "A"),
    ({"A": []}, DimensionMismatchError, "A"),
    ({"A": [[[1.0]]]}, DimensionMismatchError, "A"),
    ({"B": [[1.0], [1.0], [1.0]]}, DimensionMismatchError, "B"),
    ({"C": [[1.0, 0.0, 0.0]]}, DimensionMismatchError, "C"),
    ({"D": [[0.0, 0.0]]}, DimensionMismatchError, "D"),
    ({"A": [[float("nan"), 0.0], [0.0, -1.0]]}, NonFiniteError, "A"),
    ({"B": [[float("inf")], [0.0]]}, NonFiniteError, "B"),
    ({"A": [["a", 0.0], [0.0, -1.0]]}, DimensionMismatchError, "A"),
    ({"inputs": ["u", "u"], "B": [[1.0, 0.0], [0.0, 1.0]]}, InvalidParameterError, "inputs"),
    ({"outputs": ["y", "z"]}, DimensionMismatchError, "outputs"),
    ({"outputs": [""]}, InvalidParameterError, "outputs"),
    ({"states": ["a"]}, DimensionMismatchError, "states"),
    ({"units": {"length": "ft"}}, InvalidParameterError, "units.length"),
])
def test_invalid_models_name_the_field(kwargs, error, field) -> None:
    base = {"A": [[0.0, 1.0], [-1.0, -1.0]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]]}
    base.update(kwargs)
    with pytest.raises(error) as exc:
        StateSpace.from_arrays(**base)
    assert exc.value.field == field
    assert exc.value.detail


def test_validate_units() -> None:
    assert validate_units({"length": "mm"}) == {"length": "mm", "force": "N", "time": "s"}
    with pytest.raises(InvalidParameterError) as exc:
        validate_units({"speed": "m/s"})
    assert exc.value.field == "units.speed"


def test_select_keeps_the_named_channels() -> None:
    sys = two_mass()
    sub = sys.select(["y_t"], ["w"])
    assert sub.inputs == ("w",) and sub.outputs == ("y_t",)
    np.testing.assert_array_equal(sub.B[:, 0], sys.B[:, 1])
    np.testing.assert_array_equal(sub.C[0], sys.C[1])
    with pytest.raises(UnknownChannelError, match="y_a"):
        sys.select(["nope"])
    with pytest.raises(UnknownChannelError):
        sys.select(None, ["nope"])


@settings(max_examples=30, deadline=None)
@given(st.integers(min_value=0, max_value=10_000), st.floats(min_value=0.5, max_value=2000.0))
def test_similarity_transform_preserves_the_transfer_function(seed: int, omega: float) -> None:
    """G(s) = C (sI - A)^-1 B + D is invariant under x_new = T x (section 5.4.1)."""
    rng = np.random.default_rng(seed)
    sys = two_mass()
    T = np.eye(4) + 0.3 * rng.standard_normal((4, 4))
    if np.linalg.cond(T) > 1e6:
        return
    new = sys.transform(T)
    s = 1j * omega
    np.testing.assert_allclose(direct_response(new, s), direct_response(sys, s), rtol=1e-8, atol=1e-14)
    np.testing.assert_allclose(np.sort_complex(new.poles()), np.sort_complex(sys.poles()), rtol=1e-8)


def test_poles_are_sorted_by_natural_frequency() -> None:
    p = sort_poles([-1 + 10j, -3.0, -1 - 10j, -0.1 + 1j, -0.1 - 1j])
    assert np.all(np.diff(np.abs(p)) >= 0)
    assert p[0].imag < 0 and p[1].imag > 0


def test_natural_frequency_and_damping_of_a_pair() -> None:
    wn, zeta = 546.0, 0.0145
    pole = complex(-zeta * wn, wn * np.sqrt(1 - zeta**2))
    w, z = natural_frequency_damping([pole, 0.0])
    np.testing.assert_allclose(w, [wn, 0.0], rtol=1e-14)
    np.testing.assert_allclose(z, [zeta, 1.0], rtol=1e-12)
    rows = pole_table([pole, pole.conjugate()])
    assert rows[0]["imag"] < 0 and rows[1]["imag"] > 0
    np.testing.assert_allclose(rows[1]["zeta"], zeta, rtol=1e-12)


def test_dict_round_trip_is_exact() -> None:
    sys = two_mass()
    back = StateSpace.from_dict(sys.to_dict())
    for name in "ABCD":
        assert getattr(back, name).tobytes() == getattr(sys, name).tobytes()
    assert back.inputs == sys.inputs and back.units == sys.units
    with pytest.raises(DimensionMismatchError) as exc:
        StateSpace.from_dict({"A": [[1.0]], "B": [[1.0]]})
    assert exc.value.field == "C"


def test_to_control_gives_the_same_system() -> None:
    import control

    sys = two_mass()
    ctrl = sys.to_control()
    g = np.asarray(control.evalfr(ctrl, 50j))
    np.testing.assert_allclose(g, direct_response(sys, 50j), rtol=1e-10)


def test_is_stable() -> None:
    assert two_mass().is_stable()
    assert not StateSpace.from_arrays([[0.1]], [[1.0]], [[1.0]]).is_stable()


def test_empty_D_is_a_dimension_error_not_a_crash() -> None:
    with pytest.raises(DimensionMismatchError) as exc:
        StateSpace.from_arrays([[-1.0]], [[1.0]], [[1.0]], [])
    assert exc.value.field == "D"
