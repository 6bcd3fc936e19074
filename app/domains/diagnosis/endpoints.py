"""``POST /api/v1/models/{id}/diagnose``: residual, noise test, effects, augmented model, impact."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from app.api.deps import SessionDep
from app.api.params import ModelId
from app.domains.diagnosis import service
from app.domains.diagnosis.schemas import DiagnoseRequest, DiagnosisRead

router = APIRouter(prefix="/models", tags=["diagnosis"])


@router.post("/{model_id}/diagnose", response_model=DiagnosisRead)
def diagnose(
    model_id: ModelId, body: DiagnoseRequest, session: SessionDep,
) -> dict[str, Any]:
    """Trace the model's misfit to a measurement to named effects; store the augmented model."""
    return service.diagnose(session, model_id, body)
