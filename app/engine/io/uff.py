"""Universal File Format dataset 58 (function at nodal DOF): FRFs and coherence in and out.

A modal-test system writes one dataset 58 record per channel pair: the frequency
response function (function type 4) from a reference DOF (node and direction, the
excitation) to a response DOF, and optionally its coherence (function type 6). This
module reads such files with ``pyuff`` into one :class:`FrequencyData`:

* the channel names are the records' reference and response entity names
  (``ref_ent_name``, ``rsp_ent_name``) when set, else ``NODE:DIR`` (``12:+1``);
  ``channel_map`` renames them;
* the abscissa (specific data type 18, frequency) is in Hz unless its unit label says
  ``rad/s``, and is converted to rad/s;
* the ordinate is displacement, velocity or acceleration (specific data types 8, 11,
  12) over force (denominator type 13), in the units its labels name (``m``, ``mm/s``,
  ``m/s^2``, ``g`` over ``N``, ``kN``, ``lbf``...); it is converted to receptance in
  the declared units (:func:`app.engine.io.options.to_receptance`);
* coherence records (function type 6) are attached to the FRF of the same DOF pair.

Records of other datasets (151 header, 164 units, 15/2411 nodes, 82 trace lines...)
are ignored; a dataset 58 record of another function type is refused, as is any record
the conversion would have to guess about (the refusal catalogue in ``docs/files.md``).

References
----------
Structural Dynamics Research Corporation (SDRC), *I-DEAS Universal File Format*,
dataset 58 "Function at Nodal DOF" (records 6 to 11 define the function type, the DOFs,
the data types and the units labels).
"""

from __future__ import annotations

import os
import re
import tempfile
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from app.engine.core.errors import EngineError, InvalidParameterError, NonFiniteError
from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import FORCE_UNITS, LENGTH_UNITS
from app.engine.io.options import (
    FREQUENCY_UNITS,
    ReadOptions,
    apply_channel_map,
    drop_zero,
    to_receptance,
)

#: UFF 58 function types (record 6 field 1) this reader takes.
FUNCTION_FRF = 4
FUNCTION_COHERENCE = 6
FUNCTION_NAMES = {
    0: "general", 1: "time response", 2: "auto spectrum", 3: "cross spectrum", 4: "frequency response function",
    5: "transmissibility", 6: "coherence", 7: "auto correlation", 8: "cross correlation",
    9: "power spectral density", 10: "energy spectral density", 11: "probability density function",
    12: "spectrum", 18: "mode indicator function",
}
#: UFF specific data types (records 8 to 10, field 1).
SPEC_FREQUENCY = 18
SPEC_TIME = 17
SPEC_QUANTITY = {8: "displacement", 11: "velocity", 12: "acceleration"}
SPEC_FORCE = 13
SPEC_UNKNOWN = (0, 1)
#: Length units to metres (UFF labels), force units to newtons; inch and pound-force exact
#: by definition (NIST SP 811, appendix B).
LENGTH_TO_M: dict[str, float] = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "μm": 1e-6, "in": 0.0254}
FORCE_TO_N: dict[str, float] = {"N": 1.0, "kN": 1e3, "lbf": 4.4482216152605}
#: Standard gravity, m/s^2 (accelerometers are often calibrated in g).
STANDARD_GRAVITY = 9.80665
_NONE = ("", "NONE", "none")


class UffRecordError(InvalidParameterError):
    """A UFF record the reader refuses (wrong type, missing unit, different grid...)."""

    code = "InvalidRecord"


def _label(value: Any) -> str:
    text = str(value if value is not None else "").strip()
    return "" if text in _NONE else text


