"""Model and measurement exports read back by independent routes (mutation tests).

The python-control source is executed here and compared with the model; the .mat is read with
scipy.io.loadmat; the long CSV is parsed by hand with the csv module; the UFF and wide CSV
exports are checked against their writers' documented layouts through the readers.
"""

from __future__ import annotations

import ast
import csv
import io
import json

import control
import numpy as np
import pytest
import scipy.io

from app.engine.core.errors import InvalidParameterError
from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import StateSpace
from app.engine.io.export import (
    MEASUREMENT_FORMATS,
    MODEL_FORMATS,
    _matrix_literal,
    export_measurement,
    export_model,
    python_control_source,
    write_long_csv,
)

A = np.array([[0.0, 1.0], [-4.0, -0.4]])
B = np.array([[0.0], [1.0 / 3.0]])
C = np.array([[1.0, 0.0], [0.0, 1e-300]])
D = np.array([[0.0], [2.5]])


def model(states: list[str] | None = None, inputs: tuple[str, ...] = ("u",)) -> StateSpace:
    return StateSpace.from_arrays(A, B, C, D, list(inputs), ["y", "v"], {"length": "mm", "force": "kN"},
                                  states=states)


def run_source(src: str) -> dict:
    ns: dict = {"__name__": "exported"}
    exec(compile(src, "model.py", "exec"), ns)  # noqa: S102 (the file under test)
    return ns


def test_the_python_control_source_rebuilds_the_model_bit_exactly() -> None:
    src = python_control_source(model(["p", "q"]), "tool.v2", "a test model")
    ns = run_source(src)
    for name, M in (("A", A), ("B", B), ("C", C), ("D", D)):
        np.testing.assert_array_equal(ns[name], M)
    assert ns["inputs"] == ["u"] and ns["outputs"] == ["y", "v"] and ns["states"] == ["p", "q"]
    assert ns["units"] == {"length": "mm", "force": "kN", "time": "s"}
    s = ns["sys"]
    assert isinstance(s, control.StateSpace) and s.name == "tool_v2"
    assert s.state_labels == ["p", "q"] and s.input_labels == ["u"] and s.output_labels == ["y", "v"]
    np.testing.assert_array_equal(s.A, A)
    doc = ast.get_docstring(ast.parse(src))
    assert "tool.v2" in doc and "a test model" in doc and "mm" in doc and "kN" in doc
    assert 'if __name__ == "__main__":' in src and src.endswith("\n")


def test_without_states_or_description() -> None:
    src = python_control_source(model(), "m")
    ns = run_source(src)
    assert ns["states"] is None
    assert ns["sys"].state_labels == ["x[0]", "x[1]"]
    doc = ast.get_docstring(ast.parse(src))
    assert doc.split("\n\n")[0].startswith("m:") and len(doc.split("\n\n")) == 2


def test_quotes_and_backslashes_in_names_stay_in_the_docstring() -> None:
    name, desc = 'eq "5.20" \\ """x"""', 'a """quoted""" \\n text'
    src = python_control_source(model(), name, desc)
    doc = ast.literal_eval(ast.parse(src).body[0].value)  # type: ignore[attr-defined]
    assert name in doc and desc in doc
    assert run_source(src)["sys"].name == name.replace(".", "_")


@pytest.mark.parametrize("kind", ["input", "output", "state"])
def test_a_dotted_name_is_refused(kind: str) -> None:
    inputs, outputs, states = ["u"], ["y", "v"], ["p", "q"]
    {"input": inputs, "output": outputs, "state": states}[kind][0] = "a.b"
    sys_ = StateSpace.from_arrays(A, B, C, D, inputs, outputs, states=states)
    with pytest.raises(InvalidParameterError) as exc:
        python_control_source(sys_)
    assert exc.value.field == "format" and "a.b" in exc.value.detail


def test_matrix_literals() -> None:
    assert _matrix_literal(np.zeros((2, 0))) == "np.zeros((2, 0))"
    text = _matrix_literal(np.array([[0.1, -2.0]]))
    assert text == "np.array([\n    [0.1, -2.0],\n])"
    assert _matrix_literal(np.array([[1.0]]), indent="\t") == "np.array([\n\t[1.0],\n])"


def test_export_model_formats() -> None:
    sys_ = model(["p", "q"])
    content, media, suffix = export_model(sys_, "python-control", "m", "d")
    assert (media, suffix) == MODEL_FORMATS["python-control"] == ("text/x-python", ".py")
    assert content.decode("utf-8") == python_control_source(sys_, "m", "d")
    content, media, suffix = export_model(sys_, "mat", "tool")
    assert (media, suffix) == ("application/x-matlab-data", ".mat")
    m = scipy.io.loadmat(io.BytesIO(content))
    np.testing.assert_array_equal(m["B"], B)
    assert str(m["name"][0]) == "tool"
    content, media, suffix = export_model(sys_, "json", "tool", "about it")
    assert (media, suffix) == ("application/json", ".json") and content.endswith(b"\n")
    body = json.loads(content)
    assert body["name"] == "tool" and body["description"] == "about it"
    np.testing.assert_array_equal(StateSpace.from_dict(body).D, D)
    body = json.loads(export_model(sys_, "json")[0])
    assert body["name"] == "model" and "description" not in body
    with pytest.raises(InvalidParameterError) as exc:
        export_model(sys_, "xlsx")
    assert exc.value.field == "format"


