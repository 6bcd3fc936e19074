"""``hilstab db upgrade`` and ``hilstab db current``: the schema, through Alembic migrations."""

from __future__ import annotations

import argparse
import sys

from app.cli.common import EXIT_CHECK_FAILED, EXIT_OK, add_json_flag, emit
from app.cli.settings import load_settings


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("db", help="database schema (upgrade, current)",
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
