"""The approval policy: a TOML document of checks a model (and its controller) must pass.

A policy is read in full and refused, naming the TOML path (``check[2].min``,
``subject.measurement_units.length``), before anything is computed. The shape::

    name = "seed rig tool model"
    [subject]
    model = "models/eq520.json"            # or model_id = 3 (against a server)
    measurement = "data/sweep.csv"         # optional; or measurement_id = 7
    measurement_units = { length = "mm" }  # a CSV carries no units
    controller = "ctrl/hinf.json"          # optional; or controller_id = 2
    baseline = "models/approved.json"      # optional; or baseline_model_id = 4

    [[check]]
    kind = "b_max"
    min = 180.0

Paths count checks from 0 (``check[0]`` is the first ``[[check]]``), as TOML arrays
and JSON lists do. Only the shape is checked here; whether the named channels exist
in the model and the measurement is checked by :func:`app.engine.approval.checks.bind`
once the subject is loaded, still before any check runs.

Examples
--------
>>> from app.engine.approval.policy import parse_policy_toml
>>> p = parse_policy_toml('name = "x"\\n[subject]\\nmodel = "m.json"\\n[[check]]\\nkind = "stable"\\n')
>>> p.name, [c.kind for c in p.checks], len(p.sha256)
('x', ['stable'], 64)
>>> parse_policy_toml('name = "x"\\n[subject]\\nmodel = "m.json"\\n[[check]]\\nkind = "b_max"\\nmin = -1\\n')
Traceback (most recent call last):
...
app.engine.approval.policy.PolicyError: check[0].min: must be > 0, got -1
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from app.engine.core.errors import InvalidParameterError
from app.engine.core.statespace import validate_units
from app.engine.diagnose.search import ALL_KINDS as EFFECT_KINDS

#: The check kinds, in the order the docs describe them.
CHECK_KINDS = ("stable", "fit", "diagnosis", "b_max", "damping", "baseline", "controller")

#: Keys of ``[subject]``: a file path (local runs) or a stored id (server runs) per role.
SUBJECT_FILE_KEYS = {"model": "model_id", "measurement": "measurement_id", "controller": "controller_id",
                     "baseline": "baseline_model_id"}
SUBJECT_KEYS = (*SUBJECT_FILE_KEYS, *SUBJECT_FILE_KEYS.values(), "measurement_units")

#: Mode names the ``damping`` check accepts in ``mode`` (see
#: :func:`app.engine.approval.modes.find_mode`).
MODE_NAMES = ("tool", "pitching")

#: Default relative tolerance of ``damping`` with ``omega_rad_s``.
DEFAULT_MODE_TOLERANCE = 0.05

#: Most checks in one policy (each may run a diagnosis).
MAX_CHECKS = 50

#: What each subject part is needed by.
NEEDS = {"fit": "measurement", "diagnosis": "measurement", "baseline": "baseline", "controller": "controller"}


class PolicyError(InvalidParameterError):
    """A policy that cannot be run: ``field`` is the TOML path at fault (``check[2].min``)."""

    code = "InvalidPolicy"

    def __init__(self, field: str, detail: str) -> None:
        super().__init__(f"{field}: {detail}" if field else detail, field=field or None)


@dataclass(frozen=True)
class CheckSpec:
    """One ``[[check]]``: its position, kind and validated parameters (defaults filled in)."""

    index: int
    kind: str
    params: dict[str, Any]

    @property
    def path(self) -> str:
        return f"check[{self.index}]"

    @property
    def label(self) -> str:
        """``check[3] b_max`` (or the check's own ``name``)."""
        return str(self.params.get("name") or f"{self.path} {self.kind}")


@dataclass(frozen=True)
class SubjectRef:
    """What ``[subject]`` names: file paths (local) or ids (server), and the CSV units."""

    files: dict[str, str] = field(default_factory=dict)
    ids: dict[str, int] = field(default_factory=dict)
    measurement_units: dict[str, str] | None = None

    def has(self, role: str) -> bool:
        return role in self.files or SUBJECT_FILE_KEYS[role] in self.ids


@dataclass(frozen=True)
class Policy:
    """A validated policy.

    Attributes
    ----------
    name
        Shown in every report.
    subject
        What to judge (:class:`SubjectRef`).
    checks
        The checks in file order.
    document
        The policy as plain JSON types (the TOML as JSON, as ``POST /api/v1/approvals``
        takes it).
    """

    name: str
    subject: SubjectRef
    checks: tuple[CheckSpec, ...]
    document: dict[str, Any]

    @property
    def sha256(self) -> str:
        """SHA-256 of the rules: the canonical JSON (sorted keys, no spaces) of the
        document without ``[subject]``, so one policy applied to several models, locally
        or on a server, has one hash."""
        return policy_sha256(self.document)


def policy_sha256(document: Mapping[str, Any]) -> str:
    """See :attr:`Policy.sha256`."""
    rules = {k: v for k, v in document.items() if k != "subject"}
    text = json.dumps(rules, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


# --------------------------------------------------------------------------- value readers


def _type_name(value: Any) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, Mapping):
        return "a table"
    return type(value).__name__


def _number(value: Any, path: str, *, lo: float = 0.0, lo_open: bool = True, hi: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PolicyError(path, f"must be a number, got {_type_name(value)}")
    try:
        x = float(value)
    except OverflowError:
        raise PolicyError(path, f"must be a finite number, got an integer of {len(str(value))} digits") from None
    if not math.isfinite(x):
        raise PolicyError(path, f"must be finite, got {value}")
    if (lo_open and not x > lo) or (not lo_open and not x >= lo):
        raise PolicyError(path, f"must be {'>' if lo_open else '>='} {lo:g}, got {value:g}")
    if hi is not None and not x < hi:
        raise PolicyError(path, f"must be < {hi:g}, got {value:g}")
    return x


def _string(value: Any, path: str) -> str:
    if not isinstance(value, str):
        raise PolicyError(path, f"must be a string, got {_type_name(value)}")
    if not value.strip():
        raise PolicyError(path, "must not be empty")
    if "\x00" in value:
        raise PolicyError(path, "must not contain the NUL character")
    return value


def _table(value: Any, path: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise PolicyError(path, f"must be a table, got {_type_name(value)}")
    return value


def _known(table: Mapping[str, Any], path: str, allowed: tuple[str, ...] | list[str]) -> None:
    for key in table:
        if key not in allowed:
            where = f"{path}.{key}" if path else str(key)
            hint = _did_you_mean(str(key), allowed)
            raise PolicyError(where, f"unknown key{hint}; {('the keys here are ' + ', '.join(allowed)) if allowed else 'this check takes no parameters'}")


def _did_you_mean(key: str, allowed: tuple[str, ...] | list[str]) -> str:
    import difflib

    close = difflib.get_close_matches(key, list(allowed), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _channel_name(value: Any, path: str) -> str:
    name = _string(value, path)
    if "/" in name:
        raise PolicyError(path, f"a channel name has no '/', got {name!r}")
    return name


# --------------------------------------------------------------------------- checks

_COMMON = ("kind", "name")
_CHANNEL = ("output", "input")
CHECK_KEYS: dict[str, tuple[str, ...]] = {
    "stable": _COMMON,
    "fit": (*_COMMON, "max_nrmse", "per_channel"),
    "diagnosis": (*_COMMON, "allow"),
    "b_max": (*_COMMON, *_CHANNEL, "min"),
    "damping": (*_COMMON, *_CHANNEL, "mode", "omega_rad_s", "tolerance", "min_zeta"),
    "baseline": (*_COMMON, *_CHANNEL, "max_b_max_drop", "max_frequency_shift"),
    "controller": (*_COMMON, *_CHANNEL, "max_peak_effort", "min_b_max"),
}


def _parse_check(raw: Any, index: int) -> CheckSpec:
    path = f"check[{index}]"
    t = _table(raw, path)
    if "kind" not in t:
        raise PolicyError(f"{path}.kind", f"missing; choose one of {', '.join(CHECK_KINDS)}")
    kind = _string(t["kind"], f"{path}.kind")
    if kind not in CHECK_KINDS:
        raise PolicyError(f"{path}.kind", f"unknown check kind {kind!r}{_did_you_mean(kind, CHECK_KINDS)}; "
                          f"choose one of {', '.join(CHECK_KINDS)}")
    _known(t, path, CHECK_KEYS[kind])
    p: dict[str, Any] = {}
    if "name" in t:
        p["name"] = _string(t["name"], f"{path}.name")
    if "output" in CHECK_KEYS[kind]:
        p["output"] = _channel_name(t.get("output", "y_t"), f"{path}.output")
        p["input"] = _channel_name(t.get("input", "w"), f"{path}.input")

    def req(key: str) -> Any:
        if key not in t:
            raise PolicyError(f"{path}.{key}", f"missing; a {kind} check needs {key}")
        return t[key]

    if kind == "fit":
        if "max_nrmse" not in t and "per_channel" not in t:
            raise PolicyError(f"{path}.max_nrmse", "missing; a fit check needs max_nrmse or per_channel (or both)")
        if "max_nrmse" in t:
            p["max_nrmse"] = _number(t["max_nrmse"], f"{path}.max_nrmse")
        if "per_channel" in t:
            pc = _table(t["per_channel"], f"{path}.per_channel")
            if not pc:
                raise PolicyError(f"{path}.per_channel", 'must name at least one channel, e.g. { "y_t/w" = 0.08 }')
            limits: dict[str, float] = {}
            for key, val in pc.items():
                kp = f'{path}.per_channel."{key}"'
                parts = str(key).split("/")
                if len(parts) != 2 or not all(s.strip() for s in parts):
                    raise PolicyError(kp, f"a channel is written output/input, e.g. \"y_t/w\"; got {key!r}")
                limits[str(key)] = _number(val, kp)
            p["per_channel"] = limits
    elif kind == "diagnosis":
        allow = t.get("allow", [])
        if not isinstance(allow, list):
            raise PolicyError(f"{path}.allow", f"must be an array of effect kinds, got {_type_name(allow)}")
        for k, a in enumerate(allow):
            name = _string(a, f"{path}.allow[{k}]")
            if name not in EFFECT_KINDS:
                raise PolicyError(f"{path}.allow[{k}]", f"unknown effect {name!r}{_did_you_mean(name, EFFECT_KINDS)}; "
                                  f"the effects are {', '.join(EFFECT_KINDS)}")
        p["allow"] = list(dict.fromkeys(allow))
    elif kind == "b_max":
        p["min"] = _number(req("min"), f"{path}.min")
    elif kind == "damping":
        if ("mode" in t) == ("omega_rad_s" in t):
            raise PolicyError(f"{path}.mode", "give exactly one of mode (a named mode) or omega_rad_s (with tolerance)")
        if "mode" in t:
            mode = _string(t["mode"], f"{path}.mode")
            if mode not in MODE_NAMES:
                raise PolicyError(f"{path}.mode", f"unknown mode {mode!r}{_did_you_mean(mode, MODE_NAMES)}; the named "
                                  f"modes are {', '.join(MODE_NAMES)} (or give omega_rad_s and tolerance)")
            if "tolerance" in t:
                raise PolicyError(f"{path}.tolerance", "tolerance goes with omega_rad_s, not with a named mode")
            p["mode"] = mode
        else:
            p["omega_rad_s"] = _number(t["omega_rad_s"], f"{path}.omega_rad_s")
            p["tolerance"] = _number(t.get("tolerance", DEFAULT_MODE_TOLERANCE), f"{path}.tolerance", hi=1.0)
        p["min_zeta"] = _number(req("min_zeta"), f"{path}.min_zeta", lo_open=False, hi=1.0)
    elif kind == "baseline":
        if "max_b_max_drop" not in t and "max_frequency_shift" not in t:
            raise PolicyError(f"{path}.max_b_max_drop",
                              "missing; a baseline check needs max_b_max_drop or max_frequency_shift (or both)")
        for key in ("max_b_max_drop", "max_frequency_shift"):
            if key in t:
                p[key] = _number(t[key], f"{path}.{key}", lo_open=False)
    elif kind == "controller":
        for key in ("max_peak_effort", "min_b_max"):
            if key in t:
                p[key] = _number(t[key], f"{path}.{key}")
    return CheckSpec(index, kind, p)


# --------------------------------------------------------------------------- the document


Origin = Literal["files", "ids"]


def _parse_subject(raw: Any, origin: Origin) -> SubjectRef:
    if raw is None:
        if origin == "files":
            raise PolicyError("subject", "missing; the policy needs [subject] with model = \"MODEL.json\"")
        return SubjectRef()
    t = _table(raw, "subject")
    _known(t, "subject", SUBJECT_KEYS)
    files: dict[str, str] = {}
    ids: dict[str, int] = {}
    for role, id_key in SUBJECT_FILE_KEYS.items():
        if role in t and id_key in t:
            raise PolicyError(f"subject.{id_key}", f"give subject.{role} (a file) or subject.{id_key}, not both")
        if role in t:
            if origin == "ids":
                raise PolicyError(f"subject.{role}", f"a server cannot read files; give {id_key} (the stored id)")
            files[role] = _string(t[role], f"subject.{role}")
        if id_key in t:
            if origin == "files":
                raise PolicyError(f"subject.{id_key}", f"a stored id needs a server (--server URL); "
                                  f"without one give subject.{role} = \"FILE\"")
            v = t[id_key]
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 2**31 - 1:
                raise PolicyError(f"subject.{id_key}", f"must be a positive integer id, got {v!r}")
            ids[id_key] = v
    if origin == "files" and "model" not in files:
        raise PolicyError("subject.model", "missing; name the model file (model = \"MODEL.json\")")
    units = None
    if "measurement_units" in t:
        u = _table(t["measurement_units"], "subject.measurement_units")
        for key, val in u.items():
            if not isinstance(val, str):
                raise PolicyError(f"subject.measurement_units.{key}", f"must be a string, got {_type_name(val)}")
        try:
            validate_units(dict(u))
        except InvalidParameterError as exc:
            field_ = "subject.measurement_" + (exc.field or "units")
            raise PolicyError(field_, exc.detail) from None
        units = {str(k): str(v) for k, v in u.items()}
        if not (files.get("measurement") or "measurement_id" in ids):
            raise PolicyError("subject.measurement_units", "declares the units of a measurement, but there is none")
    return SubjectRef(files, ids, units)


def parse_policy(document: Any, origin: Origin = "files") -> Policy:
    """Validate a policy given as plain data (the TOML as JSON).

    Parameters
    ----------
    document
        The parsed TOML (or the ``policy`` of ``POST /api/v1/approvals``).
    origin
        ``"files"``: ``[subject]`` must name a model file and may not use ids (a local
        run); ``"ids"``: ``[subject]`` is optional and may hold only ids and
        ``measurement_units`` (a server run: the ids come with the request).

    Returns
    -------
    Policy

    Raises
    ------
    PolicyError
        Unknown keys, wrong types, limits out of range, unknown check kinds, effects,
        modes or units; ``field`` is the TOML path.
    """
    top = _table(document, "")
    _known(top, "", ["name", "subject", "check"])
    if "name" not in top:
        raise PolicyError("name", "missing; a policy needs a name (shown in every report)")
    name = _string(top["name"], "name")
    if len(name) > 200:
        raise PolicyError("name", f"at most 200 characters, got {len(name)}")
    subject = _parse_subject(top.get("subject"), origin)
    raw_checks = top.get("check")
    if raw_checks is None:
        raise PolicyError("check", "missing; add at least one [[check]] with a kind")
    if not isinstance(raw_checks, list):
        raise PolicyError("check", f"must be an array of tables ([[check]]), got {_type_name(raw_checks)}")
    if not raw_checks:
        raise PolicyError("check", "add at least one [[check]]")
    if len(raw_checks) > MAX_CHECKS:
        raise PolicyError("check", f"at most {MAX_CHECKS} checks, got {len(raw_checks)}")
    checks = tuple(_parse_check(c, k) for k, c in enumerate(raw_checks))
    if origin == "files":
        require_subject(checks, {role: subject.has(role) for role in NEEDS.values()})
    doc = json.loads(json.dumps(top, allow_nan=False, default=str))
    return Policy(name, subject, checks, doc)


def require_subject(checks: tuple[CheckSpec, ...], available: Mapping[str, bool]) -> None:
    """Refuse a check whose subject part (measurement, baseline, controller) is not given.

    ``available`` maps ``"measurement"``, ``"baseline"``, ``"controller"`` to whether the
    run has one. Raises PolicyError naming the check (``check[1].kind``).
    """
    for c in checks:
        role = NEEDS.get(c.kind)
        if role is not None and not available.get(role, False):
            raise PolicyError(f"{c.path}.kind", f"a {c.kind} check needs a {role}; name one in [subject] "
                              f"({role} = \"FILE\", or {SUBJECT_FILE_KEYS[role]} with a server)")


def parse_policy_toml(text: str, origin: Origin = "files") -> Policy:
    """Read a policy from TOML text (see :func:`parse_policy`); a syntax error names the line."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PolicyError("", f"not valid TOML: {exc}") from None
    return parse_policy(doc, origin)
