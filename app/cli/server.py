"""``hilstab serve``: run the HTTP service (uvicorn) on the configured database."""

from __future__ import annotations

import argparse
import sys

from app.cli.common import EXIT_OK, EXIT_USAGE
from app.cli.settings import load_settings


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "serve", help="run the HTTP API",
        description="Serve the API on HOST:PORT. The database is HILSTAB_DATABASE_URL (default: a SQLite "
        "file in HILSTAB_DATA_DIR); it must be at the current schema (`hilstab db upgrade`) unless "
        "--upgrade or HILSTAB_AUTO_UPGRADE=true.",
    )
    p.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    p.add_argument("--upgrade", action="store_true", help="run pending migrations first")
    p.add_argument("--no-seed", action="store_true", help="do not import the reference models into a new database")
    p.add_argument("--workers", type=int, default=1, help="uvicorn worker processes (default 1)")
    p.add_argument("--insecure-no-auth", action="store_true",
                   help="serve a non-loopback address with HILSTAB_AUTH_MODE=none (anyone who can reach it may "
                   "write); refused without this flag")
    p.set_defaults(func=cmd_serve)


LOOPBACK = ("127.0.0.1", "localhost", "::1", "[::1]")


def is_loopback(host: str) -> bool:
    """Whether a bind address is reachable from this machine only (127.0.0.0/8, ::1, localhost)."""
    import ipaddress

    h = host.strip().strip("[]").lower()
    if h == "localhost":
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from app.api.app import create_app
    from app.db import migrate
    from app.db.session import make_engine

    updates: dict[str, object] = {}
    if args.upgrade:
        updates["AUTO_UPGRADE"] = True
    if args.no_seed:
        updates["SEED_ON_START"] = False
    settings = load_settings(**updates)
    if settings.AUTH_MODE == "none" and not is_loopback(args.host) and not args.insecure_no_auth:
        print(f"hilstab serve: refusing to serve {args.host} without authentication: anyone who can reach it could "
              "write. Set HILSTAB_AUTH_MODE=token with HILSTAB_API_TOKEN (and `hilstab token create`), list the "
              "server's names in HILSTAB_ALLOWED_HOSTS, or pass --insecure-no-auth.", file=sys.stderr)
        return EXIT_USAGE
    # check here too, so that a schema that is behind gives one clear line, not a traceback
    engine = make_engine(settings.database_url)
    try:
        migrate.check_schema(engine, auto_upgrade=settings.AUTO_UPGRADE)
    except migrate.SchemaBehindError as exc:
        print(f"hilstab serve: {exc}", file=sys.stderr)
        return EXIT_USAGE
    finally:
        engine.dispose()
    print(f"hilstab: serving {settings.database_url.split('@')[-1]} on http://{args.host}:{args.port}", file=sys.stderr)
    if args.workers > 1:
        # workers import the app themselves and read the same HILSTAB_* environment
        import os

        for key, value in updates.items():
            os.environ[f"HILSTAB_{key}"] = str(value).lower()
        uvicorn.run("app.api.app:create_app", factory=True, host=args.host, port=args.port, workers=args.workers,
                    log_level=settings.LOG_LEVEL)
    else:
        uvicorn.run(create_app(settings), host=args.host, port=args.port, log_level=settings.LOG_LEVEL)
    return EXIT_OK
