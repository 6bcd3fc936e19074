"""FrequencyData and the long CSV format: every rule of the format, polar input, levels, selection."""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.core.errors import (
    DimensionMismatchError,
    EngineError,
    InvalidParameterError,
    UnknownChannelError,
)
from app.engine.core.fdata import FrequencyData, from_dict, parse_frf_csv

HEADER = "omega_rad_s,output,input,real,imag"


def csv(*rows: str, header: str = HEADER) -> str:
    return "\n".join([header, *rows]) + "\n"


def test_channels_share_one_grid_in_file_order() -> None:
    (fd,) = parse_frf_csv(csv("1,y_a,u,1,0", "2,y_a,u,2,0", "1,y_t,w,3,-1", "2,y_t,w,4,-2"), {"length": "mm"})
    assert fd.channels == (("y_a", "u"), ("y_t", "w"))
    assert fd.omega_rad_s.tolist() == [1.0, 2.0]
    np.testing.assert_array_equal(fd.response, [[1, 2], [3 - 1j, 4 - 2j]])
    assert fd.outputs == ("y_a", "y_t") and fd.inputs == ("u", "w") and fd.points == 2
    assert fd.units["length"] == "mm" and fd.std is None and fd.coherence is None


def test_polar_columns_convert_exactly_at_right_angles() -> None:
    (fd,) = parse_frf_csv(csv("1,y,u,2,90", "2,y,u,3,-180", "3,y,u,1,45", header="omega_rad_s,output,input,magnitude,phase_deg"))
    np.testing.assert_allclose(fd.response[0], [2j, -3, np.exp(1j * np.pi / 4)], atol=1e-15)


def test_optional_columns_and_bom_and_blank_lines() -> None:
    text = "\ufeff" + csv("1,y,u,1,0,0.9,0.01", "", "2,y,u,1,0,1.0,0.02", header=HEADER + ",coherence,std")
    (fd,) = parse_frf_csv(text)
    assert fd.coherence is not None and fd.coherence.tolist() == [[0.9, 1.0]]
    assert fd.std is not None and fd.std.tolist() == [[0.01, 0.02]]


def test_excitation_levels_give_one_set_each_sorted() -> None:
    rows = [f"{w},y,u,{lvl * w},0,{lvl}" for lvl in (2.0, 0.5) for w in (1, 2)]
    sets = parse_frf_csv(csv(*rows, header=HEADER + ",excitation_level"))
    assert [s.excitation_level for s in sets] == [0.5, 2.0]
    np.testing.assert_array_equal(sets[1].response, [[2.0, 4.0]])


@pytest.mark.parametrize("text,field,needle", [
    ("", "file", "empty"),
    (HEADER + "\n", "file", "no data rows"),
    ("omega_rad_s,output,input,real\n1,y,u,1\n", "file", "imag"),
    ("omega,output,input,real,imag\n1,y,u,1,0\n", "file", "omega_rad_s"),
    (csv("1,y,u,x,0"), "real", "not a number"),
    (csv("1,y,u,1,0", "abc,y,u,1,0"), "omega_rad_s", "line 3"),
    (csv("1,y,u,inf,0"), "real", "finite"),
    (csv("2,y,u,1,0", "1,y,u,1,0"), "omega_rad_s", "not increasing"),
    (csv("1,y,u,1,0", "1,y,u,1,0"), "omega_rad_s", "duplicated"),
    (csv("1,y,u,1,0", "2,y,u,1,0", "1,z,u,1,0", "2.5,z,u,1,0"), "omega_rad_s", "different frequency grid"),
    (csv("1,y,u,1,0", "2,y,u,1,0", "1,z,u,1,0"), "omega_rad_s", "different frequency grid"),
    (csv("0,y,u,1,0"), "omega_rad_s", "positive"),
    (csv("-5,y,u,1,0"), "omega_rad_s", "positive"),
    (csv("1,y,u,1"), "file", "fields"),
    (csv("1,y,u,1,0,7"), "file", "fields"),
    (csv("1, ,u,1,0"), "output", "empty"),
    (csv("1,y,u,1,0,2", header=HEADER + ",coherence"), "coherence", "[0.0, 1.0]"),
    (csv("1,y,u,1,0,0", header=HEADER + ",std"), "std", "positive"),
    (csv("1,y,u,1,0,1", "2,y,u,1,0,", header=HEADER + ",std"), "std", "some rows"),
    (csv("1,y,u,1,0,1", "1,y,u,1,0,", header=HEADER + ",excitation_level"), "excitation_level", "every row"),
    (csv("1,y,u,-1,0", header="omega_rad_s,output,input,magnitude,phase_deg"), "magnitude", ">= 0"),
    ("omega_rad_s,output,input,real,imag,imag\n1,y,u,1,0,0\n", "file", "duplicate"),
])
def test_csv_rules(text: str, field: str, needle: str) -> None:
    with pytest.raises(EngineError) as exc:
        parse_frf_csv(text)
    assert exc.value.field == field
    assert needle in exc.value.detail, exc.value.detail


