"""Policy reading, pinned where mutation testing found it loose (issue 18).

Each refusal is checked for the TOML path it names (the contract CI scripts read), and each
limit at both sides of its bound; the hash against the canonical JSON computed here.
"""

from __future__ import annotations

import copy
import hashlib
import json
from typing import Any

import pytest

from app.engine.approval.policy import (
    DEFAULT_MODE_TOLERANCE,
    MAX_CHECKS,
    CheckSpec,
    PolicyError,
    SubjectRef,
    parse_policy,
    parse_policy_toml,
    policy_sha256,
    require_subject,
)

BASE: dict[str, Any] = {"name": "x", "subject": {"model": "m.json"}, "check": [{"kind": "stable"}]}


def doc_with(check: dict[str, Any] | None = None, **top: Any) -> dict[str, Any]:
    d = copy.deepcopy(BASE)
    if check is not None:
        d["check"] = [check]
    d.update(top)
    return d


def field_of(document: Any, origin: str = "files") -> str | None:
    with pytest.raises(PolicyError) as err:
        parse_policy(document, origin)  # type: ignore[arg-type]
    return err.value.field


@pytest.mark.parametrize(("check", "field"), [
    ({"kind": 5}, "check[0].kind"),
    ({"kind": "b_max", "output": ""}, "check[0].output"),
    ({"kind": "b_max", "output": "y_t/w", "min": 1.0}, "check[0].output"),
    ({"kind": "b_max", "input": 3, "min": 1.0}, "check[0].input"),
    ({"kind": "b_max", "min": "180"}, "check[0].min"),
    ({"kind": "b_max", "min": 0}, "check[0].min"),
    ({"kind": "b_max", "min": -1.0}, "check[0].min"),
    ({"kind": "fit", "max_nrmse": 0.0}, "check[0].max_nrmse"),
    ({"kind": "fit", "max_nrmse": "0.1"}, "check[0].max_nrmse"),
    ({"kind": "fit", "per_channel": 0.1}, "check[0].per_channel"),
    ({"kind": "fit", "per_channel": {"y_t/w": -0.1}}, 'check[0].per_channel."y_t/w"'),
    ({"kind": "diagnosis", "allow": [5]}, "check[0].allow[0]"),
    ({"kind": "diagnosis", "allow": ["time_delay", "delay"]}, "check[0].allow[1]"),
    ({"kind": "damping", "mode": 5, "min_zeta": 0.01}, "check[0].mode"),
    ({"kind": "damping", "mode": "tool", "tolerance": 0.1, "min_zeta": 0.01}, "check[0].tolerance"),
    ({"kind": "damping", "omega_rad_s": "546", "min_zeta": 0.01}, "check[0].omega_rad_s"),
    ({"kind": "damping", "omega_rad_s": 546.0, "tolerance": 1.0, "min_zeta": 0.01}, "check[0].tolerance"),
    ({"kind": "damping", "omega_rad_s": 546.0, "tolerance": 1.5, "min_zeta": 0.01}, "check[0].tolerance"),
    ({"kind": "damping", "mode": "tool", "min_zeta": -0.1}, "check[0].min_zeta"),
    ({"kind": "damping", "mode": "tool", "min_zeta": 1.0}, "check[0].min_zeta"),
    ({"kind": "damping", "mode": "tool", "min_zeta": 1.5}, "check[0].min_zeta"),
    ({"kind": "damping", "mode": "tool", "min_zeta": "0.01"}, "check[0].min_zeta"),
    ({"kind": "baseline", "max_b_max_drop": -0.1}, "check[0].max_b_max_drop"),
    ({"kind": "baseline", "max_frequency_shift": "0.1"}, "check[0].max_frequency_shift"),
    ({"kind": "controller", "min_b_max": 0.0}, "check[0].min_b_max"),
    ({"kind": "controller", "max_peak_effort": "2"}, "check[0].max_peak_effort"),
    ({"kind": "stable", "name": ""}, "check[0].name"),
])
def test_each_check_refusal_names_its_path(check: dict[str, Any], field: str) -> None:
    d = doc_with(check)
    d["subject"].update({"measurement": "d.csv", "baseline": "b.json", "controller": "c.json"})
    assert field_of(d) == field


def test_a_check_that_is_not_a_table_is_named_by_its_index() -> None:
    d = doc_with()
    d["check"] = [{"kind": "stable"}, 1]
    assert field_of(d) == "check[1]"


