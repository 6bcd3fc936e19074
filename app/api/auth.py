"""Bearer-token authentication with scopes, checked from the headers before any body is read.

``HILSTAB_AUTH_MODE=token``: every ``/api/v1`` request needs ``Authorization: Bearer <token>``,
either ``HILSTAB_API_TOKEN`` (admin) or a token made by ``hilstab token create`` or
``POST /api/v1/tokens`` (stored as a SHA-256 hash, :mod:`app.domains.tokens.service`).
GET/HEAD need ``read``, other methods ``write``, ``/api/v1/tokens`` ``admin``.

A session share link is its own credential: ``/api/v1/shared-sessions/{token}`` passes
without a bearer token when ``{token}`` is a live share link (the endpoint then serves that
one session and refuses writes); a share link sent as a bearer token opens nothing.

A token is never logged: the refusals name the header, not its value, and
:class:`RedactTokens` blanks share tokens out of the access log's paths.
"""

from __future__ import annotations

import logging
import re
import secrets
from collections.abc import Awaitable, Callable

import anyio
from sqlalchemy.orm import Session, sessionmaker
from starlette.types import Scope

from app.config import Settings
from app.domains.tokens import service as tokens

#: The scope key where the granted scope is left for :func:`app.api.deps.require_token`.
SCOPE_KEY = "hilstab.token_scope"
#: The granted "scope" of a request let through by a share link in its path.
SHARE_GRANT = "share"

SHARED_PREFIX = "/api/v1/shared-sessions/"
#: A share token in a path (``/ui/shared/T``, ``/api/v1/shared-sessions/T``): what the log shows instead.
_SHARE_IN_PATH = re.compile(r"(/shared(?:-sessions)?/)[^/?#\s\"]+")
REDACTED = "<share-token>"


def required_scope(method: str, path: str) -> str:
    """The scope ``method path`` needs: admin for token management, read for GET/HEAD, else write."""
    if path == "/api/v1/tokens" or path.startswith("/api/v1/tokens/"):
        return "admin"
    return "read" if method in ("GET", "HEAD") else "write"


def bearer(scope: Scope) -> str | None:
    """The bearer token of the request's ``Authorization`` header (None: none given)."""
    for k, v in scope.get("headers") or []:
        if k.lower() == b"authorization":
            scheme, _, token = v.decode("latin-1").partition(" ")
            token = token.strip()
            return token if scheme.lower() == "bearer" and token else None
    return None


def shared_token_in_path(path: str) -> str | None:
    """``{token}`` of ``/api/v1/shared-sessions/{token}`` (one segment), else None."""
    if not path.startswith(SHARED_PREFIX):
        return None
    rest = path[len(SHARED_PREFIX):]
    return rest if rest and "/" not in rest else None


def make_token_check(settings: Settings,
                     make_session: sessionmaker[Session]) -> Callable[[str, Scope], Awaitable[str | None]]:
    """The guard's check: None when the request may go on, else why not (``scope:`` prefix: 403)."""

    def lookup(token: str) -> str | None:
        if settings.API_TOKEN and secrets.compare_digest(token.encode("utf-8", "surrogatepass"),
                                                         settings.API_TOKEN.encode()):
            return "admin"
        if not token.startswith(tokens.TOKEN_PREFIX):
            return None
        with make_session.begin() as session:
            return tokens.scope_of(session, token)

    def share_opens(token: str) -> bool:
        with make_session() as session:  # read only: the endpoint records the link's use
            return tokens.shared_session_id(session, token, record_use=False) is not None

    async def check(method: str, scope: Scope) -> str | None:
        path = scope.get("path", "")
        shared = shared_token_in_path(path)
        if shared is not None and await anyio.to_thread.run_sync(share_opens, shared):
            scope[SCOPE_KEY] = SHARE_GRANT  # this path serves only the link's own session, read only
            return None
        token = bearer(scope)
        if token is None:
            return "this server needs an Authorization: Bearer <token> header"
        granted = await anyio.to_thread.run_sync(lookup, token)
        if granted is None:
            return "the bearer token is not valid (unknown or revoked)"
        need = required_scope(method, path)
        if tokens.scope_rank(granted) < tokens.scope_rank(need):
            return f"scope:this token has the {granted!r} scope; {method} here needs {need!r}"
        scope[SCOPE_KEY] = granted
        return None

    return check


def redact(text: str) -> str:
    """``text`` with every share token in a path replaced by ``<share-token>``."""
    return _SHARE_IN_PATH.sub(lambda m: m.group(1) + REDACTED, text)


class RedactTokens(logging.Filter):
    """A log filter that blanks share tokens out of paths (uvicorn's access log prints the path)."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.msg, str) and "/shared" in record.msg:
            record.msg = redact(record.msg)
        if isinstance(record.args, tuple):
            record.args = tuple(redact(a) if isinstance(a, str) and "/shared" in a else a for a in record.args)
        return True


def install_log_redaction(logger_names: tuple[str, ...] = ("uvicorn.access", "uvicorn.error", "hilstab", "hilstab.api")) -> None:
    """Attach one :class:`RedactTokens` to each named logger (idempotent)."""
    for name in logger_names:
        logger = logging.getLogger(name)
        if not any(isinstance(f, RedactTokens) for f in logger.filters):
            logger.addFilter(RedactTokens())
