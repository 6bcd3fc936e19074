"""Wide CSV written by hand, read back to the numbers written; the refusals; the writer (mutation tests)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.engine.core.errors import EngineError, NonFiniteError
from app.engine.core.fdata import FrequencyData
from app.engine.io.widecsv import is_wide_header, parse_wide_csv, write_wide_csv


def read(text: str, **opts: object) -> FrequencyData:
    (fd,) = parse_wide_csv(text, opts or None)
    return fd


def refused(text: str, **opts: object) -> EngineError:
    with pytest.raises(EngineError) as exc:
        parse_wide_csv(text, opts or None)
    return exc.value


def test_rectangular_and_polar_channels_with_coherence_and_std() -> None:
    text = ("omega_rad_s, a/u.real ,a/u.imag,b/u.mag,b/u.phase_deg,a/u.coherence,b/u.coherence,a/u.std,b/u.std\n"
            "10,1.5,-2,2,90,0.5,0.6,0.1,0.2\n\n"
            "20,0,0.25,3,-180,0.7,0.8,0.3,0.4\n , ,\n")
    fd = read(text)
    assert fd.channels == (("a", "u"), ("b", "u"))
    np.testing.assert_array_equal(fd.omega_rad_s, [10.0, 20.0])
    np.testing.assert_allclose(fd.response[0], [1.5 - 2j, 0.25j], rtol=1e-15)
    np.testing.assert_allclose(fd.response[1], [2j, -3.0], rtol=1e-15, atol=1e-15)
    np.testing.assert_array_equal(fd.coherence, [[0.5, 0.7], [0.6, 0.8]])
    np.testing.assert_array_equal(fd.std, [[0.1, 0.3], [0.2, 0.4]])
    assert fd.units == {"length": "m", "force": "N", "time": "s"} and fd.excitation_level is None


def test_hz_quantities_units_bom_and_channel_map() -> None:
    text = "\ufefff_hz,y/u.real,y/u.imag,y/u.std\n1,1,1,0.5\n2,2,0,1\n"
    w = 2 * math.pi * np.array([1.0, 2.0])
    fd = read(text, quantity="velocity", units={"length": "mm"}, channel_map={"u": "w"})
    np.testing.assert_allclose(fd.omega_rad_s, w, rtol=1e-15)
    np.testing.assert_allclose(fd.response[0], np.array([1 + 1j, 2.0]) / (1j * w), rtol=1e-15)
    np.testing.assert_allclose(fd.std[0], np.array([0.5, 1.0]) / w, rtol=1e-15)
    assert fd.units["length"] == "mm" and fd.channels == (("y", "w"),)
    fd = read(text, quantity="acceleration")
    np.testing.assert_allclose(fd.response[0], -np.array([1 + 1j, 2.0]) / w**2, rtol=1e-15)
    np.testing.assert_allclose(fd.std[0], np.array([0.5, 1.0]) / w**2, rtol=1e-15)
    fd = read(text, quantity="displacement")
    np.testing.assert_allclose(fd.response[0], [1 + 1j, 2.0], rtol=1e-15)
    np.testing.assert_allclose(fd.std[0], [0.5, 1.0], rtol=1e-15)


def test_a_zero_frequency_line_is_refused_or_dropped() -> None:
    text = "f_hz,y/u.real,y/u.imag,y/u.coherence\n0,5,5,0\n1,1,0,0.9\n2,2,0,0.8\n"
    assert refused(text).field == "f_hz"
    fd = read(text, drop_zero_frequency=True)
    np.testing.assert_allclose(fd.omega_rad_s, 2 * math.pi * np.array([1.0, 2.0]), rtol=1e-15)
    np.testing.assert_array_equal(fd.response[0], [1.0, 2.0])
    np.testing.assert_array_equal(fd.coherence[0], [0.9, 0.8])


@pytest.mark.parametrize("text,field", [
    ("", "file"),
    ("\n , \n", "file"),
    ("f_hz,y/u.real,y/u.real\n1,1,1\n", "file"),
    ("y/u.real,y/u.imag\n1,0\n", "omega_rad_s"),
    ("f_hz,omega_rad_s,y/u.real,y/u.imag\n1,6,1,0\n", "omega_rad_s"),
    ("f_hz,y/u.real,y/u.imag\n", "file"),
    ("f_hz,y/u.real,y/u.imag\n1,1\n", "file"),
    ("f_hz,y/u.real,y/u.imag\n1,1,0,5\n", "file"),
    ("f_hz,y/u.real,y/u.imag\n1,x,0\n", "y/u.real"),
    ("f_hz,y/u.real,y/u.imag\n1,1,inf\n", "y/u.imag"),
    ("f_hz,y/u.real,y/u.imag\n2,1,0\n1,1,0\n", "f_hz"),
    ("omega_rad_s,y/u.real,y/u.imag\n1,1,0\n1,1,0\n", "omega_rad_s"),
    ("f_hz,y/u.real,y/u.imag\n-1,1,0\n2,1,0\n", "f_hz"),
    ("f_hz,y/u.mag,y/u.phase_deg\n1,-1,0\n", "y/u.mag"),
    ("f_hz,y/u.real\n1,1\n", "y/u.imag"),
    ("f_hz,y/u.imag\n1,1\n", "y/u.real"),
    ("f_hz,y/u.mag\n1,1\n", "y/u.phase_deg"),
    ("f_hz,y/u.phase_deg\n1,1\n", "y/u.mag"),
    ("f_hz,y/u.coherence\n1,1\n", "y/u.real"),
    ("f_hz,y/u.real,y/u.imag,y/u.mag\n1,1,0,1\n", "y/u.real"),
    ("f_hz,y/u.real,y/u.imag,y/u.foo\n1,1,0,3\n", "y/u.foo"),
    ("f_hz,yu.real,y/u.imag\n1,1,0\n", "yu.real"),
    ("f_hz,y/u,y/u.imag\n1,1,0\n", "y/u"),
    ("f_hz, /u.real,y/u.imag\n1,1,0\n", "/u.real"),
    ("f_hz,y/ .real,y/u.imag\n1,1,0\n", "y/ .real"),
    ("f_hz,y/u/v.real,y/u/v.imag\n1,1,0\n", "y/u/v.real"),
    ("f_hz,a/u.real,a/u.imag,b/u.real,b/u.imag,a/u.coherence\n1,1,0,1,0,0.5\n", "b/u.coherence"),
    ("f_hz,a/u.real,a/u.imag,b/u.real,b/u.imag,b/u.std\n1,1,0,1,0,0.5\n", "a/u.std"),
])
def test_refusals_name_the_column(text: str, field: str) -> None:
    e = refused(text)
    assert e.field == field, (e.field, e.detail)


def test_cell_errors_name_the_line() -> None:
    e = refused("f_hz,y/u.real,y/u.imag\n1,1,0\n2,1,nan\n")
    assert isinstance(e, NonFiniteError) and "line 3" in e.detail
    e = refused("f_hz,y/u.real,y/u.imag\n1,1,0\n2,q,0\n")
    assert "line 3" in e.detail and "'q'" in e.detail
    e = refused("f_hz,y/u.real,y/u.imag\n1,1,0\n3,1,0\n2,1,0\n")
    assert "line 4" in e.detail
    e = refused("f_hz,y/u.real,y/u.imag\n1,1,0\n3,1\n")
    assert "line 3" in e.detail


@pytest.mark.parametrize("header,want", [
    (["f_hz", "y/u.real"], True), (["omega_rad_s", "y/u.mag"], True), (["f_hz", "y/u.std"], True),
    (["f_hz", "yu.real"], False), (["omega", "y/u.real"], False), (["f_hz", "y/u.other"], False),
    (["omega_rad_s", "output", "input", "real", "imag"], False), (["y/u.real", "f_hz"], True),
])
def test_is_wide_header(header: list[str], want: bool) -> None:
    assert is_wide_header(header) is want


def test_the_writer_gives_shortest_round_trip_text_by_hand() -> None:
    w = np.array([0.1, 2.0 / 3.0])
    resp = np.array([[1 / 3 + 0.2j, -1e-300 + 0j], [complex(5.0, -0.0), 1.0 + 1e10j]])
    fd = FrequencyData(w, (("y", "u"), ("z", "w")), resp, np.array([[0.1, 0.2], [0.3, 0.4]]),
                       np.array([[0.5, 0.6], [0.7, 1.0]]))
    text = write_wide_csv(fd)
    lines = text.split("\n")
    assert lines[0] == "omega_rad_s,y/u.real,y/u.imag,y/u.coherence,y/u.std,z/w.real,z/w.imag,z/w.coherence,z/w.std"
    assert lines[1] == f"0.1,{1 / 3!r},0.2,0.5,0.1,5.0,-0.0,0.7,0.3"
    assert lines[2] == f"{2.0 / 3.0!r},-1e-300,0.0,0.6,0.2,1.0,10000000000.0,1.0,0.4"
    assert lines[3:] == [""]
    back = read(text)
    np.testing.assert_array_equal(back.response, resp)
    np.testing.assert_array_equal(back.omega_rad_s, w)
    np.testing.assert_array_equal(back.std, fd.std)
    np.testing.assert_array_equal(back.coherence, fd.coherence)
    plain = write_wide_csv(FrequencyData(w, (("y", "u"),), resp[:1]))
    assert plain.split("\n")[0] == "omega_rad_s,y/u.real,y/u.imag"
    assert plain.split("\n")[1] == f"0.1,{1 / 3!r},0.2"


def test_dots_and_a_leading_x_in_channel_names() -> None:
    text = "f_hz,y.1/u.real,y.1/u.imag\n1,2,3\n"
    assert is_wide_header(["f_hz", "y.1/u.real"]) is True
    assert is_wide_header(["f_hz", "y/u", "y/u.real"]) is True
    fd = read(text)
    assert fd.channels == (("y.1", "u"),)
    np.testing.assert_array_equal(fd.response, [[2 + 3j]])
    fd = read("Xa/u.real,Xa/u.imag,f_hz\n1,2,3\n")
    assert fd.channels == (("Xa", "u"),)
    np.testing.assert_array_equal(fd.response, [[1 + 2j]])


def test_mixed_part_sets_are_refused() -> None:
    for text in ("f_hz,y/u.real,y/u.mag,y/u.phase_deg\n1,1,1,0\n", "f_hz,y/u.imag,y/u.mag,y/u.phase_deg\n1,1,1,0\n"):
        e = refused(text)
        assert e.field == "y/u.real" and "y/u" in e.detail


def test_a_zero_magnitude_is_read() -> None:
    fd = read("f_hz,y/u.mag,y/u.phase_deg\n1,0,30\n2,2,0\n")
    np.testing.assert_array_equal(fd.response, [[0.0, 2.0]])


def test_the_messages_name_lines_values_and_columns() -> None:
    e = refused("f_hz,y/u.real,y/u.imag\n1,1,0\n1.5,1,0\n1.2,1,0\n")
    assert "line 4" in e.detail and "1.2" in e.detail and "1.5" in e.detail
    e = refused("f_hz,y/u.real,y/u.imag\n-1,1,0\n2,1,0\n")
    assert "-1" in e.detail
    e = refused("f_hz,y/u.mag,y/u.phase_deg\n1,-1,0\n")
    assert "y/u.mag" in e.detail
    e = refused("f_hz,a/u.real,a/u.imag,b/u.real,b/u.imag,b/u.std\n1,1,0,1,0,0.5\n")
    assert "a/u" in e.detail and ".std" in e.detail
    e = refused("f_hz,y/u.real,y/u.imag,y/u.foo\n1,1,0,3\n")
    assert "'y/u.foo'" in e.detail
    e = refused("f_hz,y/u.real\n1,1\n")
    assert "y/u.imag" in e.detail
    e = refused("f_hz,omega_rad_s,y/u.real,y/u.imag\n1,6,1,0\n")
    assert "'f_hz'" in e.detail and "'omega_rad_s'" in e.detail
    e = refused("f_hz,y/u.real,y/u.real\n1,1,1\n")
    assert "y/u.real" in e.detail
