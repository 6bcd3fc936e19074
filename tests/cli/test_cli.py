"""The console verbs: same engine answers as the API, JSON output, exit codes 0/1/2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.cli.main import COMMANDS, build_parser, main
from app.db import migrate
from app.db.session import make_engine

REPO = Path(__file__).resolve().parents[2]


def write_model(tmp_path: Path, body: dict[str, Any], name: str = "model.json") -> str:
    path = tmp_path / name
    path.write_text(json.dumps(body))
    return str(path)


def oscillator(wn: float = 100.0, zeta: float = 0.02) -> dict[str, Any]:
    return {"name": "osc", "A": [[0.0, 1.0], [-wn**2, -2 * zeta * wn]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]],
            "inputs": ["w"], "outputs": ["y_t"], "units": {"length": "mm"}}


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_every_topic_registers(capsys) -> None:
    parser = build_parser()
    assert len(COMMANDS) >= 4
    with pytest.raises(SystemExit) as exc:
        parser.parse_args(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for verb in ("serve", "db", "seed", "poles", "frf"):
        assert verb in out


def test_poles_json_matches_the_analytic_values(tmp_path, capsys) -> None:
    wn, zeta = 250.0, 0.05
    code, out, err = run(capsys, "poles", write_model(tmp_path, oscillator(wn, zeta)), "--json")
    assert code == 0, err
    body = json.loads(out)
    assert body["stable"] is True and body["n_states"] == 2
    for p in body["poles"]:
        np.testing.assert_allclose(p["omega_n_rad_s"], wn, rtol=1e-12)
        np.testing.assert_allclose(p["zeta"], zeta, rtol=1e-10)
        np.testing.assert_allclose(abs(p["imag"]), wn * np.sqrt(1 - zeta**2), rtol=1e-12)


def test_poles_human_output_and_stability_check(tmp_path, capsys) -> None:
    code, out, _ = run(capsys, "poles", write_model(tmp_path, oscillator()))
    assert code == 0 and "omega_n_rad_s" in out and "stable" in out
    unstable = {"A": [[0.5]], "B": [[1.0]], "C": [[1.0]]}
    code, out, err = run(capsys, "poles", write_model(tmp_path, unstable), "--require-stable")
    assert code == 1 and "unstable" in err
    code, _, _ = run(capsys, "poles", write_model(tmp_path, unstable))
    assert code == 0  # no check asked for


def test_frf_json_matches_the_analytic_response(tmp_path, capsys) -> None:
    wn, zeta = 100.0, 0.02
    code, out, err = run(capsys, "frf", write_model(tmp_path, oscillator(wn, zeta)), "--omega-min", "10",
                         "--omega-max", "1000", "--points", "21", "--json")
    assert code == 0, err
    body = json.loads(out)
    w = np.array(body["omega_rad_s"])
    np.testing.assert_allclose(w, np.logspace(1, 3, 21), rtol=1e-14)
    (ch,) = body["channels"]
    g = np.array(ch["real"]) + 1j * np.array(ch["imag"])
    np.testing.assert_allclose(g, 1.0 / (wn**2 - w**2 + 2j * zeta * wn * w), rtol=1e-12)


def test_frf_csv_output_loads_back_as_a_measurement(tmp_path, capsys) -> None:
    from app.engine.core.fdata import parse_frf_csv

    code, out, _ = run(capsys, "frf", write_model(tmp_path, oscillator()), "--omega", "1", "10", "100")
    assert code == 0
    (fd,) = parse_frf_csv(out)
    assert fd.omega_rad_s.tolist() == [1.0, 10.0, 100.0]
    np.testing.assert_allclose(fd.response[0, 2], 1.0 / (2j * 0.02 * 100.0 * 100.0), rtol=1e-12)


def test_saved_get_answer_works_as_model_file(tmp_path, capsys) -> None:
    saved = {**oscillator(), "id": 4, "n_states": 2, "source": "user", "created_at": "2026-01-01T00:00:00Z",
             "D": [[0.0]], "meta": {}}
    code, _, err = run(capsys, "poles", write_model(tmp_path, saved))
    assert code == 0, err


@pytest.mark.parametrize("argv_tail,needle", [
    (["poles", "{missing}"], "no such file"),
    (["poles", "{notjson}"], "not valid JSON"),
    (["poles", "{array}"], "JSON object"),
    (["poles", "{nonsquare}"], "DimensionMismatch (A)"),
    (["poles", "{nan}"], "NonFiniteValue"),
    (["frf", "{good}", "--omega-min", "1"], "--points"),
    (["frf", "{good}", "--omega", "1", "--points", "3"], "not both"),
    (["frf", "{good}", "--omega", "-1"], "omega_rad_s"),
    (["frf", "{good}", "--omega", "1", "--outputs", "nope"], "UnknownChannel"),
    (["frf", "{good}", "--omega-min", "0", "--omega-max", "1", "--points", "3"], "omega_min"),
])
def test_bad_input_exits_2_with_the_reason(tmp_path, capsys, argv_tail: list[str], needle: str) -> None:
    files = {
        "missing": str(tmp_path / "nope.json"),
        "notjson": write_model(tmp_path, {}, "bad.json"),
        "array": write_model(tmp_path, [1, 2], "array.json"),  # type: ignore[arg-type]
        "nonsquare": write_model(tmp_path, {"A": [[1.0, 2.0]], "B": [[1.0]], "C": [[1.0]]}, "ns.json"),
        "good": write_model(tmp_path, oscillator(), "good.json"),
    }
    (tmp_path / "bad.json").write_text("{not json")
    nan_path = tmp_path / "nan.json"
    nan_path.write_text('{"A": [[NaN]], "B": [[1]], "C": [[1]]}')
    files["nan"] = str(nan_path)
    argv = [a.format(**files) for a in argv_tail]
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert needle in err, err
    assert out == ""


def test_usage_errors_exit_2(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["poles"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        main(["no-such-verb"])
    assert exc.value.code == 2


def test_db_upgrade_current_and_seed(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setenv("HILSTAB_DATA_DIR", str(tmp_path))
    monkeypatch.delenv("HILSTAB_DATABASE_URL", raising=False)
    code, _, err = run(capsys, "seed")
    assert code == 2 and "hilstab db upgrade" in err
    code, out, _ = run(capsys, "db", "current", "--json")
    assert code == 1 and json.loads(out)["current"] is None
    assert run(capsys, "db", "upgrade")[0] == 0
    code, out, _ = run(capsys, "db", "current", "--json")
    assert code == 0 and json.loads(out)["current"] == migrate.head_revision()
    code, out, _ = run(capsys, "seed", "--json")
    assert code == 0
    assert json.loads(out)["created"] == ["eq-5.14-fe-reduced", "eq-5.14-as-printed", "eq-5.20-identified"]
    code, out, _ = run(capsys, "seed", "--json")  # idempotent
    assert json.loads(out) == {"created": [], "already_present": ["eq-5.14-fe-reduced", "eq-5.14-as-printed",
                                                                  "eq-5.20-identified"]}
    engine = make_engine(f"sqlite:///{tmp_path / 'hilstab.sqlite3'}")
    with engine.connect() as conn:
        assert conn.exec_driver_sql("SELECT COUNT(*) FROM models WHERE source = 'seed'").scalar() == 3
    engine.dispose()


def test_bad_configuration_exits_2(capsys, monkeypatch) -> None:
    monkeypatch.setenv("HILSTAB_AUTH_MODE", "token")
    monkeypatch.setenv("HILSTAB_API_TOKEN", "short")
    code, _, err = run(capsys, "db", "current")
    assert code == 2 and "API_TOKEN" in err


def test_console_script_entry_point_runs(tmp_path) -> None:
    """`python -m app.cli.main` is what the `hilstab` console script calls."""
    path = write_model(tmp_path, oscillator())
    proc = subprocess.run([sys.executable, "-m", "app.cli.main", "poles", path, "--json"], cwd=REPO,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert len(json.loads(proc.stdout)["poles"]) == 2


def test_serve_refuses_a_database_that_is_behind(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setenv("HILSTAB_DATA_DIR", str(tmp_path))
    monkeypatch.delenv("HILSTAB_DATABASE_URL", raising=False)
    monkeypatch.delenv("HILSTAB_AUTO_UPGRADE", raising=False)
    code, _, err = run(capsys, "serve", "--port", "1")
    assert code == 2 and "hilstab db upgrade" in err


def test_unreachable_database_exits_2(capsys, monkeypatch) -> None:
    monkeypatch.setenv("HILSTAB_DATABASE_URL", "postgresql+psycopg://nobody@127.0.0.1:1/none")
    code, _, err = run(capsys, "db", "upgrade")
    assert code == 2 and "cannot use the database" in err
