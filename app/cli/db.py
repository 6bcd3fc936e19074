"""``hilstab db upgrade|current|backup|restore``: the schema (Alembic migrations) and copies of the database."""

from __future__ import annotations

import argparse
import sys

from app.cli.common import EXIT_CHECK_FAILED, EXIT_OK, add_json_flag, emit
from app.cli.settings import load_settings


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("db", help="database schema and backups (upgrade, current, backup, restore)",
                              description="Manage the database schema (HILSTAB_DATABASE_URL) through the Alembic "
                              "migrations: upgrade runs them, current shows where the database is.")
    sub = p.add_subparsers(dest="db_command", metavar="ACTION", required=True, title="actions")
    up = sub.add_parser(
        "upgrade", help="run the migrations up to the newest schema (or --revision)",
        description="Apply the Alembic migrations to the database (HILSTAB_DATABASE_URL) up to the newest "
        "schema, or to --revision; a database already there is left as it is. Prints what changed on stderr.")
    up.add_argument("--revision", default="head", help="target revision (default head)")
    up.set_defaults(func=cmd_upgrade)
    cur = sub.add_parser(
        "current", help="show the database's schema revision; exit 1 if it is behind",
        description="Print the database's schema revision and the newest one the code knows; exit 1 when the "
        "database is behind (run `hilstab db upgrade`).")
    add_json_flag(cur)
    cur.set_defaults(func=cmd_current)
    bk = sub.add_parser(
        "backup", help="copy the database to FILE (SQLite online backup; PostgreSQL: prints the pg_dump command)",
        description="SQLite: a consistent copy through the online backup API, safe while the server runs. "
        "PostgreSQL: prints the pg_dump command to run (pg_dump --format=custom --no-owner --file=FILE URL).")
    bk.add_argument("file", help="the backup file to write (must not exist)")
    bk.set_defaults(func=cmd_backup)
    rs = sub.add_parser(
        "restore", help="replace the database by the backup FILE (stop the server first)",
        description="SQLite: copies the backup back into the configured database. PostgreSQL: prints the "
        "pg_restore command (pg_restore --clean --if-exists --no-owner --dbname=URL FILE).")
    rs.add_argument("file", help="a file written by `hilstab db backup`")
    rs.set_defaults(func=cmd_restore)


def _backup_or_restore(args: argparse.Namespace, restore: bool) -> int:
    from pathlib import Path

    from app.cli.common import CliError
    from app.db import backup

    settings = load_settings()
    url = settings.database_url
    if not settings.is_sqlite:
        dump, load = backup.pg_commands(url, args.file)
        print(load if restore else dump)
        print("PostgreSQL: run the command above (the server's own pg_dump/pg_restore version)", file=sys.stderr)
        return EXIT_OK
    try:
        pages = (backup.restore if restore else backup.backup)(url, Path(args.file))
    except backup.BackupError as exc:
        raise CliError(str(exc)) from None
    print(f"{'restored' if restore else 'backed up'} {pages} pages {'from' if restore else 'to'} {args.file}",
          file=sys.stderr)
    return EXIT_OK


def cmd_backup(args: argparse.Namespace) -> int:
    return _backup_or_restore(args, restore=False)


def cmd_restore(args: argparse.Namespace) -> int:
    return _backup_or_restore(args, restore=True)


def cmd_upgrade(args: argparse.Namespace) -> int:
    from app.db import migrate
    from app.db.session import make_engine

    settings = load_settings()
    engine = make_engine(settings.database_url)
    try:
        before = migrate.current_revision(engine)
        migrate.upgrade(engine, args.revision)
        after = migrate.current_revision(engine)
    finally:
        engine.dispose()
    where = settings.database_url.split("@")[-1]
    if before == after:
        print(f"{where}: already at schema revision {after}", file=sys.stderr)
    else:
        print(f"{where}: upgraded from {before or 'empty'} to {after}", file=sys.stderr)
    return EXIT_OK


def cmd_current(args: argparse.Namespace) -> int:
    from app.db import migrate
    from app.db.session import make_engine

    settings = load_settings()
    engine = make_engine(settings.database_url)
    try:
        current = migrate.current_revision(engine)
    finally:
        engine.dispose()
    head = migrate.head_revision()
    result = {"database": settings.database_url.split("@")[-1], "current": current, "head": head,
              "up_to_date": current == head}
    emit(result, args.json, lambda r: f"{r['database']}: schema {r['current'] or 'empty'} (newest {r['head']})"
         + ("" if r["up_to_date"] else "; run `hilstab db upgrade`"))
    return EXIT_OK if current == head else EXIT_CHECK_FAILED
