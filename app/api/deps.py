"""FastAPI dependencies: the session that owns the transaction, settings, the token check."""

from __future__ import annotations

import secrets
from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Request
from sqlalchemy.orm import Session

from app.api.auth import SCOPE_KEY
from app.api.guard import CANCEL_KEY
from app.config import Settings
from app.db.session import RELEASABLE
from app.domains.errors import UnauthorizedError


def get_settings_dep(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


def get_session(request: Request) -> Iterator[Session]:
    """One session per request: commit when the endpoint returns, roll back when it raises.

    ``scope="function"`` (below) runs the commit before the response is sent, so a failed
    commit becomes an error answer rather than a 201 for data that was never stored.
    """
    session: Session = request.app.state.sessionmaker()
    session.info[RELEASABLE] = True  # no connection held while an analysis computes (release_connection)
    try:
        yield session
        cancel = request.scope.get(CANCEL_KEY)
        if cancel is not None and cancel.is_set():
            # the client went away or was answered 503 (time limit): store nothing
            session.rollback()
            return
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()


SessionDep = Annotated[Session, Depends(get_session, scope="function")]
SettingsDep = Annotated[Settings, Depends(get_settings_dep)]


def require_token(request: Request) -> None:
    """With ``HILSTAB_AUTH_MODE=token``, every ``/api/v1`` call needs ``Authorization: Bearer <token>``."""
    settings: Settings = request.app.state.settings
    if settings.AUTH_MODE == "none" or request.scope.get(SCOPE_KEY) is not None:
        return  # no auth, or the guard checked the token and its scope before the body was read
    header = request.headers.get("authorization", "")
    scheme, _, token = header.partition(" ")
    if scheme.lower() != "bearer" or not token:
        raise UnauthorizedError("this server needs an Authorization: Bearer <token> header", field="Authorization")
    if not secrets.compare_digest(token.strip().encode(), settings.API_TOKEN.encode()):
        raise UnauthorizedError("the bearer token is not valid", field="Authorization")
