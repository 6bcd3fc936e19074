"""Run one job's work through an executor, reporting progress and honouring cancellation.

Used by the jobs service (in a background thread per job, writing progress to the
job's row) and by the CLI (a progress bar on stderr); neither knows about Dask.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from app.jobs.executor import Executor, JobCancelled
from app.jobs.kinds import Work, run_chunk


@dataclass(frozen=True)
class Progress:
    """``done`` of ``total`` items in ``stage``."""

    done: int
    total: int
    stage: str

    @property
    def fraction(self) -> float:
        return 1.0 if self.total == 0 else self.done / self.total

    def to_dict(self) -> dict[str, Any]:
        return {"done": self.done, "total": self.total, "fraction": self.fraction, "stage": self.stage}


def chunks(size: int, chunk: int) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` covering ``range(size)`` in pieces of ``chunk``."""
    return [(a, min(size, a + chunk)) for a in range(0, size, max(1, chunk))]


def run_work(
    work: Work,
    executor: Executor,
    on_progress: Callable[[Progress], None] | None = None,
    cancelled: Callable[[], bool] | None = None,
) -> dict[str, Any]:
    """Prepare (here), run the chunks (on the cluster), finish (here); the JSON-ready answer.

    Raises
    ------
    JobCancelled
        When ``cancelled()`` turned true; engine errors of a chunk propagate.
    """
    report = on_progress or (lambda p: None)
    report(Progress(0, work.size, "prepare"))
    prepared = work.prepare()
    if cancelled is not None and cancelled():
        raise JobCancelled("cancelled")
    pieces = chunks(work.size, work.chunk)
    report(Progress(0, work.size, work.stage))
    results = executor.map_chunks(
        run_chunk, [(work, a, b) for a, b in pieces], sizes=[b - a for a, b in pieces],
        on_progress=lambda done: report(Progress(done, work.size, work.stage)), cancelled=cancelled,
        name=type(work).__name__.lower(),
    )
    report(Progress(work.size, work.size, "summary"))
    return work.finish(results, prepared)


__all__ = ["JobCancelled", "Progress", "chunks", "run_work"]
