"""``hilstab seed``: store the published reference models (eq. 5.14, eq. 5.20) that are missing."""

from __future__ import annotations

import argparse
import sys

from app.cli.common import EXIT_OK, EXIT_USAGE, add_json_flag, emit
from app.cli.settings import load_settings


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "seed", help="store the published reference models",
        description="Store the reference models eq-5.14-fe-reduced, eq-5.14-as-printed and eq-5.20-identified "
        "in the database, skipping those already stored (idempotent).",
    )
    add_json_flag(p)
    p.set_defaults(func=cmd_seed)


def cmd_seed(args: argparse.Namespace) -> int:
    from app.api.admin import seed_database
    from app.db import migrate

    try:
        result = seed_database(load_settings())
    except migrate.SchemaBehindError as exc:
        print(f"hilstab seed: {exc}", file=sys.stderr)
        return EXIT_USAGE
    emit(result, args.json, lambda r: "\n".join(
        [f"stored {n}" for n in r["created"]] + [f"already present: {n}" for n in r["already_present"]]))
    return EXIT_OK
