"""Bodies of ``/api/v1/analyses``."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import Field

from app.domains.responses import ResponseModel


class AnalysisSummary(ResponseModel):
    """A stored analysis result without its request and result."""

    id: int = Field(description="Analysis id.")
    kind: str = Field(description="stability, root_locus, rig_root_locus, pd_optimum or diagnosis.")
    request_hash: str = Field(description="SHA-256 of the canonical request (kind, subjects, parameters, engine version).")
    engine_version: str = Field(description="Version of the engine that computed the result.")
    duration_ms: float = Field(description="Time the computation took when it first ran, ms.")
    model_id: int | None = Field(description="The model it is about, if any.")
    measurement_id: int | None = Field(description="The measurement it is about, if any.")
    rig_id: int | None = Field(description="The rig version it is about, if any.")
    controller_id: int | None = Field(description="The controller it is about, if any.")
    created_at: datetime = Field(description="When it was computed (UTC).")


class AnalysisDetail(AnalysisSummary):
    """A stored analysis with its request and result."""

    request: dict[str, Any] = Field(description="The request parameters as stored (the body, without the ids).")
    result: dict[str, Any] = Field(description="The answer of the kind's endpoint without its `analysis` key: "
                                   "StabilityRead, RootLocusRead, RigRootLocusRead, PDOptimumRead or DiagnosisRead "
                                   "(by kind).")


class AnalysisList(ResponseModel):
    """One page of stored analyses, oldest first."""

    items: list[AnalysisSummary]
    total: int = Field(description="Number of analyses matching the filters (all pages).")
    limit: int = Field(description="Page size.")
    offset: int = Field(description="Analyses skipped.")


class AnalysisMeta(ResponseModel):
    """What an analysis endpoint adds to its result: where it is stored and whether it was cached."""

    analysis_id: int = Field(description="Id of the stored result (GET /api/v1/analyses/{id}).")
    cached: bool = Field(description="True when an identical earlier request's stored result was returned.")
    duration_ms: float = Field(description="Time the computation took when it first ran, ms.")
    engine_version: str = Field(description="Version of the engine that computed the result.")
    created_at: datetime = Field(description="When the result was computed (UTC).")
