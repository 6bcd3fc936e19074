"""Engine and session factory; SQLite in WAL mode with foreign keys enforced."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event, text
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker


def make_engine(url: str, **kwargs: Any) -> Engine:
    """A SQLAlchemy engine for ``url``.

    SQLite: the file's directory is created, every connection gets ``journal_mode=WAL``,
    ``foreign_keys=ON`` and a busy timeout, and may be used from FastAPI's thread pool.
    PostgreSQL: psycopg 3 with pre-ping.
    """
    u = make_url(url)
    if u.get_backend_name() == "sqlite":
        if u.database and u.database != ":memory:":
            Path(u.database).expanduser().parent.mkdir(parents=True, exist_ok=True)
        connect_args = dict(kwargs.pop("connect_args", {}))
        connect_args.setdefault("check_same_thread", False)
        connect_args.setdefault("timeout", 30)
        engine = create_engine(url, connect_args=connect_args, **kwargs)

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_conn: Any, _record: Any) -> None:
            # pysqlite's own transaction handling would defer BEGIN; let SQLAlchemy drive it
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute("PRAGMA busy_timeout=30000")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.close()

        return engine
    kwargs.setdefault("pool_pre_ping", True)
    return create_engine(url, **kwargs)


def make_sessionmaker(engine: Engine) -> sessionmaker[Session]:
    """Sessions that do not expire objects on commit (responses are built after commit)."""
    maker = sessionmaker(bind=engine, expire_on_commit=False, autoflush=True)

    @event.listens_for(maker, "after_flush")
    def _wrote(session: Session, _ctx: Any) -> None:
        session.info["wrote"] = True

    @event.listens_for(maker, "after_transaction_end")
    def _ended(session: Session, transaction: Any) -> None:
        if transaction.parent is None:
            session.info.pop("wrote", None)

    return maker


#: ``session.info`` key: the session may end its read transaction early (a request's session).
RELEASABLE = "releasable"


def begin_write(session: Session) -> None:
    """Make the session's transaction a real write transaction now (SQLite), before a savepoint.

    pysqlite emits BEGIN only before an INSERT/UPDATE/DELETE: a SAVEPOINT issued after
    plain SELECTs would open a transaction of its own, and its RELEASE would *commit* it,
    whatever the request does afterwards. A no-op UPDATE starts the transaction (and takes
    SQLite's write lock, as the insert would). Nothing to do on PostgreSQL.
    """
    if session.get_bind().dialect.name == "sqlite":
        session.execute(text("UPDATE alembic_version SET version_num = version_num WHERE 1 = 0"))


def release_connection(session: Session) -> bool:
    """Before a long computation: end the session's read-only transaction, returning its pooled connection.

    Only for a session marked ``session.info["releasable"] = True`` (the request sessions
    of :func:`app.api.deps.get_session`) that has written nothing yet and is not inside a
    savepoint: the objects loaded stay usable (``expire_on_commit=False``) and the store
    after the computation runs in a new, short transaction. Elsewhere (``with
    sessionmaker.begin()`` blocks: jobs, the CLI) it does nothing.

    Returns
    -------
    bool
        Whether the connection was released.
    """
    if not session.info.get(RELEASABLE) or session.info.get("wrote") or session.in_nested_transaction():
        return False
    if session.new or session.dirty or session.deleted:
        return False
    if session.in_transaction():
        session.commit()
    # a new transaction at once (it takes a connection only at its first statement), so what
    # follows runs as before: a savepoint is a savepoint, the request's end commits or rolls back
    session.begin()
    return True
