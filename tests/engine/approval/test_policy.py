"""Policy reading: the issue's TOML shape, the hash, refusals naming the TOML path; the renderers."""

from __future__ import annotations

import copy
import hashlib
import json
import tomllib
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

import pytest
import xmlschema

from app.engine.approval.checks import Subject, bind, evaluate
from app.engine.approval.policy import PolicyError, parse_policy, parse_policy_toml
from app.engine.approval.report import render_badge, render_junit, render_markdown, render_table
from app.engine.core.statespace import StateSpace
from tests import approval_truth as truth

SCHEMA = Path(__file__).resolve().parents[2] / "data" / "junit.xsd"

ISSUE_EXAMPLE = '''
name = "seed rig tool model"           # shown in reports
[subject]
model = "models/eq520.json"            # a model file, or model_id = 3 with --server
measurement = "data/sweep.csv"         # optional; or measurement_id = 7
measurement_units = { length = "mm" }  # units of a CSV (it carries none)
controller = "ctrl/hinf.json"          # optional; or controller_id = 2
baseline = "models/approved.json"      # optional: the last approved model

[[check]]
kind = "stable"                        # the model (and, with a controller, the closed loop)
[[check]]
kind = "fit"                           # model vs measurement
max_nrmse = 0.05                       # overall; per_channel = { "y_t/w" = 0.08 } optional
[[check]]
kind = "diagnosis"                     # the residual is noise, or only allowed effects are found
allow = ["time_delay"]
[[check]]
kind = "b_max"
output = "y_t"
input = "w"
min = 180.0                            # in the model's force per length
[[check]]
kind = "damping"
mode = "tool"                          # a named mode, or omega_rad_s = 546 with tolerance
min_zeta = 0.01
[[check]]
kind = "baseline"                      # against the baseline model
max_b_max_drop = 0.05                  # relative
max_frequency_shift = 0.02             # relative, per mode
[[check]]
kind = "controller"                    # verified, stabilising, peak effort
max_peak_effort = 2.0
min_b_max = 300.0
'''


