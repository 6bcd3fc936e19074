"""hilstab robust-bmax / milling-chart: the jobs' answers from the console, progress on stderr."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.cli.main import main
from app.engine.stability.bmax import b_max
from app.engine.stability.delay import single_mode
from app.engine.stability.milling import MillingSetup
from app.engine.stability.semidiscretisation import depth_limits, milling_plant
from app.engine.structure.rig import RigDescription, build_rig, with_parameters
from tests.helpers import small_rig_doc


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_robust_bmax_json_and_samples_csv(capsys, tmp_path: Path) -> None:
    rig = tmp_path / "rig.json"
    rig.write_text(json.dumps(small_rig_doc()))
    csv = tmp_path / "s.csv"
    code, out, _ = run(capsys, "robust-bmax", str(rig), "--param", "actuators[0].kd_Ns_per_m=uniform(20,40)",
                       "--param", "materials.steel.E_Pa=lognormal(2.1e11,5e9)", "--samples", "12", "--seed", "4",
                       "--depth-limit", "880", "--samples-csv", str(csv), "--json")
    assert code == 0
    d = json.loads(out)
    assert set(d["sensitivity"]) == {"actuators[0].kd_Ns_per_m", "materials.steel.E_Pa"}
    assert "samples_table" not in d and 0 <= d["probability_below"] <= 1
    rows = csv.read_text().strip().splitlines()
    assert rows[0].startswith("sample,actuators[0].kd_Ns_per_m,materials.steel.E_Pa,b_max") and len(rows) == 13
    first = rows[1].split(",")
    desc = RigDescription.from_dict(small_rig_doc())
    ref = b_max(build_rig(with_parameters(desc, {"actuators[0].kd_Ns_per_m": float(first[1]),
                                                 "materials.steel.E_Pa": float(first[2])})).model).b_max
    assert float(first[3]) == pytest.approx(ref, rel=1e-9)
    b = np.array([float(r.split(",")[3]) for r in rows[1:]])
    assert d["b_max"]["percentiles"]["50"] == pytest.approx(np.median(b), rel=1e-14)
    code, out, _ = run(capsys, "robust-bmax", str(rig), "--param", "actuators[0].kd_Ns_per_m=uniform(20,40)",
                       "--samples", "6", "--seed", "4")
    assert code == 0 and "P50" in out and "spearman" in out


def test_robust_bmax_refusals(capsys, tmp_path: Path) -> None:
    code, _, err = run(capsys, "robust-bmax", "--preset", "seed-rig", "--param", "materials.steel.E_Pa=gauss(1,2)")
    assert code == 2 and "normal(MEAN,STD)" in err
    code, _, err = run(capsys, "robust-bmax", "--preset", "seed-rig", "--param", "materials.nope.E_Pa=normal(1,2)")
    assert code == 2 and "does not exist" in err


def test_milling_chart_json(capsys, tmp_path: Path) -> None:
    sys = single_mode(0.03993, 922 * 2 * np.pi, 0.011, units={"length": "m", "force": "N", "time": "s"})
    model = tmp_path / "sdof.json"
    model.write_text(json.dumps(sys.to_dict()))
    code, out, _ = run(capsys, "milling-chart", str(model), "--teeth", "2", "--kt", "600", "--kr", str(1 / 3),
                       "--immersion", "0.05", "--mode", "down", "--x-channel", "x,F", "--speed-min", "8850",
                       "--speed-max", "16936", "--points", "2", "--json")
    assert code == 0
    d = json.loads(out)
    assert d["boundary"] == ["hopf", "flip"] and d["method"] == "semi-discretisation"
    ref = depth_limits(milling_plant(sys, ("x", "F")), MillingSetup(2, 6e8, 1 / 3, 0.05, "down"),
                       [8850.0, 16936.0], 0.005, 2e-3)
    np.testing.assert_allclose(d["depth_limit"], ref.depth_limit, rtol=0.01)
    code, _, err = run(capsys, "milling-chart", str(model), "--teeth", "2", "--kt", "600", "--kr", "0.3",
                       "--immersion", "0.05", "--x-channel", "x", "--speed-min", "1", "--speed-max", "2")
    assert code == 2 and "OUTPUT,INPUT" in err
