"""Bodies of ``/api/v1/tokens``: scoped API tokens (the token itself only in the create answer)."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from app.domains.validation import Text

Scope = Literal["read", "write", "admin"]


class TokenCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: Text = Field(min_length=1, max_length=100, description="A unique name (e.g. ci).")
    scope: Scope = Field(description="read (GET), write (also POST/PUT/PATCH/DELETE) or admin (also tokens).")


class TokenRead(BaseModel):
    """A stored token as listed: never the token (only its SHA-256 is stored)."""

    id: int
    name: str
    scope: str = Field(description="read, write or admin.")
    session_id: int | None = Field(description="Set for a share link: the design session it opens (read only).")
    created_at: datetime
    last_used_at: datetime | None = Field(description="When it last authenticated a request (to the minute).")
    revoked_at: datetime | None = Field(description="When it was revoked (null: it works).")


class TokenCreated(TokenRead):
    """A new token: ``token`` is in this answer only."""

    token: str = Field(description="The bearer token (hst_ and 256 random bits), shown once.")


class TokenList(BaseModel):
    items: list[TokenRead]
    total: int
    limit: int
    offset: int