def test_the_issue_example_parses() -> None:
    p = parse_policy_toml(ISSUE_EXAMPLE)
    assert p.name == "seed rig tool model"
    assert [c.kind for c in p.checks] == ["stable", "fit", "diagnosis", "b_max", "damping", "baseline", "controller"]
    assert p.subject.files["model"] == "models/eq520.json" and p.subject.measurement_units == {"length": "mm"}
    assert p.checks[3].params == {"output": "y_t", "input": "w", "min": 180.0}
    # the hash: canonical JSON of the rules, computed independently
    doc = tomllib.loads(ISSUE_EXAMPLE)
    rules = {k: v for k, v in doc.items() if k != "subject"}
    expect = hashlib.sha256(json.dumps(rules, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
    assert p.sha256 == expect


def test_a_server_policy_takes_ids_and_refuses_files() -> None:
    doc = tomllib.loads(ISSUE_EXAMPLE)
    with pytest.raises(PolicyError) as err:
        parse_policy(doc, origin="ids")
    assert err.value.field == "subject.model"
    doc["subject"] = {"model_id": 3, "measurement_id": 7, "measurement_units": {"length": "mm"}}
    p = parse_policy(doc, origin="ids")
    assert p.subject.ids == {"model_id": 3, "measurement_id": 7}
    with pytest.raises(PolicyError) as err:
        parse_policy(doc, origin="files")
    assert err.value.field == "subject.model_id"


@pytest.mark.parametrize(("text", "field"), [
    ('name = "x"\n[subject]\nmodel = "m"\n[[check]]\nkind = "b_max"\nmin = inf\n', "check[0].min"),
    ('name = "x"\n[subject]\nmodel = "m"\n[[check]]\nkind = "b_max"\nmin = nan\n', "check[0].min"),
    ('name = "x"\n[subject]\nmodel = "m"\n[[check]]\nkind = "fit"\n', "check[0].max_nrmse"),
    ('name = "x"\ncheck = "stable"\n[subject]\nmodel = "m"\n', "check"),
    ('name = "x"\n[subject]\nmodel = "m"\ncheck = "stable"\n', "subject.check"),
    ('name = ""\n[subject]\nmodel = "m"\n[[check]]\nkind = "stable"\n', "name"),
    ('name = "x"\n[[check]]\nkind = "stable"\n', "subject"),
    ('name = "x"\n[subject]\nmodel = "m"\nmodel_id = 3\n[[check]]\nkind = "stable"\n', "subject.model_id"),
    ('name = "x"\n[subject]\nmodel = "m"\n[[check]]\nkind = "stable"\nmin = 3\n', "check[0].min"),
    ('name = "x"\n[subject]\nmodel = "m"\n[[check]]\nkind = "fit"\nper_channel = { "y_t" = 0.1 }\n',
     'check[0].per_channel."y_t"'),
    ('name = "x"\n[subject]\nmodel = "m"\n[[check]]\nkind = "damping"\nomega_rad_s = 500\ntolerance = 2\nmin_zeta = 0.01\n',
     "check[0].tolerance"),
    ('name = "x"\n[subject]\nmodel = "m"\nmeasurement_units = { length = "mm" }\n[[check]]\nkind = "stable"\n',
     "subject.measurement_units"),
])
def test_refusals_name_the_toml_path(text: str, field: str) -> None:
    with pytest.raises(PolicyError) as err:
        parse_policy_toml(text)
    assert err.value.field == field
    assert str(err.value).startswith(field + ": ")


def test_a_misspelt_key_gets_a_suggestion() -> None:
    with pytest.raises(PolicyError, match=r"did you mean 'max_nrmse'"):
        parse_policy({"name": "x", "subject": {"model": "m"}, "check": [{"kind": "fit", "max_nrsme": 0.1}]})


def test_binding_refuses_channels_the_subject_lacks_before_computing() -> None:
    sys = StateSpace.from_dict(truth.model_doc())
    for check, field in (({"kind": "b_max", "output": "y_x", "min": 1.0}, "check[0].output"),
                         ({"kind": "controller", "input": "u"}, "check[0].input")):
        pol = parse_policy({"name": "x", "subject": {"model": "m", "controller": "c"}, "check": [check]})
        from app.engine.approval.checks import ControllerSpec

        sub = Subject(sys, controller=ControllerSpec.from_dict(truth.controller_doc(-1.0)))
        with pytest.raises(PolicyError) as err:
            bind(pol, sub)
        assert err.value.field == field
    # a stored mode index the model does not have (eq. 5.20 has two oscillating modes)
    pol = parse_policy({"name": "x", "subject": {"model": "m"},
                        "check": [{"kind": "damping", "mode": "pitching", "min_zeta": 0.01}]})
    with pytest.raises(PolicyError) as err:
        bind(pol, Subject(sys, model_meta={"pitching_mode_index": 7}))
    assert err.value.field == "check[0].mode"
    wrong = {"controller": {"K": [[1.0]], "inputs": ["y_q"], "outputs": ["u"]}}
    pol = parse_policy({"name": "x", "subject": {"model": "m", "controller": "c"}, "check": [{"kind": "controller"}]})
    from app.engine.approval.checks import ControllerSpec

    with pytest.raises(PolicyError) as err:
        bind(pol, Subject(sys, controller=ControllerSpec.from_dict(wrong)))
    assert err.value.field == "subject.controller"


# --------------------------------------------------------------------------- renderers


def _approval(failing: bool) -> dict[str, Any]:
    checks = copy.deepcopy(truth.BASE_CHECKS[:1] + truth.BASE_CHECKS[3:5])
    if failing:
        checks[1]["min"] = 190.0
    pol = parse_policy({"name": "rig <&> model", "subject": {"model": "m"}, "check": checks})
    return evaluate(pol, Subject(StateSpace.from_dict(truth.model_doc()), description={"model": "m"})).to_dict()


@pytest.mark.parametrize("failing", [False, True])
def test_junit_validates_and_counts_match(failing: bool) -> None:
    a = _approval(failing)
    xml = render_junit(a, 1.5)
    schema = xmlschema.XMLSchema(str(SCHEMA))
    schema.validate(xml)
    root = ET.fromstring(xml)
    suite = root.find("testsuite")
    assert suite is not None and suite.get("name") == "rig <&> model"
    cases = suite.findall("testcase")
    fails = suite.findall("testcase/failure")
    assert len(cases) == len(a["checks"]) == int(suite.get("tests", "-1"))
    assert len(fails) == sum(not c["passed"] for c in a["checks"]) == int(suite.get("failures", "-1"))
    if failing:
        assert fails[0].get("message", "").startswith("value 185.365 N/mm, limit 190 N/mm: b_max of y_t/w")


def test_the_schema_refuses_what_ci_readers_would_not_read() -> None:
    schema = xmlschema.XMLSchema(str(SCHEMA))
    assert not schema.is_valid('<testsuites><testsuite name="x" tests="1"><testcase name="a" classname="c"/></testsuite></testsuites>')
    assert not schema.is_valid('<testsuites><testsuite name="x" tests="1" failures="0" errors="0"><testcase name="a"/></testsuite></testsuites>')


def test_table_and_markdown() -> None:
    a = _approval(True)
    table = render_table(a)
    assert table.splitlines()[0].split() == ["check", "value", "limit", "passed", "detail"]
    assert "rig <&> model: rejected (2 of 3 checks passed" in table
    md = render_markdown(a)
    assert md.startswith("### ❌ rig <&> model: rejected") and "| check[1] b_max | 185.365 N/mm | 190 N/mm | ❌ |" in md


def test_badge_is_self_contained_svg() -> None:
    svg = render_badge("approval", "approved 2026-12-15", "approved")
    root = ET.fromstring(svg)
    assert root.tag == "{http://www.w3.org/2000/svg}svg"
    texts = [t.text for t in root.iter("{http://www.w3.org/2000/svg}text")]
    assert texts == ["approval", "approved 2026-12-15"]
    assert "href" not in svg and svg.count("http") == 1  # only the namespace
    assert "#2e7d32" in svg and "#c62828" in render_badge("approval", "rejected", "rejected")
