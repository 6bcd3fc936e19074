"""No function in app/ is longer than 100 lines: a longer one does several things at once
(validate, solve, assemble); split it along its stages."""

from __future__ import annotations

import ast
from pathlib import Path

APP = Path(__file__).resolve().parents[1] / "app"
MAX_LINES = 100


def long_functions(source: str, limit: int = MAX_LINES) -> list[tuple[str, int]]:
    """(name, lines) of every function or method in ``source`` longer than ``limit`` lines
    (decorators excluded, docstring and nested functions included)."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            n = (node.end_lineno or node.lineno) - node.lineno + 1
            if n > limit:
                out.append((node.name, n))
    return out


def test_the_check_measures_functions() -> None:
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_LINES))
    assert long_functions(f"def ok():\n{body[: body.rfind(chr(10))]}\n") == []
    assert long_functions(f"def too_long():\n{body}\n") == [("too_long", MAX_LINES + 1)]
    assert long_functions(f"class C:\n    def m(self):\n    {body.replace(chr(10), chr(10) + '    ')}\n") == [
        ("m", MAX_LINES + 1)]


def test_no_function_in_app_is_longer_than_100_lines() -> None:
    found = {}
    for path in sorted(APP.rglob("*.py")):
        for name, n in long_functions(path.read_text(encoding="utf-8")):
            found[f"{path.relative_to(APP.parent)}:{name}"] = n
    assert found == {}, f"split these along their stages: {found}"
