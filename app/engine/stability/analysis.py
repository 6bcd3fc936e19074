"""The stability answers of the API and the CLI, assembled once from the engine's parts.

``POST /models/{id}/stability`` and ``hilstab lobes`` give :func:`stability_analysis`,
``/models/{id}/root-locus`` and ``hilstab root-locus`` :func:`model_root_locus_analysis`,
``/rigs/{id}/root-locus`` and ``hilstab rig root-locus`` :func:`rig_root_locus_analysis`,
``/rigs/{id}/pd-optimum`` and ``hilstab rig pd-optimum`` :func:`pd_optimum_analysis`. Each
takes plain parameters (the request's fields) and returns the answer's JSON-ready dict;
the service adds where it is stored, the CLI prints it.

Units: a model's numbers are in its own units; cutting coefficients arrive in N/mm^2 and
are converted to the model's (or measurement's) force per length squared, so b_max is in
its force per length (``b_max_unit``) and depths in its length unit. A rig is SI.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from app.engine.core import modes
from app.engine.core.errors import UnknownChannelError
from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import ComplexArray, StateSpace
from app.engine.stability.bmax import b_max, cutting_coefficient_to_model_units
from app.engine.stability.lobes import turning_lobes
from app.engine.stability.milling import MillingSetup, milling_lobes, milling_lobes_frf
from app.engine.stability.pdopt import kd_range, pd_optimum
from app.engine.stability.rootlocus import affine_root_locus, label_branches, model_root_locus

#: Gains of a root locus checked against a direct eigenvalue solve.
CHECK_GAINS = 10

#: Lowest K_D of the rig root locus by default: no derivative action (N s/m).
RIG_LOCUS_KD_MIN = 0.0

Channel = tuple[str, str]


@dataclass(frozen=True)
class MillingSpec:
    """The milling part of a stability request (zero-order approximation, Altintas and Budak 1995).

    Attributes
    ----------
    teeth, K_t_N_per_mm2, K_r, radial_immersion, mode
        The cutter and engagement; K_t in N/mm^2 (converted to the data's units by :meth:`setup`).
    x_channel, y_channel
        (output, input) of the feed and normal directions; ``x_channel`` None takes the
        turning channel, ``y_channel`` None a rigid normal direction.
    measurement_id
        Reported in the answer when the FRFs come from a stored measurement.
    """

    teeth: int
    K_t_N_per_mm2: float
    K_r: float = 0.3
    radial_immersion: float = 1.0
    mode: Literal["up", "down"] = "down"
    x_channel: Channel | None = None
    y_channel: Channel | None = None
    measurement_id: int | None = None

    def setup(self, units: dict[str, str]) -> MillingSetup:
        """The engine's set-up with K_t in the force per length squared of ``units``."""
        return MillingSetup(self.teeth, cutting_coefficient_to_model_units(self.K_t_N_per_mm2, units), self.K_r,
                            self.radial_immersion, self.mode)

    def setup_dict(self, setup: MillingSetup, x: Channel) -> dict[str, Any]:
        out = {**setup.to_dict(), "K_t_N_per_mm2": self.K_t_N_per_mm2, "x_channel": list(x),
               "y_channel": None if self.y_channel is None else list(self.y_channel)}
        if self.measurement_id is not None:
            out["measurement_id"] = self.measurement_id
        return out


def _measured_column(fd: FrequencyData, channel: Channel, required: bool) -> ComplexArray | None:
    if channel not in fd.channels:
        if required:
            raise UnknownChannelError(f"channel {channel[0]}/{channel[1]} is not in the measurement; it has "
                                      f"{[f'{a}/{b}' for a, b in fd.channels]}", field="milling.x_channel")
        return None
    return fd.response[fd.channel_index(*channel)]


def _milling(sys: StateSpace, spec: MillingSpec, turning: Channel, measured: FrequencyData | None,
             speeds: tuple[float, float] | None, lobes: int | None, points: int) -> dict[str, Any]:
    """Zero-order milling lobes from the model's channels or, with ``measured``, from measured FRFs."""
    x = spec.x_channel or turning
    y = spec.y_channel
    method = "zero-order approximation (Altintas and Budak 1995)"
    if measured is None:
        setup = spec.setup(sys.units)
        diagram = milling_lobes(sys, setup, x, y, speeds, lobes, points)
    else:
        # the x, y and, when measured, cross terms of the measurement's first level, in its units
        setup = spec.setup(measured.units)
        gxx = _measured_column(measured, x, True)
        gyy = _measured_column(measured, y, True) if y is not None else None
        gxy = _measured_column(measured, (x[0], y[1]), False) if y is not None else None
        gyx = _measured_column(measured, (y[0], x[1]), False) if y is not None else None
        diagram = milling_lobes_frf(measured.omega_rad_s, setup, gxx, gyy, gxy, gyx, speeds, lobes, points,
                                    measured.units.get("length", "m"))
        method += ", measured FRFs"
    return {**diagram.to_dict(), "setup": spec.setup_dict(setup, x), "method": method}


def stability_analysis(
    sys: StateSpace,
    output: str = "y_t",
    input: str = "w",
    cutting_coefficient_N_per_mm2: float | None = None,
    teeth: int | None = None,
    lobes: int | None = None,
    spindle_speed_rpm: Sequence[float] | None = None,
    envelope_points: int = 500,
    milling: MillingSpec | None = None,
    measured: FrequencyData | None = None,
) -> dict[str, Any]:
    """b_max, turning lobes and (optionally) milling lobes of one channel (section 5.3).

    Parameters
    ----------
    sys
        A stable model; ``output``/``input`` the cutting channel (displacement per force).
    cutting_coefficient_N_per_mm2
        K_f in N/mm^2; gives ``depth_limit`` and lobes in length units.
    teeth, lobes, spindle_speed_rpm, envelope_points
        The lobe diagram (see :func:`app.engine.stability.lobes.lobes_from_mu`).
    milling
        Also compute zero-order milling lobes.
    measured
        Take the milling directions' FRFs from this measurement instead of the model.
    """
    kf = (None if cutting_coefficient_N_per_mm2 is None
          else cutting_coefficient_to_model_units(cutting_coefficient_N_per_mm2, sys.units))
    bm = b_max(sys, output, input, kf)
    speeds = None if spindle_speed_rpm is None else (spindle_speed_rpm[0], spindle_speed_rpm[1])
    lob = turning_lobes(sys, output, input, kf, teeth or 1, speeds, lobes, envelope_points).to_dict()
    out: dict[str, Any] = {
        **bm.to_dict(),
        "cutting_coefficient_N_per_mm2": cutting_coefficient_N_per_mm2,
        **{k: lob[k] for k in ("lobes", "envelope", "asymptote", "b_lim_unit", "teeth")},
        "milling": None,
    }
    if milling is not None:
        out["milling"] = _milling(sys, milling, (output, input), measured, speeds, lobes, envelope_points)
    return out


def model_root_locus_analysis(
    sys: StateSpace, input: str, output: str, gain_min: float = 0.0, gain_max: float = 1.0, points: int = 200,
    radius_rad_s: float | None = None,
) -> dict[str, Any]:
    """Root locus of u = -k y on one channel of a model, checked against direct eigenvalues."""
    locus = model_root_locus(sys, input, output, gain_min, gain_max, points, radius_rad_s, check_gains=CHECK_GAINS)
    named = _model_locus_names(sys, input, output, float(locus.gains[0]))
    locus = dataclasses.replace(locus, mode_names=modes.locus_names(locus.poles[0], named))
    return {**locus.to_dict(), **modes.mode_table(named), "input": input, "output": output}


def _model_locus_names(sys: StateSpace, input: str, output: str, gain: float) -> modes.ModeSet:
    """The model's mode names (participation rule) at the locus' first gain: at k = 0 the
    open loop's, else carried there by continuation in kappa = k / (1 + k D)."""
    start = modes.name_by_participation(sys.A, sys.B, {n: sys.C[i] for i, n in enumerate(sys.outputs)})
    if gain == 0.0:
        return start
    ii, oi = sys.input_index(input), sys.output_index(output)
    kappa = gain / (1.0 + gain * float(sys.D[oi, ii]))
    A1 = -np.outer(sys.B[:, ii], sys.C[oi, :])
    return modes.continue_modes(sys.A, A1, start, kappa, what=f"the gain from 0 to {gain:g}").modes


def rig_root_locus_analysis(
    rig: Any, kd_min: float = RIG_LOCUS_KD_MIN, kd_max: float | None = None, points: int = 200,
    radius_rad_s: float | None = 5000.0,
) -> dict[str, Any]:
    """Root locus over the first actuator's K_D (Fig. 5.8), tool bending and pitching branches labelled.

    ``rig`` is a built :class:`app.engine.structure.rig.RigModel`. The K_D range defaults as
    the PD optimum's (:func:`app.engine.stability.pdopt.kd_range`); the rig's base K_D is
    always one of the gains (its modes were classified there).
    """
    lo, hi = kd_range(rig, kd_min, kd_max)
    A0, A1 = rig.kd_affine()
    base = float(rig.kd_base_Ns_per_m or 0.0)
    gains = np.unique(np.concatenate([np.linspace(lo, hi, points), [base]]))
    locus = affine_root_locus(A0, A1, gains, gain_name="kd_Ns_per_m", radius_rad_s=radius_rad_s,
                              check_gains=CHECK_GAINS)
    named: dict[str, complex] = {}
    for mode in rig.modes:
        if mode.kind in ("tool_bending", "pitching"):
            named[mode.kind] = complex(mode.pole.real, abs(mode.pole.imag))
    locus = label_branches(locus, base, named)
    names = rig_mode_names(rig)
    i_base = int(np.argmin(np.abs(locus.gains - base)))
    locus = dataclasses.replace(locus, mode_names=modes.locus_names(locus.poles[i_base], names))
    return {**locus.to_dict(), **modes.mode_table(names), "kd_base_Ns_per_m": base, "kd_unit": "N s/m"}


def rig_mode_names(rig: Any) -> modes.ModeSet:
    """A built rig's modes named by its energy-share criterion (:mod:`app.engine.core.modes`)."""
    m = rig.model
    return modes.names_from_rig_kinds(m.A, m.C, m.outputs, rig.modes)


def pd_optimum_analysis(
    rig: Any, kd_min: float | None = None, kd_max: float | None = None, points: int = 41, output: str = "y_t",
    input: str = "w",
) -> dict[str, Any]:
    """Optimal-damping K_D, b_max there and at the base, the b_max optimum, curves (section 5.3)."""
    out = pd_optimum(rig, kd_min, kd_max, points, output, input).to_dict()
    names = rig_mode_names(rig)
    tool = names.get(modes.TOOL)
    tracked = None if tool is None else {
        **tool.to_dict(), "reason": f"the root-locus branch through the {tool.name} mode at the base K_D "
        f"({tool.omega_n_rad_s:.6g} rad/s), followed continuously in K_D; {tool.reason}"}
    return {**out, "tracked_mode": tracked, **modes.mode_table(names)}
