"""Jobs: long analyses in background threads, their rows, progress, cancellation, results.

A job is a row (``jobs``) and a background thread of this server process. The thread
waits for the submitting request's transaction to commit, marks the job running, runs
its work through :func:`app.jobs.runner.run_work` on the Dask executor
(``HILSTAB_DASK_SCHEDULER``, default in-process), writes progress to the row (at most
every 0.3 s) and stores the answer through
:func:`app.domains.analyses.service.cached_analysis`, so an identical job (same kind,
subjects and params, same engine version) is answered at submission from the store.

Cancellation (``DELETE``) sets ``cancel_reason`` on the row and an in-process flag; the
executor polls it between chunk completions and cancels the outstanding tasks, so a
running job stops within about one chunk's run time (a second or two). When the server
stops, its running jobs are stopped the same way and marked ``interrupted``; at
start-up every job still ``queued``/``running`` in the database (a server that died)
becomes ``interrupted`` with the reason, and can be submitted again.

The existing long endpoints (identification with ``order: "auto"``, diagnosis, the PD
optimum) run as jobs through :func:`submit_call` with ``"run_as_job": true``: the
thread calls the same service function in its own transaction (which stores the
analysis as it always does) and records the analysis id.
"""

from __future__ import annotations

import csv
import io
import logging
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

from pydantic import ValidationError
from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings
from app.db.base import utcnow
from app.db.tables import AnalysisResult, Job
from app.domains.analyses import repository as analyses_repo
from app.domains.analyses.service import Subjects, cached_analysis, plain, request_hash
from app.domains.errors import (
    ConflictError,
    NotFoundError,
    RequestValidationFailed,
    ServiceError,
)
from app.domains.jobs import repository as repo
from app.domains.jobs.schemas import (
    JobCreate,
    JobList,
    JobRead,
    JobSummary,
    MillingChartJob,
    RobustBmaxJob,
    SweepJob,
)
from app.domains.kit.pages import check_limit
from app.domains.models.service import load_state_space
from app.domains.rigs.service import checked_description
from app.engine.core.errors import EngineError, NonFiniteError
from app.engine.structure.rig import RigDescription, load_preset
from app.jobs.executor import JobCancelled, shared_executor
from app.jobs.kinds import Work, milling_work, robust_work, sweep_work
from app.jobs.runner import Progress, run_work

log = logging.getLogger("hilstab.jobs")

API_PREFIX = "/api/v1"
TERMINAL = ("done", "failed", "cancelled", "interrupted")
#: Seconds a job thread waits for its submitting transaction to commit.
COMMIT_WAIT_S = 30.0
PROGRESS_INTERVAL_S = 0.3

INTERRUPTED_AT_START = {"error": "Interrupted", "field": None,
                        "detail": "the server stopped while this job was queued or running; submit it again"}
INTERRUPTED_AT_STOP = {"error": "Interrupted", "field": None,
                       "detail": "the server was shut down while this job ran; submit it again"}


def status_url(job_id: int) -> str:
    return f"{API_PREFIX}/jobs/{job_id}"


# --------------------------------------------------------------------------- the manager


@dataclass
class _Context:
    job_id: int
    manager: JobManager
    _last_write: float = 0.0
    _last_stage: str = ""
    _last_poll: float = 0.0
    _db_cancel: bool = False

    def progress(self, p: Progress) -> None:
        now = time.monotonic()
        if p.stage == self._last_stage and now - self._last_write < PROGRESS_INTERVAL_S and p.done < p.total:
            return
        self._last_write, self._last_stage = now, p.stage
        with self.manager.sessions.begin() as s:
            repo.set_fields(s, self.job_id, progress_done=p.done, progress_total=p.total, stage=p.stage,
                            updated_at=utcnow())

    def cancelled(self) -> bool:
        if self.manager.stopping.is_set() or self.manager.flag(self.job_id).is_set():
            return True
        now = time.monotonic()
        if now - self._last_poll > 1.0:  # another server process may have asked
            self._last_poll = now
            with self.manager.sessions() as s:
                row = repo.get(s, self.job_id)
                self._db_cancel = row is None or row.cancel_reason is not None
        return self._db_cancel


