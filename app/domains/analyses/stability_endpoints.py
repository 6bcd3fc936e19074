"""Stability analyses: ``/models/{id}/stability``, ``/models/{id}/root-locus``,
``/rigs/{id}/root-locus``, ``/rigs/{id}/pd-optimum``."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from app.api.deps import SessionDep, SettingsDep
from app.api.params import ModelId, RigId
from app.domains.analyses import stability_service as service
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

router = APIRouter(tags=["stability"])

@router.post("/models/{model_id}/stability", response_model=StabilityRead)
def model_stability(model_id: ModelId, body: StabilityRequest, session: SessionDep) -> dict[str, Any]:
    """b_max = -1/(2 min Re G) of a channel, turning lobes with envelope, optional zero-order milling lobes."""
    return service.stability(session, model_id, body)


@router.post("/models/{model_id}/root-locus", response_model=RootLocusRead)
def model_root_locus(model_id: ModelId, body: RootLocusRequest, session: SessionDep) -> dict[str, Any]:
    """Root locus of the static loop u = -k y: tracked branches, open-loop poles, zeros."""
    return service.root_locus(session, model_id, body)


@router.post("/rigs/{rig_id}/root-locus", response_model=RigRootLocusRead)
def rig_root_locus(rig_id: RigId, body: RigRootLocusRequest, session: SessionDep,
                        settings: SettingsDep) -> dict[str, Any]:
    """Root locus over the PD derivative gain K_D (eqs. 5.7-5.9), tool bending branch labelled."""
    return service.rig_root_locus(session, rig_id, body, settings)


@router.post("/rigs/{rig_id}/pd-optimum", response_model=PDOptimumRead)
def rig_pd_optimum(rig_id: RigId, body: PDOptimumRequest, session: SessionDep,
                    settings: SettingsDep) -> dict[str, Any]:
    """K_D of maximal tool-mode damping and of maximal b_max, b_max there and at the base design, curves."""
    return service.rig_pd_optimum(session, rig_id, body, settings)
