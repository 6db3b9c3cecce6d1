"""segment_atoms and atom_links: pooling into order-free atoms, segments read as groups of them (issue 9)

Revision ID: 0007_segment_atoms
Revises: 0006_trip_state_records
Create Date: 2026-12-16

Before this revision a window joined a stored segment found by matching (mean heading, axis), so the
layout depended on the order of the uploads. From it, pooling adds to ``segment_atoms``, keyed by a pure
function of each window (``app.segments.key``), and ``segments`` / ``segment_links`` are the read model:
groups of atoms (``app.segments.layout``).

Upgrade: every stored segment becomes an atom of the same id, the root of its own group (its
``segments`` row is then already its group's row, unchanged); its links are copied into ``atom_links``.
``segment_passes`` and ``segment_vehicles`` keep their rows, their ``segment_id`` now naming the atom
(the same id). The trips that passed a former segment are not known (``trips_bitmap`` NULL), so a former
segment joins only an atom of its own cell.

Downgrade: drops the atoms and their links; ``segments``, ``segment_links`` and the passes stay as the
read model left them.
"""
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0007_segment_atoms"
down_revision: str | None = "0006_trip_state_records"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

POOLED = ["cell", "heading_deg", "heading_x", "heading_y", "lat", "lon", "lat_sum", "lon_sum", "n_windows",
          "length_m", "psd_wsum", "psd_w", "iri_wsum", "iri_w", "log_gd_sum", "log_gd_sq_sum", "passes", "vehicles",
          "iso_class", "gd_n0_m3", "waviness", "iri_m_per_km", "n_min_cycles_per_m", "n_max_cycles_per_m",
          "confidence", "updated_at"]


def upgrade() -> None:
    op.create_table(
        "segment_atoms",
        sa.Column("atom_id", sa.String(length=64), nullable=False),
        sa.Column("parent_id", sa.String(length=64), nullable=True),
        sa.Column("segment_id", sa.String(length=64), nullable=False),
        sa.Column("trips_bitmap", sa.LargeBinary(), nullable=True),
        sa.Column("cell", sa.String(length=20), nullable=False),
        sa.Column("heading_deg", sa.Float(), nullable=False),
        sa.Column("heading_x", sa.Float(), nullable=False),
        sa.Column("heading_y", sa.Float(), nullable=False),
        sa.Column("lat", sa.Float(), nullable=False),
        sa.Column("lon", sa.Float(), nullable=False),
        sa.Column("lat_sum", sa.Float(), nullable=False),
        sa.Column("lon_sum", sa.Float(), nullable=False),
        sa.Column("n_windows", sa.Integer(), nullable=False),
        sa.Column("length_m", sa.Float(), nullable=False),
        sa.Column("psd_wsum", sa.JSON(), nullable=False),
        sa.Column("psd_w", sa.JSON(), nullable=False),
        sa.Column("iri_wsum", sa.Float(), nullable=False),
        sa.Column("iri_w", sa.Float(), nullable=False),
        sa.Column("log_gd_sum", sa.Float(), nullable=False),
        sa.Column("log_gd_sq_sum", sa.Float(), nullable=False),
        sa.Column("passes", sa.Integer(), nullable=False),
        sa.Column("vehicles", sa.Integer(), nullable=False),
        sa.Column("iso_class", sa.String(length=1), nullable=True),
        sa.Column("gd_n0_m3", sa.Float(), nullable=True),
        sa.Column("waviness", sa.Float(), nullable=True),
        sa.Column("iri_m_per_km", sa.Float(), nullable=True),
        sa.Column("n_min_cycles_per_m", sa.Float(), nullable=True),
        sa.Column("n_max_cycles_per_m", sa.Float(), nullable=True),
        sa.Column("confidence", sa.Float(), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("atom_id", name=op.f("pk_segment_atoms")),
    )
    with op.batch_alter_table("segment_atoms", schema=None) as batch_op:
        for col in ("cell", "iso_class", "lat", "lon", "updated_at", "segment_id"):
            batch_op.create_index(batch_op.f(f"ix_segment_atoms_{col}"), [col], unique=False)
    op.create_table(
        "atom_links",
        sa.Column("from_atom_id", sa.String(length=64), nullable=False),
        sa.Column("to_atom_id", sa.String(length=64), nullable=False),
        sa.Column("count", sa.Integer(), nullable=False),
        sa.PrimaryKeyConstraint("from_atom_id", "to_atom_id", name=op.f("pk_atom_links")),
    )
    with op.batch_alter_table("atom_links", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_atom_links_to_atom_id"), ["to_atom_id"], unique=False)
    cols = ", ".join(POOLED)
    op.execute(f"INSERT INTO segment_atoms (atom_id, parent_id, segment_id, trips_bitmap, {cols}) "
               f"SELECT segment_id, NULL, segment_id, NULL, {cols} FROM segments")
    op.execute("INSERT INTO atom_links (from_atom_id, to_atom_id, count) "
               "SELECT from_segment_id, to_segment_id, count FROM segment_links")
    for table in ("segment_passes", "segment_vehicles"):
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.drop_constraint(f"fk_{table}_segment_id_segments", type_="foreignkey")
            batch_op.create_foreign_key(batch_op.f(f"fk_{table}_segment_id_segment_atoms"), "segment_atoms",
                                        ["segment_id"], ["atom_id"])


def downgrade() -> None:
    for table in ("segment_passes", "segment_vehicles"):
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.drop_constraint(f"fk_{table}_segment_id_segment_atoms", type_="foreignkey")
        # a pass of an atom that is no segment's root has no segments row to refer to: it goes
        op.execute(f"DELETE FROM {table} WHERE segment_id NOT IN (SELECT segment_id FROM segments)")
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.create_foreign_key(batch_op.f(f"fk_{table}_segment_id_segments"), "segments",
                                        ["segment_id"], ["segment_id"])
    op.drop_table("atom_links")
    op.drop_table("segment_atoms")
