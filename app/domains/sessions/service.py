"""Design sessions: stored browser workspaces and their read-only share links.

A session is a name and the page's ``state`` JSON (what is in view, K_D, requirement
values, overlays, notes); ``/ui/sessions/{id}`` restores it. ``share`` makes a share link:
a token of the token machinery (:mod:`app.domains.tokens.service`, ``hss_`` and 256 random
bits, stored only as its SHA-256) with scope ``read`` bound to the session.
``/ui/shared/{token}`` opens it through ``/api/v1/shared-sessions/{token}``, which answers
reads of that session and refuses every write with 403 ``ReadOnlySession``; the link
grants nothing else (it is never a bearer token). Links are listed and revoked per
session; deleting the session deletes them. Services flush, the request's session commits.
"""

from __future__ import annotations

import json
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
    ShareCreated,
    SharedSessionRead,
    ShareList,
    ShareRead,
)
from app.domains.tokens import service as tokens
from app.domains.tokens.service import TokenInfo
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


def read(session: Session, row: DesignSession) -> SessionRead:
    shared = row.id in tokens.active_share_sessions(session, [row.id])
    return SessionRead(id=row.id, name=row.name, state=dict(row.state), url=session_url(row.id),
                       shared=shared, created_at=row.created_at, updated_at=row.updated_at)


def create(session: Session, body: SessionCreate) -> SessionCreated:
    row = repo.add(session, DesignSession(name=body.name, state=_check_state(body.state)))
    return SessionCreated(id=row.id, url=session_url(row.id))


def update(session: Session, session_id: int, body: SessionUpdate) -> SessionRead:
    row = get_row(session, session_id)
    row.name = body.name
    row.state = _check_state(body.state)
    row.updated_at = utcnow()
    session.flush()
    return read(session, row)


def delete(session: Session, session_id: int) -> None:
    row = get_row(session, session_id)
    tokens.delete_shares(session, session_id)  # its share links stop working with it
    repo.delete(session, row)


def list_page(session: Session, settings: Settings, *, name_contains: str | None, limit: int,
              offset: int) -> SessionList:
    if limit > settings.MAX_PAGE_SIZE:
        raise InvalidRequestError(f"limit must be at most {settings.MAX_PAGE_SIZE}", field="limit")
    rows, total = repo.list_page(session, name_contains=name_contains, limit=limit, offset=offset)
    shared = tokens.active_share_sessions(session, [r.id for r in rows])
    items = [SessionSummary(id=r.id, name=r.name, page=r.state.get("page"), url=session_url(r.id),
                            shared=r.id in shared, created_at=r.created_at, updated_at=r.updated_at)
             for r in rows]
    return SessionList(items=items, total=total, limit=limit, offset=offset)


def _share_read(info: TokenInfo) -> ShareRead:
    assert info.session_id is not None
    return ShareRead(id=info.id, session_id=info.session_id, name=info.name, created_at=info.created_at,
                     last_used_at=info.last_used_at, revoked_at=info.revoked_at)


def share(session: Session, session_id: int) -> ShareCreated:
    """A new read-only link to the session; its token is in the answer only (stored as its SHA-256)."""
    get_row(session, session_id)
    info, token = tokens.create_share(session, session_id)
    return ShareCreated(**_share_read(info).model_dump(), url=share_url(token), token=token)


def list_shares(session: Session, settings: Settings, session_id: int, *, limit: int, offset: int) -> ShareList:
    """The session's share links (revoked ones too), oldest first; never their tokens."""
    if limit > settings.MAX_PAGE_SIZE:
        raise InvalidRequestError(f"limit must be at most {settings.MAX_PAGE_SIZE}", field="limit")
    get_row(session, session_id)
    infos, total = tokens.list_page(session, session_id=session_id, limit=limit, offset=offset)
    return ShareList(items=[_share_read(i) for i in infos], total=total, limit=limit, offset=offset)


def revoke_share(session: Session, session_id: int, share_id: int) -> ShareRead:
    """Revoke one share link of the session (it stops working at once); idempotent."""
    get_row(session, session_id)
    return _share_read(tokens.revoke_id(session, share_id, session_id=session_id))


def _shared_row(session: Session, token: str) -> DesignSession:
    session_id = tokens.shared_session_id(session, token)
    row = repo.get(session, session_id) if session_id is not None else None
    if row is None:
        raise NotFoundError("no session is shared under this link (it may have been revoked or the session "
                            "deleted)", field="token")
    return row


def shared(session: Session, token: str) -> SharedSessionRead:
    row = _shared_row(session, token)
    return SharedSessionRead(name=row.name, state=dict(row.state), updated_at=row.updated_at)


def refuse_shared_write(session: Session, token: str) -> None:
    """Every write through a share link: 403 (404 when the link is unknown)."""
    _shared_row(session, token)
    raise ReadOnlySessionError("this is a read-only shared link: the session cannot be changed or deleted "
                               "through it; ask its owner for the session URL", field="token")
