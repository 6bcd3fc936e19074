"""MAT files written with scipy.io.savemat, read back to the numbers written (mutation tests)."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
import scipy.io

from app.engine.core.errors import DimensionMismatchError, EngineError, NonFiniteError
from app.engine.core.statespace import StateSpace
from app.engine.io.matfile import (
    MatFileError,
    model_variables,
    read_mat,
    savemat_bytes,
    write_model_mat,
)

F = np.array([1.0, 2.0, 4.0])
W = 2 * math.pi * F
H3 = np.arange(12).reshape(3, 2, 2) * (1 + 0.5j) + 1.0  # (F, outputs, inputs)


def mat(fmt: str = "5", **variables: object) -> bytes:
    buf = io.BytesIO()
    scipy.io.savemat(buf, variables, format=fmt)
    return buf.getvalue()


def read(data: bytes, **opts: object):  # noqa: ANN201
    (fd,) = read_mat(data, opts or None)
    return fd


def refused(data: bytes, **opts: object) -> EngineError:
    with pytest.raises(EngineError) as exc:
        read_mat(data, opts or None)
    return exc.value


def cell(*names: object) -> np.ndarray:
    out = np.empty((len(names), 1), dtype=object)
    for k, n in enumerate(names):
        out[k, 0] = n
    return out


def test_a_three_dimensional_h_with_names_and_coherence() -> None:
    coh = np.linspace(0.1, 0.9, 12).reshape(3, 2, 2)
    fd = read(mat(f=F, H=H3, outputs=cell("a", "b"), inputs=cell(" u ", "w"), coherence=coh))
    assert fd.channels == (("a", "u"), ("a", "w"), ("b", "u"), ("b", "w"))
    np.testing.assert_allclose(fd.omega_rad_s, W, rtol=1e-15)
    for k, (i, j) in enumerate([(0, 0), (0, 1), (1, 0), (1, 1)]):
        np.testing.assert_array_equal(fd.response[k], H3[:, i, j])
        np.testing.assert_array_equal(fd.coherence[k], coh[:, i, j])
    assert fd.units == {"length": "m", "force": "N", "time": "s"} and fd.std is None
    assert fd.response.dtype == np.complex128 and fd.coherence.dtype == np.float64


def test_default_names_and_the_shapes_matlab_drops_dimensions_from() -> None:
    fd = read(mat(w=W, H=H3))
    assert fd.channels == (("y1", "u1"), ("y1", "u2"), ("y2", "u1"), ("y2", "u2"))
    np.testing.assert_array_equal(fd.omega_rad_s, W)
    fd = read(mat(w=W, H=H3[:, :, 0]))  # (F, outputs): one input
    assert fd.channels == (("y1", "u1"), ("y2", "u1"))
    np.testing.assert_array_equal(fd.response, H3[:, :, 0].T)
    for H in (H3[:, 0, 0], H3[:, 0, 0].reshape(-1, 1), H3[:, 0, 0].reshape(1, -1)):
        fd = read(mat(f=F.reshape(-1, 1), H=H))
        assert fd.channels == (("y1", "u1"),)
        np.testing.assert_array_equal(fd.response[0], H3[:, 0, 0])
    fd = read(mat(f=F, H=np.array([1.0, 2.0, 3.0])))  # real H
    assert fd.response.dtype == np.complex128
    np.testing.assert_array_equal(fd.response[0], [1.0, 2.0, 3.0])
    fd = read(mat(fmt="4", f=F, H=H3[:, :, 1]))  # v4: no cells, default names
    np.testing.assert_array_equal(fd.response, H3[:, :, 1].T)
    fd = read(mat(f=F.astype(np.int32) * 1, H=H3[:, 0, 0]))  # integer frequencies
    np.testing.assert_allclose(fd.omega_rad_s, W, rtol=1e-15)


def test_coherence_in_two_dimensions_is_reshaped_to_h() -> None:
    H = H3[:, :, 0]
    coh = np.array([[0.5, 0.6], [0.7, 0.8], [0.9, 1.0]])
    fd = read(mat(f=F, H=H, coherence=coh))
    np.testing.assert_array_equal(fd.coherence, coh.T)
    fd = read(mat(f=F, H=H3[:, 0, 0], coherence=np.array([0.5, 0.6, 0.7])))
    np.testing.assert_array_equal(fd.coherence, [[0.5, 0.6, 0.7]])


def test_names_as_char_arrays() -> None:
    fd = read(mat(f=F, H=H3, outputs=np.array(["a", "bb"]), inputs=["u", "w"]))
    assert fd.channels == (("a", "u"), ("a", "w"), ("bb", "u"), ("bb", "w"))
    fd = read(mat(f=F, H=H3[:, :, 0], outputs=np.array([["p"], ["q"]])))
    assert fd.outputs == ("p", "q")


def test_quantity_units_frequency_options_drop_zero_and_channel_map() -> None:
    H = H3[:, 0, 0]
    fd = read(mat(f=F, H=H), quantity="acceleration", units={"length": "mm"})
    np.testing.assert_allclose(fd.response[0], -H / W**2, rtol=1e-15)
    assert fd.units["length"] == "mm"
    fd = read(mat(f=F, H=H), quantity="velocity")
    np.testing.assert_allclose(fd.response[0], H / (1j * W), rtol=1e-15)
    fd = read(mat(f=F, H=H), frequency_unit="rad/s")
    np.testing.assert_array_equal(fd.omega_rad_s, F)
    fd = read(mat(w=F, H=H), frequency_unit="Hz")
    np.testing.assert_allclose(fd.omega_rad_s, W, rtol=1e-15)
    fd = read(mat(freq=F, f=F * 10, H=H), frequency_variable="freq", frequency_unit="Hz")
    np.testing.assert_allclose(fd.omega_rad_s, W, rtol=1e-15)
    fd = read(mat(f=F, w=W, H=H), frequency_variable="w")
    np.testing.assert_array_equal(fd.omega_rad_s, W)
    fd = read(mat(f=F, w=W * 3, H=H), frequency_variable="f")
    np.testing.assert_allclose(fd.omega_rad_s, W, rtol=1e-15)
    z = np.array([0.0, 1.0, 2.0])
    assert refused(mat(f=z, H=H)).field == "f"
    fd = read(mat(f=z, H=H, coherence=np.array([0.0, 0.5, 0.6])), drop_zero_frequency=True)
    np.testing.assert_allclose(fd.omega_rad_s, 2 * math.pi * z[1:], rtol=1e-15)
    np.testing.assert_array_equal(fd.response[0], H[1:])
    np.testing.assert_array_equal(fd.coherence[0], [0.5, 0.6])
    fd = read(mat(f=F, H=H3), channel_map={"y2": "tip", "u1": "w"})
    assert fd.channels == (("y1", "w"), ("y1", "u2"), ("tip", "w"), ("tip", "u2"))


@pytest.mark.parametrize("variables,opts,field", [
    ({"H": H3}, {}, "f"),
    ({"f": F, "w": W, "H": H3}, {}, "frequency_variable"),
    ({"f": F, "H": H3}, {"frequency_variable": "freq"}, "frequency_variable"),
    ({"freq": F, "H": H3}, {"frequency_variable": "freq"}, "frequency_unit"),
    ({"f": F}, {}, "H"),
    ({"f": np.array(["a", "b", "c"]), "H": H3}, {}, "f"),
    ({"f": F + 0.5j, "H": H3}, {}, "f"),
    ({"f": np.vstack([F, F]), "H": H3}, {}, "f"),
    ({"f": np.zeros((1, 1, 3)) + F, "H": H3}, {}, "f"),
    ({"f": np.array([np.nan, 2.0, 4.0]), "H": H3}, {}, "f"),
    ({"f": np.array([1.0, 1.0, 4.0]), "H": H3}, {}, "f"),
    ({"f": np.array([2.0, 1.0, 4.0]), "H": H3}, {}, "f"),
    ({"f": F, "H": np.array(["x"])}, {}, "H"),
    ({"f": F, "H": H3[:2]}, {}, "H"),
    ({"f": F, "H": np.ones((3, 2, 2, 2))}, {}, "H"),
    ({"f": F, "H": np.ones((2, 3))}, {}, "H"),
    ({"f": F, "H": np.array([1.0, np.inf, 2.0])}, {}, "H"),
    ({"f": F, "H": H3, "outputs": cell("a")}, {}, "outputs"),
    ({"f": F, "H": H3, "outputs": cell("a", "a")}, {}, "outputs"),
    ({"f": F, "H": H3, "outputs": cell("a", " ")}, {}, "outputs"),
    ({"f": F, "H": H3, "inputs": cell("a", np.array([1.0]))}, {}, "inputs"),
    ({"f": F, "H": H3, "inputs": cell("a", np.array(["b", "c"]))}, {}, "inputs"),
    ({"f": F, "H": H3, "inputs": np.array([1.0, 2.0])}, {}, "inputs"),
    ({"f": F, "H": H3, "coherence": np.ones((3, 2))}, {}, "coherence"),
    ({"f": F, "H": H3, "coherence": np.ones((3, 2, 2)) * 0.5j}, {}, "coherence"),
    ({"f": F, "H": H3, "coherence": np.where(np.ones((3, 2, 2)) > 0, np.nan, 0.0)}, {}, "coherence"),
    ({"f": F, "H": H3, "coherence": np.array(["x"])}, {}, "coherence"),
])
def test_refusals_name_the_variable(variables: dict, opts: dict, field: str) -> None:
    e = refused(mat(**variables), **opts)
    assert e.field == field, (e.field, e.detail)


def test_refusal_kinds_and_what_they_name() -> None:
    e = refused(mat(f=F, H=H3[:2]))
    assert isinstance(e, DimensionMismatchError) and "3" in e.detail
    e = refused(mat(f=F, H=H3, outputs=cell("a")))
    assert isinstance(e, DimensionMismatchError)
    e = refused(mat(f=F, H=np.array([1.0, 2.0, np.nan])))
    assert isinstance(e, NonFiniteError) and "(3, 1, 1)" in e.detail
    bad = H3.copy()
    bad[1, 1, 0] = np.nan
    e = refused(mat(f=F, H=bad))
    assert "(2, 2, 1)" in e.detail
    e = refused(mat(f=np.array([1.0, np.inf, 3.0]), H=H3))
    assert isinstance(e, NonFiniteError)
    e = refused(mat(f=np.array([1.0, 3.0, 2.0]), H=H3))
    assert isinstance(e, MatFileError) and "2" in e.detail and "3" in e.detail
    e = refused(mat(g=F, H=H3))
    assert "'H'" in e.detail and "'g'" in e.detail
    e = refused(mat(f=F, H=H3), frequency_variable="q")
    assert "'q'" in e.detail and "'H'" in e.detail


def test_v73_and_unreadable_files_are_refused() -> None:
    e = refused(b"MATLAB 7.3 MAT-file, Platform: GLNXA64" + b" " * 200)
    assert isinstance(e, MatFileError) and e.field == "file" and "7.3" in e.detail
    hdf = b"x" * 512 + b"\x89HDF\r\n\x1a\n" + b"\x00" * 64
    e = refused(hdf)
    assert e.field == "file" and "7.3" in e.detail
    e = refused(b"MATLAB 5.0 MAT-file" + b"\x00" * 20)
    assert e.field == "file" and "7.3" not in e.detail
    e = refused(b"x" * 511 + b"\x89HDF\r\n\x1a\n")  # the HDF5 signature not at byte 512
    assert e.field == "file" and "7.3" not in e.detail
    e = refused(b"MATLAB 5.0 MAT-file, " + b"MATLAB 7.3 MAT-file" + b"\x00" * 400)
    assert "7.3" not in e.detail


def model(states: list[str] | None) -> StateSpace:
    return StateSpace.from_arrays(np.array([[-1.0, 2.0], [0.0, -3.0]]), np.array([[1.0], [0.5]]),
                                  np.array([[1.0, 0.0]]), np.array([[0.25]]), ["u"], ["y"], {"force": "kN"},
                                  states=states)


def test_the_model_file_reads_back_with_scipy() -> None:
    sys_ = model(["p", "q"])
    m = scipy.io.loadmat(io.BytesIO(write_model_mat(sys_, "tool")))
    for k in "ABCD":
        np.testing.assert_array_equal(m[k], getattr(sys_, k))
    assert [str(c[0]) for c in m["inputs"][:, 0]] == ["u"] and [str(c[0]) for c in m["outputs"][:, 0]] == ["y"]
    assert [str(c[0]) for c in m["states"][:, 0]] == ["p", "q"] and m["states"].shape == (2, 1)
    assert str(m["units"]["force"][0, 0][0]) == "kN" and str(m["units"]["length"][0, 0][0]) == "m"
    assert str(m["name"][0]) == "tool"
    m = scipy.io.loadmat(io.BytesIO(write_model_mat(model(None))))
    assert "states" not in m and m["name"].size == 0
    v = model_variables(model(None), "n")
    assert set(v) == {"A", "B", "C", "D", "inputs", "outputs", "units", "name"} and v["name"] == "n"
    assert v["inputs"].dtype == object and v["inputs"].shape == (1, 1)


def test_savemat_bytes_is_a_version_5_uncompressed_file_with_column_vectors() -> None:
    data = savemat_bytes({"v": np.array([1.0, 2.0, 3.0]), "a_rather_long_variable_name_over_31_chars": 1.0})
    assert data.startswith(b"MATLAB 5.0 MAT-file")
    m = scipy.io.loadmat(io.BytesIO(data))
    assert m["v"].shape == (3, 1)
    assert "a_rather_long_variable_name_over_31_chars" in m
    # uncompressed: the doubles appear verbatim in the bytes
    assert np.array([1.0, 2.0, 3.0]).tobytes() in data


def test_a_one_frequency_file_and_a_matrix_of_frequencies() -> None:
    fd = read(mat(f=np.array([5.0]), H=np.array([[[2.0 - 1j]]])))
    np.testing.assert_allclose(fd.omega_rad_s, [2 * math.pi * 5.0], rtol=1e-15)
    np.testing.assert_array_equal(fd.response, [[2.0 - 1j]])
    # a 2 x 3 matrix of increasing numbers is not a frequency vector, even for an H of 6 rows
    e = refused(mat(f=np.arange(1.0, 7.0).reshape(2, 3), H=np.ones(6)))
    assert e.field == "f" and "(2, 3)" in e.detail
    # a row of the wrong length
    e = refused(mat(f=F, H=np.ones((1, 5))))
    assert isinstance(e, DimensionMismatchError) and e.field == "H"


def test_the_messages_name_variables_shapes_and_values() -> None:
    e = refused(mat(f=F))
    assert "['f']" in e.detail
    e = refused(mat(H=H3, g=F))
    assert "__header__" not in e.detail and "'g'" in e.detail
    e = refused(mat(freq=F, H=H3), frequency_variable="freq")
    assert "'freq'" in e.detail
    e = refused(mat(freq=np.array([1.0, np.nan, 3.0]), H=H3), frequency_variable="freq", frequency_unit="Hz")
    assert "freq" in e.detail
    e = refused(mat(f=np.array([1.0, 1.5, 1.2]), H=H3))
    assert "1.2 follows 1.5" in e.detail
    e = refused(mat(f=F, H=H3[:2]))
    assert "(2, 2, 2)" in e.detail
    e = refused(mat(f=F, H=H3, coherence=np.ones((3, 2))))
    assert "(3, 2)" in e.detail and "(3, 2, 2)" in e.detail
    e = refused(mat(f=F, H=np.array(["x"])))
    assert "H" in e.detail and "<U1" in e.detail
    e = refused(mat(f=F, H=H3, outputs=cell("a")))
    assert "outputs" in e.detail and "1" in e.detail and "2" in e.detail
    e = refused(mat(f=F, H=H3, outputs=cell("a", "a")))
    assert "'a'" in e.detail
    e = refused(mat(f=F, H=H3, inputs=cell("a", np.array([1.0]))))
    assert "inputs" in e.detail
    e = refused(mat(f=F, H=H3, inputs=np.array([1.0, 2.0])))
    assert "inputs" in e.detail and "float64" in e.detail


def test_struct_field_names_longer_than_31_characters_are_written() -> None:
    long = "a_struct_field_name_of_more_than_31_characters"
    m = scipy.io.loadmat(io.BytesIO(savemat_bytes({"s": {long: 2.5}})))
    assert float(m["s"][long][0, 0][0, 0]) == 2.5


def test_model_variables_default_name_is_empty() -> None:
    assert model_variables(model(None))["name"] == ""
