"""``POST /api/v1/models/{id}/diagnose``: residual, noise test, effects, augmented model, impact."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request

from app.api.body import BodyRoute
from app.api.deps import SessionDep, SettingsDep
from app.api.params import ModelId
from app.domains.analyses.service import Subjects
from app.domains.diagnosis import service
from app.domains.diagnosis.schemas import DiagnoseRequest, DiagnosisRead
from app.domains.jobs.endpoints import JOB_ACCEPTED, run_as_job
from app.domains.measurements.service import get_row as get_measurement_row
from app.domains.models.service import get_row as get_model_row

router = APIRouter(prefix="/models", tags=["diagnosis"], route_class=BodyRoute)


@router.post("/{model_id}/diagnose", response_model=DiagnosisRead, responses=JOB_ACCEPTED)
def diagnose(
    model_id: ModelId, body: DiagnoseRequest, session: SessionDep, request: Request, settings: SettingsDep,
) -> Any:
    """Trace the model's misfit to a measurement to named effects; store the augmented model."""
    if body.run_as_job:  # issue 14
        get_model_row(session, model_id)
        get_measurement_row(session, body.measurement_id, field="measurement_id")
        return run_as_job(session, request, "diagnose", body, lambda s, b: service.diagnose(s, model_id, b),
                          Subjects(model_id=model_id, measurement_id=body.measurement_id))
    return service.diagnose(session, model_id, body, settings)
