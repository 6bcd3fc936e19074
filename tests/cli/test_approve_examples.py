"""The example CI workflows' command lines, run end to end in a temporary git repository.

The repository holds ``examples/`` as a rig team would keep it. Every command of the
approval job is run with bash (the install step is skipped: hilstab is already
installed in this virtualenv, whose ``bin`` is put first on PATH). The example policy
is approved (exit 0); after a commit that moves the model's tool mode by 3 % it is
rejected (exit 1) by the baseline check, with the failure in the JUnit report.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xmlschema
import yaml

from tests import approval_truth as truth

ROOT = Path(__file__).resolve().parents[2]
SCHEMA = ROOT / "tests" / "data" / "junit.xsd"


def github_commands() -> list[str]:
    doc = yaml.safe_load((ROOT / "examples" / "ci" / "github-actions.yml").read_text())
    steps = doc["jobs"]["approve"]["steps"]
    return [s["run"] for s in steps if "run" in s]


def gitlab_commands() -> list[str]:
    doc = yaml.safe_load((ROOT / "examples" / "ci" / "gitlab-ci.yml").read_text())
    return list(doc["approve-model"]["script"])


def git(repo: Path, *args: str) -> None:
    subprocess.run(["git", "-c", "user.name=ci", "-c", "user.email=ci@example.invalid", *args], cwd=repo,
                   check=True, capture_output=True)


@pytest.fixture
def repo(tmp_path: Path) -> Path:
    r = tmp_path / "rig-repo"
    shutil.copytree(ROOT / "examples", r / "examples")
    git(r, "init", "-q")
    git(r, "add", "examples")
    git(r, "commit", "-q", "-m", "rig models")
    return r


def run_job(repo: Path, commands: list[str], summary: Path) -> list[int]:
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
           "GITHUB_STEP_SUMMARY": str(summary)}
    codes = []
    for cmd in commands:
        p = subprocess.run(["bash", "-e", "-c", cmd], cwd=repo, env=env, capture_output=True, text=True, timeout=300)
        codes.append(p.returncode)
        if p.returncode != 0 and "hilstab approve" not in cmd:
            raise AssertionError(f"{cmd!r} failed: {p.stderr}")
    return codes


def test_the_workflows_install_hilstab_and_upload_the_junit_report() -> None:
    gh = (ROOT / "examples" / "ci" / "github-actions.yml").read_text()
    gl = (ROOT / "examples" / "ci" / "gitlab-ci.yml").read_text()
    assert any("pip install" in c for c in github_commands()) and any("pip install" in c for c in gitlab_commands())
    assert "actions/upload-artifact" in gh and "path: reports/approval.xml" in gh
    assert "junit: reports/approval.xml" in gl and "when: always" in gl


def test_example_generator_reproduces_the_committed_files(tmp_path: Path) -> None:
    spec = importlib.util.spec_from_file_location("example_generate", ROOT / "examples" / "approval" / "generate.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.main(tmp_path)
    for name in ("eq520.json", "approved.json", "sweep.csv", "dkd10.json"):
        assert (tmp_path / name).read_text() == (ROOT / "examples" / "approval" / name).read_text(), name


def job_commands() -> list[str]:
    """Both workflows' commands in order, each distinct line once (they run the same approval)."""
    out: list[str] = []
    for cmd in github_commands() + gitlab_commands():
        for line in cmd.strip().splitlines():
            if line not in out and "pip install" not in line:
                out.append(line)
    return out


def test_both_workflows_run_the_same_approval() -> None:
    def approve_lines(cmds: list[str]) -> list[str]:
        return [ln for c in cmds for ln in c.splitlines() if "hilstab approve" in ln]

    assert approve_lines(github_commands()) == approve_lines(gitlab_commands())
    assert len(approve_lines(github_commands())) == 1


def test_example_job_is_green_then_red_after_a_bad_commit(repo: Path, tmp_path: Path) -> None:
    commands = job_commands()
    summary = tmp_path / "summary.md"
    codes = run_job(repo, commands, summary)
    approve_index = [k for k, c in enumerate(commands) if "hilstab approve" in c]
    assert [codes[k] for k in approve_index] == [0]
    report = repo / "reports" / "approval.xml"
    schema = xmlschema.XMLSchema(str(SCHEMA))
    schema.validate(str(report))
    suite = schema.to_dict(str(report))["testsuite"][0]
    assert int(suite["@tests"]) == 7 and int(suite["@failures"]) == 0
    assert "seed rig tool model: approved" in summary.read_text()

    # a recalibration moves the tool mode 3 % up: the baseline check (2 %) must fail the job
    model_path = repo / "examples" / "approval" / "eq520.json"
    doc = json.loads(model_path.read_text())
    doc["A"] = truth.shifted_tool_mode(1.03).tolist()
    assert np.allclose(truth.matrices()[0], json.loads((repo / "examples" / "approval" / "approved.json").read_text())["A"])
    model_path.write_text(json.dumps(doc))
    git(repo, "commit", "-q", "-am", "recalibrated model")
    codes = run_job(repo, commands, summary)
    assert [codes[k] for k in approve_index] == [1]
    suite = schema.to_dict(str(report))["testsuite"][0]
    failed = [c["@name"] for c in suite["testcase"] if "failure" in c]
    assert "check[5] baseline" in failed and int(suite["@failures"]) == len(failed)
    md = (repo / "reports" / "approval.md").read_text()
    assert "rejected" in md and "mode 2 moved by 0.03" in md
