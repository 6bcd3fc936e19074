"""Measured frequency-response data: the engine's type, validation and CSV reading.

A measurement is one or more :class:`FrequencyData` sets, one per excitation level
(a measurement without an ``excitation_level`` column has one set, level None). Every
(output, input) channel of a set shares one strictly increasing grid of positive
frequencies.

CSV format (long): header ``omega_rad_s,output,input,real,imag`` with optional
``coherence``, ``std`` (standard deviation of the complex estimate) and
``excitation_level`` columns; ``magnitude,phase_deg`` may replace ``real,imag``.

Examples
--------
>>> from app.engine.core.fdata import parse_frf_csv
>>> text = "omega_rad_s,output,input,real,imag\\n1,y_t,w,0.5,0\\n2,y_t,w,0.4,-0.1\\n"
>>> (fd,) = parse_frf_csv(text)
>>> fd.channels, fd.omega_rad_s.tolist()
((('y_t', 'w'),), [1.0, 2.0])
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.engine.core.errors import (
    DimensionMismatchError,
    EngineError,
    InvalidParameterError,
    NonFiniteError,
    UnknownChannelError,
)
from app.engine.core.statespace import ComplexArray, FloatArray, validate_units

REQUIRED_COLUMNS = ("omega_rad_s", "output", "input")
OPTIONAL_COLUMNS = ("coherence", "std", "excitation_level")


@dataclass(frozen=True)
class FrequencyData:
    """Measured complex FRF on a shared frequency grid.

    Attributes
    ----------
    omega_rad_s
        (F,) strictly increasing positive frequencies, rad/s.
    channels
        ((output, input), ...) one per row of ``response``; no duplicates.
    response
        (K, F) complex measured G(j omega).
    std
        (K, F) standard deviation of the complex estimate, or None.
    coherence
        (K, F) in [0, 1], or None.
    excitation_level
        The excitation level of this set, or None.
    units
        ``{"length", "force", "time"}``.
    """

    omega_rad_s: FloatArray
    channels: tuple[tuple[str, str], ...]
    response: ComplexArray
    std: FloatArray | None = None
    coherence: FloatArray | None = None
    excitation_level: float | None = None
    units: dict[str, str] = field(default_factory=lambda: validate_units(None))

    def __post_init__(self) -> None:
        validate_frequency_data(self)

    @property
    def outputs(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(o for o, _ in self.channels))

    @property
    def inputs(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(i for _, i in self.channels))

    @property
    def points(self) -> int:
        return int(self.omega_rad_s.size)

    def channel_index(self, output: str, input: str) -> int:
        try:
            return self.channels.index((output, input))
        except ValueError:
            raise UnknownChannelError(
                f"channel {output}/{input} is not in the measurement; it has "
                f"{[f'{o}/{i}' for o, i in self.channels]}",
                field="channels",
            ) from None

    def select(
        self,
        outputs: Sequence[str] | None = None,
        inputs: Sequence[str] | None = None,
        omega_min_rad_s: float | None = None,
        omega_max_rad_s: float | None = None,
    ) -> FrequencyData:
        """The named channels inside a band; refuses unknown names and an empty band."""
        for name, names, have in (("outputs", outputs, self.outputs), ("inputs", inputs, self.inputs)):
            for n in names or ():
                if n not in have:
                    raise UnknownChannelError(
                        f"{name[:-1]} {n!r} is not in the measurement; it has {list(have)}", field=name
                    )
        keep = [
            k for k, (o, i) in enumerate(self.channels)
            if (outputs is None or o in outputs) and (inputs is None or i in inputs)
        ]
        if not keep:
            raise UnknownChannelError("no measured channel matches the outputs and inputs asked for", field="outputs")
        lo = -math.inf if omega_min_rad_s is None else omega_min_rad_s
        hi = math.inf if omega_max_rad_s is None else omega_max_rad_s
        band = (self.omega_rad_s >= lo) & (self.omega_rad_s <= hi)
        if not np.any(band):
            raise InvalidParameterError(
                f"no measured frequency lies in [{lo}, {hi}] rad/s; the data covers "
                f"{self.omega_rad_s[0]:g} to {self.omega_rad_s[-1]:g} rad/s",
                field="omega_min_rad_s",
            )

        def cut(a: Any) -> Any:
            return None if a is None else a[np.ix_(np.asarray(keep, dtype=np.intp), np.flatnonzero(band))]

        return FrequencyData(
            self.omega_rad_s[band], tuple(self.channels[k] for k in keep), cut(self.response),
            cut(self.std), cut(self.coherence), self.excitation_level, dict(self.units),
        )

    def to_dict(self) -> dict[str, Any]:
        """The channel shape used by the API: ``{"omega_rad_s", "channels": [...]}``."""
        chans = []
        for k, (o, i) in enumerate(self.channels):
            g = self.response[k]
            entry: dict[str, Any] = {
                "output": o, "input": i, "real": g.real.tolist(), "imag": g.imag.tolist(),
                "magnitude": np.abs(g).tolist(), "phase_deg": np.degrees(np.angle(g)).tolist(),
            }
            if self.std is not None:
                entry["std"] = self.std[k].tolist()
            if self.coherence is not None:
                entry["coherence"] = self.coherence[k].tolist()
            chans.append(entry)
        out: dict[str, Any] = {"omega_rad_s": self.omega_rad_s.tolist(), "channels": chans, "units": dict(self.units)}
        if self.excitation_level is not None:
            out["excitation_level"] = self.excitation_level
        return out


def validate_frequency_data(fd: FrequencyData) -> None:
    """Check grid, shapes, finiteness and ranges; raise with the field at fault."""
    w = np.asarray(fd.omega_rad_s)
    if w.ndim != 1 or w.size == 0:
        raise InvalidParameterError("omega_rad_s must be a non-empty list", field="omega_rad_s")
    if not np.all(np.isfinite(w)):
        raise NonFiniteError("omega_rad_s entries must be finite", field="omega_rad_s")
    if np.any(w <= 0):
        raise InvalidParameterError(f"frequencies must be positive; found {w[w <= 0][0]:g}", field="omega_rad_s")
    if np.any(np.diff(w) <= 0):
        k = int(np.flatnonzero(np.diff(w) <= 0)[0])
        raise InvalidParameterError(
            f"the frequency grid must be strictly increasing; {w[k + 1]:g} follows {w[k]:g}", field="omega_rad_s"
        )
    if len(set(fd.channels)) != len(fd.channels):
        raise InvalidParameterError("duplicate (output, input) channel", field="channels")
    for o, i in fd.channels:
        if not str(o).strip() or not str(i).strip():
            raise InvalidParameterError("channel output and input names must not be empty", field="channels")
    shape = (len(fd.channels), w.size)
    if fd.response.shape != shape:
        raise DimensionMismatchError(f"response is {fd.response.shape}, expected {shape}", field="channels")
    if not np.all(np.isfinite(fd.response)):
        raise NonFiniteError("response values must be finite", field="channels")
    for name, arr, lo, hi in (("std", fd.std, 0.0, math.inf), ("coherence", fd.coherence, 0.0, 1.0)):
        if arr is None:
            continue
        if arr.shape != shape:
            raise DimensionMismatchError(f"{name} is {arr.shape}, expected {shape}", field=name)
        if not np.all(np.isfinite(arr)):
            raise NonFiniteError(f"{name} values must be finite", field=name)
        if np.any(arr < lo) or np.any(arr > hi):
            raise InvalidParameterError(f"{name} values must lie in [{lo}, {hi}]", field=name)
    if fd.std is not None and np.any(fd.std <= 0):
        raise InvalidParameterError("std values must be positive", field="std")


def _number(text: str, line: int, column: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InvalidParameterError(
            f"line {line}: column {column!r} holds {text!r}, not a number", field=column
        ) from None
    if not math.isfinite(value):
        raise NonFiniteError(f"line {line}: column {column!r} is {text!r}; values must be finite", field=column)
    return value


def parse_frf_csv(text: str, units: Mapping[str, str] | None = None) -> list[FrequencyData]:
    """Read the long CSV format into one FrequencyData per excitation level.

    Raises
    ------
    InvalidParameterError, NonFiniteError, DimensionMismatchError
        Missing columns, text in number columns, a non-increasing or duplicated grid,
        channels on different grids, non-positive frequencies; ``field`` names the column.
    """
    reader = csv.reader(io.StringIO(text.lstrip("\ufeff")))
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise InvalidParameterError("the CSV is empty", field="file") from None
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if "real" in header or "imag" in header:
        polar = False
        missing += [c for c in ("real", "imag") if c not in header]
    elif "magnitude" in header or "phase_deg" in header:
        polar = True
        missing += [c for c in ("magnitude", "phase_deg") if c not in header]
    else:
        polar = False
        missing += ["real", "imag"]
    if missing:
        raise InvalidParameterError(
            f"the CSV lacks column(s) {missing}; header is {header}", field="file"
        )
    if len(set(header)) != len(header):
        raise InvalidParameterError(f"duplicate column in header {header}", field="file")
    col = {h: k for k, h in enumerate(header)}
    a_name, b_name = ("magnitude", "phase_deg") if polar else ("real", "imag")
    # level -> channel -> list of (omega, value, std, coherence)
    data: dict[float | None, dict[tuple[str, str], list[tuple[float, complex, float | None, float | None]]]] = {}
    rows = 0
    for line_no, row in enumerate(reader, start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise InvalidParameterError(
                f"line {line_no}: {len(row)} fields but the header has {len(header)}", field="file"
            )
        rows += 1
        cell = {h: row[k].strip() for h, k in col.items()}
        w = _number(cell["omega_rad_s"], line_no, "omega_rad_s")
        a = _number(cell[a_name], line_no, a_name)
        b = _number(cell[b_name], line_no, b_name)
        value = a * complex(math.cos(math.radians(b)), math.sin(math.radians(b))) if polar else complex(a, b)
        if polar and a < 0:
            raise InvalidParameterError(f"line {line_no}: magnitude must be >= 0", field="magnitude")
        sd = _number(cell["std"], line_no, "std") if "std" in col and cell["std"] != "" else None
        coh = _number(cell["coherence"], line_no, "coherence") if "coherence" in col and cell["coherence"] != "" else None
        lvl = (
            _number(cell["excitation_level"], line_no, "excitation_level")
            if "excitation_level" in col and cell["excitation_level"] != "" else None
        )
        out, inp = cell["output"], cell["input"]
        if not out or not inp:
            raise InvalidParameterError(f"line {line_no}: output and input names must not be empty", field="output")
        data.setdefault(lvl, {}).setdefault((out, inp), []).append((w, value, sd, coh))
    if rows == 0:
        raise InvalidParameterError("the CSV has a header but no data rows", field="file")
    result = []
    for lvl in sorted(data, key=lambda v: (v is not None, v if v is not None else 0.0)):
        result.append(_assemble(data[lvl], lvl, units))
    if len(result) > 1 and any(fd.excitation_level is None for fd in result):
        raise InvalidParameterError("excitation_level must be given on every row or on none", field="excitation_level")
    return result


def _assemble(
    chans: dict[tuple[str, str], list[tuple[float, complex, float | None, float | None]]],
    level: float | None,
    units: Mapping[str, str] | None,
) -> FrequencyData:
    keys = list(chans)
    grid: np.ndarray | None = None
    resp, stds, cohs = [], [], []
    for key in keys:
        pts = chans[key]
        w = np.array([p[0] for p in pts])
        if np.any(np.diff(w) <= 0):
            k = int(np.flatnonzero(np.diff(w) <= 0)[0])
            what = "duplicated" if w[k + 1] == w[k] else "not increasing"
            raise InvalidParameterError(
                f"channel {key[0]}/{key[1]}: the frequency grid is {what} at {w[k + 1]:g} rad/s",
                field="omega_rad_s",
            )
        if grid is None:
            grid = w
        elif w.shape != grid.shape or not np.array_equal(w, grid):
            raise InvalidParameterError(
                f"channel {key[0]}/{key[1]} is on a different frequency grid from {keys[0][0]}/{keys[0][1]}; "
                "every channel must share one grid",
                field="omega_rad_s",
            )
        resp.append([p[1] for p in pts])
        stds.append([p[2] for p in pts])
        cohs.append([p[3] for p in pts])
    assert grid is not None

    def optional(rows: list[list[float | None]], name: str) -> np.ndarray | None:
        flat = [v for r in rows for v in r]
        if all(v is None for v in flat):
            return None
        if any(v is None for v in flat):
            raise InvalidParameterError(f"column {name!r} is filled on some rows and empty on others", field=name)
        return np.array(rows, dtype=np.float64)

    return FrequencyData(
        grid, tuple(keys), np.array(resp, dtype=np.complex128), optional(stds, "std"), optional(cohs, "coherence"),
        level, validate_units(units),
    )


def from_dict(body: Mapping[str, Any]) -> list[FrequencyData]:
    """Build from the JSON body shape ``{"omega_rad_s", "channels": [{"output", "input",
    "real", "imag" | "magnitude", "phase_deg", "std"?, "coherence"?}], "units"?}``; a
    body with ``"levels": [{"excitation_level", "omega_rad_s", "channels"}, ...]`` gives
    one set per level.
    """
    if "levels" in body:
        levels = body["levels"]
        if not isinstance(levels, list) or not levels:
            raise InvalidParameterError("levels must be a non-empty list", field="levels")
        out = []
        for k, lvl in enumerate(levels):
            if not isinstance(lvl, Mapping) or "excitation_level" not in lvl:
                raise InvalidParameterError(f"levels[{k}] needs excitation_level", field=f"levels[{k}]")
            out.extend(from_dict({**lvl, "units": body.get("units"), "_level": lvl["excitation_level"]}))
        return sorted(out, key=lambda fd: fd.excitation_level or 0.0)
    if "omega_rad_s" not in body:
        raise InvalidParameterError("omega_rad_s is required", field="omega_rad_s")
    if "channels" not in body or not isinstance(body["channels"], list) or not body["channels"]:
        raise InvalidParameterError("channels must be a non-empty list", field="channels")
    try:
        w = np.array(body["omega_rad_s"], dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidParameterError("omega_rad_s must be a list of numbers", field="omega_rad_s") from None
    keys, resp, stds, cohs = [], [], [], []
    for k, ch in enumerate(body["channels"]):
        f = f"channels[{k}]"
        if not isinstance(ch, Mapping) or "output" not in ch or "input" not in ch:
            raise InvalidParameterError(f"{f} needs output and input", field=f)
        g: np.ndarray
        try:
            if "real" in ch and "imag" in ch:
                re, im = np.array(ch["real"], dtype=np.float64), np.array(ch["imag"], dtype=np.float64)
                if re.shape != im.shape:
                    raise DimensionMismatchError(f"{f} real has {re.size} points but imag has {im.size}", field=f)
                # set the parts (not re + 1j * im) so that signed zeros survive bit-exactly
                g = np.empty(re.shape, dtype=np.complex128)
                g.real, g.imag = re, im
            elif "magnitude" in ch and "phase_deg" in ch:
                g = np.array(ch["magnitude"], dtype=np.float64) * np.exp(
                    1j * np.radians(np.array(ch["phase_deg"], dtype=np.float64)))
            else:
                raise InvalidParameterError(f"{f} needs real and imag (or magnitude and phase_deg)", field=f)
            s = np.array(ch["std"], dtype=np.float64) if ch.get("std") is not None else None
            c = np.array(ch["coherence"], dtype=np.float64) if ch.get("coherence") is not None else None
        except EngineError:
            raise
        except (TypeError, ValueError):
            raise InvalidParameterError(f"{f} values must be lists of numbers", field=f) from None
        for name, arr in (("values", g), ("std", s), ("coherence", c)):
            if arr is not None and arr.shape != w.shape:
                raise DimensionMismatchError(
                    f"{f} {name} has {arr.size} points but omega_rad_s has {w.size}", field=f
                )
        keys.append((str(ch["output"]), str(ch["input"])))
        resp.append(g)
        stds.append(s)
        cohs.append(c)

    def stack(rows: list[np.ndarray | None], name: str) -> np.ndarray | None:
        if all(r is None for r in rows):
            return None
        if any(r is None for r in rows):
            raise InvalidParameterError(f"{name} must be given for every channel or none", field=name)
        return np.array(rows, dtype=np.float64)

    level = body.get("_level", body.get("excitation_level"))
    return [FrequencyData(
        w, tuple(keys), np.array(resp, dtype=np.complex128), stack(stds, "std"), stack(cohs, "coherence"),
        None if level is None else float(level), validate_units(body.get("units")),
    )]


def read_measurement(
    data: bytes, filename: str | None = None, options: Mapping[str, Any] | None = None,
) -> list[FrequencyData]:
    """Read a measurement file of any supported format, detected from its content.

    The long CSV format above, the wide CSV, UFF dataset 58, MATLAB ``.mat`` and the
    JSON body; ``options`` are those of :class:`app.engine.io.options.ReadOptions`
    (``units``, ``channel_map``, ``quantity``, ``frequency_unit``, ...). See
    :func:`app.engine.io.detect.read_measurement`.
    """
    from app.engine.io.detect import read_measurement as read

    return read(data, filename, options)