Compute = Callable[[_Context], int]  # runs the job, stores the analysis, returns its id


class JobManager:
    """The job threads of one app (``app.state.jobs``)."""

    def __init__(self, sessions: sessionmaker[Session], settings: Settings, threads: int = 2) -> None:
        self.sessions = sessions
        self.settings = settings
        self.pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="hilstab-job")
        self.stopping = threading.Event()
        self._flags: dict[int, threading.Event] = {}
        self._lock = threading.Lock()

    def flag(self, job_id: int) -> threading.Event:
        with self._lock:
            return self._flags.setdefault(job_id, threading.Event())

    def executor(self) -> Any:
        return shared_executor(self.settings.DASK_SCHEDULER or None)

    def start(self, job_id: int, compute: Compute) -> None:
        self.flag(job_id)
        self.pool.submit(self._run, job_id, compute)

    def cancel(self, job_id: int) -> None:
        self.flag(job_id).set()

    def shutdown(self, timeout_s: float = 10.0) -> None:
        self.stopping.set()
        self.pool.shutdown(wait=False, cancel_futures=True)
        deadline = time.monotonic() + timeout_s
        for t in list(getattr(self.pool, "_threads", ())):
            t.join(max(0.0, deadline - time.monotonic()))

    def _wait_committed(self, job_id: int) -> Job | None:
        deadline = time.monotonic() + COMMIT_WAIT_S
        while time.monotonic() < deadline and not self.stopping.is_set():
            with self.sessions() as s:
                row = repo.get(s, job_id)
                if row is not None:
                    return row
            time.sleep(0.05)
        return None

    def _finish(self, job_id: int, status: str, error: Mapping[str, Any] | None = None,
                analysis_id: int | None = None) -> None:
        now = utcnow()
        values: dict[str, Any] = {"status": status, "finished_at": now, "updated_at": now, "stage": status}
        if error is not None:
            values["error"] = dict(error)
        if analysis_id is not None:
            values["analysis_id"] = analysis_id
        with self.sessions.begin() as s:
            row = repo.get(s, job_id)
            if row is None or row.status in TERMINAL:
                return
            if status == "done":
                values["progress_done"] = row.progress_total
            repo.set_fields(s, job_id, **values)

    def _run(self, job_id: int, compute: Compute) -> None:
        try:
            row = self._wait_committed(job_id)
            if row is None:
                return  # the submitting request rolled back, or the server is stopping
            if row.status != "queued":
                return
            if row.cancel_reason is not None or self.flag(job_id).is_set():
                self._finish(job_id, "cancelled")
                return
            now = utcnow()
            with self.sessions.begin() as s:
                repo.set_fields(s, job_id, status="running", started_at=now, updated_at=now, stage="prepare")
            ctx = _Context(job_id, self)
            try:
                analysis_id = compute(ctx)
            except JobCancelled:
                if self.stopping.is_set():
                    self._finish(job_id, "interrupted", INTERRUPTED_AT_STOP)
                else:
                    self._finish(job_id, "cancelled")
                return
            except (EngineError, ServiceError) as exc:
                code = getattr(exc, "code", "InvalidInput")
                detail = getattr(exc, "detail", None) or str(exc)
                self._finish(job_id, "failed", {"error": code, "detail": str(detail), "field": exc.field})
                return
            except Exception as exc:  # a bug: the job fails with the reason, the server keeps going
                log.exception("job %s failed", job_id)
                self._finish(job_id, "failed", {"error": "InternalError", "detail": f"{type(exc).__name__}: {exc}",
                                                "field": None})
                return
            self._finish(job_id, "done", analysis_id=analysis_id)
        finally:
            with self._lock:
                self._flags.pop(job_id, None)


_MANAGER_LOCK = threading.Lock()


