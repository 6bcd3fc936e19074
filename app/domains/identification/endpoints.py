"""``POST /api/v1/measurements/{id}/identify`` and ``/compare`` (section 5.5, Figure 5.13)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request, Response, status

from app.api.body import BodyRoute
from app.api.deps import SessionDep, SettingsDep
from app.api.params import MeasurementId
from app.domains.analyses.service import Subjects
from app.domains.identification import service
from app.domains.identification.schemas import (
    CompareRead,
    CompareRequest,
    IdentifyRead,
    IdentifyRequest,
)
from app.domains.jobs.endpoints import JOB_ACCEPTED, run_as_job
from app.domains.measurements.service import get_row as get_measurement_row

router = APIRouter(prefix="/measurements", tags=["identification"], route_class=BodyRoute)


@router.post("/{measurement_id}/identify", status_code=status.HTTP_201_CREATED, response_model=IdentifyRead,
             responses=JOB_ACCEPTED)
def identify(
    measurement_id: MeasurementId, body: IdentifyRequest, session: SessionDep, settings: SettingsDep,
    response: Response, request: Request,
) -> Any:
    """Identify a stable continuous-time state-space model from the measured FRFs; store it with its fit report."""
    if body.run_as_job:  # e.g. order "auto" on a large measurement (issue 14)
        get_measurement_row(session, measurement_id)
        return run_as_job(session, request, "identify", body,
                          lambda s, b: service.identify(s, measurement_id, b, settings),
                          Subjects(measurement_id=measurement_id))
    out = service.identify(session, measurement_id, body, settings)
    response.headers["Location"] = f"/api/v1/models/{out.model_id}"
    return out


@router.post("/{measurement_id}/compare", response_model=CompareRead)
def compare(measurement_id: MeasurementId, body: CompareRequest, session: SessionDep) -> CompareRead:
    """Fit figures of several stored models on the same channels and band, with Bode overlay data."""
    return service.compare(session, measurement_id, body)
