"""``hilstab approve POLICY.toml``: run a model-approval policy, locally or on a server.

Locally the policy's ``[subject]`` names files (paths relative to the policy file);
with ``--server URL`` it names stored ids and the server runs and stores the approval
(``POST /api/v1/approvals``), so its history and badge record it; both print the same
report. Exit 0 when every check passes, 1 when any fails, 2 for a bad policy, missing
file, unknown channel or a refused request (nothing is computed or stored then).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.cli.common import (
    EXIT_CHECK_FAILED,
    EXIT_OK,
    CliError,
    load_measurement_file,
    read_json,
    read_text,
)
from app.engine.core.errors import EngineError
from app.engine.core.statespace import StateSpace

if TYPE_CHECKING:  # the approval engine (scipy.stats, the diagnosis) is imported when a policy runs
    from app.engine.approval.checks import Subject
    from app.engine.approval.policy import Policy

#: Model file keys the engine reads (as app.cli.common.MODEL_KEYS) plus ``meta``.
_MODEL_KEYS = ("A", "B", "C", "D", "inputs", "outputs", "units", "states")


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "approve", help="run a model-approval policy (CI): table, --json, --junit, --markdown; exit 0/1/2",
        description="Run every check of POLICY.toml on the model it names (files; or stored ids with --server) and "
        "report. Exit 0 approved, 1 rejected, 2 bad policy or input (nothing computed or stored). See docs/approval.md.",
    )
    p.add_argument("policy", metavar="POLICY.toml", help="the policy file")
    p.add_argument("--server", metavar="URL", help="run on a hilstab server (ids in [subject]); the approval is stored")
    p.add_argument("--token", metavar="T", default=None,
                   help="API token for --server (default: $HILSTAB_API_TOKEN)")
    p.add_argument("--json", action="store_true", help="print the approval as JSON")
    p.add_argument("--junit", metavar="FILE", help="write a JUnit XML report (one testcase per check)")
    p.add_argument("--markdown", metavar="FILE", help="write a Markdown summary (pull-request comment, $GITHUB_STEP_SUMMARY)")
    p.set_defaults(func=cmd_approve)


def _resolve(base: Path, name: str) -> str:
    path = Path(name)
    return str(path if path.is_absolute() else base / path)


def _load(role: str, path: str, what: str) -> Any:
    from app.engine.approval.policy import PolicyError

    try:
        return read_json(path)
    except CliError as exc:
        raise PolicyError(f"subject.{role}", f"{what}: {exc}") from None


def _model(role: str, base: Path, name: str) -> tuple[StateSpace, dict[str, Any]]:
    from app.engine.approval.policy import PolicyError

    data = _load(role, _resolve(base, name), name)
    if not isinstance(data, Mapping):
        raise PolicyError(f"subject.{role}", f"{name}: a model file holds a JSON object with A, B, C")
    try:
        sys_ = StateSpace.from_dict({k: data[k] for k in _MODEL_KEYS if k in data})
    except EngineError as exc:
        raise PolicyError(f"subject.{role}", f"{name}: {exc.detail}" + (f" ({exc.field})" if exc.field else "")) from None
    meta = data.get("meta") if isinstance(data.get("meta"), Mapping) else {}
    return sys_, dict(meta)


def load_local_subject(policy: Policy, policy_path: Path) -> Subject:
    """Read the files ``[subject]`` names; a missing or invalid file is a PolicyError naming the key."""
    from app.engine.approval.checks import ControllerSpec, Subject, measurement_units
    from app.engine.approval.policy import PolicyError

    base = policy_path.parent
    files = policy.subject.files
    model, meta = _model("model", base, files["model"])
    measurement = None
    source = ""
    if "measurement" in files:
        name = files["measurement"]
        path = _resolve(base, name)
        carries = False
        stored = None
        if path.lower().endswith(".json"):
            doc = _load("measurement", path, name)
            if isinstance(doc, Mapping) and isinstance(doc.get("units"), Mapping):
                carries, stored = True, dict(doc["units"])
        units, source = measurement_units(policy.subject.measurement_units, stored, carries)
        try:
            measurement = load_measurement_file(path, units)
        except CliError as exc:
            raise PolicyError("subject.measurement", f"{name}: {exc}") from None
        except EngineError as exc:
            raise PolicyError("subject.measurement", f"{name}: {exc.detail}") from None
    controller = None
    if "controller" in files:
        name = files["controller"]
        controller = ControllerSpec.from_dict(_load("controller", _resolve(base, name), name))
    baseline, baseline_meta = (None, {})
    if "baseline" in files:
        baseline, baseline_meta = _model("baseline", base, files["baseline"])
    description: dict[str, Any] = dict(files)
    if policy.subject.measurement_units is not None:
        description["measurement_units"] = dict(policy.subject.measurement_units)
    return Subject(model, measurement, controller, baseline, meta, baseline_meta, description,
                   source or "declared in the policy")


def run_local(policy: Policy, policy_path: Path) -> dict[str, Any]:
    from app.engine.approval.checks import evaluate

    subject = load_local_subject(policy, policy_path)
    return evaluate(policy, subject).to_dict()


def run_server(policy: Policy, url: str, token: str | None) -> dict[str, Any]:
    """POST the policy and the subject ids; the server evaluates and stores the approval."""
    from app.engine.approval.policy import PolicyError

    ids = policy.subject.ids
    if "model_id" not in ids:
        raise PolicyError("subject.model_id", "missing; with --server name the stored model (model_id = 3)")
    body = {"policy": policy.document, **ids}
    req = urllib.request.Request(
        url.rstrip("/") + "/api/v1/approvals", data=json.dumps(body).encode(), method="POST",
        headers={"content-type": "application/json", "accept": "application/json",
                 **({"authorization": f"Bearer {token}"} if token else {})},
    )
    try:
        with urllib.request.urlopen(req, timeout=600) as resp:
            answer: dict[str, Any] = json.loads(resp.read().decode())
            return answer
    except urllib.error.HTTPError as exc:
        try:
            err = json.loads(exc.read().decode())
        except (ValueError, UnicodeDecodeError):
            err = {}
        where = f" ({err['field']})" if err.get("field") else ""
        raise CliError(f"the server refused the approval: HTTP {exc.code} {err.get('error', exc.reason)}{where}: "
                       f"{err.get('detail', '')}") from None
    except (urllib.error.URLError, OSError, ValueError) as exc:
        reason = getattr(exc, "reason", exc)
        raise CliError(f"cannot reach {url}: {reason}") from None


def _write(path: str, text: str) -> None:
    try:
        Path(path).write_text(text, encoding="utf-8")
    except OSError as exc:
        raise CliError(f"{path}: cannot write ({exc.strerror})") from None


def cmd_approve(args: argparse.Namespace) -> int:
    from app.engine.approval.policy import parse_policy_toml
    from app.engine.approval.report import render_junit, render_markdown, render_table

    policy_path = Path(args.policy)
    text = read_text(args.policy)
    t0 = time.perf_counter()
    policy = parse_policy_toml(text, origin="ids" if args.server else "files")
    if args.server:
        token = args.token if args.token is not None else os.environ.get("HILSTAB_API_TOKEN")
        approval = run_server(policy, args.server, token)
    else:
        if args.token is not None:
            raise CliError("--token goes with --server")
        approval = run_local(policy, policy_path)
    elapsed = time.perf_counter() - t0
    if args.junit:
        _write(args.junit, render_junit(approval, elapsed))
    if args.markdown:
        _write(args.markdown, render_markdown(approval))
    if args.json:
        sys.stdout.write(json.dumps(approval, allow_nan=False) + "\n")
    else:
        sys.stdout.write(render_table(approval))
    return EXIT_OK if approval["verdict"] == "approved" else EXIT_CHECK_FAILED
