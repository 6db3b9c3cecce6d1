"""Road events pooled by the commit, or once for a backlog (app.batches.event_queue).

Three passes over one class A road with a pothole, a bump and a joint (the simulator's shapes, three cars,
GPS noise on), cut into the same v1 batches for every database. Pooled after every commit
(``event_pool_delay_s = 0``), the events are the reference; stored as a backlog (every pass accepted before
any is processed) and processed with the default delay, the first passes' commits leave their cells queued
and the last one pools them all, in the transaction that marks its batch done: the same events, field for
field, and the same detections linked. Cells left queued with no commit to come are pooled by the sweep.
"""

from __future__ import annotations

import json
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest
from sqlalchemy import func, select, update

import app.batches.event_queue as event_queue
from app import migrate
from app.batches.event_queue import defer, enqueue, pool_or_queue, pool_queued_events
from app.batches.models import Batch
from app.batches.processing import process_batch
from app.batches.service import store_batch
from app.contract.validation import validate_batch
from app.db import Database, utcnow
from app.events.models import EventDetection, EventPoolQueue, RoadEvent
from app.processing_context import ProcessingContext
from app.settings import Settings
from app.vehicles.models import Vehicle
from app.vehicles.service import register_model
from app.worker.dispatch import sweep_once
from roadahead_sim.features import Feature, place_features
from roadahead_sim.roads import iso8608_road
from tests.factories.event_pooling import CHUNK_S, HEADING_DEG, LAT0, LON0, T0, TAIL_M
from tests.factories.service import DispatchRecorder, insert_vehicle_rows

LENGTH_M = 300.0
FEATURES = [Feature("pothole", 80.0, 0.05, 0.8), Feature("bump", 160.0, 0.06, 1.5, shape="circular"),
            Feature("joint", 240.0, 0.025, step_up=True)]
PASSES = [("thesis-sedan", 15.0, 500.0, 31), ("hatchback", 12.0, 200.0, 32), ("suv", 18.0, 1000.0, 33)]


@pytest.fixture(scope="module")
def passes():
    """Each pass's car and v1 batch documents (fixed batch ids: every database gets the same)."""
    from roadahead_sim.drive import simulate_drive
    from roadahead_sim.validation import VALIDATION_CARS
    from roadahead_sim.writer import to_batches

    base = iso8608_road("A", length_m=LENGTH_M + TAIL_M + 60.0, rng=np.random.default_rng(5))
    road, _placed = place_features(base, FEATURES)
    out = []
    for k, (car, speed, fs, seed) in enumerate(PASSES):
        d = simulate_drive(VALIDATION_CARS[car], road, speed_mps=speed, sample_rate_hz=fs, rng=seed,
                           duration_s=(LENGTH_M + TAIL_M) / speed, start_lat_lon=(LAT0, LON0),
                           heading_deg=HEADING_DEG)
        out.append((car, to_batches(d, CHUNK_S, f"pass-{k}", start_time=T0 + timedelta(days=k))))
    return out


class Road:
    """A fresh database with the three cars registered (fixed ids), processed into with ``delay_s``."""

    def __init__(self, url: str, delay_s: float):
        from estimator.vehicle import VehicleModel
        from roadahead_sim.validation import VALIDATION_CARS

        migrate.upgrade(url)
        self.db = Database(url)
        self.settings = Settings(database_url=url, admin_token=None, broker_url=None, chunk_wait_s=0.0,
                                 max_batch_age_days=36500, event_pool_delay_s=delay_s)
        self.context = ProcessingContext()
        with self.db.session() as s:
            for car in {p[0] for p in PASSES}:
                row = register_model(session=s, body=VehicleModel(car, VALIDATION_CARS[car],
                                                                  VALIDATION_CARS[car]).to_dict())
                s.add(Vehicle(id=f"veh-{car}", vehicle_model_id=row.id, label=car))
            s.commit()

    def store(self, car: str, docs: list[dict]) -> None:
        with self.db.session() as s:
            for doc in docs:
                store_batch(session=s, vehicle_id=f"veh-{car}", raw=json.dumps(doc).encode(),
                            parsed=validate_batch(doc))
            s.commit()

    def process(self, docs: list[dict]) -> None:
        for doc in docs:
            out = process_batch(db=self.db, settings=self.settings, batch_id=doc["batch_id"], context=self.context)
            assert out.status in ("done", "skipped"), out

    def events(self) -> list[tuple]:
        """Every event row (all columns) and every detection's event, in a fixed order."""
        with self.db.session() as s:
            rows = [tuple(r) for r in s.execute(select(RoadEvent.__table__).order_by(RoadEvent.event_id))]
            links = list(s.execute(select(EventDetection.detection_id, EventDetection.event_id)
                                   .order_by(EventDetection.detection_id)))
        return [tuple(_plain(v) for v in r) for r in rows] + [tuple(x) for x in links]

    def queued(self) -> int:
        with self.db.session() as s:
            return int(s.scalar(select(func.count()).select_from(EventPoolQueue)) or 0)

    def n_events(self) -> int:
        with self.db.session() as s:
            return int(s.scalar(select(func.count()).select_from(RoadEvent)) or 0)


