"""batch bodies as packed float64 columns (batch_bodies.body_gz becomes body); batches.claimed_by

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-14

From this revision a batch is stored as its validated arrays (``app.batches.arrays``:
``RAB1`` header and float64 columns) instead of the gzipped JSON; rows stored before it keep
their gzip JSON in the same column, told apart by their first bytes (``\\x1f\\x8b``). The
downgrade turns packed bodies back into gzip JSON of the v1 contract, so the older code can
read every row (a self-contained decoder: migrations do not import the application).

``batches.claimed_by``: the worker (host:pid, or ``ROADAHEAD_WORKER_NAME``) holding a batch, or that
processed it last.
"""
import gzip
import json
import struct
from array import array
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("batches", schema=None) as batch_op:
        batch_op.add_column(sa.Column("claimed_by", sa.String(length=100), nullable=True))
    with op.batch_alter_table("batch_bodies", schema=None) as batch_op:
        batch_op.alter_column("body_gz", new_column_name="body", existing_type=sa.LargeBinary(),
                              existing_nullable=False)


def _packed_to_json(blob: bytes) -> bytes:
    (n_header,) = struct.unpack_from("<I", blob, 4)
    head = json.loads(blob[8:8 + n_header])
    offset, doc = 8 + n_header, {k: head[k] for k in ("batch_id", "trip_id", "seq", "start_time", "sample_rate_hz")}
    doc["start_time"] = doc["start_time"].replace("+00:00", "Z")
    doc["corners"], doc["gps"] = {}, {}
    for name, n in head["columns"]:
        values = array("d")
        values.frombytes(blob[offset:offset + 8 * n])  # little-endian on every platform this runs on
        offset += 8 * n
        group, key = name.split(".", 1)
        (doc["gps"] if group == "gps" else doc["corners"].setdefault(group, {}))[key] = values.tolist()
    return gzip.compress(json.dumps(doc).encode(), compresslevel=6)


def downgrade() -> None:
    conn = op.get_bind()
    rows = conn.execute(sa.text("SELECT batch_id, body FROM batch_bodies")).fetchall()
    for batch_id, body in rows:
        if bytes(body[:4]) == b"RAB1":
            conn.execute(sa.text("UPDATE batch_bodies SET body = :b WHERE batch_id = :i"),
                         {"b": _packed_to_json(bytes(body)), "i": batch_id})
    with op.batch_alter_table("batch_bodies", schema=None) as batch_op:
        batch_op.alter_column("body", new_column_name="body_gz", existing_type=sa.LargeBinary(),
                              existing_nullable=False)
    with op.batch_alter_table("batches", schema=None) as batch_op:
        batch_op.drop_column("claimed_by")
