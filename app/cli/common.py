"""What every CLI verb shares: reading MODEL.json and measurement files, printing, exit codes.

A verb's handler takes the parsed ``argparse.Namespace`` and returns an exit code:
:data:`EXIT_OK` (0) success, :data:`EXIT_CHECK_FAILED` (1) the command ran but a check it
was asked to make failed, :data:`EXIT_USAGE` (2) bad usage or bad input (raise
:class:`CliError` or let an engine error propagate; ``main`` prints the reason on stderr).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from app.engine.core.fdata import FrequencyData, from_dict, read_measurement
from app.engine.core.jsonable import plain
from app.engine.core.statespace import StateSpace
from app.engine.structure.rig import RigDescription, list_presets, load_preset

EXIT_OK = 0
EXIT_CHECK_FAILED = 1
EXIT_USAGE = 2

#: Keys of MODEL.json the engine reads; the rest (name, description, and the extra keys of
#: a saved ``GET /api/v1/models/{id}`` answer) are ignored, so both shapes work.
MODEL_KEYS = ("A", "B", "C", "D", "inputs", "outputs", "units", "states")


class CliError(Exception):
    """Bad usage or bad input: printed on stderr, exit code 2."""


class LazyChoices(Sequence[str]):
    """An option's ``choices`` read from an engine module the first time argparse looks at them.

    Building the parser then does not import the module (cvxpy, scipy.stats, ...): only
    checking a value, printing the verb's help or usage, or an error does. Give the option a
    ``metavar`` (without one, ``add_argument`` reads the choices to build the usage) and write
    the list in the help text as ``%(choices)s`` (argparse joins it with ", " when printing).

    Parameters
    ----------
    module : str
        Dotted module name, e.g. ``"app.engine.synthesis"``.
    name : str
        The module attribute holding the names (a sequence of str).
    """

    def __init__(self, module: str, name: str) -> None:
        self._module = module
        self._name = name
        self._values: tuple[str, ...] | None = None

    def _load(self) -> tuple[str, ...]:
        if self._values is None:
            self._values = tuple(getattr(importlib.import_module(self._module), self._name))
        return self._values

    def __getitem__(self, index: Any) -> Any:
        return self._load()[index]

    def __len__(self) -> int:
        return len(self._load())

    def __iter__(self) -> Iterator[str]:
        return iter(self._load())

    def __contains__(self, value: object) -> bool:
        return value in self._load()

    def __repr__(self) -> str:
        return f"LazyChoices({self._module}.{self._name})"


def read_text(path: str) -> str:
    """The text of ``path`` (``-`` for stdin), or CliError naming the problem."""
    if path == "-":
        return sys.stdin.read()
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise CliError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise CliError(f"{path}: is a directory") from None
    except UnicodeDecodeError:
        raise CliError(f"{path}: not UTF-8 text") from None
    except OSError as exc:
        raise CliError(f"{path}: {exc.strerror}") from None


def read_json(path: str) -> Any:
    text = read_text(path)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise CliError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None


def load_model_file(path: str) -> StateSpace:
    """MODEL.json (the POST /api/v1/models body, or a saved GET answer) as an engine model.

    Raises
    ------
    CliError
        Unreadable file, not JSON, not an object.
    EngineError
        Invalid matrices, names or units (the engine's message, with the field).
    """
    data = read_json(path)
    if not isinstance(data, Mapping):
        raise CliError(f"{path}: a model file holds a JSON object with A, B, C (and D, inputs, outputs, units)")
    return StateSpace.from_dict({k: data[k] for k in MODEL_KEYS if k in data})


#: Keys of a stored measurement's GET answer that are not data.
_MEASUREMENT_SUMMARY_KEYS = ("name", "description", "rig_id", "meta", "id", "outputs", "inputs", "points",
                             "omega_min_rad_s", "omega_max_rad_s", "n_levels", "excitation_levels", "created_at")


def load_measurement_file(
    path: str, units: Mapping[str, str] | None = None, args: argparse.Namespace | None = None,
) -> list[FrequencyData]:
    """A measurement file in any format ``read_measurement`` detects (long or wide CSV, UFF 58, .mat, the
    JSON body of POST /api/v1/measurements); ``args`` carries the :func:`add_measurement_options` flags."""
    options: dict[str, Any] = {"units": dict(units) if units is not None else None}
    for key, flag in (("channel_map", "channel_map"), ("quantity", "quantity"), ("frequency_unit", "frequency_unit"),
                      ("frequency_variable", "frequency_variable"), ("format", "input_format")):
        value = getattr(args, flag, None)
        if value is not None:
            options[key] = value
    if getattr(args, "drop_zero_frequency", False):
        options["drop_zero_frequency"] = True
    if path.lower().endswith(".json") and len(options) == 1:  # with reading options: read_measurement below
        data = read_json(path)
        if not isinstance(data, Mapping):
            raise CliError(f"{path}: a measurement JSON file holds an object with omega_rad_s and channels")
        # the upload body, or the answer of GET /api/v1/measurements/{id} (its summary keys dropped,
        # and its "levels": null when there is one level)
        body = {k: v for k, v in data.items() if k not in _MEASUREMENT_SUMMARY_KEYS}
        if body.get("levels") is None:
            body.pop("levels", None)
        if units is not None:
            body["units"] = dict(units)
        return from_dict(body)
    return read_measurement(read_bytes(path), path, options)


def read_bytes(path: str) -> bytes:
    """The bytes of ``path`` (``-`` for stdin), or CliError naming the problem."""
    if path == "-":
        return sys.stdin.buffer.read()
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise CliError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise CliError(f"{path}: is a directory") from None
    except OSError as exc:
        raise CliError(f"{path}: {exc.strerror}") from None


def _json_object(text: str) -> dict[str, str]:
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        raise argparse.ArgumentTypeError('takes JSON such as {"12:+1": "w", "2:+1": "y_t"}') from None
    if not isinstance(value, dict) or not all(isinstance(v, str) for v in value.values()):
        raise argparse.ArgumentTypeError('takes a JSON object of strings such as {"12:+1": "w"}')
    return value


def add_measurement_options(parser: argparse.ArgumentParser) -> None:
    """Flags of the measurement readers (UFF 58, .mat, wide CSV; see docs/files.md)."""
    g = parser.add_argument_group("measurement file")
    g.add_argument("--channel-map", type=_json_object, metavar="JSON",
                   help='rename channel ends, e.g. \'{"12:+1": "w", "2:+1": "y_t"}\'')
    g.add_argument("--quantity", choices=["displacement", "velocity", "acceleration"],
                   help="what a CSV/.mat holds over force (receptance by default); converted to receptance")
    g.add_argument("--frequency-unit", choices=["Hz", "rad/s"], help=".mat: unit of the frequency variable")
    g.add_argument("--frequency-variable", metavar="NAME", help=".mat: the frequency variable (default f or w)")
    g.add_argument("--input-format", choices=["csv", "csv-wide", "uff58", "mat", "json"],
                   help="the file's format, instead of detecting it from the content")
    g.add_argument("--drop-zero-frequency", action="store_true", help="drop a leading 0 Hz line")


def add_rig_source(parser: argparse.ArgumentParser) -> None:
    """The rig verbs' source: a RIG.json argument or ``--preset NAME`` (one of them)."""
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("rig", nargs="?", metavar="RIG.json", help="rig description file ('-' for stdin)")
    src.add_argument("--preset", help=f"a shipped preset ({', '.join(p['name'] for p in list_presets())})")


def load_rig_description(args: argparse.Namespace) -> RigDescription:
    """The rig named by ``--preset`` or read from the RIG.json argument (the rig verbs share it)."""
    if args.preset is not None:
        return load_preset(args.preset)
    doc = read_json(args.rig)
    if not isinstance(doc, Mapping):
        raise CliError(f"{args.rig}: a rig file holds a JSON object (materials, segments, actuators, sensors)")
    return RigDescription.from_dict(doc)


def add_json_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print the result as JSON (the API's shape)")


def print_json(result: Any) -> None:
    """``result`` as one line of JSON, through the engine's one JSON policy (a NaN is refused, exit 2)."""
    sys.stdout.write(json.dumps(plain(result), allow_nan=False) + "\n")


def emit(result: Mapping[str, Any], as_json: bool, human: Callable[[Mapping[str, Any]], str]) -> None:
    """Print ``result`` as JSON (``--json``) or as the verb's human-readable text."""
    if as_json:
        print_json(result)
    else:
        text = human(result)
        sys.stdout.write(text if text.endswith("\n") else text + "\n")


def table(headers: list[str], rows: list[list[Any]]) -> str:
    """A plain aligned text table."""
    cells = [[str(h) for h in headers]] + [[_fmt(v) for v in r] for r in rows]
    widths = [max(len(r[k]) for r in cells) for k in range(len(headers))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)
