"""The list of domain routers mounted under ``/api/v1``.

Add one line per domain (each router carries its own ``prefix`` and ``tags``).
"""

from __future__ import annotations

from fastapi import APIRouter

from app.domains.analyses.endpoints import router as analyses_router
from app.domains.analyses.stability_endpoints import router as stability_router
from app.domains.approvals.endpoints import router as approvals_router
from app.domains.diagnosis.endpoints import router as diagnosis_router
from app.domains.exports.endpoints import router as exports_router
from app.domains.identification.endpoints import router as identification_router
from app.domains.jobs.endpoints import router as jobs_router
from app.domains.measurements.endpoints import router as measurements_router
from app.domains.models.endpoints import router as models_router
from app.domains.reduction.endpoints import router as reduction_router
from app.domains.rigs.endpoints import router as rigs_router
from app.domains.sessions.endpoints import router as sessions_router
from app.domains.synthesis.endpoints import router as synthesis_router
from app.domains.tokens.endpoints import router as tokens_router

ROUTERS: list[APIRouter] = [
    models_router,
    measurements_router,
    analyses_router,
    stability_router,
    rigs_router,
    reduction_router,
    identification_router,
    diagnosis_router,
    synthesis_router,
    exports_router,
    sessions_router,
    approvals_router,
    jobs_router,
    tokens_router,
]
