"""SQL for job rows."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from app.db.tables import Job
from app.domains.kit.repository import Repository

UNFINISHED = ("queued", "running")

#: Job rows (the toolkit's get or 404 and add; the listing here is newest first).
JOBS: Repository[Job] = Repository(Job, "job")

get = JOBS.get
add = JOBS.add


def list_jobs(session: Session, *, status: str | None, kind: str | None, limit: int, offset: int,
              ) -> tuple[list[Job], int]:
    conds = [c for c, v in ((Job.status == status, status), (Job.kind == kind, kind)) if v is not None]
    total = session.scalar(select(func.count()).select_from(Job).where(*conds)) or 0
    rows = session.scalars(select(Job).where(*conds).order_by(Job.id.desc()).limit(limit).offset(offset)).all()
    return list(rows), int(total)


def set_fields(session: Session, job_id: int, **values: Any) -> None:
    session.execute(update(Job).where(Job.id == job_id).values(**values))


def mark_unfinished(session: Session, now: datetime, error: dict[str, Any]) -> list[int]:
    """Every queued or running job becomes interrupted with ``error``; their ids."""
    ids = list(session.scalars(select(Job.id).where(Job.status.in_(UNFINISHED))).all())
    if ids:
        session.execute(update(Job).where(Job.id.in_(ids)).values(
            status="interrupted", error=error, finished_at=now, updated_at=now, stage="interrupted"))
    return ids
