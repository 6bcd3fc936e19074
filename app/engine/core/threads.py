"""The engine's one BLAS-thread policy.

The engine's heavy loops are many small dense solves (a root-locus sweep, a K_D grid, the
iterations of an identification or a diagnosis, matrices of a few to a few hundred rows).
A multi-threaded BLAS only adds contention there: measured 8x (root locus), 50x
(identification) and 60x (diagnosis) slower with two threads on a loaded 2-core machine,
and the service already runs requests in parallel. So those loops run inside
:func:`blas_threads` (one thread unless told otherwise), and the server applies its
``HILSTAB_BLAS_THREADS`` setting through the same function for the whole process.

The limit is the process's (threadpoolctl changes the BLAS library's setting); the
context manager restores the previous limit on exit, so nested uses compose.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import ParamSpec, TypeVar

from threadpoolctl import threadpool_limits

#: BLAS threads inside the engine's loops of small dense solves.
LOOP_BLAS_THREADS = 1

_P = ParamSpec("_P")
_R = TypeVar("_R")


@contextmanager
def blas_threads(limit: int | None = LOOP_BLAS_THREADS) -> Iterator[None]:
    """Run the block with at most ``limit`` BLAS threads, restoring the previous limit after.

    Parameters
    ----------
    limit
        Threads; ``None`` or ``0`` leaves the library's own setting (no limit applied).
    """
    if not limit:
        yield
        return
    if limit < 0:
        raise ValueError(f"a BLAS thread limit is a positive count or 0 for the library default, not {limit}")
    with threadpool_limits(limits=limit, user_api="blas"):
        yield


def one_blas_thread(func: Callable[_P, _R]) -> Callable[_P, _R]:
    """Decorator: ``func`` runs inside :func:`blas_threads` with the engine's loop limit."""

    @functools.wraps(func)
    def wrapper(*args: _P.args, **kwargs: _P.kwargs) -> _R:
        with blas_threads():
            return func(*args, **kwargs)

    return wrapper
