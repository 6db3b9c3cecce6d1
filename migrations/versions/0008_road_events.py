"""road_events, event_detections, event_pass_spans: road events pooled across passes (issue 11)

Revision ID: 0008_road_events
Revises: 0007_segment_atoms
Create Date: 2027-01-10

New tables only: the rows already stored are untouched, and the passes stored before this revision have no
spans (they were not recorded), so they count for no event's ``passes_over``. Downgrade drops the three tables.
"""
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0008_road_events"
down_revision: str | None = "0007_segment_atoms"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "road_events",
        sa.Column("event_id", sa.String(32), primary_key=True),
        sa.Column("atom_id", sa.String(64), nullable=False),
        sa.Column("cell", sa.String(20), nullable=False),
        sa.Column("kind", sa.String(16), nullable=False),
        sa.Column("status", sa.String(8), nullable=False),
        sa.Column("lat", sa.Float(), nullable=False),
        sa.Column("lon", sa.Float(), nullable=False),
        sa.Column("heading_deg", sa.Float(), nullable=False),
        sa.Column("amplitude_m", sa.Float(), nullable=False),
        sa.Column("length_m", sa.Float(), nullable=False),
        sa.Column("confidence", sa.Float(), nullable=False),
        sa.Column("offset_spread_m", sa.Float(), nullable=False),
        sa.Column("passes_detected", sa.Integer(), nullable=False),
        sa.Column("passes_over", sa.Integer(), nullable=False),
        sa.Column("vehicles", sa.Integer(), nullable=False),
        sa.Column("first_seen", sa.DateTime(timezone=True), nullable=False),
        sa.Column("last_seen", sa.DateTime(timezone=True), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
    )
    op.create_index("ix_road_events_atom_id", "road_events", ["atom_id"])
    op.create_index("ix_road_events_cell", "road_events", ["cell"])
    op.create_index("ix_road_events_updated_at", "road_events", ["updated_at"])
    op.create_index("ix_road_events_status_lat_lon", "road_events", ["status", "lat", "lon"])
    op.create_table(
        "event_detections",
        sa.Column("detection_id", sa.String(64), primary_key=True),
        sa.Column("event_id", sa.String(32), nullable=True),
        sa.Column("batch_id", sa.String(36), nullable=False),
        sa.Column("vehicle_id", sa.String(36), nullable=False),
        sa.Column("pass_id", sa.String(32), nullable=False),
        sa.Column("corner", sa.String(2), nullable=False),
        sa.Column("cell", sa.String(20), nullable=False),
        sa.Column("lat", sa.Float(), nullable=False),
        sa.Column("lon", sa.Float(), nullable=False),
        sa.Column("heading_deg", sa.Float(), nullable=False),
        sa.Column("distance_m", sa.Float(), nullable=False),
        sa.Column("detected_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("kind", sa.String(16), nullable=False),
        sa.Column("amplitude_m", sa.Float(), nullable=False),
        sa.Column("length_m", sa.Float(), nullable=False),
        sa.Column("speed_mps", sa.Float(), nullable=False),
        sa.Column("score", sa.Float(), nullable=False),
    )
    op.create_index("ix_event_detections_batch_id", "event_detections", ["batch_id"])
    op.create_index("ix_event_detections_cell", "event_detections", ["cell"])
    op.create_index("ix_event_detections_event_time", "event_detections", ["event_id", "detected_at"])
    op.create_table(
        "event_pass_spans",
        sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column("batch_id", sa.String(36), nullable=False),
        sa.Column("pass_id", sa.String(32), nullable=False),
        sa.Column("vehicle_id", sa.String(36), nullable=False),
        sa.Column("cell", sa.String(20), nullable=False),
        sa.Column("heading_deg", sa.Float(), nullable=False),
        sa.Column("start_lat", sa.Float(), nullable=False),
        sa.Column("start_lon", sa.Float(), nullable=False),
        sa.Column("end_lat", sa.Float(), nullable=False),
        sa.Column("end_lon", sa.Float(), nullable=False),
        sa.Column("passed_at", sa.DateTime(timezone=True), nullable=False),
    )
    op.create_index("ix_event_pass_spans_batch_id", "event_pass_spans", ["batch_id"])
    op.create_index("ix_event_pass_spans_cell", "event_pass_spans", ["cell"])


def downgrade() -> None:
    op.drop_table("event_pass_spans")
    op.drop_table("event_detections")
    op.drop_table("road_events")
