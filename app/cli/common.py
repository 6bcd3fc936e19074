"""What every CLI verb shares: reading MODEL.json and measurement files, printing, exit codes.

A verb's handler takes the parsed ``argparse.Namespace`` and returns an exit code:
:data:`EXIT_OK` (0) success, :data:`EXIT_CHECK_FAILED` (1) the command ran but a check it
was asked to make failed, :data:`EXIT_USAGE` (2) bad usage or bad input (raise
:class:`CliError` or let an engine error propagate; ``main`` prints the reason on stderr).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from app.engine.core.fdata import FrequencyData, from_dict, parse_frf_csv
from app.engine.core.statespace import StateSpace

EXIT_OK = 0
EXIT_CHECK_FAILED = 1
EXIT_USAGE = 2

#: Keys of MODEL.json the engine reads; the rest (name, description, and the extra keys of
#: a saved ``GET /api/v1/models/{id}`` answer) are ignored, so both shapes work.
MODEL_KEYS = ("A", "B", "C", "D", "inputs", "outputs", "units", "states")


class CliError(Exception):
    """Bad usage or bad input: printed on stderr, exit code 2."""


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


def load_measurement_file(path: str, units: Mapping[str, str] | None = None) -> list[FrequencyData]:
    """A measurement file: the long CSV format (``.csv``) or the JSON body of POST /api/v1/measurements."""
    if path.lower().endswith(".json"):
        data = read_json(path)
        if not isinstance(data, Mapping):
            raise CliError(f"{path}: a measurement JSON file holds an object with omega_rad_s and channels")
        body = {k: v for k, v in data.items() if k not in ("name", "description", "rig_id", "meta", "id")}
        if units is not None:
            body["units"] = dict(units)
        return from_dict(body)
    return parse_frf_csv(read_text(path), units)


def add_json_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print the result as JSON (the API's shape)")


def print_json(result: Any) -> None:
    sys.stdout.write(json.dumps(result, allow_nan=False) + "\n")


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
