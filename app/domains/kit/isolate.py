"""Heavy computations in a forked worker process: a hard time limit, cancellation, a memory limit, no shared GIL.

A heavy request (:func:`app.api.guard.is_heavy`) runs under :func:`request_limits`, set by
the guard: its cancellation event (set on disconnect and at the time limit), its deadline
and the memory budget. Inside it, a service runs the numerical part of its work through
:func:`run`::

    release_connection(session)          # inputs loaded, no pooled connection held
    result = isolate.run(lambda: engine_identify(fd, ...), what="identification", field="order")
    store_model(session, result.model, ...)  # back in the request's thread, a short transaction

:func:`run` forks the process from the request's thread (``os.fork``: the closure is not
pickled, the child has a copy-on-write image of the loaded inputs), and the child runs the
closure and sends its result, or the exception it raised, back pickled over a pipe. The
parent waits in ``poll`` (no GIL held, so ``/healthz`` and the other requests go on),
watching the cancellation event and the deadline; on either it SIGKILLs the child and
reaps it: the computation really stops, and the request stores nothing.

Answers:

* the closure's value -> returned;
* an exception the closure raised -> re-raised in the parent with the same class, args,
  ``code`` and ``field`` (an engine 422 is the same 422, a 413 the same 413); other
  exceptions keep their class too (a bug is still a logged 500), with the child's
  traceback as a note;
* a ``MemoryError`` (an allocation past the child's address-space limit) -> 413
  ``PayloadTooLarge`` naming ``field``;
* the deadline -> 503 ``RequestTimeout`` with ``Retry-After``; the cancellation event ->
  503 ``RequestCancelled`` (the guard has answered already or nobody listens);
* a child that died otherwise (a signal: the kernel's OOM killer, a crash in native code)
  -> 503 ``WorkerFailed`` with ``Retry-After``.

Fork safety (the server is multi-threaded; only the forking thread lives on in the child):

* **No database.** The request's connection is released before the fork and the child
  never touches SQLAlchemy: :meth:`sqlalchemy.engine.Engine.raw_connection` is replaced in
  the child by one that raises, so a closure that would check a pooled connection out
  (sharing a PostgreSQL socket or an SQLite file handle with the parent) fails loudly
  instead. The child closes its copies of every inherited socket (client connections, the
  listening socket, database connections) at once, so the parent's closes take effect, and
  ends with ``os._exit``: no atexit hook, finaliser or buffered write runs there.
* **Signals.** The child restores the default SIGINT/SIGTERM, drops the event loop's
  wake-up fd (a signal to the child must not wake the server's loop), and asks the kernel
  for SIGKILL when the forking thread dies (``PR_SET_PDEATHSIG``): a server killed with
  ``kill -9`` leaves no computation behind.
* **Threads and locks.** BLAS runs one thread in the child (the server's
  ``HILSTAB_BLAS_THREADS=1`` is inherited; otherwise the child sets it, 12-19 ms measured);
  :mod:`logging` re-initialises its handler locks after a fork. A lock some other thread held
  at the fork would hang the child, and the deadline kills it then.
* **Priority.** The child runs at niceness +:data:`WORKER_NICE`: light requests first.
* **Memory.** ``RLIMIT_AS`` = the address space at the fork + ``HILSTAB_MAX_REQUEST_MEMORY_MB``
  + :data:`MEMORY_MARGIN_MB` (the result's pickle and the interpreter's own growth), so an
  allocation past the budget raises ``MemoryError`` in the child instead of growing the
  server.

Measured (2 cores, numpy + scipy + cvxpy + the app imported, 190 MB RSS): a fork and the
first instruction in the child 9-13 ms, a round trip of a small result 36-43 ms with
threadpoolctl in the child, about 15 ms without.

Outside a heavy request (jobs, the CLI, tests calling a service) or with
``HILSTAB_ISOLATE=false`` (and on a platform without ``fork``) :func:`run` calls the closure
in the calling thread.
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import os
import pickle
import resource
import select
import signal
import stat
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from contextvars import ContextVar
from dataclasses import dataclass
from typing import Any, TypeVar

from app.domains.errors import PayloadTooLargeError, ServiceUnavailableError

T = TypeVar("T")

#: Address space (MB) the child may use beyond the request budget: the pickled result (a
#: copy of it), the interpreter's own growth while computing, the BLAS buffers.
MEMORY_MARGIN_MB = 256

#: How often (s) the waiting parent looks at the cancellation event and the deadline.
POLL_S = 0.02

#: Niceness added in the worker: computing yields the CPU to the server's own threads (the
#: event loop answering light requests) when the machine is busy, and costs nothing when idle.
WORKER_NICE = 10

#: Retry-After (s) of a ``WorkerFailed`` answer.
FAILED_RETRY_AFTER_S = 5

_PR_SET_PDEATHSIG = 1


@dataclass(frozen=True)
class Limits:
    """The limits of the heavy request running in this context (set by the guard)."""

    cancel: threading.Event
    deadline: float  # time.monotonic()
    seconds: float
    memory_mb: int
    enabled: bool
    blas_threads: int = 1


_LIMITS: ContextVar[Limits | None] = ContextVar("hilstab_isolate_limits", default=None)
_RUNNING: set[int] = set()


def supported() -> bool:
    """Whether this platform can isolate (``os.fork`` on Linux): the default of ``HILSTAB_ISOLATE``."""
    return sys.platform.startswith("linux") and hasattr(os, "fork")


@contextlib.contextmanager
def request_limits(cancel: threading.Event, seconds: float, memory_mb: int, enabled: bool,
                   blas_threads: int = 1) -> Iterator[Limits]:
    """Run the block (a heavy request) with these limits for :func:`run` (a context variable).

    Parameters
    ----------
    cancel
        Set when the request is cancelled (disconnect, time limit): the child is killed.
    seconds
        Wall-clock limit from now (``HILSTAB_MAX_REQUEST_SECONDS``).
    memory_mb
        The request budget (``HILSTAB_MAX_REQUEST_MEMORY_MB``).
    enabled
        ``HILSTAB_ISOLATE``: false runs the closures in the calling thread.
    blas_threads
        The server's ``HILSTAB_BLAS_THREADS`` (the child sets one thread unless it is 1 already).
    """
    limits = Limits(cancel, time.monotonic() + seconds, seconds, memory_mb, enabled and supported(), blas_threads)
    token = _LIMITS.set(limits)
    try:
        yield limits
    finally:
        _LIMITS.reset(token)


def current() -> Limits | None:
    """The limits of the heavy request running in this context, if any."""
    return _LIMITS.get()


def running() -> frozenset[int]:
    """The pids of the worker processes computing now (for tests and health)."""
    return frozenset(_RUNNING)


def run(fn: Callable[[], T], *, what: str, field: str | None = None) -> T:
    """``fn()``, in a worker process when inside an isolating heavy request (module docstring).

    Parameters
    ----------
    fn
        The computation: pure numerics on inputs already loaded (no database, no session).
    what
        The analysis in words, for the error answers ("the identification").
    field
        The request field whose size drives the memory (named by a 413 on ``MemoryError``).

    Raises
    ------
    PayloadTooLargeError
        The computation ran out of the memory limit (413 naming ``field``).
    ServiceUnavailableError
        The time limit passed, the request was cancelled, or the worker died (503).
    """
    limits = _LIMITS.get()
    if limits is None or not limits.enabled:
        return fn()
    if limits.cancel.is_set():
        raise _cancelled(what)
    read_fd, write_fd = os.pipe()
    try:
        pid = os.fork()
    except OSError as exc:  # no process to be had (EAGAIN, ENOMEM): busy, not a bug
        os.close(read_fd)
        os.close(write_fd)
        raise ServiceUnavailableError(f"{what} could not start its worker process ({exc.strerror}); retry later",
                                      code="WorkerFailed", retry_after_s=FAILED_RETRY_AFTER_S) from None
    if pid == 0:  # the child: never returns
        os.close(read_fd)
        _child(fn, write_fd, limits)
    os.close(write_fd)
    _RUNNING.add(pid)
    try:
        data, status = _wait(pid, read_fd, limits, what)
    finally:
        os.close(read_fd)
        _RUNNING.discard(pid)
    return _outcome(data, status, limits, what, field)  # type: ignore[no-any-return]


# ------------------------------------------------------------------ parent


def _wait(pid: int, read_fd: int, limits: Limits, what: str) -> tuple[bytes, int]:
    """Read the child's answer until EOF while watching cancellation and the deadline; reap it.

    Whatever ends the wait early (cancellation, the deadline, an exception here) kills and
    reaps the child first: no computation outlives its request.
    """
    chunks: list[bytes] = []
    poller = select.poll()
    poller.register(read_fd, select.POLLIN | select.POLLHUP | select.POLLERR)
    reaped = False
    try:
        while True:
            if limits.cancel.is_set():
                raise _cancelled(what)
            left = limits.deadline - time.monotonic()
            if left <= 0:
                raise ServiceUnavailableError(
                    f"{what} ran past the limit of {limits.seconds:g} s (HILSTAB_MAX_REQUEST_SECONDS) and was "
                    "stopped; nothing was stored; submit it as a job (POST /api/v1/jobs) or reduce its size",
                    code="RequestTimeout", retry_after_s=max(1, int(limits.seconds)))
            if poller.poll(min(POLL_S, left) * 1e3):
                chunk = os.read(read_fd, 1 << 20)
                if not chunk:
                    break
                chunks.append(chunk)
        _, status = _waitpid(pid)
        reaped = True
    finally:
        if not reaped:  # never kill a reaped pid: the number may belong to another process by now
            _kill(pid)
    return b"".join(chunks), status


def _waitpid(pid: int) -> tuple[int, int]:
    while True:
        try:
            return os.waitpid(pid, 0)
        except InterruptedError:  # pragma: no cover (PEP 475 retries; kept for old kernels)
            continue
        except ChildProcessError:
            return pid, 0


def _kill(pid: int) -> None:
    """SIGKILL the child and reap it (no zombie left)."""
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGKILL)
    _waitpid(pid)


def _cancelled(what: str) -> ServiceUnavailableError:
    return ServiceUnavailableError(
        f"{what} was cancelled (the client disconnected or the time limit passed) and was stopped; nothing "
        "was stored", code="RequestCancelled", retry_after_s=1)


def _outcome(data: bytes, status: int, limits: Limits, what: str, field: str | None) -> Any:
    """The child's value, or its exception re-raised, or the 413/503 of a child that died."""
    if not data or not os.WIFEXITED(status):
        how = (f"signal {signal.Signals(os.WTERMSIG(status)).name}" if os.WIFSIGNALED(status)
               else f"exit status {os.WEXITSTATUS(status)}")
        raise ServiceUnavailableError(
            f"the worker process of {what} ended with {how} before answering (the kernel's out-of-memory "
            "killer or a crash in native code); nothing was stored", code="WorkerFailed",
            retry_after_s=FAILED_RETRY_AFTER_S)
    ok, payload = pickle.loads(data)  # noqa: S301 (our own child's answer over our own pipe)
    if ok:
        return payload
    exc = _rebuild(*payload)
    if isinstance(exc, MemoryError):
        raise PayloadTooLargeError(
            f"{what} needed more memory than this server allows one request ({limits.memory_mb} MB, "
            "HILSTAB_MAX_REQUEST_MEMORY_MB) and was stopped; reduce its size or submit it as a job "
            "(POST /api/v1/jobs)", field=field) from None
    raise exc


