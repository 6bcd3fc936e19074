"""Diagnose a stored model against a stored measurement; store the augmented model.

The engine (:func:`app.engine.diagnose.diagnose`) does the work; here the model and the
measurement are loaded (404 for unknown ids), the report is stored as an analysis (an
identical request returns it, and the augmented model it stored, without recomputing),
and, when effects were found, the augmented model is stored with source
``augmented``, parent = the model and the measurement recorded, the exact delays and
the effects in its meta.

Decision (issue 6): an unstable model is diagnosed (the comparison does not need
stability); the impact's b_max is then null with the reason in ``impact.b_max_note``.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from app.config import Settings
from app.domains import budget
from app.domains.analyses.service import Subjects, cached_analysis
from app.domains.diagnosis.schemas import DiagnoseRequest
from app.domains.kit import isolate
from app.domains.measurements import service as meas_service
from app.domains.models.service import get_row, store_model, to_state_space
from app.domains.rigs import service as rigs_service
from app.engine.core import cost
from app.engine.diagnose import diagnose as engine_diagnose


def diagnose(session: Session, model_id: int, body: DiagnoseRequest, settings: Settings | None = None,
             ) -> dict[str, Any]:
    """Run the diagnosis of model ``model_id`` against ``body.measurement_id``."""
    row = get_row(session, model_id)
    meas_row = meas_service.get_row(session, body.measurement_id, field="measurement_id")
    # the sizes from the stored columns, before any array is read (413 naming the larger subject)
    points = sum(s.points for s in meas_row.sets)
    channels = max((len(s.channels) for s in meas_row.sets), default=0)
    estimate = cost.diagnose(row.n_states, points, channels)
    budget.check_cost(settings, estimate, "measurement_id", budget.AS_JOB,
                      floor=(cost.diagnose(row.n_states, 1, channels), "model_id"))
    request = body.model_dump(mode="json", exclude={"measurement_id"})
    # the inputs are loaded before the connection is released (cached_analysis) and the engine runs
    sys_ = to_state_space(row)
    fds = meas_service.to_frequency_data(meas_row)
    # a model built from a stored rig can be explained physically (parameter_error);
    # the engine checks that the model is that rig's build before moving parameters
    rig = rigs_service.description_of(rigs_service.get_row(session, row.rig_id)) if row.rig_id else None

    def compute() -> dict[str, Any]:
        # the engine in a worker process (stopped on cancel or time-out); storing stays here
        rep = isolate.run(lambda: engine_diagnose(
            sys_, fds, effects=body.effects, max_effects=body.max_effects, n_averages=body.n_averages,
            pade_order=body.pade_order, rig=rig, rig_parameters=body.rig_parameters),
            what="the diagnosis", field="measurement_id")
        aug_id = None
        if rep.augmented is not None:
            kinds = ", ".join(e["kind"] for e in rep.effects if e["realised"])
            name = body.name or f"{row.name} augmented ({kinds})"
            meta = {
                "diagnosis": {
                    "measurement_id": meas_row.id,
                    "effects": [{"kind": e["kind"], "parameters": e["parameters"]} for e in rep.effects],
                    **{k: v for k, v in rep.augmented.to_dict().items() if k != "model"},
                },
                "exact_input_delays_s": dict(rep.augmented.input_delays_s),
            }
            stored = store_model(
                session, rep.augmented.model, name, source="augmented", parent_id=row.id, rig_id=row.rig_id,
                measurement_id=meas_row.id, meta=meta, make_unique=body.name is None,
                description=f"model {row.id} with the effects diagnosed against measurement {meas_row.id}: {kinds}"
                + (f"; delays as order-{rep.augmented.pade_order} Pade approximants (exact delays in meta)"
                   if rep.augmented.input_delays_s else ""),
            )
            aug_id = stored.id
        return rep.to_dict(augmented_model_id=aug_id)

    stored_analysis = cached_analysis(
        session, "diagnosis", Subjects(model_id=row.id, measurement_id=meas_row.id), request, compute,
        isolated=False,
    )
    return {**stored_analysis.result, "analysis": stored_analysis.meta()}
