"""Wide CSV: one row per frequency, one column pair per channel.

Header: ``omega_rad_s`` (or ``f_hz``), then for each channel ``<output>/<input>.real``
and ``<output>/<input>.imag`` (or ``.mag`` and ``.phase_deg``), optionally
``<output>/<input>.coherence`` and ``<output>/<input>.std``. Example::

    f_hz,y_t/w.real,y_t/w.imag,y_t/w.coherence
    10,1.2e-4,-3.0e-6,0.98

Values are in the declared units (CSV carries none), converted from
``options.quantity`` to receptance.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from app.engine.core.errors import InvalidParameterError, NonFiniteError
from app.engine.core.fdata import FrequencyData
from app.engine.io.options import (
    FREQUENCY_UNITS,
    ReadOptions,
    apply_channel_map,
    drop_zero,
    to_receptance,
)

FREQUENCY_COLUMNS = {"omega_rad_s": 1.0, "f_hz": FREQUENCY_UNITS["Hz"]}
PARTS = ("real", "imag", "mag", "phase_deg", "coherence", "std")


def is_wide_header(header: list[str]) -> bool:
    """True for a header with a frequency column and ``<output>/<input>.<part>`` columns."""
    return (any(h in FREQUENCY_COLUMNS for h in header)
            and any("/" in h and h.rsplit(".", 1)[-1] in PARTS for h in header))


def parse_wide_csv(text: str, options: ReadOptions | Mapping[str, Any] | None = None) -> list[FrequencyData]:
    """Read the wide CSV format into one FrequencyData.

    Raises
    ------
    InvalidParameterError, NonFiniteError
        No or two frequency columns, a column that is not ``<output>/<input>.<part>``,
        a channel without both parts, text or NaN in a cell (line and column named), a
        non-increasing or non-positive frequency.
    """
    opts = ReadOptions.from_value(options)
    rows = list(csv.reader(io.StringIO(text.lstrip("\ufeff"))))
    rows = [r for r in rows if r and any(c.strip() for c in r)]
    if not rows:
        raise InvalidParameterError("the CSV is empty", field="file")
    header = [h.strip() for h in rows[0]]
    if len(set(header)) != len(header):
        raise InvalidParameterError(f"duplicate column in header {header}", field="file")
    fcols = [h for h in header if h in FREQUENCY_COLUMNS]
    if len(fcols) != 1:
        raise InvalidParameterError(
            f"the wide CSV needs exactly one frequency column, omega_rad_s or f_hz; header has {fcols or 'none'}",
            field="omega_rad_s")
    fcol = fcols[0]
    channels = _channel_columns(header, fcol)
    n = len(rows) - 1
    if n == 0:
        raise InvalidParameterError("the CSV has a header but no data rows", field="file")
    values = np.empty((n, len(header)))
    for r, row in enumerate(rows[1:]):
        line = r + 2
        if len(row) != len(header):
            raise InvalidParameterError(f"line {line}: {len(row)} fields but the header has {len(header)}",
                                        field="file")
        for k, cell in enumerate(row):
            try:
                v = float(cell)
            except ValueError:
                raise InvalidParameterError(f"line {line}: column {header[k]!r} holds {cell.strip()!r}, not a number",
                                            field=header[k]) from None
            if not math.isfinite(v):
                raise NonFiniteError(f"line {line}: column {header[k]!r} is {cell.strip()!r}; values must be finite",
                                     field=header[k])
            values[r, k] = v
    f = values[:, header.index(fcol)]
    if np.any(np.diff(f) <= 0):
        k = int(np.flatnonzero(np.diff(f) <= 0)[0])
        raise InvalidParameterError(
            f"line {k + 3}: the frequency {f[k + 1]:g} does not increase on {f[k]:g}; one row per frequency, "
            "strictly increasing", field=fcol)
    if f[0] < 0:
        raise InvalidParameterError(f"frequencies must be positive; found {f[0]:g}", field=fcol)
    w = f * FREQUENCY_COLUMNS[fcol]
    keep = drop_zero(w, opts.drop_zero_frequency, fcol)
    w = w[keep]
    keys, resp, cohs, stds = [], [], [], []
    for (o, i), parts in channels.items():
        if "real" in parts:
            g = values[keep, parts["real"]] + 1j * values[keep, parts["imag"]]
        else:
            mag = values[keep, parts["mag"]]
            if np.any(mag < 0):
                raise InvalidParameterError(f"column {o}/{i}.mag must be >= 0", field=f"{o}/{i}.mag")
            g = mag * np.exp(1j * np.radians(values[keep, parts["phase_deg"]]))
        keys.append((o, i))
        resp.append(to_receptance(w, np.asarray(g, dtype=np.complex128), opts.quantity or "displacement"))
        cohs.append(values[keep, parts["coherence"]] if "coherence" in parts else None)
        stds.append(values[keep, parts["std"]] if "std" in parts else None)

    def stack(cols: list[Any], part: str) -> np.ndarray | None:
        if all(c is None for c in cols):
            return None
        if any(c is None for c in cols):
            lacking = [f"{o}/{i}" for (o, i), c in zip(keys, cols, strict=True) if c is None]
            raise InvalidParameterError(f"column .{part} is given for some channels but not for {lacking}",
                                        field=f"{lacking[0]}.{part}")
        return np.array(cols)

    std = stack(stds, "std")
    if std is not None and opts.quantity not in (None, "displacement"):
        std = std / np.abs(1j * w) ** {"velocity": 1, "acceleration": 2}[opts.quantity]
    fd = FrequencyData(w, tuple(keys), np.array(resp), std, stack(cohs, "coherence"), None, dict(opts.declared_units))
    return [apply_channel_map(fd, opts.channel_map)]


def _channel_columns(header: list[str], fcol: str) -> dict[tuple[str, str], dict[str, int]]:
    """The column index of each part of each (output, input) channel; every channel has real/imag
    or mag/phase_deg (not both)."""
    channels: dict[tuple[str, str], dict[str, int]] = {}
    for k, h in enumerate(header):
        if h == fcol:
            continue
        name, dot, part = h.rpartition(".")
        out, slash, inp = name.partition("/")
        if not dot or part not in PARTS or not slash or not out.strip() or not inp.strip() or "/" in inp:
            raise InvalidParameterError(
                f"column {h!r} is not <output>/<input>.<part> with part one of {list(PARTS)}", field=h)
        channels.setdefault((out.strip(), inp.strip()), {})[part] = k
    if not channels:
        raise InvalidParameterError("the wide CSV has no channel columns", field="file")
    for (o, i), parts in channels.items():
        rect, polar = {"real", "imag"} & parts.keys(), {"mag", "phase_deg"} & parts.keys()
        if rect and polar:
            raise InvalidParameterError(f"channel {o}/{i} has both real/imag and mag/phase_deg columns",
                                        field=f"{o}/{i}.real")
        need = ("real", "imag") if rect or not polar else ("mag", "phase_deg")
        for p in need:
            if p not in parts:
                raise InvalidParameterError(f"channel {o}/{i} lacks the column {o}/{i}.{p}", field=f"{o}/{i}.{p}")
    return channels


def write_wide_csv(fd: FrequencyData) -> str:
    """The measurement in the wide format (``omega_rad_s``, ``.real``/``.imag``, ``.coherence``, ``.std``);
    numbers as Python's shortest round-trip text, so reading it back is exact."""
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    head = ["omega_rad_s"]
    for o, i in fd.channels:
        head += [f"{o}/{i}.real", f"{o}/{i}.imag"]
        if fd.coherence is not None:
            head.append(f"{o}/{i}.coherence")
        if fd.std is not None:
            head.append(f"{o}/{i}.std")
    w.writerow(head)
    for j, om in enumerate(fd.omega_rad_s):
        row = [repr(float(om))]
        for k in range(len(fd.channels)):
            g = complex(fd.response[k, j])
            row += [repr(g.real), repr(g.imag)]
            if fd.coherence is not None:
                row.append(repr(float(fd.coherence[k, j])))
            if fd.std is not None:
                row.append(repr(float(fd.std[k, j])))
        w.writerow(row)
    return out.getvalue()
