"""The committed OpenAPI document: ``python -m app.api.openapi`` regenerates openapi/openapi.json.

``python -m app.api.openapi --check`` exits 1 when the committed file is stale (the test
suite does the same check). How the document is made: :mod:`app.api.openapi_doc`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from app.api.app import create_app
from app.config import Settings

OPENAPI_PATH = Path(__file__).resolve().parents[2] / "openapi" / "openapi.json"


def render() -> str:
    """The OpenAPI document of the app, as committed (sorted keys, 2-space indent)."""
    app = create_app(Settings(DATABASE_URL="sqlite://", SEED_ON_START=False))
    return json.dumps(app.openapi(), indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m app.api.openapi", description=__doc__)
    parser.add_argument("--check", action="store_true", help="exit 1 if the committed file is stale")
    parser.add_argument("--output", type=Path, default=OPENAPI_PATH, help="where to write the document")
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        current = args.output.read_text(encoding="utf-8") if args.output.exists() else ""
        if current != text:
            print(f"{args.output} is stale: run `python -m app.api.openapi`", file=sys.stderr)
            return 1
        return 0
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(text, encoding="utf-8")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
