"""SQL for stored analysis results."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.tables import AnalysisResult
from app.domains.kit.repository import Repository, equal_to

SUMMARY_COLUMNS = (
    AnalysisResult.id, AnalysisResult.kind, AnalysisResult.request_hash, AnalysisResult.engine_version,
    AnalysisResult.duration_ms, AnalysisResult.model_id, AnalysisResult.measurement_id, AnalysisResult.rig_id,
    AnalysisResult.controller_id, AnalysisResult.created_at,
)

#: Stored results (listings leave out the request and result payloads).
ANALYSES: Repository[AnalysisResult] = Repository(AnalysisResult, "analysis", summary_columns=SUMMARY_COLUMNS)


def find(session: Session, kind: str, request_hash: str) -> AnalysisResult | None:
    return session.scalars(
        select(AnalysisResult).where(AnalysisResult.kind == kind, AnalysisResult.request_hash == request_hash)
    ).first()


def list_results(
    session: Session, *, kind: str | None, model_id: int | None, measurement_id: int | None,
    rig_id: int | None, controller_id: int | None, limit: int, offset: int,
) -> tuple[list[AnalysisResult], int]:
    conds = equal_to(
        (AnalysisResult.kind, kind), (AnalysisResult.model_id, model_id),
        (AnalysisResult.measurement_id, measurement_id), (AnalysisResult.rig_id, rig_id),
        (AnalysisResult.controller_id, controller_id),
    )
    return ANALYSES.page(session, conds, limit=limit, offset=offset)
