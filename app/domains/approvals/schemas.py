"""Request and answer bodies of ``/api/v1/approvals``."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.domains.validation import MAX_ID, JSONObject

#: The outline of a policy for the OpenAPI document (app.engine.approval.policy.parse_policy checks the rest:
#: each check's kind and limits, the subject's keys).
POLICY_SCHEMA: dict[str, Any] = {
    "required": ["name", "check"],
    "additionalProperties": False,
    "properties": {
        "name": {"type": "string", "minLength": 1, "maxLength": 200},
        "subject": {"type": "object"},
        "check": {"type": "array", "minItems": 1, "maxItems": 50,
                  "items": {"type": "object", "required": ["kind"], "properties": {"kind": {"type": "string"}}}},
    },
}


class ApprovalCreate(BaseModel):
    """Run a policy on stored objects and store the verdict."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{
        "model_id": 3, "policy": {"name": "stable", "check": [{"kind": "stable"}]}}]})

    policy: JSONObject = Field(description="The policy TOML as JSON: name, [[check]] list, optional [subject] "
                               "with ids and measurement_units (docs/approval.md).", json_schema_extra=POLICY_SCHEMA)
    model_id: int = Field(ge=1, le=MAX_ID, description="The model to judge.")
    measurement_id: int | None = Field(default=None, ge=1, le=MAX_ID, description="For fit and diagnosis checks.")
    controller_id: int | None = Field(default=None, ge=1, le=MAX_ID, description="For the controller check.")
    baseline_model_id: int | None = Field(default=None, ge=1, le=MAX_ID, description="For the baseline check.")


class CheckRead(BaseModel):
    """One check's outcome."""

    kind: str
    name: str = Field(description="check[k] <kind>, or the check's own name.")
    passed: bool
    value: Any = Field(description="What was measured (number, list of effect kinds, or an object of figures).")
    limit: Any = Field(description="The policy's limit(s).")
    unit: str | None = Field(description='Unit of value and limit ("1" dimensionless).')
    detail: str = Field(description="How it was computed and why it passed or failed.")
    evidence: dict[str, Any] = Field(default_factory=dict, description="Figures behind the detail (worst channel, effects).")


class ApprovalRead(BaseModel):
    """A stored approval (never edited)."""

    id: int
    verdict: Literal["approved", "rejected"]
    policy: str = Field(description="The policy's name.")
    policy_sha256: str = Field(description="SHA-256 of the policy's rules (canonical JSON without [subject]).")
    checks: list[CheckRead]
    subject: dict[str, Any]
    engine_version: str
    model_id: int
    measurement_id: int | None
    controller_id: int | None
    baseline_model_id: int | None
    duration_ms: float
    created_at: datetime
    policy_document: dict[str, Any] = Field(description="The policy as submitted.")


class ApprovalSummary(BaseModel):
    """An approval in a model's history."""

    id: int
    verdict: Literal["approved", "rejected"]
    policy: str
    policy_sha256: str
    passed: int = Field(description="Checks passed.")
    total: int = Field(description="Checks run.")
    engine_version: str
    created_at: datetime


class ApprovalList(BaseModel):
    items: list[ApprovalSummary] = Field(description="Newest first.")
    total: int
    limit: int
    offset: int
