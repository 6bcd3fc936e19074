"""Request parameters every route shares: bounded path ids and the page of a list.

Ids are PostgreSQL INTEGERs: a path id outside 1..MAX_ID is a 422 naming the parameter on
both backends (a larger one would reach PostgreSQL as an out-of-range value, or overflow
the SQLite driver), before any query runs. Use the types, never a bare ``int``::

    @router.get("/{model_id}/poles")
    def get_poles(model_id: ModelId, session: SessionDep) -> PolesRead: ...

    @router.get("")
    def list_(session: SessionDep, page: PageDep) -> ModelList:
        return service.list_page(session, ..., limit=page.limit, offset=page.offset)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import Depends, Path, Query

from app.api.deps import SettingsDep
from app.config import Settings
from app.domains.kit.pages import check_limit
from app.domains.validation import MAX_ID


def path_id(description: str) -> Any:
    """``Path(ge=1, le=MAX_ID)`` with a description: the bound of every stored object's id."""
    return Path(ge=1, le=MAX_ID, description=description)


def id_filter(description: str) -> Any:
    """An optional ``?..._id=`` filter of a list, bounded like a path id."""
    return Query(ge=1, le=MAX_ID, description=description)


#: The page-size bound the OpenAPI document states: the default of HILSTAB_MAX_PAGE_SIZE (a server
#: configured lower refuses more with 422 naming ``limit``; the check is at run time).
DOCUMENTED_MAX_PAGE_SIZE: int = Settings.model_fields["MAX_PAGE_SIZE"].default

ModelId = Annotated[int, path_id("Model id.")]
RigId = Annotated[int, path_id("Rig (version) id.")]
MeasurementId = Annotated[int, path_id("Measurement id.")]
AnalysisId = Annotated[int, path_id("Analysis id.")]
ControllerId = Annotated[int, path_id("Controller id.")]


@dataclass(frozen=True)
class Page:
    """One page of a list: ``limit`` rows after skipping ``offset``."""

    limit: int
    offset: int


def pagination(
    settings: SettingsDep,
    limit: Annotated[int, Query(ge=1, description="Page size (at most HILSTAB_MAX_PAGE_SIZE).",
                                json_schema_extra={"maximum": DOCUMENTED_MAX_PAGE_SIZE})] = 50,
    offset: Annotated[int, Query(ge=0, le=MAX_ID, description="Rows to skip.")] = 0,
) -> Page:
    """The ``limit``/``offset`` query parameters; 422 naming ``limit`` above ``HILSTAB_MAX_PAGE_SIZE``."""
    check_limit(limit, settings)
    return Page(limit=limit, offset=offset)


PageDep = Annotated[Page, Depends(pagination)]
