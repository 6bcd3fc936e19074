"""``/api/v1/rigs`` and ``/api/v1/rig-presets``: rig descriptions, builds, modes, calibration."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response, status

from app.api.body import BodyRoute
from app.api.deps import SessionDep, SettingsDep
from app.api.params import PageDep, RigId
from app.domains.rigs import service
from app.domains.rigs.schemas import (
    BuildRead,
    CalibrateRead,
    CalibrateRequest,
    ModesRead,
    PresetList,
    RigCreate,
    RigList,
    RigRead,
)

router = APIRouter(tags=["rigs"], route_class=BodyRoute)


@router.post("/rigs", status_code=status.HTTP_201_CREATED, response_model=RigRead)
def create(body: RigCreate, session: SessionDep, settings: SettingsDep, response: Response) -> RigRead:
    """Store a rig description (validated; 422 names the field) as version 1 of a new rig."""
    row = service.create(session, body, settings)
    response.headers["Location"] = f"/api/v1/rigs/{row.id}"
    return service.read(session, row)


@router.get("/rigs", response_model=RigList)
def list_(
    session: SessionDep,
    settings: SettingsDep,
    page: PageDep,
    name: Annotated[str | None, Query(description="Exact name.")] = None,
    all_versions: Annotated[bool, Query(description="Every version, not only the newest of each rig.")] = False,
) -> RigList:
    """List rigs (newest version of each by default), oldest first."""
    return service.list_page(session, settings, name=name, all_versions=all_versions, limit=page.limit,
                             offset=page.offset)


@router.get("/rigs/{rig_id}", response_model=RigRead)
def get(rig_id: RigId, session: SessionDep) -> RigRead:
    """A rig version with its document and the list of all versions of the rig."""
    return service.read(session, service.get_row(session, rig_id))


@router.post("/rigs/{rig_id}/build", response_model=BuildRead)
def build(rig_id: RigId, session: SessionDep, settings: SettingsDep) -> BuildRead:
    """Build and store the closed-loop FE model (eq. 5.9): states, natural frequencies, named modes."""
    return service.build(session, rig_id, settings)


@router.get("/rigs/{rig_id}/modes", response_model=ModesRead)
def get_modes(
    rig_id: RigId,
    session: SessionDep,
    settings: SettingsDep,
    count: Annotated[int, Query(ge=1, le=200, description="Number of modes, lowest first.")] = 3,
) -> ModesRead:
    """The first modes with frequency, damping, kind and mode shape (deflection, slope per node)."""
    return service.modes(session, rig_id, count, settings)


@router.post("/rigs/{rig_id}/calibrate", response_model=CalibrateRead)
def calibrate(rig_id: RigId, body: CalibrateRequest, session: SessionDep, settings: SettingsDep) -> CalibrateRead:
    """Fit rig parameters to modal targets (bounded least squares); store the result as a new version."""
    return service.calibrate(session, rig_id, body, settings)


@router.get("/rig-presets", response_model=PresetList)
def list_presets() -> PresetList:
    """The shipped rig presets (``seed-rig``: Table 5.1) with their documents."""
    return service.presets()
