"""``hilstab rig build`` and ``hilstab reduce``: same fields as the API, files chain together."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.cli.main import main
from app.engine.core.frequency import direct_response
from app.engine.core.statespace import StateSpace
from app.engine.structure.rig import load_preset


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_build_preset_then_reduce(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "rig", "build", "--preset", "seed-rig", "--json")
    assert code == 0
    built = json.loads(out)
    assert built["n_states"] == 186
    np.testing.assert_allclose(built["natural_frequencies_rad_s"][:3], [204, 546, 1503], rtol=0.03)
    assert [m["kind"] for m in built["modes"][:2]] == ["pitching", "tool_bending"]
    full_path = tmp_path / "full.json"
    full_path.write_text(json.dumps(built["model"]))
    full = StateSpace.from_dict(built["model"])
    assert full.n_states == 186 and built["model"]["name"]

    code, out, _ = run(capsys, "reduce", str(full_path), "--radius", "700", "--method", "modal_dc",
                       "--states-as-outputs", "y_a,y_t,dy_a,dy_t", "--json")
    assert code == 0
    red = json.loads(out)
    assert set(red) >= {"model", "error_report"}
    small = StateSpace.from_dict(red["model"])
    assert small.n_states == 4 and small.states == ("y_a", "y_t", "dy_a", "dy_t")
    np.testing.assert_array_equal(small.C, np.eye(4))
    g = direct_response(full.select(["y_t"], ["w"]), 546j)[0, 0]
    gr = direct_response(small.select(["y_t"], ["w"]), 546j)[0, 0]
    assert abs(gr / g - 1) < 0.05
    # the reduced file feeds the other verbs
    red_path = tmp_path / "red.json"
    red_path.write_text(json.dumps(red["model"]))
    assert run(capsys, "poles", str(red_path), "--json")[0] == 0


def test_build_from_file_and_human_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = load_preset("seed-rig").to_dict()
    p = tmp_path / "rig.json"
    p.write_text(json.dumps(doc))
    code, out, _ = run(capsys, "rig", "build", str(p))
    assert code == 0 and "186 states" in out and "tool_bending" in out


def test_bad_rig_file_exits_2_naming_the_field(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = load_preset("seed-rig").to_dict()
    doc["segments"][3]["length_m"] = -1.0
    p = tmp_path / "rig.json"
    p.write_text(json.dumps(doc))
    code, _, err = run(capsys, "rig", "build", str(p))
    assert code == 2 and "segments[3].length_m" in err
    code, _, err = run(capsys, "rig", "build", "--preset", "nope")
    assert code == 2 and "preset" in err
    code, _, err = run(capsys, "rig", "build", str(tmp_path / "missing.json"))
    assert code == 2 and "no such file" in err


def test_reduce_refusals(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "m.json"
    p.write_text(json.dumps({"A": [[0, 1], [-100.0, -1.0]], "B": [[0], [1.0]], "C": [[1.0, 0]]}))
    code, _, err = run(capsys, "reduce", str(p), "--radius", "5")
    assert code == 2 and "radius_rad_s" in err
    code, _, err = run(capsys, "reduce", str(p), "--states-as-outputs", "y1")
    assert code == 2 and "states_as_outputs" in err