def parse_ordinate_unit(text: str) -> tuple[str, float, str | None] | None:
    """Parse a UFF ordinate label such as ``m/s^2``, ``mm/s``, ``g``, ``m/N`` or ``in/s/lbf``.

    Returns
    -------
    (quantity, factor, force) or None
        ``quantity`` of :data:`app.engine.io.options.QUANTITIES`, ``factor`` to SI (m,
        m/s, m/s^2), and the force unit when the label includes one (``"m/N"``).
    """
    t = text.strip().replace(" ", "").replace("**", "^").replace("²", "^2")
    t = re.sub(r"s2$", "s^2", t)
    t = re.sub(r"s2/", "s^2/", t)
    force: str | None = None
    for f in sorted(FORCE_TO_N, key=len, reverse=True):
        if t.endswith("/" + f):
            force, t = f, t[: -len(f) - 1]
            break
    if t == "g":
        return "acceleration", STANDARD_GRAVITY, force
    m = re.fullmatch(r"([^/]+)(/s(\^2)?)?", t)
    if m is None or m.group(1) not in LENGTH_TO_M:
        return None
    quantity = "displacement" if m.group(2) is None else ("acceleration" if m.group(3) else "velocity")
    return quantity, LENGTH_TO_M[m.group(1)], force


def _records(data: bytes) -> list[dict[str, Any]]:
    import pyuff

    fd, path = tempfile.mkstemp(suffix=".uff")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                uff = pyuff.UFF(path)
                types = list(uff.get_set_types())
                sets = uff.read_sets() if types else []
        except Exception as exc:  # pyuff raises bare Exception for malformed files
            raise InvalidParameterError(f"the file is not a readable UFF file ({exc})", field="file") from None
    finally:
        os.unlink(path)
    if isinstance(sets, dict):
        sets = [sets]
    if not sets:
        raise InvalidParameterError("the UFF file holds no datasets", field="file")
    return list(sets)


def _name(rec: Mapping[str, Any], which: str) -> str:
    ent = _label(rec.get(f"{which}_ent_name"))
    if ent:
        return ent
    return f"{int(rec.get(f'{which}_node', 0))}:{int(rec.get(f'{which}_dir', 0)):+d}"


def _abscissa(rec: Mapping[str, Any], where: str) -> np.ndarray:
    spec = int(rec.get("abscissa_spec_data_type", 0))
    unit = _label(rec.get("abscissa_axis_units_lab"))
    if spec == SPEC_TIME:
        raise UffRecordError(f"{where}: the abscissa is time (a time record), not frequency",
                             field=f"{where}.abscissa_spec_data_type")
    if spec not in (SPEC_FREQUENCY, *SPEC_UNKNOWN):
        raise UffRecordError(f"{where}: abscissa specific data type {spec} is not frequency (18)",
                             field=f"{where}.abscissa_spec_data_type")
    if unit and unit not in FREQUENCY_UNITS:
        raise UffRecordError(f"{where}: abscissa unit {unit!r} is neither Hz nor rad/s",
                             field=f"{where}.abscissa_axis_units_lab")
    if spec in SPEC_UNKNOWN and not unit:
        raise UffRecordError(f"{where}: the abscissa has neither data type 18 (frequency) nor a unit label; "
                             "it cannot be read as frequency", field=f"{where}.abscissa_spec_data_type")
    x = np.asarray(rec.get("x"), dtype=np.float64).ravel()
    if x.size == 0:
        raise UffRecordError(f"{where}: the record has no data points", field=f"{where}.x")
    if not np.all(np.isfinite(x)):
        raise NonFiniteError(f"{where}: the abscissa holds NaN or infinite values", field=f"{where}.x")
    if np.any(np.diff(x) <= 0):
        k = int(np.flatnonzero(np.diff(x) <= 0)[0])
        raise UffRecordError(f"{where}: the frequencies are not increasing ({x[k + 1]:g} follows {x[k]:g})",
                             field=f"{where}.x")
    if x[0] < 0:
        raise UffRecordError(f"{where}: negative frequency {x[0]:g}", field=f"{where}.x")
    return x * FREQUENCY_UNITS[unit or "Hz"]


