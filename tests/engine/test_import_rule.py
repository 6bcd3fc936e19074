"""The engine is a pure numerical library: no web, database, settings or service imports.

``lint-imports`` (run by scripts/test.sh) enforces the contract in pyproject.toml on the
import graph; this test checks the same rule from the source text, so that a plain
``pytest`` run catches a violation too.
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
ENGINE = REPO / "app" / "engine"


def forbidden_modules() -> list[str]:
    config = tomllib.loads((REPO / "pyproject.toml").read_text())
    (contract,) = [c for c in config["tool"]["importlinter"]["contracts"] if c.get("source_modules") == ["app.engine"]]
    return list(contract["forbidden_modules"])


def violations(source: str, forbidden: list[str], module: str = "app.engine.x") -> list[str]:
    found = []
    package = module.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(source)):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                names = [".".join(base + ([node.module] if node.module else []))]
            else:
                names = [node.module or ""]
        for name in names:
            if any(name == f or name.startswith(f + ".") for f in forbidden):
                found.append(f"line {node.lineno}: {name}")
    return found


def test_the_checker_catches_forbidden_imports() -> None:
    forbidden = forbidden_modules()
    assert "fastapi" in forbidden and "sqlalchemy" in forbidden and "app.db" in forbidden
    assert violations("import numpy\nfrom scipy import linalg\n", forbidden) == []
    assert violations("from fastapi import FastAPI\n", forbidden) == ["line 1: fastapi"]
    assert violations("def f():\n    import sqlalchemy.orm\n", forbidden) == ["line 2: sqlalchemy.orm"]
    assert violations("from ...db import tables\n", forbidden, "app.engine.diagnose.x") == ["line 1: app.db"]


def test_no_engine_module_imports_the_service() -> None:
    forbidden = forbidden_modules()
    bad = {}
    for path in sorted(ENGINE.rglob("*.py")):
        module = ".".join(path.relative_to(REPO).with_suffix("").parts)
        found = violations(path.read_text(encoding="utf-8"), forbidden, module)
        if found:
            bad[str(path.relative_to(REPO))] = found
    assert bad == {}, f"the engine must stay pure: {bad}"


def test_no_cli_module_imports_domain_code() -> None:
    """The CLI calls the engine (the same functions as the services), never a domain directly."""
    config = tomllib.loads((REPO / "pyproject.toml").read_text())
    (contract,) = [c for c in config["tool"]["importlinter"]["contracts"] if c.get("source_modules") == ["app.cli"]]
    assert contract["forbidden_modules"] == ["app.domains"]
    assert violations("from app.domains.models import seed\n", ["app.domains"], "app.cli.x") == [
        "line 1: app.domains.models"]
    bad = {}
    for path in sorted((REPO / "app" / "cli").rglob("*.py")):
        module = ".".join(path.relative_to(REPO).with_suffix("").parts)
        found = violations(path.read_text(encoding="utf-8"), ["app.domains"], module)
        if found:
            bad[str(path.relative_to(REPO))] = found
    assert bad == {}, f"the CLI must not import domain code: {bad}"
