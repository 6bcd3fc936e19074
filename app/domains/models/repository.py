"""SQL for models (and the children that keep a model from being deleted)."""

from __future__ import annotations

from sqlalchemy.orm import Session

from app.db.tables import Controller, Model
from app.domains.kit.repository import Repository, contains_ci, equal_to

SUMMARY_COLUMNS = (
    Model.id, Model.name, Model.source, Model.n_states, Model.n_inputs, Model.n_outputs, Model.inputs,
    Model.outputs, Model.states, Model.units, Model.description, Model.parent_id, Model.rig_id,
    Model.measurement_id, Model.created_at,
)

#: Models; derived models (parent_id) and controllers (model_id) keep a model from being deleted.
MODELS: Repository[Model] = Repository(
    Model, "model", summary_columns=SUMMARY_COLUMNS,
    children=(("model", Model.parent_id), ("controller", Controller.model_id)),
)


def list_models(
    session: Session, *, name: str | None = None, name_contains: str | None = None, source: str | None = None,
    parent_id: int | None = None, limit: int = 50, offset: int = 0,
) -> tuple[list[Model], int]:
    """One page of models (without matrices), newest last, and the total count."""
    conds = equal_to((Model.name, name), (Model.source, source), (Model.parent_id, parent_id))
    if name_contains:
        conds.append(contains_ci(Model.name, name_contains))
    return MODELS.page(session, conds, limit=limit, offset=offset)
