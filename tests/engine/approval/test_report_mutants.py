"""The approval renderers against reports written out by hand from their documented layout
(issue 18: mutation testing found every renderer checked only for counts and validity).

The expected texts below are typed from the docstrings' description (columns, separators,
verdict line, JUnit attributes, Markdown notes), not produced by the renderers.
"""

from __future__ import annotations

from typing import Any
from xml.etree import ElementTree as ET

import pytest

from app.engine.approval.report import (
    BADGE_COLOURS,
    format_value,
    render_badge,
    render_junit,
    render_markdown,
    render_table,
)

SHA = "0123456789abcdef" * 4

TWO: dict[str, Any] = {
    "policy": "rig a|b-c_d",
    "verdict": "rejected",
    "policy_sha256": SHA,
    "engine_version": "1.2.3",
    "subject": {"model": "m.json", "model_id": 3, "units": {"length": "mm"}},
    "checks": [
        {"kind": "b_max", "name": None, "value": 180.123456789, "limit": 200.0, "unit": "N/mm",
         "passed": False, "detail": "below\nlimit"},
        {"kind": "stable", "name": "my check", "value": True, "limit": None, "unit": None,
         "passed": True, "detail": "all poles"},
    ],
}

NOTES: dict[str, Any] = {
    "policy": "p",
    "verdict": "rejected",
    "policy_sha256": SHA,
    "checks": [
        {"kind": "fit", "name": "fit", "value": 0.2, "limit": 0.05, "unit": "1", "passed": False, "detail": "d",
         "evidence": {"worst_channel": "y_t/w", "worst_channel_nrmse": 0.25}},
        {"kind": "diagnosis", "name": "diag", "value": ["time_delay"], "limit": [], "unit": None, "passed": False,
         "detail": "x", "evidence": {"effects": [{"kind": "time_delay", "parameters": {"tau_s": 0.0001, "gain": 2}},
                                                 {"kind": "actuator_lag", "parameters": None}],
                                     "not_allowed": ["time_delay"], "worst_channel": "y_q/w"}},
        {"kind": "diagnosis", "name": "d2", "value": None, "limit": None, "passed": False, "detail": "",
         "evidence": {"effects": [], "verdict": "residual a|b"}},
        {"kind": "fit", "name": "ok", "value": 0.01, "limit": 0.05, "unit": "1", "passed": True, "detail": "fine",
         "evidence": {"worst_channel": "z", "worst_channel_nrmse": 0.01}},
    ],
}


@pytest.mark.parametrize(("value", "text"), [
    (None, "-"), (True, "yes"), (False, "no"), (1.23456789, "1.23457"), (2.0, "2"), (3, "3"), ("s", "s"),
    ([], "none"), ([1.5, 2, None], "1.5, 2, -"), ({"a": 1.5, "b": None, "c": "x"}, "a=1.5, c=x"),
])
def test_format_value(value: Any, text: str) -> None:
    assert format_value(value) == text


def test_the_console_table() -> None:
    expect = (
        "check     value         limit     passed  detail\n"
        "--------  ------------  --------  ------  ------\n"
        "b_max     180.123 N/mm  200 N/mm  NO      below\nlimit\n"
        "my check  yes           -         yes     all poles\n"
        "\n"
        "rig a|b-c_d: rejected (1 of 2 checks passed; policy sha256 0123456789ab)\n"
    )
    assert render_table(TWO) == expect


def test_the_console_table_with_units_that_are_not_shown() -> None:
    text = render_table(NOTES)
    assert text.splitlines()[2].split() == ["fit", "0.2", "0.05", "NO", "d"]       # unit "1": none shown
    assert text.splitlines()[3].split()[:3] == ["diag", "time_delay", "none"]
    assert text.splitlines()[4].split() == ["d2", "-", "-", "NO"]


def test_junit_attributes() -> None:
    xml = render_junit(TWO, time_s=1.5)
    assert xml.startswith('<?xml version="1.0" encoding="UTF-8"?>\n<testsuites ') and xml.endswith("</testsuites>\n")
    assert "\n  <testsuite " in xml and "\n    <testcase " in xml                    # indented for people
    root = ET.fromstring(xml.split("\n", 1)[1])
    assert root.tag == "testsuites"
    assert root.attrib == {"name": "hilstab approve", "tests": "2", "failures": "1", "errors": "0", "time": "1.500"}
    (suite,) = root
    assert suite.attrib == {"name": "rig a|b-c_d", "tests": "2", "failures": "1", "errors": "0", "skipped": "0",
                            "time": "1.500"}
    props = {p.attrib["name"]: p.attrib["value"] for p in suite.find("properties")}
    assert props == {"verdict": "rejected", "policy_sha256": SHA, "engine_version": "1.2.3",
                     "subject.model": "m.json", "subject.model_id": "3", "subject.units": '{"length": "mm"}'}
    cases = suite.findall("testcase")
    assert [c.attrib for c in cases] == [
        {"name": "check[0] b_max", "classname": "hilstab.approve.rig_a_b-c_d", "time": "0"},
        {"name": "my check", "classname": "hilstab.approve.rig_a_b-c_d", "time": "0"},
    ]
    fail = cases[0].find("failure")
    message = "value 180.123 N/mm, limit 200 N/mm: below\nlimit"
    assert fail.attrib == {"message": message, "type": "b_max"} and fail.text == message
    assert cases[0].find("system-out").text == "below\nlimit"
    assert cases[1].find("failure") is None and cases[1].find("system-out").text == "all poles"


