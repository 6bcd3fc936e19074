"""The format from the content, and read_measurement's routing and conversions (mutation tests).

Each file is written here by hand (CSV and JSON text, a hand-formatted UFF 58 record) or by
scipy.io.savemat; the values read back are checked against the numbers written.
"""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
import scipy.io

from app.engine.core.errors import EngineError, InvalidParameterError
from app.engine.io.detect import detect_format, read_measurement
from tests.engine.io.test_uff_mutants import uff58

LONG = "omega_rad_s,output,input,real,imag\n1,y,u,1,0\n2,y,u,0.5,-0.5\n"
WIDE = "f_hz,y/u.real,y/u.imag\n1,1,0\n2,0.5,-0.5\n"


def mat(**variables: object) -> bytes:
    buf = io.BytesIO()
    scipy.io.savemat(buf, variables)
    return buf.getvalue()


def mat4(**variables: object) -> bytes:
    buf = io.BytesIO()
    scipy.io.savemat(buf, variables, format="4")
    return buf.getvalue()


@pytest.mark.parametrize("data,name,want", [
    (LONG.encode(), None, "csv"),
    (WIDE.encode(), None, "csv-wide"),
    (("\ufeff" + WIDE).encode(), None, "csv-wide"),
    (b"  \n {\"omega_rad_s\": []}", None, "json"),
    (b"{}", "x.csv", "json"),
    (b"MATLAB 5.0 MAT-file, rest", None, "mat"),
    (b"MATLAB 7.3 MAT-file, rest", None, "mat"),
    (b"    -1\n    58\n", None, "uff58"),
    (b"  -1\r\n  58b \n", None, "uff58"),
    (b"\n    -1\n   151\n", "x.csv", "uff58"),
    (b"omega_rad_s,output\n", "data.MAT", "mat"),
    (b"\x00\x01\x02\xff", "m.mat", "mat"),
    (b"a,b\n1,2\n", "x.uff", "csv"),
    (b"omega_rad_s,y.real\n", None, "csv"),
    (b"y/u.real,y/u.imag\n", None, "csv"),
])
def test_detect_format(data: bytes, name: str | None, want: str) -> None:
    assert detect_format(data, name) == want


def test_the_mat_and_uff_headers_decide_before_the_name() -> None:
    assert detect_format(mat(f=np.array([1.0])), "x.csv") == "mat"
    assert detect_format(uff58(), "x.mat") == "uff58"
    # a MAT v4 file has no header: the name decides
    v4 = mat4(f=np.array([1.0]))
    assert detect_format(v4, "x.mat") == "mat"


@pytest.mark.parametrize("data", [b"", b"   \n  "])
def test_an_empty_file_is_refused(data: bytes) -> None:
    with pytest.raises(InvalidParameterError) as exc:
        detect_format(data)
    assert exc.value.field == "file"


def test_binary_content_without_a_known_header_is_refused() -> None:
    with pytest.raises(InvalidParameterError) as exc:
        detect_format(b"\xff\xfe\x00garbage\x80", "x.bin")
    assert exc.value.field == "file"
    with pytest.raises(InvalidParameterError) as exc:
        read_measurement(b"\xff\xfe\x00garbage\x80", None, {"format": "csv"})
    assert exc.value.field == "file"


def test_only_the_first_kilobyte_is_looked_at_for_headers() -> None:
    # a UFF delimiter after 1024 bytes of blanks does not make the file UFF
    assert detect_format(b" " * 1100 + b"-1\n58\n", None) == "csv"


def refused(data: bytes, options: dict | None = None, name: str | None = None) -> EngineError:
    with pytest.raises(EngineError) as exc:
        read_measurement(data, name, options)
    return exc.value


def test_read_long_csv_with_quantity_and_std() -> None:
    text = "omega_rad_s,output,input,real,imag,std\n1,y,u,1,0,0.5\n2,y,u,0.5,-0.5,0.25\n"
    (fd,) = read_measurement(text.encode())
    np.testing.assert_allclose(fd.response[0], [1.0, 0.5 - 0.5j], rtol=1e-15)
    np.testing.assert_allclose(fd.std[0], [0.5, 0.25], rtol=1e-15)
    (fd,) = read_measurement(text.encode(), None, {"quantity": "acceleration", "units": {"length": "mm"}})
    w = np.array([1.0, 2.0])
    np.testing.assert_allclose(fd.response[0], -np.array([1.0, 0.5 - 0.5j]) / w**2, rtol=1e-15)
    np.testing.assert_allclose(fd.std[0], np.array([0.5, 0.25]) / w**2, rtol=1e-15)
    assert fd.units["length"] == "mm"
    (fd,) = read_measurement(text.encode(), None, {"quantity": "velocity"})
    np.testing.assert_allclose(fd.response[0], np.array([1.0, 0.5 - 0.5j]) / (1j * w), rtol=1e-15)
    np.testing.assert_allclose(fd.std[0], np.array([0.5, 0.25]) / w, rtol=1e-15)
    (fd,) = read_measurement(text.encode(), None, {"quantity": "displacement"})
    np.testing.assert_allclose(fd.std[0], [0.5, 0.25], rtol=1e-15)
    (fd,) = read_measurement(LONG.encode(), None, {"quantity": "velocity", "channel_map": {"u": "w"}})
    assert fd.std is None and fd.channels == (("y", "w"),)


