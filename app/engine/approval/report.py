"""An approval as a text table, JUnit XML and Markdown, rendered from its JSON dict.

Every renderer takes the dict of :meth:`app.engine.approval.checks.ApprovalResult.to_dict`
(or the stored approval the API returns, a superset), so a local run and a server run
print the same report.

JUnit: one ``<testsuite>`` per approval inside ``<testsuites>``, one ``<testcase>`` per
check (``classname`` ``hilstab.approve.<policy>``, ``name`` ``check[k] <kind>``), a
``<failure>`` with value, limit and detail for each failed check: the subset of the
Ant/Jenkins JUnit schema that GitHub Actions test reporters, GitLab's ``artifacts:
reports: junit`` and Jenkins' junit step read.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any
from xml.etree import ElementTree as ET


def format_value(value: Any) -> str:
    """A check's value or limit as short text (numbers to 6 significant digits)."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list):
        return ", ".join(format_value(v) for v in value) if value else "none"
    if isinstance(value, Mapping):
        return ", ".join(f"{k}={format_value(v)}" for k, v in value.items() if v is not None)
    return str(value)


def _with_unit(value: Any, unit: str | None) -> str:
    text = format_value(value)
    return f"{text} {unit}" if unit and unit != "1" and text != "-" and not isinstance(value, Mapping) else text


def render_table(approval: Mapping[str, Any]) -> str:
    """The console table: check, value, limit, passed, detail; then the verdict."""
    rows = [["check", "value", "limit", "passed", "detail"]]
    for c in approval["checks"]:
        rows.append([str(c.get("name") or c["kind"]), _with_unit(c.get("value"), c.get("unit")),
                     _with_unit(c.get("limit"), c.get("unit")), "yes" if c["passed"] else "NO", str(c.get("detail", ""))])
    widths = [max(len(r[k]) for r in rows) for k in range(4)]
    lines = []
    for n, r in enumerate(rows):
        lines.append("  ".join(cell.ljust(w) for cell, w in zip(r[:4], widths, strict=True)) + "  " + r[4])
        if n == 0:
            lines.append("  ".join("-" * w for w in widths) + "  " + "-" * 6)
    failed = sum(1 for c in approval["checks"] if not c["passed"])
    lines.append("")
    lines.append(f"{approval['policy']}: {approval['verdict']} ({len(approval['checks']) - failed} of "
                 f"{len(approval['checks'])} checks passed; policy sha256 {approval['policy_sha256'][:12]})")
    return "\n".join(lines) + "\n"


def render_junit(approval: Mapping[str, Any], time_s: float | None = None) -> str:
    """JUnit XML: a testsuite of one testcase per check, failures carrying value, limit and detail."""
    checks = approval["checks"]
    failures = sum(1 for c in checks if not c["passed"])
    suites = ET.Element("testsuites", name="hilstab approve", tests=str(len(checks)), failures=str(failures),
                        errors="0", time=f"{time_s or 0.0:.3f}")
    suite = ET.SubElement(suites, "testsuite", name=str(approval["policy"]), tests=str(len(checks)),
                          failures=str(failures), errors="0", skipped="0", time=f"{time_s or 0.0:.3f}")
    props = ET.SubElement(suite, "properties")
    for key in ("verdict", "policy_sha256", "engine_version"):
        ET.SubElement(props, "property", name=key, value=str(approval.get(key, "")))
    for key, val in (approval.get("subject") or {}).items():
        ET.SubElement(props, "property", name=f"subject.{key}", value=json.dumps(val) if not isinstance(val, str) else val)
    classname = "hilstab.approve." + "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in str(approval["policy"]))
    for k, c in enumerate(checks):
        case = ET.SubElement(suite, "testcase", name=str(c.get("name") or f"check[{k}] {c['kind']}"),
                             classname=classname, time="0")
        if not c["passed"]:
            message = (f"value {_with_unit(c.get('value'), c.get('unit'))}, limit "
                       f"{_with_unit(c.get('limit'), c.get('unit'))}: {c.get('detail', '')}")
            fail = ET.SubElement(case, "failure", message=message, type=str(c["kind"]))
            fail.text = message
        out = ET.SubElement(case, "system-out")
        out.text = str(c.get("detail", ""))
    ET.indent(suites)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(suites, encoding="unicode") + "\n"


