"""FrequencyData, the long CSV and the JSON body: values written by hand, read back (mutation tests)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.engine.core.errors import (
    DimensionMismatchError,
    EngineError,
    InvalidParameterError,
    NonFiniteError,
    UnknownChannelError,
)
from app.engine.core.fdata import FrequencyData, from_dict, parse_frf_csv, read_measurement

W = np.array([1.0, 2.0, 3.0, 4.0])
CH = (("a", "u"), ("b", "u"), ("a", "v"))
R = np.arange(12).reshape(3, 4) * (1 - 0.5j) + 1j


def full(level: float | None = 2.5) -> FrequencyData:
    std = np.arange(1, 13).reshape(3, 4) / 10.0
    coh = np.arange(12).reshape(3, 4) / 11.0
    return FrequencyData(W, CH, R, std, coh, level, {"length": "mm", "force": "N", "time": "s"})


def test_properties_and_channel_index() -> None:
    fd = full()
    assert fd.outputs == ("a", "b") and fd.inputs == ("u", "v") and fd.points == 4 and type(fd.points) is int
    assert [fd.channel_index(o, i) for o, i in CH] == [0, 1, 2]
    with pytest.raises(UnknownChannelError) as exc:
        fd.channel_index("b", "v")
    assert exc.value.field == "channels" and "b/v" in exc.value.detail
    assert FrequencyData(W, (("y", "u"),), R[:1]).units == {"length": "m", "force": "N", "time": "s"}


def test_select_channels_and_an_inclusive_band() -> None:
    fd = full()
    sub = fd.select(inputs=["u"], omega_min_rad_s=2.0, omega_max_rad_s=3.0)
    assert sub.channels == (("a", "u"), ("b", "u"))
    np.testing.assert_array_equal(sub.omega_rad_s, [2.0, 3.0])
    np.testing.assert_array_equal(sub.response, R[:2, 1:3])
    np.testing.assert_array_equal(sub.std, fd.std[:2, 1:3])
    np.testing.assert_array_equal(sub.coherence, fd.coherence[:2, 1:3])
    assert sub.excitation_level == 2.5 and sub.units["length"] == "mm"
    sub = fd.select(outputs=["a"], inputs=["v"])
    assert sub.channels == (("a", "v"),) and sub.points == 4
    np.testing.assert_array_equal(sub.response, R[2:])
    sub = fd.select(omega_max_rad_s=1.0)
    np.testing.assert_array_equal(sub.omega_rad_s, [1.0])
    assert sub.channels == CH
    sub = fd.select(omega_min_rad_s=4.0)
    np.testing.assert_array_equal(sub.response, R[:, 3:])
    assert fd.select().channels == CH
    plain = FrequencyData(W, CH, R)
    s = plain.select(outputs=["b"])
    assert s.std is None and s.coherence is None and s.excitation_level is None


def test_select_refusals() -> None:
    fd = full()
    with pytest.raises(UnknownChannelError) as exc:
        fd.select(inputs=["w"])
    assert exc.value.field == "inputs" and "'w'" in exc.value.detail
    with pytest.raises(UnknownChannelError) as exc:
        fd.select(outputs=["a", "z"])
    assert exc.value.field == "outputs"
    with pytest.raises(UnknownChannelError) as exc:
        fd.select(outputs=["b"], inputs=["v"])
    assert exc.value.field == "outputs"
    with pytest.raises(InvalidParameterError) as exc2:
        fd.select(omega_min_rad_s=2.1, omega_max_rad_s=2.9)
    assert exc2.value.field == "omega_min_rad_s"
    with pytest.raises(InvalidParameterError):
        fd.select(omega_max_rad_s=0.5)


def test_to_dict() -> None:
    d = full().to_dict()
    assert d["omega_rad_s"] == W.tolist() and d["units"] == {"length": "mm", "force": "N", "time": "s"}
    assert d["excitation_level"] == 2.5
    c = d["channels"][2]
    assert (c["output"], c["input"]) == ("a", "v")
    assert c["real"] == R[2].real.tolist() and c["imag"] == R[2].imag.tolist()
    np.testing.assert_allclose(c["magnitude"], np.hypot(R[2].real, R[2].imag), rtol=1e-15)
    np.testing.assert_allclose(c["phase_deg"], np.arctan2(R[2].imag, R[2].real) * 180 / math.pi, rtol=1e-14)
    assert c["std"] == (np.arange(9, 13) / 10.0).tolist() and c["coherence"] == (np.arange(8, 12) / 11.0).tolist()
    d = FrequencyData(W, CH, R).to_dict()
    assert "excitation_level" not in d and "std" not in d["channels"][0] and "coherence" not in d["channels"][0]
    assert FrequencyData(W, CH, R, excitation_level=0.0).to_dict()["excitation_level"] == 0.0


@pytest.mark.parametrize("kw,err,field", [
    ({"omega_rad_s": np.array([[1.0, 2.0, 3.0, 4.0]])}, InvalidParameterError, "omega_rad_s"),
    ({"omega_rad_s": np.array([])}, InvalidParameterError, "omega_rad_s"),
    ({"omega_rad_s": np.array([1.0, np.nan, 3.0, 4.0])}, NonFiniteError, "omega_rad_s"),
    ({"omega_rad_s": np.array([0.0, 2.0, 3.0, 4.0])}, InvalidParameterError, "omega_rad_s"),
    ({"omega_rad_s": np.array([1.0, 2.0, 2.0, 4.0])}, InvalidParameterError, "omega_rad_s"),
    ({"omega_rad_s": np.array([1.0, 3.0, 2.0, 4.0])}, InvalidParameterError, "omega_rad_s"),
    ({"channels": (("a", "u"), ("a", "u"), ("b", "v"))}, InvalidParameterError, "channels"),
    ({"channels": (("a", "u"), (" ", "u"), ("b", "v"))}, InvalidParameterError, "channels"),
    ({"channels": (("a", "u"), ("b", ""), ("b", "v"))}, InvalidParameterError, "channels"),
    ({"response": R[:, :3]}, DimensionMismatchError, "channels"),
    ({"response": R.T}, DimensionMismatchError, "channels"),
    ({"response": np.where(np.arange(4) == 2, np.inf, R)}, NonFiniteError, "channels"),
    ({"std": np.ones((3, 3))}, DimensionMismatchError, "std"),
    ({"std": np.full((3, 4), np.nan)}, NonFiniteError, "std"),
    ({"std": np.full((3, 4), -1.0)}, InvalidParameterError, "std"),
    ({"std": np.zeros((3, 4))}, InvalidParameterError, "std"),
    ({"coherence": np.ones((4, 3))}, DimensionMismatchError, "coherence"),
    ({"coherence": np.full((3, 4), np.inf)}, NonFiniteError, "coherence"),
    ({"coherence": np.full((3, 4), 1.0 + 1e-12)}, InvalidParameterError, "coherence"),
    ({"coherence": np.full((3, 4), -1e-12)}, InvalidParameterError, "coherence"),
])
def test_validation(kw: dict, err: type, field: str) -> None:
    args = {"omega_rad_s": W, "channels": CH, "response": R, "std": None, "coherence": None}
    args.update(kw)
    with pytest.raises(err) as exc:
        FrequencyData(**args)
    assert exc.value.field == field


def test_the_bounds_of_std_and_coherence_are_allowed() -> None:
    fd = FrequencyData(W, CH, R, np.full((3, 4), 1e300), np.where(np.arange(4) % 2 == 0, 0.0, 1.0) * np.ones((3, 1)))
    assert fd.coherence.min() == 0.0 and fd.coherence.max() == 1.0


H = "omega_rad_s,output,input,real,imag"


def test_the_long_csv_with_every_column_and_spaces() -> None:
    text = (" omega_rad_s , output,input,real,imag,coherence,std,excitation_level\n"
            "1, y , u ,1.5,-2,0.5,0.25,3\n\n  ,  ,\n2,y,u,0,1,1,0.5,3\n")
    (fd,) = parse_frf_csv(text, {"length": "um"})
    assert fd.channels == (("y", "u"),) and fd.excitation_level == 3.0 and fd.units["length"] == "um"
    np.testing.assert_array_equal(fd.response, [[1.5 - 2j, 1j]])
    np.testing.assert_array_equal(fd.coherence, [[0.5, 1.0]])
    np.testing.assert_array_equal(fd.std, [[0.25, 0.5]])
    assert fd.std.dtype == np.float64 and fd.response.dtype == np.complex128
    (fd,) = parse_frf_csv(H + ",coherence,std,excitation_level\n1,y,u,1,0,,,\n2,y,u,1,0,,,\n")
    assert fd.coherence is None and fd.std is None and fd.excitation_level is None


def test_levels_sorted_with_one_set_each() -> None:
    rows = [f"{w},y,u,{lvl + w},0,{lvl}" for lvl in (5.0, -1.0, 0.0) for w in (1, 2)]
    sets = parse_frf_csv(H + ",excitation_level\n" + "\n".join(rows) + "\n")
    assert [s.excitation_level for s in sets] == [-1.0, 0.0, 5.0]
    np.testing.assert_array_equal(sets[0].response, [[0.0, 1.0]])
    np.testing.assert_array_equal(sets[2].response, [[6.0, 7.0]])


def test_polar_csv() -> None:
    (fd,) = parse_frf_csv("omega_rad_s,output,input,magnitude,phase_deg\n1,y,u,2,60\n2,y,u,0,-30\n")
    np.testing.assert_allclose(fd.response[0], [2 * complex(0.5, math.sqrt(3) / 2), 0.0], rtol=1e-15, atol=1e-300)


@pytest.mark.parametrize("header,needle", [
    ("omega_rad_s,output,input,magnitude", "phase_deg"),
    ("omega_rad_s,output,input,phase_deg", "magnitude"),
    ("omega_rad_s,output,input,imag", "real"),
    ("omega_rad_s,output,input", "real"),
    ("output,input,real,imag", "omega_rad_s"),
    ("omega_rad_s,input,real,imag", "output"),
    ("omega_rad_s,output,real,imag", "input"),
])
def test_missing_columns_are_named(header: str, needle: str) -> None:
    ncol = len(header.split(","))
    with pytest.raises(InvalidParameterError) as exc:
        parse_frf_csv(header + "\n" + ",".join(["1"] * ncol) + "\n")
    assert exc.value.field == "file" and f"'{needle}'" in exc.value.detail


@pytest.mark.parametrize("rows,field,needle", [
    (["1,y,u,1,0,x"], "coherence", "line 2"),
    (["1,y,u,1,0,0.5", "2,y,u,1,0,nan"], "coherence", "line 3"),
    (["1,y,u,1,0,0.5", "2,y,u,1,0,"], "coherence", "some rows"),
])
def test_optional_column_rules(rows: list[str], field: str, needle: str) -> None:
    with pytest.raises(EngineError) as exc:
        parse_frf_csv(H + ",coherence\n" + "\n".join(rows) + "\n")
    assert exc.value.field == field and needle in exc.value.detail


def test_csv_refusals_name_line_and_column() -> None:
    with pytest.raises(EngineError) as exc:
        parse_frf_csv(H + ",excitation_level\n1,y,u,1,0,q\n")
    assert exc.value.field == "excitation_level" and "line 2" in exc.value.detail and "'q'" in exc.value.detail
    with pytest.raises(EngineError) as exc:
        parse_frf_csv(H + "\n1,y,,1,0\n")
    assert exc.value.field == "output"
    with pytest.raises(EngineError) as exc:
        parse_frf_csv(H + "\n1,y,u,1,0\n2,y,u,1,0\n1.5,y,u,1,0\n")
    assert "1.5" in exc.value.detail
    with pytest.raises(EngineError) as exc:
        parse_frf_csv(H + "\n1,y,u,1,0\n2,y,u,1,0\n1,z,u,1,0\n3,z,u,1,0\n")
    assert "z/u" in exc.value.detail and "y/u" in exc.value.detail
    with pytest.raises(NonFiniteError) as exc2:
        parse_frf_csv(H + "\n1,y,u,1,-inf\n")
    assert exc2.value.field == "imag" and "line 2" in exc2.value.detail
    with pytest.raises(EngineError) as exc:
        parse_frf_csv(H + "\n1,y,u,1\n")
    assert "line 2" in exc.value.detail


def body(**over: object) -> dict:
    b: dict = {"omega_rad_s": [1.0, 2.0], "channels": [
        {"output": "y", "input": "u", "real": [1.0, -0.0], "imag": [0.5, -0.0], "std": [0.1, 0.2],
         "coherence": [0.3, 0.4]},
        {"output": "z", "input": 7, "magnitude": [2.0, 1.0], "phase_deg": [90.0, 180.0], "std": [0.3, 0.4],
         "coherence": [0.5, 0.6]}]}
    b.update(over)
    return b


def test_from_dict_rectangular_polar_std_coherence_units_level() -> None:
    (fd,) = from_dict(body(units={"force": "kN"}, excitation_level=4))
    assert fd.channels == (("y", "u"), ("z", "7")) and fd.units["force"] == "kN" and fd.excitation_level == 4.0
    assert type(fd.excitation_level) is float
    np.testing.assert_array_equal(fd.response[0], [1.0 + 0.5j, complex(-0.0, -0.0)])
    assert math.copysign(1.0, fd.response[0, 1].imag) == -1.0
    np.testing.assert_allclose(fd.response[1], [2j, -1.0], atol=1e-15)
    np.testing.assert_array_equal(fd.std, [[0.1, 0.2], [0.3, 0.4]])
    np.testing.assert_array_equal(fd.coherence, [[0.3, 0.4], [0.5, 0.6]])
    (fd,) = from_dict({"omega_rad_s": [1.0], "channels": [{"output": "y", "input": "u", "real": [1], "imag": [0],
                                                           "std": None}]})
    assert fd.std is None and fd.coherence is None and fd.excitation_level is None


def test_from_dict_levels() -> None:
    one = {"omega_rad_s": [1.0], "channels": [{"output": "y", "input": "u", "real": [1.0], "imag": [0.0]}]}
    sets = from_dict({"units": {"length": "mm"}, "levels": [{**one, "excitation_level": 3},
                                                             {**one, "excitation_level": 1, "units": {"length": "m"}}]})
    assert [s.excitation_level for s in sets] == [1.0, 3.0]
    assert all(s.units["length"] == "mm" for s in sets)
    with pytest.raises(InvalidParameterError) as exc:
        from_dict({"levels": [{**one, "excitation_level": 1}, one]})
    assert exc.value.field == "levels[1]"
    with pytest.raises(InvalidParameterError) as exc:
        from_dict({"levels": [3]})
    assert exc.value.field == "levels[0]"
    with pytest.raises(InvalidParameterError) as exc:
        from_dict({"levels": {"a": 1}})
    assert exc.value.field == "levels"


@pytest.mark.parametrize("over,err,field", [
    ({"channels": "x"}, InvalidParameterError, "channels"),
    ({"omega_rad_s": "abc"}, InvalidParameterError, "omega_rad_s"),
    ({"omega_rad_s": [[1.0], [2.0, 3.0]]}, InvalidParameterError, "omega_rad_s"),
    ({"channels": [3]}, InvalidParameterError, "channels[0]"),
    ({"channels": [{"input": "u", "real": [1.0, 2.0], "imag": [0.0, 0.0]}]}, InvalidParameterError, "channels[0]"),
    ({"channels": [{"output": "y", "input": "u", "real": [1.0, 2.0], "imag": [0.0]}]}, DimensionMismatchError,
     "channels[0]"),
    ({"channels": [{"output": "y", "input": "u", "magnitude": [1.0, 2.0]}]}, InvalidParameterError, "channels[0]"),
    ({"channels": [{"output": "y", "input": "u", "magnitude": ["a", 2.0], "phase_deg": [0, 0]}]},
     InvalidParameterError, "channels[0]"),
    ({"channels": [{"output": "y", "input": "u", "real": [1.0, 2.0], "imag": [0.0, 0.0], "std": [1.0]}]},
     DimensionMismatchError, "channels[0]"),
    ({"channels": [{"output": "y", "input": "u", "real": [1.0, 2.0], "imag": [0.0, 0.0], "coherence": [1.0]}]},
     DimensionMismatchError, "channels[0]"),
    ({"channels": [{"output": "y", "input": "u", "real": [1.0, 2.0], "imag": [0.0, 0.0], "std": "ab"}]},
     InvalidParameterError, "channels[0]"),
    ({"channels": [{"output": "y", "input": "u", "real": [1.0, 2.0], "imag": [0.0, 0.0], "std": [1.0, 1.0]},
                   {"output": "z", "input": "u", "real": [1.0, 2.0], "imag": [0.0, 0.0]}]},
     InvalidParameterError, "std"),
    ({"channels": [{"output": "y", "input": "u", "real": [1.0, 2.0], "imag": [0.0, 0.0]},
                   {"output": "z", "input": "u", "real": [1.0, 2.0], "imag": [0.0, 0.0], "coherence": [1.0, 1.0]}]},
     InvalidParameterError, "coherence"),
])
def test_from_dict_refusals(over: dict, err: type, field: str) -> None:
    with pytest.raises(err) as exc:
        from_dict(body(**over))
    assert exc.value.field == field, (exc.value.field, exc.value.detail)


def test_from_dict_messages_count_the_points() -> None:
    with pytest.raises(DimensionMismatchError) as exc:
        from_dict(body(channels=[{"output": "y", "input": "u", "real": [1.0, 2.0], "imag": [0.0, 0.0],
                                  "coherence": [1.0, 1.0, 1.0]}]))
    assert "coherence has 3 points" in exc.value.detail and "has 2" in exc.value.detail


def test_read_measurement_delegates_with_the_options() -> None:
    (fd,) = read_measurement((H + "\n1,y,u,2,0\n").encode(), None, {"quantity": "velocity", "units": {"length": "mm"}})
    np.testing.assert_allclose(fd.response[0], [2.0 / 1j])
    assert fd.units["length"] == "mm"
    (fd,) = read_measurement(b"f_hz,y/u.real,y/u.imag\n1,1,0\n", "x.csv")
    np.testing.assert_allclose(fd.omega_rad_s, [2 * math.pi])


def test_messages_of_select_and_validation_name_the_values() -> None:
    fd = full()
    with pytest.raises(UnknownChannelError) as exc:
        fd.select(inputs=["w"])
    assert "input 'w'" in exc.value.detail
    with pytest.raises(UnknownChannelError) as exc:
        fd.select(outputs=["z"])
    assert "output 'z'" in exc.value.detail
    with pytest.raises(InvalidParameterError) as exc2:
        fd.select(omega_min_rad_s=2.1, omega_max_rad_s=2.9)
    assert "1 to 4 rad/s" in exc2.value.detail
    for w, needle in (([0.5, -1.0, 2.0, 3.0], "-1"), ([1.0, 1.5, 1.2, 4.0], "1.2 follows 1.5")):
        with pytest.raises(InvalidParameterError) as exc2:
            FrequencyData(np.array(w), CH, R)
        assert needle in exc2.value.detail
    with pytest.raises(DimensionMismatchError) as exc3:
        FrequencyData(W, CH, R[:, :3])
    assert "(3, 3)" in exc3.value.detail and "(3, 4)" in exc3.value.detail
    with pytest.raises(DimensionMismatchError) as exc3:
        FrequencyData(W, CH, R, np.ones((3, 3)))
    assert "std" in exc3.value.detail and "(3, 3)" in exc3.value.detail
    with pytest.raises(NonFiniteError) as exc4:
        FrequencyData(W, CH, R, None, np.full((3, 4), np.nan))
    assert "coherence" in exc4.value.detail


def test_csv_header_rules_list_exactly_the_missing_columns() -> None:
    for header, missing in (("omega_rad_s,output,input,real", "['imag']"), ("omega_rad_s,output,input,imag", "['real']"),
                            ("output,input,magnitude,phase_deg", "['omega_rad_s']"),
                            ("output,input,x", "['omega_rad_s', 'real', 'imag']"),
                            ("omega_rad_s,output,input", "['real', 'imag']")):
        ncol = len(header.split(","))
        with pytest.raises(InvalidParameterError) as exc:
            parse_frf_csv(header + "\n" + ",".join(["1"] * ncol) + "\n")
        assert missing in exc.value.detail, (header, exc.value.detail)


def test_csv_cell_errors_name_line_and_column() -> None:
    with pytest.raises(InvalidParameterError) as exc:
        parse_frf_csv(H + "\n1,y,u,1,0\n2,y,u,q,0\n")
    assert exc.value.field == "real" and "line 3" in exc.value.detail
    with pytest.raises(InvalidParameterError) as exc:
        parse_frf_csv(H + ",std\n1,y,u,1,0,0.1\n2,y,u,1,0,q\n")
    assert exc.value.field == "std" and "line 3" in exc.value.detail and "'std'" in exc.value.detail


def test_csv_grid_messages() -> None:
    with pytest.raises(InvalidParameterError) as exc:
        parse_frf_csv(H + "\n1,y,u,1,0\n2,y,u,1,0\n2,y,u,1,0\n")
    assert "duplicated" in exc.value.detail and "not increasing" not in exc.value.detail and "y/u" in exc.value.detail
    with pytest.raises(InvalidParameterError) as exc:
        parse_frf_csv(H + "\n1,y,u,1,0\n2,y,u,1,0\n1,z,w,1,0\n3,z,w,1,0\n")
    assert "z/w" in exc.value.detail and "from y/u" in exc.value.detail


def test_levels_from_dict_sort_a_zero_level_first() -> None:
    one = {"omega_rad_s": [1.0], "channels": [{"output": "y", "input": "u", "real": [1.0], "imag": [0.0]}]}
    sets = from_dict({"levels": [{**one, "excitation_level": 0.5}, {**one, "excitation_level": 0.0}]})
    assert [s.excitation_level for s in sets] == [0.0, 0.5]


def test_from_dict_messages_name_the_entry() -> None:
    one = {"omega_rad_s": [1.0], "channels": [{"output": "y", "input": "u", "real": [1.0], "imag": [0.0]}]}
    cases = [
        ({"levels": [{**one, "excitation_level": 1}, one]}, "levels[1]"),
        (body(channels=[{"output": "y"}]), "channels[0]"),
        (body(channels=[{"output": "y", "input": "u", "real": [1.0, 2.0], "imag": [0.0]}]), "real has 2 points"),
        (body(channels=[{"output": "y", "input": "u", "magnitude": [1.0, 2.0]}]), "real and imag"),
        (body(channels=[{"output": "y", "input": "u", "real": ["a", 1.0], "imag": [0.0, 0.0]}]), "channels[0]"),
        (body(channels=[{"output": "y", "input": "u", "real": [1.0, 2.0], "imag": [0.0, 0.0], "std": [1.0]}]),
         "std has 1 points"),
        (body(channels=[{"output": "y", "input": "u", "real": [1.0], "imag": [0.0]}]), "values has 1 points"),
        (body(channels=[{"output": "y", "input": "u", "real": [1.0, 2.0], "imag": [0.0, 0.0], "std": [1.0, 1.0]},
                        {"output": "z", "input": "u", "real": [1.0, 2.0], "imag": [0.0, 0.0]}]), "std"),
    ]
    for b, needle in cases:
        with pytest.raises(EngineError) as exc:
            from_dict(b)
        assert needle in exc.value.detail, (needle, exc.value.detail)


def test_read_measurement_passes_the_file_name() -> None:
    import io

    import scipy.io

    buf = io.BytesIO()
    scipy.io.savemat(buf, {"w": np.array([[1.0, 3.0]]), "H": np.array([[2.0], [1.0]])}, format="4")
    (fd,) = read_measurement(buf.getvalue(), "v4.mat")
    np.testing.assert_array_equal(fd.response, [[2.0, 1.0]])
