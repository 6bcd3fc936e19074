"""Fixtures of the browser tests: a live server on SQLite, Chromium, pages that record
every request and console error; and the API ``client`` fixtures (both databases)."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import httpx
import pytest

from tests.api.conftest import client, make_client  # noqa: F401  (the session API tests on both databases)
from tests.ui.live import CHROMIUM, CHROMIUM_ARGS, chromium_available, live_server

IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    with live_server(tmp_path_factory.mktemp("ui-server")) as base:
        yield base


@pytest.fixture(scope="session")
def http(server: str) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=f"{server}/api/v1", timeout=120) as c:
        yield c


@pytest.fixture(scope="session")
def shots(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Where the screenshots go: HILSTAB_UI_SCREENSHOTS, else a pytest temp folder (never the repo)."""
    env = os.environ.get("HILSTAB_UI_SCREENSHOTS")
    path = Path(env) if env else tmp_path_factory.mktemp("ui-screenshots")
    path.mkdir(parents=True, exist_ok=True)
    return path


@pytest.fixture(scope="session")
def browser() -> Iterator[Any]:
    if not chromium_available():
        msg = f"Chromium is not installed at {CHROMIUM} (apt-get install chromium)"
        if IN_CI:
            pytest.fail(msg, pytrace=False)
        pytest.skip(msg)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


class Recorder:
    """A fresh browser context; every request URL and every console error is kept."""

    def __init__(self, browser: Any, server: str) -> None:
        self.context = browser.new_context(viewport={"width": 1400, "height": 1000}, accept_downloads=True)
        self.server = server
        self.requests: list[str] = []
        self.console_errors: list[str] = []
        self.context.on("request", lambda r: self.requests.append(r.url))

    def page(self) -> Any:
        pg = self.context.new_page()
        pg.on("console", lambda m: self.console_errors.append(m.text) if m.type == "error" else None)
        pg.on("pageerror", lambda e: self.console_errors.append(f"uncaught: {e}"))
        pg.set_default_timeout(60_000)
        return pg

    def foreign_requests(self) -> list[str]:
        out = []
        for url in self.requests:
            parts = urlsplit(url)
            if parts.scheme in ("data", "blob"):
                continue
            if parts.hostname != "127.0.0.1":
                out.append(url)
        return out


@pytest.fixture
def browse(browser: Any, server: str) -> Iterator[Callable[..., Recorder]]:
    """``browse()`` -> a Recorder; after the test: no console error, no request off 127.0.0.1.

    ``browse(allowed_console=[...])`` lists console messages a test provokes on purpose
    (the browser logs each refused request as "Failed to load resource ...").
    """
    made: list[tuple[Recorder, list[str]]] = []

    def factory(allowed_console: list[str] | None = None) -> Recorder:
        rec = Recorder(browser, server)
        made.append((rec, allowed_console or []))
        return rec

    yield factory
    for rec, allowed in made:
        try:
            assert rec.requests, "the browser made no request at all"
            assert rec.foreign_requests() == [], f"requests left 127.0.0.1: {rec.foreign_requests()}"
            unexpected = [m for m in rec.console_errors if not any(a in m for a in allowed)]
            assert unexpected == [], f"console errors: {unexpected}"
        finally:
            rec.context.close()
