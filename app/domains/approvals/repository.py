"""SQL for approvals (only inserts and reads: approvals are never edited)."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.db.tables import Approval
from app.domains.kit.repository import Repository

#: Approvals (the toolkit's get or 404 and add; never edited or deleted).
APPROVALS: Repository[Approval] = Repository(Approval, "approval")

add = APPROVALS.add
get = APPROVALS.get


def for_model(session: Session, model_id: int, *, policy: str | None, limit: int, offset: int) -> tuple[list[Approval], int]:
    """A model's approvals, newest first (ids grow with time), and their total."""
    cond = [Approval.model_id == model_id] + ([Approval.policy_name == policy] if policy is not None else [])
    total = int(session.scalar(select(func.count()).select_from(Approval).where(*cond)) or 0)
    rows = list(session.scalars(select(Approval).where(*cond).order_by(Approval.id.desc()).limit(limit).offset(offset)))
    return rows, total


def latest(session: Session, model_id: int, policy: str | None) -> Approval | None:
    rows, _ = for_model(session, model_id, policy=policy, limit=1, offset=0)
    return rows[0] if rows else None
