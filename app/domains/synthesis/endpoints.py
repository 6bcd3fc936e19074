"""``POST /api/v1/models/{id}/synthesize``, ``POST /api/v1/synthesize``, ``/api/v1/controllers/{id}``."""

from __future__ import annotations

from fastapi import APIRouter, Response, status

from app.api.body import BodyRoute
from app.api.deps import SessionDep, SettingsDep
from app.api.params import ControllerId, ModelId
from app.domains.synthesis import service
from app.domains.synthesis.schemas import (
    ControllerRead,
    ModelSynthesizeRequest,
    PlantSynthesizeRequest,
    SynthesisRead,
)

router = APIRouter(tags=["synthesis"], route_class=BodyRoute)


@router.post("/models/{model_id}/synthesize", status_code=status.HTTP_201_CREATED, response_model=SynthesisRead)
def synthesize_model(
    model_id: ModelId, body: ModelSynthesizeRequest,
    session: SessionDep, settings: SettingsDep, response: Response,
) -> SynthesisRead:
    """Design a controller by LMIs from the model's channel roles, verify it independently, store it."""
    out = service.synthesize_for_model(session, model_id, body, settings)
    response.headers["Location"] = f"/api/v1/controllers/{out.controller_id}"
    return out


@router.post("/synthesize", status_code=status.HTTP_201_CREATED, response_model=SynthesisRead)
def synthesize_plant(
    body: PlantSynthesizeRequest, session: SessionDep, settings: SettingsDep, response: Response,
) -> SynthesisRead:
    """Design a controller for a generalised plant (A, B1, B2, C1, C2, D11, D12, D21, D22), verify, store."""
    out = service.synthesize_for_plant(session, body, settings)
    response.headers["Location"] = f"/api/v1/controllers/{out.controller_id}"
    return out


@router.get("/controllers/{controller_id}", response_model=ControllerRead)
def get_controller(controller_id: ControllerId, session: SessionDep) -> ControllerRead:
    """A stored controller with its matrices and the design report."""
    return service.get_controller(session, controller_id)


@router.delete("/controllers/{controller_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_controller(controller_id: ControllerId, session: SessionDep) -> Response:
    """Delete a stored controller."""
    service.delete_controller(session, controller_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)
