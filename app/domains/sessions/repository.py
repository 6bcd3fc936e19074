"""SQL for design sessions."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.db.tables import DesignSession


def get(session: Session, session_id: int) -> DesignSession | None:
    return session.get(DesignSession, session_id)


def by_token(session: Session, token: str) -> DesignSession | None:
    return session.scalars(select(DesignSession).where(DesignSession.share_token == token)).first()


def add(session: Session, row: DesignSession) -> DesignSession:
    session.add(row)
    session.flush()
    return row


def delete(session: Session, row: DesignSession) -> None:
    session.delete(row)
    session.flush()


def list_page(session: Session, *, name_contains: str | None, limit: int, offset: int,
              ) -> tuple[list[DesignSession], int]:
    q = select(DesignSession)
    if name_contains:
        q = q.where(func.lower(DesignSession.name).contains(name_contains.lower(), autoescape=True))
    total = int(session.scalar(select(func.count()).select_from(q.subquery())) or 0)
    rows = session.scalars(q.order_by(DesignSession.id).limit(limit).offset(offset)).all()
    return list(rows), total
