"""Options of the measurement readers and the conversions every format shares.

A measured FRF may be a receptance (displacement over force), a mobility (velocity over
force) or an accelerance (acceleration over force). hilstab stores receptance, so

    G_receptance(j omega) = G_mobility / (j omega) = G_accelerance / (j omega)^2

(Ewins 2000, *Modal Testing*, section 1.3, table 1.1), in the declared length and force
units. Nothing is guessed: a file that does not say what it holds is read as the
``quantity`` the request names (receptance by default for formats without unit fields,
CSV and ``.mat``), and a UFF record without an ordinate unit is refused.

References
----------
Ewins, D. J. (2000), *Modal Testing: Theory, Practice and Application*, 2nd ed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from app.engine.core.errors import InvalidParameterError, UnknownChannelError
from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import ComplexArray, FloatArray, validate_units

#: The response quantities a measurement may hold, and the power of (j omega) that turns
#: a receptance into them.
QUANTITIES: dict[str, int] = {"displacement": 0, "velocity": 1, "acceleration": 2}
#: Frequency units of an abscissa or a frequency variable.
FREQUENCY_UNITS: dict[str, float] = {"Hz": 2.0 * math.pi, "rad/s": 1.0}
#: Formats a request may force instead of detection.
FORMATS = ("csv", "csv-wide", "uff58", "mat", "json")
#: Option keys, as the API form fields and the CLI flags name them.
OPTION_KEYS = ("units", "channel_map", "quantity", "frequency_unit", "frequency_variable", "format",
               "drop_zero_frequency")


@dataclass(frozen=True)
class ReadOptions:
    """How to read a measurement file.

    Attributes
    ----------
    units
        Declared units of the stored measurement ``{"length", "force", "time"}``, or
        None (SI, unless a JSON file declares its own); receptance is converted into
        them (files without unit fields are taken to be in them already).
    channel_map
        ``{"12:+1": "w", "2:+1": "y_t"}``: renames inputs and outputs after reading; every
        key must name a channel end the file has.
    quantity
        ``"displacement"`` (receptance), ``"velocity"`` (mobility) or ``"acceleration"``
        (accelerance), for formats that do not say; for UFF it must agree with the
        records' data type when given.
    frequency_unit
        ``"Hz"`` or ``"rad/s"`` of a ``.mat`` frequency variable (default: Hz for ``f``,
        rad/s for ``w``; required for any other ``frequency_variable``).
    frequency_variable
        The ``.mat`` variable holding the frequencies (default ``f`` or ``w``).
    format
        Force a format (``csv``, ``csv-wide``, ``uff58``, ``mat``, ``json``) instead of
        detecting it from the content.
    drop_zero_frequency
        Drop a leading 0 Hz line (FFT analysers write one; a receptance from an
        accelerance is undefined there). Refused without it.
    """

    units: dict[str, str] | None = None
    channel_map: dict[str, str] | None = None
    quantity: str | None = None
    frequency_unit: str | None = None
    frequency_variable: str | None = None
    format: str | None = None
    drop_zero_frequency: bool = False

    @classmethod
    def from_value(cls, value: ReadOptions | Mapping[str, Any] | None) -> ReadOptions:
        """Validate a mapping of options (``field`` names the option at fault)."""
        if value is None:
            return cls()
        if isinstance(value, ReadOptions):
            return value
        if not isinstance(value, Mapping):
            raise InvalidParameterError("options must be a mapping of option names to values", field="options")
        for key in value:
            if key not in OPTION_KEYS:
                raise InvalidParameterError(f"unknown option {key!r}; the options are {list(OPTION_KEYS)}", field=key)
        units = validate_units(value["units"]) if value.get("units") is not None else None
        cmap = value.get("channel_map")
        if cmap is not None:
            if not isinstance(cmap, Mapping) or not all(
                    isinstance(k, str) and isinstance(v, str) for k, v in cmap.items()):
                raise InvalidParameterError(
                    'channel_map must map file channel names to names, e.g. {"12:+1": "w"}', field="channel_map")
            for k, v in cmap.items():
                if not v.strip():
                    raise InvalidParameterError(f"channel_map gives {k!r} an empty name", field="channel_map")
            cmap = {str(k): str(v).strip() for k, v in cmap.items()}
        quantity = value.get("quantity")
        if quantity is not None and quantity not in QUANTITIES:
            raise InvalidParameterError(
                f"quantity must be one of {list(QUANTITIES)}, not {quantity!r}", field="quantity")
        funit = value.get("frequency_unit")
        if funit is not None and funit not in FREQUENCY_UNITS:
            raise InvalidParameterError(
                f"frequency_unit must be one of {list(FREQUENCY_UNITS)}, not {funit!r}", field="frequency_unit")
        fvar = value.get("frequency_variable")
        if fvar is not None and (not isinstance(fvar, str) or not fvar.strip()):
            raise InvalidParameterError("frequency_variable must be a variable name", field="frequency_variable")
        fmt = value.get("format")
        if fmt is not None and fmt not in FORMATS:
            raise InvalidParameterError(f"format must be one of {list(FORMATS)}, not {fmt!r}", field="format")
        drop = value.get("drop_zero_frequency", False)
        if not isinstance(drop, bool):
            raise InvalidParameterError("drop_zero_frequency must be true or false", field="drop_zero_frequency")
        return cls(units, cmap, quantity, funit, fvar, fmt, drop)

    @property
    def declared_units(self) -> dict[str, str]:
        """The units to store: the declared ones, SI for those not declared."""
        return validate_units(self.units)


def to_receptance(omega_rad_s: FloatArray, values: ComplexArray, quantity: str) -> ComplexArray:
    """Divide a mobility by (j omega), an accelerance by (j omega)^2; a receptance is returned unchanged.

    Parameters
    ----------
    omega_rad_s
        (F,) positive frequencies, rad/s.
    values
        (..., F) the measured ratio (length / time^k per force).
    quantity
        A key of :data:`QUANTITIES`.
    """
    power = QUANTITIES[quantity]
    if power == 0:
        return values
    return np.asarray(values / (1j * omega_rad_s) ** power, dtype=np.complex128)


def from_receptance(omega_rad_s: FloatArray, values: ComplexArray, quantity: str) -> ComplexArray:
    """Inverse of :func:`to_receptance`: receptance times (j omega)^k."""
    power = QUANTITIES[quantity]
    if power == 0:
        return values
    return np.asarray(values * (1j * omega_rad_s) ** power, dtype=np.complex128)


def drop_zero(omega_rad_s: FloatArray, drop: bool, where: str) -> np.ndarray:
    """Indices to keep: all, or all but a leading zero frequency when ``drop``.

    Raises
    ------
    InvalidParameterError
        A zero (or negative) frequency without ``drop_zero_frequency``, naming ``where``.
    """
    keep = np.arange(omega_rad_s.size)
    if omega_rad_s.size and omega_rad_s[0] == 0.0:
        if not drop:
            raise InvalidParameterError(
                f"{where} starts at 0 Hz; a receptance needs positive frequencies (send "
                "drop_zero_frequency=true to drop that line)", field=where)
        keep = keep[1:]
    return keep


def apply_channel_map(fd: FrequencyData, channel_map: Mapping[str, str] | None) -> FrequencyData:
    """Rename the inputs and outputs of ``fd`` (every key must be a name the data has)."""
    if not channel_map:
        return fd
    names = set(fd.inputs) | set(fd.outputs)
    for key in channel_map:
        if key not in names:
            raise UnknownChannelError(
                f"channel_map names {key!r}, which the file does not have; its channels are "
                f"outputs {list(fd.outputs)}, inputs {list(fd.inputs)}", field="channel_map")
    chans = tuple((channel_map.get(o, o), channel_map.get(i, i)) for o, i in fd.channels)
    if len(set(chans)) != len(chans):
        raise InvalidParameterError("channel_map gives two channels the same output/input pair", field="channel_map")
    return replace(fd, channels=chans)
