"""Exports and discretisation: load the stored objects, call the engine's writers."""

from __future__ import annotations

import re
from typing import Any

from sqlalchemy.orm import Session

from app.db.session import release_connection
from app.domains.exports.schemas import DiscretizeRead, DiscretizeRequest
from app.domains.kit import isolate
from app.domains.measurements.service import get_row as get_measurement_row
from app.domains.measurements.service import to_frequency_data
from app.domains.models.service import get_row as get_model_row
from app.domains.models.service import load_state_space, to_state_space
from app.domains.synthesis.service import get_controller
from app.engine.io.export import export_measurement, export_model
from app.engine.io.matfile import savemat_bytes
from app.engine.synthesis.discrete import discretization_report


def _file_stem(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "export"


def model_export(session: Session, model_id: int, fmt: str) -> tuple[bytes, str, str]:
    """(content, media type, file name) of stored model ``model_id`` in ``fmt``."""
    row = get_model_row(session, model_id)
    content, media, suffix = export_model(to_state_space(row), fmt, row.name, row.description or "")
    return content, media, _file_stem(row.name) + suffix


def measurement_export(session: Session, measurement_id: int, fmt: str) -> tuple[bytes, str, str]:
    """(content, media type, file name) of stored measurement ``measurement_id`` in ``fmt``."""
    row = get_measurement_row(session, measurement_id)
    content, media, suffix = export_measurement(to_frequency_data(row), fmt)
    return content, media, _file_stem(row.name) + suffix


def discretize(session: Session, controller_id: int, body: DiscretizeRequest) -> tuple[dict[str, Any], Any]:
    """The discretisation report of stored controller ``controller_id`` and the engine's controller."""
    ctrl = get_controller(session, controller_id)
    model_id = body.model_id if body.model_id is not None else ctrl.model_id
    model = load_state_space(session, model_id) if model_id is not None else None
    release_connection(session)  # inputs loaded; the engine in a worker process in a heavy request
    report, dc = isolate.run(lambda: discretization_report(
        ctrl.controller.model_dump(exclude_none=True), body.sample_time_s, body.method, body.prewarp_rad_s,
        model, body.cutting_output, body.cutting_input, body.delay_samples, body.prefix,
    ), what="the discretisation", field="model_id")
    if report["closed_loop"] is not None:
        report["closed_loop"]["model_id"] = model_id
    return {"controller_id": controller_id, **report}, dc


def discretize_read(session: Session, controller_id: int, body: DiscretizeRequest) -> DiscretizeRead:
    report, _ = discretize(session, controller_id, body)
    return DiscretizeRead.model_validate(report)


def discretize_mat(session: Session, controller_id: int, body: DiscretizeRequest) -> tuple[bytes, str]:
    """The discrete matrices as a ``.mat`` file and its name."""
    _, dc = discretize(session, controller_id, body)
    return savemat_bytes(dc.mat_variables()), f"{body.prefix}.mat"
