"""Measurements: parse (CSV or JSON) with the engine, store bit-exactly, load as FrequencyData.

Helpers other domains reuse: :func:`load_frequency_data` (the stored sets as engine
``FrequencyData``, one per excitation level; 404 if unknown) and :func:`get_row`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from sqlalchemy.orm import Session

from app.config import Settings
from app.db.arrays import pack, unpack
from app.db.tables import Measurement, MeasurementSet
from app.domains.errors import InvalidRequestError, PayloadTooLargeError
from app.domains.kit.pages import check_limit
from app.domains.measurements import repository as repo
from app.domains.measurements.repository import MEASUREMENTS
from app.domains.measurements.schemas import (
    MeasurementCreate,
    MeasurementDetail,
    MeasurementList,
    MeasurementSummary,
)
from app.domains.rigs.repository import RIGS
from app.engine.core import fdata
from app.engine.core.fdata import FrequencyData
from app.engine.io.detect import detect_format

#: ``get_row(session, measurement_id, field="id")``: the stored measurement (with its sets); 404
#: naming ``field`` if unknown.
get_row = MEASUREMENTS.get_or_404


def to_frequency_data(row: Measurement) -> list[FrequencyData]:
    out = []
    for s in row.sets:
        k, f = len(s.channels), s.points
        out.append(FrequencyData(
            unpack(s.omega_rad_s, (f,)),
            tuple((str(o), str(i)) for o, i in s.channels),
            unpack(s.response, (k, f), "c16"),
            unpack(s.std, (k, f)) if s.std is not None else None,
            unpack(s.coherence, (k, f)) if s.coherence is not None else None,
            s.excitation_level,
            dict(row.units),
        ))
    return out


def load_frequency_data(session: Session, measurement_id: int) -> list[FrequencyData]:
    """The stored measurement as engine FrequencyData, one per excitation level (404 if unknown)."""
    return to_frequency_data(get_row(session, measurement_id))


def check_limits(sets: Sequence[FrequencyData], settings: Settings) -> None:
    for fd in sets:
        if fd.points > settings.MAX_FREQUENCY_POINTS:
            raise PayloadTooLargeError(
                f"the measurement has {fd.points} frequency points; this server accepts at most "
                f"{settings.MAX_FREQUENCY_POINTS} (HILSTAB_MAX_FREQUENCY_POINTS)",
                field="omega_rad_s",
            )


def store_measurement(
    session: Session, sets: Sequence[FrequencyData], name: str, *, description: str = "",
    rig_id: int | None = None, meta: dict[str, Any] | None = None,
) -> Measurement:
    """Store validated FrequencyData sets (flushes, does not commit); 409 if the name is taken."""
    name = name.strip()
    if not name:
        raise InvalidRequestError("name must not be blank", field="name")
    if not sets:
        raise InvalidRequestError("a measurement needs at least one data set", field="channels")
    MEASUREMENTS.check_name_free(session, name)
    if rig_id is not None:
        RIGS.get_or_404(session, rig_id)
    outputs = list(dict.fromkeys(o for fd in sets for o in fd.outputs))
    inputs = list(dict.fromkeys(i for fd in sets for i in fd.inputs))
    first = sets[0]
    row = Measurement(
        name=name, units=dict(first.units), outputs=outputs, inputs=inputs, n_levels=len(sets),
        excitation_levels=[fd.excitation_level for fd in sets], points=first.points,
        omega_min_rad_s=float(min(fd.omega_rad_s[0] for fd in sets)),
        omega_max_rad_s=float(max(fd.omega_rad_s[-1] for fd in sets)),
        description=description, meta=dict(meta or {}), rig_id=rig_id,
    )
    for k, fd in enumerate(sets):
        row.sets.append(MeasurementSet(
            position=k, excitation_level=fd.excitation_level, channels=[list(c) for c in fd.channels],
            points=fd.points, omega_rad_s=pack(fd.omega_rad_s), response=pack(fd.response, "c16"),
            std=pack(fd.std) if fd.std is not None else None,
            coherence=pack(fd.coherence) if fd.coherence is not None else None,
        ))
    return MEASUREMENTS.add(session, row)


def create_from_json(session: Session, body: MeasurementCreate, settings: Settings) -> Measurement:
    data = body.model_dump(exclude_none=True, exclude={"name", "description", "rig_id", "meta"})
    if "levels" in data and ("omega_rad_s" in data or "channels" in data):
        raise InvalidRequestError("give either levels or omega_rad_s and channels, not both", field="levels")
    for lvl in data.get("levels", []):
        lvl["units"] = data.get("units")
    if body.omega_rad_s is not None and len(body.omega_rad_s) > settings.MAX_FREQUENCY_POINTS:
        raise PayloadTooLargeError(
            f"the measurement has {len(body.omega_rad_s)} frequency points; this server accepts at most "
            f"{settings.MAX_FREQUENCY_POINTS} (HILSTAB_MAX_FREQUENCY_POINTS)", field="omega_rad_s",
        )
    sets = fdata.from_dict(data)
    check_limits(sets, settings)
    return store_measurement(session, sets, body.name, description=body.description, rig_id=body.rig_id, meta=body.meta)


def create_from_csv(
    session: Session, text: str | bytes, name: str, settings: Settings, *, units: dict[str, str] | None = None,
    description: str = "", rig_id: int | None = None, filename: str | None = None,
    options: dict[str, Any] | None = None,
) -> Measurement:
    """Store an uploaded file: long or wide CSV, UFF 58 or .mat, detected by content (``fdata.read_measurement``)."""
    data = text.encode("utf-8") if isinstance(text, str) else text
    opts = {**(options or {}), "units": units}
    sets = fdata.read_measurement(data, filename, opts)
    check_limits(sets, settings)
    # what was read and converted, so a stored receptance says where it came from
    source = {"format": opts.get("format") or detect_format(data, filename), "filename": filename,
              "quantity": opts.get("quantity"), "channel_map": opts.get("channel_map")}
    return store_measurement(session, sets, name, description=description, rig_id=rig_id,
                             meta={"source_file": source})


def summary(row: Measurement) -> MeasurementSummary:
    return MeasurementSummary(
        id=row.id, name=row.name, outputs=list(row.outputs), inputs=list(row.inputs), points=row.points,
        omega_min_rad_s=row.omega_min_rad_s, omega_max_rad_s=row.omega_max_rad_s, n_levels=row.n_levels,
        excitation_levels=list(row.excitation_levels), units=dict(row.units), description=row.description,
        rig_id=row.rig_id, created_at=row.created_at,
    )


def detail(row: Measurement) -> MeasurementDetail:
    sets = to_frequency_data(row)
    levels = [fd.to_dict() for fd in sets]
    body: dict[str, Any] = {
        **summary(row).model_dump(), "omega_rad_s": levels[0]["omega_rad_s"], "channels": levels[0]["channels"],
        "meta": dict(row.meta or {}),
    }
    if len(levels) > 1:
        body["levels"] = [
            {"excitation_level": fd.excitation_level, "omega_rad_s": d["omega_rad_s"], "channels": d["channels"]}
            for fd, d in zip(sets, levels, strict=True)
        ]
    return MeasurementDetail.model_validate(body)


def list_page(
    session: Session, settings: Settings, *, name: str | None, name_contains: str | None, rig_id: int | None,
    limit: int, offset: int,
) -> MeasurementList:
    check_limit(limit, settings)
    rows, total = repo.list_measurements(
        session, name=name, name_contains=name_contains, rig_id=rig_id, limit=limit, offset=offset
    )
    return MeasurementList(items=[summary(r) for r in rows], total=total, limit=limit, offset=offset)


def delete(session: Session, measurement_id: int) -> None:
    """Delete a measurement and its stored analyses; 409 while models derived from it are stored."""
    MEASUREMENTS.delete_guarded(session, measurement_id)
