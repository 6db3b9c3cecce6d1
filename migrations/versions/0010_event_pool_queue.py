"""event_pool_queue: cells whose road-event rows are stored and not pooled yet (issue 11)

Revision ID: 0010_event_pool_queue
Revises: 0009_open_trip_index
Create Date: 2026-12-25

A chunk's commit now stores its detections and pass spans and queues their cells; the worker pools the queue
after the commit, or with a later commit's while a backlog is worked off (``app.batches.event_queue``). Before
this revision every commit pooled its own cells, so the rows already stored are pooled: the queue starts
empty, and nothing else changes. Downgrade drops the table: cells still queued then are pooled when the next
commit near them is (stop the workers and let the sweep empty the queue first).
"""
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0010_event_pool_queue"
down_revision: str | None = "0009_open_trip_index"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "event_pool_queue",
        sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column("cell", sa.String(20), nullable=False),
        sa.Column("queued_at", sa.DateTime(timezone=True), nullable=False),
    )
    op.create_index("ix_event_pool_queue_queued_at", "event_pool_queue", ["queued_at"])


def downgrade() -> None:
    op.drop_index("ix_event_pool_queue_queued_at", table_name="event_pool_queue")
    op.drop_table("event_pool_queue")
