"""Stability analyses: ``/models/{id}/stability``, ``/models/{id}/root-locus``,
``/rigs/{id}/root-locus``, ``/rigs/{id}/pd-optimum``."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request

from app.api.body import BodyRoute
from app.api.deps import SessionDep, SettingsDep
from app.api.params import ModelId, RigId
from app.domains.analyses import stability_service as service
from app.domains.analyses.service import Subjects
from app.domains.analyses.stability_schemas import (
    PDOptimumRead,
    PDOptimumRequest,
    RigRootLocusRead,
    RigRootLocusRequest,
    RootLocusRead,
    RootLocusRequest,
    StabilityRead,
    StabilityRequest,
)
from app.domains.jobs.endpoints import JOB_ACCEPTED, run_as_job
from app.domains.rigs.service import checked_description

router = APIRouter(tags=["stability"], route_class=BodyRoute)

@router.post("/models/{model_id}/stability", response_model=StabilityRead)
def model_stability(model_id: ModelId, body: StabilityRequest, session: SessionDep,
                    settings: SettingsDep) -> dict[str, Any]:
    """b_max = -1/(2 min Re G) of a channel, turning lobes with envelope, optional zero-order milling lobes."""
    return service.stability(session, model_id, body, settings)


@router.post("/models/{model_id}/root-locus", response_model=RootLocusRead)
def model_root_locus(model_id: ModelId, body: RootLocusRequest, session: SessionDep,
                     settings: SettingsDep) -> dict[str, Any]:
    """Root locus of the static loop u = -k y: tracked branches, open-loop poles, zeros."""
    return service.root_locus(session, model_id, body, settings)


@router.post("/rigs/{rig_id}/root-locus", response_model=RigRootLocusRead)
def rig_root_locus(rig_id: RigId, body: RigRootLocusRequest, session: SessionDep,
                        settings: SettingsDep) -> dict[str, Any]:
    """Root locus over the PD derivative gain K_D (eqs. 5.7-5.9), tool bending branch labelled."""
    return service.rig_root_locus(session, rig_id, body, settings)


@router.post("/rigs/{rig_id}/pd-optimum", response_model=PDOptimumRead, responses=JOB_ACCEPTED)
def rig_pd_optimum(rig_id: RigId, body: PDOptimumRequest, session: SessionDep,
                    settings: SettingsDep, request: Request) -> Any:
    """K_D of maximal tool-mode damping and of maximal b_max, b_max there and at the base design, curves."""
    if body.run_as_job:  # issue 14
        checked_description(session, rig_id, settings)
        return run_as_job(session, request, "pd_optimum", body,
                          lambda s, b: service.rig_pd_optimum(s, rig_id, b, settings), Subjects(rig_id=rig_id))
    return service.rig_pd_optimum(session, rig_id, body, settings)
