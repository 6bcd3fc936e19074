"""Measurement readers: UFF 58 (files written by pyuff itself), .mat (scipy.io), wide CSV.

Every file is generated here from a known model; the receptance read back is checked
against the model's own response, evaluated independently at the frequencies in the file.
"""

from __future__ import annotations

import io

import numpy as np
import pytest
import pyuff
import scipy.io

from app.engine.core.errors import EngineError
from app.engine.core.fdata import read_measurement
from app.engine.core.frequency import frequency_response
from app.engine.io.detect import detect_format
from app.engine.io.export import export_measurement
from app.engine.io.uff import _write
from tests.helpers import lightly_damped

SYS = lightly_damped(2, seed=3, omega_range_rad_s=(200.0, 900.0))  # inputs u, w; outputs y_a, y_t; mm/N
F_HZ = np.linspace(5.0, 250.0, 300)
W = 2 * np.pi * F_HZ
G = frequency_response(SYS, W)  # (p, m, F) in mm/N


def _rec(k_out: int, k_in: int, quantity: str, *, binary: int = 1, **over: object) -> dict:
    power = {"displacement": 0, "velocity": 1, "acceleration": 2}[quantity]
    spec = {"displacement": 8, "velocity": 11, "acceleration": 12}[quantity]
    unit = {"displacement": "mm", "velocity": "mm/s", "acceleration": "m/s^2"}[quantity]
    scale = 1e-3 if quantity == "acceleration" else 1.0  # m/s^2 from mm
    data = G[k_out, k_in] * (1j * W) ** power * scale
    kw = dict(func_type=4, rsp_node=10 + k_out, rsp_dir=1, ref_node=1 + k_in, ref_dir=-3, data=data, x=F_HZ,
              ordinate_spec_data_type=spec, orddenom_spec_data_type=13, abscissa_spec_data_type=18,
              ordinate_axis_units_lab=unit, orddenom_axis_units_lab="N", abscissa_axis_units_lab="Hz",
              binary=binary)
    kw.update(over)
    return pyuff.prepare_58(**kw)


def _coh(k_out: int, k_in: int, values: np.ndarray, **over: object) -> dict:
    kw = dict(func_type=6, rsp_node=10 + k_out, rsp_dir=1, ref_node=1 + k_in, ref_dir=-3, data=values, x=F_HZ,
              abscissa_spec_data_type=18, ordinate_spec_data_type=0, orddenom_spec_data_type=0, binary=1)
    kw.update(over)
    return pyuff.prepare_58(**kw)


@pytest.mark.parametrize("quantity", ["displacement", "velocity", "acceleration"])
@pytest.mark.parametrize("binary", [0, 1])
def test_uff58_to_receptance_in_declared_units(quantity: str, binary: int) -> None:
    coh = np.linspace(0.5, 0.99, F_HZ.size)
    recs = [_rec(o, i, quantity, binary=binary) for o in range(2) for i in range(2)] + [
        _coh(o, i, coh, binary=binary) for o in range(2) for i in range(2)]
    data = _write(recs)
    assert detect_format(data) == "uff58"
    (fd,) = read_measurement(data, "anything.txt", {"units": {"length": "mm"}})
    assert fd.channels == (("10:+1", "1:-3"), ("10:+1", "2:-3"), ("11:+1", "1:-3"), ("11:+1", "2:-3"))
    assert fd.units["length"] == "mm"
    np.testing.assert_allclose(fd.omega_rad_s, 2 * np.pi * F_HZ, rtol=1e-5 if binary == 0 else 1e-15)
    want = frequency_response(SYS, fd.omega_rad_s)  # at the frequencies as stored in the file
    got = fd.response.reshape(2, 2, -1)
    # ASCII records carry 12 significant digits but a 6-digit abscissa, which the division by
    # (j omega)^k uses: relative 1e-5 there; binary records are exact
    rtol = 1e-12 if binary else (1e-10 if quantity == "displacement" else 3e-5)
    for o in range(2):
        for i in range(2):
            np.testing.assert_allclose(got[o, i], want[o, i] if binary else G[o, i], rtol=rtol)
    np.testing.assert_allclose(fd.coherence, np.tile(coh, (4, 1)), rtol=1e-12)
    # in metres the same data is 1000 times smaller
    (fd_m,) = read_measurement(data, None, {"units": {"length": "m"}})
    np.testing.assert_allclose(fd_m.response, fd.response * 1e-3, rtol=1e-14)


