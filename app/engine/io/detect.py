"""Which format a measurement file is in, from its content, and the one reader entry point.

Detection looks at the bytes, not the name: a MAT-file header (``MATLAB 5.0 MAT-file``,
or 7.3), a UFF dataset delimiter (a line ``-1`` followed by a dataset number), a JSON
object, or CSV text whose header is the long format (``output``, ``input`` columns) or
the wide one (``<output>/<input>.real`` columns). The file name is used only where the
content cannot decide: a MAT version 4 file has no header, so a ``.mat`` name is needed.

Examples
--------
>>> from app.engine.io.detect import detect_format
>>> detect_format(b"omega_rad_s,output,input,real,imag\\n1,y,u,1,0\\n")
'csv'
>>> detect_format(b"f_hz,y/u.real,y/u.imag\\n1,1,0\\n")
'csv-wide'
"""

from __future__ import annotations

import csv
import io
import json
import re
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

from app.engine.core.errors import InvalidParameterError
from app.engine.core.fdata import FrequencyData, from_dict, parse_frf_csv
from app.engine.io.matfile import V5_MARKER, V73_MARKER, read_mat
from app.engine.io.options import QUANTITIES, ReadOptions, apply_channel_map, to_receptance
from app.engine.io.uff import read_uff58
from app.engine.io.widecsv import is_wide_header, parse_wide_csv

#: Keys of a stored measurement's GET answer that are not data.
_SUMMARY_KEYS = ("name", "description", "rig_id", "meta", "id", "outputs", "inputs", "points", "omega_min_rad_s",
                 "omega_max_rad_s", "n_levels", "excitation_levels", "created_at")
_UFF_START = re.compile(rb"\A\s*-1[ \t]*\r?\n[ \t]*\d+b?[ \t\r\n]")


def detect_format(data: bytes, filename: str | None = None) -> str:
    """``"uff58"``, ``"mat"``, ``"json"``, ``"csv"`` (long) or ``"csv-wide"``.

    Raises
    ------
    InvalidParameterError
        Content none of the readers recognises (``field="file"``).
    """
    head = data[:1024]
    if head.startswith(V5_MARKER[:10]) or head.startswith(V73_MARKER[:10]):
        return "mat"
    if _UFF_START.match(head):
        return "uff58"
    name = (filename or "").lower()
    if name.endswith(".mat"):
        return "mat"
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InvalidParameterError(
            "the file is neither text (CSV, JSON) nor a MAT or UFF file this server recognises", field="file"
        ) from None
    stripped = text.lstrip()
    if stripped.startswith("{"):
        return "json"
    try:
        header = [h.strip() for h in next(csv.reader(io.StringIO(stripped)))]
    except StopIteration:
        raise InvalidParameterError("the file is empty", field="file") from None
    if is_wide_header(header):
        return "csv-wide"
    return "csv"


def _convert(sets: list[FrequencyData], opts: ReadOptions) -> list[FrequencyData]:
    out = []
    for fd in sets:
        if opts.quantity not in (None, "displacement"):
            std = None if fd.std is None else fd.std / fd.omega_rad_s ** QUANTITIES[opts.quantity]
            fd = replace(fd, response=to_receptance(fd.omega_rad_s, fd.response, opts.quantity), std=std)
        out.append(apply_channel_map(fd, opts.channel_map))
    return out


def read_measurement(
    data: bytes, filename: str | None = None, options: ReadOptions | Mapping[str, Any] | None = None,
) -> list[FrequencyData]:
    """Read a measurement file in any supported format (detected from the content).

    Parameters
    ----------
    data
        The file's bytes.
    filename
        The file's name, used only where the content cannot decide (MAT v4).
    options
        :class:`ReadOptions` or its mapping: ``units``, ``channel_map``, ``quantity``,
        ``frequency_unit``, ``frequency_variable``, ``format``, ``drop_zero_frequency``.

    Returns
    -------
    list of FrequencyData
        One per excitation level (only the long CSV and JSON formats carry levels);
        receptance in the declared units, frequencies in rad/s.

    Raises
    ------
    EngineError
        The format's refusal, naming the field, column, variable or record.
    """
    opts = ReadOptions.from_value(options)
    fmt = opts.format or detect_format(data, filename)
    if fmt == "uff58":
        return read_uff58(data, opts)
    if fmt == "mat":
        return read_mat(data, opts)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InvalidParameterError(f"a {fmt} file must be UTF-8 text", field="file") from None
    if "\x00" in text:
        raise InvalidParameterError("text must not contain the NUL character (U+0000)", field="file")
    if fmt == "csv-wide":
        return parse_wide_csv(text, opts)
    if fmt == "json":
        try:
            body = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InvalidParameterError(f"the JSON file is not valid JSON ({exc.msg} at line {exc.lineno})",
                                        field="file") from None
        if not isinstance(body, Mapping):
            raise InvalidParameterError("a measurement JSON file holds an object with omega_rad_s and channels",
                                        field="file")
        # the upload body, or a saved GET /api/v1/measurements/{id} answer (summary keys, "levels": null)
        body = {k: v for k, v in body.items() if k not in _SUMMARY_KEYS}
        if body.get("levels", 0) is None:
            body.pop("levels")
        if opts.units is not None:
            body["units"] = dict(opts.units)
        return _convert(from_dict(body), opts)
    return _convert(parse_frf_csv(text, opts.declared_units), opts)
