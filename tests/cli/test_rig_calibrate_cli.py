"""``hilstab rig calibrate RIG.json --measurement MEAS.csv --parameters ...`` (issue 13)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.cli.main import main
from app.engine.structure.rig import RigDescription, build_rig, with_parameters
from tests.engine.diagnose.diagnose_cases import CHANNELS, channel_matrix, noisy
from tests.helpers import small_rig_doc

W = np.geomspace(40.0, 4000.0, 200)
E, KD = "materials.al.E_Pa", "actuators[0].kd_Ns_per_m"
TRUE = {E: 7.0e10 * 0.95, KD: 30.0 * 1.2}


def write(tmp_path: Path, scale: float = 1.0) -> tuple[str, str]:
    truth = build_rig(with_parameters(RigDescription.from_dict(small_rig_doc()), TRUE)).model
    Gm, sigma = noisy(channel_matrix(truth, W), np.random.default_rng(9))
    lines = ["omega_rad_s,output,input,real,imag,std"]
    for k, (o, i) in enumerate(CHANNELS):
        for f, w in enumerate(W):
            g = Gm[k, f] * scale
            lines.append(f"{float(w)!r},{o},{i},{float(g.real)!r},{float(g.imag)!r},{float(sigma[k, f] * scale)!r}")
    meas = tmp_path / "meas.csv"
    meas.write_text("\n".join(lines) + "\n")
    rig = tmp_path / "rig.json"
    rig.write_text(json.dumps(small_rig_doc()))
    return str(rig), str(meas)


def test_two_parameters_from_the_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rig, meas = write(tmp_path)
    assert main(["rig", "calibrate", rig, "--measurement", meas, "--parameters", E, KD, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    by = {p["path"]: p for p in out["parameters"]}
    for path, true in TRUE.items():
        np.testing.assert_allclose(by[path]["value"], true, rtol=0.01)
        assert by[path]["ci95_low"] <= true <= by[path]["ci95_high"]
    np.testing.assert_allclose(out["rig"]["materials"]["al"]["E_Pa"], by[E]["value"])
    assert out["frf_fit"]["nrmse_after"] < 0.2 * out["frf_fit"]["nrmse_before"]
    assert main(["rig", "calibrate", rig, "--measurement", meas, "--parameters", E, KD]) == 0
    text = capsys.readouterr().out
    assert text.startswith("NRMSE") and "correlation" in text


def test_units_mismatch_is_refused_with_the_fix(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rig, meas = write(tmp_path, scale=1e3)  # the numbers in mm, the file says nothing
    assert main(["rig", "calibrate", rig, "--measurement", meas, "--parameters", E]) == 2
    err = capsys.readouterr().err
    assert "units mismatch" in err and """--units '{"length": "mm"}'""" in err
    assert main(["rig", "calibrate", rig, "--measurement", meas, "--parameters", E, "--units",
                 '{"length": "mm"}', "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(out["parameters"][0]["value"], TRUE[E], rtol=0.05)
