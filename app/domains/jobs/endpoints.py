"""``/jobs``: submit long analyses, follow their progress (JSON or server-sent events), cancel."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from fastapi.responses import JSONResponse, PlainTextResponse, StreamingResponse

from app.api.deps import SessionDep, SettingsDep
from app.api.params import PageDep, path_id
from app.domains.jobs import service
from app.domains.jobs.schemas import JobCreate, JobCreated, JobKind, JobList, JobRead, JobStatus

router = APIRouter(prefix="/jobs", tags=["jobs"])

JobId = Annotated[int, path_id("Job id.")]


@router.post("", status_code=202, response_model=JobCreated)
def submit(body: JobCreate, request: Request, session: SessionDep) -> JSONResponse:
    """Queue a job (robust_bmax, milling_chart, sweep): 202 with its id and status URL (also Location)."""
    row = service.submit(session, request.app.state, body)
    session.flush()
    url = service.status_url(row.id)
    return JSONResponse({"id": row.id, "status_url": url, "status": row.status}, status_code=202,
                        headers={"Location": url})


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
