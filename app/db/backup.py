"""``hilstab db backup FILE`` / ``hilstab db restore FILE``.

SQLite: the online backup API (``sqlite3.Connection.backup``), a consistent copy taken
page by page while the server keeps running (WAL readers are not blocked); restore copies
the file back the same way into the configured database (stop the server first). The
copy is checked with ``PRAGMA integrity_check``.

PostgreSQL: the documented tools, run by the operator, because a dump must come from the
server's own version of ``pg_dump``::

    pg_dump --format=custom --no-owner --file=FILE "$URL"        # backup
    pg_restore --clean --if-exists --no-owner --dbname="$URL" FILE  # restore

(``$URL`` is ``HILSTAB_DATABASE_URL`` without ``+psycopg``). :func:`pg_commands` prints them.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

from sqlalchemy.engine import make_url


class BackupError(RuntimeError):
    """A backup or restore that cannot be done (the words say why)."""


def sqlite_path(url: str) -> Path | None:
    u = make_url(url)
    if u.get_backend_name() != "sqlite":
        return None
    if not u.database or u.database == ":memory:":
        raise BackupError("an in-memory SQLite database cannot be backed up")
    return Path(u.database).expanduser()


def pg_commands(url: str, file: str) -> tuple[str, str]:
    """The ``pg_dump`` and ``pg_restore`` command lines for ``url`` (password left to PGPASSWORD/.pgpass)."""
    u = make_url(url).set(drivername="postgresql", password=None)
    plain = u.render_as_string(hide_password=False)
    return (f'pg_dump --format=custom --no-owner --file={file} "{plain}"',
            f'pg_restore --clean --if-exists --no-owner --dbname="{plain}" {file}')


def _copy(src: Path, dst: Path) -> int:
    """Online-backup ``src`` into ``dst`` (replaced); the pages copied."""
    if not src.is_file():
        raise BackupError(f"{src}: no such database file")
    source = sqlite3.connect(f"file:{src}?mode=ro", uri=True)
    try:
        target = sqlite3.connect(str(dst))
        try:
            source.backup(target, pages=1024)
            ok = target.execute("PRAGMA integrity_check").fetchone()[0]
            if ok != "ok":
                raise BackupError(f"{dst}: the copy failed its integrity check ({ok})")
            pages = int(target.execute("PRAGMA page_count").fetchone()[0])
        finally:
            target.close()
    finally:
        source.close()
    return pages


def backup(url: str, file: Path) -> int:
    """Copy the SQLite database of ``url`` to ``file`` (which must not exist); the pages copied."""
    src = sqlite_path(url)
    if src is None:
        raise BackupError("PostgreSQL: use pg_dump (see `hilstab db backup --help`)")
    if file.exists():
        raise BackupError(f"{file}: exists already; choose a new file")
    file.parent.mkdir(parents=True, exist_ok=True)
    return _copy(src, file)


def restore(url: str, file: Path) -> int:
    """Replace the SQLite database of ``url`` by the backup ``file``; the pages copied."""
    dst = sqlite_path(url)
    if dst is None:
        raise BackupError("PostgreSQL: use pg_restore (see `hilstab db restore --help`)")
    if not file.is_file():
        raise BackupError(f"{file}: no such backup file")
    try:
        check = sqlite3.connect(f"file:{file}?mode=ro", uri=True)
        try:
            check.execute("SELECT 1 FROM alembic_version").fetchall()
        finally:
            check.close()
    except sqlite3.DatabaseError as exc:
        raise BackupError(f"{file}: not a hilstab SQLite backup ({exc})") from None
    dst.parent.mkdir(parents=True, exist_ok=True)
    return _copy(file, dst)
