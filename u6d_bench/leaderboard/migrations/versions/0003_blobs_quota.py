"""Blob locks (delete-safe file store), per-split quota, the quota log, web sessions.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-18
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "blobs",
        sa.Column("sha256", sa.String(64), primary_key=True),
        sa.Column("touched_at", sa.Float(), nullable=False),
    )
    op.create_table(
        "quota_log",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column(
            "team_id", sa.Integer(), sa.ForeignKey("teams.id", ondelete="CASCADE"), nullable=False
        ),
        sa.Column(
            "split_id", sa.Integer(), sa.ForeignKey("splits.id", ondelete="CASCADE"),
            nullable=False,
        ),
        sa.Column("created_at", sa.Float(), nullable=False),
    )
    op.create_index("ix_quota_log_team_split", "quota_log", ["team_id", "split_id", "created_at"])
    op.create_table(
        "web_sessions",
        sa.Column("id", sa.String(64), primary_key=True),
        sa.Column(
            "token_id", sa.Integer(), sa.ForeignKey("api_tokens.id", ondelete="CASCADE"),
            nullable=False,
        ),
        sa.Column("created_at", sa.Float(), nullable=False),
    )
    op.create_index("ix_web_sessions_token_id", "web_sessions", ["token_id"])
    with op.batch_alter_table("submissions") as batch:
        batch.add_column(sa.Column("rows_sha256", sa.String(64), nullable=False,
                                   server_default=""))
        batch.create_index("ix_submissions_rows", ["team_id", "split_id", "rows_sha256"])
    with op.batch_alter_table("splits") as batch:
        batch.add_column(sa.Column("gt_hidden", sa.Boolean(), nullable=False,
                                   server_default=sa.true()))
        batch.add_column(sa.Column("quota_per_day", sa.Integer(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("splits") as batch:
        batch.drop_column("quota_per_day")
        batch.drop_column("gt_hidden")
    with op.batch_alter_table("submissions") as batch:
        batch.drop_index("ix_submissions_rows")
        batch.drop_column("rows_sha256")
    op.drop_index("ix_web_sessions_token_id", table_name="web_sessions")
    op.drop_table("web_sessions")
    op.drop_index("ix_quota_log_team_split", table_name="quota_log")
    op.drop_table("quota_log")
    op.drop_table("blobs")
