"""``hilstab frf --overlay MEAS --units JSON`` (issue 13, item 1): the overlay is read in --units, as
diagnose, compare and identify read their measurements, checked against the model's units first
(the answer's ``units_check``; the message and the fix on stderr, the CSV on stdout untouched) and drawn
in the model's units.

The measurement is the CSV ``hilstab frf`` writes for a model in mm/N: its numbers are in mm/N, but a
CSV carries no units, so read without --units it is taken as m/N, a factor 1000 off.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.cli import figures
from app.cli.main import main
from app.engine.core.frequency import frequency_response
from app.engine.core.statespace import StateSpace
from tests.cli.test_diagnose_rig_cli import frf_csv, mm_case  # noqa: F401  (the fixture and its helper)
from tests.engine.diagnose.diagnose_cases import eq520

ARGS = ["--omega-min", "100", "--omega-max", "1000", "--points", "40", "--outputs", "y_t", "--inputs", "w"]


def test_overlay_without_units_gives_the_units_message(mm_case, capsys: pytest.CaptureFixture[str]) -> None:  # noqa: F811
    model, meas = mm_case
    assert main(["frf", model, *ARGS, "--overlay", meas]) == 0
    cap = capsys.readouterr()
    assert cap.out.startswith("omega_rad_s,output,input")  # the CSV is untouched
    assert "units mismatch" in cap.err and """fix: --units '{"length": "mm"}'""" in cap.err
    assert main(["frf", model, *ARGS, "--overlay", meas, "--json"]) == 0
    uc = json.loads(capsys.readouterr().out)["units_check"]
    assert uc["consistent"] is False and uc["factor"] == 1000.0
    assert uc["likely_measurement_units"] == {"length": "mm"}
    assert main(["frf", model, *ARGS, "--overlay", meas, "--units", '{"length": "mm"}', "--json"]) == 0
    cap = capsys.readouterr()
    assert cap.err == "" and json.loads(cap.out)["units_check"]["consistent"] is True


def _plotted(monkeypatch: pytest.MonkeyPatch, argv: list[str]) -> dict[str, np.ndarray]:
    """The y data of every magnitude trace of the figure ``hilstab frf --plot`` would save."""
    seen: dict[str, Any] = {}
    monkeypatch.setattr(figures, "save", lambda fig, path: seen.setdefault("fig", fig))
    assert main(argv) == 0
    return {str(ln.get_gid()): np.asarray(ln.get_ydata()) for ax in seen["fig"].axes for ln in ax.get_lines()
            if str(ln.get_gid() or "").startswith("trace-mag")}


def test_overlay_is_drawn_in_the_models_units(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    # the same system twice: eq. 5.20 read in mm/N, and in m/N (outputs scaled by 1e-3)
    mm = tmp_path / "mm.json"
    mm.write_text(json.dumps({**eq520().to_dict(), "units": {"length": "mm", "force": "N", "time": "s"}}))
    s = eq520()
    si = StateSpace.from_arrays(s.A, s.B, s.C * 1e-3, s.D * 1e-3, s.inputs, s.outputs, {"length": "m", "force": "N"})
    si_path = tmp_path / "si.json"
    si_path.write_text(json.dumps(si.to_dict()))
    meas_m = frf_csv(tmp_path, capsys, str(si_path))  # numbers in m/N (the default units of a CSV)
    argv = ["frf", str(mm), *ARGS, "--overlay", meas_m, "--plot", str(tmp_path / "o.svg")]
    traces = _plotted(monkeypatch, argv)
    assert capsys.readouterr().err == ""  # m/N data against a mm/N model: consistent
    measured = traces["trace-mag-1-y_t_w-measured"]
    w = np.geomspace(20.0, 3000.0, 300)  # frf_csv's grid
    g_mm = np.abs(frequency_response(eq520(), w)[eq520().outputs.index("y_t"), eq520().inputs.index("w")])
    np.testing.assert_allclose(measured, g_mm, rtol=1e-9)  # drawn in mm/N: 1000 times the file's numbers
    # the same numbers declared as mm (wrongly): a units message, and drawn as declared (1000 times smaller)
    traces = _plotted(monkeypatch, [*argv, "--units", '{"length": "mm"}'])
    assert "units mismatch" in capsys.readouterr().err
    np.testing.assert_allclose(traces["trace-mag-1-y_t_w-measured"], g_mm * 1e-3, rtol=1e-9)


def test_units_without_overlay_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model = tmp_path / "m.json"
    model.write_text(json.dumps(eq520().to_dict()))
    assert main(["frf", str(model), *ARGS, "--units", '{"length": "mm"}']) == 2
    assert "--overlay" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["frf", str(model), *ARGS, "--overlay", "x.csv", "--units", "mm"])
    assert exc.value.code == 2
    assert "--units takes JSON" in capsys.readouterr().err
