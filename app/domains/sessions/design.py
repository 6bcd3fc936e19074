"""The rig design sweep behind ``/ui/rigs/{id}/design`` and storing a design's closed loop.

The sweep (:func:`app.engine.stability.kdsweep.kd_sweep`) is computed once per rig and
request and cached as an analysis (kind ``kd_sweep``) through
:func:`app.domains.analyses.service.cached_analysis`; the page loads it once and every
slider move redraws from it without another request.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from app.config import Settings
from app.db.session import release_connection
from app.domains import budget
from app.domains.analyses.service import Subjects, cached_analysis
from app.domains.kit import isolate
from app.domains.models.service import store_model
from app.domains.rigs.service import check_size, description_of
from app.domains.rigs.service import get_row as get_rig_row
from app.domains.sessions.schemas import DesignModelRead, DesignModelRequest, DesignSweepRequest
from app.engine.core import cost
from app.engine.stability.kdsweep import kd_sweep
from app.engine.structure.rig import build_rig


def sweep(session: Session, rig_id: int, body: DesignSweepRequest, settings: Settings) -> dict[str, Any]:
    row = get_rig_row(session, rig_id)
    desc = description_of(row)
    check_size(desc, settings)
    n = desc.n_states()
    budget.check_cost(settings, cost.kd_sweep(n, body.points), "points", budget.SMALLER,
                      floor=(cost.kd_sweep(n, 2), "rig_id"))

    def compute() -> dict[str, Any]:
        return kd_sweep(build_rig(desc), body.kd_min, body.kd_max, body.points, body.output, body.input,
                        body.radius_rad_s).to_dict()

    stored = cached_analysis(session, "kd_sweep", Subjects(rig_id=row.id), body.model_dump(mode="json"), compute)
    return {**stored.result, "rig_id": row.id, "rig_name": row.name, "rig_version": row.version,
            "analysis": stored.meta()}


def store_design_model(session: Session, rig_id: int, body: DesignModelRequest, settings: Settings,
                       ) -> DesignModelRead:
    """Store the rig's closed loop at one K_D (source ``closed_loop``, rig recorded)."""
    row = get_rig_row(session, rig_id)
    desc = description_of(row)
    check_size(desc, settings)
    budget.check_cost(settings, cost.rig_build(desc.n_states()), "rig_id", "use a rig with fewer elements")
    release_connection(session)  # the rig is loaded; the build in a worker process in a heavy request
    rig = isolate.run(lambda: build_rig(desc), what="the rig build", field="rig_id")
    sys = rig.with_kd(body.kd_Ns_per_m)
    name = body.name or f"{row.name} v{row.version} K_D={body.kd_Ns_per_m:.6g}"
    stored = store_model(
        session, sys, name, source="closed_loop", rig_id=row.id, make_unique=body.name is None,
        description=f"Closed loop of rig {row.id} ({row.name}, version {row.version}) at K_D = "
                    f"{body.kd_Ns_per_m!r} N s/m (eq. 5.9), stored from the design page.",
        meta={"kd_Ns_per_m": body.kd_Ns_per_m, "rig_version": row.version, "kd_base_Ns_per_m": rig.kd_base_Ns_per_m},
    )
    return DesignModelRead(model_id=stored.id, name=stored.name, rig_id=row.id, kd_Ns_per_m=body.kd_Ns_per_m,
                           n_states=sys.n_states)
