"""``hilstab token create|list|revoke``: scoped API tokens for ``HILSTAB_AUTH_MODE=token``.

``create`` prints the token once (it is stored only as its SHA-256); ``list`` shows names,
scopes and times, never a token; ``revoke`` stops one at once.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from typing import Any

from app.cli.common import EXIT_OK, EXIT_USAGE, CliError, add_json_flag, emit, table
from app.cli.settings import load_settings

SCOPES = ("read", "write", "admin")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "token", help="scoped API tokens (create, list, revoke)",
        description="Manage the bearer tokens of a server run with HILSTAB_AUTH_MODE=token. Scopes: read (GET), "
        "write (also POST/PUT/DELETE), admin (also token management). HILSTAB_API_TOKEN stays an admin token.")
    sub = p.add_subparsers(dest="token_command", metavar="ACTION", required=True, title="actions")
    c = sub.add_parser("create", help="make a token and print it once",
                       description="Make a random token (32 bytes) and print it once; only its SHA-256 is stored.")
    c.add_argument("--name", required=True, help="a unique name (e.g. ci)")
    c.add_argument("--scope", required=True, choices=SCOPES, help="read, write or admin")
    add_json_flag(c)
    c.set_defaults(func=cmd_token, action="create")
    ls = sub.add_parser("list", help="the tokens (names, scopes, times; never the tokens)",
                        description="List the stored tokens and session share links: name, scope, created and "
                                    "last-used times. The tokens themselves are never stored, only their SHA-256.")
    add_json_flag(ls)
    ls.set_defaults(func=cmd_token, action="list", name="", scope="read")
    r = sub.add_parser("revoke", help="revoke a token by name",
                       description="Revoke a token by its name: requests with it are refused from then on.")
    r.add_argument("name", help="the token's name")
    add_json_flag(r)
    r.set_defaults(func=cmd_token, action="revoke", scope="read")


def _human(result: Mapping[str, Any], action: str) -> str:
    if action == "create":
        return (f"{result['token']}\n"
                f"(token {result['name']!r}, scope {result['scope']}: shown once, only its hash is stored)")
    if action == "revoke":
        return f"revoked {result['name']!r} at {result['revoked_at']}"
    rows = [[t["name"], t["scope"] if t.get("session_id") is None else f"read (session {t['session_id']})",
             t["created_at"], t["last_used_at"] or "-", t["revoked_at"] or "-"] for t in result["tokens"]]
    return table(["name", "scope", "created", "last used", "revoked"], rows) if rows else "no tokens"


def cmd_token(args: argparse.Namespace) -> int:
    from app.api.admin import token_operation
    from app.db import migrate

    try:
        result = token_operation(load_settings(), args.action, args.name, args.scope)
    except migrate.SchemaBehindError as exc:
        print(f"hilstab token: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except Exception as exc:  # a service refusal (taken or unknown name): its words, exit 2
        detail = getattr(exc, "detail", None)
        if detail is None:
            raise
        raise CliError(str(detail)) from None
    emit(result, args.json, lambda r: _human(r, args.action))
    return EXIT_OK
