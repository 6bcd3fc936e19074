"""The one error handler: every error the API gives has the shape
``{"error": code, "detail": str, "field": str | null}``.

* ``EngineError`` (invalid data the engine refused) -> 422 with its code and field;
* ``ServiceError`` -> its status (404 unknown id, 409 conflict, 413 over a limit, 401);
* request validation (pydantic) -> 422 ``ValidationError`` naming the field path;
* a unique-constraint race the service could not see coming -> 409 ``Conflict``;
* a value the database cannot store (PostgreSQL: NUL in text, out-of-range integer) -> 422;
* an ``OverflowError`` (a request integer beyond 64 bits or the float range) -> 422 ``NumberTooLarge``;
* anything else is a bug: 500 ``InternalError`` (logged), never the exception text.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy.exc import DataError, IntegrityError
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.domains.errors import ServiceError
from app.engine.core.errors import EngineError

log = logging.getLogger("hilstab.api")

_HTTP_CODES = {
    400: "BadRequest", 401: "Unauthorized", 403: "Forbidden", 404: "NotFound", 405: "MethodNotAllowed",
    409: "Conflict", 413: "PayloadTooLarge", 415: "UnsupportedMediaType", 422: "InvalidRequest",
    503: "ServiceUnavailable",
}


class ErrorResponse(BaseModel):
    """Every error answer of the API (4xx and 5xx): ``{"error", "detail", "field"}``."""

    model_config = ConfigDict(extra="forbid")

    error: str = Field(description="Machine-readable code, e.g. NotFound, Conflict, PayloadTooLarge, ValidationError, "
                       "InvalidParameter, UnknownChannel, NonFiniteValue.")
    detail: str = Field(description="What is wrong, in words.")
    field: str | None = Field(description='The request field at fault as a path ("A[0][1]", "milling.teeth", '
                              '"model_id"), or null.')


#: The error answers of every ``/api/v1`` operation, for the OpenAPI document (``responses=``).
ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    401: {"model": ErrorResponse, "description": "Missing or invalid bearer token (HILSTAB_AUTH_MODE=token)."},
    403: {"model": ErrorResponse, "description": "A write from another site (Origin / Sec-Fetch-Site; "
          "HILSTAB_CORS_ORIGINS), or a token whose scope does not allow the method."},
    404: {"model": ErrorResponse, "description": "An id in the path or the body does not exist."},
    409: {"model": ErrorResponse, "description": "Conflicts with stored data (a name taken, dependants exist)."},
    413: {"model": ErrorResponse, "description": "Over a configured limit (HILSTAB_MAX_*)."},
    422: {"model": ErrorResponse, "description": "Invalid request: the field at fault is named."},
    503: {"model": ErrorResponse, "description": "Busy or over the time limit (heavy analyses: "
          "HILSTAB_MAX_HEAVY_REQUESTS, HILSTAB_MAX_REQUEST_SECONDS); see Retry-After.",
          "headers": {"Retry-After": {"description": "Seconds to wait before retrying.",
                                      "schema": {"type": "integer"}}}},
}


def error_body(code: str, detail: str, field: str | None = None) -> dict[str, Any]:
    """The :class:`ErrorResponse` body."""
    return {"error": code, "detail": detail, "field": field}


def error_response(status: int, code: str, detail: str, field: str | None = None,
                   headers: dict[str, str] | None = None) -> JSONResponse:
    return JSONResponse(error_body(code, detail, field), status_code=status, headers=headers)


# the tags pydantic appends to a location for each member of a union (``int | Literal["auto"]``
# gives ``("body", "order", "int")`` and ``("body", "order", "literal['auto']")``)
_UNION_TAG = re.compile(r"^(int|float|str|bool|bytes|none)$|^[a-z][a-z-]*\[.*\]$")


def field_path(loc: Sequence[Any]) -> str | None:
    """``("body", "A", 0, 1)`` -> ``"A[0][1]"``; ``("query", "limit")`` -> ``"limit"``."""
    parts = list(loc)
    if parts and parts[0] in ("body", "query", "path", "header", "cookie", "form"):
        parts = parts[1:]
    out = ""
    for p in parts:
        if out and isinstance(p, str) and _UNION_TAG.match(p):
            continue  # pydantic's union-member tag (``order.int``), not a request field
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += f".{p}" if out else str(p)
    return out or None


_SQLITE_UNIQUE = re.compile(r"UNIQUE constraint failed: (\w+)\.(\w+)$")


def unique_column(exc: IntegrityError) -> str | None:
    """The one column whose unique constraint ``exc`` broke (``"name"``), or None.

    A client-chosen name taken by a concurrent request between the service's check and its
    insert reaches here as the constraint's error: the 409 then names the field, as the
    service's own check does. PostgreSQL gives the constraint (``uq_models_name``, by the
    naming convention), SQLite the ``table.column``.
    """
    from app.db.base import Base

    diag = getattr(exc.orig, "diag", None)
    table, constraint = getattr(diag, "table_name", None), getattr(diag, "constraint_name", None)
    column = None
    if table and constraint and constraint.startswith(f"uq_{table}_"):
        column = constraint[len(f"uq_{table}_"):]
    elif (m := _SQLITE_UNIQUE.search(str(exc.orig).strip())) is not None:
        table, column = m.groups()
    known = Base.metadata.tables.get(table or "")
    return column if known is not None and column in known.c else None


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(EngineError)
    async def _engine(_: Request, exc: EngineError) -> JSONResponse:
        return error_response(422, exc.code, exc.detail, exc.field)

    @app.exception_handler(ServiceError)
    async def _service(_: Request, exc: ServiceError) -> JSONResponse:
        headers = {"WWW-Authenticate": "Bearer"} if exc.status == 401 else getattr(exc, "headers", None)
        return error_response(exc.status, exc.code, exc.detail, exc.field, headers)

    @app.exception_handler(RequestValidationError)
    async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        errors = exc.errors()
        first: dict[str, Any] = dict(errors[0]) if errors else {"loc": (), "msg": "invalid request"}
        field = field_path(first.get("loc", ()))
        if first.get("type") == "json_invalid":
            ctx = first.get("ctx") or {}
            detail = f"the body is not valid JSON: {ctx.get('error', first.get('msg')) if isinstance(ctx, dict) else first.get('msg')}"
            field = "body"
        else:
            detail = f"{field or 'request'}: {first.get('msg')}"
            if len(errors) > 1:
                detail += f" (and {len(errors) - 1} more problem{'s' if len(errors) > 2 else ''})"
        return error_response(422, "ValidationError", detail, field)

    @app.exception_handler(IntegrityError)
    async def _integrity(_: Request, exc: IntegrityError) -> JSONResponse:
        log.info("integrity error mapped to 409: %s", exc.orig)
        column = unique_column(exc)
        if column is not None:
            return error_response(409, "Conflict", f"{column}: the value is taken (a concurrent request stored it "
                                  "first)", column)
        return error_response(409, "Conflict", "the request conflicts with stored data (a name or link already taken)")

    @app.exception_handler(DataError)
    async def _data(_: Request, exc: DataError) -> JSONResponse:
        # PostgreSQL refuses some values SQLite stores (NUL in text, integers beyond 32 bits)
        log.info("database data error mapped to 422: %s", exc.orig)
        return error_response(
            422, "InvalidRequest",
            "the database cannot store a value of this request (text with a NUL character, or a number out of range)",
        )

    @app.exception_handler(OverflowError)
    async def _overflow(_: Request, exc: OverflowError) -> JSONResponse:
        # an integer from the request beyond 64 bits reaching the database driver, or one
        # beyond the float range reaching numpy: the request's number, not a server fault
        log.info("overflow mapped to 422: %s", exc)
        return error_response(
            422, "NumberTooLarge",
            "a number in the request is too large (beyond 64-bit integers or the float range)",
        )

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        cause = exc.__cause__
        if isinstance(cause, ServiceError):
            # FastAPI wraps errors raised while reading the body (the size limit) in a 400
            return error_response(cause.status, cause.code, cause.detail, cause.field)
        code = _HTTP_CODES.get(exc.status_code, "HTTPError")
        detail = exc.detail if isinstance(exc.detail, str) else code
        headers = dict(getattr(exc, "headers", None) or {})
        if exc.status_code == 405:
            # every method of the path (a GET and a DELETE are separate routes; Starlette names one)
            from app.api.guard import allowed_methods

            allow = allowed_methods(request.app.router, request.scope)
            if allow:
                headers["Allow"] = ", ".join(allow)
        elif exc.status_code == 400 and isinstance(cause, UnicodeDecodeError | ValueError):
            # a body that is not UTF-8 (or not text at all): the same answer as invalid JSON
            return error_response(422, "ValidationError", f"the body is not valid UTF-8 JSON: {cause}", "body")
        return error_response(exc.status_code, code, detail, None, headers or None)

    @app.exception_handler(Exception)
    async def _bug(request: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return error_response(500, "InternalError", "an internal error occurred; it has been logged")