def _ordinate_factor(rec: Mapping[str, Any], where: str, opts: ReadOptions) -> tuple[str, float]:
    """(quantity, factor) turning the record's ordinate into length/time^k per force in the declared units."""
    spec = int(rec.get("ordinate_spec_data_type", 0))
    den_spec = int(rec.get("orddenom_spec_data_type", 0))
    num_lab = _label(rec.get("ordinate_axis_units_lab"))
    den_lab = _label(rec.get("orddenom_axis_units_lab"))
    if spec not in SPEC_QUANTITY and spec not in SPEC_UNKNOWN:
        raise UffRecordError(
            f"{where}: ordinate specific data type {spec} is not displacement (8), velocity (11) or "
            "acceleration (12)", field=f"{where}.ordinate_spec_data_type")
    if den_spec not in (SPEC_FORCE, *SPEC_UNKNOWN):
        raise UffRecordError(f"{where}: the ordinate denominator data type {den_spec} is not force (13)",
                             field=f"{where}.orddenom_spec_data_type")
    if not num_lab:
        raise UffRecordError(
            f"{where}: the ordinate has no unit label (record 9 field 6); the FRF's scale cannot be known",
            field=f"{where}.ordinate_axis_units_lab")
    parsed = parse_ordinate_unit(num_lab)
    if parsed is None:
        raise UffRecordError(
            f"{where}: ordinate unit {num_lab!r} is not a length, velocity or acceleration unit this reader knows "
            f"({sorted(LENGTH_TO_M)}, per s or s^2, or g; over {sorted(FORCE_TO_N)})",
            field=f"{where}.ordinate_axis_units_lab")
    quantity, num_si, force = parsed
    if spec in SPEC_QUANTITY and SPEC_QUANTITY[spec] != quantity:
        raise UffRecordError(
            f"{where}: ordinate data type {spec} ({SPEC_QUANTITY[spec]}) disagrees with its unit {num_lab!r} "
            f"({quantity})", field=f"{where}.ordinate_axis_units_lab")
    if opts.quantity is not None and opts.quantity != quantity:
        raise UffRecordError(
            f"{where}: the record holds {quantity} over force but quantity={opts.quantity!r} was given",
            field="quantity")
    if force is None:
        if not den_lab:
            raise UffRecordError(
                f"{where}: the ordinate denominator has no force unit (record 10 field 6)",
                field=f"{where}.orddenom_axis_units_lab")
        if den_lab not in FORCE_TO_N:
            raise UffRecordError(f"{where}: denominator unit {den_lab!r} is not one of {sorted(FORCE_TO_N)}",
                                 field=f"{where}.orddenom_axis_units_lab")
        force = den_lab
    elif den_lab and den_lab != force:
        raise UffRecordError(f"{where}: the ordinate label {num_lab!r} and denominator {den_lab!r} disagree",
                             field=f"{where}.orddenom_axis_units_lab")
    length_m = LENGTH_UNITS[opts.declared_units["length"]]
    force_n = FORCE_UNITS[opts.declared_units["force"]]
    # value [num/force] -> SI [m s^-k / N] -> declared [L s^-k / F]
    return quantity, num_si / FORCE_TO_N[force] * force_n / length_m


