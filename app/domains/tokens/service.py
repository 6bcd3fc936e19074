"""Scoped API tokens and session share links: create (the token is returned once), look up by hash, list, revoke.

An API token is ``hst_`` followed by 32 random bytes (``secrets.token_urlsafe(32)``, 256
bits); the database keeps only its SHA-256, so a copy of the database (or a backup) does not
give access. Scopes are ordered: ``read`` < ``write`` < ``admin``; a request needs ``read``
for GET/HEAD, ``write`` for POST/PUT/PATCH/DELETE and ``admin`` for token management.
``HILSTAB_API_TOKEN`` keeps working as an admin token.

A *share link* of a browser design session is a token of the same table (``hss_`` and 32
random bytes, stored hashed) with scope ``read`` bound to one session (``session_id``): it
opens that session read-only (``/ui/shared/{token}``, ``GET /api/v1/shared-sessions/{token}``)
and nothing else. It is never a bearer token (:func:`scope_of` ignores it), it is listed and
revoked like any token, and deleting the session deletes its links.
"""

from __future__ import annotations

import hashlib
import secrets
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.db.base import utcnow
from app.db.session import begin_write
from app.db.tables import ApiToken
from app.domains.errors import ConflictError, InvalidRequestError, NotFoundError

SCOPES = ("read", "write", "admin")
TOKEN_PREFIX = "hst_"
SHARE_PREFIX = "hss_"
#: Longest token looked up (a longer one is refused before it is hashed).
MAX_TOKEN_LENGTH = 200
#: ``last_used_at`` is written at most this often per token (a read is not a write each time).
LAST_USED_RESOLUTION = timedelta(seconds=60)
NAME_LENGTH = 100


def scope_rank(scope: str) -> int:
    return SCOPES.index(scope)


def digest(token: str) -> str:
    """The stored form of a token: its SHA-256, hex."""
    return hashlib.sha256(token.encode("utf-8", "surrogatepass")).hexdigest()


@dataclass(frozen=True)
class TokenInfo:
    """A stored token as listed: never the token itself."""

    id: int
    name: str
    scope: str
    created_at: datetime
    last_used_at: datetime | None
    revoked_at: datetime | None
    session_id: int | None = None


def _info(row: ApiToken) -> TokenInfo:
    return TokenInfo(row.id, row.name, row.scope, row.created_at, row.last_used_at, row.revoked_at, row.session_id)


def _insert(session: Session, row: ApiToken) -> bool:
    """Insert ``row`` in a savepoint; False when its name is taken (nothing written)."""
    begin_write(session)  # SQLite: the savepoint must nest in the caller's transaction (not commit on RELEASE)
    try:
        with session.begin_nested():
            session.add(row)
            session.flush()
    except IntegrityError:
        if session.scalars(select(ApiToken.id).where(ApiToken.name == row.name)).first() is None:
            raise  # another constraint: not a name clash
        return False
    return True


def create(session: Session, name: str, scope: str) -> tuple[TokenInfo, str]:
    """A new API token ``name`` with ``scope``: its record and the token itself (shown once, never stored)."""
    name = name.strip()
    if not name or len(name) > NAME_LENGTH or "\x00" in name:
        raise InvalidRequestError(f"a token name is 1 to {NAME_LENGTH} characters (no NUL)", field="name")
    if scope not in SCOPES:
        raise InvalidRequestError(f"scope must be one of {', '.join(SCOPES)}", field="scope")
    token = TOKEN_PREFIX + secrets.token_urlsafe(32)
    row = ApiToken(name=name, scope=scope, token_sha256=digest(token))
    if not _insert(session, row):
        raise ConflictError(f"a token named {name!r} exists already", field="name")
    return _info(row), token


def create_share(session: Session, session_id: int) -> tuple[TokenInfo, str]:
    """A new read-only share link of design session ``session_id`` (which must exist): record and token."""
    for _ in range(8):
        token = SHARE_PREFIX + secrets.token_urlsafe(32)
        row = ApiToken(name=f"share:session-{session_id}:{secrets.token_hex(4)}", scope="read",
                       token_sha256=digest(token), session_id=session_id)
        if _insert(session, row):
            return _info(row), token
    raise ConflictError("no free share-link name after 8 attempts; try again", field="name")  # pragma: no cover


