"""Model exports: the python-control .py rebuilds the same system; the .mat reads back with scipy.io."""

from __future__ import annotations

import io
import json
import runpy
import subprocess
import sys
from pathlib import Path

import control
import numpy as np
import scipy.io

from app.engine.core.frequency import frequency_response
from app.engine.core.statespace import StateSpace
from app.engine.io.export import export_model
from tests.helpers import lightly_damped

SYS = lightly_damped(3, seed=5)


def test_python_control_file_rebuilds_the_frequency_response(tmp_path: Path) -> None:
    content, media, suffix = export_model(SYS, "python-control", 'eq-5.20 "tool" model', "from a test")
    assert media == "text/x-python" and suffix == ".py"
    path = tmp_path / "model.py"
    path.write_bytes(content)
    # it runs on its own (a fresh interpreter, numpy and control only)
    run = subprocess.run([sys.executable, str(path)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    ns = runpy.run_path(str(path))
    rebuilt = ns["sys"]
    assert isinstance(rebuilt, control.StateSpace)
    assert rebuilt.input_labels == list(SYS.inputs) and rebuilt.output_labels == list(SYS.outputs)
    np.testing.assert_array_equal(rebuilt.A, SYS.A)  # shortest round-trip text: bit-identical
    w = np.geomspace(10.0, 1e4, 200)
    theirs = rebuilt.frequency_response(w).complex  # python-control's own evaluation
    ours = frequency_response(SYS, w)
    np.testing.assert_allclose(theirs, ours, rtol=1e-12, atol=1e-12 * float(np.max(np.abs(ours))))
    assert ns["units"] == SYS.units


def test_mat_export_reads_back_with_scipy() -> None:
    sys_ = StateSpace.from_arrays(SYS.A, SYS.B, SYS.C, None, SYS.inputs, SYS.outputs, {"length": "mm"},
                                  states=[f"x{k}" for k in range(SYS.n_states)])
    content, media, _ = export_model(sys_, "mat", "tool")
    assert media == "application/x-matlab-data" and content.startswith(b"MATLAB 5.0 MAT-file")
    m = scipy.io.loadmat(io.BytesIO(content))
    for key in "ABCD":
        np.testing.assert_array_equal(m[key], getattr(sys_, key))
    assert [str(c[0]) for c in m["inputs"][:, 0]] == list(sys_.inputs)
    assert [str(c[0]) for c in m["outputs"][:, 0]] == list(sys_.outputs)
    assert [str(c[0]) for c in m["states"][:, 0]] == list(sys_.states or ())
    assert str(m["units"]["length"][0, 0][0]) == "mm" and str(m["name"][0]) == "tool"


def test_json_export_is_the_model_body() -> None:
    content, _, _ = export_model(SYS, "json", "tool")
    body = json.loads(content)
    assert body["name"] == "tool"
    back = StateSpace.from_dict(body)
    np.testing.assert_array_equal(back.A, SYS.A)
    assert back.inputs == SYS.inputs


def test_python_control_refuses_a_dotted_channel_name() -> None:
    import pytest

    from app.engine.core.errors import EngineError

    dotted = StateSpace.from_arrays(SYS.A, SYS.B, SYS.C, None, ["u.1", "w"], SYS.outputs)
    with pytest.raises(EngineError) as exc:
        export_model(dotted, "python-control")
    assert exc.value.field == "format" and "u.1" in exc.value.detail
