"""Synthesis: pose the problem, design and verify (engine), store the controller."""

from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from app.config import Settings
from app.db.arrays import pack, unpack
from app.db.session import release_connection
from app.db.tables import Controller
from app.domains import budget
from app.domains.errors import PayloadTooLargeError
from app.domains.kit import isolate
from app.domains.models.service import get_row, to_state_space
from app.domains.synthesis.repository import CONTROLLERS
from app.domains.synthesis.schemas import (
    ControllerRead,
    ModelSynthesizeRequest,
    PlantSynthesizeRequest,
    SynthesisRead,
    SynthesizeOptions,
)
from app.engine.core.jsonable import plain
from app.engine.synthesis import GeneralizedPlant, from_model, plant_from_dict, synthesize
from app.engine.synthesis.budget import SynthesisCost, estimate_sizes
from app.engine.synthesis.budget import estimate as estimate_cost
from app.engine.synthesis.compare import report
from app.engine.synthesis.plant import check_roles


def _design(plant: GeneralizedPlant, body: SynthesizeOptions) -> tuple[dict[str, Any], Any]:
    res = synthesize(
        plant, body.method, constraints=body.constraints.model_dump(exclude_none=True),
        solver=body.solver, backoff=body.backoff,
    )
    return plain(report(plant, res)), res


def _store(session: Session, out: dict[str, Any], res: Any, model_id: int | None, body: SynthesizeOptions,
           what: str) -> Controller:
    if body.name is not None:
        CONTROLLERS.check_name_free(session, body.name)
        name = body.name
    else:
        name = f"{body.method} {what}"  # a base: add_unique below allocates the free name atomically
    c = res.controller
    static = res.K is not None
    row = Controller(
        name=name, kind="static" if static else "dynamic", method=body.method, model_id=model_id,
        n_states=0 if static else c.order, n_inputs=len(res.y_names), n_outputs=len(res.u_names),
        A=None if static else pack(c.Ak), B=None if static else pack(c.Bk), C=None if static else pack(c.Ck),
        D=pack(c.Dk), inputs=list(res.y_names), outputs=list(res.u_names), result=out,
        description=f"{body.method} {res.structure.replace('_', ' ')} design, verified "
        f"(bound {out['bound']}, achieved {out['achieved']})",
    )
    return CONTROLLERS.add(session, row) if body.name is not None else CONTROLLERS.add_unique(session, row, name)


def check_budget(settings: Settings | None, plant: GeneralizedPlant | SynthesisCost, method: str, field: str) -> None:
    """413 naming ``field`` when the synthesis is estimated over the request budgets (before any LMI is built)."""
    if settings is None:
        return
    cost = plant if isinstance(plant, SynthesisCost) else estimate_cost(plant, method)
    what = (f"the {method} synthesis of {cost.n_states} states ({'output' if cost.output_feedback else 'state'} "
            f"feedback, {cost.n_vars} LMI variables)")
    budget.check(settings, what, cost.memory_mb, cost.seconds, field,
                 "reduce the model first (POST /api/v1/models/{id}/reduce) to a few tens of states")


def synthesize_for_model(session: Session, model_id: int, body: ModelSynthesizeRequest,
                         settings: Settings | None = None) -> SynthesisRead:
    """Design for stored model ``model_id`` from its channel roles; store the controller (parent = the model)."""
    mrow = get_row(session, model_id)
    # the roles against the stored channel names first: a bad request is a 422 naming the role,
    # whatever the model's size (the budget below would otherwise answer 413 for it)
    check_roles(mrow.inputs, mrow.outputs, body.roles, body.weights)
    # the lower estimate from the stored sizes first (state feedback when as many measurements as
    # states): a model far too large is refused before its arrays are read or its plant is built
    measured = body.roles.get("measured") if isinstance(body.roles, dict) else None
    ny = len(measured) if isinstance(measured, list) else mrow.n_outputs
    check_budget(settings, estimate_sizes(body.method, mrow.n_states, 1, ny, ny == mrow.n_states), body.method,
                 "model_id")
    sys = to_state_space(mrow)
    plant = from_model(sys, body.roles, body.weights)
    check_budget(settings, plant, body.method, "model_id")
    release_connection(session)  # the model is loaded: no pooled connection held during the LMIs
    out, res = isolate.run(lambda: _design(plant, body), what=f"the {body.method} synthesis", field="model_id")
    row = _store(session, out, res, model_id, body, f"for model {model_id}")
    return SynthesisRead.model_validate({"controller_id": row.id, "model_id": model_id, **out})


def synthesize_for_plant(session: Session, body: PlantSynthesizeRequest, settings: Settings) -> SynthesisRead:
    """Design for a generalised plant given in the request; store the controller (no parent model)."""
    A = body.plant.get("A")
    if isinstance(A, list) and len(A) > settings.MAX_STATES:
        raise PayloadTooLargeError(
            f"the plant has {len(A)} states; this server accepts at most {settings.MAX_STATES}", field="plant.A"
        )
    plant = plant_from_dict(body.plant)
    check_budget(settings, plant, body.method, "plant.A")
    release_connection(session)
    out, res = isolate.run(lambda: _design(plant, body), what=f"the {body.method} synthesis", field="plant.A")
    row = _store(session, out, res, None, body, "for a generalised plant")
    return SynthesisRead.model_validate({"controller_id": row.id, "model_id": None, **out})


def _controller_dict(row: Controller) -> dict[str, Any]:
    ny, nu, nk = row.n_inputs, row.n_outputs, row.n_states
    D = unpack(row.D, (nu, ny))
    if row.kind == "static":
        return {"K": D.tolist(), "inputs": list(row.inputs), "outputs": list(row.outputs)}
    assert row.A is not None and row.B is not None and row.C is not None
    return {
        "A": unpack(row.A, (nk, nk)).tolist(), "B": unpack(row.B, (nk, ny)).tolist(),
        "C": unpack(row.C, (nu, nk)).tolist(), "D": np.asarray(D).tolist(),
        "inputs": list(row.inputs), "outputs": list(row.outputs),
    }


def get_controller(session: Session, controller_id: int) -> ControllerRead:
    row = CONTROLLERS.get_or_404(session, controller_id)
    return ControllerRead(
        id=row.id, name=row.name, kind=row.kind, method=row.method, model_id=row.model_id, n_states=row.n_states,
        inputs=list(row.inputs), outputs=list(row.outputs), controller=_controller_dict(row),
        result=dict(row.result or {}), description=row.description,
    )


def delete_controller(session: Session, controller_id: int) -> None:
    CONTROLLERS.delete_guarded(session, controller_id)