def manager_of(state: Any) -> JobManager:
    """The app's :class:`JobManager` (``request.app.state``), made on first use."""
    with _MANAGER_LOCK:
        m = getattr(state, "jobs", None)
        if m is None:
            m = JobManager(state.sessionmaker, state.settings)
            state.jobs = m
        return m


def interrupt_unfinished(sessions: sessionmaker[Session]) -> list[int]:
    """At start-up: jobs left queued/running by a server that stopped become interrupted."""
    with sessions.begin() as s:
        ids = repo.mark_unfinished(s, utcnow(), INTERRUPTED_AT_START)
    if ids:
        log.warning("jobs interrupted by the last shutdown: %s", ", ".join(map(str, ids)))
    return ids


def shutdown(state: Any) -> None:
    """At shutdown: stop this app's job threads (their jobs become interrupted)."""
    m = getattr(state, "jobs", None)
    if m is not None:
        m.shutdown()


# --------------------------------------------------------------------------- submission


def _rig(session: Session, settings: Settings, rig_id: int | None, preset: str | None) -> RigDescription:
    if rig_id is not None:
        try:
            return checked_description(session, rig_id, settings)
        except NotFoundError as exc:
            raise NotFoundError(exc.detail, field="params.rig_id") from None
    assert preset is not None
    try:
        return load_preset(preset)
    except EngineError as exc:
        raise type(exc)(str(exc), field="params.preset") from None


def _request(params: Any, drop: tuple[str, ...]) -> dict[str, Any]:
    doc = params.model_dump(mode="json", exclude_none=True)
    for k in drop:
        doc.pop(k, None)
    try:
        return dict(plain(doc))
    except NonFiniteError as exc:
        raise NonFiniteError(exc.detail if hasattr(exc, "detail") else str(exc),
                             field=f"params.{exc.field}" if exc.field else "params") from None


def parse(body: JobCreate) -> RobustBmaxJob | MillingChartJob | SweepJob:
    """The kind's params schema applied to ``body.params``; 422 naming ``params.<field>``."""
    doc = {"kind": body.kind, "params": body.params}
    try:
        if body.kind == "robust_bmax":
            return RobustBmaxJob.model_validate(doc)
        if body.kind == "milling_chart":
            return MillingChartJob.model_validate(doc)
        return SweepJob.model_validate(doc)
    except ValidationError as exc:
        first = exc.errors()[0]
        loc = [p for p in first.get("loc", ()) if p != "kind"]
        field = ""
        for p in loc:
            field += f"[{p}]" if isinstance(p, int) else (f".{p}" if field else str(p))
        msg = str(first.get("msg", "invalid value")).removeprefix("Value error, ")
        raise RequestValidationFailed(f"{field or 'params'}: {msg}", field=field or "params") from None


def submit(session: Session, state: Any, body: JobCreate) -> Job:
    """Validate, resolve and queue a Dask job (or answer it from the store at once)."""
    job = parse(body)
    try:
        return _submit(session, state, job)
    except EngineError as exc:
        if exc.field is not None and not exc.field.startswith("params"):
            exc.field = f"params.{exc.field}"
        raise


