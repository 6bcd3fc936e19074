"""Units check of a model against a measurement, before any comparison (issue 13).

A model in mm/N compared with a CSV read as m/N differs from it by exactly 1000 on
every channel; a frequency axis in Hz read as rad/s puts every resonance 2 pi lower
than the model's. Neither is a physical effect, and a diagnosis that explains them as
gains, delays or modes is wrong in a way the user cannot see. This check looks for
the two signatures first:

* **a common factor near a power of 10^3.** For every shared channel ``k`` the real
  least-squares factor ``a_k = Re <G0_k, Gm_k> / ||G0_k||^2`` of the model's
  response ``G0`` (converted to the measurement's *declared* units) onto the
  measured ``Gm``; the whole set's factor ``a`` likewise. When ``a`` lies within a
  factor :data:`FACTOR_TOLERANCE` of ``10^(3 k)`` for some ``k != 0``, every channel's
  ``a_k`` agrees with ``a`` within the same tolerance, and the scaled model fits at
  least twice better (NRMSE) than the unscaled one, the units disagree by
  ``10^(3 k)``;
* **a frequency axis off by 2 pi.** The model evaluated at ``2 pi omega`` (Hz read as
  rad/s) and at ``omega / 2 pi`` (rad/s read as Hz), scaled by its own best factor:
  when one of them fits at least :data:`IMPROVEMENT` times better than the model on
  the declared axis and reaches an NRMSE below :data:`FREQUENCY_FIT_MAX`, the axis is
  in the other unit.

The likely units are then the units (among ``m, mm, um`` and ``N, kN``) for which the
declared conversion (:func:`app.engine.core.statespace.response_unit_factor`) would give
the factor found: the measurement's units first (preferring the model's own units, then
the fewest changed keys, length before force), else the model's.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.engine.core.fdata import FrequencyData
from app.engine.core.frequency import evaluator
from app.engine.core.statespace import (
    DEFAULT_UNITS,
    FORCE_UNITS,
    LENGTH_UNITS,
    ComplexArray,
    StateSpace,
    response_unit_factor,
)
from app.engine.identification.fitmetrics import shared_channels

#: A factor within this ratio of 10^(3 k) is "near" it (a physical gain error is far smaller).
FACTOR_TOLERANCE = 2.0
#: The corrected comparison must fit at least this many times better (NRMSE).
IMPROVEMENT = 2.0
#: A corrected frequency axis must fit to at least this NRMSE to be believed.
FREQUENCY_FIT_MAX = 0.5
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class UnitsCheck:
    """The outcome of :func:`units_check`; :meth:`to_dict` is the report's ``units_check``.

    Attributes
    ----------
    consistent
        False when the data look like the model in other units.
    factor
        Measured / model response on every channel (1.0 when consistent within the
        tolerance: then the fitted ratio is in ``fitted_factor``).
    frequency_factor
        True frequency / declared frequency of the measurement axis (``2 pi``: Hz read as
        rad/s; ``1 / (2 pi)``: rad/s read as Hz; 1.0 otherwise).
    likely_measurement_units, likely_model_units
        The units that would make them agree (only the keys that change), or None.
    """

    consistent: bool
    factor: float
    frequency_factor: float
    fitted_factor: float
    model_units: dict[str, str]
    measurement_units: dict[str, str]
    likely_measurement_units: dict[str, str] | None
    likely_model_units: dict[str, str] | None
    alternatives: list[dict[str, str]]
    nrmse_as_declared: float
    nrmse_corrected: float
    message: str
    fix: str | None = None
    reference: str | None = "model"
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "consistent": self.consistent, "factor": self.factor, "frequency_factor": self.frequency_factor,
            "fitted_factor": self.fitted_factor, "model_units": dict(self.model_units),
            "measurement_units": dict(self.measurement_units),
            "likely_measurement_units": None if self.likely_measurement_units is None
            else dict(self.likely_measurement_units),
            "likely_model_units": None if self.likely_model_units is None else dict(self.likely_model_units),
            "alternatives": [dict(a) for a in self.alternatives],
            "nrmse_as_declared": _finite(self.nrmse_as_declared), "nrmse_corrected": _finite(self.nrmse_corrected),
            "message": self.message, "fix": self.fix, "reference": self.reference,
        }


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _stacks(model: StateSpace, fds: Sequence[FrequencyData],
            scales: Sequence[float]) -> tuple[ComplexArray, list[ComplexArray]]:
    """Measured responses (K, F) of every shared channel of every level, and the model's (in the
    measurement's declared units) at ``scale * omega`` for each scale; one decomposition of the model."""
    idx_all = [shared_channels(model, fd) for fd in fds]
    chans = [fd.channels[k] for fd, idx in zip(fds, idx_all, strict=True) for k in idx]
    outs = list(dict.fromkeys(o for o, _ in chans))
    ins = list(dict.fromkeys(i for _, i in chans))
    ev = evaluator(model.select(outs, ins))
    gm = [fd.response[idx] for fd, idx in zip(fds, idx_all, strict=True) if idx]
    g0: list[ComplexArray] = []
    for c in scales:
        rows = []
        for fd, idx in zip(fds, idx_all, strict=True):
            if not idx:
                continue
            g = ev.at(fd.omega_rad_s * c) * response_unit_factor(model.units, fd.units)
            rows += [g[outs.index(fd.channels[k][0]), ins.index(fd.channels[k][1]), :] for k in idx]
        g0.append(np.array(rows))
    return np.concatenate(gm), g0


