"""``hilstab diagnose MODEL.json MEAS.csv``: same report as the API, model inline, exit codes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.cli.main import main
from app.engine.core.statespace import StateSpace
from tests.engine.diagnose.diagnose_cases import CHANNELS, channel_matrix, eq520, noisy

W = np.geomspace(20.0, 3000.0, 300)


def write_case(tmp_path: Path, G: np.ndarray) -> tuple[str, str]:
    model = tmp_path / "model.json"
    model.write_text(json.dumps({**eq520().to_dict(), "name": "eq520"}))
    Gm, sigma = noisy(G, np.random.default_rng(2))
    lines = ["omega_rad_s,output,input,real,imag,std"]
    for k, (o, i) in enumerate(CHANNELS):
        for f, w in enumerate(W):
            lines.append(f"{float(w)!r},{o},{i},{float(Gm[k, f].real)!r},{float(Gm[k, f].imag)!r},{float(sigma[k, f])!r}")
    meas = tmp_path / "meas.csv"
    meas.write_text("\n".join(lines) + "\n")
    return str(model), str(meas)


def test_json_report_with_the_augmented_model_inline(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    G = channel_matrix(eq520(), W)
    G[[0, 2]] *= 1.0 / (1.0 + 1j * W / 900.0)  # an actuator lag on u
    model, meas = write_case(tmp_path, G)
    code = main(["diagnose", model, meas, "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert [e["kind"] for e in out["effects"]] == ["actuator_lag"]
    np.testing.assert_allclose(out["effects"][0]["parameters"]["bandwidth_rad_s"], 900.0, rtol=0.03)
    assert "augmented_model_id" not in out
    aug = StateSpace.from_dict(out["augmented_model"])
    assert aug.n_states == 5
    assert out["impact"]["b_max_after"] is not None


def test_human_output_and_noise_only(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model, meas = write_case(tmp_path, channel_matrix(eq520(), W))
    code = main(["diagnose", model, meas])
    text = capsys.readouterr().out
    assert code == 0 and "verdict: no effect" in text
    code = main(["diagnose", model, meas, "--json"])
    out = json.loads(capsys.readouterr().out)
    assert out["effects"] == [] and out["augmented_model"] is None


def test_bad_input_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model, meas = write_case(tmp_path, channel_matrix(eq520(), W))
    assert main(["diagnose", model, str(tmp_path / "missing.csv")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["diagnose", model, meas, "--max-effects", "0"]) == 2
    assert "max_effects" in capsys.readouterr().err
