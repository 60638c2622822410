"""The 2D task (issue 26 §5): a split ranked by ``segm`` or ``bbox`` takes BOP COCO result
uploads; ``submissions.coco_ap`` holds their COCO AP (percent), which ranks them.

Revision ID: 0010
Revises: 0007 (the lead re-chains it after 0008 and 0009 at merge)
Create Date: 2026-12-25
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0010"
down_revision = "0007"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("submissions") as batch:
        batch.add_column(sa.Column("coco_ap", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("submissions") as batch:
        batch.drop_column("coco_ap")
