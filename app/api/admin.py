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