def _submit(session: Session, state: Any, body: RobustBmaxJob | MillingChartJob | SweepJob) -> Job:
    settings: Settings = state.settings
    kind = body.kind
    params = body.params
    work: Work
    if isinstance(body, MillingChartJob):
        assert hasattr(params, "model_id")
        try:
            sys = load_state_space(session, params.model_id)
        except NotFoundError as exc:
            raise NotFoundError(exc.detail, field="params.model_id") from None
        subjects = Subjects(model_id=params.model_id)
        request = _request(params, ("model_id",))
        work = milling_work(sys, request)
    else:
        rig_id = getattr(params, "rig_id", None)
        desc = _rig(session, settings, rig_id, getattr(params, "preset", None))
        subjects = Subjects(rig_id=rig_id)
        request = _request(params, ("rig_id",))
        work = robust_work(desc, request) if isinstance(body, RobustBmaxJob) else sweep_work(desc, request)
    h = request_hash(kind, subjects, request)
    row = Job(kind=kind, status="queued", params=params.model_dump(mode="json", exclude_none=True), request_hash=h,
              model_id=subjects.model_id, rig_id=subjects.rig_id, progress_done=0, progress_total=work.size,
              stage="queued")
    stored = analyses_repo.find(session, kind, h)
    if stored is not None:
        now = utcnow()
        row.status, row.analysis_id, row.stage = "done", stored.id, "done"
        row.progress_done, row.created_at, row.started_at, row.finished_at, row.updated_at = (
            work.size, now, now, now, now)
        return repo.add(session, row)
    repo.add(session, row)
    m = manager_of(state)

    def compute(ctx: _Context) -> int:
        result = run_work(work, m.executor(), ctx.progress, ctx.cancelled)
        with m.sessions.begin() as s:
            return cached_analysis(s, kind, subjects, request, lambda: result).id

    m.start(row.id, compute)
    return row


def submit_call(session: Session, state: Any, kind: str, params: Mapping[str, Any],
                call: Callable[[Session], Mapping[str, Any]], subjects: Subjects) -> Job:
    """Queue an existing endpoint's service call as a job (``"run_as_job": true``).

    ``call(session)`` is the endpoint's service function in the job's own transaction,
    giving the endpoint's JSON answer. A service that stores its answer as an analysis
    (``analysis.analysis_id`` in it: diagnosis, PD optimum) has that analysis recorded;
    any other answer (identification) is stored as an analysis of ``kind`` here, so an
    identical job is answered from the store at submission. The subject was checked by
    the caller (404 before anything is stored).
    """
    doc = dict(plain(dict(params)))
    h = request_hash(kind, subjects, doc)
    row = Job(kind=kind, status="queued", params=doc, request_hash=h, model_id=subjects.model_id,
              rig_id=subjects.rig_id, progress_done=0, progress_total=1, stage="queued")
    stored = analyses_repo.find(session, kind, h)
    if stored is not None:
        now = utcnow()
        row.status, row.analysis_id, row.stage, row.progress_done = "done", stored.id, "done", 1
        row.created_at, row.started_at, row.finished_at, row.updated_at = now, now, now, now
        return repo.add(session, row)
    repo.add(session, row)
    m = manager_of(state)

    def compute(ctx: _Context) -> int:
        ctx.progress(Progress(0, 1, "running"))
        with m.sessions.begin() as s:
            answer = dict(call(s))
            meta = answer.get("analysis")
            if isinstance(meta, Mapping) and "analysis_id" in meta:
                return int(meta["analysis_id"])
            return cached_analysis(s, kind, subjects, doc, lambda: answer).id

    m.start(row.id, compute)
    return row


# --------------------------------------------------------------------------- reading


#: ``_row(session, job_id)``: the stored job; NotFoundError (404) naming ``id``.
_row = repo.JOBS.get_or_404


def _progress(row: Job) -> dict[str, Any]:
    total = int(row.progress_total)
    done = int(row.progress_done)
    return {"done": done, "total": total, "fraction": 1.0 if total == 0 else done / total, "stage": row.stage}


def _result(session: Session, row: Job) -> dict[str, Any] | None:
    if row.status != "done" or row.analysis_id is None:
        return None
    a = session.get(AnalysisResult, row.analysis_id)
    if a is None:
        return None
    result = dict(a.result)
    if "samples_table" in result:
        result.pop("samples_table")
        result["samples_csv_url"] = f"{status_url(row.id)}/samples.csv"
    return result


def view(session: Session, row: Job, with_result: bool = True) -> dict[str, Any]:
    """The ``GET /jobs/{id}`` answer."""
    out: dict[str, Any] = {
        "id": row.id, "kind": row.kind, "status": row.status, "progress": _progress(row),
        "params": dict(row.params), "analysis_id": row.analysis_id,
        "cancel_requested": row.cancel_reason is not None, "status_url": status_url(row.id),
        "created_at": row.created_at, "started_at": row.started_at, "finished_at": row.finished_at,
    }
    if with_result and row.status == "done":
        out["result"] = _result(session, row)
    if row.error is not None and row.status in ("failed", "interrupted"):
        out["error"] = dict(row.error)
    return JobRead(**out).model_dump(mode="json")


