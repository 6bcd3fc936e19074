"""hilstab bmax / lobes / root-locus / rig root-locus / rig pd-optimum: the API's JSON, exit codes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.cli.main import main
from tests.api.test_rigs import small_doc
from tests.api.test_stability import eq_5_20_body


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def model_file(tmp_path: Path) -> str:
    p = tmp_path / "m.json"
    p.write_text(json.dumps(eq_5_20_body()))
    return str(p)


def test_bmax_json_and_single_mode_formula(capsys, tmp_path: Path, model_file: str) -> None:
    k, m, zeta = 4e5, 1.5, 0.02
    wn = np.sqrt(k / m)
    osc = {"A": [[0, 1], [-k / m, -2 * zeta * wn]], "B": [[0], [1 / m]], "C": [[1, 0]], "inputs": ["w"],
           "outputs": ["y_t"]}
    p = tmp_path / "osc.json"
    p.write_text(json.dumps(osc))
    code, out, _ = run(capsys, "bmax", str(p), "--json")
    assert code == 0
    d = json.loads(out)
    assert d["b_max"] == pytest.approx(2 * k * zeta * (1 + zeta), rel=1e-9)
    assert d["b_max_unit"] == "N/m"
    code, out, _ = run(capsys, "bmax", model_file, "--cutting-coefficient", "2000", "--json")
    d = json.loads(out)
    assert d["depth_limit"] == pytest.approx(d["b_max"] / 2000) and d["depth_limit_unit"] == "mm"
    code, _, err = run(capsys, "bmax", model_file, "--output", "y_x")
    assert code == 2 and "UnknownChannel (output)" in err


def test_lobes_matches_the_service_result(capsys, model_file: str) -> None:
    from app.domains.analyses.stability_schemas import StabilityRequest
    from app.domains.analyses.stability_service import stability_result
    from app.engine.core.statespace import StateSpace

    code, out, _ = run(capsys, "lobes", model_file, "--cutting-coefficient", "2000", "--speed-min", "1000",
                       "--speed-max", "10000", "--milling-teeth", "2", "--kt", "2000", "--json")
    assert code == 0
    d = json.loads(out)
    body = eq_5_20_body()
    ref = stability_result(StateSpace.from_dict(body), StabilityRequest(
        cutting_coefficient_N_per_mm2=2000.0, spindle_speed_rpm=[1000.0, 10000.0],
        milling={"teeth": 2, "K_t_N_per_mm2": 2000.0, "K_r": 0.3, "radial_immersion": 1.0}))
    assert d["b_max"] == ref["b_max"] and d["lobes"][0]["b_lim"] == ref["lobes"][0]["b_lim"]
    assert d["milling"]["asymptote"] == ref["milling"]["asymptote"]
    code, _, err = run(capsys, "lobes", model_file, "--speed-min", "1000")
    assert code == 2 and "speed-max" in err
    code, _, err = run(capsys, "lobes", model_file, "--milling-teeth", "2")
    assert code == 2 and "--kt" in err


def test_root_locus_json(capsys, model_file: str) -> None:
    code, out, _ = run(capsys, "root-locus", model_file, "--input", "u", "--output", "dy_a", "--gain-max", "50",
                       "--points", "40", "--json")
    assert code == 0
    d = json.loads(out)
    assert len(d["branches"]) == 4 and len(d["zeros"]) == 3 and len(d["gains"]) >= 40
    body = eq_5_20_body()
    A, b = np.array(body["A"]), np.array(body["B"])[:, 0]
    last = np.array([complex(x["real"][-1], x["imag"][-1]) for x in d["branches"]])
    ref = np.linalg.eigvals(A - d["gains"][-1] * np.outer(b, np.eye(4)[2]))
    assert max(np.min(np.abs(ref - p)) / abs(p) for p in last) < 1e-9
    code, _, err = run(capsys, "root-locus", model_file, "--input", "u", "--output", "dy_a", "--gain-min", "3",
                       "--gain-max", "1")
    assert code == 2 and "gain_max" in err


def test_rig_verbs(capsys, tmp_path: Path) -> None:
    p = tmp_path / "rig.json"
    p.write_text(json.dumps(small_doc()))
    code, out, _ = run(capsys, "rig", "root-locus", str(p), "--kd-max", "150", "--points", "30", "--json")
    assert code == 0
    d = json.loads(out)
    assert "tool_bending" in [b["label"] for b in d["branches"]]
    code, out, _ = run(capsys, "rig", "pd-optimum", str(p), "--points", "9", "--json")
    assert code == 0
    d = json.loads(out)
    assert d["kd_base"] == 30.0 and len(d["curve"]["kd"]) == 9
    code, out, _ = run(capsys, "rig", "pd-optimum", str(p), "--points", "9")
    assert code == 0 and "ratio b_max(opt)/b_max(base)" in out
    code, _, err = run(capsys, "rig", "pd-optimum", str(p), "--points", "1")
    assert code == 2