def test_values_at_the_bounds_are_kept_and_defaults_filled() -> None:
    d = doc_with({"kind": "damping", "omega_rad_s": 546.0, "min_zeta": 0.0})
    (c,) = parse_policy(d).checks
    assert c.params == {"output": "y_t", "input": "w", "omega_rad_s": 546.0,
                        "tolerance": DEFAULT_MODE_TOLERANCE, "min_zeta": 0.0}
    assert DEFAULT_MODE_TOLERANCE == 0.05
    d = doc_with({"kind": "damping", "omega_rad_s": 546.0, "tolerance": 0.999, "min_zeta": 0.999})
    assert parse_policy(d).checks[0].params["tolerance"] == 0.999
    d = doc_with({"kind": "baseline", "max_b_max_drop": 0, "max_frequency_shift": 0.0})
    d["subject"]["baseline"] = "b.json"
    assert parse_policy(d).checks[0].params == {"output": "y_t", "input": "w", "max_b_max_drop": 0.0,
                                                "max_frequency_shift": 0.0}
    d = doc_with({"kind": "controller", "max_peak_effort": 2, "min_b_max": 300.0, "name": "ctl"})
    d["subject"]["controller"] = "c.json"
    (c,) = parse_policy(d).checks
    assert c.params == {"name": "ctl", "output": "y_t", "input": "w", "max_peak_effort": 2.0, "min_b_max": 300.0}
    assert c.label == "ctl" and CheckSpec(3, "b_max", {}).label == "check[3] b_max"
    d = doc_with({"kind": "diagnosis", "allow": ["time_delay", "time_delay"]})
    d["subject"]["measurement"] = "d.csv"
    assert parse_policy(d).checks[0].params == {"allow": ["time_delay"]}


def test_the_name_and_check_count_limits() -> None:
    assert parse_policy(doc_with(name="n" * 200)).name == "n" * 200
    assert field_of(doc_with(name="n" * 201)) == "name"
    assert field_of(doc_with(name="a\x00b")) == "name"
    assert len(parse_policy(doc_with(check=None) | {"check": [{"kind": "stable"}] * MAX_CHECKS}).checks) == MAX_CHECKS
    assert MAX_CHECKS == 50
    assert field_of(doc_with() | {"check": [{"kind": "stable"}] * (MAX_CHECKS + 1)}) == "check"


def test_top_level_refusals() -> None:
    assert field_of([1]) is None                       # not a table: the whole document
    assert field_of(doc_with(nmae="x")) == "nmae"      # an unknown key at the top is its own path
    d = doc_with()
    del d["subject"]
    with pytest.raises(PolicyError) as err:
        parse_policy(d)                                # the default origin is files
    assert err.value.field == "subject"
    assert parse_policy(d, "ids").subject == SubjectRef()
    assert field_of(doc_with(subject=5)) == "subject"
    assert field_of(doc_with(subject={"model": ""})) == "subject.model"
    assert field_of(doc_with(subject={"measurement": "d.csv"})) == "subject.model"
    assert field_of(doc_with(subject={"model": "m", "measurement": "d", "measurement_units": 5})) \
        == "subject.measurement_units"
    f = field_of(doc_with(subject={"model": "m", "measurement": "d", "measurement_units": {"length": "furlong"}}))
    assert f is not None and f.startswith("subject.measurement_units")


@pytest.mark.parametrize("value", [0, -1, 2**31, True, "3", 1.0])
def test_a_stored_id_must_be_a_positive_31_bit_integer(value: Any) -> None:
    assert field_of({"name": "x", "subject": {"model_id": value}, "check": [{"kind": "stable"}]}, "ids") \
        == "subject.model_id"


@pytest.mark.parametrize("value", [1, 2, 2**31 - 1])
def test_stored_ids_in_range_are_kept(value: int) -> None:
    p = parse_policy({"name": "x", "subject": {"model_id": value}, "check": [{"kind": "stable"}]}, "ids")
    assert p.subject.ids == {"model_id": value}
    assert p.subject.measurement_units is None


def test_subject_has_a_role_by_file_or_by_id() -> None:
    s = SubjectRef(ids={"model_id": 3})
    assert s.has("model") and not s.has("measurement")
    s = SubjectRef(files={"measurement": "d.csv"})
    assert s.has("measurement") and not s.has("model")


def test_a_check_needs_its_subject_part() -> None:
    d = doc_with({"kind": "fit", "max_nrmse": 0.1})
    assert field_of(d) == "check[0].kind"
    d["subject"] = {"model_id": 3}
    checks = parse_policy(d, "ids").checks                  # a server run binds the parts later
    assert checks[0].kind == "fit"
    with pytest.raises(PolicyError) as err:
        require_subject(checks, {})
    assert err.value.field == "check[0].kind"
    require_subject(checks, {"measurement": True})


def test_toml_text_keeps_its_origin() -> None:
    text = 'name = "x"\n[subject]\nmodel_id = 3\n[[check]]\nkind = "stable"\n'
    assert parse_policy_toml(text, "ids").subject.ids == {"model_id": 3}
    with pytest.raises(PolicyError) as err:
        parse_policy_toml(text)
    assert err.value.field == "subject.model_id"


def test_the_hash_is_of_the_canonical_utf8_json_of_the_rules() -> None:
    d = doc_with(name="Prüfstand Ø 40 mm")
    expect = hashlib.sha256(
        json.dumps({"check": d["check"], "name": d["name"]}, separators=(",", ":"), ensure_ascii=False).encode("utf-8")
    ).hexdigest()
    assert parse_policy(d).sha256 == expect == policy_sha256(d)
    other = doc_with(name="Prüfstand Ø 40 mm", subject={"model": "other.json"})
    assert parse_policy(other).sha256 == expect           # the subject is not part of the rules
