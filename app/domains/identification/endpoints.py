"""``POST /api/v1/measurements/{id}/identify`` and ``/compare`` (section 5.5, Figure 5.13)."""

from __future__ import annotations

from fastapi import APIRouter, Response, status

from app.api.deps import SessionDep, SettingsDep
from app.api.params import MeasurementId
from app.domains.identification import service
from app.domains.identification.schemas import (
    CompareRead,
    CompareRequest,
    IdentifyRead,
    IdentifyRequest,
)

router = APIRouter(prefix="/measurements", tags=["identification"])


@router.post("/{measurement_id}/identify", status_code=status.HTTP_201_CREATED, response_model=IdentifyRead)
def identify(
    measurement_id: MeasurementId, body: IdentifyRequest, session: SessionDep, settings: SettingsDep,
    response: Response,
) -> IdentifyRead:
    """Identify a stable continuous-time state-space model from the measured FRFs; store it with its fit report."""
    out = service.identify(session, measurement_id, body, settings)
    response.headers["Location"] = f"/api/v1/models/{out.model_id}"
    return out


@router.post("/{measurement_id}/compare", response_model=CompareRead)
def compare(measurement_id: MeasurementId, body: CompareRequest, session: SessionDep) -> CompareRead:
    """Fit figures of several stored models on the same channels and band, with Bode overlay data."""
    return service.compare(session, measurement_id, body)
