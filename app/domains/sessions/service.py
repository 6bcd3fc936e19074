"""Design sessions: stored browser workspaces and their read-only share links.

A session is a name and the page's ``state`` JSON (what is in view, K_D, requirement
values, overlays, notes); ``/ui/sessions/{id}`` restores it. ``share`` gives the session
an unguessable token (``secrets.token_urlsafe``, 256 bits); ``/ui/shared/{token}`` opens
it through ``/api/v1/shared-sessions/{token}``, which answers reads and refuses every
write with 403 ``ReadOnlySession``. Services flush, the request's session commits.
"""

from __future__ import annotations

import json
import secrets
from typing import Any

from sqlalchemy.orm import Session

from app.config import Settings
from app.db.base import utcnow
from app.db.tables import DesignSession
from app.domains.errors import (
    InvalidRequestError,
    NotFoundError,
    PayloadTooLargeError,
    ServiceError,
)
from app.domains.sessions import repository as repo
from app.domains.sessions.schemas import (
    PAGES,
    SessionCreate,
    SessionCreated,
    SessionList,
    SessionRead,
    SessionSummary,
    SessionUpdate,
    SharedSessionRead,
    ShareRead,
)
from app.domains.validation import MAX_ID

#: Largest stored state, bytes of compact JSON (a view, not a data store).
MAX_STATE_BYTES = 256_000
#: The id a page's state must name (``/ui/rigs/{rig_id}/design``, ``/ui/models/{model_id}``...).
NEEDS = {"design": "rig_id", "model": "model_id", "synthesize": "model_id"}


class ReadOnlySessionError(ServiceError):
    """A write through a read-only share link."""

    status = 403
    code = "ReadOnlySession"


def session_url(session_id: int) -> str:
    return f"/ui/sessions/{session_id}"


def share_url(token: str) -> str:
    return f"/ui/shared/{token}"


def _check_state(state: dict[str, Any]) -> dict[str, Any]:
    page = state.get("page")
    if page is not None and page not in PAGES:
        raise InvalidRequestError(f"state.page must be one of {', '.join(PAGES)}; got {page!r}", field="state.page")
    key = NEEDS.get(page) if isinstance(page, str) else None
    if key is not None:
        value = state.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_ID:
            raise InvalidRequestError(f"a {page} session needs state.{key}, the id of the object in view",
                                      field=f"state.{key}")
    try:
        size = len(json.dumps(state, separators=(",", ":"), allow_nan=False).encode())
    except ValueError:
        raise InvalidRequestError("state must not contain NaN or infinity", field="state") from None
    if size > MAX_STATE_BYTES:
        raise PayloadTooLargeError(f"state is {size} bytes; a session stores at most {MAX_STATE_BYTES}",
                                   field="state")
    return state


#: ``get_row(session, session_id, field="id")``: the stored session; NotFoundError (404) naming ``field``.
get_row = repo.SESSIONS.get_or_404


def read(row: DesignSession) -> SessionRead:
    return SessionRead(id=row.id, name=row.name, state=dict(row.state), url=session_url(row.id),
                       shared=row.share_token is not None, created_at=row.created_at, updated_at=row.updated_at)


def create(session: Session, body: SessionCreate) -> SessionCreated:
    row = repo.add(session, DesignSession(name=body.name, state=_check_state(body.state)))
    return SessionCreated(id=row.id, url=session_url(row.id))


def update(session: Session, session_id: int, body: SessionUpdate) -> SessionRead:
    row = get_row(session, session_id)
    row.name = body.name
    row.state = _check_state(body.state)
    row.updated_at = utcnow()
    session.flush()
    return read(row)


def delete(session: Session, session_id: int) -> None:
    repo.delete(session, get_row(session, session_id))


def list_page(session: Session, settings: Settings, *, name_contains: str | None, limit: int,
              offset: int) -> SessionList:
    if limit > settings.MAX_PAGE_SIZE:
        raise InvalidRequestError(f"limit must be at most {settings.MAX_PAGE_SIZE}", field="limit")
    rows, total = repo.list_page(session, name_contains=name_contains, limit=limit, offset=offset)
    items = [SessionSummary(id=r.id, name=r.name, page=r.state.get("page"), url=session_url(r.id),
                            shared=r.share_token is not None, created_at=r.created_at, updated_at=r.updated_at)
             for r in rows]
    return SessionList(items=items, total=total, limit=limit, offset=offset)


def share(session: Session, session_id: int) -> ShareRead:
    """The session's read-only link; the same link on every call (one token per session)."""
    row = get_row(session, session_id)
    if row.share_token is None:
        row.share_token = secrets.token_urlsafe(32)
        session.flush()
    return ShareRead(url=share_url(row.share_token))


def _shared_row(session: Session, token: str) -> DesignSession:
    row = repo.by_token(session, token) if 16 <= len(token) <= 64 else None
    if row is None:
        raise NotFoundError("no session is shared under this link (it may have been deleted)", field="token")
    return row


def shared(session: Session, token: str) -> SharedSessionRead:
    row = _shared_row(session, token)
    return SharedSessionRead(name=row.name, state=dict(row.state), updated_at=row.updated_at)


def refuse_shared_write(session: Session, token: str) -> None:
    """Every write through a share link: 403 (404 when the link is unknown)."""
    _shared_row(session, token)
    raise ReadOnlySessionError("this is a read-only shared link: the session cannot be changed or deleted "
                               "through it; ask its owner for the session URL", field="token")
