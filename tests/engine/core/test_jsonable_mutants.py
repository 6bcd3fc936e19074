"""plain/nullable: exact JSON types, paths of nested non-finite values, the refusals (mutation tests)."""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np
import pytest

from app.engine.core.errors import NonFiniteError
from app.engine.core.jsonable import nullable, nullable_floats, plain


def test_nullable_gives_the_float_for_finite_values_and_none_otherwise() -> None:
    assert nullable(None) is None
    v = nullable(np.float32(0.25))
    assert v == 0.25 and type(v) is float
    assert nullable(3) == 3.0 and type(nullable(3)) is float
    assert nullable(-1e300) == -1e300
    assert nullable(0.0) == 0.0 and nullable(0.0) is not None
    assert nullable(-math.inf) is None and nullable(math.inf) is None and nullable(math.nan) is None


def test_nullable_floats_applies_only_to_floats_including_numpy_floats() -> None:
    out = nullable_floats({"a": np.float64(np.inf), "b": np.float32(1.5), "c": 2.5, "d": math.nan,
                           "n": np.int64(4), "s": "x", "z": None})
    assert out == {"a": None, "b": 1.5, "c": 2.5, "d": None, "n": 4, "s": "x", "z": None}
    assert type(out["b"]) is float and type(out["n"]) is np.int64  # ints are left to plain


def test_plain_types_are_exact() -> None:
    out = plain({"i": np.int64(7), "b": np.bool_(False), "t": True, "f": np.float32(0.5), "s": "x",
                 "n": None, "l": (1, 2.0), "a": np.array([True, False]), "k": 5})
    assert out == {"i": 7, "b": False, "t": True, "f": 0.5, "s": "x", "n": None, "l": [1, 2.0],
                   "a": [True, False], "k": 5}
    assert type(out["i"]) is int and type(out["b"]) is bool and type(out["t"]) is bool
    assert type(out["f"]) is float and type(out["l"]) is list and type(out["l"][0]) is int
    assert [type(x) for x in out["a"]] == [bool, bool] and type(out["k"]) is int
    assert plain(np.float64(2.0)) == 2.0 and type(plain(np.float64(2.0))) is float
    assert plain(np.array(3.5)) == 3.5 and plain("s") == "s" and plain(None) is None
    assert plain(OrderedDict([(1, "a"), (2.5, "b")])) == {"1": "a", "2.5": "b"}
    assert plain([]) == [] and plain({}) == {}


@pytest.mark.parametrize("bad,path", [
    ({"a": {"b": [0.0, 1.0, float("nan")]}}, "a.b[2]"),
    ({"top": math.inf}, "top"),
    ({1: {2: np.float32("inf")}}, "1.2"),
    ([[0.0], [1.0, -math.inf]], "[1][1]"),
    ((np.array([[1.0, 2.0], [3.0, np.nan]]),), "[0][1][1]"),
    ({"x": [{"y": math.nan}]}, "x[0].y"),
])
def test_the_path_of_a_non_finite_value(bad: object, path: str) -> None:
    with pytest.raises(NonFiniteError) as exc:
        plain(bad)
    assert exc.value.field == path


def test_a_non_finite_value_at_the_top_names_no_field_and_a_given_path_is_kept() -> None:
    for bad in (math.nan, np.float64(-np.inf)):
        with pytest.raises(NonFiniteError) as exc:
            plain(bad)
        assert exc.value.field is None
    with pytest.raises(NonFiniteError) as exc:
        plain({"k": [math.nan]}, "root")
    assert exc.value.field == "root.k[0]"
    with pytest.raises(NonFiniteError) as exc:
        plain([math.inf], "v")
    assert exc.value.field == "v[0]"


@pytest.mark.parametrize("bad", [1j, np.complex128(1.0), np.array([1 + 1j]), {1, 2}, object(), b"x"])
def test_complex_and_other_types_are_type_errors(bad: object) -> None:
    with pytest.raises(TypeError):
        plain(bad)


def test_the_messages_name_the_path_the_value_and_the_type() -> None:
    """The docstring's promise: the refusal names the path (and the type for a TypeError)."""
    with pytest.raises(NonFiniteError) as exc:
        plain({"lobes": [math.nan]})
    assert "lobes[0]" in exc.value.detail and "nan" in exc.value.detail
    with pytest.raises(TypeError) as terr:
        plain({"z": [1j]})
    assert "z[0]" in str(terr.value)
    with pytest.raises(TypeError) as terr:
        plain({"s": {1, 2}})
    assert "s" in str(terr.value).split(":")[0] and "set" in str(terr.value)
    with pytest.raises(TypeError) as terr:
        plain({"o": [object()]})
    assert "o[0]" in str(terr.value) and "object" in str(terr.value)
