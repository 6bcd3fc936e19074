"""Every ``app.engine...`` name the docs mention can be imported (the engine was regrouped;
a doc pointing at a module or function that moved would send a reader nowhere)."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = sorted([*REPO.glob("docs/*.md"), REPO / "README.md"])
NAME = re.compile(r"\bapp\.engine(?:\.[A-Za-z_][A-Za-z0-9_]*)+")


def _mutant_name(text: str, m: re.Match[str]) -> bool:
    """A mutmut mutant name (``app.engine.x.y.x_fn__mutmut_3``, ``...xǁClassǁmethod...``, globs with
    ``*``) in docs/testing.md: it names a mutant of the code, not the code."""
    last = m.group(0).rsplit(".", 1)[-1]
    follows = text[m.end():m.end() + 1]
    return (last == "x" or last.startswith("x_")) and ("__mutmut" in last or follows in ("ǁ", "*", ""))


def referenced_names() -> list[str]:
    names = set()
    for path in DOCS:
        text = path.read_text(encoding="utf-8")
        names.update(m.group(0) for m in NAME.finditer(text) if not _mutant_name(text, m))
    return sorted(names)


def resolve(dotted: str) -> object:
    """The module, or the attribute of the longest importable module prefix."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attr in parts[cut:]:
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(dotted)


def test_the_docs_name_engine_code() -> None:
    assert "app.engine.stability.bmax.b_max" in referenced_names()


@pytest.mark.parametrize("dotted", referenced_names())
def test_a_name_in_the_docs_resolves(dotted: str) -> None:
    resolve(dotted)
