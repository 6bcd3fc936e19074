"""UFF dataset 58 read from records written by hand per the SDRC layout (mutation tests).

The records are formatted here field by field (record 6: ``2(I5,I10),2(1X,10A1,I10,I4)``,
record 7: ``3I10,3E13.5``, records 8 to 11: ``I10,3I5,2(1X,20A1)``, record 12:
``E13.5,2E20.12`` per point for uneven complex double data, ``4E20.12`` for even, and
``2(E13.5,E20.12)`` for real double), independent of pyuff's writer; the values read back
are checked against the numbers written, converted by the unit factors and (j omega)^k.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.engine.core.errors import EngineError, NonFiniteError
from app.engine.io.uff import (
    STANDARD_GRAVITY,
    UffRecordError,
    parse_ordinate_unit,
    read_uff58,
    write_uff58,
)

X = (1.5, 2.0, 12.25)
V = (1 + 2j, -0.5 + 0.25j, 3e-4 - 1e-5j)


def uff58(func_type: int = 4, rsp: tuple[str, int, int] = ("", 10, 1), ref: tuple[str, int, int] = ("", 1, -3),
          x: tuple[float, ...] = X, data: tuple[complex | float, ...] = V, ord_spec: int = 8,
          ord_unit: str = "mm", den_spec: int = 13, den_unit: str = "N", absc_spec: int = 18,
          absc_unit: str = "Hz", even: tuple[float, float] | None = None, real: bool = False) -> bytes:
    """One ASCII dataset 58 record, written by hand (records 1 to 12 of the SDRC layout)."""
    cplx = not real
    ord_type = 6 if cplx else 4
    lines = ["    -1", "    58", "id1", "id2", "NONE", "id4", "id5"]
    lines.append(f"{func_type:5d}{1:10d}{0:5d}{0:10d} {rsp[0]:<10}{rsp[1]:10d}{rsp[2]:4d} "
                 f"{ref[0]:<10}{ref[1]:10d}{ref[2]:4d}")
    spacing, xmin, dx = (0, 0.0, 0.0) if even is None else (1, even[0], even[1])
    lines.append(f"{ord_type:10d}{len(data):10d}{spacing:10d}{xmin:13.5E}{dx:13.5E}{0.0:13.5E}")
    for spec, unit in ((absc_spec, absc_unit), (ord_spec, ord_unit), (den_spec, den_unit), (0, "NONE")):
        lines.append(f"{spec:10d}{0:5d}{0:5d}{0:5d} {'NONE':<20} {unit:<20}")
    if cplx and even is None:
        lines += [f"{xv:13.5E}{complex(v).real:20.12E}{complex(v).imag:20.12E}" for xv, v in zip(x, data, strict=True)]
    elif cplx:
        flat = [p for v in data for p in (complex(v).real, complex(v).imag)]
        lines += ["".join(f"{p:20.12E}" for p in flat[k:k + 4]) for k in range(0, len(flat), 4)]
    else:
        lines += [f"{xv:13.5E}{float(v):20.12E}" for xv, v in zip(x, data, strict=True)]
    lines.append("    -1")
    return ("\n".join(lines) + "\n").encode()


def coh58(data: tuple[float, ...] = (0.5, 0.9, 1.0), **kw: object) -> bytes:
    return uff58(func_type=6, data=data, ord_spec=0, ord_unit="NONE", den_spec=0, den_unit="NONE", real=True,
                 **kw)  # type: ignore[arg-type]


def read(data: bytes, **opts: object) -> object:
    (fd,) = read_uff58(data, opts or None)
    return fd


def refused(data: bytes, **opts: object) -> EngineError:
    with pytest.raises(EngineError) as exc:
        read_uff58(data, opts or None)
    return exc.value


W = 2 * math.pi * np.array(X)


def test_a_hand_written_frf_and_coherence_read_back_in_si() -> None:
    fd = read(uff58() + coh58())
    assert fd.channels == (("10:+1", "1:-3"),)
    np.testing.assert_allclose(fd.omega_rad_s, W, rtol=1e-15)
    np.testing.assert_allclose(fd.response[0], np.array(V) * 1e-3, rtol=1e-15)  # mm/N in m/N
    np.testing.assert_allclose(fd.coherence[0], [0.5, 0.9, 1.0], rtol=1e-15)
    assert fd.units == {"length": "m", "force": "N", "time": "s"} and fd.std is None
    assert fd.excitation_level is None


def test_declared_units_and_force_units() -> None:
    fd = read(uff58(ord_unit="m", den_unit="kN"), units={"length": "mm", "force": "N"})
    # 1 m/kN = 1e3 mm / 1e3 N = 1 mm/N
    np.testing.assert_allclose(fd.response[0], V, rtol=1e-15)
    assert fd.units["length"] == "mm"
    fd = read(uff58(ord_unit="in", den_unit="lbf"))
    np.testing.assert_allclose(fd.response[0], np.array(V) * 0.0254 / 4.4482216152605, rtol=1e-15)
    fd = read(uff58(ord_unit="um/N", den_unit="NONE"), units={"force": "kN"})
    np.testing.assert_allclose(fd.response[0], np.array(V) * 1e-6 * 1e3, rtol=1e-15)
    fd = read(uff58(ord_unit="mm/N", den_unit="N"))
    np.testing.assert_allclose(fd.response[0], np.array(V) * 1e-3, rtol=1e-15)


def test_velocity_and_acceleration_become_receptance() -> None:
    fd = read(uff58(ord_spec=11, ord_unit="mm/s"))
    np.testing.assert_allclose(fd.response[0], np.array(V) * 1e-3 / (1j * W), rtol=1e-14)
    fd = read(uff58(ord_spec=12, ord_unit="m/s^2"))
    np.testing.assert_allclose(fd.response[0], -np.array(V) / W**2, rtol=1e-14)
    fd = read(uff58(ord_spec=12, ord_unit="g"), quantity="acceleration")
    np.testing.assert_allclose(fd.response[0], -np.array(V) * STANDARD_GRAVITY / W**2, rtol=1e-14)
    fd = read(uff58(ord_spec=0, ord_unit="m/s2"))  # unknown data type: the label decides
    np.testing.assert_allclose(fd.response[0], -np.array(V) / W**2, rtol=1e-14)
    fd = read(uff58(ord_spec=1, ord_unit="mm/s", den_spec=0))
    np.testing.assert_allclose(fd.response[0], np.array(V) * 1e-3 / (1j * W), rtol=1e-14)


def test_rad_s_abscissa_even_spacing_and_unknown_abscissa_type_with_a_unit() -> None:
    fd = read(uff58(absc_unit="rad/s"))
    np.testing.assert_allclose(fd.omega_rad_s, X, rtol=1e-15)
    fd = read(uff58(absc_spec=0, absc_unit="Hz"))
    np.testing.assert_allclose(fd.omega_rad_s, W, rtol=1e-15)
    fd = read(uff58(absc_spec=1, absc_unit="rad/s"))
    np.testing.assert_allclose(fd.omega_rad_s, X, rtol=1e-15)
    data = tuple(complex(k, -k) for k in range(1, 6))
    fd = read(uff58(even=(1.0, 0.5), data=data, x=()))
    np.testing.assert_allclose(fd.omega_rad_s, 2 * math.pi * np.array([1.0, 1.5, 2.0, 2.5, 3.0]), rtol=1e-15)
    np.testing.assert_allclose(fd.response[0], np.array(data) * 1e-3, rtol=1e-15)
    fd = read(uff58(absc_unit="NONE"))  # type 18 without a unit label: Hz
    np.testing.assert_allclose(fd.omega_rad_s, W, rtol=1e-15)


def test_entity_names_node_names_and_the_channel_map() -> None:
    recs = (uff58(rsp=("tip", 3, 2), ref=("shaker", 1, 3)) + uff58(rsp=("", 4, -2), ref=("", 7, 0))
            + uff58(rsp=("", 4, 1), ref=("shaker", 9, 1)))
    fd = read(recs)
    assert fd.channels == (("tip", "shaker"), ("4:-2", "7:+0"), ("4:+1", "shaker"))
    fd = read(recs, channel_map={"shaker": "w", "4:-2": "y"})
    assert fd.channels == (("tip", "w"), ("y", "7:+0"), ("4:+1", "w"))


def test_other_datasets_are_skipped_and_counted_in_the_record_index() -> None:
    d15 = b"    -1\n    15\n         1         0         0         0  0.0000E+00  0.0000E+00  0.0000E+00\n    -1\n"
    fd = read(d15 + uff58())
    np.testing.assert_allclose(fd.response[0], np.array(V) * 1e-3, rtol=1e-15)
    e = refused(d15 + uff58() + uff58(func_type=1))
    assert e.field == "record[3].func_type"
    e = refused(d15)
    assert e.field == "file" and "15" in e.detail


@pytest.mark.parametrize("over,field", [
    ({"func_type": 2}, "record[1].func_type"),
    ({"func_type": 12}, "record[1].func_type"),
    ({"absc_spec": 17}, "record[1].abscissa_spec_data_type"),
    ({"absc_spec": 19}, "record[1].abscissa_spec_data_type"),
    ({"absc_unit": "kHz"}, "record[1].abscissa_axis_units_lab"),
    ({"absc_spec": 0, "absc_unit": "NONE"}, "record[1].abscissa_spec_data_type"),
    ({"absc_spec": 1, "absc_unit": ""}, "record[1].abscissa_spec_data_type"),
    ({"x": (2.0, 1.5, 12.25)}, "record[1].x"),
    ({"x": (1.5, 1.5, 12.25)}, "record[1].x"),
    ({"x": (-1.0, 2.0, 12.25)}, "record[1].x"),
    ({"ord_spec": 9}, "record[1].ordinate_spec_data_type"),
    ({"ord_spec": 2}, "record[1].ordinate_spec_data_type"),
    ({"den_spec": 8}, "record[1].orddenom_spec_data_type"),
    ({"den_spec": 2}, "record[1].orddenom_spec_data_type"),
    ({"ord_unit": "NONE"}, "record[1].ordinate_axis_units_lab"),
    ({"ord_unit": "furlong"}, "record[1].ordinate_axis_units_lab"),
    ({"ord_spec": 11, "ord_unit": "mm"}, "record[1].ordinate_axis_units_lab"),
    ({"ord_spec": 8, "ord_unit": "mm/s^2"}, "record[1].ordinate_axis_units_lab"),
    ({"den_unit": "NONE"}, "record[1].orddenom_axis_units_lab"),
    ({"den_unit": "dyn"}, "record[1].orddenom_axis_units_lab"),
    ({"ord_unit": "mm/N", "den_unit": "kN"}, "record[1].orddenom_axis_units_lab"),
])
def test_the_refusals_name_the_record_field(over: dict, field: str) -> None:
    e = refused(uff58(**over))
    assert e.field == field, (e.field, e.detail)
    assert isinstance(e, UffRecordError)


def test_a_zero_frequency_is_refused_or_dropped() -> None:
    x0 = (0.0, 2.0, 12.25)
    e = refused(uff58(x=x0))
    assert e.field == "record[1].x"
    fd = read(uff58(x=x0) + coh58(x=x0, data=(0.0, 0.9, 1.0)), drop_zero_frequency=True)
    np.testing.assert_allclose(fd.omega_rad_s, W[1:], rtol=1e-15)
    np.testing.assert_allclose(fd.response[0], np.array(V[1:]) * 1e-3, rtol=1e-15)
    np.testing.assert_allclose(fd.coherence[0], [0.9, 1.0], rtol=1e-15)
    e = refused(uff58() + coh58(x=x0))
    assert e.field == "record[2].x"


def test_quantity_must_agree_with_the_records() -> None:
    assert refused(uff58(), quantity="velocity").field == "quantity"
    fd = read(uff58(), quantity="displacement")
    np.testing.assert_allclose(fd.response[0], np.array(V) * 1e-3, rtol=1e-15)


def test_data_and_channel_refusals() -> None:
    e = refused(uff58(data=(1 + 1j, complex(math.nan, 0.0), 1j)))
    assert isinstance(e, NonFiniteError) and e.field == "record[1].data" and "point 2" in e.detail
    e = refused(uff58(data=(1.0, 2.0, 3.0), real=True))
    assert e.field == "record[1].ord_data_type"
    e = refused(uff58() + uff58())
    assert e.field == "record[2].rsp_node" and "record[1]" in e.detail
    e = refused(uff58() + coh58() + coh58())
    assert e.field == "record[3].rsp_node" and "record[2]" in e.detail
    e = refused(uff58() + uff58(rsp=("", 11, 1), x=(1.5, 2.0, 12.5)))
    assert e.field == "record[2].x"
    e = refused(uff58() + uff58(rsp=("", 11, 1), x=(1.5, 2.0), data=V[:2]))
    assert e.field == "record[2].x"
    e = refused(uff58() + coh58(x=(1.5, 2.0, 12.5)))
    assert e.field == "record[2].x"
    e = refused(uff58() + coh58(data=(0.5, 1.5, 0.9)))
    assert e.field == "record[2].data"
    e = refused(uff58() + coh58(data=(0.5, -0.1, 0.9)))
    assert e.field == "record[2].data"
    e = refused(uff58() + uff58(rsp=("", 11, 1)) + coh58())
    assert e.field == "record[1].rsp_node" and "11:+1/1:-3" in e.detail
    e = refused(uff58() + coh58(rsp=("", 12, 1)))
    assert e.field == "record[2].rsp_node"
    e = refused(b"    -1\n    58\n garbage\n    -1\n")
    assert e.field == "file"
    e = refused(b"no uff here\n")
    assert e.field == "file"


def test_a_complex_coherence_with_zero_imaginary_part_is_read_as_real() -> None:
    fd = read(uff58() + uff58(func_type=6, data=(0.5 + 0j, 0.75 + 0j, 1.0 + 0j), ord_spec=0, ord_unit="NONE",
                              den_spec=0, den_unit="NONE"))
    np.testing.assert_allclose(fd.coherence[0], [0.5, 0.75, 1.0], rtol=1e-15)
    assert fd.coherence.dtype == np.float64
    e = refused(uff58() + uff58(func_type=6, data=(0.5 + 0.1j, 0.75, 1.0), ord_spec=0, ord_unit="NONE",
                                den_spec=0, den_unit="NONE"))
    assert e.field == "record[2].data"


@pytest.mark.parametrize("label,want", [
    ("m", ("displacement", 1.0, None)), ("mm", ("displacement", 1e-3, None)), ("um", ("displacement", 1e-6, None)),
    ("µm", ("displacement", 1e-6, None)), ("in", ("displacement", 0.0254, None)),
    ("mm/s", ("velocity", 1e-3, None)), ("m/s^2", ("acceleration", 1.0, None)), ("m/s2", ("acceleration", 1.0, None)),
    ("m/s**2", ("acceleration", 1.0, None)), ("m/s²", ("acceleration", 1.0, None)),
    (" mm / s ", ("velocity", 1e-3, None)), ("g", ("acceleration", STANDARD_GRAVITY, None)),
    ("g/N", ("acceleration", STANDARD_GRAVITY, "N")), ("m/s2/N", ("acceleration", 1.0, "N")),
    ("m/N", ("displacement", 1.0, "N")), ("in/s/lbf", ("velocity", 0.0254, "lbf")), ("mm/kN", ("displacement", 1e-3, "kN")),
    ("furlong", None), ("m/s^3", None), ("/s", None), ("m/h", None), ("", None),
])
def test_ordinate_labels(label: str, want: tuple | None) -> None:
    assert parse_ordinate_unit(label) == want


def test_write_uff58_names_nodes_and_units_as_documented() -> None:
    """The writer's records, parsed by hand from the ASCII text (record 6 and 9 fields)."""
    from app.engine.core.fdata import FrequencyData

    fd = FrequencyData(2 * math.pi * np.array(X), (("y", "u"), ("z", "u"), ("y", "w")),
                       np.array([V, V, V]) * 1e-3, None, np.full((3, 3), 0.5), None,
                       {"length": "mm", "force": "kN", "time": "s"})
    text = write_uff58(fd, binary=False).decode()
    blocks = [b for b in text.split("    -1\n") if b.strip()]
    assert len(blocks) == 6  # FRF and coherence per channel
    rec6 = [b.splitlines()[6] for b in blocks]
    fields = [(int(r[0:5]), r[30:41].strip(), int(r[41:51]), int(r[51:55]), r[55:66].strip(), int(r[66:76]),
               int(r[76:80])) for r in rec6]
    assert fields == [(4, "y", 1, 0, "u", 1, 0), (6, "y", 1, 0, "u", 1, 0), (4, "z", 2, 0, "u", 1, 0),
                      (6, "z", 2, 0, "u", 1, 0), (4, "y", 1, 0, "w", 2, 0), (6, "y", 1, 0, "w", 2, 0)]
    rec8 = [b.splitlines()[8:11] for b in blocks[:1]][0]
    assert int(rec8[0][:10]) == 18 and rec8[0][46:].strip() == "Hz"
    assert int(rec8[1][:10]) == 8 and rec8[1][46:].strip() == "mm"
    assert int(rec8[2][:10]) == 13 and rec8[2][46:].strip() == "kN"
    rows = blocks[0].splitlines()[12:]
    x = [float(r[:13]) for r in rows]
    np.testing.assert_allclose(x, X, rtol=1e-5)
    np.testing.assert_allclose([complex(float(r[13:33]), float(r[33:53])) for r in rows], np.array(V) * 1e-3,
                               rtol=1e-11)
    back = read(write_uff58(fd), units={"length": "mm", "force": "kN"})
    np.testing.assert_array_equal(back.response, fd.response)
    np.testing.assert_array_equal(back.coherence, fd.coherence)
    assert back.channels == fd.channels


