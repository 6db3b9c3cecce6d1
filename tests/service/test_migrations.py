"""Alembic owns the schema: the migrations go up and down on SQLite and PostgreSQL, and match the models."""


import numpy as np
import sqlalchemy as sa
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext

from app import migrate
from app.db import make_engine
from app.models import Base
from tests.factories.service import insert_vehicle_rows


def _check_roundtrip(url: str) -> None:
    migrate.upgrade(url)
    engine = make_engine(url)
    try:
        assert migrate.current_revision(engine) == migrate.head_revision()
        with engine.connect() as conn:
            diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
        assert diff == [], diff  # the migrations build exactly the models' schema
        assert {"batches", "segments", "tokens", "vehicles"} <= set(sa.inspect(engine).get_table_names())
    finally:
        engine.dispose()
    migrate.downgrade(url, "base")
    engine = make_engine(url)
    try:
        assert set(sa.inspect(engine).get_table_names()) <= {"alembic_version"}
    finally:
        engine.dispose()


def test_sqlite_up_and_down(tmp_path):
    _check_roundtrip(f"sqlite:///{tmp_path / 'm.db'}")


def test_postgresql_up_and_down(pg_database):
    _check_roundtrip(pg_database)


def test_0002_moves_stored_bodies_and_back(tmp_path):
    """Batches stored before 0002 keep their bodies through the upgrade and the downgrade.

    (With SQLite's foreign keys on during the table rebuild, the downgrade's drop of ``batches``
    would cascade; ``migrations/env.py`` turns them off for migrations.)
    """
    url = f"sqlite:///{tmp_path / 'data.db'}"
    migrate.upgrade(url, "0001")
    engine = make_engine(url)
    row = {"batch_id": "b1", "vehicle_id": "v1", "trip_id": "t", "seq": 0, "body_sha256": "0" * 64,
           "body_gz": b"\x1f\x8bbody", "sample_rate_hz": 500.0, "n_samples": 5000,
           "start_time": "2026-12-13 10:00:00", "status": "queued", "received_at": "2026-12-13 10:00:00",
           "attempts": 0}
    with engine.begin() as conn:
        insert_vehicle_rows(conn)
        conn.execute(sa.text(f"INSERT INTO batches ({', '.join(row)}) VALUES ({', '.join(':' + k for k in row)})"), row)
    engine.dispose()
    migrate.upgrade(url, "0002")
    engine = make_engine(url)
    with engine.connect() as conn:
        assert conn.execute(sa.text("SELECT body_gz FROM batch_bodies WHERE batch_id='b1'")).scalar() == b"\x1f\x8bbody"
    engine.dispose()
    migrate.downgrade(url, "0001")
    engine = make_engine(url)
    with engine.connect() as conn:
        assert conn.execute(sa.text("SELECT body_gz FROM batches WHERE batch_id='b1'")).scalar() == b"\x1f\x8bbody"
    engine.dispose()


def test_0003_keeps_gzip_bodies_readable_and_downgrades_packed_ones_to_gzip_json(tmp_path):
    """A body stored before 0003 (gzip JSON) is still processed after it; a packed one comes back as v1 JSON."""
    import gzip
    import json

    from app.batches.arrays import pack
    from app.batches.service import load_parsed
    from app.contract.validation import parse_rfc3339, validate_batch
    from estimator.vehicle import THESIS_QUARTER_CAR
    from roadahead_sim.drive import simulate_drive
    from roadahead_sim.roads import iso8608_road
    from roadahead_sim.writer import to_batches

    road = iso8608_road("C", length_m=300.0, rng=np.random.default_rng(1))
    drive = simulate_drive(THESIS_QUARTER_CAR, road, speed_mps=15.0,
                           sample_rate_hz=200.0, rng=np.random.default_rng(2), duration_s=3.0)
    old_doc, new_doc = to_batches(drive, 1.5, "t-old")[0], to_batches(drive, 1.5, "t-new")[1]
    url = f"sqlite:///{tmp_path / 'data.db'}"
    migrate.upgrade(url, "0002")
    engine = make_engine(url)
    with engine.begin() as conn:
        insert_vehicle_rows(conn)
        for doc in (old_doc, new_doc):
            conn.execute(sa.text(
                "INSERT INTO batches (batch_id, vehicle_id, trip_id, seq, body_sha256, sample_rate_hz, n_samples, "
                "start_time, status, received_at, attempts) VALUES (:i, 'v1', :t, :s, :h, 200.0, 300, "
                "'2026-12-13 10:00:00', 'queued', '2026-12-13 10:00:00', 0)"),
                {"i": doc["batch_id"], "t": doc["trip_id"], "s": doc["seq"], "h": "0" * 64})
        conn.execute(sa.text("INSERT INTO batch_bodies (batch_id, body_gz) VALUES (:i, :b)"),
                     {"i": old_doc["batch_id"], "b": gzip.compress(json.dumps(old_doc).encode())})
    engine.dispose()
    migrate.upgrade(url)
    engine = make_engine(url)
    with engine.begin() as conn:
        conn.execute(sa.text("INSERT INTO batch_bodies (batch_id, body) VALUES (:i, :b)"),
                     {"i": new_doc["batch_id"], "b": pack(validate_batch(new_doc))})
        bodies = dict(conn.execute(sa.text("SELECT batch_id, body FROM batch_bodies")).all())
    engine.dispose()
    for doc in (old_doc, new_doc):  # both forms read back as the same parsed batch
        got, want = load_parsed(bodies[doc["batch_id"]]), validate_batch(doc)
        assert got.batch_id == want.batch_id and got.start_time == want.start_time
        assert np.array_equal(got.corners["FL"].deflection_m, want.corners["FL"].deflection_m)
        assert np.array_equal(got.gps_lat, want.gps_lat)
    migrate.downgrade(url, "0002")
    engine = make_engine(url)
    with engine.connect() as conn:
        rows = dict(conn.execute(sa.text("SELECT batch_id, body_gz FROM batch_bodies")).all())
    engine.dispose()
    back = json.loads(gzip.decompress(rows[new_doc["batch_id"]]))
    assert back["corners"]["FL"]["deflection_m"] == new_doc["corners"]["FL"]["deflection_m"]
    assert back["gps"] == new_doc["gps"]
    assert parse_rfc3339(back["start_time"]) == parse_rfc3339(new_doc["start_time"])
    assert validate_batch(back).batch_id == new_doc["batch_id"]
    assert json.loads(gzip.decompress(rows[old_doc["batch_id"]])) == old_doc  # untouched