def _ls_factor(gm: ComplexArray, g0: ComplexArray) -> float:
    den = float(np.sum(np.abs(g0) ** 2))
    return float(np.real(np.sum(np.conj(g0) * gm)) / den) if den > 0 else float("nan")


def _nrmse(gm: ComplexArray, g: ComplexArray) -> float:
    den = float(np.linalg.norm(gm))
    return float(np.linalg.norm(gm - g) / den) if den > 0 else float("nan")


def _near_power(a: float) -> int:
    """k with ``a`` within FACTOR_TOLERANCE of 10^(3k), else 0."""
    if not math.isfinite(a) or a <= 0:
        return 0
    k = round(math.log10(a) / 3.0)
    return int(k) if abs(math.log10(a) - 3 * k) < math.log10(FACTOR_TOLERANCE) else 0


def _unit_candidates(declared: Mapping[str, str], factor: float, prefer: Mapping[str, str],
                     as_model: bool, other: Mapping[str, str]) -> list[dict[str, str]]:
    """Unit sets (changed keys only) that would turn the declared conversion into ``factor``."""
    out = []
    for length, force in itertools.product(LENGTH_UNITS, FORCE_UNITS):
        cand = {**declared, "length": length, "force": force}
        if as_model:  # the model is in `cand`, not in `declared`: G0 grows by f(cand, meas) / f(declared, meas)
            f = response_unit_factor(cand, other) / response_unit_factor(declared, other)
        else:  # the measurement is in `cand`: its numbers are f(declared, cand) times the declared ones
            f = response_unit_factor(declared, cand)
        if abs(math.log10(f) - math.log10(factor)) < 1e-9:
            changed = {k: v for k, v in cand.items() if declared.get(k) != v}
            if changed:
                out.append(changed)

    def rank(c: dict[str, str]) -> tuple[int, int, int]:
        return (0 if all(prefer.get(k) == v for k, v in c.items()) else 1, len(c), 0 if "length" in c else 1)

    return sorted(out, key=rank)


def units_check(model: StateSpace, fds: FrequencyData | Sequence[FrequencyData]) -> UnitsCheck:
    """Whether ``model`` and the measurement ``fds`` agree in units (see the module docstring).

    Parameters
    ----------
    model
        The model, in its declared units (``model.units``).
    fds
        The measurement (one FrequencyData per excitation level), in its declared units.

    Returns
    -------
    UnitsCheck
        ``consistent=True`` also when the model and the data share no channel (nothing to check).
    """
    sets = [fds] if isinstance(fds, FrequencyData) else list(fds)
    mu, du = dict(model.units), dict(sets[0].units) if sets else {}
    if not sets or not any(shared_channels(model, fd) for fd in sets):
        return UnitsCheck(True, 1.0, 1.0, float("nan"), mu, du, None, None, [], float("nan"), float("nan"),
                          "no shared channel: nothing to compare", reference=None)
    gm, (g1, g_hz, g_rad) = _stacks(model, sets, (1.0, TWO_PI, 1.0 / TWO_PI))
    by_scale = {1.0: g1, TWO_PI: g_hz, 1.0 / TWO_PI: g_rad}
    e_declared = _nrmse(gm, g1)
    a1 = _ls_factor(gm, g1)
    e1 = _nrmse(gm, a1 * g1)
    # frequency axis: the model on 2 pi omega (Hz read as rad/s) or omega / 2 pi
    best_c, best_a, best_e = 1.0, a1, e1
    for c in (TWO_PI, 1.0 / TWO_PI):
        g_c = by_scale[c]
        a_c = _ls_factor(gm, g_c)
        e_c = _nrmse(gm, a_c * g_c)
        if a_c > 0 and e_c < FREQUENCY_FIT_MAX and e_c * IMPROVEMENT < min(e1, e_declared) and e_c < best_e:
            best_c, best_a, best_e = c, a_c, e_c
    g_best = by_scale[best_c]
    k = _near_power(best_a)
    per_channel_ok = True
    if k != 0:
        for r in range(gm.shape[0]):
            ak = _ls_factor(gm[r], g_best[r])
            if not (ak > 0 and abs(math.log10(ak / best_a)) < math.log10(FACTOR_TOLERANCE)):
                per_channel_ok = False
    factor = 10.0 ** (3 * k) if per_channel_ok else 1.0
    e_scaled = _nrmse(gm, best_a * g_best)
    if factor != 1.0 and best_c == 1.0 and not e_scaled * IMPROVEMENT < e_declared:
        factor = 1.0
    if factor == 1.0 and best_c == 1.0:
        return UnitsCheck(True, 1.0, 1.0, a1, mu, du, None, None, [], e_declared, e_declared,
                          f"units consistent: the model ({_fmt(mu)}) and the measurement ({_fmt(du)}) agree "
                          f"within the tolerance (fitted common factor {a1:.4g})")
    return _mismatch(mu, du, factor, best_c, best_a, e_declared, e_scaled if factor != 1.0 else best_e)


