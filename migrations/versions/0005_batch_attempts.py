"""batches.next_attempt_at and batches.last_error: transient failures retried with backoff

Revision ID: 0005_batch_attempts
Revises: 0004_observer_designs
Create Date: 2026-12-16

A batch whose processing failed transiently (a timeout, a lost database connection, a worker
lost mid-batch) goes back to ``queued`` with ``next_attempt_at``: it is not claimed before then.
``last_error`` keeps the newest failure's message (``error`` stays the final one of a failed batch).
Both are nullable: the rows already stored need no value.
"""
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005_batch_attempts"
down_revision: str | None = "0004_observer_designs"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("batches", schema=None) as batch_op:
        batch_op.add_column(sa.Column("next_attempt_at", sa.DateTime(timezone=True), nullable=True))
        batch_op.add_column(sa.Column("last_error", sa.Text(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("batches", schema=None) as batch_op:
        batch_op.drop_column("last_error")
        batch_op.drop_column("next_attempt_at")