def test_uff58_entity_names_and_channel_map() -> None:
    data = _write([_rec(1, 1, "displacement", rsp_ent_name="tip", ref_ent_name="shaker"),
                   _rec(0, 1, "displacement")])
    (fd,) = read_measurement(data, None, {"units": {"length": "mm"}, "channel_map": {"shaker": "w", "10:+1": "y_a"}})
    # the second record has no entity names: its DOF names; only the mapped ones change
    assert fd.channels == (("tip", "w"), ("y_a", "2:-3"))
    with pytest.raises(EngineError) as exc:
        read_measurement(data, None, {"channel_map": {"12:+1": "w"}})
    assert exc.value.field == "channel_map" and "12:+1" in exc.value.detail


def _refused(data: bytes, options: dict | None = None) -> EngineError:
    with pytest.raises(EngineError) as exc:
        read_measurement(data, None, options)
    return exc.value


def test_uff58_refusal_catalogue() -> None:
    ok = _rec(0, 0, "displacement")
    # wrong record type: a time response (function type 1)
    e = _refused(_write([ok, _rec(1, 0, "displacement", func_type=1)]))
    assert e.field == "record[2].func_type" and "time response" in e.detail
    # missing ordinate unit
    e = _refused(_write([ok, _rec(1, 0, "velocity", ordinate_axis_units_lab="NONE")]))
    assert e.field == "record[2].ordinate_axis_units_lab"
    # data type and unit disagree
    e = _refused(_write([_rec(0, 0, "acceleration", ordinate_axis_units_lab="mm")]))
    assert e.field == "record[1].ordinate_axis_units_lab" and "acceleration" in e.detail
    # missing force unit
    e = _refused(_write([_rec(0, 0, "displacement", orddenom_axis_units_lab="NONE")]))
    assert e.field == "record[1].orddenom_axis_units_lab"
    # mixed grids
    e = _refused(_write([ok, _rec(1, 0, "displacement", x=F_HZ * 1.01)]))
    assert e.field == "record[2].x" and "different frequency grid" in e.detail
    # NaN
    # (pyuff writes NaN as 0, so put a NaN into an ASCII file as analyser software may)
    marked = G[0, 0].copy()
    marked[7] = 1.25 + 0.5j
    text = _write([_rec(0, 0, "displacement", data=marked, binary=0)])
    assert text.count(b"1.25000000000e+00") == 1
    e = _refused(text.replace(b"1.25000000000e+00", b"              NaN"))
    assert e.field == "record[1].data" and "point 8" in e.detail
    # non-increasing frequency
    x = F_HZ.copy()
    x[[10, 11]] = x[[11, 10]]
    e = _refused(_write([_rec(0, 0, "displacement", x=x)]))
    assert e.field == "record[1].x" and "not increasing" in e.detail
    # a time abscissa
    e = _refused(_write([_rec(0, 0, "displacement", abscissa_spec_data_type=17)]))
    assert e.field == "record[1].abscissa_spec_data_type"
    # a repeated channel
    e = _refused(_write([ok, _rec(0, 0, "displacement")]))
    assert e.field == "record[2].rsp_node"
    # coherence for some channels only, and coherence without its FRF
    coh = np.full(F_HZ.size, 0.9)
    e = _refused(_write([ok, _rec(1, 0, "displacement"), _coh(0, 0, coh)]))
    assert "for some channels" in e.detail
    e = _refused(_write([ok, _coh(1, 1, coh)]))
    assert e.field == "record[2].rsp_node" and "no FRF" in e.detail
    # quantity given but contradicting the records
    e = _refused(_write([ok]), {"quantity": "velocity"})
    assert e.field == "quantity"
    # a 0 Hz line: refused, or dropped on request
    x0 = np.concatenate([[0.0], F_HZ[1:]])
    zero = _write([_rec(0, 0, "acceleration", x=x0, data=np.concatenate([[0.0], (G[0, 0] * (1j * W) ** 2)[1:]]) * 1e-3)])
    e = _refused(zero)
    assert e.field == "record[1].x" and "drop_zero_frequency" in e.detail
    (fd,) = read_measurement(zero, None, {"drop_zero_frequency": True, "units": {"length": "mm"}})
    np.testing.assert_allclose(fd.response[0], G[0, 0, 1:], rtol=1e-12)
    # no dataset 58 at all
    e = _refused(_write([pyuff.prepare_15(node_nums=[1, 2], def_cs=[0, 0], disp_cs=[0, 0], color=[1, 1],
                                          x=[0.0, 1.0], y=[0.0, 0.0], z=[0.0, 0.0])]))
    assert e.field == "file" and "no dataset 58" in e.detail