def _fmt(u: Mapping[str, str]) -> str:
    return f"{u.get('length', 'm')}/{u.get('force', 'N')}"


def _mismatch(mu: dict[str, str], du: dict[str, str], factor: float, c: float, a: float,
              e_declared: float, e_corrected: float) -> UnitsCheck:
    parts, fixes = [], []
    likely_meas: dict[str, str] | None = None
    likely_model: dict[str, str] | None = None
    alternatives: list[dict[str, str]] = []
    if factor != 1.0:
        meas = _unit_candidates(du, factor, mu, False, mu)
        if meas:
            likely_meas, alternatives = meas[0], meas[1:]
            alt = "".join(f", or {json.dumps(x)}" for x in alternatives)
            parts.append(f"the measurement reads {factor:g} times the model on every channel: it is likely in "
                         f"{json.dumps(likely_meas)}{alt}, not the declared {_fmt(du)}")
            kept = {k: v for k, v in du.items() if DEFAULT_UNITS.get(k) != v}
            fixes.append(f"--units '{json.dumps({**kept, **likely_meas})}'")
        else:
            model = _unit_candidates(mu, factor, du, True, du)
            if model:
                likely_model, alternatives = model[0], model[1:]
                parts.append(f"the measurement reads {factor:g} times the model on every channel: the model's "
                             f"matrices are likely in {json.dumps(likely_model)}, not its declared {_fmt(mu)}")
                fixes.append(f"store the model with \"units\": {json.dumps({**mu, **likely_model})}")
            else:
                parts.append(f"the measurement reads {factor:g} times the model on every channel")
    if c != 1.0:
        if c > 1.0:
            parts.append("the frequency axis looks like Hz read as rad/s: the model's resonances sit 2 pi "
                         "times higher than the measured ones")
            fixes.append("give the frequencies in rad/s (Hz times 2 pi), or as an f_Hz column of a wide CSV")
        else:
            parts.append("the frequency axis looks like rad/s read as Hz: the model's resonances sit 2 pi "
                         "times lower than the measured ones")
            fixes.append("give the frequencies in rad/s as omega_rad_s (not Hz)")
    message = ("units mismatch: " + "; ".join(parts)
               + f" (NRMSE {e_declared:.3g} as declared, {e_corrected:.3g} corrected). Fix: " + "; ".join(fixes))
    return UnitsCheck(False, factor, c, a, mu, du, likely_meas, likely_model, alternatives, e_declared,
                      e_corrected, message, fix="; ".join(fixes))


def identified_units_check(units: Mapping[str, str]) -> dict[str, Any]:
    """The ``units_check`` of an identification without a reference model: the model is fitted in the
    measurement's declared units and states them (nothing else to compare against)."""
    u = dict(units)
    return {
        "consistent": True, "factor": 1.0, "frequency_factor": 1.0, "fitted_factor": None,
        "model_units": u, "measurement_units": u, "likely_measurement_units": None, "likely_model_units": None,
        "alternatives": [], "nrmse_as_declared": None, "nrmse_corrected": None,
        "message": f"the model is fitted in the measurement's declared units ({_fmt(u)}, time in s) and states "
                   "them; no reference model to check them against (give one to compare)",
        "fix": None, "reference": None,
    }
