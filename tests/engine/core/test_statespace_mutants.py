"""StateSpace validation, sub-models, transforms, poles and units against hand values (mutation tests)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.engine.core.errors import (
    DimensionMismatchError,
    InvalidParameterError,
    NonFiniteError,
    UnknownChannelError,
)
from app.engine.core.statespace import (
    StateSpace,
    natural_frequency_damping,
    pole_report,
    pole_table,
    response_unit_factor,
    sort_poles,
    validate_units,
)

A = [[0.0, 1.0], [-4.0, -0.4]]
B = [[0.0, 1.0], [1.0, 0.5]]
C = [[1.0, 0.0], [0.0, 2.0], [3.0, 1.0]]


def test_defaults() -> None:
    s = StateSpace.from_arrays(A, B, C)
    assert s.inputs == ("u1", "u2") and s.outputs == ("y1", "y2", "y3") and s.states is None
    np.testing.assert_array_equal(s.D, np.zeros((3, 2)))
    assert s.units == {"length": "m", "force": "N", "time": "s"} and s.n_states == 2 and type(s.n_states) is int
    for M in (s.A, s.B, s.C, s.D):
        assert M.dtype == np.float64 and not M.flags.writeable
    assert StateSpace(s.A, s.B, s.C, s.D, s.inputs, s.outputs).units == {"length": "m", "force": "N", "time": "s"}


@pytest.mark.parametrize("kw,err,field", [
    ({"A": [[1.0, 2.0], [3.0]]}, DimensionMismatchError, "A"),
    ({"A": [["a", "b"], ["c", "d"]]}, DimensionMismatchError, "A"),
    ({"A": [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]}, DimensionMismatchError, "A"),
    ({"A": [1.0, 2.0]}, DimensionMismatchError, "A"),
    ({"A": [[[1.0]]]}, DimensionMismatchError, "A"),
    ({"A": []}, DimensionMismatchError, "A"),
    ({"A": [[0.0, math.nan], [0.0, 0.0]]}, NonFiniteError, "A"),
    ({"B": [[1.0], [2.0], [3.0]]}, DimensionMismatchError, "B"),
    ({"B": []}, DimensionMismatchError, "B"),
    ({"B": [[], []]}, DimensionMismatchError, "B"),
    ({"B": [[1.0, math.inf], [0.0, 0.0]]}, NonFiniteError, "B"),
    ({"C": [[1.0, 0.0, 0.0]]}, DimensionMismatchError, "C"),
    ({"C": []}, DimensionMismatchError, "C"),
    ({"D": [[0.0, 0.0]]}, DimensionMismatchError, "D"),
    ({"D": [[0.0], [0.0], [0.0]]}, DimensionMismatchError, "D"),
    ({"D": []}, DimensionMismatchError, "D"),
    ({"inputs": ["a"]}, DimensionMismatchError, "inputs"),
    ({"inputs": ["a", " "]}, InvalidParameterError, "inputs"),
    ({"inputs": ["a", "a"]}, InvalidParameterError, "inputs"),
    ({"outputs": ["a", "b"]}, DimensionMismatchError, "outputs"),
    ({"outputs": ["a", "b", "a"]}, InvalidParameterError, "outputs"),
    ({"states": ["x"]}, DimensionMismatchError, "states"),
    ({"states": ["x", "x"]}, InvalidParameterError, "states"),
    ({"units": {"length": "yd"}}, InvalidParameterError, "units.length"),
])
def test_refusals_name_the_field(kw: dict, err: type, field: str) -> None:
    args = {"A": A, "B": B, "C": C}
    args.update(kw)
    with pytest.raises(err) as exc:
        StateSpace.from_arrays(**args)
    assert exc.value.field == field, (exc.value.field, exc.value.detail)


def test_refusal_messages_name_the_shapes_and_the_entry() -> None:
    with pytest.raises(NonFiniteError) as exc:
        StateSpace.from_arrays([[0.0, 1.0], [math.inf, 0.0]], B, C)
    assert "A[1][0]" in exc.value.detail and "inf" in exc.value.detail
    with pytest.raises(DimensionMismatchError) as exc2:
        StateSpace.from_arrays([[1.0, 2.0], [3.0]], B, C)
    assert "[1, 2]" in exc2.value.detail
    with pytest.raises(DimensionMismatchError) as exc2:
        StateSpace.from_arrays(A, B, C, [[0.0, 0.0]])
    assert "1x2" in exc2.value.detail and "3x2" in exc2.value.detail
    with pytest.raises(DimensionMismatchError) as exc2:
        StateSpace.from_arrays(A, B, C, [])
    assert "3x2" in exc2.value.detail
    with pytest.raises(InvalidParameterError) as exc3:
        StateSpace.from_arrays(A, B, C, inputs=["w", "w"])
    assert "'w'" in exc3.value.detail and "input " in exc3.value.detail
    with pytest.raises(DimensionMismatchError) as exc2:
        StateSpace.from_arrays(A, B, C, inputs=["w"])
    assert "1 inputs" in exc2.value.detail and "2 inputs" in exc2.value.detail


def test_names_are_strings_and_a_tuple_of_rows_is_a_matrix() -> None:
    s = StateSpace.from_arrays(tuple(tuple(r) for r in A), np.array(B), C, None, [1, 2], ["a", "b", "c"],
                               {"length": "mm"}, states=("p", "q"))
    assert s.inputs == ("1", "2") and s.states == ("p", "q") and s.units["length"] == "mm"
    s = StateSpace.from_arrays([[-1.0]], [[2.0]], [[3.0]], [[0.5]])
    assert s.D.tolist() == [[0.5]]


def test_indices_and_select() -> None:
    s = StateSpace.from_arrays(A, B, C, np.arange(6.0).reshape(3, 2), ["u", "w"], ["a", "b", "c"],
                               {"force": "kN"}, states=["p", "q"])
    assert s.input_index("w") == 1 and s.output_index("c") == 2
    with pytest.raises(UnknownChannelError) as exc:
        s.input_index("z")
    assert exc.value.field == "input" and "'z'" in exc.value.detail
    with pytest.raises(UnknownChannelError) as exc:
        s.output_index("z")
    assert exc.value.field == "output" and "'z'" in exc.value.detail
    sub = s.select(["c", "a"], ["w"])
    assert sub.inputs == ("w",) and sub.outputs == ("c", "a") and sub.states == ("p", "q")
    np.testing.assert_array_equal(sub.B, [[1.0], [0.5]])
    np.testing.assert_array_equal(sub.C, [[3.0, 1.0], [1.0, 0.0]])
    np.testing.assert_array_equal(sub.D, [[5.0], [1.0]])
    assert sub.units["force"] == "kN"
    allin = s.select(outputs=["b"])
    assert allin.inputs == ("u", "w")
    np.testing.assert_array_equal(allin.D, [[2.0, 3.0]])
    allout = s.select(inputs=["u"])
    assert allout.outputs == ("a", "b", "c")
    np.testing.assert_array_equal(allout.D, [[0.0], [2.0], [4.0]])


def test_transform_by_hand() -> None:
    s = StateSpace.from_arrays(A, B, C)
    T = np.array([[2.0, 0.0], [1.0, 1.0]])
    Ti = np.array([[0.5, 0.0], [-0.5, 1.0]])
    t = s.transform(T, ["r", "s"])
    np.testing.assert_allclose(t.A, T @ np.array(A) @ Ti, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(t.B, T @ np.array(B), rtol=1e-15)
    np.testing.assert_allclose(t.C, np.array(C) @ Ti, rtol=1e-15, atol=1e-15)
    assert t.states == ("r", "s") and s.transform(T).states is None


def test_poles_sorted_and_stability() -> None:
    # poles -1 +- 3j (|p| = sqrt 10), -2, -5
    A4 = np.diag([-5.0, -2.0, 0.0, 0.0])
    A4[2:, 2:] = [[-1.0, 3.0], [-3.0, -1.0]]
    s = StateSpace.from_arrays(A4, np.ones((4, 1)), np.ones((1, 4)))
    np.testing.assert_allclose(s.poles(), [-2.0, -1 - 3j, -1 + 3j, -5.0], rtol=1e-14)
    assert s.is_stable() is True
    assert StateSpace.from_arrays([[0.0]], [[1.0]], [[1.0]]).is_stable() is False
    assert StateSpace.from_arrays([[1e-300]], [[1.0]], [[1.0]]).is_stable() is False
    r = pole_report(s)
    assert r["n_states"] == 4 and r["stable"] is True and len(r["poles"]) == 4
    assert pole_report(StateSpace.from_arrays([[0.0]], [[1.0]], [[1.0]]))["stable"] is False


def test_sort_poles_ties_in_magnitude_by_imaginary_part() -> None:
    p = sort_poles([3j, -3j, 3.0, -1.0, 1.0 + 1e-14])
    np.testing.assert_array_equal(p, [-1.0, 1.0 + 1e-14, -3j, 3.0, 3j])
    assert p.dtype == np.complex128


def test_natural_frequency_and_damping_by_hand() -> None:
    wn, z = natural_frequency_damping([-3 + 4j, 0.0, 2.0, -1.0])
    np.testing.assert_allclose(wn, [5.0, 0.0, 2.0, 1.0], rtol=1e-15)
    np.testing.assert_allclose(z, [0.6, 1.0, -1.0, 1.0], rtol=1e-15)
    assert wn.dtype == np.float64 and z.dtype == np.float64


def test_pole_table() -> None:
    t = pole_table([-3 + 4j, -3 - 4j, -1.0])
    assert t == [{"real": -1.0, "imag": 0.0, "omega_n_rad_s": 1.0, "zeta": 1.0},
                 {"real": -3.0, "imag": -4.0, "omega_n_rad_s": 5.0, "zeta": pytest.approx(0.6, rel=1e-15)},
                 {"real": -3.0, "imag": 4.0, "omega_n_rad_s": 5.0, "zeta": pytest.approx(0.6, rel=1e-15)}]
    assert all(type(v) is float for row in t for v in row.values())


def test_dict_round_trip_and_refusals() -> None:
    s = StateSpace.from_arrays(A, B, C, None, ["u", "w"], ["a", "b", "c"], {"length": "um"}, ["p", "q"])
    d = s.to_dict()
    assert d["A"] == A and d["B"] == B and d["C"] == C and d["D"] == [[0.0, 0.0]] * 3
    assert d["inputs"] == ["u", "w"] and d["outputs"] == ["a", "b", "c"] and d["states"] == ["p", "q"]
    assert d["units"] == {"length": "um", "force": "N", "time": "s"}
    back = StateSpace.from_dict(d)
    assert back.states == ("p", "q") and back.units == s.units and back.inputs == s.inputs
    assert "states" not in StateSpace.from_arrays(A, B, C).to_dict()
    back = StateSpace.from_dict({"A": A, "B": B, "C": C, "D": [[1.0, 0.0]] * 3})
    assert back.D.tolist() == [[1.0, 0.0]] * 3 and back.inputs == ("u1", "u2")
    for key in "ABC":
        with pytest.raises(DimensionMismatchError) as exc:
            StateSpace.from_dict({k: v for k, v in {"A": A, "B": B, "C": C}.items() if k != key})
        assert exc.value.field == key


def test_to_control() -> None:
    s = StateSpace.from_arrays(A, B, C, np.ones((3, 2)), ["u", "w"], ["a", "b", "c"])
    c = s.to_control()
    np.testing.assert_array_equal(c.A, A) and np.testing.assert_array_equal(c.D, np.ones((3, 2)))
    assert c.input_labels == ["u", "w"] and c.output_labels == ["a", "b", "c"]


def test_validate_units() -> None:
    assert validate_units(None) == {"length": "m", "force": "N", "time": "s"}
    assert validate_units({"length": "um", "force": "kN", "time": "s"}) == {"length": "um", "force": "kN", "time": "s"}
    for bad, field in (({"mass": "kg"}, "units.mass"), ({"force": "lbf"}, "units.force"), ({"time": "ms"}, "units.time")):
        with pytest.raises(InvalidParameterError) as exc:
            validate_units(bad)
        assert exc.value.field == field
    with pytest.raises(InvalidParameterError) as exc:
        validate_units({"force": "lbf"})
    assert "'lbf'" in exc.value.detail and "kN" in exc.value.detail


@pytest.mark.parametrize("model,data,want", [
    ({"length": "mm"}, {"length": "m"}, 1e-3), ({"length": "m"}, {"length": "um"}, 1e6),
    ({"force": "kN"}, {"force": "N"}, 1e-3), ({"force": "N"}, {"force": "kN"}, 1e3),
    ({"length": "mm", "force": "kN"}, {"length": "um", "force": "N"}, 1.0),
    ({}, {}, 1.0), ({"length": "mm"}, {}, 1e-3), ({}, {"length": "mm"}, 1e3), ({}, {"force": "kN"}, 1e3),
    ({"force": "kN"}, {}, 1e-3),
])
def test_response_unit_factor_by_hand(model: dict, data: dict, want: float) -> None:
    assert response_unit_factor(model, data) == pytest.approx(want, rel=1e-15)


def test_transform_keeps_d_names_and_units() -> None:
    s = StateSpace.from_arrays(A, B, C, np.arange(6.0).reshape(3, 2), ["u", "w"], ["a", "b", "c"], {"length": "mm"})
    t = s.transform(np.array([[2.0, 0.0], [1.0, 1.0]]))
    np.testing.assert_array_equal(t.D, s.D)
    assert t.inputs == ("u", "w") and t.outputs == ("a", "b", "c") and t.units["length"] == "mm"


def test_from_dict_reads_the_outputs_and_names_the_missing_matrix() -> None:
    back = StateSpace.from_dict({"A": A, "B": B, "C": C, "outputs": ["p", "q", "r"]})
    assert back.outputs == ("p", "q", "r")
    with pytest.raises(DimensionMismatchError) as exc:
        StateSpace.from_dict({"A": A, "C": C})
    assert "B" in exc.value.detail


def test_damping_of_poles_slower_than_1_rad_s() -> None:
    wn, z = natural_frequency_damping([-0.3 + 0.4j, -0.3 - 0.4j])
    np.testing.assert_allclose(wn, [0.5, 0.5], rtol=1e-15)
    np.testing.assert_allclose(z, [0.6, 0.6], rtol=1e-15)


def test_sort_poles_rounds_the_modulus_to_12_digits() -> None:
    np.testing.assert_array_equal(sort_poles([1.2j, -1.4]), [1.2j, -1.4])
    np.testing.assert_array_equal(sort_poles([1.0 + 5e-13, -1.0]), [1.0 + 5e-13, -1.0])
    assert sort_poles([3.0, -1.0]).dtype == np.complex128


def test_messages_name_the_shapes_and_the_matrix() -> None:
    with pytest.raises(DimensionMismatchError) as exc:
        StateSpace.from_arrays([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]], B, C)
    assert "3x2" in exc.value.detail
    with pytest.raises(DimensionMismatchError) as exc:
        StateSpace.from_arrays(A, [[1.0], [2.0], [3.0]], C)
    assert "3 rows" in exc.value.detail
    with pytest.raises(NonFiniteError) as exc2:
        StateSpace.from_arrays(A, B, [[1.0, math.nan]])
    assert exc2.value.field == "C" and exc2.value.detail.startswith("C[0][1]")
    with pytest.raises(InvalidParameterError) as exc3:
        validate_units({"mass": "kg"})
    assert "'mass'" in exc3.value.detail