def test_uff58_written_and_read_back_bit_exact() -> None:
    data = _write([_rec(o, i, "velocity") for o in range(2) for i in range(2)])
    (fd,) = read_measurement(data, None, {"units": {"length": "mm"}, "channel_map": {
        "10:+1": "y_a", "11:+1": "y_t", "1:-3": "u", "2:-3": "w"}})
    back, _, _ = export_measurement([fd], "uff58")
    (fd2,) = read_measurement(back, None, {"units": {"length": "mm"}})
    assert fd2.channels == fd.channels
    np.testing.assert_allclose(fd2.omega_rad_s, fd.omega_rad_s, rtol=1e-15)
    np.testing.assert_array_equal(fd2.response, fd.response)
    for fmt in ("csv", "csv-wide"):
        text, _, _ = export_measurement([fd], fmt)
        (fd3,) = read_measurement(text, None, {"units": {"length": "mm"}})
        np.testing.assert_array_equal(fd3.response, fd.response)
        np.testing.assert_array_equal(fd3.omega_rad_s, fd.omega_rad_s)


def _mat(**variables: object) -> bytes:
    buf = io.BytesIO()
    scipy.io.savemat(buf, variables)
    return buf.getvalue()


def test_mat_measurement_accelerance_in_hz() -> None:
    H = np.transpose(G * (1j * W) ** 2, (2, 0, 1))  # (F, outputs, inputs), mm/s^2 per N
    names = np.empty((2, 1), dtype=object)
    names[:, 0] = ["y_a", "y_t"]
    coh = np.full(H.shape, 0.95)
    data = _mat(f=F_HZ, H=H, outputs=names, inputs=np.array(["u", "w"], dtype=object), coherence=coh)
    assert detect_format(data) == "mat"
    (fd,) = read_measurement(data, None, {"units": {"length": "mm"}, "quantity": "acceleration"})
    assert fd.channels == (("y_a", "u"), ("y_a", "w"), ("y_t", "u"), ("y_t", "w"))
    np.testing.assert_allclose(fd.response.reshape(2, 2, -1), G, rtol=1e-12)
    np.testing.assert_allclose(fd.coherence, 0.95)
    # w in rad/s, one input (MATLAB drops the trailing singleton dimension): (F, outputs)
    (fd1,) = read_measurement(_mat(w=W, H=H[:, :, 1]), None, {"units": {"length": "mm"}, "quantity": "acceleration"})
    assert fd1.channels == (("y1", "u1"), ("y2", "u1"))
    np.testing.assert_allclose(fd1.response, G[:, 1], rtol=1e-12)


