"""``POST /api/v1/models/{id}/reduce``: modal / balanced reduction with an error report."""

from __future__ import annotations

from fastapi import APIRouter, Response, status

from app.api.body import BodyRoute
from app.api.deps import SessionDep, SettingsDep
from app.api.params import ModelId
from app.domains.reduction import service
from app.domains.reduction.schemas import ReduceRead, ReduceRequest

router = APIRouter(prefix="/models", tags=["reduction"], route_class=BodyRoute)


@router.post("/{model_id}/reduce", status_code=status.HTTP_201_CREATED, response_model=ReduceRead)
def reduce(
    model_id: ModelId, body: ReduceRequest, session: SessionDep, settings: SettingsDep,
    response: Response,
) -> ReduceRead:
    """Keep the modes inside a radius (modal, modal with DC correction) or balanced-truncate; store the result."""
    out = service.reduce(session, model_id, body, settings)
    response.headers["Location"] = f"/api/v1/models/{out.model.id}"
    return out
