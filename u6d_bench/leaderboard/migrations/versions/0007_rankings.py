"""Stored rankings: each scored submission's place, ranks, tie marks, interval and mean
per sort of its split, computed once per change instead of on every page view (issue 23,
H6 and M6); ``splits.ranked_at`` says when (None: compute it at the next view).

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-25
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("splits") as batch:
        batch.add_column(sa.Column("ranked_at", sa.Float(), nullable=True))
    op.create_table(
        "rankings",
        sa.Column("split_id", sa.Integer(), sa.ForeignKey("splits.id", ondelete="CASCADE"),
                  primary_key=True),
        sa.Column("sort", sa.String(40), primary_key=True),
        sa.Column("submission_id", sa.Integer(),
                  sa.ForeignKey("submissions.id", ondelete="CASCADE"), primary_key=True),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("has_value", sa.Boolean(), nullable=False),
        sa.Column("value", sa.Float(), nullable=True),
        sa.Column("rank_all", sa.Integer(), nullable=True),
        sa.Column("rank_method", sa.Integer(), nullable=True),
        sa.Column("tie_all", sa.Boolean(), nullable=False),
        sa.Column("tie_method", sa.Boolean(), nullable=False),
        sa.Column("ci_low", sa.Float(), nullable=True),
        sa.Column("ci_high", sa.Float(), nullable=True),
        sa.Column("mean", sa.Float(), nullable=True),
        sa.Column("time_s", sa.Float(), nullable=True),
    )
    op.create_index("ix_rankings_order", "rankings", ["split_id", "sort", "position"])
    op.create_index("ix_rankings_submission_id", "rankings", ["submission_id"])


def downgrade() -> None:
    op.drop_index("ix_rankings_submission_id", table_name="rankings")
    op.drop_index("ix_rankings_order", table_name="rankings")
    op.drop_table("rankings")
    with op.batch_alter_table("splits") as batch:
        batch.drop_column("ranked_at")
