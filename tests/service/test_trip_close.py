"""A trip that stops sending is closed by the sweep: the events of its last ~80 m (app/batches/trip_close.py).

The detector decides an event once the profile some 80 m past it is in, and a trip has no last chunk on the
wire: one pass over a class A road whose pothole lies 40 m before the end of the drive leaves that pothole
undecided until the trip is closed. Closing decides it, pools it as a chunk's detections are, drops the trip's
states, and does so once; a trip with a batch waiting, or whose state changed meanwhile, stays open.
"""

from __future__ import annotations

from datetime import timedelta

import numpy as np
import pytest
from sqlalchemy import select, update

from app.batches.models import Batch, TripState
from app.batches.trip_close import close_idle_trips, close_trip, idle_trips
from app.db import utcnow
from app.events.models import EventDetection
from roadahead_sim.features import Feature, place_features
from roadahead_sim.roads import iso8608_road
from tests.factories.event_pooling import PassSpec, PooledRoad, along_of

pytestmark = pytest.mark.timeout(240)

DRIVE_M = 420.0
BUMP = Feature("bump", 200.0, 0.06, 1.5, shape="circular")  # decided in the stream
LAST = Feature("pothole", DRIVE_M - 40.0, 0.05, 0.8)  # in the drive's last 80 m: decided when the trip closes
SPEC = PassSpec("thesis-sedan", 12.0, 500.0, 31)
CLOSE_S = 60.0


def _road():
    base = iso8608_road("A", length_m=DRIVE_M + 200.0, rng=np.random.default_rng(5))
    return place_features(base, [BUMP, LAST])[0]


@pytest.fixture(params=["sqlite", "postgresql"])
def driven(request, tmp_path):
    pr = PooledRoad(tmp_path, url=request.getfixturevalue("pg_url") if request.param == "postgresql" else None)
    pr.settings = pr.settings.model_copy(update={"trip_close_s": CLOSE_S})
    pr.drive(_road(), SPEC, DRIVE_M)
    yield pr
    pr.dispose()


def _later():
    return utcnow() + timedelta(seconds=CLOSE_S + 1)


def _kinds_at(pr) -> list[tuple[str, int]]:
    return sorted((f["properties"]["kind"], round(along_of(f))) for f in pr.events())


def test_closing_an_idle_trip_stores_the_events_of_its_last_stretch_once(driven):
    pr = driven
    before = _kinds_at(pr)
    assert [k for k, at in before if abs(at - LAST.center_m) < 10] == []  # not decided in the stream
    assert [k for k, at in before if abs(at - BUMP.center_m) < 10] == ["bump"]
    with pr.db.session() as s:
        assert idle_trips(s, pr.settings, utcnow()) == []  # not idle yet
        (trip,) = idle_trips(s, pr.settings, _later())

    closed = close_idle_trips(db=pr.db, settings=pr.settings, context=pr.context, now=_later())
    assert [(c.trip_id, c.status) for c in closed] == [(trip[1], "closed")] and closed[0].detections >= 1
    after = _kinds_at(pr)
    near = [(k, at) for k, at in after if abs(at - LAST.center_m) < 5]
    assert [k for k, _ in near] == ["pothole"], after
    assert [x for x in after if x not in near] == before  # the stream's events as they were
    with pr.db.session() as s:
        states = s.execute(select(TripState.state, TripState.version)).all()
        assert states and all(st is None for st, _v in states)
        ids = s.scalars(select(EventDetection.detection_id).where(EventDetection.detection_id.like("%:end%"))).all()
        assert len(ids) == closed[0].detections
    # closed once: nothing open is left, and closing it again finds nothing
    assert close_idle_trips(db=pr.db, settings=pr.settings, context=pr.context, now=_later()) == []
    assert close_trip(db=pr.db, settings=pr.settings, vehicle_id=closed[0].vehicle_id, trip_id=trip[1],
                      context=pr.context).status == "gone"
    assert _kinds_at(pr) == after


def test_a_trip_with_a_batch_waiting_stays_open(driven):
    pr = driven
    with pr.db.session() as s:
        last = s.scalars(select(Batch.batch_id).order_by(Batch.seq.desc()).limit(1)).one()
        s.execute(update(Batch).where(Batch.batch_id == last).values(status="queued"))
        s.commit()
        assert idle_trips(s, pr.settings, _later()) == []
        vehicle_id, trip_id = s.execute(select(TripState.vehicle_id, TripState.trip_id)).first()
    assert close_trip(db=pr.db, settings=pr.settings, vehicle_id=vehicle_id, trip_id=trip_id,
                      context=pr.context).status == "busy"
    with pr.db.session() as s:
        assert all(st is not None for st in s.scalars(select(TripState.state)))