def list_page(session: Session, *, limit: int, offset: int, session_id: int | None = None,
              shares: bool | None = None) -> tuple[list[TokenInfo], int]:
    """One page of tokens, oldest first, and the total (``session_id``: that session's links;
    ``shares``: only share links (True) or only API tokens (False))."""
    conds = []
    if session_id is not None:
        conds.append(ApiToken.session_id == session_id)
    if shares is not None:
        conds.append(ApiToken.session_id.is_not(None) if shares else ApiToken.session_id.is_(None))
    total = int(session.scalar(select(func.count()).select_from(ApiToken).where(*conds)) or 0)
    rows = session.scalars(select(ApiToken).where(*conds).order_by(ApiToken.id).limit(limit).offset(offset))
    return [_info(r) for r in rows], total


def list_tokens(session: Session) -> list[TokenInfo]:
    """Every token and share link, oldest first (the CLI's ``hilstab token list``)."""
    return [_info(r) for r in session.scalars(select(ApiToken).order_by(ApiToken.id))]


def get(session: Session, token_id: int) -> TokenInfo:
    """Token ``token_id``'s record; 404 naming ``id``."""
    row = session.get(ApiToken, token_id)
    if row is None:
        raise NotFoundError(f"token {token_id} does not exist", field="id")
    return _info(row)


def _revoke_row(row: ApiToken) -> TokenInfo:
    if row.revoked_at is None:
        row.revoked_at = utcnow()
    return _info(row)


def revoke(session: Session, name: str) -> TokenInfo:
    """Revoke the token called ``name`` (it stops authenticating at once)."""
    row = session.scalars(select(ApiToken).where(ApiToken.name == name)).first()
    if row is None:
        raise NotFoundError(f"no token is named {name!r}", field="name")
    info = _revoke_row(row)
    session.flush()
    return info


def revoke_id(session: Session, token_id: int, *, session_id: int | None = None) -> TokenInfo:
    """Revoke token ``token_id`` (with ``session_id``: it must be a share link of that session); idempotent."""
    row = session.get(ApiToken, token_id)
    if row is None or (session_id is not None and row.session_id != session_id):
        what = "token" if session_id is None else f"share link of session {session_id}"
        raise NotFoundError(f"{what} {token_id} does not exist", field="id" if session_id is None else "share_id")
    info = _revoke_row(row)
    session.flush()
    return info


def delete_shares(session: Session, session_id: int) -> None:
    """Delete every share link of ``session_id`` (the session is being deleted)."""
    for row in session.scalars(select(ApiToken).where(ApiToken.session_id == session_id)):
        session.delete(row)
    session.flush()


def active_share_sessions(session: Session, session_ids: list[int]) -> set[int]:
    """Which of ``session_ids`` have a share link that is not revoked."""
    if not session_ids:
        return set()
    stmt = select(ApiToken.session_id).where(ApiToken.session_id.in_(session_ids), ApiToken.revoked_at.is_(None))
    return {int(s) for s in session.scalars(stmt) if s is not None}


def _touch(row: ApiToken) -> None:
    now = utcnow()
    if row.last_used_at is None or now - _aware(row.last_used_at) >= LAST_USED_RESOLUTION:
        row.last_used_at = now


def _live_row(session: Session, token: str) -> ApiToken | None:
    if not 16 <= len(token) <= MAX_TOKEN_LENGTH:
        return None
    row = session.scalars(select(ApiToken).where(ApiToken.token_sha256 == digest(token))).first()
    return None if row is None or row.revoked_at is not None else row


def scope_of(session: Session, token: str) -> str | None:
    """The scope a presented bearer token grants (None: unknown, revoked or a share link); records its use."""
    if not token.startswith(TOKEN_PREFIX):
        return None
    row = _live_row(session, token)
    if row is None or row.session_id is not None:
        return None  # a share link opens its session, never the API
    _touch(row)
    return row.scope


def shared_session_id(session: Session, token: str, *, record_use: bool = True) -> int | None:
    """The design session a share-link token opens (None: unknown, revoked or not a share link).

    ``record_use``: update its ``last_used_at`` (to the minute).

    Links made before share links were tokens (migration 0016) have no ``hss_`` prefix; they
    are looked up by their hash all the same.
    """
    if token.startswith(TOKEN_PREFIX):
        return None
    row = _live_row(session, token)
    if row is None or row.session_id is None:
        return None
    if record_use:
        _touch(row)
    return row.session_id


def _aware(t: datetime) -> datetime:
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)
