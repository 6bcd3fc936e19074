"""``hilstab identify`` and ``hilstab compare`` on a CSV generated from a known model."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.cli.main import main
from app.engine.core.frequency import frequency_response
from app.engine.core.statespace import StateSpace
from tests.helpers import TWO_MODE_WN_RAD_S, TWO_MODE_ZETA, two_mode_truth

WN = TWO_MODE_WN_RAD_S
ZETA = TWO_MODE_ZETA


def truth() -> StateSpace:
    return two_mode_truth()


def write_csv(tmp_path: Path, points: int = 300) -> str:
    w = np.linspace(60.0, 1200.0, points)
    g = frequency_response(truth(), w)
    rng = np.random.default_rng(0)
    lines = ["omega_rad_s,output,input,real,imag"]
    for o, out in enumerate(("y_a", "y_t")):
        for i, inp in enumerate(("u", "w")):
            y = g[o, i] * (1 + 0.003 * (rng.standard_normal(points) + 1j * rng.standard_normal(points)) / np.sqrt(2))
            lines += [f"{float(w[f])!r},{out},{inp},{float(y[f].real)!r},{float(y[f].imag)!r}" for f in range(points)]
    path = tmp_path / "meas.csv"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def test_identify_json_save_and_compare(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    meas = write_csv(tmp_path)
    saved = tmp_path / "id4.json"
    code = main(["identify", meas, "--order", "4", "--velocity-outputs", "--state-form", "measured_outputs",
                 "--save", str(saved), "--json"])
    out = capsys.readouterr().out
    assert code == 0
    body = json.loads(out)
    assert set(body) == {"model_id", "model", "fit"}
    assert body["model"]["outputs"] == ["y_a", "y_t", "dy_a", "dy_t"]
    np.testing.assert_allclose(body["model"]["C"], np.eye(4), atol=1e-12)
    got = sorted(p["omega_n_rad_s"] for p in body["fit"]["poles"])
    np.testing.assert_allclose(got, WN, rtol=2e-3)
    assert json.loads(saved.read_text())["A"] == body["model"]["A"]
    # the truth as a model file, and a detuned one
    t = truth()
    (tmp_path / "truth.json").write_text(json.dumps({"name": "truth", **t.to_dict()}))
    off = StateSpace.from_arrays(t.A * 1.05, t.B, t.C, inputs=list(t.inputs), outputs=list(t.outputs))
    (tmp_path / "off.json").write_text(json.dumps({"name": "detuned", **off.to_dict()}))
    code = main(["compare", meas, str(saved), str(tmp_path / "truth.json"), str(tmp_path / "off.json"), "--json"])
    res = json.loads(capsys.readouterr().out)
    assert code == 0
    names = [m["name"] for m in res["models"]]
    assert names == [body["model"]["name"], "truth", "detuned"]
    nrmse = {m["name"]: m["nrmse"] for m in res["models"]}
    assert nrmse["detuned"] > 5 * nrmse["truth"]
    assert abs(nrmse[names[0]] - nrmse["truth"]) < 0.2 * nrmse["truth"]  # identified = truth within the noise
    assert res["models"][0]["n_params"] == body["fit"]["n_params"]
    # human-readable output
    assert main(["compare", meas, str(tmp_path / "truth.json")]) == 0
    assert "best: truth" in capsys.readouterr().out


def test_auto_human_output_and_strict(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    meas = write_csv(tmp_path, points=200)
    assert main(["identify", meas, "--order", "auto", "--max-order", "6"]) == 0
    out = capsys.readouterr().out
    assert "order 4" in out and "chi2_per_dof" in out
    # order 2 cannot explain two modes: --strict turns the warning into exit 1
    assert main(["identify", meas, "--order", "2", "--strict"]) == 1
    captured = capsys.readouterr()
    assert "warning:" in captured.out and "warning(s)" in captured.err


def test_bad_input_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    meas = write_csv(tmp_path, points=100)
    assert main(["identify", meas, "--order", "0"]) == 2
    assert "order" in capsys.readouterr().err
    assert main(["identify", meas, "--order", "4", "--outputs", "y_z"]) == 2
    assert "y_z" in capsys.readouterr().err
    assert main(["identify", str(tmp_path / "missing.csv"), "--order", "4"]) == 2
    with pytest.raises(SystemExit) as exc:
        main(["identify", meas, "--order", "four"])
    assert exc.value.code == 2
