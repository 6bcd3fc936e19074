"""Approvals: load the stored subject, run the policy (engine), store the verdict (append-only)."""

from __future__ import annotations

import hashlib
import time
from typing import Any

from sqlalchemy.orm import Session

from app.config import Settings
from app.db.tables import Approval
from app.domains.approvals import repository as repo
from app.domains.approvals.schemas import (
    ApprovalCreate,
    ApprovalList,
    ApprovalRead,
    ApprovalSummary,
)
from app.domains.errors import InvalidRequestError, NotFoundError
from app.domains.measurements import service as measurements
from app.domains.models import service as models
from app.domains.synthesis import service as synthesis
from app.engine.approval.checks import ControllerSpec, Subject, evaluate, measurement_units
from app.engine.approval.policy import SUBJECT_FILE_KEYS, PolicyError, parse_policy
from app.engine.approval.report import render_badge

#: Where a subject path of the engine points in the request body.
_SUBJECT_FIELDS = {"subject.model": "model_id", "subject.measurement": "measurement_id",
                   "subject.controller": "controller_id", "subject.baseline": "baseline_model_id"}


def _request_field(field: str | None, in_document: bool) -> str:
    """The request field of an engine policy path: ``check[2].min`` -> ``policy.check[2].min``;
    a subject object the request names by id (once loaded) -> that id field."""
    if field is None:
        return "policy"
    if not in_document and field in _SUBJECT_FIELDS:
        return _SUBJECT_FIELDS[field]
    return f"policy.{field}"


def _refuse(exc: PolicyError, in_document: bool) -> PolicyError:
    detail = exc.detail.split(": ", 1)[-1] if exc.field else exc.detail
    return PolicyError(_request_field(exc.field, in_document), detail)


def _found(kind: str, loader: Any, session: Session, id_: int, field: str) -> Any:
    try:
        return loader(session, id_)
    except NotFoundError:
        raise NotFoundError(f"{kind} {id_} does not exist", field=field) from None


def _subject(session: Session, body: ApprovalCreate, declared_units: dict[str, str] | None) -> Subject:
    mrow = _found("model", models.get_row, session, body.model_id, "model_id")
    model = models.to_state_space(mrow)
    meas = None
    source = ""
    if body.measurement_id is not None:
        row = _found("measurement", measurements.get_row, session, body.measurement_id, "measurement_id")
        meas = measurements.to_frequency_data(row)
        _, source = measurement_units(declared_units, dict(row.units), carries_units=True)
    ctrl = None
    if body.controller_id is not None:
        c = _found("controller", synthesis.get_controller, session, body.controller_id, "controller_id")
        doc = c.model_dump(mode="json", exclude_none=True)  # the GET /controllers/{id} answer, as a saved file
        ctrl = ControllerSpec.from_dict(doc, field="subject.controller")
    base = None
    base_meta: dict[str, Any] = {}
    if body.baseline_model_id is not None:
        brow = _found("model", models.get_row, session, body.baseline_model_id, "baseline_model_id")
        base, base_meta = models.to_state_space(brow), dict(brow.meta or {})
    description: dict[str, Any] = {k: v for k, v in (
        ("model_id", body.model_id), ("measurement_id", body.measurement_id), ("controller_id", body.controller_id),
        ("baseline_model_id", body.baseline_model_id)) if v is not None}
    if declared_units is not None:
        description["measurement_units"] = dict(declared_units)
    return Subject(model, meas, ctrl, base, dict(mrow.meta or {}), base_meta, description,
                   source or "stored with the measurement")


def create(session: Session, body: ApprovalCreate, settings: Settings) -> ApprovalRead:
    """Validate the policy, load its subject (404 naming the id field), run every check, store the approval.

    A policy that cannot run (unknown key, channel, mode; a check needing a measurement
    that was not given) is a 422 ``InvalidPolicy`` naming ``policy.<TOML path>`` (or the
    id field) and stores nothing.
    """
    try:
        policy = parse_policy(body.policy, origin="ids")
    except PolicyError as exc:
        raise _refuse(exc, in_document=True) from None
    for role, id_key in SUBJECT_FILE_KEYS.items():
        given = policy.subject.ids.get(id_key)
        if given is not None and given != getattr(body, id_key):
            raise InvalidRequestError(f"policy.subject.{id_key} is {given} but the request says "
                                      f"{getattr(body, id_key)}; give the {role} once", field=f"policy.subject.{id_key}")
    t0 = time.perf_counter()
    try:
        subject = _subject(session, body, policy.subject.measurement_units)
        result = evaluate(policy, subject)
    except PolicyError as exc:
        raise _refuse(exc, in_document=False) from None
    out = result.to_dict()
    row = repo.add(session, Approval(
        model_id=body.model_id, measurement_id=body.measurement_id, controller_id=body.controller_id,
        baseline_model_id=body.baseline_model_id, policy_name=out["policy"], policy_sha256=out["policy_sha256"],
        policy=policy.document, verdict=out["verdict"], checks=out["checks"], subject=out["subject"],
        engine_version=out["engine_version"], duration_ms=1e3 * (time.perf_counter() - t0),
    ))
    return read(row)


def read(row: Approval) -> ApprovalRead:
    return ApprovalRead.model_validate({
        "id": row.id, "verdict": row.verdict, "policy": row.policy_name, "policy_sha256": row.policy_sha256,
        "checks": row.checks, "subject": row.subject, "engine_version": row.engine_version,
        "model_id": row.model_id, "measurement_id": row.measurement_id, "controller_id": row.controller_id,
        "baseline_model_id": row.baseline_model_id, "duration_ms": row.duration_ms, "created_at": row.created_at,
        "policy_document": row.policy,
    })


def get(session: Session, approval_id: int) -> ApprovalRead:
    return read(repo.APPROVALS.get_or_404(session, approval_id))


def _model_known(session: Session, model_id: int, policy: str | None) -> None:
    """404 unless the model exists or has approvals (approvals outlive a deleted model)."""
    try:
        models.get_row(session, model_id)
    except NotFoundError:
        if repo.latest(session, model_id, None) is None:
            raise NotFoundError(f"model {model_id} does not exist", field="model_id") from None


def history(session: Session, settings: Settings, model_id: int, *, policy: str | None, limit: int,
            offset: int) -> ApprovalList:
    """A model's approvals, newest first."""
    if limit > settings.MAX_PAGE_SIZE:
        raise InvalidRequestError(f"limit must be at most {settings.MAX_PAGE_SIZE}", field="limit")
    _model_known(session, model_id, policy)
    rows, total = repo.for_model(session, model_id, policy=policy, limit=limit, offset=offset)
    items = [ApprovalSummary(
        id=r.id, verdict=r.verdict, policy=r.policy_name, policy_sha256=r.policy_sha256,  # type: ignore[arg-type]
        passed=sum(1 for c in r.checks if c.get("passed")), total=len(r.checks), engine_version=r.engine_version,
        created_at=r.created_at,
    ) for r in rows]
    return ApprovalList(items=items, total=total, limit=limit, offset=offset)


def badge(session: Session, model_id: int, policy: str | None) -> tuple[str, str]:
    """The badge SVG of the model's latest approval (approved / rejected / none, with the date) and its ETag."""
    _model_known(session, model_id, policy)
    row = repo.latest(session, model_id, policy)
    if row is None:
        svg = render_badge("approval", "none", "none")
    else:
        svg = render_badge("approval", f"{row.verdict} {row.created_at.date().isoformat()}", row.verdict)
    return svg, '"' + hashlib.sha256(svg.encode()).hexdigest()[:32] + '"'
