"""Stability analyses of stored models and rigs: b_max and lobes, root loci, PD optimum.

The engine does the work and assembles the answers (:mod:`app.engine.stability.analysis`,
which the CLI calls too). Here the stored subject is loaded (404 for an unknown id), the
request's fields are handed to the engine, and the answer goes through
:func:`app.domains.analyses.service.cached_analysis`, so an identical request is answered
from the store with the engine version it was computed with.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from app.config import Settings
from app.domains import budget
from app.domains.analyses.service import Subjects, cached_analysis
from app.domains.analyses.stability_schemas import (
    MillingChannel,
    MillingRequest,
    PDOptimumRequest,
    RigRootLocusRequest,
    RootLocusRequest,
    StabilityRequest,
)
from app.domains.measurements import service as meas_service
from app.domains.models.service import get_row as get_model_row
from app.domains.models.service import to_state_space
from app.domains.rigs.service import checked_description
from app.engine.core import cost
from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import StateSpace
from app.engine.stability.analysis import (
    MillingSpec,
    model_root_locus_analysis,
    pd_optimum_analysis,
    rig_root_locus_analysis,
    stability_analysis,
)
from app.engine.structure.rig import RigModel, build_rig


def _channel(c: MillingChannel | None) -> tuple[str, str] | None:
    return None if c is None else (c.output, c.input)


def milling_spec(m: MillingRequest) -> MillingSpec:
    """The engine's milling parameters of a request's ``milling`` part."""
    return MillingSpec(m.teeth, m.K_t_N_per_mm2, m.K_r, m.radial_immersion, m.mode, _channel(m.x_channel),
                       _channel(m.y_channel), m.measurement_id)


def stability_result(sys: StateSpace, body: StabilityRequest, measured: FrequencyData | None = None,
                     ) -> dict[str, Any]:
    """b_max, turning lobes and (optionally) milling lobes of one channel (the engine's answer)."""
    return stability_analysis(
        sys, body.output, body.input, body.cutting_coefficient_N_per_mm2, body.teeth, body.lobes,
        body.spindle_speed_rpm, body.envelope_points, None if body.milling is None else milling_spec(body.milling),
        measured,
    )


def model_root_locus_result(sys: StateSpace, body: RootLocusRequest) -> dict[str, Any]:
    """Root locus of u = -k y on one channel of a model."""
    return model_root_locus_analysis(sys, body.input, body.output, body.gain_min, body.gain_max, body.points,
                                     body.radius_rad_s)


def rig_root_locus_result(rig: RigModel, body: RigRootLocusRequest) -> dict[str, Any]:
    """Root locus over the first actuator's K_D, the tool bending and pitching branches labelled."""
    return rig_root_locus_analysis(rig, body.kd_min, body.kd_max, body.points, body.radius_rad_s)


def pd_optimum_result(rig: RigModel, body: PDOptimumRequest) -> dict[str, Any]:
    """Optimal-damping K_D, b_max there and at the base, the b_max optimum, curves."""
    return pd_optimum_analysis(rig, body.kd_min, body.kd_max, body.points, body.output, body.input)


# ------------------------------------------------------------------ stored subjects


def stability(session: Session, model_id: int, body: StabilityRequest, settings: Settings | None = None,
              ) -> dict[str, Any]:
    row = get_model_row(session, model_id)
    budget.check_cost(settings, cost.stability(row.n_states, body.envelope_points, body.lobes or 0), "model_id",
                      budget.SMALLER)
    meas_id = body.milling.measurement_id if body.milling is not None else None
    meas_row = None if meas_id is None else meas_service.get_row(session, meas_id, field="milling.measurement_id")
    # the measured sets are loaded here (a lazy load): the computation runs without the session
    measured = None if meas_row is None else meas_service.to_frequency_data(meas_row)[0]

    def compute() -> dict[str, Any]:
        return stability_result(to_state_space(row), body, measured)

    stored = cached_analysis(session, "stability", Subjects(model_id=row.id, measurement_id=meas_id),
                             body.model_dump(mode="json"), compute)
    return {**stored.result, "analysis": stored.meta()}


def root_locus(session: Session, model_id: int, body: RootLocusRequest, settings: Settings | None = None,
               ) -> dict[str, Any]:
    row = get_model_row(session, model_id)
    budget.check_cost(settings, cost.root_locus(row.n_states, body.points), "points", budget.SMALLER,
                      floor=(cost.root_locus(row.n_states, 2), "model_id"))
    stored = cached_analysis(session, "root_locus", Subjects(model_id=row.id), body.model_dump(mode="json"),
                             lambda: model_root_locus_result(to_state_space(row), body))
    return {**stored.result, "analysis": stored.meta()}


def rig_root_locus(session: Session, rig_id: int, body: RigRootLocusRequest, settings: Settings) -> dict[str, Any]:
    desc = checked_description(session, rig_id, settings)
    n = desc.n_states()
    budget.check_cost(settings, cost.rig_root_locus(n, body.points), "points", budget.SMALLER,
                      floor=(cost.rig_root_locus(n, 2), "rig_id"))
    stored = cached_analysis(session, "rig_root_locus", Subjects(rig_id=rig_id), body.model_dump(mode="json"),
                             lambda: rig_root_locus_result(build_rig(desc), body))
    return {**stored.result, "analysis": stored.meta()}


def rig_pd_optimum(session: Session, rig_id: int, body: PDOptimumRequest, settings: Settings) -> dict[str, Any]:
    desc = checked_description(session, rig_id, settings)
    n = desc.n_states()
    budget.check_cost(settings, cost.pd_optimum(n, body.points), "points", budget.AS_JOB,
                      floor=(cost.pd_optimum(n, 2), "rig_id"))
    stored = cached_analysis(session, "pd_optimum", Subjects(rig_id=rig_id), body.model_dump(mode="json"),
                             lambda: pd_optimum_result(build_rig(desc), body))
    return {**stored.result, "analysis": stored.meta()}
