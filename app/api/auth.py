"""Bearer-token authentication with scopes, checked from the headers before any body is read.

``HILSTAB_AUTH_MODE=token``: every ``/api/v1`` request needs ``Authorization: Bearer <token>``,
either ``HILSTAB_API_TOKEN`` (admin) or a token made by ``hilstab token create`` (stored as a
SHA-256 hash, :mod:`app.domains.tokens.service`). GET/HEAD need ``read``, other methods
``write``, ``/api/v1/tokens`` ``admin``. A token is never logged: the refusals name the header,
not its value.
"""

from __future__ import annotations

import secrets
from collections.abc import Awaitable, Callable

import anyio
from sqlalchemy.orm import Session, sessionmaker
from starlette.types import Scope

from app.config import Settings
from app.domains.tokens import service as tokens

#: The scope key where the granted scope is left for :func:`app.api.deps.require_token`.
SCOPE_KEY = "hilstab.token_scope"


def required_scope(method: str, path: str) -> str:
    if path.startswith("/api/v1/tokens"):
        return "admin"
    return "read" if method in ("GET", "HEAD") else "write"


def bearer(scope: Scope) -> str | None:
    for k, v in scope.get("headers") or []:
        if k.lower() == b"authorization":
            scheme, _, token = v.decode("latin-1").partition(" ")
            token = token.strip()
            return token if scheme.lower() == "bearer" and token else None
    return None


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

    async def check(method: str, scope: Scope) -> str | None:
        token = bearer(scope)
        if token is None:
            return "this server needs an Authorization: Bearer <token> header"
        granted = await anyio.to_thread.run_sync(lookup, token)
        if granted is None:
            return "the bearer token is not valid (unknown or revoked)"
        need = required_scope(method, scope.get("path", ""))
        if tokens.scope_rank(granted) < tokens.scope_rank(need):
            return f"scope:this token has the {granted!r} scope; {method} here needs {need!r}"
        scope[SCOPE_KEY] = granted
        return None

    return check