def test_read_long_csv_levels() -> None:
    text = ("omega_rad_s,output,input,real,imag,excitation_level\n1,y,u,1,0,2\n2,y,u,3,0,2\n"
            "1,y,u,4,0,1\n2,y,u,5,0,1\n")
    sets = read_measurement(text.encode(), None, {"quantity": "velocity"})
    assert [s.excitation_level for s in sets] == [1.0, 2.0]
    np.testing.assert_allclose(sets[0].response[0], np.array([4.0, 5.0]) / (1j * np.array([1.0, 2.0])))
    np.testing.assert_allclose(sets[1].response[0], np.array([1.0, 3.0]) / (1j * np.array([1.0, 2.0])))


def test_read_routes_wide_csv_uff_and_mat() -> None:
    (fd,) = read_measurement(WIDE.encode(), None, {"quantity": "velocity"})
    np.testing.assert_allclose(fd.omega_rad_s, 2 * np.pi * np.array([1.0, 2.0]), rtol=1e-15)
    np.testing.assert_allclose(fd.response[0], np.array([1.0, 0.5 - 0.5j]) / (1j * fd.omega_rad_s), rtol=1e-15)
    (fd,) = read_measurement(uff58(), None, {"units": {"length": "mm"}})
    np.testing.assert_allclose(fd.response[0], [1 + 2j, -0.5 + 0.25j, 3e-4 - 1e-5j], rtol=1e-15)
    H = np.array([2.0 + 1j, 1.0 - 1j])
    (fd,) = read_measurement(mat(w=np.array([1.0, 3.0]), H=H))
    np.testing.assert_allclose(fd.omega_rad_s, [1.0, 3.0]) and np.testing.assert_allclose(fd.response[0], H)
    (fd,) = read_measurement(mat4(w=np.array([[1.0, 3.0]]), H=H.reshape(2, 1)), "v4.mat")
    np.testing.assert_allclose(fd.response[0], H)


def test_a_forced_format_overrides_detection() -> None:
    # a wide header read as the long format lacks its columns
    e = refused(WIDE.encode(), {"format": "csv"})
    assert e.field == "file"
    (fd,) = read_measurement(WIDE.encode(), None, {"format": "csv-wide"})
    assert fd.channels == (("y", "u"),)
    assert refused(LONG.encode(), {"format": "uff58"}).field == "file"
    assert refused(LONG.encode(), {"format": "mat"}).field == "file"
    assert refused(LONG.encode(), {"format": "json"}).field == "file"
    (fd,) = read_measurement(json.dumps({"omega_rad_s": [1.0], "channels": [
        {"output": "y", "input": "u", "real": [1.0], "imag": [2.0]}]}).encode(), None, {"format": "json"})
    np.testing.assert_allclose(fd.response[0], [1 + 2j])


def test_text_formats_refuse_nul_and_non_utf8() -> None:
    assert refused(b"omega_rad_s,output,input,real,imag\n1,y,u,1\x00,0\n").field == "file"
    assert refused(b"f_hz,y/u.real,y/u.imag\n1,\xff,0\n", {"format": "csv-wide"}).field == "file"


def test_json_bodies() -> None:
    body = {"omega_rad_s": [1.0, 2.0], "channels": [{"output": "y", "input": "u", "real": [1.0, 0.5],
                                                     "imag": [0.0, -0.5], "std": [0.1, 0.2]}]}
    (fd,) = read_measurement(json.dumps(body).encode(), None, {"quantity": "acceleration"})
    w = np.array([1.0, 2.0])
    np.testing.assert_allclose(fd.response[0], -np.array([1.0, 0.5 - 0.5j]) / w**2, rtol=1e-15)
    np.testing.assert_allclose(fd.std[0], np.array([0.1, 0.2]) / w**2, rtol=1e-15)
    # units of the file, replaced by the options' when given
    (fd,) = read_measurement(json.dumps({**body, "units": {"length": "mm"}}).encode())
    assert fd.units["length"] == "mm"
    (fd,) = read_measurement(json.dumps({**body, "units": {"length": "mm"}}).encode(), None,
                             {"units": {"length": "um"}})
    assert fd.units["length"] == "um"
    # a saved answer: summary keys dropped, levels null dropped, levels given kept
    saved = {**body, "name": "m", "description": "d", "rig_id": 3, "meta": {}, "id": 7, "outputs": ["y"],
             "inputs": ["u"], "points": 2, "omega_min_rad_s": 1.0, "omega_max_rad_s": 2.0, "n_levels": 1,
             "excitation_levels": [], "created_at": "2026", "levels": None}
    (fd,) = read_measurement(json.dumps(saved).encode())
    np.testing.assert_allclose(fd.response[0], [1.0, 0.5 - 0.5j])
    lv = {"levels": [{"excitation_level": 2.0, **body}, {"excitation_level": 1.0, **body}]}
    sets = read_measurement(json.dumps(lv).encode())
    assert [s.excitation_level for s in sets] == [1.0, 2.0]
    e = refused(json.dumps({**body, "levels": []}).encode())
    assert e.field == "levels"
    e = refused(b"{not json")
    assert e.field == "file" and "line 1" in e.detail
    e = refused(b"[1, 2]", {"format": "json"})
    assert e.field == "file"
    e = refused(json.dumps({**body, "levels": 0}).encode())
    assert e.field == "levels"


def test_a_forced_text_format_names_itself_when_the_bytes_are_not_utf8() -> None:
    e = refused(b"f_hz,y/u.real,y/u.imag\n1,\xff,0\n", {"format": "csv-wide"})
    assert "csv-wide" in e.detail
