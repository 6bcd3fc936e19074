"""``/api/v1/sessions`` (with their share links), ``/api/v1/shared-sessions/{token}`` and the rig design endpoints."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path, Query, Response, status

from app.api.body import BodyRoute
from app.api.deps import SessionDep, SettingsDep
from app.api.params import PageDep, RigId, path_id
from app.domains.sessions import design, service
from app.domains.sessions.schemas import (
    DesignModelRead,
    DesignModelRequest,
    DesignSweepRead,
    DesignSweepRequest,
    SessionCreate,
    SessionCreated,
    SessionList,
    SessionRead,
    SessionUpdate,
    ShareCreated,
    SharedSessionRead,
    ShareList,
    ShareRead,
)

router = APIRouter(tags=["sessions"], route_class=BodyRoute)

SessionId = Annotated[int, path_id("Session id.")]
ShareId = Annotated[int, path_id("Share link id.")]
Token = Annotated[str, Path(min_length=1, max_length=200, description="The share token of a read-only link.")]


@router.post("/sessions", status_code=status.HTTP_201_CREATED, response_model=SessionCreated)
def create_session(body: SessionCreate, session: SessionDep, response: Response) -> SessionCreated:
    """Store a design session (name and view state); ``url`` is the page that restores it."""
    created = service.create(session, body)
    response.headers["Location"] = f"/api/v1/sessions/{created.id}"
    return created


@router.get("/sessions", response_model=SessionList)
def list_sessions(
    session: SessionDep,
    settings: SettingsDep,
    page: PageDep,
    name_contains: Annotated[str | None, Query(max_length=200, description="Case-insensitive part of the name.")]
    = None,
) -> SessionList:
    """List design sessions, oldest first."""
    return service.list_page(session, settings, name_contains=name_contains, limit=page.limit,
                             offset=page.offset)


@router.get("/sessions/{session_id}", response_model=SessionRead)
def get_session(session_id: SessionId, session: SessionDep) -> SessionRead:
    """A design session with its state."""
    return service.read(session, service.get_row(session, session_id))


@router.put("/sessions/{session_id}", response_model=SessionRead)
def put_session(session_id: SessionId, body: SessionUpdate, session: SessionDep) -> SessionRead:
    """Replace a session's name and state."""
    return service.update(session, session_id, body)


@router.delete("/sessions/{session_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_session(session_id: SessionId, session: SessionDep) -> Response:
    """Delete a session (its share links stop working and are deleted)."""
    service.delete(session, session_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.post("/sessions/{session_id}/share", status_code=status.HTTP_201_CREATED, response_model=ShareCreated)
def share_session(session_id: SessionId, session: SessionDep, response: Response) -> ShareCreated:
    """A new read-only link to the session: a token bound to it (scope read), shown once, stored hashed."""
    created = service.share(session, session_id)
    response.headers["Cache-Control"] = "no-store"
    response.headers["Location"] = f"/api/v1/sessions/{session_id}/shares/{created.id}"
    return created


@router.get("/sessions/{session_id}/shares", response_model=ShareList)
def list_shares(session_id: SessionId, session: SessionDep, settings: SettingsDep, page: PageDep) -> ShareList:
    """The session's share links (revoked ones too, with their times), oldest first; never their tokens."""
    return service.list_shares(session, settings, session_id, limit=page.limit, offset=page.offset)


@router.delete("/sessions/{session_id}/shares/{share_id}", response_model=ShareRead)
def revoke_share(session_id: SessionId, share_id: ShareId, session: SessionDep) -> ShareRead:
    """Revoke a share link: it stops opening the session at once (the record stays, with its time)."""
    return service.revoke_share(session, session_id, share_id)


@router.get("/shared-sessions/{token}", response_model=SharedSessionRead)
def get_shared_session(token: Token, session: SessionDep) -> SharedSessionRead:
    """A session seen through its read-only link."""
    return service.shared(session, token)


@router.put("/shared-sessions/{token}", status_code=status.HTTP_403_FORBIDDEN, response_model=None,
            responses={403: {"description": "Always: a shared link is read-only."}})
def put_shared_session(token: Token, session: SessionDep) -> None:
    """Refused (403 ReadOnlySession): a shared link cannot change the session."""
    service.refuse_shared_write(session, token)


@router.delete("/shared-sessions/{token}", status_code=status.HTTP_403_FORBIDDEN, response_model=None,
               responses={403: {"description": "Always: a shared link is read-only."}})
def delete_shared_session(token: Token, session: SessionDep) -> None:
    """Refused (403 ReadOnlySession): a shared link cannot delete the session."""
    service.refuse_shared_write(session, token)


@router.post("/rigs/{rig_id}/design-sweep", response_model=DesignSweepRead)
def post_design_sweep(rig_id: RigId, body: DesignSweepRequest, session: SessionDep,
                      settings: SettingsDep) -> dict[str, Any]:
    """Poles, tool damping, b_max, FRF g_yt,w and lobe envelope on one K_D grid (cached; the design page)."""
    return design.sweep(session, rig_id, body, settings)


@router.post("/rigs/{rig_id}/design-model", status_code=status.HTTP_201_CREATED, response_model=DesignModelRead)
def post_design_model(rig_id: RigId, body: DesignModelRequest, session: SessionDep,
                      settings: SettingsDep) -> DesignModelRead:
    """Store the rig's closed loop at one K_D as a model (source closed_loop)."""
    return design.store_design_model(session, rig_id, body, settings)
