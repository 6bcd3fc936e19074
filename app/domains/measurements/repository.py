"""SQL for measurements and their per-level sets."""

from __future__ import annotations

from sqlalchemy.orm import Session, selectinload

from app.db.tables import Measurement, Model
from app.domains.kit.repository import Repository, contains_ci, equal_to

#: Measurements (loaded with their sets); models derived from one keep it from being deleted.
MEASUREMENTS: Repository[Measurement] = Repository(
    Measurement, "measurement", children=(("model", Model.measurement_id),),
    load_options=(selectinload(Measurement.sets),),
)


def list_measurements(
    session: Session, *, name: str | None, name_contains: str | None, rig_id: int | None, limit: int, offset: int
) -> tuple[list[Measurement], int]:
    """One page of measurements (without their sets), oldest first, and the total count."""
    conds = equal_to((Measurement.name, name), (Measurement.rig_id, rig_id))
    if name_contains:
        conds.append(contains_ci(Measurement.name, name_contains))
    return MEASUREMENTS.page(session, conds, limit=limit, offset=offset)