def test_junit_defaults() -> None:
    doc = {"policy": "p", "verdict": "approved", "policy_sha256": SHA,
           "checks": [{"kind": "stable", "passed": True}]}
    root = ET.fromstring(render_junit(doc).split("\n", 1)[1])
    assert root.attrib["time"] == "0.000" and root.attrib["failures"] == "0"
    props = {p.attrib["name"]: p.attrib["value"] for p in root[0].find("properties")}
    assert props == {"verdict": "approved", "policy_sha256": SHA, "engine_version": ""}
    case = root[0].find("testcase")
    assert case.attrib["name"] == "check[0] stable" and case.find("system-out").text is None


def test_markdown_summary() -> None:
    expect = "\n".join([
        "### ❌ rig a\\|b-c_d: rejected",
        "",
        "1 of 2 checks passed (policy `0123456789ab`, engine 1.2.3).",
        "",
        "| check | value | limit | passed | detail |",
        "|---|---|---|---|---|",
        "| b_max | 180.123 N/mm | 200 N/mm | ❌ | below limit |",
        "| my check | yes | - | ✅ | all poles |",
        "",
        "Subject: model `m.json`, model_id `3`, units `length=mm`",
    ]) + "\n"
    assert render_markdown(TWO) == expect


def test_markdown_says_why_a_fit_and_a_diagnosis_failed() -> None:
    expect = "\n".join([
        "### ❌ p: rejected",
        "",
        "1 of 4 checks passed (policy `0123456789ab`, engine ?).",
        "",
        "| check | value | limit | passed | detail |",
        "|---|---|---|---|---|",
        "| fit | 0.2 | 0.05 | ❌ | d |",
        "| diag | time_delay | none | ❌ | x |",
        "| d2 | - | - | ❌ |  |",
        "| ok | 0.01 | 0.05 | ✅ | fine |",
        "",
        "**Why it failed**",
        "",
        "- **fit**: worst channel `y_t/w`, NRMSE 0.25",
        "- **diag**: effect `time_delay` (not allowed): tau_s = 0.0001, gain = 2",
        "- **diag**: effect `actuator_lag`: ",
        "- **diag**: worst channel before the effects `y_q/w`",
        "- **d2**: no named effect; residual a\\|b",
    ]) + "\n"
    assert render_markdown(NOTES) == expect


def test_markdown_approved() -> None:
    doc = {"policy": "p", "verdict": "approved", "policy_sha256": SHA,
           "checks": [{"kind": "stable", "passed": True, "detail": "ok"}]}
    assert render_markdown(doc).splitlines()[0] == "### ✅ p: approved"


def test_badge_geometry_and_colour() -> None:
    # "hilstab": 5 ordinary letters x 7 px + i, l x 4 px + 10 px padding = 53
    # "approved": 8 x 7 px + 10 = 66; the message part starts at 53
    svg = render_badge("hilstab", "approved", "approved")
    assert svg == (
        '<svg xmlns="http://www.w3.org/2000/svg" width="119" height="20" role="img" aria-label="hilstab: approved">'
        "<title>hilstab: approved</title>"
        '<rect width="53" height="20" fill="#555"/>'
        '<rect x="53" width="66" height="20" fill="#2e7d32"/>'
        '<g fill="#fff" text-anchor="middle" font-family="Verdana,DejaVu Sans,sans-serif" font-size="11">'
        '<text x="26.5" y="14">hilstab</text><text x="86.0" y="14">approved</text></g></svg>'
    )
    # wide letters m, W, @, % at 10 px, narrow ones at 4 px: "mW@%" = 40 + 10; "l.:,;|!'- i" = 11 x 4 + 10
    svg = render_badge("mW@%", "l.:,;|!'- i", "rejected")
    assert 'width="104"' in svg and '<rect width="50" ' in svg and '<rect x="50" width="54" ' in svg
    assert BADGE_COLOURS["rejected"] in svg
    assert 'fill="#757575"' in render_badge("a", "b", "unknown")
    assert "&lt;a&amp;b&gt;" in render_badge("<a&b>", "x", "none")


def test_a_check_without_detail_or_value_renders_empty_and_dash() -> None:
    doc = {"policy": "p", "verdict": "rejected", "policy_sha256": SHA,
           "checks": [{"kind": "b_max", "value": None, "limit": 2.0, "unit": "N/mm", "passed": False}]}
    assert render_table(doc).splitlines()[2] == "b_max  -      2 N/mm  NO      "
    root = ET.fromstring(render_junit(doc).split("\n", 1)[1])
    assert root[0].attrib["time"] == "0.000"
    fail = root[0].find("testcase").find("failure")
    assert fail.attrib["message"] == "value -, limit 2 N/mm: "
    assert render_markdown(doc).splitlines()[6] == "| b_max | - | 2 N/mm | ❌ |  |"


def test_badge_width_counts_only_the_listed_letters() -> None:
    # X is an ordinary letter (7 px): "XX" = 14 + 10
    assert '<rect width="24" ' in render_badge("XX", "a", "none")
