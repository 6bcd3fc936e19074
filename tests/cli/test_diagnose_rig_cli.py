"""``hilstab diagnose`` in a user's hands (issue 13): --units, the units message and its fix, a stored
measurement's GET answer as the file, and the rig-level diagnosis (--preset / --rig, parameter_error).

The data are written by ``hilstab frf`` (as a user would) or generated with hidden truth and noise.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.cli.main import main
from app.engine.structure.rig import build_rig, load_preset, with_parameters
from tests.engine.diagnose.diagnose_cases import OMEGA, channel_matrix, eq520, measurement

MM = {"length": "mm", "force": "N", "time": "s"}


def frf_csv(tmp_path: Path, capsys: pytest.CaptureFixture[str], model: str) -> str:
    """The long CSV ``hilstab frf`` writes for ``model`` (no units column: the numbers are the model's)."""
    assert main(["frf", model, "--omega-min", "20", "--omega-max", "3000", "--points", "300"]) == 0
    path = tmp_path / "meas.csv"
    path.write_text(capsys.readouterr().out)
    return str(path)


@pytest.fixture
def mm_case(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[str, str]:
    model = tmp_path / "model_mm.json"
    model.write_text(json.dumps({**eq520().to_dict(), "units": MM, "name": "eq520 in mm"}))
    return str(model), frf_csv(tmp_path, capsys, str(model))


def test_units_mismatch_message_and_fix(mm_case: tuple[str, str], capsys: pytest.CaptureFixture[str]) -> None:
    model, meas = mm_case
    assert main(["diagnose", model, meas]) == 0
    text = capsys.readouterr().out
    assert text.startswith("units mismatch")
    assert """fix: --units '{"length": "mm"}'""" in text
    assert main(["diagnose", model, meas, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["units_check"]["consistent"] is False and out["units_check"]["factor"] == 1000.0
    assert out["units_check"]["likely_measurement_units"] == {"length": "mm"}
    assert out["effects"] == [] and out["verdict"].startswith("units mismatch")
    # the printed fix works
    assert main(["diagnose", model, meas, "--units", '{"length": "mm"}', "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["units_check"]["consistent"] is True and out["effects"] == []
    assert out["error_before"]["nrmse"] < 1e-9


def test_compare_and_identify_report_units(mm_case: tuple[str, str], tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    model, meas = mm_case
    assert main(["compare", meas, model]) == 0
    assert capsys.readouterr().out.startswith("units mismatch")
    assert main(["compare", meas, model, "--units", '{"length": "mm"}', "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["units_check"]["consistent"] is True and out["models"][0]["nrmse"] < 1e-9
    # identify: the saved model states the units it was fitted in; a reference model checks them
    saved = tmp_path / "ident.json"
    assert main(["identify", meas, "--order", "4", "--reference", model, "--save", str(saved), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["fit"]["units_check"]["consistent"] is False and out["fit"]["units"]["length"] == "m"
    assert main(["identify", meas, "--order", "4", "--units", '{"length": "mm"}', "--reference", model,
                 "--save", str(saved), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["fit"]["units_check"]["consistent"] is True
    doc = json.loads(saved.read_text())
    assert doc["units"]["length"] == "mm" and doc["meta"]["identification"]["units"]["length"] == "mm"


def test_rig_usage_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model = tmp_path / "m.json"
    model.write_text(json.dumps(eq520().to_dict()))
    assert main(["diagnose", str(model)]) == 2
    assert "MODEL.json MEAS.csv" in capsys.readouterr().err
    assert main(["diagnose", str(model), "x.csv", "--preset", "seed-rig"]) == 2
    assert main(["diagnose", str(model), "x.csv", "--rig-parameters", "actuators[0].ks_N_per_m"]) == 2
    assert "needs a rig" in capsys.readouterr().err
    assert main(["diagnose", "x.csv", "--preset", "no-such-rig"]) == 2


def test_rig_level_diagnosis_names_the_parameter(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A measurement of the seed rig with k_s 5 % stiffer (hidden), diagnosed from --preset and from --rig."""
    desc = load_preset("seed-rig")
    path = "actuators[0].ks_N_per_m"
    ks0 = desc.to_dict()["actuators"][0]["ks_N_per_m"]
    truth = build_rig(with_parameters(desc, {path: 1.05 * ks0})).model
    fd = measurement(channel_matrix(truth, OMEGA), 21)
    meas = tmp_path / "rig.json"
    meas.write_text(json.dumps(fd.to_dict()))
    rig_file = tmp_path / "rig_desc.json"
    rig_file.write_text(json.dumps(desc.to_dict()))
    for source in (["--preset", "seed-rig"], ["--rig", str(rig_file)]):
        assert main(["diagnose", str(meas), *source, "--rig-parameters", path, "materials.steel.E_Pa",
                     "--effects", "parameter_error", "time_delay", "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["units_check"]["consistent"] is True
        assert [e["kind"] for e in out["effects"]] == ["parameter_error"], [e["evidence"] for e in out["effects"]]
        p = out["effects"][0]["parameters"]
        assert p["parameter"] == path
        np.testing.assert_allclose(p["relative_change"], 0.05, atol=0.002)
        assert out["augmented_model"] is not None


def test_rig_level_diagnosis_names_a_confounded_pair(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """k_s 5 % stiffer (hidden) with K_P and k_s both offered: the answer moves one, names the other as
    confounded with it and gives the combination the data determine (K_P - k_s), in the human output too."""
    desc = load_preset("seed-rig")
    ks, kp = "actuators[0].ks_N_per_m", "actuators[0].kp_N_per_m"
    truth = build_rig(with_parameters(desc, {ks: 1.05 * desc.to_dict()["actuators"][0]["ks_N_per_m"]})).model
    meas = tmp_path / "rig.json"
    meas.write_text(json.dumps(measurement(channel_matrix(truth, OMEGA), 22).to_dict()))
    assert main(["diagnose", str(meas), "--preset", "seed-rig", "--rig-parameters", ks, kp,
                 "--effects", "parameter_error"]) == 0
    text = capsys.readouterr().out
    assert "unique=False" in text and "confounded with" in text
    note = next(line for line in text.splitlines() if line.startswith("note: ") and "confounded" in line)
    assert ks in note and kp in note and "only " in note
    assert "verdict: explained" in text
