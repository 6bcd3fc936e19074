"""Schemathesis against a live server, every check, zero failures (issue 15).

A uvicorn server on a fresh database (SQLite; once more on PostgreSQL with fewer examples)
with the reference models and a small stored world (:mod:`tests.api.fuzz_world`: models, a
measurement, a rig and its built model, controllers, analyses, sessions and share links, an
approval, a finished job, tokens). ``st run`` (schemathesis 4, the CLI in a subprocess: one
process, its own event loop, nothing shared with pytest's) tests the committed
``openapi/openapi.json`` with every phase (examples, coverage, fuzzing, stateful links)
and every check but one, deterministically (``--generation-deterministic``, one worker), and
the JSON report must list no failure and no error.

Reaching the success paths: the id parameters (path, query and body: ``model_id``,
``model_ids[*]``, ``rig_id``...) draw from dictionaries of the stored ids 90 % of the time
(10 % generated: the 404 answers stay tested); the DELETE operations get spares of their own
(:data:`tests.api.fuzz_world.SPARES`); the stateful phase follows the links schemathesis
infers from the 201 answers' ``Location`` and bodies. The report's accepted (2xx) counts
per operation are printed and a floor on them is asserted.

What the configuration relaxes, and why (each is a statement about the API, not a failure
set aside):

* ``negative_data_rejection`` is off: pydantic's lax mode accepts what the schema calls the
  wrong type where the meaning is unambiguous (``false`` and ``"1.5"`` for a number, ``2.0``
  for an integer), deliberately, as FastAPI services do; the check would flag every number.
  Wrong types that are not coercible are refused with 422 naming the field, which
  ``tests/api/test_no_server_errors.py`` checks for every route.
* ``positive_data_acceptance`` also accepts 413 and 422 on :data:`DATA_DEPENDENT`: bodies
  whose validity depends on stored data (channel, role and parameter names of the model in
  the path) or on rules across fields that JSON Schema cannot state (matrix shapes agreeing,
  ``kd_min < kd_max``, ``prewarp_rad_s`` only with ``prewarp``). Everything expressible is in
  the schema (page-size maxima, required keys of plants and policies, non-empty matrices,
  NUL-free text), so the other operations keep the strict check. 413 is the compute budget
  (``HILSTAB_MAX_REQUEST_*``) refusing a schema-valid but too large request.
* ``use_after_free`` is off for reading tokens and jobs: their DELETE revokes a token (kept,
  with ``revoked_at``, for the audit) or cancels a job (kept, status ``cancelled``), and
  ``ensure_resource_availability`` for job samples (only robust_bmax jobs have them; the link
  schemathesis infers from ``POST /jobs`` assumes every job does).
* ``not_a_server_error`` accepts 503: the documented answer (with ``Retry-After``, which
  ``response_headers_conformance`` checks) when the heavy-analysis slots are full or a request
  runs past ``HILSTAB_MAX_REQUEST_SECONDS`` (20 s here; a timed-out computation keeps its
  slot until it ends, so a few slow fuzzed syntheses can fill the slots). A 500 still fails.
* ``allow-x00 = false``: no NUL characters are generated. Text and names say
  ``pattern: ^[^\\u0000]*$`` (and are refused with 422 naming the field), but free JSON
  (session states, metadata, policies) refuses NUL at any depth, which would need a recursive
  schema; ``tests/api/test_no_server_errors.py`` sends NUL everywhere.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from tests.api.fuzz_world import SPARES, store_world, world_ids
from tests.live import free_port, running_server

REPO = Path(__file__).resolve().parents[2]
DOCUMENT = REPO / "openapi" / "openapi.json"
pytestmark = pytest.mark.timeout(900)

#: Operations whose schema-valid bodies may still be refused (module docstring): operation id -> why.
#: The list is what a run without it found (ST202 on each of these, on no other operation).
DATA_DEPENDENT: dict[str, str] = {
    "models_create": "A n x n, B n x m, C p x n, D p x m and the name lists must agree; finite entries",
    "measurements_create": "the file's content (CSV, UFF, .mat) and the JSON fields in form strings",
    "synthesis_synthesize_plant": "the plant's blocks must agree in size",
    "synthesis_synthesize_model": "roles and weights name the model's channels",
    "rigs_create": "segments or a preset; materials, sections and positions refer to each other",
    "rigs_calibrate": "targets or measurement_id, not both; parameter paths name the rig's numbers",
    "sessions_post_design_sweep": "kd_min < kd_max",
    "stability_rig_pd_optimum": "kd_min < kd_max",
    "stability_rig_root_locus": "kd_min < kd_max",
    "stability_model_stability": "output and input name the model's channels; a stability limit must exist",
    "stability_model_root_locus": "output and input name the model's channels; gain_min < gain_max",
    "models_frequency_response": "a grid or a list, not both; channel names of the model",
    "reduction_reduce": "states_as_outputs name the model's outputs; the radius keeps a mode",
    "identification_identify": "max_order only with order 'auto'; channels of the measurement",
    "identification_compare": "channels shared by the measurement and the models",
    "diagnosis_diagnose": "the measurement's channels must be the model's; effect kinds; rig parameters",
    "exports_discretize_controller": "prewarp_rad_s only with method prewarp; channels of the plant",
    "approvals_create_approval": "each check's kind and limits; the ids a check needs",
    "jobs_submit": "params depend on the kind (docs/jobs.md)",
}


def write_config(path: Path, base_url: str, world: dict[str, Any], max_examples: int) -> None:
    """The schemathesis.toml of the run: generation, dictionaries of stored ids, per-operation overrides."""
    ids = world_ids(world)
    lines = [
        f'base-url = "{base_url}"',
        "workers = 1",
        "continue-on-failure = true",
        "request-timeout = 60",
        "[generation]",
        f"max-examples = {max_examples}",
        "deterministic = true",
        "allow-x00 = false",
        "[checks]",
        # every check (the CLI's --checks would take precedence over the per-operation settings below)
        "enabled = true",
        # off, and why: the module docstring
        "negative_data_rejection.enabled = false",
        # 503 + Retry-After is the declared answer of a full heavy budget or the time limit (module docstring)
        'not_a_server_error.expected-statuses = ["2xx", "3xx", "4xx", 503]',
        # the server answers every request within HILSTAB_MAX_REQUEST_SECONDS (20 s here: a 503
        # with Retry-After past it); the margin is for a loaded machine
        "max_response_time = 35",
        "[phases.stateful]",
        "max-steps = 6",
        "[dictionaries]",
    ]
    lines += [f"{name} = {{ values = {json.dumps(values)} }}" for name, values in ids.items()]
    for op, (_, key) in SPARES.items():
        lines.append(f"{op}_spare = {{ values = {json.dumps(world[key])} }}")
    bindings = {f"{where}.{name}": name for name in ids for where in ("path", "query", "body")}
    bindings.update({"body.model_ids[*]": "model_id", "body.params.model_id": "model_id",
                     "body.params.rig_id": "rig_id"})
    lines.append("[parameters]")
    lines += [f'"{key}" = {{ dictionary = "{name}", probability = 0.9 }}' for key, name in bindings.items()]
    for op, (param, _) in SPARES.items():
        # an operation's parameters replace the global ones: all of them, the spare for its own id
        own = {**{k: (n, 0.9) for k, n in bindings.items()}, f"path.{param}": (f"{op}_spare", 1.0)}
        table = ", ".join(f'"{k}" = {{ dictionary = "{n}", probability = {p} }}' for k, (n, p) in own.items())
        lines += ["[[operations]]", f'include-operation-id = "{op}"', f"parameters = {{ {table} }}"]
    # samples exist for robust_bmax jobs only (404 naming the kind otherwise, docs/jobs.md); the link
    # schemathesis infers from POST /jobs' Location header assumes every job has them
    lines += ["[[operations]]", 'include-operation-id = "jobs_job_samples"',
              "[operations.checks.ensure_resource_availability]", "enabled = false"]
    # DELETE /tokens/{id} revokes (the token stays listed, with revoked_at, for the audit) and DELETE
    # /jobs/{id} cancels (the job stays, status cancelled): neither promises a 404 afterwards
    for op in ("tokens_get_token", "jobs_get_job", "jobs_job_events", "jobs_job_samples"):
        lines += ["[[operations]]", f'include-operation-id = "{op}"', "[operations.checks.use_after_free]",
                  "enabled = false"]
    for op in DATA_DEPENDENT:
        lines += ["[[operations]]", f'include-operation-id = "{op}"',
                  '[operations.checks.positive_data_acceptance]',
                  'expected-statuses = ["2xx", 401, 403, 404, 409, 413, 422, 429, 503]']
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def run_schemathesis(tmp_path: Path, database_url: str, max_examples: int) -> dict[str, Any]:
    """Start the server on ``database_url``, store the world, run ``st run``; the JSON report and timings."""
    port = free_port()
    env = {**os.environ, "HILSTAB_DATABASE_URL": database_url, "HILSTAB_DATA_DIR": str(tmp_path),
           "HILSTAB_AUTO_UPGRADE": "true", "HILSTAB_SEED_ON_START": "true", "HILSTAB_AUTH_MODE": "none",
           # one worker sends one request at a time: the heavy budget never fills (a 503 is declared anyway)
           "HILSTAB_MAX_HEAVY_REQUESTS": "4", "HILSTAB_MAX_REQUEST_SECONDS": "20",
           "PYTHONPATH": str(REPO), "OPENBLAS_NUM_THREADS": "1"}
    argv = [sys.executable, "-m", "uvicorn", "--factory", "app.api.app:create_app", "--host", "127.0.0.1",
            "--port", str(port), "--log-level", "warning"]
    report_dir = tmp_path / "report"
    with running_server(argv, port, env, tmp_path / "server.log", cwd=REPO, timeout_s=60) as url:
        t0 = time.monotonic()
        world = store_world(url)
        config = tmp_path / "schemathesis.toml"
        write_config(config, url, world, max_examples)
        t1 = time.monotonic()
        st = Path(sys.executable).with_name("st")
        proc = subprocess.run(
            [str(st), "--config-file", str(config), "run", str(DOCUMENT), "--no-color", "--report", "json",
             "--report-dir", str(report_dir)],
            cwd=tmp_path, capture_output=True, text=True,
            timeout=780)
        t2 = time.monotonic()
    reports = sorted(report_dir.glob("*.json"))
    assert reports, proc.stdout[-4000:] + proc.stderr[-2000:]
    report: dict[str, Any] = json.loads(reports[-1].read_text(encoding="utf-8"))
    (tmp_path / "st-output.txt").write_text(proc.stdout + proc.stderr, encoding="utf-8")  # for a post-mortem
    report["_stdout"] = proc.stdout
    report["_seconds"] = {"world": t1 - t0, "schemathesis": t2 - t1}
    report["_server_log"] = (tmp_path / "server.log").read_text(errors="replace")[-4000:]
    return report


def summarise(report: dict[str, Any]) -> dict[str, Any]:
    """Examples run, operations tested, and the operations that answered 2xx at least once."""
    accepted: dict[str, int] = {}
    for op, phases in (report.get("valid_rates") or {}).items():
        accepted[op] = sum(int(p.get("accepted", 0)) for p in phases.values())
    return {
        "generated": report["test_cases"]["generated"],
        "operations": report["operations"]["tested"],
        "selected": report["operations"]["selected"],
        "reached_2xx": sorted(op for op, n in accepted.items() if n > 0),
        "never_2xx": sorted(op for op, n in accepted.items() if n == 0),
        "seconds": report["_seconds"],
    }


def check_report(report: dict[str, Any], min_reached: int) -> None:
    summary = summarise(report)
    print(f"\nschemathesis: {summary['generated']} test cases on {summary['operations']} of "
          f"{summary['selected']} operations in {summary['seconds']['schemathesis']:.0f} s (world "
          f"{summary['seconds']['world']:.0f} s); {len(summary['reached_2xx'])} reached 2xx; never: "
          f"{summary['never_2xx']}")
    failures = report.get("failures") or []
    errors = report.get("errors") or []
    out = report["_stdout"]
    detail = out[out.find("FAILURES"):][:12000] if "FAILURES" in out else out[-6000:]
    assert not failures and not errors, f"{failures} {errors}\n{detail}\nserver log:\n{report['_server_log']}"
    assert report["exit_code"] == 0, detail
    assert summary["operations"] == summary["selected"]
    assert len(summary["reached_2xx"]) >= min_reached, summary


def test_schemathesis_sqlite(tmp_path: Path) -> None:
    report = run_schemathesis(tmp_path, f"sqlite:///{tmp_path / 'hilstab.sqlite3'}", max_examples=15)
    check_report(report, min_reached=58)


@pytest.mark.parametrize("database_url", ["postgresql"], indirect=True)
def test_schemathesis_postgresql(tmp_path: Path, database_url: str) -> None:
    # the fixture's schema is migrated and truncated: the server's AUTO_UPGRADE finds it at head
    report = run_schemathesis(tmp_path, database_url, max_examples=5)
    check_report(report, min_reached=55)
