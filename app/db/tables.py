"""The tables. Alembic migrations (``migrations/versions``) are the only way they change.

Design notes
------------
* Models, measurements and controllers are immutable once stored (no update endpoint):
  a derived object is a new row with its parent recorded. That makes cached analysis
  results (:class:`AnalysisResult`) sound: a result keyed by (kind, request hash) with the
  subject ids in the hash can never go stale; deleting a subject deletes its results.
* Matrices are stored bit-exactly as little-endian float64 (complex128 for responses)
  bytes (:mod:`app.db.arrays`), their shapes in integer columns.
* Rigs are versioned: a calibration stores a new row with the same ``lineage`` and
  ``version + 1`` and keeps the old one.
* Ids are never reused (``sqlite_autoincrement``), so an id in a script or a log always
  means the same object or none.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import (
    CheckConstraint,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import Mapped, mapped_column, relationship

from app.db.base import Base, JSONType, UTCDateTime, utcnow

#: Where a stored model came from. Extend here (no migration needed: a plain string).
MODEL_SOURCES = ("user", "seed", "fe", "reduced", "identified", "augmented", "calibrated", "closed_loop", "synthesis")
#: Kinds of object a provenance link can join.
OBJECT_KINDS = ("model", "rig", "measurement", "controller", "analysis")

_AUTOINC = {"sqlite_autoincrement": True}


class Model(Base):
    """A named continuous-time state-space model (engine ``StateSpace``)."""

    __tablename__ = "models"
    __table_args__ = (Index("ix_models_source", "source"), _AUTOINC)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    source: Mapped[str] = mapped_column(String(32), default="user")
    n_states: Mapped[int] = mapped_column(Integer)
    n_inputs: Mapped[int] = mapped_column(Integer)
    n_outputs: Mapped[int] = mapped_column(Integer)
    A: Mapped[bytes] = mapped_column(LargeBinary)
    B: Mapped[bytes] = mapped_column(LargeBinary)
    C: Mapped[bytes] = mapped_column(LargeBinary)
    D: Mapped[bytes] = mapped_column(LargeBinary)
    inputs: Mapped[list[str]] = mapped_column(JSONType)
    outputs: Mapped[list[str]] = mapped_column(JSONType)
    states: Mapped[list[str] | None] = mapped_column(JSONType, nullable=True)
    units: Mapped[dict[str, str]] = mapped_column(JSONType)
    description: Mapped[str] = mapped_column(Text, default="")
    meta: Mapped[dict[str, Any]] = mapped_column(JSONType, default=dict)
    # provenance: at most one parent of each kind here; more in ProvenanceLink
    parent_id: Mapped[int | None] = mapped_column(ForeignKey("models.id", ondelete="RESTRICT"), nullable=True, index=True)
    rig_id: Mapped[int | None] = mapped_column(ForeignKey("rigs.id", ondelete="RESTRICT"), nullable=True, index=True)
    measurement_id: Mapped[int | None] = mapped_column(
        ForeignKey("measurements.id", ondelete="RESTRICT"), nullable=True, index=True
    )
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class Rig(Base):
    """A rig description (JSON document), versioned within a lineage."""

    __tablename__ = "rigs"
    __table_args__ = (UniqueConstraint("lineage", "version"), Index("ix_rigs_name", "name"), _AUTOINC)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    lineage: Mapped[str] = mapped_column(String(64))
    version: Mapped[int] = mapped_column(Integer, default=1)
    name: Mapped[str] = mapped_column(String(200))
    document: Mapped[dict[str, Any]] = mapped_column(JSONType)
    description: Mapped[str] = mapped_column(Text, default="")
    meta: Mapped[dict[str, Any]] = mapped_column(JSONType, default=dict)
    # a calibrated version records the measurement it was fitted to as a ProvenanceLink
    # (child rig, parent measurement, relation "calibrated_from"): a foreign key here would
    # make rigs and measurements refer to each other.
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class Measurement(Base):
    """A measured frequency-response data set: one or more excitation levels."""

    __tablename__ = "measurements"
    __table_args__ = (_AUTOINC,)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    units: Mapped[dict[str, str]] = mapped_column(JSONType)
    outputs: Mapped[list[str]] = mapped_column(JSONType)
    inputs: Mapped[list[str]] = mapped_column(JSONType)
    n_levels: Mapped[int] = mapped_column(Integer)
    excitation_levels: Mapped[list[float | None]] = mapped_column(JSONType)
    points: Mapped[int] = mapped_column(Integer)
    omega_min_rad_s: Mapped[float] = mapped_column(Float)
    omega_max_rad_s: Mapped[float] = mapped_column(Float)
    description: Mapped[str] = mapped_column(Text, default="")
    meta: Mapped[dict[str, Any]] = mapped_column(JSONType, default=dict)
    rig_id: Mapped[int | None] = mapped_column(ForeignKey("rigs.id", ondelete="RESTRICT"), nullable=True, index=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)

    sets: Mapped[list[MeasurementSet]] = relationship(
        back_populates="measurement", order_by="MeasurementSet.position", cascade="all, delete-orphan",
        passive_deletes=True,
    )


class MeasurementSet(Base):
    """One excitation level of a measurement (engine ``FrequencyData``)."""

    __tablename__ = "measurement_sets"
    __table_args__ = (UniqueConstraint("measurement_id", "position"), _AUTOINC)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    measurement_id: Mapped[int] = mapped_column(ForeignKey("measurements.id", ondelete="CASCADE"))
    position: Mapped[int] = mapped_column(Integer)
    excitation_level: Mapped[float | None] = mapped_column(Float, nullable=True)
    channels: Mapped[list[list[str]]] = mapped_column(JSONType)  # [[output, input], ...]
    points: Mapped[int] = mapped_column(Integer)
    omega_rad_s: Mapped[bytes] = mapped_column(LargeBinary)  # float64 (F,)
    response: Mapped[bytes] = mapped_column(LargeBinary)  # complex128 (K, F)
    std: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)  # float64 (K, F)
    coherence: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)  # float64 (K, F)

    measurement: Mapped[Measurement] = relationship(back_populates="sets")


class Controller(Base):
    """A designed controller: static gain K (stored as D, no states) or dynamic (A, B, C, D)."""

    __tablename__ = "controllers"
    __table_args__ = (CheckConstraint("kind IN ('static', 'dynamic')", name="kind"), _AUTOINC)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    kind: Mapped[str] = mapped_column(String(16))
    method: Mapped[str] = mapped_column(String(64))
    model_id: Mapped[int | None] = mapped_column(ForeignKey("models.id", ondelete="RESTRICT"), nullable=True, index=True)
    n_states: Mapped[int] = mapped_column(Integer, default=0)
    n_inputs: Mapped[int] = mapped_column(Integer)
    n_outputs: Mapped[int] = mapped_column(Integer)
    A: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)
    B: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)
    C: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)
    D: Mapped[bytes] = mapped_column(LargeBinary)
    inputs: Mapped[list[str]] = mapped_column(JSONType)
    outputs: Mapped[list[str]] = mapped_column(JSONType)
    result: Mapped[dict[str, Any]] = mapped_column(JSONType, default=dict)
    description: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class AnalysisResult(Base):
    """A stored analysis: identical requests (same kind and canonical hash) return it."""

    __tablename__ = "analysis_results"
    __table_args__ = (UniqueConstraint("kind", "request_hash"), Index("ix_analysis_results_kind", "kind"), _AUTOINC)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    kind: Mapped[str] = mapped_column(String(64))
    request_hash: Mapped[str] = mapped_column(String(64))
    request: Mapped[dict[str, Any]] = mapped_column(JSONType)
    result: Mapped[dict[str, Any]] = mapped_column(JSONType)
    engine_version: Mapped[str] = mapped_column(String(32))
    duration_ms: Mapped[float] = mapped_column(Float)
    model_id: Mapped[int | None] = mapped_column(ForeignKey("models.id", ondelete="CASCADE"), nullable=True, index=True)
    measurement_id: Mapped[int | None] = mapped_column(
        ForeignKey("measurements.id", ondelete="CASCADE"), nullable=True, index=True
    )
    rig_id: Mapped[int | None] = mapped_column(ForeignKey("rigs.id", ondelete="CASCADE"), nullable=True, index=True)
    controller_id: Mapped[int | None] = mapped_column(
        ForeignKey("controllers.id", ondelete="CASCADE"), nullable=True, index=True
    )
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class ProvenanceLink(Base):
    """``child`` was derived from ``parent`` (e.g. a model augmented from a model and a measurement)."""

    __tablename__ = "provenance_links"
    __table_args__ = (
        UniqueConstraint("child_kind", "child_id", "parent_kind", "parent_id", "relation"),
        Index("ix_provenance_links_parent", "parent_kind", "parent_id"),
        Index("ix_provenance_links_child", "child_kind", "child_id"),
        _AUTOINC,
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    child_kind: Mapped[str] = mapped_column(String(16))
    child_id: Mapped[int] = mapped_column(Integer)
    parent_kind: Mapped[str] = mapped_column(String(16))
    parent_id: Mapped[int] = mapped_column(Integer)
    relation: Mapped[str] = mapped_column(String(64), default="derived_from")
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


ALL_TABLES = [Model, Rig, Measurement, MeasurementSet, Controller, AnalysisResult, ProvenanceLink]


class DesignSession(Base):
    """A named browser design workspace (issue 11): what is in view, K_D, requirements, notes.

    ``state`` is the page's own JSON (validated in the sessions domain). Its read-only share
    links are :class:`ApiToken` rows bound to it (``session_id``), stored hashed.
    """

    __tablename__ = "design_sessions"
    __table_args__ = (_AUTOINC,)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    name: Mapped[str] = mapped_column(String(200), index=True)
    state: Mapped[dict[str, Any]] = mapped_column(JSONType)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class Approval(Base):
    """A CI model approval (issue 12): a policy's verdict on a model, append-only.

    Never updated or deleted through the API. The subject ids are plain integers, not
    foreign keys: an approval is an audit record and outlives a deleted model (ids are
    never reused, so the id still names what was judged).
    """

    __tablename__ = "approvals"
    __table_args__ = (
        CheckConstraint("verdict IN ('approved', 'rejected')", name="verdict"),
        Index("ix_approvals_model_id_id", "model_id", "id"),
        _AUTOINC,
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    model_id: Mapped[int] = mapped_column(Integer)
    measurement_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    controller_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    baseline_model_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    policy_name: Mapped[str] = mapped_column(String(200))
    policy_sha256: Mapped[str] = mapped_column(String(64), index=True)
    policy: Mapped[dict[str, Any]] = mapped_column(JSONType)
    verdict: Mapped[str] = mapped_column(String(16))
    checks: Mapped[list[dict[str, Any]]] = mapped_column(JSONType)
    subject: Mapped[dict[str, Any]] = mapped_column(JSONType)
    engine_version: Mapped[str] = mapped_column(String(64))
    duration_ms: Mapped[float] = mapped_column(Float)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class Job(Base):
    """A long analysis run in the background (issue 14): parameters, progress, outcome.

    The answer itself is an :class:`AnalysisResult` (``analysis_id``), so an identical job
    is answered from the store. ``model_id``/``rig_id`` are plain integers (the job is a
    record of what was asked; the analysis row carries the foreign keys and goes with its
    subject). ``cancel_reason`` is set when a cancellation was asked for (``"user"``) or the
    server stopped under the job (``"shutdown"``).
    """

    __tablename__ = "jobs"
    __table_args__ = (
        CheckConstraint("status IN ('queued', 'running', 'done', 'failed', 'cancelled', 'interrupted')",
                        name="status"),
        Index("ix_jobs_status_kind", "status", "kind"),
        _AUTOINC,
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    kind: Mapped[str] = mapped_column(String(64))
    status: Mapped[str] = mapped_column(String(16), default="queued")
    params: Mapped[dict[str, Any]] = mapped_column(JSONType)
    request_hash: Mapped[str] = mapped_column(String(64), index=True)
    model_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    rig_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    analysis_id: Mapped[int | None] = mapped_column(
        ForeignKey("analysis_results.id", ondelete="SET NULL"), nullable=True, index=True
    )
    progress_done: Mapped[int] = mapped_column(Integer, default=0)
    progress_total: Mapped[int] = mapped_column(Integer, default=0)
    stage: Mapped[str] = mapped_column(String(32), default="queued")
    error: Mapped[dict[str, Any] | None] = mapped_column(JSONType, nullable=True)
    cancel_reason: Mapped[str | None] = mapped_column(String(32), nullable=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class ApiToken(Base):
    """A scoped API token (issue 15): only the SHA-256 of the token is stored.

    ``scope`` is ``read`` (GET), ``write`` (also POST/PUT/PATCH/DELETE) or ``admin`` (also
    token management). ``revoked_at`` set: the token no longer authenticates (the row stays,
    so ``hilstab token list`` shows what was revoked and when). ``session_id`` set: a share
    link of that design session (scope ``read``; it opens only that session, never the API).
    """

    __tablename__ = "api_tokens"
    __table_args__ = (
        CheckConstraint("scope IN ('read', 'write', 'admin')", name="scope"),
        _AUTOINC,
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    name: Mapped[str] = mapped_column(String(100), unique=True)
    scope: Mapped[str] = mapped_column(String(16))
    token_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    last_used_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    revoked_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    session_id: Mapped[int | None] = mapped_column(
        ForeignKey("design_sessions.id", ondelete="CASCADE"), nullable=True, index=True
    )