def fd(level: float | None = None, coherence: bool = True, std: bool = True) -> FrequencyData:
    w = np.array([1.0, 2.5])
    resp = np.array([[1 / 3 + 0.5j, -2.0 + 0j], [1e-9 - 1e9j, 0.0 + 0.25j]])
    coh = np.array([[0.5, 0.75], [1.0, 0.125]]) if coherence else None
    sd = np.array([[0.01, 0.02], [0.03, 0.04]]) if std else None
    return FrequencyData(w, (("y", "u"), ("z", "u")), resp * (1 if level is None else level), sd, coh, level)


def rows(text: str) -> list[list[str]]:
    return list(csv.reader(io.StringIO(text)))


def test_the_long_csv_by_hand() -> None:
    r = rows(write_long_csv([fd()]))
    assert r[0] == ["omega_rad_s", "output", "input", "real", "imag", "coherence", "std"]
    assert r[1] == ["1.0", "y", "u", repr(1 / 3), "0.5", "0.5", "0.01"]
    assert r[2] == ["2.5", "y", "u", "-2.0", "0.0", "0.75", "0.02"]
    assert r[3] == ["1.0", "z", "u", "1e-09", "-1000000000.0", "1.0", "0.03"]
    assert r[4] == ["2.5", "z", "u", "0.0", "0.25", "0.125", "0.04"]
    assert len(r) == 5
    assert rows(write_long_csv([fd(coherence=False, std=False)]))[0] == ["omega_rad_s", "output", "input", "real",
                                                                         "imag"]
    r = rows(write_long_csv([fd(coherence=False)]))
    assert r[0][-1] == "std" and r[1] == ["1.0", "y", "u", repr(1 / 3), "0.5", "0.01"]


def test_the_long_csv_with_levels() -> None:
    r = rows(write_long_csv([fd(1.0), fd(2.0)]))
    assert r[0][-1] == "excitation_level" and len(r) == 9
    assert [x[-1] for x in r[1:]] == ["1.0"] * 4 + ["2.0"] * 4
    assert r[5][3] == repr(2 / 3)
    r = rows(write_long_csv([fd(3.0)]))
    assert r[0][-1] == "excitation_level" and r[1][-1] == "3.0"
    # a later level without the first one's coherence or std leaves the cells empty
    r = rows(write_long_csv([fd(1.0), fd(2.0, coherence=False, std=False)]))
    assert r[5][5:] == ["", "", "2.0"]


def test_export_measurement_formats() -> None:
    from app.engine.io.detect import read_measurement

    content, media, suffix = export_measurement([fd()], "csv")
    assert (media, suffix) == MEASUREMENT_FORMATS["csv"] == ("text/csv", ".csv")
    assert content.decode() == write_long_csv([fd()])
    content, media, suffix = export_measurement([fd()], "csv-wide")
    assert (media, suffix) == ("text/csv", ".csv")
    assert content.decode().split("\n")[0].startswith("omega_rad_s,y/u.real")
    content, media, suffix = export_measurement([fd(std=False)], "uff58")
    assert (media, suffix) == ("application/octet-stream", ".uff") and b"58b" in content[:200]
    (back,) = read_measurement(content)
    np.testing.assert_array_equal(back.response, fd().response)
    back1, back2 = read_measurement(export_measurement([fd(1.0), fd(2.0)], "csv")[0])
    np.testing.assert_array_equal(back2.response, fd(2.0).response)
    assert (back1.excitation_level, back2.excitation_level) == (1.0, 2.0)
    for fmt in ("uff58", "csv-wide"):
        with pytest.raises(InvalidParameterError) as exc:
            export_measurement([fd(1.0), fd(2.0)], fmt)
        assert exc.value.field == "format" and "2" in exc.value.detail
    (one,) = read_measurement(export_measurement([fd(1.0)], "csv-wide")[0])
    np.testing.assert_array_equal(one.response, fd(1.0).response)
    with pytest.raises(InvalidParameterError) as exc:
        export_measurement([fd()], "mat")
    assert exc.value.field == "format"


def test_the_default_name_the_kind_in_refusals_and_the_docstring_paragraphs() -> None:
    src = python_control_source(model())
    assert ast.get_docstring(ast.parse(src)).startswith("model:") and run_source(src)["sys"].name == "model"
    for kind in ("input", "output", "state"):
        inputs, outputs, states = ["u"], ["y", "v"], ["p", "q"]
        {"input": inputs, "output": outputs, "state": states}[kind][0] = "a.b"
        with pytest.raises(InvalidParameterError) as exc:
            python_control_source(StateSpace.from_arrays(A, B, C, D, inputs, outputs, states=states))
        assert exc.value.detail.startswith(f"{kind} name 'a.b'")
    doc = ast.get_docstring(ast.parse(python_control_source(model(), "m", "about")))
    paras = doc.split("\n\n")
    assert len(paras) == 3 and paras[1] == "about" and paras[2].startswith("Units: length mm")
    with pytest.raises(InvalidParameterError) as exc:
        export_model(model(), "xlsx")
    assert "'xlsx'" in exc.value.detail
    with pytest.raises(InvalidParameterError) as exc:
        export_measurement([fd()], "mat")
    assert "'mat'" in exc.value.detail


def test_the_long_csv_with_a_first_set_without_level() -> None:
    text = write_long_csv([fd(None), fd(2.0)])
    assert "\r" not in text
    r = rows(text)
    assert r[0][-1] == "excitation_level" and len(r) == 9
    assert [x[-1] for x in r[1:]] == [""] * 4 + ["2.0"] * 4