def _rebuild(cls: type[BaseException], args: tuple[Any, ...], state: dict[str, Any], tb: str) -> BaseException:
    """The child's exception as the same class with the same args and attributes (no ``__init__`` call)."""
    exc = cls.__new__(cls, *args)
    exc.args = args
    if state:
        exc.__dict__.update(state)
    from app.domains.errors import ServiceError
    from app.engine.core.errors import EngineError

    if not isinstance(exc, EngineError | ServiceError | MemoryError):
        exc.add_note(f"raised in the isolated worker process:\n{tb}")
    return exc


# ------------------------------------------------------------------ child


def _child(fn: Callable[[], Any], write_fd: int, limits: Limits) -> None:
    """Run ``fn`` in the forked child, send the answer, ``os._exit`` (never returns)."""
    code = 0
    try:
        _prepare_child(limits, write_fd)
        try:
            message: tuple[bool, Any] = (True, fn())
        except BaseException as exc:  # noqa: BLE001 (every exception goes back to the parent)
            message = (False, _exception_state(exc))
        _send(write_fd, message)
    except BaseException:  # noqa: BLE001 (nothing may escape a forked child)
        code = 70
    finally:
        os._exit(code)


def _prepare_child(limits: Limits, keep_fd: int) -> None:
    """Signals, parent death, sockets, database, BLAS and the memory limit of the child."""
    # the inherited objects go to the permanent generation: the child's collections would
    # otherwise write to every object's header and copy the server's whole heap (copy-on-write)
    gc.freeze()
    parent = os.getppid()
    signal.set_wakeup_fd(-1)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_DFL)
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:  # the parent died before the request above
        os._exit(70)
    _close_inherited_sockets(keep_fd)
    _forbid_database()
    with contextlib.suppress(OSError):
        os.nice(WORKER_NICE)  # on a busy machine the server's event loop (light requests) goes first
    if limits.blas_threads != 1:
        from app.engine.core.threads import limit_blas_threads

        limit_blas_threads(1)
    page = os.sysconf("SC_PAGE_SIZE")
    with open("/proc/self/statm", "rb") as f:
        size = int(f.read().split()[0]) * page
    limit = size + (limits.memory_mb + MEMORY_MARGIN_MB) * 2**20
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))


