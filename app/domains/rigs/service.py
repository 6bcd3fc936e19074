"""Rigs: validate and store descriptions (versioned), build FE models, modes, calibration.

The engine does the work (``app.engine.structure.rig``, ``app.engine.structure.calibrate``); this layer
stores rig versions and the FE models built from them, and keeps requests within the
server's limits before any numerics run.
"""

from __future__ import annotations

import uuid
from typing import Any

from sqlalchemy.orm import Session

from app.config import Settings
from app.db.session import release_connection
from app.db.tables import Rig
from app.domains import budget
from app.domains.errors import InvalidRequestError, PayloadTooLargeError
from app.domains.kit import isolate
from app.domains.kit.pages import check_limit
from app.domains.models.service import store_model
from app.domains.provenance import add_link
from app.domains.rigs import repository as repo
from app.domains.rigs.repository import RIGS
from app.domains.rigs.schemas import (
    BuildRead,
    CalibrateRead,
    CalibrateRequest,
    ModesRead,
    PresetList,
    PresetRead,
    RigCreate,
    RigList,
    RigRead,
    RigSummary,
    RigVersion,
)
from app.engine.core import cost
from app.engine.core.jsonable import plain
from app.engine.structure.calibrate import calibrate as engine_calibrate
from app.engine.structure.rig import RigDescription, RigModel, build_rig, list_presets, load_preset

#: ``get_row(session, rig_id, field="id")``: the stored rig version; NotFoundError (404) naming ``field``.
get_row = RIGS.get_or_404


def check_size(desc: RigDescription, settings: Settings) -> None:
    """413 before any numerics for a rig whose model would exceed ``HILSTAB_MAX_STATES``."""
    n = desc.n_states()
    if n > settings.MAX_STATES:
        raise PayloadTooLargeError(
            f"the rig's model would have {n} states; this server builds at most {settings.MAX_STATES} "
            "(HILSTAB_MAX_STATES); use fewer elements", field="segments")


def description_of(row: Rig) -> RigDescription:
    return RigDescription.from_dict(row.document)


def checked_description(session: Session, rig_id: int, settings: Settings) -> RigDescription:
    """The description of stored rig ``rig_id`` (404 if unknown), within the server's size limit (413)."""
    desc = description_of(get_row(session, rig_id))
    check_size(desc, settings)
    return desc


def summary(session: Session, row: Rig) -> RigSummary:
    return RigSummary(id=row.id, lineage=row.lineage, version=row.version, name=row.name,
                      description=row.description, created_at=row.created_at,
                      n_versions=repo.count_versions(session, row.lineage))


def read(session: Session, row: Rig) -> RigRead:
    vs = repo.versions(session, row.lineage)
    return RigRead(
        **summary(session, row).model_dump(), document=dict(row.document),
        versions=[RigVersion(id=v.id, version=v.version, created_at=v.created_at) for v in vs],
    )


def create(session: Session, body: RigCreate, settings: Settings) -> Rig:
    """Validate a rig document with the engine (422 naming the field) and store version 1."""
    fields = body.model_dump(exclude_none=True)
    preset = fields.pop("preset", None)
    if preset is not None:
        doc: dict[str, Any] = load_preset(preset).to_dict()
        doc.update(fields)
    else:
        if "segments" not in fields:
            raise InvalidRequestError("a rig needs segments (or give a preset)", field="segments")
        doc = fields
    desc = RigDescription.from_dict(doc)
    check_size(desc, settings)
    row = Rig(lineage=uuid.uuid4().hex, version=1, name=desc.name, document=desc.to_dict(),
              description=desc.description, meta={"preset": preset} if preset else {})
    return RIGS.add(session, row)


def list_page(session: Session, settings: Settings, *, name: str | None, all_versions: bool, limit: int,
              offset: int) -> RigList:
    check_limit(limit, settings)
    rows, total = repo.list_latest(session, name=name, all_versions=all_versions, limit=limit, offset=offset)
    return RigList(items=[summary(session, r) for r in rows], total=total, limit=limit, offset=offset)


def _built(session: Session, rig_id: int, settings: Settings) -> tuple[Rig, RigModel]:
    row, desc = get_row(session, rig_id), checked_description(session, rig_id, settings)
    # in a heavy request (build) a worker process: stopped on cancel or time-out, memory-limited
    return row, isolate.run(lambda: build_rig(desc), what="the rig build", field="segments")


