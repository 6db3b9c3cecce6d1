"""Migration 0007_segment_atoms upgrades a database with segments in it, pooling goes on there, and it downgrades.

The segments stored before it (matched by heading, ids ``<cell>-<sector>``) become atoms of the same ids, the
roots of their own groups: their rows, passes, vehicles and links read as before, and new passes over their
stretch join them (SQLite and PostgreSQL).
"""

from __future__ import annotations

import json
from datetime import UTC, datetime, timedelta

import h3
import numpy as np
import sqlalchemy as sa
from sqlalchemy.orm import Session

from app import migrate
from app.db import make_engine
from app.segments.models import Segment, SegmentAtom, SegmentLink
from app.segments.service import POOL_N, PoolContext, pool_windows
from tests.factories.segments import RES, straight_pass
from tests.factories.service import insert_vehicle_rows

REVISION = "0007_segment_atoms"
T0 = "2026-12-10 08:00:00"


def _store_former_segments(url: str, windows) -> tuple[str, str]:
    """Two segments of the former kind along ``windows``' line, 2 passes each (trips t0, t1), linked A -> B."""
    cell_a = h3.latlng_to_cell(windows[0].lat, windows[0].lon, RES)
    cell_b = next(c for c in (h3.latlng_to_cell(w.lat, w.lon, RES) for w in windows) if c != cell_a)
    engine = make_engine(url)
    n = POOL_N.size
    psd = [256e-6 * float(v / 0.1) ** -2 for v in POOL_N]
    with engine.begin() as conn:
        insert_vehicle_rows(conn, T0)
        for i in range(2):
            conn.execute(sa.text(
                "INSERT INTO batches (batch_id, vehicle_id, trip_id, seq, body_sha256, sample_rate_hz, n_samples, "
                "start_time, status, received_at, attempts) VALUES (:b, 'v1', :t, 0, :h, 500.0, 1, :s, 'done', :s, "
                "1)"), {"b": f"b{i}", "t": f"t{i}", "h": "0" * 64, "s": T0})
        ids = []
        for cell in (cell_a, cell_b):
            sid = f"{cell}-04"  # 90 deg in the former 22.5 deg sectors
            ids.append(sid)
            lat, lon = h3.cell_to_latlng(cell)
            w = next(w for w in windows if h3.latlng_to_cell(w.lat, w.lon, RES) == cell)
            conn.execute(sa.text(
                "INSERT INTO segments (segment_id, cell, heading_deg, heading_x, heading_y, lat, lon, lat_sum, "
                "lon_sum, n_windows, length_m, psd_wsum, psd_w, iri_wsum, iri_w, log_gd_sum, log_gd_sq_sum, passes, "
                "vehicles, iso_class, gd_n0_m3, confidence, updated_at) VALUES (:id, :cell, 90.0, 4.0, 0.0, :lat, "
                ":lon, :lat4, :lon4, 4, 100.0, :psd, :w, 6.0, 2.0, 0.0, 0.0, 2, 1, 'C', 256e-6, 0.4, :t)"),
                {"id": sid, "cell": cell, "lat": w.lat, "lon": w.lon, "lat4": 4 * w.lat, "lon4": 4 * w.lon,
                 "psd": json.dumps(psd), "w": json.dumps([1.0] * n), "t": T0})
            for i in range(2):
                conn.execute(sa.text(
                    "INSERT INTO segment_passes (segment_id, batch_id, vehicle_id, corner, passed_at, windows, "
                    "iso_class, gd_n0_m3) VALUES (:id, :b, 'v1', 'FL', :t, 2, 'C', 256e-6)"),
                    {"id": sid, "b": f"b{i}", "t": T0})
            conn.execute(sa.text("INSERT INTO segment_vehicles (segment_id, vehicle_id) VALUES (:id, 'v1')"),
                         {"id": sid})
        conn.execute(sa.text("INSERT INTO segment_links (from_segment_id, to_segment_id, count) "
                             "VALUES (:a, :b, 2)"), {"a": ids[0], "b": ids[1]})
    engine.dispose()
    return ids[0], ids[1]


def _check(url: str) -> None:
    migrate.upgrade(url, f"{REVISION}-1")
    windows = straight_pass(origin_north_m=0.0, heading_deg=90.0, cut_m=7.0, length_m=900.0,
                             gen=np.random.default_rng(4))
    a, b = _store_former_segments(url, windows)
    migrate.upgrade(url, REVISION)
    engine = make_engine(url)
    with Session(engine) as s:
        atoms = {r.atom_id: r for r in s.scalars(sa.select(SegmentAtom))}
        assert set(atoms) == {a, b}
        assert all(r.segment_id == r.atom_id and r.parent_id is None and r.passes == 2 for r in atoms.values())
        assert s.get(SegmentLink, (a, b)).count == 2
        # a new pass of another trip over the same stretch
        s.execute(sa.text(
            "INSERT INTO batches (batch_id, vehicle_id, trip_id, seq, body_sha256, sample_rate_hz, n_samples, "
            "start_time, status, received_at, attempts) VALUES ('b2', 'v1', 't2', 0, :h, 500.0, 1, :s, 'done', :s, "
            "1)"), {"h": "0" * 64, "s": T0})
        ctx = PoolContext(s)
        pool_windows(session=s, batch_id="b2", vehicle_id="v1", trip_id="t2", corner="FL", windows=windows,
                     window_time=lambda w: datetime(2026, 12, 11, tzinfo=UTC) + timedelta(seconds=w.center_time_s),
                     tau_days=30.0, h3_resolution=RES, count_passes=True, previous_segment_id=None, ctx=ctx)
        ctx.finish()
        s.commit()
        for sid in (a, b):  # the former segments keep their ids and gain the new pass of their cells
            seg = s.get(Segment, sid)
            assert seg.passes == 3 and seg.n_windows > 4, (sid, seg.passes, seg.n_windows)
        assert s.get(SegmentLink, (a, b)).count == 3
    engine.dispose()
    migrate.downgrade(url, f"{REVISION}-1")
    engine = make_engine(url)
    with engine.connect() as conn:
        tables = set(sa.inspect(conn).get_table_names())
        segs = dict(conn.execute(sa.text("SELECT segment_id, passes FROM segments")).all())
        orphan = conn.execute(sa.text("SELECT count(*) FROM segment_passes WHERE segment_id NOT IN "
                                      "(SELECT segment_id FROM segments)")).scalar()
    engine.dispose()
    assert "segment_atoms" not in tables and "atom_links" not in tables
    assert segs[a] == 3 and segs[b] == 3 and orphan == 0


def test_sqlite(tmp_path):
    _check(f"sqlite:///{tmp_path / 'm.db'}")


def test_postgresql(pg_database):
    _check(pg_database)
