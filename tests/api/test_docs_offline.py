"""/docs (Swagger UI) and /redoc work with no network: every asset they use is served by the app.

The pages are fetched, every path they reference (``src``, ``href``, ``spec-url``, the
quoted paths of the inline script) is fetched in turn and must answer 200 with the right
kind of content, and no page may name another host or a CDN. A browser check (Debian's
chromium through Playwright, every request off this host refused) shows that Swagger UI and
ReDoc then really render the operations.
"""

from __future__ import annotations

import re
import shutil
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import urlsplit

import pytest
from fastapi.testclient import TestClient

from app.api.app import API_PREFIX, create_app
from app.config import Settings

PAGES = ("/docs", "/redoc")
# a URL with a scheme, or a protocol-relative one in quotes or url(...): group 1 is the host
ABSOLUTE_URL = re.compile(r"""(?:\bhttps?:|(?<=["'(])|(?<=url\())//([A-Za-z0-9.-]+)""", re.I)
QUOTED_PATH = re.compile(r"""["'](/[^"'\s]*)["']""")
CONTENT_TYPES = {".js": "javascript", ".css": "text/css", ".png": "image/png", ".json": "application/json"}
CHROMIUM = Path("/usr/bin/chromium")


def _settings(template: Path, folder: Path) -> Settings:
    target = folder / "hilstab.sqlite3"
    shutil.copyfile(template, target)
    return Settings(DATABASE_URL=f"sqlite:///{target}", DATA_DIR=folder, SEED_ON_START=False)


@pytest.fixture(scope="module")
def docs_client(sqlite_template: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    with TestClient(create_app(_settings(sqlite_template, tmp_path_factory.mktemp("docs")))) as client:
        yield client


def referenced_paths(html: str) -> set[str]:
    """Every absolute path a page refers to: attributes and the inline script's strings."""
    return {p for p in QUOTED_PATH.findall(html) if not p.startswith("//")}


def foreign_urls(html: str, own_host: str) -> list[str]:
    """Hosts other than ``own_host`` a page names in a URL, and any mention of a CDN."""
    found = [host for host in ABSOLUTE_URL.findall(html) if host.lower() != own_host]
    if re.search(r"cdn", html, re.I):
        found.append("the word 'cdn'")
    return found


def test_the_scanners_catch_what_fastapi_serves_by_default() -> None:
    # FastAPI's own pages (CDN scripts, Google fonts, a favicon from its site) must be caught
    from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html

    for page in (get_swagger_ui_html(openapi_url="/o.json", title="t"),
                 get_redoc_html(openapi_url="/o.json", title="t")):
        html = bytes(page.body).decode()
        assert foreign_urls(html, "testserver"), html
    assert referenced_paths('<script src="/a.js"></script> url: "/b.json", x = "//cdn.x/y"') == {"/a.js", "/b.json"}


@pytest.mark.parametrize("page", PAGES)
def test_docs_page_names_no_other_host_and_every_asset_is_served(docs_client: TestClient, page: str) -> None:
    response = docs_client.get(page)
    assert response.status_code == 200, page
    assert response.headers["content-type"].startswith("text/html")
    html = response.text
    assert foreign_urls(html, "testserver") == [], html
    paths = referenced_paths(html)
    assert f"{API_PREFIX}/openapi.json" in paths
    scripts = [p for p in paths if p.endswith(".js")]
    assert scripts, f"{page} loads no script of its own: {sorted(paths)}"
    for path in sorted(paths):
        asset = docs_client.get(path)
        assert asset.status_code == 200, path
        suffix = Path(path).suffix
        if suffix in CONTENT_TYPES:
            assert CONTENT_TYPES[suffix] in asset.headers["content-type"], (path, asset.headers["content-type"])
        if suffix == ".css":  # a stylesheet could still pull fonts or images from elsewhere
            assert not re.search(r"url\(\s*['\"]?(?:https?:)?//", asset.text), path
            assert not re.search(r"@import", asset.text), path
    # the real bundles, not an empty or error body
    bundle = "swagger-ui-bundle.js" if page == "/docs" else "redoc.standalone.js"
    body = docs_client.get(next(p for p in scripts if p.endswith(bundle))).text
    assert len(body) > 500_000
    assert ("SwaggerUIBundle" if page == "/docs" else "Redoc") in body


def test_swagger_ui_asks_no_online_validator(docs_client: TestClient) -> None:
    # Swagger UI otherwise shows a badge image fetched from its validator's host
    assert '"validatorUrl": null' in docs_client.get("/docs").text


def test_oauth2_redirect_page_is_kept(docs_client: TestClient) -> None:
    response = docs_client.get("/docs/oauth2-redirect")
    assert response.status_code == 200
    assert foreign_urls(response.text, "testserver") == []


def test_index_lists_both_docs(docs_client: TestClient) -> None:
    body = docs_client.get("/").json()
    assert body["docs"] == "/docs" and body["redoc"] == "/redoc"


# --- a real browser, with every request that leaves this host refused ----------------------

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def live_server(sqlite_template: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    import uvicorn

    port = _free_port()
    app = create_app(_settings(sqlite_template, tmp_path_factory.mktemp("docs-live")))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("the docs test server did not start")
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=10)


@pytest.mark.skipif(not CHROMIUM.exists(), reason="needs Debian's chromium (scripts/test.sh installs it)")
@pytest.mark.parametrize(("page", "selector"), [("/docs", ".opblock-summary-path"),
                                                ("/redoc", "[data-section-id^='tag/']")])
def test_docs_render_in_a_browser_offline(live_server: str, page: str, selector: str) -> None:
    from playwright.sync_api import sync_playwright

    own_host = urlsplit(live_server).hostname
    refused: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=["--no-sandbox"])
        try:
            tab = browser.new_page()

            def route(r):  # type: ignore[no-untyped-def]
                if urlsplit(r.request.url).hostname == own_host or r.request.url.startswith("data:"):
                    r.continue_()
                else:
                    refused.append(r.request.url)
                    r.abort()

            console: list[str] = []
            tab.on("console", lambda m: console.append(m.text))
            tab.route("**/*", route)
            tab.goto(live_server + page, wait_until="load")
            tab.wait_for_selector(selector, timeout=30_000)
            count = tab.locator(selector).count()
            tab.wait_for_load_state("networkidle")
        finally:
            browser.close()
    assert refused == [], "requests to other hosts reached the network"
    assert count >= 5, f"{page} rendered {count} operations/sections; console: {console}"
    # what the page's Content-Security-Policy stopped: only ReDoc's footer logo may be there
    stopped = [m for m in console if "Content Security Policy" in m]
    assert all("logo-mini.svg" in m for m in stopped), stopped