def read_uff58(data: bytes, options: ReadOptions | Mapping[str, Any] | None = None) -> list[FrequencyData]:
    """Read the dataset 58 FRF and coherence records of a UFF file into one FrequencyData.

    Parameters
    ----------
    data
        The file's bytes (ASCII or binary ``58b`` records).
    options
        :class:`ReadOptions` (units, channel_map, quantity, drop_zero_frequency).

    Returns
    -------
    list of FrequencyData
        One set (UFF files carry no excitation level), receptance in ``options.units``,
        frequencies in rad/s.

    Raises
    ------
    UffRecordError, NonFiniteError, InvalidParameterError
        With ``field`` ``record[k].<field>`` (k counts the file's datasets from 1):
        no dataset 58, a function type other than FRF or coherence, a missing or
        unknown ordinate unit, a time abscissa, NaN, non-increasing or different
        frequency grids, a repeated channel, a coherence without its FRF.
    """
    opts = ReadOptions.from_value(options)
    sets = _records(data)
    frfs: dict[tuple[str, str], tuple[int, np.ndarray, np.ndarray]] = {}
    cohs: dict[tuple[str, str], tuple[int, np.ndarray, np.ndarray]] = {}
    types = []
    for k, rec in enumerate(sets, start=1):
        where = f"record[{k}]"
        rtype = int(rec.get("type", -1))
        types.append(rtype)
        if rtype != 58:
            continue
        ftype = int(rec.get("func_type", -1))
        if ftype not in (FUNCTION_FRF, FUNCTION_COHERENCE):
            raise UffRecordError(
                f"{where}: dataset 58 function type {ftype} ({FUNCTION_NAMES.get(ftype, 'unknown')}) is not a "
                "frequency response function (4) or coherence (6)", field=f"{where}.func_type")
        chan = (_name(rec, "rsp"), _name(rec, "ref"))
        w = _abscissa(rec, where)
        y = np.asarray(rec.get("data"))
        if y.shape != (w.size,) and y.size != w.size:
            raise UffRecordError(f"{where}: {y.size} ordinate values for {w.size} abscissa values",
                                 field=f"{where}.data")
        y = y.ravel()
        if not np.all(np.isfinite(y)):
            bad = int(np.flatnonzero(~np.isfinite(y))[0])
            raise NonFiniteError(f"{where}: the ordinate is NaN or infinite at point {bad + 1}",
                                 field=f"{where}.data")
        if ftype == FUNCTION_FRF:
            if not np.iscomplexobj(y):
                raise UffRecordError(
                    f"{where}: the FRF ordinate is real (ordinate data type {rec.get('ord_data_type')}); an FRF "
                    "needs complex values (type 5 or 6)", field=f"{where}.ord_data_type")
            if chan in frfs:
                raise UffRecordError(f"{where}: channel {chan[0]}/{chan[1]} repeats record[{frfs[chan][0]}]",
                                     field=f"{where}.rsp_node")
            quantity, factor = _ordinate_factor(rec, where, opts)
            keep = drop_zero(w, opts.drop_zero_frequency, f"{where}.x")
            w_k = w[keep]
            frfs[chan] = (k, w_k, to_receptance(w_k, y[keep].astype(np.complex128) * factor, quantity))
        else:
            if np.iscomplexobj(y):
                if np.any(y.imag != 0):
                    raise UffRecordError(f"{where}: a coherence must be real", field=f"{where}.data")
                y = y.real
            if chan in cohs:
                raise UffRecordError(f"{where}: coherence {chan[0]}/{chan[1]} repeats record[{cohs[chan][0]}]",
                                     field=f"{where}.rsp_node")
            keep = drop_zero(w, opts.drop_zero_frequency, f"{where}.x")
            cohs[chan] = (k, w[keep], np.asarray(y[keep], dtype=np.float64))
    if not frfs:
        found = sorted(set(types))
        raise UffRecordError(
            f"the UFF file has no dataset 58 frequency response records (datasets found: {found})", field="file")
    keys = list(frfs)
    grid = _shared_grid(frfs, cohs)
    coherence = None
    if cohs:
        missing = [f"{o}/{i}" for o, i in keys if (o, i) not in cohs]
        if missing:
            raise UffRecordError(
                f"coherence records are given for some channels but not for {missing}; give them for every "
                "FRF or for none", field=f"record[{frfs[keys[0]][0]}].rsp_node")
        coherence = np.array([cohs[c][2] for c in keys])
        if np.any(coherence < 0) or np.any(coherence > 1):
            k = next(cohs[c][0] for c in keys if np.any((cohs[c][2] < 0) | (cohs[c][2] > 1)))
            raise UffRecordError(f"record[{k}]: coherence values must lie in [0, 1]", field=f"record[{k}].data")
    try:
        fd = FrequencyData(grid, tuple(keys), np.array([frfs[c][2] for c in keys]), None, coherence, None,
                           dict(opts.declared_units))
    except EngineError as exc:
        raise UffRecordError(f"the UFF records do not form a measurement: {exc.detail}", field="file") from None
    return [apply_channel_map(fd, opts.channel_map)]


