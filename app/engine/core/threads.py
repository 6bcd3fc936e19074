"""The engine's one BLAS-thread policy.

The engine's heavy loops are many small dense solves (a root-locus sweep, a K_D grid, the
iterations of an identification or a diagnosis, matrices of a few to a few hundred rows).
A multi-threaded BLAS only adds contention there: measured 8x (root locus), 50x
(identification) and 60x (diagnosis) slower with two threads on a loaded 2-core machine,
and the service already runs requests in parallel. So those loops run inside
:func:`blas_threads` (one thread unless told otherwise), and the server applies its
``HILSTAB_BLAS_THREADS`` setting for the whole process through :func:`limit_blas_threads`.

The limit is the process's (threadpoolctl changes the BLAS library's setting); the
context manager restores the previous limit on exit, so nested uses compose.

One :class:`threadpoolctl.ThreadpoolController` serves every call: building one scans the
process's loaded libraries (``/proc/self/maps``), 0.6 ms a call measured here against 15 us
for a limit through the kept controller. ``threadpool_limits()`` builds a new one each time,
which made the per-gain eigenvalue loop of the PD comparison of a 4-state synthesis spend
10 of its 13 s in that scan (4077 calls). The controller is made at the first use, after
numpy and scipy have loaded their BLAS libraries (both import theirs at import), and made
again when modules were imported since (``len(sys.modules)`` changed): a library loaded later,
e.g. the OpenBLAS of a cvxpy solver, would otherwise keep its own thread count.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import numpy  # noqa: F401  (loads numpy's BLAS before the controller looks for it)
import scipy.linalg  # noqa: F401  (scipy's own OpenBLAS)
from threadpoolctl import ThreadpoolController

#: BLAS threads inside the engine's loops of small dense solves.
LOOP_BLAS_THREADS = 1

_controller: ThreadpoolController | None = None
_modules_seen = -1


def _blas_controller() -> ThreadpoolController:
    """The process's controller of its BLAS libraries (made again after new imports)."""
    global _controller, _modules_seen
    if _controller is None or len(sys.modules) != _modules_seen:
        _modules_seen = len(sys.modules)
        _controller = ThreadpoolController()
    return _controller


def limit_blas_threads(limit: int | None) -> Callable[[], None]:
    """Limit the process's BLAS to ``limit`` threads from now on; return the function that restores it.

    For a limit that spans more than one block (the server's ``HILSTAB_BLAS_THREADS``
    from start-up to shut-down, a benchmark run); inside a computation use
    :func:`blas_threads`.

    Parameters
    ----------
    limit
        Threads; ``None`` or ``0`` leaves the library's own setting (nothing is changed).
    """
    if not limit:
        return lambda: None
    if limit < 0:
        raise ValueError(f"a BLAS thread limit is a positive count or 0 for the library default, not {limit}")
    limiter = _blas_controller().limit(limits=limit, user_api="blas")
    return limiter.restore_original_limits


@contextmanager
def blas_threads(limit: int | None = LOOP_BLAS_THREADS) -> Iterator[None]:
    """Run the block with at most ``limit`` BLAS threads (default: the engine's loop limit), restoring after.

    Parameters
    ----------
    limit
        Threads; ``None`` or ``0`` leaves the library's own setting (no limit applied).
    """
    restore = limit_blas_threads(limit)
    try:
        yield
    finally:
        restore()

