"""The one JSON policy: plain JSON out, a non-finite number refused by path, null only where declared."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from app.engine.core.errors import NonFiniteError
from app.engine.core.jsonable import nullable, nullable_floats, plain
from app.engine.stability.lobes import LobeDiagram


def test_plain_gives_json_types_from_numpy() -> None:
    value = {"a": np.float64(1.5), "b": (np.int32(2), np.bool_(True)), "c": np.array([[1.0, 2.0]]), 3: None}
    out = plain(value)
    assert out == {"a": 1.5, "b": [2, True], "c": [[1.0, 2.0]], "3": None}
    assert json.loads(json.dumps(out, allow_nan=False)) == out
    assert type(out["a"]) is float and type(out["b"][0]) is int and type(out["b"][1]) is bool


@pytest.mark.parametrize("bad,path", [
    ({"lobes": [{"b_lim": [1.0, float("nan")]}]}, "lobes[0].b_lim[1]"),
    ({"x": np.array([0.0, np.inf])}, "x[1]"),
    ([-math.inf], "[0]"),
])
def test_a_non_finite_number_is_refused_naming_its_path(bad: object, path: str) -> None:
    with pytest.raises(NonFiniteError) as exc:
        plain(bad)
    assert exc.value.field == path and exc.value.code == "NonFiniteValue"


def test_complex_and_unknown_types_are_refused() -> None:
    with pytest.raises(TypeError):
        plain({"z": 1 + 2j})
    with pytest.raises(TypeError):
        plain({"s": {1, 2}})


def test_nullable_is_explicit_and_only_for_floats() -> None:
    assert nullable(None) is None and nullable(float("inf")) is None and nullable(np.nan) is None
    assert nullable(np.float32(2.5)) == 2.5
    row = nullable_floats({"b_max": float("inf"), "note": "no stability limit", "n": 3, "h2": 0.5})
    assert row == {"b_max": None, "note": "no stability limit", "n": 3, "h2": 0.5}


def test_a_declared_nullable_field_is_null_and_the_rest_stays_strict() -> None:
    # the lobe envelope documents null where no chatter frequency meets the phase condition
    d = LobeDiagram((), (1000.0, 2000.0), (5.0, math.inf), 5.0, "mm", 1).to_dict()
    assert d["envelope"]["b_lim"] == [5.0, None]
    assert plain(d)["envelope"]["b_lim"] == [5.0, None]
    bad = LobeDiagram((), (1000.0, 2000.0), (5.0, 6.0), math.nan, "mm", 1).to_dict()
    with pytest.raises(NonFiniteError) as exc:
        plain(bad)
    assert exc.value.field == "asymptote"
