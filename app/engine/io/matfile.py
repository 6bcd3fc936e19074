"""MATLAB ``.mat`` files: measured FRFs in, models and discrete controllers out (scipy.io).

A measurement file holds

* ``f`` (Hz) or ``w`` (rad/s): the (F,) frequencies (any other variable named by the
  ``frequency_variable`` option, with its ``frequency_unit``);
* ``H``: (F, outputs, inputs) complex; MATLAB drops trailing singleton dimensions, so
  (F, outputs) is one input and a vector is one channel;
* optional ``inputs`` and ``outputs`` (cell arrays of names; default ``u1..``, ``y1..``)
  and ``coherence`` (the shape of ``H``).

MAT files of versions 4 to 7 are read by :func:`scipy.io.loadmat`; version 7.3 is an
HDF5 container scipy cannot read and is refused with the way out (``save -v7``).
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from app.engine.core.errors import DimensionMismatchError, InvalidParameterError, NonFiniteError
from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import StateSpace
from app.engine.io.options import (
    FREQUENCY_UNITS,
    ReadOptions,
    apply_channel_map,
    drop_zero,
    to_receptance,
)

#: The text a MATLAB 7.3 file's 128-byte header starts with.
V73_MARKER = b"MATLAB 7.3 MAT-file"
V5_MARKER = b"MATLAB 5.0 MAT-file"


class MatFileError(InvalidParameterError):
    """A ``.mat`` file or variable the reader refuses."""

    code = "InvalidMatFile"


def _load(data: bytes) -> dict[str, Any]:
    import scipy.io

    if data[:128].startswith(V73_MARKER) or data[512:520] == b"\x89HDF\r\n\x1a\n":
        raise MatFileError(
            "this is a MATLAB v7.3 (HDF5) file, which this server cannot read; save it with "
            "save('file.mat', ..., '-v7') in MATLAB", field="file")
    try:
        return dict(scipy.io.loadmat(io.BytesIO(data), squeeze_me=False, mat_dtype=False))
    except Exception as exc:  # scipy raises ValueError, TypeError or its own MatReadError
        raise MatFileError(f"the file is not a readable MATLAB file ({exc})", field="file") from None


def _names(raw: Any, count: int, default: str, var: str) -> list[str]:
    if raw is None:
        return [f"{default}{k + 1}" for k in range(count)]
    arr = np.asarray(raw)
    if arr.dtype.kind in "US":
        names = [str(s).strip() for s in arr.ravel()]
        if arr.ndim == 2 and arr.dtype.kind == "U" and arr.shape[0] == count and arr.shape[1] == 1:
            names = [str(s).strip() for s in arr[:, 0]]
    elif arr.dtype == object:
        names = []
        for cell in arr.ravel():
            c = np.asarray(cell)
            if c.dtype.kind not in "US" or c.size != 1:
                raise MatFileError(f"{var} must be a cell array of names (text)", field=var)
            names.append(str(c.ravel()[0]).strip())
    else:
        raise MatFileError(f"{var} must be a cell array of names, not {arr.dtype}", field=var)
    if len(names) != count:
        raise DimensionMismatchError(f"{var} has {len(names)} names but H has {count}", field=var)
    if any(not n for n in names) or len(set(names)) != len(names):
        raise MatFileError(f"{var} names must be non-empty and distinct; got {names}", field=var)
    return names


def _numeric(mat: Mapping[str, Any], var: str) -> np.ndarray:
    arr = np.asarray(mat[var])
    if arr.dtype.kind not in "fciu":
        raise MatFileError(f"{var} must be numeric, not {arr.dtype}", field=var)
    return arr


def read_mat(data: bytes, options: ReadOptions | Mapping[str, Any] | None = None) -> list[FrequencyData]:
    """Read ``f``/``w``, ``H`` and the optional names and coherence of a ``.mat`` file.

    Returns
    -------
    list of FrequencyData
        One set; ``H`` is taken in the declared units and converted from
        ``options.quantity`` (default displacement) to receptance.

    Raises
    ------
    MatFileError, DimensionMismatchError, NonFiniteError
        A v7.3 file, a missing or doubled frequency variable, a frequency variable of
        unknown unit, a missing ``H``, shapes that do not fit, NaN, non-increasing
        frequencies; ``field`` names the variable.
    """
    opts = ReadOptions.from_value(options)
    mat = {k: v for k, v in _load(data).items() if not k.startswith("__")}
    if opts.frequency_variable is not None:
        fvar = opts.frequency_variable
        if fvar not in mat:
            raise MatFileError(f"the file has no variable {fvar!r}; it has {sorted(mat)}", field="frequency_variable")
        if opts.frequency_unit is None and fvar not in ("f", "w"):
            raise MatFileError(f"give frequency_unit (Hz or rad/s) for the frequency variable {fvar!r}",
                               field="frequency_unit")
    else:
        present = [v for v in ("f", "w") if v in mat]
        if not present:
            raise MatFileError(f"the file needs a frequency variable f (Hz) or w (rad/s); it has {sorted(mat)}",
                               field="f")
        if len(present) == 2:
            raise MatFileError("the file has both f and w; name the one to use with frequency_variable",
                               field="frequency_variable")
        fvar = present[0]
    unit = opts.frequency_unit or ("Hz" if fvar == "f" else "rad/s")
    if "H" not in mat:
        raise MatFileError(f"the file needs the FRF variable H; it has {sorted(mat)}", field="H")
    f = _numeric(mat, fvar)
    if np.iscomplexobj(f) or f.ndim > 2 or (f.ndim == 2 and min(f.shape) != 1):
        raise MatFileError(f"{fvar} must be a real vector, got shape {f.shape}", field=fvar)
    f = f.astype(np.float64).ravel()
    if f.size == 0:
        raise MatFileError(f"{fvar} is empty", field=fvar)
    if not np.all(np.isfinite(f)):
        raise NonFiniteError(f"{fvar} holds NaN or infinite values", field=fvar)
    if np.any(np.diff(f) <= 0):
        k = int(np.flatnonzero(np.diff(f) <= 0)[0])
        raise MatFileError(f"{fvar} is not strictly increasing: {f[k + 1]:g} follows {f[k]:g}", field=fvar)
    n = f.size
    H = _numeric(mat, "H")
    if H.ndim == 2 and 1 in H.shape and H.size == n:
        H = H.reshape(n, 1, 1)
    elif H.ndim == 2:
        H = H[:, :, None]
    if H.ndim != 3 or H.shape[0] != n:
        raise DimensionMismatchError(
            f"H must be (frequencies, outputs, inputs) with {n} frequencies, got shape {np.asarray(mat['H']).shape}",
            field="H")
    if not np.all(np.isfinite(H)):
        bad = np.argwhere(~np.isfinite(H))[0]
        raise NonFiniteError(f"H is NaN or infinite at index ({', '.join(str(int(b) + 1) for b in bad)}) "
                             "(MATLAB's 1-based numbering)", field="H")
    p, m = H.shape[1], H.shape[2]
    outputs = _names(mat.get("outputs"), p, "y", "outputs")
    inputs = _names(mat.get("inputs"), m, "u", "inputs")
    coherence = None
    if "coherence" in mat:
        c = _numeric(mat, "coherence")
        if c.ndim == 2 and c.size == H.size:
            c = c.reshape(H.shape)
        if c.shape != H.shape:
            raise DimensionMismatchError(f"coherence is {c.shape} but H is {H.shape}", field="coherence")
        if np.iscomplexobj(c) or not np.all(np.isfinite(c)):
            raise MatFileError("coherence must be real and finite", field="coherence")
        coherence = c.astype(np.float64)
    w = f * FREQUENCY_UNITS[unit]
    keep = drop_zero(w, opts.drop_zero_frequency, fvar)
    w = w[keep]
    chans = [(outputs[i], inputs[j]) for i in range(p) for j in range(m)]
    resp = np.array([to_receptance(w, H[keep, i, j].astype(np.complex128), opts.quantity or "displacement")
                     for i in range(p) for j in range(m)])
    coh = None if coherence is None else np.array([coherence[keep, i, j] for i in range(p) for j in range(m)])
    fd = FrequencyData(w, tuple(chans), resp, None, coh, None, dict(opts.declared_units))
    return [apply_channel_map(fd, opts.channel_map)]


def _cell(names: Sequence[str]) -> np.ndarray:
    out = np.empty((len(names), 1), dtype=object)
    for k, n in enumerate(names):
        out[k, 0] = str(n)
    return out


def savemat_bytes(variables: Mapping[str, Any]) -> bytes:
    """``scipy.io.savemat`` (version 5 format, readable by MATLAB and Octave) into bytes."""
    import scipy.io

    buf = io.BytesIO()
    scipy.io.savemat(buf, dict(variables), format="5", long_field_names=True, do_compression=False, oned_as="column")
    return buf.getvalue()


def model_variables(sys: StateSpace, name: str = "") -> dict[str, Any]:
    """The variables of a model ``.mat``: A, B, C, D, inputs, outputs, states, units, name."""
    out: dict[str, Any] = {
        "A": np.asarray(sys.A), "B": np.asarray(sys.B), "C": np.asarray(sys.C), "D": np.asarray(sys.D),
        "inputs": _cell(sys.inputs), "outputs": _cell(sys.outputs),
        "units": {k: str(v) for k, v in sys.units.items()}, "name": str(name),
    }
    if sys.states is not None:
        out["states"] = _cell(sys.states)
    return out


def write_model_mat(sys: StateSpace, name: str = "") -> bytes:
    """A model as a ``.mat`` file (``ss(A, B, C, D)`` in MATLAB; names in ``inputs``/``outputs``)."""
    return savemat_bytes(model_variables(sys, name))