def test_a_trip_whose_state_changed_while_it_was_closed_stays_open(driven, monkeypatch):
    import app.batches.trip_close as trip_close

    pr = driven
    real = trip_close._last_stretch

    def a_chunk_commits_meanwhile(s, states, last, vehicle_id, context):
        out = real(s, states, last, vehicle_id, context)
        with pr.db.engine.begin() as conn:  # another writer: the trip's next chunk, committed
            conn.execute(update(TripState).values(version=TripState.version + 1))
        return out

    monkeypatch.setattr(trip_close, "_last_stretch", a_chunk_commits_meanwhile)
    (closed,) = close_idle_trips(db=pr.db, settings=pr.settings, context=pr.context, now=_later())
    assert closed.status == "busy" and closed.detections == 0
    with pr.db.session() as s:
        assert all(st is not None for st in s.scalars(select(TripState.state)))
        assert s.scalars(select(EventDetection.detection_id).where(EventDetection.detection_id.like("%:end%"))).all() \
            == []


def test_no_trip_is_closed_with_events_off_or_trip_close_s_0(driven):
    pr = driven
    for update_ in ({"events": False}, {"trip_close_s": 0.0}):
        settings = pr.settings.model_copy(update=update_)
        assert close_idle_trips(db=pr.db, settings=settings, context=pr.context, now=_later()) == []


def test_the_sweep_closes_the_idle_trips(driven):
    from app.worker.dispatch import sweep_once

    class NoBroker:
        def dispatch(self, batch_id, *, delay_s=None, key=None):
            raise AssertionError(f"nothing is queued, yet {batch_id} was dispatched")

    pr = driven
    settings = pr.settings.model_copy(update={"trip_close_s": 1e-3})  # every trip idle at once
    assert sweep_once(db=pr.db, settings=settings, dispatcher=NoBroker()) == 0
    assert [k for k, at in _kinds_at(pr) if abs(at - LAST.center_m) < 5] == ["pothole"]
    with pr.db.session() as s:
        assert all(st is None for st in s.scalars(select(TripState.state)))


def test_a_sweep_stops_closing_after_its_budget_and_the_next_goes_on(driven, monkeypatch):
    import app.batches.trip_close as trip_close

    pr = driven
    pr.drive(_road(), PassSpec("hatchback", 15.0, 200.0, 32), DRIVE_M)  # a second idle trip
    monkeypatch.setattr(trip_close, "SWEEP_BUDGET_S", 0.0)  # one trip a sweep
    first = close_idle_trips(db=pr.db, settings=pr.settings, context=pr.context, now=_later())
    second = close_idle_trips(db=pr.db, settings=pr.settings, context=pr.context, now=_later())
    assert [c.status for c in first + second] == ["closed", "closed"]
    assert first[0].trip_id != second[0].trip_id
    assert close_idle_trips(db=pr.db, settings=pr.settings, context=pr.context, now=_later()) == []


def test_a_trip_whose_close_fails_is_tried_again_later_not_at_every_sweep(driven, monkeypatch):
    import app.batches.trip_close as trip_close

    pr = driven

    def broken(*args, **kwargs):
        raise RuntimeError("a model that cannot be read")

    monkeypatch.setattr(trip_close, "_last_stretch", broken)
    assert close_idle_trips(db=pr.db, settings=pr.settings, context=pr.context, now=_later()) == []
    with pr.db.session() as s:  # not idle any more: behind the others, after trip_close_s again
        assert idle_trips(s, pr.settings, utcnow() + timedelta(seconds=CLOSE_S / 2)) == []
        assert len(idle_trips(s, pr.settings, _later())) == 1
        assert all(st is not None for st in s.scalars(select(TripState.state)))


def test_a_state_that_cannot_be_read_is_dropped_with_nothing_decided(driven):
    pr = driven
    with pr.db.session() as s:
        s.execute(update(TripState).values(state=b"not a trip state"))
        s.commit()
    (closed,) = close_idle_trips(db=pr.db, settings=pr.settings, context=pr.context, now=_later())
    assert (closed.status, closed.detections) == ("closed", 0)
    with pr.db.session() as s:
        assert all(st is None for st in s.scalars(select(TripState.state)))
    assert close_idle_trips(db=pr.db, settings=pr.settings, context=pr.context, now=_later()) == []
