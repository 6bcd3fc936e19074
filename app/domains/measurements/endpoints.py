"""``/api/v1/measurements``: upload (CSV or JSON), list, read, delete measured FRF data."""

from __future__ import annotations

import json
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request, Response, status
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile

from app.api.body import BodyRoute, read_json
from app.api.deps import SessionDep, SettingsDep
from app.api.params import MeasurementId, PageDep, id_filter
from app.domains.errors import (
    InvalidRequestError,
    RequestValidationFailed,
    UnsupportedMediaTypeError,
)
from app.domains.measurements import service
from app.domains.measurements.schemas import (
    MeasurementCreate,
    MeasurementDetail,
    MeasurementList,
    MeasurementSummary,
)

router = APIRouter(prefix="/measurements", tags=["measurements"], route_class=BodyRoute)

_CSV_DOC = (
    "Long CSV, header `omega_rad_s,output,input,real,imag` (or `magnitude,phase_deg` instead of "
    "`real,imag`), optional `coherence`, `std`, `excitation_level`; or wide CSV, UFF dataset 58 or MATLAB "
    ".mat (detected from the content, see docs/files.md). Every channel shares one strictly "
    "increasing grid of positive frequencies."
)

_UPLOAD_OPENAPI: dict[str, Any] = {
    "requestBody": {
        "required": True,
        "content": {
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "required": ["file", "name"],
                    "properties": {
                        "file": {"type": "string", "format": "binary", "description": _CSV_DOC},
                        "name": {"type": "string", "minLength": 1, "maxLength": 200, "pattern": r"^[^\u0000]*\S[^\u0000]*$",
                                 "description": "Unique name (not blank)."},
                        "units": {"type": "string", "description": 'JSON, e.g. {"length": "mm", "force": "N"}'},
                        "description": {"type": "string"},
                        "rig_id": {"type": "integer", "minimum": 1},
                        "channel_map": {"type": "string", "description": 'JSON, e.g. {"12:+1": "w", "2:+1": "y_t"}'},
                        "quantity": {"type": "string", "enum": ["displacement", "velocity", "acceleration"]},
                        "frequency_unit": {"type": "string", "enum": ["Hz", "rad/s"]},
                        "frequency_variable": {"type": "string", "description": ".mat frequency variable"},
                        "format": {"type": "string", "enum": ["csv", "csv-wide", "uff58", "mat", "json"]},
                        "drop_zero_frequency": {"type": "boolean"},
                    },
                }
            },
            "application/json": {"schema": {"$ref": "#/components/schemas/MeasurementCreate"}},
        },
    },
    # declared here, not in ERROR_RESPONSES: only this route reads its body by hand and refuses other types
    "responses": {"415": {"description": "Neither multipart/form-data nor JSON (Content-Type is named).",
                          "content": {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorResponse"}}}}},
}


def _validation_error(exc: ValidationError) -> RequestValidationFailed:
    from app.api.errors import field_path

    err = exc.errors()[0]
    field = field_path(err.get("loc", ()))
    return RequestValidationFailed(f"{field or 'body'}: {err.get('msg')}", field=field)


async def _form_upload(request: Request) -> dict[str, Any]:
    form = await request.form(max_files=1, max_fields=16)
    file = form.get("file")
    if not isinstance(file, UploadFile):
        raise InvalidRequestError("the multipart upload needs a measurement file in the field 'file'", field="file")
    raw = await file.read()  # the readers detect the format from the bytes (and refuse NUL in text formats)
    name = form.get("name")
    if not isinstance(name, str) or not name.strip():
        raise InvalidRequestError("the multipart upload needs a 'name' field", field="name")
    if len(name.strip()) > 200:
        raise InvalidRequestError("name must be at most 200 characters", field="name")
    for field, value in (("name", name), ("description", form.get("description"))):
        if isinstance(value, str) and "\x00" in value:
            raise InvalidRequestError("text must not contain the NUL character (U+0000)", field=field)
    units: dict[str, str] | None = None
    units_raw = form.get("units")
    if isinstance(units_raw, str) and units_raw.strip():
        try:
            parsed = json.loads(units_raw)
        except json.JSONDecodeError:
            raise InvalidRequestError('units must be JSON such as {"length": "mm"}', field="units") from None
        if not isinstance(parsed, dict) or not all(isinstance(v, str) for v in parsed.values()):
            raise InvalidRequestError('units must be a JSON object of strings such as {"length": "mm"}', field="units")
        units = parsed
    rig_id: int | None = None
    rig_raw = form.get("rig_id")
    if isinstance(rig_raw, str) and rig_raw.strip():
        if not rig_raw.strip().isdigit():
            raise InvalidRequestError("rig_id must be an integer", field="rig_id")
        rig_id = int(rig_raw)
    description = form.get("description")
    return {
        "data": raw, "name": name.strip(), "units": units, "rig_id": rig_id,
        "description": description if isinstance(description, str) else "",
        "filename": file.filename, "options": _read_options(form),
    }


def _read_options(form: Any) -> dict[str, Any]:
    """The file-reading options of the upload form (``app.engine.io.options.ReadOptions``)."""
    options: dict[str, Any] = {}
    for key in ("quantity", "frequency_unit", "frequency_variable", "format"):
        value = form.get(key)
        if isinstance(value, str) and value.strip():
            options[key] = value.strip()
    raw_map = form.get("channel_map")
    if isinstance(raw_map, str) and raw_map.strip():
        try:
            options["channel_map"] = json.loads(raw_map)
        except json.JSONDecodeError:
            raise InvalidRequestError('channel_map must be JSON such as {"12:+1": "w"}', field="channel_map") from None
    drop = form.get("drop_zero_frequency")
    if isinstance(drop, str) and drop.strip():
        if drop.strip().lower() not in ("true", "false"):
            raise InvalidRequestError("drop_zero_frequency must be true or false", field="drop_zero_frequency")
        options["drop_zero_frequency"] = drop.strip().lower() == "true"
    return options


@router.post("", status_code=status.HTTP_201_CREATED, response_model=MeasurementSummary,
             openapi_extra=_UPLOAD_OPENAPI)
async def create(
    request: Request, session: SessionDep, settings: SettingsDep, response: Response
) -> MeasurementSummary:
    """Store measured frequency-response data: a CSV upload (multipart `file` + `name`) or a JSON body."""
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype == "multipart/form-data":
        form = await _form_upload(request)
        row = await run_in_threadpool(
            service.create_from_csv, session, form["data"], form["name"], settings, units=form["units"],
            description=form["description"], rig_id=form["rig_id"], filename=form["filename"],
            options=form["options"],
        )
    elif ctype == "application/json" or ctype.endswith("+json"):
        data = await read_json(request)  # a large body parses in a worker thread (app.api.body)
        try:
            body = MeasurementCreate.model_validate(data)
        except ValidationError as exc:
            raise _validation_error(exc) from None
        row = await run_in_threadpool(service.create_from_json, session, body, settings)
    else:
        raise UnsupportedMediaTypeError(
            f"send multipart/form-data (CSV file) or application/json, not {ctype or 'no content type'}",
            field="Content-Type",
        )
    response.headers["Location"] = f"/api/v1/measurements/{row.id}"
    return service.summary(row)


@router.get("", response_model=MeasurementList)
def list_(
    session: SessionDep,
    settings: SettingsDep,
    page: PageDep,
    name: Annotated[str | None, Query(description="Exact name.")] = None,
    name_contains: Annotated[str | None, Query(description="Case-insensitive part of the name.")] = None,
    rig_id: Annotated[int | None, id_filter("Only measurements made on this rig version.")] = None,
) -> MeasurementList:
    """List measurements (without data), oldest first, with the total matching count."""
    return service.list_page(
        session, settings, name=name, name_contains=name_contains, rig_id=rig_id, limit=page.limit, offset=page.offset
    )


@router.get("/{measurement_id}", response_model=MeasurementDetail)
def get(measurement_id: MeasurementId, session: SessionDep) -> MeasurementDetail:
    """A measurement with its data in the frequency-response channel shape."""
    return service.detail(service.get_row(session, measurement_id))


@router.delete("/{measurement_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete(measurement_id: MeasurementId, session: SessionDep) -> Response:
    """Delete a measurement and its stored analyses (409 while models derived from it exist)."""
    service.delete(session, measurement_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)
