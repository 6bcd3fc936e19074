"""Design sessions: named browser workspaces with a read-only share token (issue 11).

Revision ID: 0011_sessions
Revises: 0001
Create Date: 2026-12-15 06:00:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision: str = "0011_sessions"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "design_sessions",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("state", sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), "postgresql"),
                  nullable=False),
        sa.Column("share_token", sa.String(length=64), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_design_sessions")),
        sa.UniqueConstraint("share_token", name=op.f("uq_design_sessions_share_token")),
        sqlite_autoincrement=True,
    )
    with op.batch_alter_table("design_sessions", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_design_sessions_name"), ["name"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("design_sessions", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_design_sessions_name"))
    op.drop_table("design_sessions")
