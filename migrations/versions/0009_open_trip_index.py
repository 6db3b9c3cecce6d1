"""an index of the open trips by age, for the sweep that closes idle trips (issue 11)

Revision ID: 0009_open_trip_index
Revises: 0008_road_events
Create Date: 2026-12-25

A trip has no last chunk on the wire, so the detector never decides the road events of its last ~80 m. The
sweep closes a trip whose state has not changed for ``ROADAHEAD_TRIP_CLOSE_S`` (``app.batches.trip_close``):
it looks for ``trip_states`` rows with a state, oldest first. This partial index holds just those rows; a
closed trip's row (its state dropped) leaves it. Nothing else changes: the rows stored stay as they are. After
the upgrade every stored trip is open and idle: the sweep closes them oldest first, at most 20 trips and about
a second of work a sweep.
"""
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0009_open_trip_index"
down_revision: str | None = "0008_road_events"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_index("ix_trip_states_open_updated_at", "trip_states", ["updated_at"], unique=False,
                    sqlite_where=sa.text("state IS NOT NULL"), postgresql_where=sa.text("state IS NOT NULL"))


def downgrade() -> None:
    op.drop_index("ix_trip_states_open_updated_at", table_name="trip_states")
