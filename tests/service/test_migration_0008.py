"""Migration 0008_road_events upgrades a database with batches and segments in it, events pool there, and it
downgrades leaving the rest as it was (SQLite, PostgreSQL)."""

from __future__ import annotations

import random

import sqlalchemy as sa
from sqlalchemy.orm import Session

from app import migrate
from app.db import make_engine
from app.events.service import EventWrites
from tests.service.test_event_store import RES, _trip

REVISION = "0008_road_events"
T0 = "2026-12-10 08:00:00"


def _check(url: str) -> None:
    migrate.upgrade(url, f"{REVISION}-1")
    engine = make_engine(url)
    with engine.begin() as conn:
        conn.execute(sa.text("INSERT INTO vehicle_models (id, name, body, created_at) VALUES ('m1', 'm', '{}', :t)"),
                     {"t": T0})
        conn.execute(sa.text("INSERT INTO vehicles (id, vehicle_model_id, label, created_at) "
                             "VALUES ('v1', 'm1', '', :t)"), {"t": T0})
        conn.execute(sa.text(
            "INSERT INTO batches (batch_id, vehicle_id, trip_id, seq, body_sha256, sample_rate_hz, n_samples, "
            "start_time, status, received_at, attempts) VALUES ('b0', 'v1', 't0', 0, :h, 500.0, 1, :s, 'done', :s, "
            "1)"), {"h": "0" * 64, "s": T0})
    engine.dispose()
    migrate.upgrade(url, REVISION)
    engine = make_engine(url)
    with Session(engine) as s:
        for k in range(3):
            writes = EventWrites(RES)
            _trip(writes, k, [300.0], gps_sd_m=1.0, rng=random.Random(k))
            writes.finish(s)
        s.commit()
        assert s.execute(sa.text("SELECT passes_detected, status FROM road_events")).all() == [(3, "active")]
        assert s.execute(sa.text("SELECT count(*) FROM batches")).scalar() == 1
    engine.dispose()
    migrate.downgrade(url, f"{REVISION}-1")
    engine = make_engine(url)
    with engine.connect() as conn:
        tables = set(sa.inspect(conn).get_table_names())
        batches = conn.execute(sa.text("SELECT batch_id, status FROM batches")).all()
    engine.dispose()
    assert not tables & {"road_events", "event_detections", "event_pass_spans"}
    assert [tuple(r) for r in batches] == [("b0", "done")]


def test_0008_with_data_on_sqlite(tmp_path):
    _check(f"sqlite:///{tmp_path / 'm8.db'}")


def test_0008_with_data_on_postgresql(pg_database):  # noqa: F811 - the fixture
    _check(pg_database)
