"""SQL for design sessions."""

from __future__ import annotations

from sqlalchemy.orm import Session

from app.db.tables import DesignSession
from app.domains.kit.repository import Repository, contains_ci

#: Design sessions (the toolkit's get or 404, add, pages, delete).
SESSIONS: Repository[DesignSession] = Repository(DesignSession, "session")

get = SESSIONS.get
add = SESSIONS.add
delete = SESSIONS.delete


def list_page(session: Session, *, name_contains: str | None, limit: int, offset: int,
              ) -> tuple[list[DesignSession], int]:
    """One page of sessions, oldest first, and the total count."""
    conds = [contains_ci(DesignSession.name, name_contains)] if name_contains else []
    return SESSIONS.page(session, conds, limit=limit, offset=offset)
