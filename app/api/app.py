"""The application factory.

``create_app(settings)`` builds the FastAPI app for one database. Start-up refuses a
database whose schema is behind the code (``hilstab db upgrade``), unless
``HILSTAB_AUTO_UPGRADE`` is set, then imports the reference models once
(``HILSTAB_SEED_ON_START``). Run it with ``hilstab serve`` or
``uvicorn --factory app.api.app:create_app``.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import Depends, FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field
from sqlalchemy import text

import app as app_pkg
from app.api.auth import install_log_redaction, make_token_check
from app.api.deps import require_token
from app.api.docs_assets import install_docs
from app.api.errors import ERROR_RESPONSES, ErrorResponse, error_response, install_error_handlers
from app.api.guard import GuardMiddleware
from app.api.limits import BodyLimitMiddleware
from app.api.openapi_doc import install_openapi, operation_id
from app.api.routers import ROUTERS
from app.config import Settings, get_settings
from app.db import migrate
from app.db.session import make_engine, make_sessionmaker
from app.engine import ENGINE_VERSION
from app.engine.core.threads import limit_blas_threads
from app.ui.routes import router as ui_router

log = logging.getLogger("hilstab")

API_PREFIX = "/api/v1"

DESCRIPTION = """Controller design and chatter stability for a hardware-in-the-loop machining-emulation rig.

Store state-space models and measured frequency responses, run analyses and get JSON back.
Every error has the shape `{"error": code, "detail": text, "field": name-or-null}`:
404 unknown id, 409 conflict, 413 over a limit, 422 invalid data.
"""


class HealthRead(BaseModel):
    """``GET /healthz``: the service answers and its database is at the code's schema."""

    status: str = Field(description='"ok".')
    version: str = Field(description="hilstab version.")
    engine_version: str = Field(description="Version of the numerical engine (part of the analysis cache key).")
    database: str = Field(description="sqlite or postgresql.")
    schema_revision: str | None = Field(description="The database's Alembic revision.")


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the app for ``settings`` (the process settings from ``HILSTAB_*`` when None)."""
    settings = settings or get_settings()
    engine = make_engine(settings.database_url)
    sessionmaker = make_sessionmaker(engine)

    @asynccontextmanager
    async def lifespan(application: FastAPI) -> AsyncIterator[None]:
        restore_blas = limit_blas_threads(settings.BLAS_THREADS)  # the engine's BLAS policy, process-wide
        try:
            revision = migrate.check_schema(engine, auto_upgrade=settings.AUTO_UPGRADE)
            application.state.schema_revision = revision
            from app.domains.jobs.service import interrupt_unfinished

            interrupt_unfinished(sessionmaker)  # jobs a stopped server left running (issue 14)
            if settings.SEED_ON_START:
                from app.domains.models.seed import seed_reference_models

                with sessionmaker.begin() as session:
                    created = seed_reference_models(session, only_if_new_database=True)
                if created:
                    log.info("imported reference models: %s", ", ".join(created))
            yield
        finally:
            from app.domains.jobs.service import shutdown as stop_jobs

            stop_jobs(application.state)
            engine.dispose()
            restore_blas()

    application = FastAPI(
        title="hilstab",
        version=app_pkg.__version__,
        description=DESCRIPTION,
        lifespan=lifespan,
        openapi_url=f"{API_PREFIX}/openapi.json",
        docs_url=None,  # /docs and /redoc: app.api.docs_assets, offline
        redoc_url=None,
        generate_unique_id_function=operation_id,
    )
    application.state.settings = settings
    application.state.engine = engine
    application.state.sessionmaker = sessionmaker
    application.state.schema_revision = None

    install_log_redaction()  # share links are tokens in paths: never in the access log
    install_error_handlers(application)
    install_openapi(application)
    install_docs(application, f"{API_PREFIX}/openapi.json")
    application.add_middleware(BodyLimitMiddleware, max_bytes=settings.MAX_UPLOAD_BYTES)
    # the guard (host, cross-site, token, OPTIONS, heavy budget) runs before any body is read
    application.add_middleware(GuardMiddleware, settings=settings, router=application.router,
                               check_token=make_token_check(settings, sessionmaker))
    if settings.CORS_ORIGINS:
        application.add_middleware(
            CORSMiddleware, allow_origins=settings.CORS_ORIGINS, allow_methods=["*"], allow_headers=["*"]
        )

    for router in ROUTERS:
        application.include_router(router, prefix=API_PREFIX, dependencies=[Depends(require_token)],
                                   responses=ERROR_RESPONSES)
    application.include_router(ui_router)  # the browser pages under /ui/ (issue 11)

    @application.get("/", tags=["health"])
    def index() -> dict[str, str]:
        """Where things are: the API root, its OpenAPI document and the interactive docs."""
        return {"service": "hilstab", "version": app_pkg.__version__, "api": API_PREFIX,
                "openapi": f"{API_PREFIX}/openapi.json", "docs": "/docs", "redoc": "/redoc",
                "health": "/healthz"}

    @application.get("/healthz", tags=["health"], response_model=None, responses={
        200: {"model": HealthRead, "description": "The service and its database are up."},
        503: {"model": ErrorResponse, "description": "The database is not reachable."}})
    def healthz() -> Any:
        """Liveness: the service answers and its database is reachable and at the code's schema."""
        body: dict[str, Any] = {
            "status": "ok", "version": app_pkg.__version__, "engine_version": ENGINE_VERSION,
            "database": engine.dialect.name, "schema_revision": application.state.schema_revision,
        }
        try:
            with engine.connect() as conn:
                conn.execute(text("SELECT 1"))
        except Exception as exc:  # the database is down: say so, do not crash
            log.warning("health check: database unreachable: %s", exc)
            return error_response(503, "DatabaseUnavailable", "the database is not reachable")
        return JSONResponse(body)

    return application
