"""The cached-analysis helper every analysis endpoint uses, and the stored-results listing.

Usage in another domain's service::

    from app.domains.analyses.service import Subjects, cached_analysis

    stored = cached_analysis(
        session, "bmax", Subjects(model_id=model_id), body.model_dump(mode="json"),
        lambda: engine_bmax(load_state_space(session, model_id), ...).to_dict(),
    )
    return {**stored.result, "analysis": stored.meta()}

An identical request (same kind, same subject ids, same parameters, same engine version)
returns the stored result without computing; anything else computes, times and stores.
Subjects are immutable once stored (models, measurements and controllers have no update;
rigs are versioned), so a stored result cannot go stale; deleting a subject deletes its
results. ``compute`` runs in a worker process during a heavy request (:mod:`app.domains.kit.isolate`:
stopped on cancel or time-out, memory-limited), so it must not use the session: load what it
needs (measurement sets, rig descriptions) before calling. Engine errors raised by
``compute`` propagate (422, re-raised from the worker) and nothing is stored; NaN or
infinity in the request or in the result is refused with a 422 ``NonFiniteValue`` (the
request's naming the field path) before anything is stored: the one JSON policy of
:mod:`app.engine.core.jsonable` (``plain``), which the CLI's ``--json`` follows too.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from datetime import datetime
from typing import Any

from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.config import Settings
from app.db.session import begin_write, release_connection
from app.db.tables import AnalysisResult
from app.domains.analyses import repository as repo
from app.domains.analyses.repository import ANALYSES
from app.domains.analyses.schemas import AnalysisDetail, AnalysisList, AnalysisMeta, AnalysisSummary
from app.domains.kit import isolate
from app.domains.kit.pages import check_limit
from app.engine import ENGINE_VERSION
from app.engine.core.errors import NonFiniteError
from app.engine.core.jsonable import plain


@dataclass(frozen=True)
class Subjects:
    """The stored objects an analysis is about (all optional)."""

    model_id: int | None = None
    measurement_id: int | None = None
    rig_id: int | None = None
    controller_id: int | None = None


@dataclass(frozen=True)
class StoredAnalysis:
    id: int
    kind: str
    request: dict[str, Any]
    result: dict[str, Any]
    cached: bool
    duration_ms: float
    engine_version: str
    created_at: datetime

    def meta(self) -> dict[str, Any]:
        """``{"analysis_id", "cached", "duration_ms", "engine_version", "created_at"}`` (JSON-ready)."""
        return AnalysisMeta(
            analysis_id=self.id, cached=self.cached, duration_ms=self.duration_ms,
            engine_version=self.engine_version, created_at=self.created_at,
        ).model_dump(mode="json")


def canonical_json(value: Any) -> str:
    return json.dumps(plain(value), sort_keys=True, separators=(",", ":"), allow_nan=False)


def request_hash(kind: str, subjects: Subjects, request: Mapping[str, Any], engine_version: str = ENGINE_VERSION) -> str:
    """SHA-256 of the canonical JSON of (kind, subjects, request, engine version)."""
    doc = {"kind": kind, "subjects": asdict(subjects), "request": request, "engine_version": engine_version}
    return hashlib.sha256(canonical_json(doc).encode()).hexdigest()


def _stored(row: AnalysisResult, cached: bool) -> StoredAnalysis:
    return StoredAnalysis(
        row.id, row.kind, dict(row.request), dict(row.result), cached, row.duration_ms, row.engine_version,
        row.created_at,
    )


def cached_analysis(
    session: Session,
    kind: str,
    subjects: Subjects,
    request: Mapping[str, Any],
    compute: Callable[[], Mapping[str, Any]],
    *,
    isolated: bool = True,
    field: str | None = None,
) -> StoredAnalysis:
    """The stored result of an identical request, or compute, time and store it.

    Parameters
    ----------
    kind
        The analysis name (``"bmax"``, ``"root_locus"``...), at most 64 characters.
    subjects
        The stored objects it is about; their ids are part of the cache key.
    request
        The parameters as plain JSON (``body.model_dump(mode="json")``), without the ids.
    compute
        Runs the engine and returns a JSON-ready dict (``result.to_dict()``); called only
        on a cache miss, after the session's connection is released.
    isolated
        Run ``compute`` through :func:`app.domains.kit.isolate.run` (a worker process in a
        heavy request: killed on cancel or time-out, memory-limited). ``compute`` must then
        be pure numerics on inputs already loaded (no session use: load measurement sets and
        rigs before). False for a ``compute`` that stores (it isolates its own engine call).
    field
        The request field that drives the memory (named by a 413 when the worker runs out).
    """
    request = plain(request)  # refuses non-finite request numbers (422 naming the field) first
    h = request_hash(kind, subjects, request)
    existing = repo.find(session, kind, h)
    if existing is not None:
        return _stored(existing, cached=True)
    release_connection(session)  # the inputs are loaded: no pooled connection held while computing
    start = time.perf_counter()
    raw = isolate.run(compute, what=f"the {kind} analysis", field=field) if isolated else compute()
    duration_ms = (time.perf_counter() - start) * 1e3
    try:
        result = plain(raw)
    except NonFiniteError as exc:
        raise NonFiniteError(
            f"the {kind} analysis produced a non-finite number ({exc.detail}); nothing was stored", field=None
        ) from None
    row = AnalysisResult(
        kind=kind, request_hash=h, request=request, result=result, engine_version=ENGINE_VERSION,
        duration_ms=duration_ms, **asdict(subjects),
    )
    begin_write(session)  # SQLite: the savepoint must nest in the request's transaction (a cancel rolls back)
    try:
        with session.begin_nested():
            session.add(row)
    except IntegrityError:
        # an identical request finished first in another transaction: return its result
        existing = repo.find(session, kind, h)
        if existing is None:
            raise
        return _stored(existing, cached=True)
    return _stored(row, cached=False)


def summary(row: AnalysisResult) -> AnalysisSummary:
    return AnalysisSummary(
        id=row.id, kind=row.kind, request_hash=row.request_hash, engine_version=row.engine_version,
        duration_ms=row.duration_ms, model_id=row.model_id, measurement_id=row.measurement_id, rig_id=row.rig_id,
        controller_id=row.controller_id, created_at=row.created_at,
    )


def get(session: Session, analysis_id: int) -> AnalysisDetail:
    row = ANALYSES.get_or_404(session, analysis_id)
    return AnalysisDetail(**summary(row).model_dump(), request=dict(row.request), result=dict(row.result))


def list_page(
    session: Session, settings: Settings, *, kind: str | None, model_id: int | None, measurement_id: int | None,
    rig_id: int | None, controller_id: int | None, limit: int, offset: int,
) -> AnalysisList:
    check_limit(limit, settings)
    rows, total = repo.list_results(
        session, kind=kind, model_id=model_id, measurement_id=measurement_id, rig_id=rig_id,
        controller_id=controller_id, limit=limit, offset=offset,
    )
    return AnalysisList(items=[summary(r) for r in rows], total=total, limit=limit, offset=offset)


def delete(session: Session, analysis_id: int) -> None:
    ANALYSES.delete(session, ANALYSES.get_or_404(session, analysis_id))
