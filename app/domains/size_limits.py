"""Size limits checked on a request body's *decoded* JSON, before pydantic or numpy build anything.

A 5000-state model is 25 million numbers. Checked after validation, pydantic has already
made 25 million Python floats (about 800 MB) and the engine a numpy array; checked here,
on the lengths of the lists ``json.loads`` gave, the refusal costs nothing more than the
parse. The API sets the server's limits for the request (:func:`size_limits`, from
``app.api.body``); request schemas call :func:`check_state_dimensions` in a
``mode="before"`` validator. Outside a request (the CLI, tests building a schema
directly) no limit is set and nothing is checked here: the services check again.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from typing import Any

from app.domains.errors import PayloadTooLargeError


@dataclass(frozen=True)
class SizeLimits:
    """The limits of the running request (``HILSTAB_MAX_STATES``)."""

    max_states: int


_LIMITS: ContextVar[SizeLimits | None] = ContextVar("hilstab_size_limits", default=None)


@contextmanager
def size_limits(limits: SizeLimits) -> Iterator[None]:
    """Apply ``limits`` to the schemas validated inside the block (the request's task and threads)."""
    token = _LIMITS.set(limits)
    try:
        yield
    finally:
        _LIMITS.reset(token)


def current_limits() -> SizeLimits | None:
    """The limits of the running request, or None outside one."""
    return _LIMITS.get()


def _rows(value: Any) -> int | None:
    return len(value) if isinstance(value, list) else None


def _columns(value: Any) -> int | None:
    if isinstance(value, list) and value and isinstance(value[0], list):
        return len(value[0])
    return None


def check_state_dimensions(data: Any, rows: tuple[str, ...], columns: tuple[str, ...], prefix: str = "") -> None:
    """413 naming the matrix when a state dimension of the decoded body exceeds ``HILSTAB_MAX_STATES``.

    Parameters
    ----------
    data
        The decoded JSON object (a mapping; anything else is left to the schema).
    rows
        Keys of matrices whose row count is the number of states (``A``, ``B``).
    columns
        Keys of matrices whose column count (the first row's length) is the number of states
        (``A``, ``C``).
    prefix
        Field path of ``data`` in the body (``"plant."``), for the error's ``field``.

    Raises
    ------
    PayloadTooLargeError
        Not a ``ValueError``: pydantic lets it through, so the answer is a 413, not a 422.
    """
    limits = current_limits()
    if limits is None or not isinstance(data, Mapping):
        return
    for keys, measure, what in ((rows, _rows, "rows"), (columns, _columns, "columns")):
        for key in keys:
            n = measure(data.get(key))
            if n is not None and n > limits.max_states:
                raise PayloadTooLargeError(
                    f"{prefix}{key} has {n} {what}, so the model would have {n} states; this server accepts at "
                    f"most {limits.max_states} (HILSTAB_MAX_STATES)", field=f"{prefix}{key}")
