"""Migration 0005_batch_attempts upgrades a database with batches in it and downgrades (SQLite, PostgreSQL)."""

from __future__ import annotations

import sqlalchemy as sa

from app import migrate
from app.db import make_engine
from tests.factories.service import insert_vehicle_rows

REVISION = "0005_batch_attempts"


def _check(url: str) -> None:
    migrate.upgrade(url, f"{REVISION}-1")  # what comes before it, whichever revision that is
    engine = make_engine(url)
    with engine.begin() as conn:
        insert_vehicle_rows(conn)
        for i, status in enumerate(("queued", "failed", "done")):
            conn.execute(sa.text(
                "INSERT INTO batches (batch_id, vehicle_id, trip_id, seq, body_sha256, sample_rate_hz, n_samples, "
                "start_time, status, error, received_at, attempts) VALUES (:i, 'v1', 't', :s, :h, 200.0, 300, "
                "'2026-12-13 10:00:00', :st, :e, '2026-12-13 10:00:00', :a)"),
                {"i": f"b{i}", "s": i, "h": "0" * 64, "st": status, "e": "boom" if status == "failed" else None,
                 "a": i + 1})
            conn.execute(sa.text("INSERT INTO batch_bodies (batch_id, body) VALUES (:i, :b)"),
                         {"i": f"b{i}", "b": b"RAB1body"})
    engine.dispose()
    migrate.upgrade(url, REVISION)
    engine = make_engine(url)
    with engine.connect() as conn:
        rows = conn.execute(sa.text("SELECT batch_id, status, error, attempts, next_attempt_at, last_error "
                                    "FROM batches ORDER BY batch_id")).all()
    engine.dispose()
    assert [tuple(r) for r in rows] == [("b0", "queued", None, 1, None, None), ("b1", "failed", "boom", 2, None, None),
                                        ("b2", "done", None, 3, None, None)]
    engine = make_engine(url)
    with engine.begin() as conn:
        conn.execute(sa.text("UPDATE batches SET next_attempt_at = '2026-12-13 11:00:00', last_error = 'slow' "
                             "WHERE batch_id = 'b0'"))
    engine.dispose()
    migrate.downgrade(url, f"{REVISION}-1")
    engine = make_engine(url)
    with engine.connect() as conn:
        cols = {c["name"] for c in sa.inspect(conn).get_columns("batches")}
        rows = conn.execute(sa.text("SELECT batch_id, status, attempts FROM batches ORDER BY batch_id")).all()
        bodies = conn.execute(sa.text("SELECT count(*) FROM batch_bodies")).scalar()
    engine.dispose()
    assert "next_attempt_at" not in cols and "last_error" not in cols
    assert [tuple(r) for r in rows] == [("b0", "queued", 1), ("b1", "failed", 2), ("b2", "done", 3)]
    assert bodies == 3  # the table rebuild of the downgrade (SQLite) cascaded nothing


def test_0005_with_data_on_sqlite(tmp_path):
    _check(f"sqlite:///{tmp_path / 'm5.db'}")


def test_0005_with_data_on_postgresql(pg_database):
    _check(pg_database)
