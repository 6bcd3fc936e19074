"""Scoped API tokens: create (the token is returned once), look up by hash, list, revoke.

A token is ``hst_`` followed by 32 random bytes (``secrets.token_urlsafe(32)``, 256 bits);
the database keeps only its SHA-256, so a copy of the database (or a backup) does not
give access. Scopes are ordered: ``read`` < ``write`` < ``admin``; a request needs
``read`` for GET/HEAD, ``write`` for POST/PUT/PATCH/DELETE and ``admin`` for token
management. ``HILSTAB_API_TOKEN`` keeps working as an admin token.
"""

from __future__ import annotations

import hashlib
import secrets
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.db.base import utcnow
from app.db.tables import ApiToken
from app.domains.errors import ConflictError, InvalidRequestError, NotFoundError

SCOPES = ("read", "write", "admin")
TOKEN_PREFIX = "hst_"
#: ``last_used_at`` is written at most this often per token (a read is not a write each time).
LAST_USED_RESOLUTION = timedelta(seconds=60)


def scope_rank(scope: str) -> int:
    return SCOPES.index(scope)


def digest(token: str) -> str:
    """The stored form of a token: its SHA-256, hex."""
    return hashlib.sha256(token.encode("utf-8", "surrogatepass")).hexdigest()


@dataclass(frozen=True)
class TokenInfo:
    id: int
    name: str
    scope: str
    created_at: datetime
    last_used_at: datetime | None
    revoked_at: datetime | None


def _info(row: ApiToken) -> TokenInfo:
    return TokenInfo(row.id, row.name, row.scope, row.created_at, row.last_used_at, row.revoked_at)


def create(session: Session, name: str, scope: str) -> tuple[TokenInfo, str]:
    """A new token ``name`` with ``scope``: its record and the token itself (shown once, never stored)."""
    name = name.strip()
    if not name or len(name) > 100:
        raise InvalidRequestError("a token name is 1 to 100 characters", field="name")
    if scope not in SCOPES:
        raise InvalidRequestError(f"scope must be one of {', '.join(SCOPES)}", field="scope")
    token = TOKEN_PREFIX + secrets.token_urlsafe(32)
    row = ApiToken(name=name, scope=scope, token_sha256=digest(token))
    try:
        with session.begin_nested():
            session.add(row)
    except IntegrityError:
        raise ConflictError(f"a token named {name!r} exists already", field="name") from None
    return _info(row), token


def list_tokens(session: Session) -> list[TokenInfo]:
    return [_info(r) for r in session.scalars(select(ApiToken).order_by(ApiToken.id))]


def revoke(session: Session, name: str) -> TokenInfo:
    """Revoke the token called ``name`` (it stops authenticating at once)."""
    row = session.scalars(select(ApiToken).where(ApiToken.name == name)).first()
    if row is None:
        raise NotFoundError(f"no token is named {name!r}", field="name")
    if row.revoked_at is None:
        row.revoked_at = utcnow()
    return _info(row)


def scope_of(session: Session, token: str) -> str | None:
    """The scope a presented token grants (None: unknown or revoked); records its use."""
    if not token.startswith(TOKEN_PREFIX) or len(token) > 200:
        return None
    row = session.scalars(select(ApiToken).where(ApiToken.token_sha256 == digest(token))).first()
    if row is None or row.revoked_at is not None:
        return None
    now = utcnow()
    if row.last_used_at is None or now - _aware(row.last_used_at) >= LAST_USED_RESOLUTION:
        row.last_used_at = now
    return row.scope


def _aware(t: datetime) -> datetime:
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)
