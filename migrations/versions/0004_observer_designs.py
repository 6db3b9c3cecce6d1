"""observer designs stored per vehicle model and axle (observer_designs)

Revision ID: 0004_observer_designs
Revises: 0003
Create Date: 2026-12-16

The H-infinity design of each axle is synthesised when a model is registered and kept here
(``estimator.observer.ObserverDesign.to_dict``), so that workers only discretise it. Models
registered before this revision get no row here: no synthesis runs inside the migration; the
first worker that needs a design synthesises and stores it (``app.vehicles.designs``).
"""
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004_observer_designs"
down_revision: str | None = "0003"  # the revision id of 0003_packed_bodies.py
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "observer_designs",
        sa.Column("vehicle_model_id", sa.String(length=36), nullable=False),
        sa.Column("axle", sa.String(length=8), nullable=False),
        sa.Column("kind", sa.String(length=16), nullable=False),
        sa.Column("format_version", sa.Integer(), nullable=False),
        sa.Column("car_key", sa.String(length=64), nullable=False),
        sa.Column("weights_key", sa.String(length=64), nullable=False),
        sa.Column("gamma", sa.Float(), nullable=True),
        sa.Column("design", sa.JSON(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["vehicle_model_id"], ["vehicle_models.id"], ondelete="CASCADE",
                                name=op.f("fk_observer_designs_vehicle_model_id_vehicle_models")),
        sa.PrimaryKeyConstraint("vehicle_model_id", "axle", "kind", name=op.f("pk_observer_designs")),
    )


def downgrade() -> None:
    op.drop_table("observer_designs")
