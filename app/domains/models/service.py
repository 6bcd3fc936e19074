"""Models: store, load as engine ``StateSpace``, list, delete, poles, frequency response.

Helpers other domains reuse:

* :func:`load_state_space` -- a stored model as an engine ``StateSpace`` (404 if unknown);
* :func:`store_model` -- store an engine ``StateSpace`` (a derived model: ``source`` and a
  parent), returning the row; :func:`summary` turns a row into the API summary.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from app.config import Settings
from app.db.arrays import pack, unpack
from app.db.session import release_connection
from app.db.tables import MODEL_SOURCES, Model
from app.domains import budget
from app.domains import provenance as links
from app.domains.errors import InvalidRequestError, PayloadTooLargeError
from app.domains.kit import isolate
from app.domains.kit.pages import check_limit
from app.domains.models import repository as repo
from app.domains.models.repository import MODELS
from app.domains.models.schemas import (
    FrequencyResponseRead,
    FrequencyResponseRequest,
    ModelCreate,
    ModelDetail,
    ModelList,
    ModelSummary,
    PolesRead,
    ProvenanceRead,
)
from app.engine.core import cost, frequency, modes
from app.engine.core.jsonable import plain
from app.engine.core.statespace import StateSpace, pole_report

#: ``get_row(session, model_id, field="id")``: the stored model; NotFoundError (404) naming ``field``.
get_row = MODELS.get_or_404


def to_state_space(row: Model) -> StateSpace:
    """The engine model of a stored row (matrices bit-exact)."""
    n, m, p = row.n_states, row.n_inputs, row.n_outputs
    return StateSpace.from_arrays(
        unpack(row.A, (n, n)), unpack(row.B, (n, m)), unpack(row.C, (p, n)), unpack(row.D, (p, m)),
        row.inputs, row.outputs, row.units, row.states,
    )


def load_state_space(session: Session, model_id: int) -> StateSpace:
    """The stored model ``model_id`` as an engine ``StateSpace``; NotFoundError (404) if unknown."""
    return to_state_space(get_row(session, model_id))


def unique_name(session: Session, base: str) -> str:
    """``base``, or ``base (2)``, ``base (3)``... whichever is free (within the name column)."""
    return MODELS.unique_name(session, base)


def store_model(
    session: Session,
    sys: StateSpace,
    name: str,
    *,
    source: str = "user",
    description: str = "",
    parent_id: int | None = None,
    rig_id: int | None = None,
    measurement_id: int | None = None,
    meta: dict[str, Any] | None = None,
    make_unique: bool = False,
) -> Model:
    """Store ``sys`` under ``name`` (flushes, does not commit).

    Parameters
    ----------
    source
        One of ``app.db.tables.MODEL_SOURCES`` (``"user"``, ``"seed"``, ``"fe"``, ``"reduced"``,
        ``"identified"``, ``"augmented"``...).
    parent_id, rig_id, measurement_id
        Provenance: the model, rig or measurement this one was derived from.
    make_unique
        Append `` (2)``, `` (3)``... when the name is taken, instead of a 409.

    Raises
    ------
    ConflictError
        The name is taken (and ``make_unique`` is false).
    NotFoundError
        ``parent_id`` names no model.
    """
    if source not in MODEL_SOURCES:
        raise ValueError(f"unknown model source {source!r}; add it to MODEL_SOURCES")
    if parent_id is not None:
        get_row(session, parent_id)
    if not make_unique:
        MODELS.check_name_free(session, name)
    n, m, p = sys.n_states, len(sys.inputs), len(sys.outputs)
    row = Model(
        name=name, source=source, n_states=n, n_inputs=m, n_outputs=p,
        A=pack(sys.A), B=pack(sys.B), C=pack(sys.C), D=pack(sys.D),
        inputs=list(sys.inputs), outputs=list(sys.outputs), states=list(sys.states) if sys.states else None,
        units=dict(sys.units), description=description, meta=dict(meta or {}),
        parent_id=parent_id, rig_id=rig_id, measurement_id=measurement_id,
    )
    if make_unique:
        return MODELS.add_unique(session, row, name)  # atomic: a concurrent taker of the name is retried
    return MODELS.add(session, row)


def summary(row: Model) -> ModelSummary:
    return ModelSummary(
        id=row.id, name=row.name, n_states=row.n_states, n_inputs=row.n_inputs, n_outputs=row.n_outputs,
        inputs=list(row.inputs), outputs=list(row.outputs), states=list(row.states) if row.states else None,
        units=dict(row.units), source=row.source, parent_id=row.parent_id, rig_id=row.rig_id,
        measurement_id=row.measurement_id, description=row.description, created_at=row.created_at,
    )


def detail(row: Model) -> ModelDetail:
    sys = to_state_space(row)
    return ModelDetail(
        **summary(row).model_dump(), A=sys.A.tolist(), B=sys.B.tolist(), C=sys.C.tolist(), D=sys.D.tolist(),
        meta=dict(row.meta or {}),
    )


def check_model_size(body: ModelCreate, settings: Settings) -> None:
    """413 before any numerics for a model over ``HILSTAB_MAX_STATES``."""
    n = len(body.A)
    if n > settings.MAX_STATES:
        raise PayloadTooLargeError(
            f"the model has {n} states; this server accepts at most {settings.MAX_STATES} (HILSTAB_MAX_STATES)",
            field="A",
        )


def create(session: Session, body: ModelCreate, settings: Settings) -> Model:
    """Validate a POST body with the engine and store it (source ``user``)."""
    check_model_size(body, settings)
    sys = StateSpace.from_arrays(body.A, body.B, body.C, body.D, body.inputs, body.outputs, body.units, body.states)
    return store_model(session, sys, body.name, source="user", description=body.description, meta=body.meta)


def list_page(
    session: Session, settings: Settings, *, name: str | None, name_contains: str | None, source: str | None,
    parent_id: int | None, limit: int, offset: int,
) -> ModelList:
    check_limit(limit, settings)
    rows, total = repo.list_models(
        session, name=name, name_contains=name_contains, source=source, parent_id=parent_id,
        limit=limit, offset=offset,
    )
    return ModelList(items=[summary(r) for r in rows], total=total, limit=limit, offset=offset)


def delete(session: Session, model_id: int) -> None:
    """Delete a model and its stored analyses; 409 while anything derived from it is stored."""
    MODELS.delete_guarded(session, model_id)


def poles(session: Session, model_id: int) -> PolesRead:
    row = get_row(session, model_id)
    sys = to_state_space(row)
    report = pole_report(sys)
    report.update(modes.name_poles(report["poles"], mode_names(session, row, sys)))
    return PolesRead.model_validate({"model_id": model_id, **plain(report)})


def mode_names(session: Session, row: Model, sys: StateSpace) -> modes.ModeSet:
    """The names of a stored model's modes (docs/modes.md): matched to the parent model's
    by frequency and shape when it has one, else the rig build's energy-share indices
    (``meta``) or the participation rule."""
    parent = None
    if row.parent_id is not None:
        prow = get_row(session, row.parent_id, "parent_id")
        psys = to_state_space(prow)
        parent = (psys.A, psys.B, psys.C, psys.outputs, prow.meta)
    return modes.model_modes(sys.A, sys.B, sys.C, sys.outputs, row.meta, parent)


def resolve_grid(req: FrequencyResponseRequest, settings: Settings) -> np.ndarray:
    """The frequencies of a request: the explicit list or the (min, max, points) grid."""
    grid_fields = {"omega_min": req.omega_min, "omega_max": req.omega_max, "points": req.points}
    given = [k for k, v in grid_fields.items() if v is not None]
    if req.omega_rad_s is not None:
        if given:
            raise InvalidRequestError(
                f"give either omega_rad_s or omega_min/omega_max/points, not both ({given[0]} given too)", field=given[0]
            )
        points = len(req.omega_rad_s)
    else:
        missing = [k for k, v in grid_fields.items() if v is None]
        if missing:
            raise InvalidRequestError(
                f"give omega_rad_s, or omega_min, omega_max and points ({missing[0]} is missing)", field=missing[0]
            )
        assert req.points is not None
        points = req.points
    if points > settings.MAX_FREQUENCY_POINTS:
        raise PayloadTooLargeError(
            f"{points} frequency points asked for; this server evaluates at most {settings.MAX_FREQUENCY_POINTS} "
            "(HILSTAB_MAX_FREQUENCY_POINTS)",
            field="omega_rad_s" if req.omega_rad_s is not None else "points",
        )
    if req.omega_rad_s is not None:
        return np.asarray(req.omega_rad_s, dtype=np.float64)
    assert req.omega_min is not None and req.omega_max is not None and req.points is not None
    return frequency.frequency_grid(req.omega_min, req.omega_max, req.points, req.spacing)


def frequency_response(
    session: Session, model_id: int, req: FrequencyResponseRequest, settings: Settings
) -> FrequencyResponseRead:
    row = get_row(session, model_id)
    omega = resolve_grid(req, settings)
    outs, ins = len(req.outputs or row.outputs), len(req.inputs or row.inputs)
    budget.check_cost(settings, cost.frequency_response(row.n_states, len(omega), outs, ins),
                      "omega_rad_s" if req.omega_rad_s is not None else "points", budget.SMALLER,
                      floor=(cost.frequency_response(row.n_states, 1, outs, ins), "model_id"))
    sys = to_state_space(row)
    release_connection(session)  # the model is loaded; the response in a worker process (app.domains.kit.isolate)
    out = isolate.run(lambda: plain(frequency.response(sys, omega, req.outputs, req.inputs).to_dict()),
                      what="the frequency response", field="points")
    return FrequencyResponseRead.model_validate({"model_id": model_id, **out})


def provenance(session: Session, model_id: int) -> ProvenanceRead:
    """Parents (own columns and links) and children (derived models, controllers, links)."""
    row = get_row(session, model_id)
    parents: list[dict[str, object]] = []
    for kind, pid in (("model", row.parent_id), ("rig", row.rig_id), ("measurement", row.measurement_id)):
        if pid is not None:
            parents.append({"kind": kind, "id": pid, "relation": "derived_from"})
    parents += links.parents(session, "model", model_id)
    children: list[dict[str, object]] = []
    deps = MODELS.dependants(session, model_id)
    linked = {(c["kind"], c["id"]) for c in links.children(session, "model", model_id)}
    for kind in ("model", "controller"):
        for cid in deps.get(kind, []):
            if (kind, cid) not in linked:
                children.append({"kind": kind, "id": cid, "relation": "derived_from"})
    children += links.children(session, "model", model_id)
    return ProvenanceRead.model_validate({"model_id": model_id, "parents": parents, "children": children})
