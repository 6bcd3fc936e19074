"""Where long work runs: Dask distributed, in-process by default or on a team's cluster.

:class:`Executor` sends the chunks of a job to a Dask ``Client``: by default an
embedded ``LocalCluster`` (worker threads in this process, nothing to start), or with
``scheduler="tcp://host:8786"`` (the ``HILSTAB_DASK_SCHEDULER`` setting, the CLI's
``--scheduler``) an existing cluster whose workers need only the hilstab package.
Chunks are submitted as independent tasks; a worker that dies takes its running tasks
with it and the scheduler re-runs them on the others, so a job survives losing a
worker. Between completions the caller's ``cancelled()`` is polled (every
``poll_s``); when it turns true the outstanding tasks are cancelled, which stops the
job within one chunk's run time.

Results come back in chunk order whatever the order of completion, and every chunk
is a pure function of its arguments, so the answer does not depend on the number of
workers.
"""

from __future__ import annotations

import atexit
import logging
import os
import threading
import uuid
from collections.abc import Callable, Sequence
from typing import Any

log = logging.getLogger("hilstab.jobs")


class JobCancelled(Exception):
    """The job was cancelled while its chunks ran."""


class Executor:
    """A Dask client made on first use.

    Parameters
    ----------
    scheduler
        ``tcp://host:port`` of an existing scheduler; None for an in-process cluster.
    workers, threads_per_worker, processes
        The in-process cluster's shape (default one worker with a thread per core,
        in this process).
    """

    def __init__(self, scheduler: str | None = None, workers: int = 1, threads_per_worker: int | None = None,
                 processes: bool = False) -> None:
        self.scheduler = scheduler or None
        self.workers = workers
        self.threads_per_worker = threads_per_worker or max(1, os.cpu_count() or 1)
        self.processes = processes
        self._client: Any = None
        self._cluster: Any = None
        self._lock = threading.Lock()

    @property
    def client(self) -> Any:
        with self._lock:
            if self._client is None:
                from distributed import Client, LocalCluster

                if self.scheduler:
                    self._client = Client(self.scheduler, timeout="10s", set_as_default=False)
                else:
                    self._cluster = LocalCluster(
                        n_workers=self.workers, threads_per_worker=self.threads_per_worker,
                        processes=self.processes, dashboard_address=":0", silence_logs=logging.WARNING,
                    )
                    self._client = Client(self._cluster, set_as_default=False)
            return self._client

    def describe(self) -> dict[str, Any]:
        """``{"scheduler", "workers", "threads"}`` as the cluster reports them now."""
        info = self.client.scheduler_info()
        workers = info.get("workers", {})
        return {"scheduler": self.scheduler or "in-process", "workers": len(workers),
                "threads": int(sum(w.get("nthreads", 0) for w in workers.values()))}

    def map_chunks(
        self,
        fn: Callable[..., Any],
        args: Sequence[tuple[Any, ...]],
        sizes: Sequence[int] | None = None,
        on_progress: Callable[[int], None] | None = None,
        cancelled: Callable[[], bool] | None = None,
        poll_s: float = 0.25,
        name: str = "hilstab",
    ) -> list[Any]:
        """``[fn(*a) for a in args]`` on the cluster, in order.

        ``on_progress(done_items)`` is called after each completed chunk (``sizes``
        gives each chunk's items, default 1). A failing chunk cancels the rest and
        re-raises its exception; ``cancelled()`` true cancels and raises
        :class:`JobCancelled`.
        """
        client = self.client
        sizes = list(sizes) if sizes is not None else [1] * len(args)
        tag = uuid.uuid4().hex[:12]
        futures = [client.submit(fn, *a, key=f"{name}-{tag}-{i}", pure=False) for i, a in enumerate(args)]
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[Any] = [None] * len(futures)
        pending = set(futures)
        done_items = 0
        wake = threading.Event()
        for f in futures:
            f.add_done_callback(lambda _f: wake.set())
        try:
            while pending:
                if cancelled is not None and cancelled():
                    raise JobCancelled("cancelled")
                wake.wait(poll_s)
                wake.clear()
                finished = [f for f in pending if f.done()]
                for f in finished:
                    pending.discard(f)
                    if f.status == "error":
                        exc = f.exception()
                        raise exc if isinstance(exc, BaseException) else RuntimeError(str(exc))
                    if f.status == "cancelled":
                        raise JobCancelled("a chunk was cancelled on the cluster")
                    i = index[f.key]
                    results[i] = f.result()
                    done_items += sizes[i]
                if on_progress is not None and finished:
                    on_progress(done_items)
        finally:
            if pending:
                client.cancel(list(pending), force=True)
            for f in futures:
                f.release()
        return results

    def close(self) -> None:
        with self._lock:
            if self._client is not None:
                try:
                    self._client.close()
                finally:
                    if self._cluster is not None:
                        self._cluster.close()
                    self._client = self._cluster = None


_SHARED: dict[str, Executor] = {}
_SHARED_LOCK = threading.Lock()


def shared_executor(scheduler: str | None = None) -> Executor:
    """The process-wide executor for ``scheduler`` (one in-process cluster per process)."""
    key = scheduler or ""
    with _SHARED_LOCK:
        ex = _SHARED.get(key)
        if ex is None:
            if not _SHARED:
                atexit.register(close_shared)  # before the interpreter tears the cluster's threads down
            ex = _SHARED[key] = Executor(scheduler)
        return ex


def close_shared() -> None:
    """Close every shared executor (at process exit, and between tests)."""
    with _SHARED_LOCK:
        items = list(_SHARED.values())
        _SHARED.clear()
    for ex in items:
        try:
            ex.close()
        except Exception as exc:  # a cluster already gone: nothing left to close
            log.debug("closing executor: %s", exc)


__all__ = ["Executor", "JobCancelled", "close_shared", "shared_executor"]