def _shared_grid(frfs: dict[tuple[str, str], tuple[int, np.ndarray, np.ndarray]],
                 cohs: dict[tuple[str, str], tuple[int, np.ndarray, np.ndarray]]) -> np.ndarray:
    """The one frequency grid every FRF and coherence record shares (each coherence with its FRF)."""
    keys = list(frfs)
    k0, grid, _ = frfs[keys[0]]
    # each record on its own grid: a coherence is checked by its grid, not its FRF's
    records = [(c, frfs[c]) for c in keys[1:]] + [(c, cohs[c]) for c in cohs]
    for chan, (k, w, _) in records:
        if w.shape != grid.shape or not np.allclose(w, grid, rtol=1e-12, atol=0.0):
            raise UffRecordError(
                f"record[{k}] ({chan[0]}/{chan[1]}) is on a different frequency grid ({w.size} points, "
                f"{w[0] / FREQUENCY_UNITS['Hz']:g} to {w[-1] / FREQUENCY_UNITS['Hz']:g} Hz) from record[{k0}] "
                f"({grid.size} points, {grid[0] / FREQUENCY_UNITS['Hz']:g} to "
                f"{grid[-1] / FREQUENCY_UNITS['Hz']:g} Hz); every channel must share one grid",
                field=f"record[{k}].x")
    for chan, (k, _, _) in cohs.items():
        if chan not in frfs:
            raise UffRecordError(f"record[{k}]: coherence of {chan[0]}/{chan[1]} has no FRF record",
                                 field=f"record[{k}].rsp_node")
    return grid


def write_uff58(fd: FrequencyData, *, binary: bool = True) -> bytes:
    """Write a measurement as dataset 58 records: one FRF (type 4) per channel, one coherence per channel.

    The abscissa is in Hz (omega / 2 pi), the ordinate displacement (data type 8) over
    force (13) labelled in the measurement's units; the output and input names become
    the response and reference entity names (at most 10 characters, the record's width)
    and the nodes count the distinct names from 1 (direction 0, scalar). Binary records
    (``58b``, double precision) keep every bit; ASCII records keep 12 digits.

    Raises
    ------
    InvalidParameterError
        A channel name longer than 10 characters or containing a space (``field="format"``),
        or a measurement with several excitation levels (one file per level).
    """
    import pyuff

    for o, i in fd.channels:
        for n in (o, i):
            if len(n) > 10 or " " in n:
                raise InvalidParameterError(
                    f"channel name {n!r} does not fit a UFF entity name (at most 10 characters, no spaces); "
                    "rename it or export CSV", field="format")
    outputs, inputs = list(fd.outputs), list(fd.inputs)
    f_hz = fd.omega_rad_s / FREQUENCY_UNITS["Hz"]
    length, force = fd.units["length"], fd.units["force"]
    sets = []
    for k, (o, i) in enumerate(fd.channels):
        common = dict(
            binary=int(binary), rsp_ent_name=o, rsp_node=outputs.index(o) + 1, rsp_dir=0,
            ref_ent_name=i, ref_node=inputs.index(i) + 1, ref_dir=0, x=f_hz,
            abscissa_spec_data_type=SPEC_FREQUENCY, abscissa_axis_units_lab="Hz",
            id1=f"hilstab {o}/{i}",
        )
        sets.append(pyuff.prepare_58(
            func_type=FUNCTION_FRF, data=np.asarray(fd.response[k], dtype=np.complex128),
            ordinate_spec_data_type=8, ordinate_axis_units_lab=length,
            orddenom_spec_data_type=SPEC_FORCE, orddenom_axis_units_lab=force, **common))
        if fd.coherence is not None:
            sets.append(pyuff.prepare_58(
                func_type=FUNCTION_COHERENCE, data=np.asarray(fd.coherence[k], dtype=np.float64),
                ordinate_spec_data_type=0, orddenom_spec_data_type=0, **common))
    return _write(sets)


def _write(sets: Sequence[dict[str, Any]]) -> bytes:
    import pyuff

    handle, path = tempfile.mkstemp(suffix=".uff")
    os.close(handle)
    os.unlink(path)  # pyuff appends to an existing file; start from none
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pyuff.UFF(path).write_sets(list(sets), "add", force_double=True)
        with open(path, "rb") as fh:
            return fh.read()
    finally:
        if os.path.exists(path):
            os.unlink(path)
