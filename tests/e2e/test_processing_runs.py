"""A trip's queued chunks processed as one run write exactly what processing them one by one writes.

Two fresh SQLite databases get the same uploads: a simulated fleet (three cars, two passes each over a
route of three sections, so later passes continue and extend earlier segments), one trip with two
corners, and one trip with a chunk held back (the run must stop at the gap, and the late chunk be
handled as late). One database is processed chunk by chunk (``run_max_chunks=1``), the other in runs;
every row of the pooling tables is then compared.

(This comparison found a bug of the one-by-one path: a traversal continued from the previous chunk
extended the car's newest pass over the segment, which is another trip's when a car's trips are
processed out of time order; the pass is now looked up within the trip.)
"""

from __future__ import annotations

import copy
import json
import uuid

import numpy as np
import pytest
from sqlalchemy import select, text

from app.batches.models import Batch
from app.batches.processing import process_batch
from app.db import Database
from app.settings import Settings
from roadahead_sim.fleet import car_models, simulate_fleet
from tests.factories.batches import noisy_corner
from tests.factories.service import database_with_uploads, store_docs

SECTIONS = (("B", 300.0), ("D", 300.0), ("C", 300.0))


def _uploads() -> list[tuple[str, dict]]:
    passes, _joins = simulate_fleet(sections=SECTIONS, passes_per_car=2, seed=11)
    out = [(p.car_name, b) for p in passes for b in p.batches]
    rng = np.random.default_rng(5)
    two = copy.deepcopy(passes[0].batches)  # the first car's first pass again, with a second corner
    trip = f"two-corners-{uuid.uuid4().hex[:6]}"
    for b in two:
        b["batch_id"], b["trip_id"] = str(uuid.uuid4()), trip
        fl = b["corners"]["FL"]
        b["corners"]["RR"] = noisy_corner(fl, rng)
    out += [(passes[0].car_name, b) for b in two]
    # a trip whose logger drops to 250 Hz from its third chunk on: a new processor for the corner mid-run
    slow = copy.deepcopy(passes[1].batches)
    trip = f"rate-change-{uuid.uuid4().hex[:6]}"
    for b in slow:
        b["batch_id"], b["trip_id"] = str(uuid.uuid4()), trip
        if b["seq"] >= 2:
            b["sample_rate_hz"] = b["sample_rate_hz"] / 2
            b["corners"]["FL"] = {k: v[::2] for k, v in b["corners"]["FL"].items()}
    out += [(passes[1].car_name, b) for b in slow]
    return out


def _database(tmp_path, name: str, uploads) -> tuple[Database, Settings, list[str]]:
    # fixed vehicle ids, one per car, so the rows compare across the databases
    vehicles = {f"vehicle-{i}": (car, body) for i, (car, body) in enumerate(sorted(car_models().items()))}
    by_car = {car: vid for vid, (car, _body) in vehicles.items()}
    return database_with_uploads(tmp_path / (name + ".db"), vehicles, [(by_car[car], doc) for car, doc in uploads])


def _rows(db: Database, table: str, drop: tuple[str, ...] = ()) -> list[dict]:
    with db.engine.connect() as conn:
        rows = [dict(r._mapping) for r in conn.execute(text(f"SELECT * FROM {table}"))]
    for r in rows:
        for k in ("id",) + drop:
            r.pop(k, None)
    return sorted(rows, key=lambda r: json.dumps(r, sort_keys=True, default=str))


TABLES = {"segments": (), "segment_passes": (), "segment_vehicles": (), "segment_links": (),
          "batch_segments": (),
          "trip_states": ("state", "updated_at", "version"),
          "batches": ("claimed_at", "processed_at", "processing_seconds", "received_at")}


@pytest.fixture(scope="module")
def processed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("runs")
    uploads = _uploads()
    held = next(i for i, (_c, b) in enumerate(uploads) if b["seq"] == 3)  # one chunk of the first trip held back
    first, late = uploads[:held] + uploads[held + 1:], [uploads[held]]
    out = {}
    for name, run_max in (("one_by_one", 1), ("runs", 16)):
        db, settings, ids = _database(tmp, name, first)
        outcomes = [process_batch(db=db, settings=settings, batch_id=b, run_max_chunks=run_max) for b in ids]
        with db.session() as s:  # the held-back chunk arrives late
            for _car, doc in late:
                vid = s.scalar(select(Batch.vehicle_id).where(Batch.trip_id == doc["trip_id"]).limit(1))
                store_docs(s, vid, [doc])
        outcomes.append(process_batch(db=db, settings=settings, batch_id=late[0][1]["batch_id"],
                                      run_max_chunks=run_max))
        out[name] = (db, outcomes, len(ids) + 1)
    yield out
    for db, _o, _n in out.values():
        db.dispose()


def test_runs_happen_and_every_batch_is_done_once(processed):
    for name, (db, outcomes, n) in processed.items():
        done = sum(o.batches for o in outcomes if o.status == "done")
        assert done == n, (name, [(o.status, o.batches) for o in outcomes])
        with db.engine.connect() as conn:
            assert conn.execute(text("SELECT count(*) FROM batches WHERE status = 'done'")).scalar() == n
    runs = [o.batches for o in processed["runs"][1] if o.status == "done"]
    assert max(runs) > 1 and all(o.batches == 1 for o in processed["one_by_one"][1] if o.status == "done")
    assert sum(o.status == "skipped" for o in processed["runs"][1]) == sum(r - 1 for r in runs)


@pytest.mark.parametrize("table", list(TABLES))
def test_runs_write_the_rows_of_one_by_one(processed, table):
    a = _rows(processed["one_by_one"][0], table, TABLES[table])
    b = _rows(processed["runs"][0], table, TABLES[table])
    assert len(a) == len(b) and a, (table, len(a), len(b))
    for ra, rb in zip(a, b, strict=False):
        assert ra == rb, (table, {k: (ra[k], rb.get(k)) for k in ra if ra[k] != rb.get(k)})


def test_a_run_whose_windows_fail_processes_its_first_chunk_alone(tmp_path, monkeypatch):
    """The run's windows are computed together at its end; if that fails, the first chunk is processed
    alone from the stored state and the rest go back to the queue (then processed as usual)."""
    from estimator.trip import TripProcessor

    passes, _joins = simulate_fleet(sections=SECTIONS, passes_per_car=1, seed=3)
    uploads = [(passes[0].car_name, b) for b in passes[0].batches]
    db, settings, ids = _database(tmp_path, "flush", uploads)
    real, calls = TripProcessor.flush_windows, []

    def failing_once(self):
        calls.append(1)
        if len(calls) == 1:
            raise RuntimeError("windows failed")
        return real(self)

    monkeypatch.setattr(TripProcessor, "flush_windows", failing_once)
    try:
        first = process_batch(db=db, settings=settings, batch_id=ids[0])
        assert first.status == "done" and first.batches == 1 and calls == [1]
        with db.engine.connect() as conn:
            status = dict(conn.execute(text("SELECT status, count(*) FROM batches GROUP BY status")).all())
        assert status == {"done": 1, "queued": len(ids) - 1}
        rest = process_batch(db=db, settings=settings, batch_id=ids[1])
        assert rest.status == "done" and rest.batches == len(ids) - 1
    finally:
        db.dispose()