def test_unknown_units_are_refused() -> None:
    with pytest.raises(InvalidParameterError) as exc:
        parse_frf_csv(csv("1,y,u,1,0"), {"length": "yard"})
    assert exc.value.field == "units.length"


def test_direct_construction_validates() -> None:
    w = np.array([1.0, 2.0])
    with pytest.raises(InvalidParameterError):
        FrequencyData(w, (("y", "u"), ("y", "u")), np.ones((2, 2), complex))
    with pytest.raises(DimensionMismatchError):
        FrequencyData(w, (("y", "u"),), np.ones((1, 3), complex))
    with pytest.raises(EngineError):
        FrequencyData(w, (("y", "u"),), np.array([[1.0, np.nan]], complex))


def test_select_and_band() -> None:
    (fd,) = parse_frf_csv(csv(*[f"{w},{o},u,{w},0" for o in ("a", "b") for w in (1, 2, 3, 4)]))
    sub = fd.select(outputs=["b"], omega_min_rad_s=2.0, omega_max_rad_s=3.0)
    assert sub.channels == (("b", "u"),) and sub.omega_rad_s.tolist() == [2.0, 3.0]
    with pytest.raises(UnknownChannelError):
        fd.select(outputs=["c"])
    with pytest.raises(InvalidParameterError):
        fd.select(omega_min_rad_s=10.0)
    with pytest.raises(UnknownChannelError):
        fd.channel_index("a", "w")


def test_json_round_trip_preserves_values_bit_exactly() -> None:
    rng = np.random.default_rng(2)
    w = np.cumsum(rng.uniform(0.1, 1.0, 50))
    g = rng.standard_normal(50) + 1j * rng.standard_normal(50)
    g[3] = complex(-0.0, -0.0)
    body = {"omega_rad_s": w.tolist(), "channels": [{"output": "y", "input": "u", "real": g.real.tolist(),
                                                      "imag": g.imag.tolist(), "coherence": [0.5] * 50}]}
    (fd,) = from_dict(body)
    assert fd.response.tobytes() == g[None, :].tobytes()
    out = fd.to_dict()
    assert out["channels"][0]["real"] == g.real.tolist() and out["channels"][0]["coherence"] == [0.5] * 50
    (again,) = from_dict(out)
    assert again.response.tobytes() == fd.response.tobytes()


@pytest.mark.parametrize("body,field", [
    ({"channels": [{"output": "y", "input": "u", "real": [1.0], "imag": [0.0]}]}, "omega_rad_s"),
    ({"omega_rad_s": [1.0], "channels": []}, "channels"),
    ({"omega_rad_s": [1.0], "channels": [{"output": "y"}]}, "channels[0]"),
    ({"omega_rad_s": [1.0], "channels": [{"output": "y", "input": "u", "real": [1.0]}]}, "channels[0]"),
    ({"omega_rad_s": [1.0, 2.0], "channels": [{"output": "y", "input": "u", "real": [1.0], "imag": [0.0]}]},
     "channels[0]"),
    ({"omega_rad_s": [1.0], "channels": [{"output": "y", "input": "u", "real": ["x"], "imag": [0.0]}]},
     "channels[0]"),
    ({"levels": []}, "levels"),
    ({"levels": [{"omega_rad_s": [1.0]}]}, "levels[0]"),
])
def test_json_rules(body, field) -> None:
    with pytest.raises(EngineError) as exc:
        from_dict(body)
    assert exc.value.field == field
