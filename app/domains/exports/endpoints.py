"""``GET /models/{id}/export``, ``GET /measurements/{id}/export``, ``POST /controllers/{id}/discretize``."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query, Response

from app.api.body import BodyRoute
from app.api.deps import SessionDep
from app.api.params import ControllerId, MeasurementId, ModelId
from app.domains.exports import service
from app.domains.exports.schemas import (
    DiscretizeRead,
    DiscretizeRequest,
    MeasurementExportFormat,
    ModelExportFormat,
)

router = APIRouter(tags=["exports"], route_class=BodyRoute)


def _file(content: bytes, media: str, filename: str) -> Response:
    return Response(content=content, media_type=media,
                    headers={"Content-Disposition": f'attachment; filename="{filename}"'})


def _binary(*media: str) -> dict[int | str, dict[str, Any]]:
    return {200: {"description": "The file.", "content": {m: {"schema": {"type": "string", "format": "binary"}}
                                                         for m in media}}}


def _model_files() -> dict[int | str, dict[str, Any]]:
    """The .mat and .py files, and the JSON file: the body of ``POST /models`` (re-importable as is)."""
    files = _binary("application/x-matlab-data", "text/x-python")
    files[200]["content"]["application/json"] = {"schema": {"$ref": "#/components/schemas/ModelCreate"}}
    return files


@router.get("/models/{model_id}/export", response_class=Response, responses=_model_files())
def export_model(
    model_id: ModelId, session: SessionDep,
    format: Annotated[ModelExportFormat, Query(description="mat, python-control (.py) or json.")] = "json",
) -> Response:
    """The model as a MATLAB .mat (A, B, C, D, names, units), a python-control .py or the JSON body."""
    return _file(*service.model_export(session, model_id, format))


@router.get("/measurements/{measurement_id}/export", response_class=Response,
            responses=_binary("application/octet-stream", "text/csv"))
def export_measurement(
    measurement_id: MeasurementId, session: SessionDep,
    format: Annotated[MeasurementExportFormat, Query(description="uff58, csv (long) or csv-wide.")] = "csv",
) -> Response:
    """The measurement as UFF dataset 58 records, the long CSV or the wide CSV."""
    return _file(*service.measurement_export(session, measurement_id, format))


@router.post("/controllers/{controller_id}/discretize", response_model=DiscretizeRead,
             responses=_binary("application/x-matlab-data"))
def discretize_controller(controller_id: ControllerId, body: DiscretizeRequest, session: SessionDep) -> Any:
    """Sample a stored controller for the real-time target: matrices, poles, the sampled loop's b_max, C99 code."""
    if body.format == "mat":
        content, name = service.discretize_mat(session, controller_id, body)
        return _file(content, "application/x-matlab-data", name)
    return service.discretize_read(session, controller_id, body)
