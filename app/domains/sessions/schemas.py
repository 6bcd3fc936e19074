"""Bodies of ``/api/v1/sessions``, ``/api/v1/shared-sessions`` and the rig design sweep."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.domains.validation import JSONObject, Name

#: Pages a session can restore (``state["page"]``).
PAGES = ("library", "model", "design", "diagnose", "synthesize")
Page = Literal["library", "model", "design", "diagnose", "synthesize"]


class SessionCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: Name = Field(description="A name for the workspace.")
    state: JSONObject = Field(description="The page's view as JSON: ``page`` (one of library, model, design, "
                              "diagnose, synthesize), the objects in view (``rig_id``, ``model_id``...), K_D, "
                              "requirement values, overlays, notes.")


class SessionUpdate(SessionCreate):
    """The whole new name and state (PUT replaces both)."""


class SessionCreated(BaseModel):
    id: int
    url: str = Field(description="The page that restores the session: /ui/sessions/{id}.")


class SessionRead(BaseModel):
    id: int
    name: str
    state: dict[str, Any]
    url: str
    shared: bool = Field(description="A read-only share link that is not revoked exists.")
    created_at: datetime
    updated_at: datetime


class SessionSummary(BaseModel):
    id: int
    name: str
    page: str | None
    url: str
    shared: bool
    created_at: datetime
    updated_at: datetime


class SessionList(BaseModel):
    items: list[SessionSummary]
    total: int
    limit: int
    offset: int


class ShareRead(BaseModel):
    """A share link as listed: never its token (only the token's SHA-256 is stored)."""

    id: int = Field(description="The link's id (revoke it with DELETE /api/v1/sessions/{id}/shares/{share_id}).")
    session_id: int
    name: str = Field(description="The link's name in the token list (share:session-{id}:...).")
    created_at: datetime
    last_used_at: datetime | None = Field(description="When the link last opened the session (to the minute).")
    revoked_at: datetime | None = Field(description="When it was revoked (null: it works).")


class ShareCreated(ShareRead):
    """A new share link: its token and page are in this answer only."""

    url: str = Field(description="The read-only page: /ui/shared/{token}.")
    token: str = Field(description="The link's token (hss_ and 256 random bits), shown once.")


class ShareList(BaseModel):
    items: list[ShareRead]
    total: int
    limit: int
    offset: int


class SharedSessionRead(BaseModel):
    """A session seen through its share link: no id, no write access."""

    name: str
    state: dict[str, Any]
    read_only: bool = True
    updated_at: datetime


class DesignSweepRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    kd_min: float | None = Field(default=None, ge=0, le=1e9, description="Lowest K_D, N s/m (default 2 % of the "
                                 "base K_D, as pd-optimum).")
    kd_max: float | None = Field(default=None, gt=0, le=1e9, description="Highest K_D, N s/m (default 5 x the "
                                 "base, extended while the damping maximum sits at the end, as pd-optimum).")
    points: int = Field(default=121, ge=3, le=401, description="Evenly spaced K_D; the base, optimal-damping and "
                        "b_max-optimal K_D are added.")
    output: Name = "y_t"
    input: Name = "w"
    radius_rad_s: float | None = Field(default=None, gt=0, le=1e9, description="Branches within this distance "
                                       "of the origin (default 4 x |tool pole|).")


class DesignSweepRead(BaseModel):
    model_config = ConfigDict(extra="allow")

    kd_Ns_per_m: list[float]
    kd_base: float
    kd_opt: float
    kd_for_max_b_max: float
    b_max: list[float]
    b_max_unit: str
    tool_zeta: list[float]
    branches: list[dict[str, Any]] = Field(description="[{label, real: [..], imag: [..]}] per K_D.")
    zeros: list[dict[str, float]]
    frf: dict[str, Any]
    lobes: dict[str, Any]
    analysis: dict[str, Any]


class DesignModelRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    kd_Ns_per_m: float = Field(ge=0, le=1e9, description="The derivative gain of the stored closed loop, N s/m.")
    name: Name | None = Field(default=None, description="Model name (default '<rig> v<version> K_D=<value>').")


class DesignModelRead(BaseModel):
    model_id: int
    name: str
    rig_id: int
    kd_Ns_per_m: float
    n_states: int
