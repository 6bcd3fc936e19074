"""Nothing under app/ that can be served loads from a CDN or another host.

Every served page must work offline. This scans every file under app/ (templates, static
files, JSON, and the Python that builds pages, e.g. a figure's HTML): a URL on a CDN host
anywhere, a plotly/MathJax "cdn" include, and in templates and static files any URL from
another host in a loading position (``src=``, a stylesheet or preload ``href=``, CSS
``url()``/``@import``, a JS ``import``/``fetch``/``importScripts``). Links a person clicks
(``<a href>``) and XML namespaces are not loads and are allowed. The served /docs and
/redoc pages are checked over HTTP in tests/api/test_docs_offline.py.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
APP = REPO / "app"
PAGE_SUFFIXES = {".html", ".htm", ".j2", ".jinja", ".jinja2", ".css", ".js", ".mjs", ".svg", ".map"}
TEXT_SUFFIXES = PAGE_SUFFIXES | {".py", ".json", ".txt", ".md", ".toml", ".yaml", ".yml"}

CDN_HOST = re.compile(
    r"(?:https?:)?//(?:[\w-]+\.)*(?:[\w-]*cdn[\w-]*|jsdelivr|unpkg|cdnjs|googleapis|gstatic|"
    r"bootstrapcdn|jquery|plot\.ly|polyfill|fontawesome|kit\.fontawesome|cloudflare)\.?[\w.-]*",
    re.I)
CDN_INCLUDE = re.compile(r"include_(?:plotlyjs|mathjax)\s*=\s*['\"](?:cdn|require|https?:)", re.I)
FOREIGN = r"(?:https?:)?//[A-Za-z0-9.-]+"
LOADS = [
    re.compile(rf"""\bsrc(?:set)?\s*=\s*["']?\s*{FOREIGN}""", re.I),
    re.compile(rf"""<link\b[^>]*\bhref\s*=\s*["']?\s*{FOREIGN}""", re.I | re.S),
    re.compile(rf"""\burl\(\s*["']?\s*{FOREIGN}""", re.I),
    re.compile(rf"""@import\s+(?:url\()?\s*["']?\s*{FOREIGN}""", re.I),
    re.compile(rf"""\bimport\s*(?:[\w{{}}*,\s]+from\s*)?\(?\s*["']{FOREIGN}""", re.I),
    re.compile(rf"""\b(?:fetch|importScripts|EventSource|WebSocket)\s*\(\s*["'`]{FOREIGN}""", re.I),
]


def findings(path: Path, text: str) -> list[str]:
    """What in one file would make a served page reach out of this host."""
    found = [f"CDN URL {m.group(0)!r}" for m in CDN_HOST.finditer(text)]
    found += [f"CDN include {m.group(0)!r}" for m in CDN_INCLUDE.finditer(text)]
    if path.suffix in PAGE_SUFFIXES:
        for pattern in LOADS:
            found += [f"load from another host {m.group(0)!r}" for m in pattern.finditer(text)]
    return found


def served_files() -> list[Path]:
    return sorted(p for p in APP.rglob("*") if p.is_file() and p.suffix in TEXT_SUFFIXES
                  and "__pycache__" not in p.parts)


@pytest.mark.parametrize("sample", [
    '<script src="https://cdn.jsdelivr.net/npm/plotly.js"></script>',
    "<link rel='stylesheet' href='https://fonts.googleapis.com/css?family=Roboto'>",
    '<img src="//example.org/logo.png">',
    "body { background: url(https://example.org/bg.png) }",
    '@import "https://example.org/x.css";',
    "import * as d3 from 'https://esm.sh/d3';",
    "fetch('https://example.org/api')",
    'fig.to_html(include_plotlyjs="cdn")',
])
def test_the_scan_catches_a_load_from_elsewhere(sample: str) -> None:
    suffix = ".py" if "to_html" in sample else ".html"
    assert findings(Path("x" + suffix), sample), sample


@pytest.mark.parametrize("sample", [
    '<a href="https://doi.org/10.1016/0007-8506(95)80020-X">Altintas and Budak 1995</a>',
    '<svg xmlns="http://www.w3.org/2000/svg"></svg>',
    '<script src="/ui/static/js/common.js"></script>',
    "<link rel='stylesheet' href='/ui/static/css/app.css'>",
    'fig.to_html(include_plotlyjs=False)',
])
def test_the_scan_lets_local_loads_and_plain_links_through(sample: str) -> None:
    suffix = ".py" if "to_html" in sample else ".html"
    assert findings(Path("x" + suffix), sample) == [], sample


def test_no_file_under_app_loads_from_a_cdn_or_another_host() -> None:
    files = served_files()
    assert any(p.suffix == ".py" for p in files)
    bad = {str(p.relative_to(REPO)): f for p in files if (f := findings(p, p.read_text(errors="replace")))}
    assert bad == {}
