"""ReadOptions validation, the receptance conversions (closed forms) and the channel map (mutation tests)."""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.core.errors import EngineError, InvalidParameterError, UnknownChannelError
from app.engine.core.fdata import FrequencyData
from app.engine.io.options import (
    ReadOptions,
    apply_channel_map,
    drop_zero,
    from_receptance,
    to_receptance,
)


def refused(value: object) -> EngineError:
    with pytest.raises(InvalidParameterError) as exc:
        ReadOptions.from_value(value)  # type: ignore[arg-type]
    return exc.value


def test_no_options_and_an_options_object_pass_through() -> None:
    assert ReadOptions.from_value(None) == ReadOptions()
    o = ReadOptions(quantity="velocity")
    assert ReadOptions.from_value(o) is o
    assert ReadOptions.from_value({}) == ReadOptions()
    d = ReadOptions()
    assert (d.units, d.channel_map, d.quantity, d.frequency_unit, d.frequency_variable, d.format,
            d.drop_zero_frequency) == (None, None, None, None, None, None, False)


def test_every_option_lands_in_its_attribute() -> None:
    o = ReadOptions.from_value({"units": {"length": "mm"}, "channel_map": {"12:+1": " w "},
                                "quantity": "acceleration", "frequency_unit": "rad/s",
                                "frequency_variable": "freq", "format": "csv-wide", "drop_zero_frequency": True})
    assert o.units == {"length": "mm", "force": "N", "time": "s"}
    assert o.channel_map == {"12:+1": "w"}
    assert o.quantity == "acceleration" and o.frequency_unit == "rad/s" and o.frequency_variable == "freq"
    assert o.format == "csv-wide" and o.drop_zero_frequency is True
    for q in ("displacement", "velocity"):
        assert ReadOptions.from_value({"quantity": q}).quantity == q
    for f in ("csv", "uff58", "mat", "json"):
        assert ReadOptions.from_value({"format": f}).format == f
    assert ReadOptions.from_value({"frequency_unit": "Hz"}).frequency_unit == "Hz"
    assert ReadOptions.from_value({"units": None}).units is None
    assert ReadOptions.from_value({"drop_zero_frequency": False}).drop_zero_frequency is False


@pytest.mark.parametrize("value,field", [
    ([("quantity", "velocity")], "options"),
    ("quantity=velocity", "options"),
    ({"quantity": "velocity", "colour": "red"}, "colour"),
    ({"units": {"length": "inch"}}, "units.length"),
    ({"channel_map": ["a", "b"]}, "channel_map"),
    ({"channel_map": {"a": 3}}, "channel_map"),
    ({"channel_map": {3: "a"}}, "channel_map"),
    ({"channel_map": {"a": "b", "c": "  "}}, "channel_map"),
    ({"channel_map": {"a": ""}}, "channel_map"),
    ({"quantity": "force"}, "quantity"),
    ({"frequency_unit": "kHz"}, "frequency_unit"),
    ({"frequency_variable": ""}, "frequency_variable"),
    ({"frequency_variable": "   "}, "frequency_variable"),
    ({"frequency_variable": 3}, "frequency_variable"),
    ({"format": "xlsx"}, "format"),
    ({"drop_zero_frequency": 1}, "drop_zero_frequency"),
    ({"drop_zero_frequency": "true"}, "drop_zero_frequency"),
])
def test_refusals_name_the_option(value: object, field: str) -> None:
    assert refused(value).field == field


def test_declared_units_fill_in_si() -> None:
    assert ReadOptions().declared_units == {"length": "m", "force": "N", "time": "s"}
    assert ReadOptions(units={"length": "mm"}).declared_units == {"length": "mm", "force": "N", "time": "s"}


W = np.array([0.5, 2.0, 10.0])
V = np.array([1.0 + 2.0j, -3.0 + 0.5j, 0.25 - 1.0j])


def test_to_receptance_divides_by_powers_of_j_omega() -> None:
    assert to_receptance(W, V, "displacement") is V
    mob = to_receptance(W, V, "velocity")
    acc = to_receptance(W, V, "acceleration")
    # 1 / (j w) = -j / w; 1 / (j w)^2 = -1 / w^2
    np.testing.assert_allclose(mob, -1j * V / W, rtol=1e-15)
    np.testing.assert_allclose(acc, -V / W**2, rtol=1e-15)
    assert mob.dtype == np.complex128 and acc.dtype == np.complex128
    real = to_receptance(W, np.array([1.0, 1.0, 1.0]), "velocity")
    assert real.dtype == np.complex128 and np.allclose(real, -1j / W)


def test_from_receptance_multiplies_by_powers_of_j_omega() -> None:
    assert from_receptance(W, V, "displacement") is V
    np.testing.assert_allclose(from_receptance(W, V, "velocity"), 1j * W * V, rtol=1e-15)
    np.testing.assert_allclose(from_receptance(W, V, "acceleration"), -(W**2) * V, rtol=1e-15)
    assert from_receptance(W, np.ones(3), "acceleration").dtype == np.complex128


def test_drop_zero() -> None:
    np.testing.assert_array_equal(drop_zero(np.array([1.0, 2.0]), False, "f"), [0, 1])
    np.testing.assert_array_equal(drop_zero(np.array([1.0, 2.0]), True, "f"), [0, 1])
    np.testing.assert_array_equal(drop_zero(np.array([0.0, 2.0, 3.0]), True, "f"), [1, 2])
    assert drop_zero(np.array([]), False, "f").size == 0
    with pytest.raises(InvalidParameterError) as exc:
        drop_zero(np.array([0.0, 2.0]), False, "record[3].x")
    assert exc.value.field == "record[3].x" and "drop_zero_frequency" in exc.value.detail


def fd() -> FrequencyData:
    w = np.array([1.0, 2.0])
    return FrequencyData(w, (("a", "u"), ("b", "u"), ("a", "v")), np.ones((3, 2), dtype=complex))


def test_the_channel_map_renames_outputs_and_inputs() -> None:
    d = fd()
    assert apply_channel_map(d, None) is d and apply_channel_map(d, {}) is d
    out = apply_channel_map(d, {"a": "y", "u": "w"})
    assert out.channels == (("y", "w"), ("b", "w"), ("y", "v"))
    np.testing.assert_array_equal(out.response, d.response)
    assert apply_channel_map(d, {"v": "z"}).channels == (("a", "u"), ("b", "u"), ("a", "z"))


def test_the_channel_map_refuses_unknown_names_and_collisions() -> None:
    with pytest.raises(UnknownChannelError) as exc:
        apply_channel_map(fd(), {"a": "y", "c": "z"})
    assert exc.value.field == "channel_map" and "'c'" in exc.value.detail
    with pytest.raises(InvalidParameterError) as exc2:
        apply_channel_map(fd(), {"b": "a"})
    assert exc2.value.field == "channel_map"
    # renaming two outputs to one name is fine when the pairs stay distinct
    two = FrequencyData(np.array([1.0]), (("a", "u"), ("b", "v")), np.ones((2, 1), dtype=complex))
    assert apply_channel_map(two, {"b": "a"}).channels == (("a", "u"), ("a", "v"))


@pytest.mark.parametrize("value,named", [
    ({"colour": "red"}, "colour"), ({"quantity": "force"}, "force"), ({"frequency_unit": "kHz"}, "kHz"),
    ({"format": "xlsx"}, "xlsx"), ({"channel_map": {"12:+1": " "}}, "12:+1"),
])
def test_refusals_name_the_offending_value(value: dict, named: str) -> None:
    assert named in refused(value).detail
