"""batch bodies apart from the status row

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13

The status row of a batch is updated several times while it is processed, and SQLite
rewrites a whole record on update: with the body inside, every status change rewrote it.
"""
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "batch_bodies",
        sa.Column("batch_id", sa.String(length=36), nullable=False),
        sa.Column("body_gz", sa.LargeBinary(), nullable=False),
        sa.ForeignKeyConstraint(["batch_id"], ["batches.batch_id"], name=op.f("fk_batch_bodies_batch_id_batches"),
                                ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("batch_id", name=op.f("pk_batch_bodies")),
    )
    op.execute("INSERT INTO batch_bodies (batch_id, body_gz) SELECT batch_id, body_gz FROM batches")
    with op.batch_alter_table("batches", schema=None) as batch_op:
        batch_op.drop_column("body_gz")


def downgrade() -> None:
    with op.batch_alter_table("batches", schema=None) as batch_op:
        batch_op.add_column(sa.Column("body_gz", sa.LargeBinary(), nullable=True))
    op.execute("UPDATE batches SET body_gz = (SELECT b.body_gz FROM batch_bodies b "
               "WHERE b.batch_id = batches.batch_id)")
    with op.batch_alter_table("batches", schema=None) as batch_op:
        batch_op.alter_column("body_gz", existing_type=sa.LargeBinary(), nullable=False)
    op.drop_table("batch_bodies")
