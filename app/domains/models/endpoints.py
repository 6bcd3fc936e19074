"""``/api/v1/models``: store, list, read, delete models; poles; frequency response."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response, status

from app.api.body import BodyRoute
from app.api.deps import SessionDep, SettingsDep
from app.api.params import ModelId, PageDep, id_filter
from app.domains.models import service
from app.domains.models.schemas import (
    FrequencyResponseRead,
    FrequencyResponseRequest,
    ModelCreate,
    ModelDetail,
    ModelList,
    ModelSummary,
    PolesRead,
    ProvenanceRead,
)

router = APIRouter(prefix="/models", tags=["models"], route_class=BodyRoute)


@router.post("", status_code=status.HTTP_201_CREATED, response_model=ModelSummary)
def create(body: ModelCreate, session: SessionDep, settings: SettingsDep, response: Response) -> ModelSummary:
    """Store a state-space model (validated: shapes, finite entries, names, units)."""
    row = service.create(session, body, settings)
    response.headers["Location"] = f"/api/v1/models/{row.id}"
    return service.summary(row)


@router.get("", response_model=ModelList)
def list_(
    session: SessionDep,
    settings: SettingsDep,
    page: PageDep,
    name: Annotated[str | None, Query(description="Exact name.")] = None,
    name_contains: Annotated[str | None, Query(description="Case-insensitive part of the name.")] = None,
    source: Annotated[str | None, Query(description="user, seed, fe, reduced, identified, ...")] = None,
    parent_id: Annotated[int | None, id_filter("Only models derived from this model.")] = None,
) -> ModelList:
    """List models (without matrices), oldest first, with the total matching count."""
    return service.list_page(
        session, settings, name=name, name_contains=name_contains, source=source, parent_id=parent_id,
        limit=page.limit, offset=page.offset,
    )


@router.get("/{model_id}", response_model=ModelDetail)
def get(model_id: ModelId, session: SessionDep) -> ModelDetail:
    """A model with its matrices."""
    return service.detail(service.get_row(session, model_id))


@router.delete("/{model_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete(model_id: ModelId, session: SessionDep) -> Response:
    """Delete a model and its stored analyses (409 while models or controllers derived from it exist)."""
    service.delete(session, model_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/{model_id}/poles", response_model=PolesRead)
def get_poles(model_id: ModelId, session: SessionDep) -> PolesRead:
    """Every pole with natural frequency and damping ratio, sorted by natural frequency."""
    return service.poles(session, model_id)


@router.get("/{model_id}/provenance", response_model=ProvenanceRead)
def get_provenance(model_id: ModelId, session: SessionDep) -> ProvenanceRead:
    """Where a model came from (parents) and what was derived from it (children)."""
    return service.provenance(session, model_id)


@router.post("/{model_id}/frequency-response", response_model=FrequencyResponseRead)
def frequency_response(
    model_id: ModelId, body: FrequencyResponseRequest, session: SessionDep, settings: SettingsDep
) -> FrequencyResponseRead:
    """G(j omega) per (output, input) channel at the given frequencies or on a log/linear grid."""
    return service.frequency_response(session, model_id, body, settings)
