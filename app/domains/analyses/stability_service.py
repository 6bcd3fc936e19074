"""Stability analyses of stored models and rigs: b_max and lobes, root loci, PD optimum.

The engine does the work (``app.engine.stability.bmax``, ``lobes``, ``milling``,
``rootlocus``, ``pdopt``). The ``*_result`` functions turn a validated request and an
engine model into the answer's dict (the CLI prints the same dicts); the session-taking
functions load the stored subject (404 for an unknown id) and go through
:func:`app.domains.analyses.service.cached_analysis`, so an identical request is answered
from the store with the engine version it was computed with.

Units: a stored model's numbers are in its own units; cutting coefficients arrive in
N/mm^2 and are converted to the model's force per length squared, so b_max is in the
model's force per length (``b_max_unit``) and depths in its length unit.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from app.config import Settings
from app.domains.analyses.service import Subjects, cached_analysis
from app.domains.analyses.stability_schemas import (
    PDOptimumRequest,
    RigRootLocusRequest,
    RootLocusRequest,
    StabilityRequest,
)
from app.domains.measurements import service as meas_service
from app.domains.models.service import get_row as get_model_row
from app.domains.models.service import to_state_space
from app.domains.rigs.service import check_size, description_of
from app.domains.rigs.service import get_row as get_rig_row
from app.engine.core.errors import InvalidParameterError, UnknownChannelError
from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import StateSpace
from app.engine.stability.bmax import b_max, cutting_coefficient_to_model_units
from app.engine.stability.lobes import turning_lobes
from app.engine.stability.milling import MillingSetup, milling_lobes, milling_lobes_frf
from app.engine.stability.pdopt import pd_optimum
from app.engine.stability.rootlocus import affine_root_locus, label_branches, model_root_locus
from app.engine.structure.rig import RigModel, build_rig

#: Gains of a root locus checked against a direct eigenvalue solve in the service.
CHECK_GAINS = 10


def _milling_from_measurement(fd: FrequencyData, setup_kt_N_per_mm2: float, m: Any,
                              x: tuple[str, str], y: tuple[str, str] | None, speeds: Any, lobes: int | None,
                              points: int) -> dict[str, Any]:
    """Zero-order milling lobes from measured FRFs (the x, y and, when measured, cross terms)."""
    def col(o: str, i: str, required: bool) -> Any:
        if (o, i) not in fd.channels:
            if required:
                raise UnknownChannelError(f"channel {o}/{i} is not in the measurement; it has "
                                          f"{[f'{a}/{b}' for a, b in fd.channels]}", field="milling.x_channel")
            return None
        return fd.response[fd.channel_index(o, i)]

    gxx = col(*x, True)
    gyy = col(*y, True) if y is not None else None
    gxy = col(x[0], y[1], False) if y is not None else None
    gyx = col(y[0], x[1], False) if y is not None else None
    setup = MillingSetup(m.teeth, cutting_coefficient_to_model_units(setup_kt_N_per_mm2, fd.units), m.K_r,
                         m.radial_immersion, m.mode)
    d = milling_lobes_frf(fd.omega_rad_s, setup, gxx, gyy, gxy, gyx, speeds, lobes, points,
                          fd.units.get("length", "m")).to_dict()
    return {**d, "setup": {**setup.to_dict(), "K_t_N_per_mm2": setup_kt_N_per_mm2, "x_channel": list(x),
                           "y_channel": None if y is None else list(y), "measurement_id": m.measurement_id}}


def stability_result(sys: StateSpace, body: StabilityRequest, measured: FrequencyData | None = None,
                     ) -> dict[str, Any]:
    """b_max, turning lobes and (optionally) milling lobes of one channel.

    ``measured``: the measurement named by ``body.milling.measurement_id`` (milling lobes
    from its FRFs instead of the model's channels).
    """
    kf = (None if body.cutting_coefficient_N_per_mm2 is None
          else cutting_coefficient_to_model_units(body.cutting_coefficient_N_per_mm2, sys.units))
    bm = b_max(sys, body.output, body.input, kf)
    speeds = None if body.spindle_speed_rpm is None else (body.spindle_speed_rpm[0], body.spindle_speed_rpm[1])
    diagram = turning_lobes(sys, body.output, body.input, kf, body.teeth or 1, speeds, body.lobes,
                            body.envelope_points)
    lob = diagram.to_dict()
    out: dict[str, Any] = {
        **bm.to_dict(),
        "cutting_coefficient_N_per_mm2": body.cutting_coefficient_N_per_mm2,
        "lobes": lob["lobes"],
        "envelope": lob["envelope"],
        "asymptote": lob["asymptote"],
        "b_lim_unit": lob["b_lim_unit"],
        "teeth": lob["teeth"],
        "milling": None,
    }
    if body.milling is not None:
        m = body.milling
        setup = MillingSetup(m.teeth, cutting_coefficient_to_model_units(m.K_t_N_per_mm2, sys.units), m.K_r,
                             m.radial_immersion, m.mode)
        x = (m.x_channel.output, m.x_channel.input) if m.x_channel else (body.output, body.input)
        y = (m.y_channel.output, m.y_channel.input) if m.y_channel else None
        if measured is not None:
            out["milling"] = {**_milling_from_measurement(measured, m.K_t_N_per_mm2, m, x, y, speeds, body.lobes,
                                                          body.envelope_points),
                              "method": "zero-order approximation (Altintas and Budak 1995), measured FRFs"}
            return out
        md = milling_lobes(sys, setup, x, y, speeds, body.lobes, body.envelope_points).to_dict()
        out["milling"] = {
            **md, "setup": {**setup.to_dict(), "K_t_N_per_mm2": m.K_t_N_per_mm2,
                            "x_channel": list(x), "y_channel": None if y is None else list(y)},
            "method": "zero-order approximation (Altintas and Budak 1995)",
        }
    return out


def model_root_locus_result(sys: StateSpace, body: RootLocusRequest) -> dict[str, Any]:
    """Root locus of u = -k y on one channel of a model."""
    locus = model_root_locus(sys, body.input, body.output, body.gain_min, body.gain_max, body.points,
                             body.radius_rad_s, check_gains=CHECK_GAINS)
    return {**locus.to_dict(), "input": body.input, "output": body.output}


def _kd_range(rig: RigModel, kd_min: float, kd_max: float | None) -> tuple[float, float]:
    A0, _ = rig.kd_affine()
    base = float(rig.kd_base_Ns_per_m or 0.0)
    hi = kd_max if kd_max is not None else 5.0 * max(base, 1e-9)
    if not hi - kd_min >= 1e-6:
        raise InvalidParameterError("kd_max must exceed kd_min by at least 1e-6 N s/m", field="kd_max")
    return kd_min, hi


def rig_root_locus_result(rig: RigModel, body: RigRootLocusRequest) -> dict[str, Any]:
    """Root locus over the first actuator's K_D, the tool bending and pitching branches labelled.

    The rig's base K_D is always one of the gains (its modes were classified there).
    """
    lo, hi = _kd_range(rig, body.kd_min, body.kd_max)
    A0, A1 = rig.kd_affine()
    base = float(rig.kd_base_Ns_per_m or 0.0)
    gains = np.unique(np.concatenate([np.linspace(lo, hi, body.points), [base]]))
    locus = affine_root_locus(A0, A1, gains, gain_name="kd_Ns_per_m", radius_rad_s=body.radius_rad_s,
                              check_gains=CHECK_GAINS)
    named: dict[str, complex] = {}
    for mode in rig.modes:
        if mode.kind in ("tool_bending", "pitching"):
            named[mode.kind] = complex(mode.pole.real, abs(mode.pole.imag))
    locus = label_branches(locus, base, named)
    return {**locus.to_dict(), "kd_base_Ns_per_m": base, "kd_unit": "N s/m"}


def pd_optimum_result(rig: RigModel, body: PDOptimumRequest) -> dict[str, Any]:
    """Optimal-damping K_D, b_max there and at the base, the b_max optimum, curves."""
    return pd_optimum(rig, body.kd_min, body.kd_max, body.points, body.output, body.input).to_dict()


# ------------------------------------------------------------------ stored subjects


def stability(session: Session, model_id: int, body: StabilityRequest) -> dict[str, Any]:
    row = get_model_row(session, model_id)
    meas_id = body.milling.measurement_id if body.milling is not None else None
    meas_row = None if meas_id is None else meas_service.get_row(session, meas_id, field="milling.measurement_id")

    def compute() -> dict[str, Any]:
        measured = None if meas_row is None else meas_service.to_frequency_data(meas_row)[0]
        return stability_result(to_state_space(row), body, measured)

    stored = cached_analysis(session, "stability", Subjects(model_id=row.id, measurement_id=meas_id),
                             body.model_dump(mode="json"), compute)
    return {**stored.result, "analysis": stored.meta()}


def root_locus(session: Session, model_id: int, body: RootLocusRequest) -> dict[str, Any]:
    row = get_model_row(session, model_id)
    stored = cached_analysis(session, "root_locus", Subjects(model_id=row.id), body.model_dump(mode="json"),
                             lambda: model_root_locus_result(to_state_space(row), body))
    return {**stored.result, "analysis": stored.meta()}


def _rig_model(session: Session, rig_id: int, settings: Settings) -> tuple[int, Any]:
    row = get_rig_row(session, rig_id)
    desc = description_of(row)
    check_size(desc, settings)
    return row.id, desc


def rig_root_locus(session: Session, rig_id: int, body: RigRootLocusRequest, settings: Settings) -> dict[str, Any]:
    rid, desc = _rig_model(session, rig_id, settings)
    stored = cached_analysis(session, "rig_root_locus", Subjects(rig_id=rid), body.model_dump(mode="json"),
                             lambda: rig_root_locus_result(build_rig(desc), body))
    return {**stored.result, "analysis": stored.meta()}


def rig_pd_optimum(session: Session, rig_id: int, body: PDOptimumRequest, settings: Settings) -> dict[str, Any]:
    rid, desc = _rig_model(session, rig_id, settings)
    stored = cached_analysis(session, "pd_optimum", Subjects(rig_id=rid), body.model_dump(mode="json"),
                             lambda: pd_optimum_result(build_rig(desc), body))
    return {**stored.result, "analysis": stored.meta()}