def test_mat_refusal_catalogue() -> None:
    H = np.transpose(G, (2, 0, 1))
    cases = [
        (_mat(H=H), {}, "f"),
        (_mat(f=F_HZ, w=W, H=H), {}, "frequency_variable"),
        (_mat(freq=F_HZ, H=H), {"frequency_variable": "freq"}, "frequency_unit"),
        (_mat(f=F_HZ), {}, "H"),
        (_mat(f=F_HZ, H=H[:-1]), {}, "H"),
        (_mat(f=F_HZ[::-1], H=H), {}, "f"),
        (_mat(f=F_HZ, H=np.where(np.arange(F_HZ.size)[:, None, None] == 3, np.nan, H)), {}, "H"),
        (_mat(f=F_HZ, H=H, outputs=np.array(["a", "b", "c"], dtype=object)), {}, "outputs"),
        (_mat(f=F_HZ, H=H, coherence=np.ones((3, 2, 2))), {}, "coherence"),
        (b"MATLAB 7.3 MAT-file, Platform: GLNXA64" + b" " * 90 + b"\x00" * 400 + b"\x89HDF\r\n\x1a\n", {}, "file"),
    ]
    for data, opts, field in cases:
        e = _refused(data, opts)
        assert e.field == field, (field, e.field, e.detail)
    assert "v7.3" in _refused(cases[-1][0]).detail


def test_wide_csv_mobility_polar_and_refusals() -> None:
    g = G[1, 1] * (1j * W)  # mobility, mm/s per N
    rows = ["f_hz,y_t/w.mag,y_t/w.phase_deg,y_t/w.coherence"] + [
        f"{float(f)!r},{float(abs(v))!r},{float(np.degrees(np.angle(v)))!r},0.9" for f, v in zip(F_HZ, g, strict=True)]
    data = ("\n".join(rows) + "\n").encode()
    assert detect_format(data) == "csv-wide"
    (fd,) = read_measurement(data, None, {"units": {"length": "mm"}, "quantity": "velocity"})
    assert fd.channels == (("y_t", "w"),)
    np.testing.assert_allclose(fd.response[0], G[1, 1], rtol=1e-12)
    bad = {
        "f_hz,omega_rad_s,y/u.real,y/u.imag\n1,6,1,0\n": "omega_rad_s",
        "f_hz,y/u.real\n1,1\n": "y/u.imag",
        "f_hz,y/u.real,y/u.imag,y/u.foo\n1,1,0,3\n": "file",
        "f_hz,y/u.real,y/u.imag\n1,1,0\n1,2,0\n": "f_hz",
        "f_hz,y/u.real,y/u.imag\n1,nan,0\n": "y/u.real",
        "f_hz,y/u.real,y/u.imag\n1,abc,0\n": "y/u.real",
    }
    for text, field in bad.items():
        e = _refused(text.encode())
        assert e.field == field or (field == "file" and e.field in ("file", "y/u.foo")), (text, e.field)


def test_json_measurement_as_saved_from_the_api() -> None:
    """A saved ``GET /api/v1/measurements/{id}`` answer reads as a file (summary keys, ``levels: null``)."""
    import json

    body = {"id": 4, "name": "m", "outputs": ["y"], "inputs": ["u"], "points": 2, "levels": None,
            "omega_rad_s": [1.0, 2.0], "units": {"length": "mm"},
            "channels": [{"output": "y", "input": "u", "real": [1.0, 0.5], "imag": [0.0, -0.5]}]}
    data = json.dumps(body).encode()
    assert detect_format(data) == "json"
    (fd,) = read_measurement(data, None, {"quantity": "velocity", "channel_map": {"u": "w"}})
    assert fd.channels == (("y", "w"),) and fd.units["length"] == "mm"
    np.testing.assert_allclose(fd.response[0], np.array([1.0, 0.5 - 0.5j]) / (1j * np.array([1.0, 2.0])))
