"""Service-level errors, mapped to HTTP by the one handler in ``app.api.errors``.

Engine errors (``app.engine.core.errors.EngineError``) are invalid data: 422. These are the
other answers a service gives: an unknown id (404), a conflict with what is stored (409),
a request over a configured limit (413), a missing or wrong token (401).
"""

from __future__ import annotations


class ServiceError(Exception):
    """Base: ``status`` is the HTTP status, ``code`` the API's ``error`` string."""

    status = 400
    code = "BadRequest"

    def __init__(self, detail: str, field: str | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.field = field


class NotFoundError(ServiceError):
    status = 404
    code = "NotFound"


class ConflictError(ServiceError):
    status = 409
    code = "Conflict"


class PayloadTooLargeError(ServiceError):
    """A request over a configured limit (``HILSTAB_MAX_*``)."""

    status = 413
    code = "PayloadTooLarge"


class UnauthorizedError(ServiceError):
    status = 401
    code = "Unauthorized"


class InvalidRequestError(ServiceError):
    """A request that is well-formed JSON but inconsistent (e.g. two ways of giving a grid)."""

    status = 422
    code = "InvalidRequest"


class RequestValidationFailed(InvalidRequestError):
    """A body that does not match its schema (raised where FastAPI's own validation cannot run)."""

    code = "ValidationError"


class ServiceUnavailableError(ServiceError):
    """503 with ``Retry-After``: a heavy analysis stopped at the time limit, cancelled, or whose worker died."""

    status = 503
    code = "ServiceUnavailable"

    def __init__(self, detail: str, field: str | None = None, *, code: str | None = None,
                 retry_after_s: int = 5) -> None:
        super().__init__(detail, field)
        if code is not None:
            self.code = code
        self.retry_after_s = retry_after_s

    @property
    def headers(self) -> dict[str, str]:
        return {"Retry-After": str(self.retry_after_s)}


class UnsupportedMediaTypeError(ServiceError):
    status = 415
    code = "UnsupportedMediaType"


def not_found(kind: str, id_: int, field: str = "id") -> NotFoundError:
    """404 "<kind> <id> does not exist", naming the request ``field`` that gave the id."""
    return NotFoundError(f"{kind} {id_} does not exist", field=field)
