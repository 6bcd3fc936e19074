"""Start-up cost of the CLI: building the parser and running a light verb import no heavy library.

Every ``hilstab`` call builds the whole argparse tree, so a topic module imports its engine
(cvxpy through the synthesis, matplotlib for figures, dask for jobs, SQLAlchemy for the
database verbs) inside the handlers that use it. The checks run in a fresh interpreter:
this test process has imported all of them already.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

#: Imported only by the verbs that need them.
HEAVY = ("cvxpy", "matplotlib", "dask", "distributed", "sqlalchemy")

_PROBE = """
import json, sys
heavy = {heavy!r}
def loaded():
    return sorted(m for m in heavy if m in sys.modules)
import app.cli.main as cli
after_import = loaded()
parser = cli.build_parser()
parser.parse_args(["poles", {model!r}])
after_parse = loaded()
code = cli.main(["poles", {model!r}, "--json"])
print(json.dumps({{"import": after_import, "parse": after_parse, "poles": loaded(), "code": code}}))
"""


def _probe(tmp_path: Path) -> dict[str, object]:
    model = tmp_path / "osc.json"
    model.write_text(json.dumps({"A": [[0, 1], [-298116, -15.8]], "B": [[0], [1]], "C": [[1, 0]],
                                 "inputs": ["w"], "outputs": ["y_t"]}))
    proc = subprocess.run([sys.executable, "-c", _PROBE.format(heavy=HEAVY, model=str(model))], cwd=REPO,
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    result: dict[str, object] = json.loads(proc.stdout.strip().splitlines()[-1])
    return result


def test_import_parse_and_poles_load_no_heavy_library(tmp_path: Path) -> None:
    seen = _probe(tmp_path)
    assert seen["code"] == 0
    assert seen["import"] == [], "import app.cli.main loaded these"
    assert seen["parse"] == [], "building the parser loaded these"
    assert seen["poles"] == [], "hilstab poles loaded these"


def test_constants_written_out_in_the_cli_match_the_engine() -> None:
    from app.cli import identification, synthesis
    from app.engine.identification.identify import DEFAULT_MAX_ORDER
    from app.engine.synthesis import METHODS

    assert tuple(synthesis.METHODS) == tuple(METHODS)
    assert identification.DEFAULT_MAX_ORDER == DEFAULT_MAX_ORDER


def test_lazy_effect_kinds_check_values_and_show_in_the_help(capsys: pytest.CaptureFixture[str]) -> None:
    from app.cli.main import main
    from app.engine.diagnose import ALL_KINDS

    with pytest.raises(SystemExit) as exc:
        main(["diagnose", "m.json", "meas.csv", "--effects", "time_delay", "no_such_kind"])
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert "usage: hilstab diagnose" in err and "invalid choice: 'no_such_kind'" in err
    assert ", ".join(repr(k) for k in ALL_KINDS) in err
    with pytest.raises(SystemExit):
        main(["diagnose", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert f"effect kinds to consider (all by default): {', '.join(ALL_KINDS)}" in out
