"""The interactive API docs, served without a network: ``/docs`` (Swagger UI), ``/redoc``.

FastAPI's own pages load Swagger UI and ReDoc from a CDN (and the ReDoc page Google's
fonts), so they are blank offline. Here their JavaScript, CSS and icon come from the
installed package ``fastapi-offline`` (it ships ``swagger-ui-bundle.js``, ``swagger-ui.css``,
``redoc.standalone.js`` and ``favicon.png``; only those files are used, not its app class)
and are served by the app under ``/docs/static/``. Swagger UI's online validator badge
(an image from the validator's host) is turned off, and both pages carry a
Content-Security-Policy that lets the browser load nothing from another host (ReDoc's
sidebar footer always asks for its maker's logo from a CDN; the policy stops that request,
and ReDoc then leaves the image out).
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.openapi.docs import (
    get_redoc_html,
    get_swagger_ui_html,
    get_swagger_ui_oauth2_redirect_html,
)
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

DOCS_URL = "/docs"
REDOC_URL = "/redoc"
OAUTH2_REDIRECT_URL = "/docs/oauth2-redirect"
STATIC_URL = "/docs/static"
# 'unsafe-inline': FastAPI's pages start the UIs with an inline script, and both UIs inject
# their styles; blob: is ReDoc's search worker; data: the UIs' inline icons
CONTENT_SECURITY_POLICY = (
    "default-src 'self'; script-src 'self' 'unsafe-inline'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data:; font-src 'self' data:; connect-src 'self'; worker-src 'self' blob:; "
    "object-src 'none'; base-uri 'self'; frame-ancestors 'self'"
)
ASSET_FILES = ("swagger-ui-bundle.js", "swagger-ui.css", "redoc.standalone.js", "favicon.png")


def assets_dir() -> Path:
    """The folder of the installed package holding the Swagger UI and ReDoc files."""
    folder = Path(str(files("fastapi_offline") / "static"))
    missing = [name for name in ASSET_FILES if not (folder / name).is_file()]
    if missing:
        raise RuntimeError(
            f"fastapi-offline in {folder} lacks {', '.join(missing)}; reinstall the locked "
            "dependencies (bash scripts/test.sh or scripts/serve.sh)")
    return folder


def _same_host_only(page: HTMLResponse) -> HTMLResponse:
    page.headers["Content-Security-Policy"] = CONTENT_SECURITY_POLICY
    return page


def install_docs(application: FastAPI, openapi_url: str) -> None:
    """Serve ``/docs``, ``/docs/oauth2-redirect``, ``/redoc`` and their assets from ``application``.

    Parameters
    ----------
    application
        The app, created with ``docs_url=None, redoc_url=None`` (FastAPI's CDN pages off).
    openapi_url
        Path of the OpenAPI document the pages render, e.g. ``/api/v1/openapi.json``.
    """
    application.mount(STATIC_URL, StaticFiles(directory=assets_dir()), name="docs-static")
    title = application.title

    @application.get(DOCS_URL, include_in_schema=False)
    def swagger_ui(request: Request) -> HTMLResponse:
        root = request.scope.get("root_path", "")
        return _same_host_only(get_swagger_ui_html(
            openapi_url=f"{root}{openapi_url}",
            title=f"{title} - Swagger UI",
            oauth2_redirect_url=f"{root}{OAUTH2_REDIRECT_URL}",
            swagger_js_url=f"{root}{STATIC_URL}/swagger-ui-bundle.js",
            swagger_css_url=f"{root}{STATIC_URL}/swagger-ui.css",
            swagger_favicon_url=f"{root}{STATIC_URL}/favicon.png",
            swagger_ui_parameters={"validatorUrl": None},
        ))

    @application.get(OAUTH2_REDIRECT_URL, include_in_schema=False)
    def swagger_ui_oauth2_redirect() -> HTMLResponse:
        return get_swagger_ui_oauth2_redirect_html()

    @application.get(REDOC_URL, include_in_schema=False)
    def redoc(request: Request) -> HTMLResponse:
        root = request.scope.get("root_path", "")
        return _same_host_only(get_redoc_html(
            openapi_url=f"{root}{openapi_url}",
            title=f"{title} - ReDoc",
            redoc_js_url=f"{root}{STATIC_URL}/redoc.standalone.js",
            redoc_favicon_url=f"{root}{STATIC_URL}/favicon.png",
            with_google_fonts=False,
        ))
