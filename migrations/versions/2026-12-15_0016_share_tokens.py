"""Share links of design sessions become hashed tokens bound to one session (issue 15).

``api_tokens.session_id`` (nullable, foreign key to ``design_sessions``, cascade on
delete) marks a share link: scope ``read``, opening only that session. Every existing
``design_sessions.share_token`` is moved there as its SHA-256 (the link keeps working),
then the plain-text column is dropped. Downgrading restores the column empty: the raw
tokens are not stored anywhere, so existing share links are lost (their rows are deleted).

Revision ID: 0016_share_tokens
Revises: 0015_tokens
Create Date: 2026-12-15 08:45:00
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from datetime import UTC, datetime

import sqlalchemy as sa
from alembic import op

revision: str = "0016_share_tokens"
down_revision: str | None = "0015_tokens"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    conn = op.get_bind()
    rows = conn.execute(sa.text("SELECT id, share_token FROM design_sessions WHERE share_token IS NOT NULL")).all()
    # the column goes first: SQLite's batch mode re-creates design_sessions (DROP TABLE), which
    # with foreign keys on would cascade into api_tokens rows that already referenced it
    with op.batch_alter_table("design_sessions", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("uq_design_sessions_share_token"), type_="unique")
        batch_op.drop_column("share_token")
    with op.batch_alter_table("api_tokens", schema=None) as batch_op:
        batch_op.add_column(sa.Column("session_id", sa.Integer(), nullable=True))
        batch_op.create_index(batch_op.f("ix_api_tokens_session_id"), ["session_id"], unique=False)
        batch_op.create_foreign_key(batch_op.f("fk_api_tokens_session_id_design_sessions"), "design_sessions",
                                    ["session_id"], ["id"], ondelete="CASCADE")
    tokens = sa.table("api_tokens", sa.column("name", sa.String), sa.column("scope", sa.String),
                      sa.column("token_sha256", sa.String), sa.column("created_at", sa.DateTime(timezone=True)),
                      sa.column("session_id", sa.Integer))
    now = datetime.now(UTC)
    for session_id, token in rows:
        conn.execute(tokens.insert().values(
            name=f"share:session-{session_id}:migrated", scope="read", created_at=now, session_id=session_id,
            token_sha256=hashlib.sha256(token.encode("utf-8")).hexdigest()))


def downgrade() -> None:
    with op.batch_alter_table("design_sessions", schema=None) as batch_op:
        batch_op.add_column(sa.Column("share_token", sa.String(length=64), nullable=True))
        batch_op.create_unique_constraint(batch_op.f("uq_design_sessions_share_token"), ["share_token"])
    op.execute("DELETE FROM api_tokens WHERE session_id IS NOT NULL")
    with op.batch_alter_table("api_tokens", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("fk_api_tokens_session_id_design_sessions"), type_="foreignkey")
        batch_op.drop_index(batch_op.f("ix_api_tokens_session_id"))
        batch_op.drop_column("session_id")
