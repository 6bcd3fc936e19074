"""Reduce a stored model (section 5.4) and store the result as a child model."""

from __future__ import annotations

from sqlalchemy.orm import Session

from app.config import Settings
from app.db.session import release_connection
from app.domains import budget
from app.domains.kit import isolate
from app.domains.models.service import detail, get_row, store_model, to_state_space
from app.domains.reduction.schemas import ReduceRead, ReduceRequest
from app.engine.core import cost
from app.engine.core.jsonable import plain
from app.engine.structure.modal import reduce as engine_reduce


def reduce(session: Session, model_id: int, body: ReduceRequest, settings: Settings | None = None) -> ReduceRead:
    """Modal or balanced reduction of model ``model_id``; the result is stored (source ``reduced``)."""
    row = get_row(session, model_id)
    budget.check_cost(settings, cost.reduce(row.n_states), "model_id",
                      "reduce a smaller model, or split the model first")
    full = to_state_space(row)
    release_connection(session)  # the model is loaded: no pooled connection held while reducing
    res = isolate.run(lambda: engine_reduce(full, body.radius_rad_s, body.method, body.states_as_outputs,
                                            body.band_rad_s), what="the reduction", field="model_id")
    out = plain(res.to_dict())
    meta = {k: out[k] for k in ("method", "radius_rad_s", "full_n_states", "kept_eigenvalues",
                                "modal_condition_number", "states_as_outputs")}
    meta["error_report"] = out["error_report"]
    name = body.name or f"{row.name} reduced {body.method} {body.radius_rad_s:g} rad/s"
    stored = store_model(
        session, res.model, name, source="reduced", parent_id=row.id, rig_id=row.rig_id, make_unique=body.name is None,
        description=f"{res.model.n_states}-state {body.method} reduction of model {row.id} inside "
        f"{body.radius_rad_s:g} rad/s (eq. 5.12{', 5.13' if body.states_as_outputs else ''}).",
        meta=meta,
    )
    return ReduceRead(model=detail(stored), **{k: out[k] for k in (
        "error_report", "method", "radius_rad_s", "full_n_states", "kept_eigenvalues", "modal_condition_number")})
