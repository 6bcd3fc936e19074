"""SQL for rigs (versioned within a lineage) and the FE models built from them."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.db.tables import Model, Rig
from app.domains.kit.repository import Repository, equal_to

#: Rig versions (immutable; a calibration stores a new version of the same lineage).
RIGS: Repository[Rig] = Repository(Rig, "rig")


def versions(session: Session, lineage: str) -> list[Rig]:
    return list(session.scalars(select(Rig).where(Rig.lineage == lineage).order_by(Rig.version)).all())


def next_version(session: Session, lineage: str) -> int:
    current = session.scalar(select(func.max(Rig.version)).where(Rig.lineage == lineage))
    return int(current or 0) + 1


def count_versions(session: Session, lineage: str) -> int:
    return int(session.scalar(select(func.count()).select_from(Rig).where(Rig.lineage == lineage)) or 0)


def list_latest(
    session: Session, *, name: str | None, all_versions: bool, limit: int, offset: int
) -> tuple[list[Rig], int]:
    """One page of rigs, oldest first: the newest version of each lineage (or every version)."""
    base = select(Rig)
    if not all_versions:
        newest = select(Rig.lineage, func.max(Rig.version).label("v")).group_by(Rig.lineage).subquery()
        base = base.join(newest, (Rig.lineage == newest.c.lineage) & (Rig.version == newest.c.v))
    return RIGS.page(session, equal_to((Rig.name, name)), limit=limit, offset=offset, base=base)


def fe_model(session: Session, rig_id: int) -> Model | None:
    """The FE model already built from this rig version, if any."""
    return session.scalars(
        select(Model).where(Model.rig_id == rig_id, Model.source == "fe").order_by(Model.id)
    ).first()