def _plain(v):
    """A value as both databases give it: a time as UTC seconds (SQLite reads naive UTC, psycopg a zone)."""
    if isinstance(v, datetime):
        return (v if v.tzinfo else v.replace(tzinfo=UTC)).timestamp()
    return v


@pytest.fixture(scope="module")
def reference(passes, tmp_path_factory):
    """Each pass stored and processed before the next, pooled after every commit."""
    road = Road(f"sqlite:///{tmp_path_factory.mktemp('evq') / 'ref.db'}", delay_s=0.0)
    for car, docs in passes:
        road.store(car, docs)
        road.process(docs)
        assert road.queued() == 0
    events = road.events()
    road.db.dispose()
    return events


def _backlog(url: str, passes) -> tuple[list[tuple], list[tuple[int, int]]]:
    """Every pass stored, then processed with the default delay; the events, and (queued, events) after each."""
    road = Road(url, delay_s=Settings.model_fields["event_pool_delay_s"].default)
    for car, docs in passes:
        road.store(car, docs)
    seen = []
    for _car, docs in passes:
        road.process(docs)
        seen.append((road.queued(), road.n_events()))
    events = road.events()
    road.db.dispose()
    return events, seen


def test_the_reference_finds_the_three_features(reference):
    kinds = sorted(r[3] for r in reference if len(r) > 2)
    assert kinds == ["bump", "joint", "pothole"], kinds


def test_a_backlog_is_pooled_once_by_its_last_commit_with_the_same_events(passes, reference, tmp_path):
    events, seen = _backlog(f"sqlite:///{tmp_path / 'backlog.db'}", passes)
    assert [q > 0 for q, _ in seen] == [True, True, False], seen  # queued while later passes wait
    assert [n for _, n in seen][:2] == [0, 0], seen  # nothing pooled before the backlog is worked off
    assert events == reference


@pytest.mark.integration
def test_a_backlog_on_postgresql_gives_the_same_events(passes, reference, pg_url):
    events, seen = _backlog(pg_url, passes)
    assert seen[-1][0] == 0, seen
    assert events == reference


def test_cells_left_queued_with_no_commit_to_come_are_pooled_by_the_sweep(passes, reference, tmp_path,
                                                                          monkeypatch):
    road = Road(f"sqlite:///{tmp_path / 'left.db'}", delay_s=30.0)
    for car, docs in passes:
        road.store(car, docs)
    with road.db.session() as s:  # a chunk that stays queued and due (never processed here): every commit defers
        s.add(Batch(batch_id="stays-queued", vehicle_id="veh-suv", trip_id="elsewhere", seq=3, body_sha256="0" * 64,
                    sample_rate_hz=100.0, n_samples=1, start_time=T0, status="queued"))
        s.commit()
    for _car, docs in passes:
        road.process(docs)
    assert road.queued() > 0 and road.n_events() == 0

    rec = DispatchRecorder()
    sweep_once(db=road.db, settings=road.settings, dispatcher=rec)
    assert rec.ids == ["stays-queued"] and road.n_events() == 0  # a commit may still come: not due yet
    later = utcnow() + timedelta(seconds=31)
    monkeypatch.setattr(event_queue, "utcnow", lambda: later)
    sweep_once(db=road.db, settings=road.settings, dispatcher=rec)
    assert road.queued() == 0
    assert road.events() == reference
    road.db.dispose()


