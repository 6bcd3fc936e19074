"""Database fixtures shared by the API and CLI tests.

Every test gets a fresh database built by the Alembic migrations (never ``create_all``):

* SQLite: the migrations run once per session into a template file; each test gets a
  copy of it (a new file, so nothing can leak between tests);
* PostgreSQL: the migrations run once per session into a schema of its own
  (``hilstab_test_<random>`` in the database of ``HILSTAB_TEST_POSTGRES_URL``, default
  ``postgresql+psycopg://postgres@127.0.0.1:5432/test``); before each test every table is
  truncated (identities restarted). The schema is dropped at the end.

PostgreSQL tests skip when the server is unreachable, except under ``CI=true``, where
they fail: CI must test both backends.
"""

from __future__ import annotations

import os
import shutil
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from urllib.parse import quote

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from app.db import migrate
from app.db.base import Base
from app.db.session import make_engine

BACKENDS = ["sqlite", "postgresql"]
PG_URL = os.environ.get("HILSTAB_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test")
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
# Starlette's TestClient sends "Host: testserver": allowed in tests only (the default is loopback names)
os.environ.setdefault("HILSTAB_ALLOWED_HOSTS", '["localhost", "127.0.0.1", "::1", "testserver"]')


def _table_names() -> list[str]:
    import app.db.tables  # noqa: F401

    return [t.name for t in Base.metadata.sorted_tables]


@pytest.fixture(scope="session")
def sqlite_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A SQLite file migrated to head, copied for each test."""
    path = tmp_path_factory.mktemp("sqlite-template") / "template.sqlite3"
    engine = make_engine(f"sqlite:///{path}")
    migrate.upgrade(engine)
    with engine.connect() as conn:
        conn.exec_driver_sql("PRAGMA wal_checkpoint(TRUNCATE)")
    engine.dispose()
    return path


@pytest.fixture(scope="session")
def postgres_schema_url() -> Iterator[str]:
    """A URL whose connections use a fresh schema migrated to head."""
    try:
        admin = create_engine(PG_URL, connect_args={"connect_timeout": 3})
        with admin.connect() as conn:
            conn.execute(text("SELECT 1"))
    except Exception as exc:
        message = f"PostgreSQL at {make_url(PG_URL).render_as_string(hide_password=True)} is unreachable: {exc}"
        if IN_CI:
            pytest.fail(message + " (CI=true: the PostgreSQL tests must run)", pytrace=False)
        pytest.skip(message)
    schema = f"hilstab_test_{uuid.uuid4().hex[:12]}"
    with admin.begin() as conn:
        conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    sep = "&" if "?" in PG_URL else "?"
    url = f"{PG_URL}{sep}options={quote(f'-csearch_path={schema}')}"
    engine = make_engine(url)
    try:
        migrate.upgrade(engine)
        engine.dispose()
        yield url
    finally:
        engine.dispose()
        with admin.begin() as conn:
            conn.execute(text(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE'))
        admin.dispose()


@pytest.fixture(params=BACKENDS)
def database_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """A fresh, migrated database for one test, on each backend."""
    if request.param == "sqlite":
        template: Path = request.getfixturevalue("sqlite_template")
        target = tmp_path / "hilstab.sqlite3"
        shutil.copyfile(template, target)
        return f"sqlite:///{target}"
    url: str = request.getfixturevalue("postgres_schema_url")
    engine = make_engine(url)
    try:
        with engine.begin() as conn:
            conn.execute(text("TRUNCATE " + ", ".join(f'"{t}"' for t in _table_names()) + " RESTART IDENTITY CASCADE"))
    finally:
        engine.dispose()
    return url


@pytest.fixture
def row_counts(database_url: str) -> Iterator[Callable[[], dict[str, int]]]:
    """``row_counts()`` -> rows per table, to check that a refused request wrote nothing."""
    engine = make_engine(database_url)

    def counts() -> dict[str, int]:
        with engine.connect() as conn:
            return {t: int(conn.execute(text(f'SELECT COUNT(*) FROM "{t}"')).scalar_one()) for t in _table_names()}

    yield counts
    engine.dispose()
