"""Service operations the command line runs on the application's database (``hilstab seed``).

The CLI's file verbs call the engine directly; its service verbs (``serve``, ``seed``) go
through the application, as the server does, so the CLI imports no domain code itself
(an import-linter contract in ``pyproject.toml``).
"""

from __future__ import annotations

from typing import Any

from app.config import Settings
from app.db import migrate
from app.db.session import make_engine, make_sessionmaker
from app.domains.models.seed import reference_models, seed_reference_models


def seed_database(settings: Settings) -> dict[str, Any]:
    """Store the published reference models the database lacks (by name); idempotent.

    Returns ``{"created": [names], "already_present": [names]}``.

    Raises
    ------
    app.db.migrate.SchemaBehindError
        The database is not at the code's schema (``hilstab db upgrade``).
    """
    engine = make_engine(settings.database_url)
    try:
        migrate.check_schema(engine)
        with make_sessionmaker(engine).begin() as session:
            created = seed_reference_models(session)
    finally:
        engine.dispose()
    names = [m.name for m in reference_models()]
    return {"created": created, "already_present": [n for n in names if n not in created]}


def _token_dict(info: Any) -> dict[str, Any]:
    def iso(t: Any) -> str | None:
        return None if t is None else t.isoformat()

    return {"id": info.id, "name": info.name, "scope": info.scope, "created_at": iso(info.created_at),
            "last_used_at": iso(info.last_used_at), "revoked_at": iso(info.revoked_at), "session_id": info.session_id}


def token_operation(settings: Settings, action: str, name: str = "", scope: str = "read") -> dict[str, Any]:
    """``create`` (returns the token once, under ``"token"``), ``list`` or ``revoke`` a scoped API token.

    Raises
    ------
    app.domains.errors.ServiceError
        A taken name (409), an unknown one (404), a bad scope or name (422).
    app.db.migrate.SchemaBehindError
        The database is not at the code's schema.
    """
    from app.domains.tokens import service as tokens

    engine = make_engine(settings.database_url)
    try:
        migrate.check_schema(engine)
        with make_sessionmaker(engine).begin() as session:
            if action == "create":
                info, token = tokens.create(session, name, scope)
                return {**_token_dict(info), "token": token}
            if action == "revoke":
                return _token_dict(tokens.revoke(session, name))
            return {"tokens": [_token_dict(t) for t in tokens.list_tokens(session)]}
    finally:
        engine.dispose()