def test_write_uff58_refuses_names_that_do_not_fit_and_writes_no_coherence_without_it() -> None:
    from app.engine.core.fdata import FrequencyData

    w = 2 * math.pi * np.array(X)
    for bad in ("a name", "elevenchars"):
        fd = FrequencyData(w, ((bad, "u"),), np.array([V]))
        with pytest.raises(EngineError) as exc:
            write_uff58(fd)
        assert exc.value.field == "format"
    fd = FrequencyData(w, (("tenchars_y", "u"),), np.array([V]))
    text = write_uff58(fd, binary=False).decode()
    assert len([b for b in text.split("    -1\n") if b.strip()]) == 1
    assert read(write_uff58(fd)).coherence is None
    assert write_uff58(fd).count(b"58b") == 1 and b"58b" not in text.encode()


def test_a_coherence_on_another_grid_than_its_frf_is_refused() -> None:
    """Its values would be attached to frequencies they were not measured at (a bug fixed with this test)."""
    e = refused(uff58() + coh58(x=(1.5, 2.0, 12.5)))
    assert e.field == "record[2].x"
    e = refused(uff58() + uff58(rsp=("", 11, 1)) + coh58() + coh58(rsp=("", 11, 1), x=(1.0, 2.0, 12.25)))
    assert e.field == "record[4].x"


