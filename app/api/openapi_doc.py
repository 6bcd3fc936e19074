"""How the app's OpenAPI document is made: operation ids, the error shape, extra schemas.

* Operation ids are ``<tag>_<route function>`` (``models_get_poles``), stable and unique;
  a trailing underscore of a function name (``list_``, not to shadow the builtin) is left out.
* Every error answer is :class:`app.api.errors.ErrorResponse` (declared per router through
  ``ERROR_RESPONSES``); FastAPI's own ``HTTPValidationError`` is never sent, so it is
  replaced wherever FastAPI added it and dropped from the components.
* Bodies an endpoint reads by hand (documented through ``openapi_extra`` with a ``$ref``)
  get their schemas added to the components (:data:`EXTRA_SCHEMAS`).

``python -m app.api.openapi`` writes the committed document (see :mod:`app.api.openapi`).
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute
from pydantic import BaseModel

from app.api.errors import ErrorResponse
from app.domains.measurements.schemas import MeasurementCreate

#: Bodies read by hand in an endpoint; their schemas are added to the components.
EXTRA_SCHEMAS: list[type[BaseModel]] = [MeasurementCreate]

#: FastAPI's validation-error schemas, which this service never answers with.
_FASTAPI_VALIDATION_SCHEMAS = ("HTTPValidationError", "ValidationError")
_ERROR_REF = f"#/components/schemas/{ErrorResponse.__name__}"


def operation_id(route: APIRoute) -> str:
    """``<first tag>_<function name>``, e.g. ``models_get_poles`` (the function name alone without a tag)."""
    name = route.name.rstrip("_")
    return f"{route.tags[0]}_{name}" if route.tags else name


def _error_content() -> dict[str, Any]:
    return {"application/json": {"schema": {"$ref": _ERROR_REF}}}


def _replace_validation_errors(schema: dict[str, Any]) -> None:
    """Point every 4xx/5xx answer without a schema of its own (or with FastAPI's validation
schema) at ErrorResponse, and drop FastAPI's validation schemas."""
    for path_item in schema.get("paths", {}).values():
        for operation in path_item.values():
            if not isinstance(operation, dict):
                continue
            for status, response in operation.get("responses", {}).items():
                if str(status)[0] not in "45":
                    continue
                schema = response.get("content", {}).get("application/json", {}).get("schema")
                if schema is None or schema == {} or "HTTPValidationError" in str(schema):
                    # the one error handler answers every error with this shape
                    response["content"] = _error_content()
                    if "HTTPValidationError" in str(schema):
                        response["description"] = "Invalid request: the field at fault is named."
    components = schema.get("components", {}).get("schemas", {})
    for name in _FASTAPI_VALIDATION_SCHEMAS:
        components.pop(name, None)


def install_openapi(app: FastAPI) -> None:
    """Use a generator that declares the error shape and documents :data:`EXTRA_SCHEMAS`."""

    def custom_openapi() -> dict[str, Any]:
        if app.openapi_schema:
            return app.openapi_schema
        schema = get_openapi(
            title=app.title, version=app.version, description=app.description, routes=app.routes,
            tags=app.openapi_tags, separate_input_output_schemas=app.separate_input_output_schemas,
        )
        components = schema.setdefault("components", {}).setdefault("schemas", {})
        documented: list[type[BaseModel]] = [*EXTRA_SCHEMAS, ErrorResponse]
        for model in documented:
            js = model.model_json_schema(ref_template="#/components/schemas/{model}")
            for name, sub in js.pop("$defs", {}).items():
                components.setdefault(name, sub)
            components.setdefault(model.__name__, js)
        _replace_validation_errors(schema)
        app.openapi_schema = schema
        return schema

    app.openapi = custom_openapi  # type: ignore[method-assign]