def build(session: Session, rig_id: int, settings: Settings) -> BuildRead:
    """Build the closed-loop FE model (eq. 5.9) and store it (source ``fe``, rig_id recorded).

    A rig version is immutable, so a second build returns the model stored by the first.
    """
    n = checked_description(session, rig_id, settings).n_states()
    budget.check_cost(settings, cost.rig_build(n), "rig_id", "use fewer elements (segments[].elements)")
    row, model = _built(session, rig_id, settings)
    existing = repo.fe_model(session, row.id)
    reused = existing is not None
    if existing is None:
        meta = {k: v for k, v in model.summary().items() if k in
                ("n_structural_states", "n_controller_states", "pitching_mode_index", "tool_mode_index",
                 "kd_base_Ns_per_m")}
        meta["rig_version"] = row.version
        stored = store_model(
            session, model.model, f"{row.name} v{row.version} FE", source="fe", rig_id=row.id, make_unique=True,
            description=f"Closed-loop FE model (eq. 5.9) of rig {row.id} ({row.name}, version {row.version}).",
            meta=meta,
        )
        model_id = stored.id
    else:
        model_id = existing.id
    s = plain(model.summary())
    return BuildRead(model_id=model_id, rig_id=row.id, reused=reused, **{k: s[k] for k in (
        "n_states", "n_structural_states", "n_controller_states", "natural_frequencies_rad_s", "damping_ratios",
        "modes", "real_poles_per_s", "pitching_mode_index", "tool_mode_index", "kd_base_Ns_per_m")})


def modes(session: Session, rig_id: int, count: int, settings: Settings) -> ModesRead:
    """The first ``count`` modes with their shapes (deflection and slope per node, Fig. 5.5)."""
    row, model = _built(session, rig_id, settings)
    count = min(count, len(model.modes))
    shapes = model.mode_shapes(count) if count else []
    items = plain([{**m.to_dict(), **{k: v for k, v in s.to_dict().items() if k not in ("index", "omega_n_rad_s")}}
                   for m, s in zip(model.modes[:count], shapes, strict=True)], "modes")
    return ModesRead.model_validate({"rig_id": row.id, "count": count,
                                     "mode_criterion": model.description.mode_criterion.to_dict(), "modes": items})


def _check_calibration(settings: Settings, desc: RigDescription, evaluations: int, points: int = 0,
                       channels: int = 0) -> None:
    """413 naming max_evaluations, or the rig when one evaluation is over budget already."""
    n = desc.n_states()
    budget.check_cost(settings, cost.calibrate(n, evaluations, points, channels), "max_evaluations",
                      "allow fewer evaluations, or calibrate a rig with fewer elements",
                      floor=(cost.calibrate(n, 1, points, channels), "rig_id"))


def calibrate(session: Session, rig_id: int, body: CalibrateRequest, settings: Settings) -> CalibrateRead:
    """Fit the listed parameters to the targets; store the result as a new version of the rig."""
    row = get_row(session, rig_id)
    desc = checked_description(session, rig_id, settings)
    if body.measurement_id is not None:
        if body.targets is not None:
            raise InvalidRequestError("give modal targets or a measurement_id, not both", field="targets")
        from app.domains.measurements import service as meas_service
        from app.engine.structure.calibrate import calibrate_frf

        meas_row = meas_service.get_row(session, body.measurement_id, field="measurement_id")
        points = sum(s.points for s in meas_row.sets)
        channels = max((len(s.channels) for s in meas_row.sets), default=0)
        _check_calibration(settings, desc, body.max_evaluations, points, channels)
        fds = meas_service.to_frequency_data(meas_row)
        release_connection(session)  # inputs loaded: no pooled connection held while fitting
        result: Any = isolate.run(lambda: calibrate_frf(
            desc, fds, body.parameters, bounds=body.bounds, max_evaluations=body.max_evaluations,
            n_averages=body.n_averages), what="the FRF calibration", field="max_evaluations")
    else:
        if body.targets is None:
            raise InvalidRequestError("give modal targets or a measurement_id", field="targets")
        if body.bounds is not None or any(isinstance(p, str) for p in body.parameters):
            raise InvalidRequestError("modal targets take parameters as {path, lower, upper} objects (bounds and "
                                      "plain paths go with measurement_id)", field="parameters")
        _check_calibration(settings, desc, body.max_evaluations)
        release_connection(session)
        result = isolate.run(lambda: engine_calibrate(
            desc, body.targets, body.parameters, regularisation=body.regularisation, max_evaluations=body.max_evaluations),
            what="the modal calibration", field="max_evaluations")
    out = plain(result.to_dict())
    new = Rig(lineage=row.lineage, version=repo.next_version(session, row.lineage), name=row.name,
              document=result.rig.to_dict(), description=row.description,
              meta={"calibrated_from": row.id, "calibration": {k: out[k] for k in ("parameters", "residuals", "frf_fit")
                                                               if k in out},
                    **({"calibrated_to_measurement": body.measurement_id} if body.measurement_id else {})})
    RIGS.add(session, new)
    add_link(session, "rig", new.id, "rig", row.id, relation="calibrated_from")
    return CalibrateRead(rig=read(session, new), previous_rig_id=row.id, **out)


def presets() -> PresetList:
    return PresetList(items=[PresetRead(name=p["name"], description=p["description"],
                                        document=load_preset(p["name"]).to_dict()) for p in list_presets()])