def test_labels() -> None:
    from app.engine.io.uff import _label

    assert _label(None) == "" and _label("  NONE ") == "" and _label("none") == "" and _label(" mm ") == "mm"
    assert _label(3) == "3"


def test_a_one_point_record_is_read() -> None:
    fd = read(uff58(x=(5.0,), data=(2 - 1j,)))
    np.testing.assert_allclose(fd.omega_rad_s, [2 * math.pi * 5.0], rtol=1e-15)
    np.testing.assert_allclose(fd.response[0], [(2 - 1j) * 1e-3], rtol=1e-15)


def test_the_refusals_name_the_record_the_values_and_the_channels() -> None:
    e = refused(uff58(x=(1.5, 2.0, 1.0)))
    assert "record[1]" in e.detail and "(1 follows 2)" in e.detail
    e = refused(uff58(x=(-1.0, 2.0, 12.25)))
    assert "record[1]" in e.detail and "-1" in e.detail
    e = refused(uff58(absc_spec=17))
    assert e.detail.startswith("record[1]: ")
    for over, needle in (({"absc_spec": 19}, "19"), ({"absc_unit": "kHz"}, "'kHz'"), ({"ord_spec": 9}, "9"),
                         ({"den_spec": 8}, "8"), ({"ord_unit": "furlong"}, "'furlong'"), ({"den_unit": "dyn"}, "'dyn'"),
                         ({"ord_unit": "mm/N", "den_unit": "kN"}, "'kN'"), ({"func_type": 99}, "99"),
                         ({"ord_unit": "NONE"}, "record[1]"), ({"den_unit": "NONE"}, "record[1]"),
                         ({"absc_spec": 0, "absc_unit": "NONE"}, "record[1]")):
        e = refused(uff58(**over))
        assert needle in e.detail and e.detail.startswith("record[1]"), (over, e.detail)
    e = refused(uff58(), quantity="velocity")
    assert "displacement" in e.detail and "'velocity'" in e.detail and "record[1]" in e.detail
    e = refused(uff58(data=(1.0, 2.0, 3.0), real=True))
    assert "record[1]" in e.detail and "4" in e.detail
    e = refused(uff58() + uff58())
    assert "10:+1/1:-3" in e.detail
    e = refused(uff58() + coh58() + coh58())
    assert "10:+1/1:-3" in e.detail
    e = refused(uff58() + uff58(func_type=6, data=(0.5 + 0.1j, 0.75, 1.0), ord_spec=0, ord_unit="NONE",
                                den_spec=0, den_unit="NONE"))
    assert "record[2]" in e.detail
    e = refused(uff58() + uff58(rsp=("", 11, 1), x=(1.5, 2.0, 12.5)))
    assert "11:+1/1:-3" in e.detail and "1.5 to 12.5 Hz" in e.detail and "1.5 to 12.25 Hz" in e.detail
    assert "3 points" in e.detail and "record[1]" in e.detail
    e = refused(uff58() + coh58(rsp=("", 12, 1)))
    assert "12:+1/1:-3" in e.detail
    e = refused(b"    -1\n    58\n garbage\n    -1\n")
    assert "UFF" in e.detail


