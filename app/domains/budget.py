"""Compute budgets (issue 15): refuse an analysis whose estimated cost exceeds the server's limits.

Each heavy analysis estimates its memory and time from its sizes before computing (the
engine's estimators, e.g. :func:`app.engine.synthesis.budget.estimate`) and calls
:func:`check` here: over ``HILSTAB_MAX_REQUEST_MEMORY_MB`` or ``HILSTAB_MAX_REQUEST_SECONDS``
it is a 413 naming the field whose size is the cause and the limit it exceeds.
"""

from __future__ import annotations

from app.config import Settings
from app.domains.errors import PayloadTooLargeError


def check(settings: Settings, what: str, memory_mb: float, seconds: float, field: str, hint: str) -> None:
    """413 ``PayloadTooLarge`` naming ``field`` when the estimate is over a budget.

    Parameters
    ----------
    what
        The analysis and its sizes in words ("h2 synthesis of 100 states, 20300 LMI variables").
    memory_mb, seconds
        The estimate.
    field
        The request field whose size drives the cost (``model_id``, ``plant.A``, ``order``...).
    hint
        What the client can do instead (reduce the model, submit it as a job...).
    """
    if memory_mb > settings.MAX_REQUEST_MEMORY_MB:
        raise PayloadTooLargeError(
            f"{what} needs about {memory_mb:,.0f} MB, over this server's limit of "
            f"{settings.MAX_REQUEST_MEMORY_MB} MB per request (HILSTAB_MAX_REQUEST_MEMORY_MB); {hint}",
            field=field,
        )
    if seconds > settings.MAX_REQUEST_SECONDS:
        raise PayloadTooLargeError(
            f"{what} needs about {seconds:,.0f} s, over this server's limit of "
            f"{settings.MAX_REQUEST_SECONDS:g} s per request (HILSTAB_MAX_REQUEST_SECONDS); {hint}",
            field=field,
        )
