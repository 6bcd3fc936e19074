"""``/api/v1/analyses``: the stored analysis results (inputs, outputs, engine version, timing)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response, status

from app.api.body import BodyRoute
from app.api.deps import SessionDep, SettingsDep
from app.api.params import AnalysisId, PageDep, id_filter
from app.domains.analyses import service
from app.domains.analyses.schemas import AnalysisDetail, AnalysisList

router = APIRouter(prefix="/analyses", tags=["analyses"], route_class=BodyRoute)


@router.get("", response_model=AnalysisList)
def list_(
    session: SessionDep,
    settings: SettingsDep,
    page: PageDep,
    kind: Annotated[str | None, Query(description="Analysis kind, e.g. 'bmax'.")] = None,
    model_id: Annotated[int | None, id_filter("Only analyses of this model.")] = None,
    measurement_id: Annotated[int | None, id_filter("Only analyses of this measurement.")] = None,
    rig_id: Annotated[int | None, id_filter("Only analyses of this rig version.")] = None,
    controller_id: Annotated[int | None, id_filter("Only analyses of this controller.")] = None,
) -> AnalysisList:
    """List stored analysis results (without their payloads), oldest first."""
    return service.list_page(
        session, settings, kind=kind, model_id=model_id, measurement_id=measurement_id, rig_id=rig_id,
        controller_id=controller_id, limit=page.limit, offset=page.offset,
    )


@router.get("/{analysis_id}", response_model=AnalysisDetail)
def get(analysis_id: AnalysisId, session: SessionDep) -> AnalysisDetail:
    """A stored analysis with its request and result."""
    return service.get(session, analysis_id)


@router.delete("/{analysis_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete(analysis_id: AnalysisId, session: SessionDep) -> Response:
    """Forget a stored result (the next identical request computes afresh)."""
    service.delete(session, analysis_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)