def test_a_commit_defers_only_while_a_batch_is_queued_and_the_oldest_cell_is_younger_than_the_delay(tmp_path):
    url = f"sqlite:///{tmp_path / 'due.db'}"
    migrate.upgrade(url)
    db = Database(url)
    settings = Settings(database_url=url, admin_token=None, broker_url=None, event_pool_delay_s=30.0)
    now = utcnow()
    with db.session() as s:
        assert not defer(s, settings, now)  # no batch queued: pooled now
        insert_vehicle_rows(s.connection())
        s.add(Batch(batch_id="b1", vehicle_id="v1", trip_id="t", seq=0, body_sha256="0" * 64, sample_rate_hz=100.0,
                    n_samples=1, start_time=now, status="queued"))
        s.flush()
        assert defer(s, settings, now)  # a commit to come will pool it
        enqueue(s, ["8a1f05a4c0affff"], now)
        assert defer(s, settings, now + timedelta(seconds=29))
        assert not defer(s, settings, now + timedelta(seconds=30))  # the oldest waited long enough
        assert not defer(s, settings.model_copy(update={"event_pool_delay_s": 0.0}), now)  # 0: never
        s.execute(update(Batch).values(status="queued", next_attempt_at=now + timedelta(seconds=60)))
        assert not defer(s, settings, now)  # waiting to retry is not due: no commit to count on
        s.rollback()
    db.dispose()


@pytest.mark.integration
def test_on_postgresql_the_pooling_waits_for_a_commit_that_is_queueing_and_pools_its_cells(pg_url):
    """A commit that decided to queue holds the pooling lock shared until it ends: a commit that pools meanwhile
    waits for it, and then reads the cells it queued (without the lock it would miss them)."""
    import threading

    from sqlalchemy import text

    db = Database(pg_url)
    settings = Settings(database_url=pg_url, admin_token=None, broker_url=None)
    queueing = db.sessionmaker()
    queueing.execute(text("SELECT pg_advisory_xact_lock_shared(:k)"), {"k": event_queue.POOL_LOCK_KEY})
    enqueue(queueing, ["8a1f05a4c0affff"])
    done = threading.Event()

    def a_commit_that_pools():  # nothing queued and due: it pools its cells and the queue's
        with db.session() as s:
            pool_or_queue(db, s, settings, {"8a1f05a4c0b7fff"})
            s.commit()
        done.set()

    pooler = threading.Thread(target=a_commit_that_pools)
    pooler.start()
    with db.engine.connect() as conn:  # until the pooler waits on the advisory lock (bounded)
        for _ in range(2000):
            if conn.execute(text("SELECT count(*) FROM pg_locks WHERE locktype = 'advisory' AND NOT granted")
                            ).scalar():
                break
            threading.Event().wait(0.005)
        else:
            raise AssertionError("the pooling never waited for the lock")
    assert not done.is_set()
    queueing.commit()
    queueing.close()
    pooler.join(30.0)
    assert done.is_set()
    with db.session() as s:
        assert s.scalar(select(func.count()).select_from(EventPoolQueue)) == 0
    db.dispose()


def test_a_long_queue_is_pooled_in_several_transactions_by_one_call(tmp_path, monkeypatch):
    url = f"sqlite:///{tmp_path / 'long.db'}"
    migrate.upgrade(url)
    db = Database(url)
    settings = Settings(database_url=url, admin_token=None, broker_url=None)
    with db.session() as s:
        enqueue(s, ["8a1f05a4c0affff", "8a1f05a4c0b7fff", "8a1f05a4c0a7fff"])
        s.commit()
    pooled: list[set[str]] = []
    real = event_queue.repool
    monkeypatch.setattr(event_queue, "POOL_CELLS_AT_MOST", 2)
    monkeypatch.setattr(event_queue, "repool", lambda s, cells, res: pooled.append(set(cells)) or real(s, cells, res))
    pool_queued_events(db, settings)
    assert [len(c) for c in pooled] == [2, 1]
    with db.session() as s:
        assert s.scalar(select(func.count()).select_from(EventPoolQueue)) == 0
    db.dispose()
