"""``/jobs``: submit long analyses, follow their progress (JSON or server-sent events), cancel."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from fastapi.responses import JSONResponse, PlainTextResponse, StreamingResponse
from pydantic import BaseModel
from sqlalchemy.orm import Session

from app.api.body import BodyRoute
from app.api.deps import SessionDep, SettingsDep
from app.api.params import PageDep, path_id
from app.db.tables import Job
from app.domains.analyses.service import Subjects
from app.domains.jobs import service
from app.domains.jobs.schemas import JobCreate, JobCreated, JobKind, JobList, JobRead, JobStatus

router = APIRouter(prefix="/jobs", tags=["jobs"], route_class=BodyRoute)

#: ``responses=`` of an endpoint that accepts ``"run_as_job": true``.
JOB_ACCEPTED: dict[int | str, dict[str, Any]] = {
    202: {"model": JobCreated, "description": "With run_as_job: the queued job (its URL also in Location)."}}


def accepted(row: Job) -> JSONResponse:
    """202 ``{"id", "status_url", "status"}`` with ``Location``."""
    url = service.status_url(row.id)
    return JSONResponse({"id": row.id, "status_url": url, "status": row.status}, status_code=202,
                        headers={"Location": url})


def run_as_job(session: Session, request: Request, kind: str, body: BaseModel,
               call: Callable[[Session, Any], Any], subjects: Subjects) -> JSONResponse:
    """Queue ``call(session, body)`` (an endpoint's service call) as a job: 202 with the job.

    ``body`` goes to the call with ``run_as_job`` false; the job's params are the body
    without it. Check the subject before calling this (a 404 stores nothing).
    """
    params = body.model_copy(update={"run_as_job": False})
    doc = params.model_dump(mode="json", exclude={"run_as_job"})

    def answer(s: Session) -> dict[str, Any]:
        out = call(s, params)
        return out.model_dump(mode="json") if isinstance(out, BaseModel) else dict(out)

    row = service.submit_call(session, request.app.state, kind, doc, answer, subjects)
    session.flush()
    return accepted(row)

JobId = Annotated[int, path_id("Job id.")]


@router.post("", status_code=202, response_model=JobCreated)
def submit(body: JobCreate, request: Request, session: SessionDep) -> JSONResponse:
    """Queue a job (robust_bmax, milling_chart, sweep): 202 with its id and status URL (also Location)."""
    row = service.submit(session, request.app.state, body)
    session.flush()
    return accepted(row)


@router.get("", response_model=JobList)
def list_jobs(session: SessionDep, settings: SettingsDep, page: PageDep,
              status: Annotated[JobStatus | None, Query(description="Only jobs in this status.")] = None,
              kind: Annotated[JobKind | None, Query(description="Only jobs of this kind.")] = None) -> JobList:
    """Jobs, newest first, optionally of one status and kind."""
    return service.list_page(session, settings, status=status, kind=kind, limit=page.limit, offset=page.offset)


@router.get("/{job_id}", response_model=JobRead)
def get_job(job_id: JobId, session: SessionDep) -> dict[str, Any]:
    """Status, progress, timestamps; the result when done, the error when failed or interrupted."""
    return service.get(session, job_id)


@router.delete("/{job_id}", status_code=202, response_model=JobRead)
def cancel_job(job_id: JobId, request: Request, session: SessionDep) -> dict[str, Any]:
    """Cancel a queued or running job (a running one stops within a few seconds); 409 when finished."""
    return service.cancel(session, request.app.state, job_id)


@router.get("/{job_id}/events", response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {}},
                             "description": "Server-sent events: 'progress' on every change, then one event "
                                            "named after the final status with the whole job as data."}})
def job_events(job_id: JobId, request: Request, session: SessionDep) -> StreamingResponse:
    """Progress as server-sent events until the job finishes."""
    service.check_exists(session, job_id)
    return StreamingResponse(service.events(request.app.state.sessionmaker, job_id), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})


@router.get("/{job_id}/samples.csv", response_class=PlainTextResponse,
            responses={200: {"content": {"text/csv": {}}, "description": "One row per sample."}})
def job_samples(job_id: JobId, session: SessionDep) -> PlainTextResponse:
    """A finished robust_bmax job's samples: parameter values, b_max, chatter frequency, status."""
    return PlainTextResponse(service.samples_csv(session, job_id), media_type="text/csv",
                             headers={"Content-Disposition": f'attachment; filename="job-{job_id}-samples.csv"'})
