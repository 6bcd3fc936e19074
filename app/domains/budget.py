"""Compute budgets (issue 15): refuse an analysis whose estimated cost exceeds the server's limits.

Each heavy analysis estimates its memory and time from its sizes before computing (the
engine's estimators, e.g. :func:`app.engine.synthesis.budget.estimate`) and calls
:func:`check` here: over ``HILSTAB_MAX_REQUEST_MEMORY_MB`` or ``HILSTAB_MAX_REQUEST_SECONDS``
it is a 413 naming the field whose size is the cause and the limit it exceeds.
"""

from __future__ import annotations

from app.config import Settings
from app.domains.errors import PayloadTooLargeError
from app.domains.kit import isolate
from app.engine.core.cost import Cost

#: What a client can do with an analysis over budget that can run as a job.
AS_JOB = "reduce its size, or submit it as a job (\"run_as_job\": true, or POST /api/v1/jobs)"
#: What a client can do with one that cannot.
SMALLER = "reduce its size (fewer points, a lower order, or a reduced model: POST /api/v1/models/{id}/reduce)"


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


def over(settings: Settings, estimate: Cost) -> bool:
    """Whether ``estimate`` exceeds a request budget."""
    return estimate.memory_mb > settings.MAX_REQUEST_MEMORY_MB or estimate.seconds > settings.MAX_REQUEST_SECONDS


def check_cost(settings: Settings | None, estimate: Cost, field: str, hint: str,
               floor: tuple[Cost, str] | None = None) -> None:
    """413 when an engine estimate (:mod:`app.engine.core.cost`) is over a budget, naming the limiting field.

    Parameters
    ----------
    settings
        The server's settings; None (a job, the CLI) checks nothing.
    estimate
        The analysis's estimate at the requested sizes.
    field
        The request field to name (the one the client can lower: ``points``, ``order``...).
    floor
        The estimate at the smallest value of ``field`` and the field to name when even that
        is over budget (the subject itself is too large: ``model_id``, ``measurement_id``).

    The time budget is a request's (``HILSTAB_MAX_REQUEST_SECONDS``): it applies inside a
    heavy request (:func:`app.domains.kit.isolate.current`), not to the same analysis run
    as a job, which may take longer; the memory budget applies to both.
    """
    if settings is None:
        return
    if isolate.current() is None:
        estimate = Cost(estimate.what, estimate.memory_mb, 0.0)
        floor = None if floor is None else (Cost(floor[0].what, floor[0].memory_mb, 0.0), floor[1])
    if not over(settings, estimate):
        return
    if floor is not None and over(settings, floor[0]):
        field = floor[1]
    check(settings, estimate.what, estimate.memory_mb, estimate.seconds, field, hint)
