"""``hilstab synthesize``: the API's answer from a file, and refusals with exit code 2."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.cli.main import main
from tests.engine.synthesis.synthesis_cases import published_model


def test_synthesize_model_file_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sys = published_model("eq_5_14_fe_reduced")
    f = tmp_path / "m.json"
    f.write_text(json.dumps(sys.to_dict()))
    assert main(["synthesize", str(f), "--method", "hinf", "--min-damping", "0.1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["verified"] and out["constraints"]["min_damping"] == 0.1
    K = np.array(out["controller"]["K"])
    poles = np.linalg.eigvals(sys.A + sys.B[:, [0]] @ K)
    assert np.all(poles.real < 0) and np.all(-poles.real / np.abs(poles) >= 0.1 - 1e-6)
    assert [r["design"] for r in out["comparison"]] == ["base PD", "optimal-damping PD", "hinf"]


def test_synthesize_plant_file_human(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "p.json"
    f.write_text(json.dumps({"plant": {
        "A": [[0, 10, 2], [-1, 1, 0], [0, 2, -5]], "B1": [[1], [0], [1]], "B2": [[0], [1], [0]],
        "C1": [[1, 0, 0], [0, 0, 0]], "D12": [[0], [1]], "C2": [[0, 1, 0]], "D21": [[2]]}}))
    assert main(["synthesize", str(f), "--method", "hinf"]) == 0
    text = capsys.readouterr().out
    assert "output feedback: verified=True" in text and "dynamic controller of order 3" in text


def test_synthesize_refusals_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "m.json"
    f.write_text(json.dumps(published_model("eq_5_20_identified").to_dict()))
    assert main(["synthesize", str(f), "--method", "hinf", "--roles", '{"actuator": "u"}']) == 2
    assert "UnknownRole (roles.actuator)" in capsys.readouterr().err
    assert main(["synthesize", str(f), "--method", "lqr", "--min-damping", "0.2"]) == 2
    assert "constraints.min_damping" in capsys.readouterr().err
    assert main(["synthesize", str(tmp_path / "missing.json"), "--method", "h2"]) == 2