def _close_inherited_sockets(keep_fd: int) -> None:
    """Close the child's copies of the server's sockets (clients, listener, database, loop wake-up)."""
    for name in os.listdir("/proc/self/fd"):
        fd = int(name)
        if fd <= 2 or fd == keep_fd:
            continue
        with contextlib.suppress(OSError):
            if stat.S_ISSOCK(os.fstat(fd).st_mode):
                os.close(fd)


class DatabaseInWorkerError(RuntimeError):
    """A closure run by :func:`run` tried to use the database (a bug: load inputs before isolating)."""


def _forbid_database() -> None:
    try:
        from sqlalchemy.engine import Engine
    except ImportError:  # pragma: no cover (SQLAlchemy is a dependency of the service)
        return

    def refuse(self: Any) -> Any:
        raise DatabaseInWorkerError("an isolated computation may not use the database: load its inputs "
                                    "before isolate.run")

    Engine.raw_connection = refuse  # type: ignore[method-assign]


def _exception_state(exc: BaseException) -> tuple[type[BaseException], tuple[Any, ...], dict[str, Any], str]:
    tb = "".join(traceback.format_exception(exc))
    state = {k: v for k, v in getattr(exc, "__dict__", {}).items() if k != "__notes__"}
    candidate = (type(exc), tuple(exc.args), state, tb)
    try:
        pickle.dumps(candidate, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception:  # noqa: BLE001 (an unpicklable exception travels as its text)
        return RuntimeError, (f"{type(exc).__name__}: {exc}",), {}, tb
    return candidate


def _send(fd: int, message: tuple[bool, Any]) -> None:
    try:
        data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    except MemoryError as exc:
        data = pickle.dumps((False, _exception_state(exc)), protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as exc:  # noqa: BLE001 (an unpicklable result is a bug, reported as such)
        data = pickle.dumps((False, _exception_state(TypeError(f"the result cannot be sent back: {exc}"))),
                            protocol=pickle.HIGHEST_PROTOCOL)
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]
    os.close(fd)


__all__ = ["MEMORY_MARGIN_MB", "DatabaseInWorkerError", "Limits", "current", "request_limits", "run", "running",
           "supported"]
