"""The ``/ui/`` pages: library, model, design, diagnosis, synthesis, sessions, shared links.

Pages are Jinja2 templates rendered on the server with a small JSON bootstrap; the ES
modules in ``app/ui/static/js`` fetch everything else from the JSON API (``/api/v1``), with
the tab's token where the server wants one. The bootstrap holds only what the URL says (ids,
a share token): no page reads the database on the server, except ``/ui/shared/{token}``,
whose URL is itself the read credential of its one session.
Plotly.js is served from the installed ``plotly`` Python package at
``/ui/static/plotly.min.js``: no page loads anything from another host.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Request
from fastapi import Path as PathParam
from fastapi.responses import FileResponse, HTMLResponse, Response
from fastapi.templating import Jinja2Templates

import app as app_pkg
from app.api.deps import SessionDep
from app.domains.errors import NotFoundError
from app.domains.sessions import service as sessions
from app.domains.validation import MAX_ID

HERE = Path(__file__).resolve().parent
STATIC = HERE / "static"
templates = Jinja2Templates(directory=str(HERE / "templates"))

router = APIRouter(prefix="/ui", include_in_schema=False)

Id = Annotated[int, PathParam(ge=1, le=MAX_ID)]

#: The page template of each ``state["page"]`` a session can restore.
PAGE_TEMPLATES = {"library": "library.html", "model": "model.html", "design": "design.html",
                  "diagnose": "diagnose.html", "synthesize": "synthesize.html"}
MEDIA = {".js": "text/javascript", ".css": "text/css", ".svg": "image/svg+xml", ".png": "image/png"}


def plotly_js_path() -> Path:
    """plotly.min.js inside the installed ``plotly`` package (no CDN)."""
    import plotly

    path = Path(plotly.__file__).resolve().parent / "package_data" / "plotly.min.js"
    if not path.is_file():
        raise FileNotFoundError(f"plotly.min.js is missing from the plotly package at {path}")
    return path


def _page(request: Request, template: str, title: str, boot: dict[str, Any], status: int = 200,
          **extra: Any) -> HTMLResponse:
    # "</" never appears inside the bootstrap <script> (a name could hold "</script>")
    boot_json = json.dumps(boot).replace("</", "<\\/")
    return templates.TemplateResponse(
        request, template, {"title": title, "boot_json": boot_json, "version": app_pkg.__version__, **extra},
        status_code=status,
    )


def _not_found(request: Request, exc: NotFoundError) -> HTMLResponse:
    return _page(request, "error.html", "Not found", {"page": "error"}, status=404, code="NotFound",
                 detail=exc.detail, field=exc.field)


@router.get("/static/plotly.min.js")
def plotly_js() -> FileResponse:
    return FileResponse(plotly_js_path(), media_type="text/javascript",
                        headers={"Cache-Control": "public, max-age=86400"})


@router.get("/static/{path:path}")
def static(path: str) -> Response:
    target = (STATIC / path).resolve()
    if STATIC not in target.parents or not target.is_file() or target.suffix not in MEDIA:
        raise NotFoundError(f"no static file {path!r}", field="path")
    return FileResponse(target, media_type=MEDIA[target.suffix], headers={"Cache-Control": "no-cache"})


@router.get("/", response_class=HTMLResponse)
def library(request: Request) -> HTMLResponse:
    return _page(request, "library.html", "Library", {"page": "library"})


@router.get("/models/{model_id}", response_class=HTMLResponse)
def model_page(request: Request, model_id: Id) -> HTMLResponse:
    return _page(request, "model.html", f"Model {model_id}", {"page": "model", "model_id": model_id})


@router.get("/models/{model_id}/synthesize", response_class=HTMLResponse)
def synthesize_page(request: Request, model_id: Id) -> HTMLResponse:
    return _page(request, "synthesize.html", f"Synthesis for model {model_id}",
                 {"page": "synthesize", "model_id": model_id})


@router.get("/rigs/{rig_id}/design", response_class=HTMLResponse)
def design_page(request: Request, rig_id: Id) -> HTMLResponse:
    return _page(request, "design.html", f"Design rig {rig_id}", {"page": "design", "rig_id": rig_id})


@router.get("/diagnose", response_class=HTMLResponse)
def diagnose_page(request: Request) -> HTMLResponse:
    return _page(request, "diagnose.html", "Diagnose a measurement", {"page": "diagnose"})


def _restore(request: Request, name: str, state: dict[str, Any], boot: dict[str, Any]) -> HTMLResponse:
    page = state.get("page") if state.get("page") in PAGE_TEMPLATES else "library"
    boot = {**boot, "page": page, "state": state, "session_name": name}
    for key in ("model_id", "rig_id"):
        if isinstance(state.get(key), int):
            boot[key] = state[key]
    return _page(request, PAGE_TEMPLATES[page], f"Session: {name}", boot)


@router.get("/sessions/{session_id}", response_class=HTMLResponse)
def session_page(request: Request, session_id: Id) -> HTMLResponse:
    """A shell with only the id from the URL: the database is not read here, in any auth mode.

    ``session.js`` loads ``/api/v1/sessions/{id}`` with the tab's token and restores the page
    from it, so in token mode this HTML tells nothing without a token, not even whether the
    session exists (a missing one is the API's 404, shown in the page).
    """
    return _page(request, "session.html", f"Session {session_id}",
                 {"page": "session", "session_id": session_id, "read_only": False})


@router.get("/shared/{token}", response_class=HTMLResponse)
def shared_page(request: Request, token: str, db: SessionDep) -> HTMLResponse:
    try:
        view = sessions.shared(db, token)
    except NotFoundError as exc:
        return _not_found(request, exc)
    return _restore(request, view.name, view.state, {"share_token": token, "read_only": True})
