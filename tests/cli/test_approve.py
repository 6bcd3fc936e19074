"""``hilstab approve``: exit codes, reports (JUnit against the schema, Markdown), bad policies."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest
import xmlschema

from app.cli.main import main
from tests import approval_truth as truth

SCHEMA = Path(__file__).resolve().parents[1] / "data" / "junit.xsd"


def write_policy(directory: Path, doc: dict[str, Any]) -> Path:
    path = directory / "policy.toml"
    path.write_text(truth.to_toml(doc))
    return path


def approve(policy: Path, *extra: str) -> int:
    return main(["approve", str(policy), *extra])


@pytest.fixture
def subject_dir(tmp_path: Path) -> Path:
    truth.write_subject(tmp_path)
    return tmp_path


def test_example_shaped_policy_is_approved_with_reports(subject_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    policy = write_policy(subject_dir, truth.base_policy())
    junit, md = subject_dir / "junit.xml", subject_dir / "summary.md"
    assert approve(policy, "--junit", str(junit), "--markdown", str(md)) == 0
    out = capsys.readouterr().out
    assert "seed rig tool model: approved (7 of 7 checks passed" in out
    for kind in ("stable", "fit", "diagnosis", "b_max", "damping", "baseline", "controller"):
        assert f"] {kind}" in out
    schema = xmlschema.XMLSchema(str(SCHEMA))
    schema.validate(str(junit))
    doc = schema.to_dict(str(junit))
    suite = doc["testsuite"][0]
    assert int(suite["@tests"]) == len(suite["testcase"]) == 7 and int(suite["@failures"]) == 0
    assert not any("failure" in c for c in suite["testcase"])
    assert "approved" in md.read_text()


def test_rejected_policy_exits_1_and_reports_each_failure(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    truth.write_subject(tmp_path, delay_s=0.8e-3)
    doc = truth.base_policy()
    doc["check"][2]["allow"] = []          # the delay is now not allowed
    policy = write_policy(tmp_path, doc)
    junit, md = tmp_path / "junit.xml", tmp_path / "summary.md"
    assert approve(policy, "--junit", str(junit), "--markdown", str(md), "--json") == 1
    result = json.loads(capsys.readouterr().out)
    assert result["verdict"] == "rejected" and result["policy"] == "seed rig tool model"
    assert set(result) >= {"verdict", "policy", "policy_sha256", "checks", "subject", "engine_version"}
    failed = [c["kind"] for c in result["checks"] if not c["passed"]]
    assert failed == ["fit", "diagnosis"]
    for c in result["checks"]:
        assert set(c) >= {"kind", "passed", "value", "limit", "unit", "detail"}
    schema = xmlschema.XMLSchema(str(SCHEMA))
    schema.validate(str(junit))
    suite = schema.to_dict(str(junit))["testsuite"][0]
    cases = suite["testcase"]
    assert len(cases) == len(result["checks"]) == int(suite["@tests"])
    with_failure = [c for c in cases if "failure" in c]
    assert len(with_failure) == int(suite["@failures"]) == 2
    msg = with_failure[1]["failure"][0]["@message"]
    assert msg.startswith("value time_delay, limit none: ")
    text = md.read_text()
    assert "rejected" in text and "worst channel `y_" in text and "effect `time_delay` (not allowed): tau_s = 0.000" in text


def test_policy_hash_is_the_rules_not_the_subject(subject_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = truth.base_policy()
    assert approve(write_policy(subject_dir, doc), "--json") == 0
    h1 = json.loads(capsys.readouterr().out)["policy_sha256"]
    doc2 = copy.deepcopy(doc)
    doc2["subject"]["baseline"] = "model.json"
    assert approve(write_policy(subject_dir, doc2), "--json") == 0
    assert json.loads(capsys.readouterr().out)["policy_sha256"] == h1
    doc2["check"][3]["min"] = 181.0
    assert approve(write_policy(subject_dir, doc2), "--json") == 0
    assert json.loads(capsys.readouterr().out)["policy_sha256"] != h1


@pytest.mark.parametrize(("mutate", "path"), [pytest.param(m, p, id=i) for i, m, p, _ in truth.BAD_POLICIES])
def test_bad_policy_exits_2_naming_the_path(subject_dir: Path, capsys: pytest.CaptureFixture[str], mutate: Any,
                                            path: str) -> None:
    doc = truth.base_policy()
    mutate(doc)
    policy = write_policy(subject_dir, doc)
    junit, md = subject_dir / "junit.xml", subject_dir / "summary.md"
    assert approve(policy, "--junit", str(junit), "--markdown", str(md)) == 2
    err = capsys.readouterr().err
    assert f"({path})" in err, err
    assert not junit.exists() and not md.exists()


def test_toml_syntax_error_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "p.toml"
    p.write_text('name = "x"\n[[check]\nkind = "stable"\n')
    assert approve(p) == 2
    assert "not valid TOML" in capsys.readouterr().err


def test_token_without_server_is_bad_usage(subject_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert approve(write_policy(subject_dir, truth.base_policy()), "--token", "x" * 20) == 2
    assert "--token goes with --server" in capsys.readouterr().err


def test_unreachable_server_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = truth.base_policy()
    doc["subject"] = {"model_id": 1}
    doc["check"] = doc["check"][:1]
    p = write_policy(tmp_path, doc)
    assert approve(p, "--server", "http://127.0.0.1:9") == 2
    assert "cannot reach http://127.0.0.1:9" in capsys.readouterr().err
    doc["subject"] = {"measurement_id": 1}
    assert approve(write_policy(tmp_path, doc), "--server", "http://127.0.0.1:9") == 2
    assert "(subject.model_id)" in capsys.readouterr().err
