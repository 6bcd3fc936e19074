"""``hilstab``: the command line.

Each topic module in :data:`COMMANDS` exposes ``register(subparsers)``, adding its verbs
with ``set_defaults(func=handler)``; a handler takes the parsed arguments and returns the
exit code (``app.cli.common``: 0 success, 1 a check failed, 2 bad usage or input).
Add a topic by appending its module to COMMANDS.

Start-up cost: building the parser imports every topic module, so a topic module imports
only what ``register`` needs (argparse, app.cli.common, light constants) at module level;
the engine, cvxpy, matplotlib, dask, SQLAlchemy and the like are imported inside the
handlers that use them. ``tests/cli/test_startup.py`` checks it.
"""

from __future__ import annotations

import argparse
import sys
from types import ModuleType

import app
import app.cli.export as files_cli
import app.cli.jobs as jobs_cli
from app.cli import (
    approve,
    db,
    diagnosis,
    identification,
    models,
    rig,
    seed,
    server,
    stability,
    synthesis,
    token,
)
from app.cli.common import EXIT_USAGE, CliError
from app.engine.core.errors import EngineError

COMMANDS: list[ModuleType] = [
    server,
    db,
    seed,
    models,
    rig,
    synthesis,
    diagnosis,
    identification,
    stability,
    approve,
    files_cli,
    jobs_cli,
    token,
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hilstab",
        description="Controller design and chatter stability for a hardware-in-the-loop machining-emulation rig. "
        "Exit codes: 0 success, 1 a check failed, 2 bad usage or bad input.",
    )
    parser.add_argument("--version", action="version", version=f"hilstab {app.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in COMMANDS:
        module.register(sub)
    _remember_parsers(parser)
    return parser


def _remember_parsers(parser: argparse.ArgumentParser) -> None:
    """Give every (sub)command's parser itself as the default ``_parser``, so that an error
    found after parsing prints the usage of the verb that was called, not hilstab's."""
    parser.set_defaults(_parser=parser)
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                _remember_parsers(sub)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:  # the deepest verb parsed names them, with its own usage (exit 2)
        args._parser.error(f"unrecognized arguments: {' '.join(extra)}")
    name = f"hilstab {args.command}"
    try:
        code: int = args.func(args)
    except CliError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except EngineError as exc:
        where = f" ({exc.field})" if exc.field else ""
        print(f"{name}: error: {exc.code}{where}: {exc.detail}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0
    except Exception as exc:
        reason = _database_error(exc)
        if reason is None:
            raise
        print(f"{name}: error: cannot use the database ({reason}); check HILSTAB_DATABASE_URL", file=sys.stderr)
        return EXIT_USAGE
    return code


def _database_error(exc: Exception) -> str | None:
    """The first line of a SQLAlchemy ``OperationalError``'s reason, else None.

    SQLAlchemy is looked up in :data:`sys.modules`, not imported: a verb that raised one has
    imported it, and the verbs that never touch a database do not pay for importing it.
    """
    sa_exc = sys.modules.get("sqlalchemy.exc")
    if sa_exc is None or not isinstance(exc, sa_exc.OperationalError):
        return None
    return str(exc.orig).strip().splitlines()[0] if exc.orig is not None else str(exc)


if __name__ == "__main__":
    sys.exit(main())