def test_the_shared_grid_is_exact_to_1e_12() -> None:
    from app.engine.io.uff import _shared_grid

    g = np.array([1.0, 2.0, 10.0])
    z = np.zeros(3)
    assert _shared_grid({("a", "u"): (1, g, z), ("b", "u"): (2, g * (1 + 5e-13), z)}, {}) is g
    for w in (g * (1 + 1e-8), g + 5e-9, g + 0.5):
        with pytest.raises(UffRecordError) as exc:
            _shared_grid({("a", "u"): (1, g, z), ("b", "u"): (2, w, z)}, {})
        assert exc.value.field == "record[2].x"


def test_write_uff58_record_titles_and_coherence_data_types() -> None:
    from app.engine.core.fdata import FrequencyData

    fd = FrequencyData(2 * math.pi * np.array(X), (("y", "u"),), np.array([V]), None, np.full((1, 3), 0.5))
    blocks = [b for b in write_uff58(fd, binary=False).decode().split("    -1\n") if b.strip()]
    assert [b.splitlines()[1].strip() for b in blocks] == ["hilstab y/u", "hilstab y/u"]
    coh = blocks[1].splitlines()
    assert int(coh[6][:5]) == 6 and int(coh[9][:10]) == 0 and int(coh[10][:10]) == 0
    with pytest.raises(EngineError) as exc:
        write_uff58(FrequencyData(fd.omega_rad_s, (("a b", "u"),), np.array([V])))
    assert "'a b'" in exc.value.detail


def test_coherence_bounds_are_inclusive_and_the_bad_record_is_named() -> None:
    fd = read(uff58() + coh58(data=(0.0, 0.5, 1.0)))
    np.testing.assert_array_equal(fd.coherence[0], [0.0, 0.5, 1.0])
    two = uff58() + uff58(rsp=("", 11, 1)) + coh58(data=(0.0, 0.5, 1.0)) + coh58(rsp=("", 11, 1), data=(0.5, 1.5, 0.2))
    e = refused(two)
    assert e.field == "record[4].data" and "record[4]" in e.detail


def test_a_real_valued_response_is_written_as_a_complex_frf() -> None:
    from app.engine.core.fdata import FrequencyData

    w = 2 * math.pi * np.array(X)
    fd = FrequencyData(w, (("y", "u"),), np.array([[1.0, -2.0, 0.5]]), None, np.array([[1, 0, 1]]))
    back = read(write_uff58(fd))
    np.testing.assert_array_equal(back.response, [[1.0, -2.0, 0.5]])
    np.testing.assert_array_equal(back.coherence, [[1.0, 0.0, 1.0]])
