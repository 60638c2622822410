"""Per-split ranking metric (IADD AUC, BOP19 AR, BOP24 AP...) and the BOP headline scores.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-18
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("splits") as batch:
        batch.add_column(sa.Column("rank_by", sa.String(20), nullable=False,
                                   server_default="iadd"))
    with op.batch_alter_table("submissions") as batch:
        batch.add_column(sa.Column("bop19_ar", sa.Float(), nullable=True))
        batch.add_column(sa.Column("bop24_ap", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("submissions") as batch:
        batch.drop_column("bop24_ap")
        batch.drop_column("bop19_ar")
    with op.batch_alter_table("splits") as batch:
        batch.drop_column("rank_by")
