"""Engine errors carry the detail and the field they were given, and are ValueErrors (mutation tests)."""

from __future__ import annotations

import pytest

from app.engine.core import errors


def test_an_engine_error_keeps_its_detail_and_field() -> None:
    e = errors.EngineError("B has 3 rows, A has 4", field="B")
    assert e.detail == "B has 3 rows, A has 4" and e.field == "B"
    assert str(e) == "B has 3 rows, A has 4" and e.args == ("B has 3 rows, A has 4",)
    assert isinstance(e, ValueError) and e.code == "InvalidInput"


def test_the_field_defaults_to_none() -> None:
    e = errors.NonFiniteError("a NaN")
    assert e.field is None and e.detail == "a NaN" and str(e) == "a NaN"


@pytest.mark.parametrize("cls,code", [
    (errors.DimensionMismatchError, "DimensionMismatch"), (errors.NonFiniteError, "NonFiniteValue"),
    (errors.UnknownChannelError, "UnknownChannel"), (errors.InvalidParameterError, "InvalidParameter"),
    (errors.UnstableModelError, "UnstableModel"), (errors.InfeasibleError, "Infeasible"),
    (errors.NotConvergedError, "NotConverged"),
])
def test_every_subclass_is_an_engine_error_with_its_code(cls: type, code: str) -> None:
    e = cls("detail", field="omega_rad_s")
    assert isinstance(e, errors.EngineError) and isinstance(e, ValueError)
    assert e.code == code and e.field == "omega_rad_s" and e.detail == "detail" and str(e) == "detail"