def _md(text: Any) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def render_markdown(approval: Mapping[str, Any]) -> str:
    """A pull-request comment / ``$GITHUB_STEP_SUMMARY``: verdict, table, and for a failed
    fit or diagnosis the worst channel and the named effect."""
    ok = approval["verdict"] == "approved"
    checks = approval["checks"]
    failed = [c for c in checks if not c["passed"]]
    lines = [f"### {'✅' if ok else '❌'} {_md(approval['policy'])}: {approval['verdict']}", ""]
    lines.append(f"{len(checks) - len(failed)} of {len(checks)} checks passed "
                 f"(policy `{approval['policy_sha256'][:12]}`, engine {approval.get('engine_version', '?')}).")
    lines += ["", "| check | value | limit | passed | detail |", "|---|---|---|---|---|"]
    for c in checks:
        lines.append(f"| {_md(c.get('name') or c['kind'])} | {_md(_with_unit(c.get('value'), c.get('unit')))} | "
                     f"{_md(_with_unit(c.get('limit'), c.get('unit')))} | {'✅' if c['passed'] else '❌'} | "
                     f"{_md(c.get('detail', ''))} |")
    notes = []
    for c in failed:
        ev = c.get("evidence") or {}
        if c["kind"] == "fit" and ev.get("worst_channel"):
            notes.append(f"- **{_md(c.get('name'))}**: worst channel `{ev['worst_channel']}`, NRMSE "
                         f"{format_value(ev.get('worst_channel_nrmse'))}")
        if c["kind"] == "diagnosis":
            effects = ev.get("effects") or []
            bad = set(ev.get("not_allowed") or [])
            if effects:
                for e in effects:
                    params = ", ".join(f"{k} = {format_value(v)}" for k, v in (e.get("parameters") or {}).items())
                    tag = " (not allowed)" if e["kind"] in bad else ""
                    notes.append(f"- **{_md(c.get('name'))}**: effect `{e['kind']}`{tag}: {_md(params)}")
            else:
                notes.append(f"- **{_md(c.get('name'))}**: no named effect; {_md(ev.get('verdict', ''))}")
            if ev.get("worst_channel"):
                notes.append(f"- **{_md(c.get('name'))}**: worst channel before the effects `{ev['worst_channel']}`")
    if notes:
        lines += ["", "**Why it failed**", ""] + notes
    subject = approval.get("subject") or {}
    if subject:
        lines += ["", "Subject: " + ", ".join(f"{k} `{format_value(v)}`" for k, v in subject.items())]
    return "\n".join(lines) + "\n"


#: Badge colours by state.
BADGE_COLOURS = {"approved": "#2e7d32", "rejected": "#c62828", "none": "#757575"}


def _text_width(text: str) -> int:
    """Approximate width in px of 11 px Verdana-like text (no font metrics offline)."""
    wide = sum(1 for ch in text if ch in "mwMW@%")
    narrow = sum(1 for ch in text if ch in "il.:,;|!'- ")
    return int(round(7.0 * (len(text) - wide - narrow) + 10.0 * wide + 4.0 * narrow)) + 10


def render_badge(label: str, message: str, state: str) -> str:
    """A self-contained two-part SVG badge (``label | message``), coloured by ``state``.

    No external font, image or service: the SVG carries its own text and a title for
    screen readers.
    """
    from xml.sax.saxutils import escape

    colour = BADGE_COLOURS.get(state, BADGE_COLOURS["none"])
    lw, mw = _text_width(label), _text_width(message)
    w = lw + mw
    lab, msg = escape(label), escape(message)
    return (
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="20" role="img" aria-label="{lab}: {msg}">'
        f"<title>{lab}: {msg}</title>"
        f'<rect width="{lw}" height="20" fill="#555"/>'
        f'<rect x="{lw}" width="{mw}" height="20" fill="{colour}"/>'
        f'<g fill="#fff" text-anchor="middle" font-family="Verdana,DejaVu Sans,sans-serif" font-size="11">'
        f'<text x="{lw / 2:.1f}" y="14">{lab}</text><text x="{lw + mw / 2:.1f}" y="14">{msg}</text></g></svg>'
    )