def get(session: Session, job_id: int) -> dict[str, Any]:
    return view(session, _row(session, job_id))


def list_page(session: Session, settings: Settings, *, status: str | None, kind: str | None, limit: int,
              offset: int) -> JobList:
    check_limit(limit, settings)
    rows, total = repo.list_jobs(session, status=status, kind=kind, limit=limit, offset=offset)
    items = [JobSummary(id=r.id, kind=r.kind, status=r.status, progress=_progress(r),  # type: ignore[arg-type]
                        status_url=status_url(r.id), created_at=r.created_at, finished_at=r.finished_at)
             for r in rows]
    return JobList(items=items, total=total, limit=limit, offset=offset)


def cancel(session: Session, state: Any, job_id: int) -> dict[str, Any]:
    """Ask a queued or running job to stop (409 for a finished one)."""
    row = _row(session, job_id)
    if row.status in TERMINAL:
        raise ConflictError(f"job {job_id} has already finished ({row.status}); nothing to cancel", field="id")
    now = utcnow()
    row.cancel_reason = "user"
    row.updated_at = now
    if row.status == "queued":
        row.status, row.finished_at, row.stage = "cancelled", now, "cancelled"
    session.flush()
    m = getattr(state, "jobs", None)
    if m is not None:
        m.cancel(job_id)
    return view(session, row, with_result=False)


def samples_csv(session: Session, job_id: int) -> str:
    """The robust b_max samples of a finished job as CSV."""
    row = _row(session, job_id)
    if row.kind != "robust_bmax":
        raise NotFoundError(f"job {job_id} is a {row.kind} job; only robust_bmax jobs have samples", field="id")
    if row.status != "done" or row.analysis_id is None:
        raise ConflictError(f"job {job_id} is {row.status}; its samples are there when it is done", field="id")
    a = session.get(AnalysisResult, row.analysis_id)
    table = None if a is None else a.result.get("samples_table")
    if not isinstance(table, Mapping):
        raise NotFoundError(f"the samples of job {job_id} are no longer stored", field="id")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(table["columns"])
    for r in table["rows"]:
        w.writerow([repr(v) if isinstance(v, float) else v for v in r])
    return buf.getvalue()


def events(sessions: sessionmaker[Session], job_id: int, poll_s: float = 0.2,
           heartbeat_s: float = 15.0) -> Iterator[str]:
    """Server-sent events: ``progress`` on every change, then the terminal status with the job."""
    import json

    last: Any = None
    last_sent = time.monotonic()
    while True:
        with sessions() as s:
            row = repo.get(s, job_id)
            if row is None:
                yield f"event: error\ndata: {json.dumps({'error': 'NotFound', 'detail': 'job deleted'})}\n\n"
                return
            if row.status in TERMINAL:
                doc = view(s, row)
                yield f"event: {row.status}\ndata: {json.dumps(doc, default=str)}\n\n"
                return
            state = (row.status, row.progress_done, row.progress_total, row.stage)
            if state != last:
                last = state
                doc = {"id": row.id, "status": row.status, "progress": _progress(row)}
                yield f"event: progress\ndata: {json.dumps(doc)}\n\n"
                last_sent = time.monotonic()
        if time.monotonic() - last_sent > heartbeat_s:
            yield ": keep-alive\n\n"
            last_sent = time.monotonic()
        time.sleep(poll_s)


def check_exists(session: Session, job_id: int) -> None:
    _row(session, job_id)


__all__ = ["JobManager", "cancel", "check_exists", "events", "get", "interrupt_unfinished", "list_page",
           "manager_of", "samples_csv", "shutdown", "status_url", "submit", "submit_call", "view"]
