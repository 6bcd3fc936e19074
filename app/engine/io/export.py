"""Models and measurements out, in the formats the rig engineers continue in.

* :func:`export_model`: ``mat`` (A, B, C, D, channel names and units for MATLAB's
  ``ss``), ``python-control`` (a ``.py`` file rebuilding the ``control.StateSpace``
  with its names; numbers written as Python's shortest round-trip text, so the
  rebuilt matrices are bit-identical), ``json`` (the ``POST /api/v1/models`` body);
* :func:`export_measurement`: ``uff58`` (dataset 58 records), ``csv`` (the long
  format the uploads read), ``csv-wide``.

Every export returns ``(content bytes, media type, file suffix)``.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from typing import Any

import numpy as np

from app.engine.core.errors import InvalidParameterError
from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import StateSpace
from app.engine.io.matfile import write_model_mat
from app.engine.io.uff import write_uff58
from app.engine.io.widecsv import write_wide_csv

MODEL_FORMATS: dict[str, tuple[str, str]] = {
    "mat": ("application/x-matlab-data", ".mat"),
    "python-control": ("text/x-python", ".py"),
    "json": ("application/json", ".json"),
}
MEASUREMENT_FORMATS: dict[str, tuple[str, str]] = {
    "uff58": ("application/octet-stream", ".uff"),
    "csv": ("text/csv", ".csv"),
    "csv-wide": ("text/csv", ".csv"),
}


def _matrix_literal(M: np.ndarray, indent: str = "    ") -> str:
    if M.size == 0:
        return f"np.zeros({M.shape!r})"
    rows = [indent + "[" + ", ".join(repr(float(v)) for v in row) + "]," for row in np.asarray(M)]
    return "np.array([\n" + "\n".join(rows) + "\n])"


def python_control_source(sys: StateSpace, name: str = "model", description: str = "") -> str:
    """Python source that rebuilds ``sys`` as ``control.StateSpace`` (variable ``sys``).

    The file imports numpy and control only. Running it (``python model.py``) prints
    the model; importing it gives ``sys``, ``units`` and the matrices. python-control
    allows no ``.`` in names: the system name has it replaced by ``_`` (the docstring
    keeps the stored name); a channel name with one is refused.

    Raises
    ------
    InvalidParameterError
        An input, output or state name containing ``.`` (``field="format"``).
    """
    for kind, names in (("input", sys.inputs), ("output", sys.outputs), ("state", sys.states or ())):
        for n in names:
            if "." in n:
                raise InvalidParameterError(
                    f"{kind} name {n!r} contains '.', which python-control does not allow in signal names; "
                    "rename it (or export mat or json)", field="format")
    # python-control refuses '.' in a system name too; the docstring keeps the name as stored
    control_name = name.replace(".", "_")
    doc = f"{name}: a continuous-time state-space model exported from hilstab."
    lines = [f'"""{_doc_text(doc)}', ""]
    if description:
        lines += [_doc_text(description), ""]
    lines += [
        f"Units: length {sys.units['length']}, force {sys.units['force']}, time {sys.units['time']}; "
        "rebuild with python-control >= 0.10.",
        '"""',
        "",
        "import control",
        "import numpy as np",
        "",
        f"A = {_matrix_literal(sys.A)}",
        f"B = {_matrix_literal(sys.B)}",
        f"C = {_matrix_literal(sys.C)}",
        f"D = {_matrix_literal(sys.D)}",
        f"inputs = {list(sys.inputs)!r}",
        f"outputs = {list(sys.outputs)!r}",
        f"states = {list(sys.states)!r}" if sys.states is not None else "states = None",
        f"units = {dict(sys.units)!r}",
        "",
        f"sys = control.ss(A, B, C, D, inputs=inputs, outputs=outputs, name={control_name!r}"
        + (", states=states)" if sys.states is not None else ")"),
        "",
        'if __name__ == "__main__":',
        "    print(sys)",
        "",
    ]
    return "\n".join(lines)


def _doc_text(text: str) -> str:
    return text.replace("\\", "\\\\").replace('"""', '\\"\\"\\"')


def export_model(sys: StateSpace, fmt: str, name: str = "model", description: str = "") -> tuple[bytes, str, str]:
    """A model as ``mat``, ``python-control`` or ``json``: (content, media type, suffix).

    Raises
    ------
    InvalidParameterError
        An unknown format (``field="format"``).
    """
    if fmt not in MODEL_FORMATS:
        raise InvalidParameterError(f"format must be one of {list(MODEL_FORMATS)}, not {fmt!r}", field="format")
    media, suffix = MODEL_FORMATS[fmt]
    if fmt == "mat":
        return write_model_mat(sys, name), media, suffix
    if fmt == "python-control":
        return python_control_source(sys, name, description).encode("utf-8"), media, suffix
    body: dict[str, Any] = {"name": name, **sys.to_dict()}
    if description:
        body["description"] = description
    return (json.dumps(body, indent=1, allow_nan=False) + "\n").encode("utf-8"), media, suffix


def write_long_csv(sets: Sequence[FrequencyData]) -> str:
    """The long CSV format of :func:`app.engine.core.fdata.parse_frf_csv` (shortest round-trip numbers)."""
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    first = sets[0]
    levels = len(sets) > 1 or first.excitation_level is not None
    head = ["omega_rad_s", "output", "input", "real", "imag"]
    if first.coherence is not None:
        head.append("coherence")
    if first.std is not None:
        head.append("std")
    if levels:
        head.append("excitation_level")
    w.writerow(head)
    for fd in sets:
        for k, (o, i) in enumerate(fd.channels):
            for j, om in enumerate(fd.omega_rad_s):
                g = complex(fd.response[k, j])
                row = [repr(float(om)), o, i, repr(g.real), repr(g.imag)]
                if first.coherence is not None:
                    row.append(repr(float(fd.coherence[k, j])) if fd.coherence is not None else "")
                if first.std is not None:
                    row.append(repr(float(fd.std[k, j])) if fd.std is not None else "")
                if levels:
                    row.append(repr(float(fd.excitation_level)) if fd.excitation_level is not None else "")
                w.writerow(row)
    return out.getvalue()


def export_measurement(sets: Sequence[FrequencyData], fmt: str) -> tuple[bytes, str, str]:
    """A measurement as ``uff58``, ``csv`` or ``csv-wide``: (content, media type, suffix).

    Raises
    ------
    InvalidParameterError
        An unknown format, or several excitation levels in a format that holds one
        (``uff58``, ``csv-wide``) (``field="format"``).
    """
    if fmt not in MEASUREMENT_FORMATS:
        raise InvalidParameterError(f"format must be one of {list(MEASUREMENT_FORMATS)}, not {fmt!r}",
                                    field="format")
    media, suffix = MEASUREMENT_FORMATS[fmt]
    if fmt == "csv":
        return write_long_csv(sets).encode("utf-8"), media, suffix
    if len(sets) > 1:
        raise InvalidParameterError(
            f"the measurement has {len(sets)} excitation levels; {fmt} holds one (export csv, which keeps them)",
            field="format")
    if fmt == "uff58":
        return write_uff58(sets[0]), media, suffix
    return write_wide_csv(sets[0]).encode("utf-8"), media, suffix
