"""The road-ahead read model (``app.roadahead.graph``) answers as the database walk (``service.road_ahead_db``).

Synthetic segments (``tests/factories/network.py``: the benchmark's parallel roads with junctions), random
queries, and then the freshness rule: after new pooling (committed through a session of this process, as the
embedded worker does) the next request sees it; after a write the process did not see (another process), the
change check finds it.
"""

from __future__ import annotations

import math
import random
from datetime import timedelta

import pytest
from fastapi.responses import JSONResponse
from sqlalchemy import select, update

from app import migrate
from app.db import Database
from app.events.models import RoadEvent
from app.roadahead import service
from app.roadahead.graph import RoadModel
from app.roadahead.router import RoadAheadOut
from app.roadahead.walk import ride_bands
from app.segments.models import Segment, SegmentLink
from app.segments.service import POOL_N, refit
from estimator.ride import ride_hint
from tests.factories import network

ROADS, PER_ROAD, RES = 6, 40, 10


@pytest.fixture()
def world(tmp_path):
    url = f"sqlite:///{tmp_path / 'ra.db'}"
    migrate.upgrade(url)
    network.build_segments(url, roads=ROADS, per_road=PER_ROAD, seed=3)
    db = Database(url)
    model = RoadModel(db, refresh_s=3600)  # no timer: the tests call refresh() where the thread would
    model.refresh()
    yield db, model
    db.dispose()


def _queries(n: int, seed: int) -> list[dict]:
    qs = network.random_queries(n, roads=ROADS, per_road=PER_ROAD, seed=seed)
    rng = random.Random(seed)
    for q in qs[: n // 4]:  # some off the known road, some the other way, some short or long horizons
        q["heading_deg"] = rng.choice([q["heading_deg"], (q["heading_deg"] + 180) % 360, 0.0])
        q["horizon_m"] = rng.choice([50.0, 300.0, 5000.0])
        q["lon"] += rng.choice([0.0, 0.003, -0.01])
    return qs


def _same(db, model, queries) -> int:
    matched = 0
    for q in queries:
        with db.session() as s:
            ref = service.road_ahead_db(session=s, resolution=RES, **q)
        if model.stale():
            model.refresh()
        got = model.road_ahead(resolution=RES, **q)
        assert got == ref, q
        assert list(got) == list(ref)
        for a, b in zip(got["segments"], ref["segments"], strict=False):
            assert list(a) == list(b)  # the same fields in the same order
        # the endpoint's bytes: what FastAPI would send for the reference through the response model
        assert model.road_ahead_json(resolution=RES, **q) == JSONResponse(
            RoadAheadOut(**ref).model_dump(mode="json")).body
        matched += bool(ref["segments"])
    return matched


def test_answers_match_the_database_walk(world):
    db, model = world
    matched = _same(db, model, _queries(400, seed=11))
    assert matched > 250  # most queries land on a road and walk it


def test_seeded_events_are_listed_in_their_segments_the_model_equal_to_the_database(tmp_path):
    # the benchmark's events (network.build_events): every answer on the known road lists some, in place
    url = f"sqlite:///{tmp_path / 'ra-events.db'}"
    migrate.upgrade(url)
    network.build_segments(url, roads=3, per_road=20, seed=4)
    built = network.build_events(url, per_segment=2, seed=6)
    assert built == {"atoms": 60, "events": 120, "seconds": built["seconds"]}
    db = Database(url)
    try:
        model = RoadModel(db, refresh_s=3600)
        model.refresh()
        assert model.snap is not None and sum(len(v) for v in model.snap.events_by_segment.values()) == 120
        queries = network.random_queries(40, roads=3, per_road=20, seed=7)
        assert _same(db, model, queries) == len(queries)
        listed = 0
        for q in queries:
            for seg in model.road_ahead(resolution=RES, **q)["segments"]:
                offsets = [e["offset_m"] for e in seg["events"]]
                assert offsets == sorted(offsets)
                assert all(seg["offset_start_m"] <= o <= seg["offset_end_m"] for o in offsets)
                listed += len(offsets)
        assert listed > 10 * len(queries)  # about 11 segments of 2 events ahead, less what lies behind the car

        # a pooled pass: one segment changes and one event with it; the refresh re-reads the events, and
        # builds a view only for the changed one (the others are the previous snapshot's objects)
        old = {v.event_id: v for vs in model.snap.events_by_segment.values() for v in vs}
        changed = sorted(old)[0]
        with db.session() as s:
            s.execute(update(RoadEvent).where(RoadEvent.event_id == changed).values(
                amplitude_m=0.0712, passes_over=RoadEvent.passes_over + 1))
            s.execute(update(Segment).where(Segment.segment_id == sorted(model.snap.by_id)[0]).values(
                n_windows=Segment.n_windows + 1))
            s.commit()
        model.refresh()
        new = {v.event_id: v for vs in model.snap.events_by_segment.values() for v in vs}
        assert new.keys() == old.keys()
        assert [eid for eid in new if new[eid] is not old[eid]] == [changed]
        assert new[changed].item["amplitude_m"] == 0.0712
        assert _same(db, model, queries) == len(queries)
    finally:
        db.dispose()


def test_ride_bands_match_ride_hint_over_speeds():
    rng = random.Random(5)

    class S:  # a SegView's fields as ride_bands reads them
        pass

    segs = []
    for _ in range(60):
        s = S()
        s.gd_n0_m3 = 16e-6 * 4 ** rng.uniform(0, 5)
        s.waviness = rng.choice([None, 0.0, float("nan"), rng.uniform(1.2, 3.2)])
        lo, hi = rng.uniform(0.01, 0.3), rng.uniform(0.4, 3.0)
        n = POOL_N[(POOL_N >= lo) & (POOL_N <= hi)] if rng.random() > 0.1 else POOL_N[:1]
        g = s.gd_n0_m3 * (n / 0.1) ** -rng.uniform(1.0, 3.5)
        s.n, s.logn, s.logg, s.raw = n, [math.log(x) for x in n], [math.log(x) for x in g], (n, g)
        segs.append(s)
    for v in (1.0, 5.0, 13.7, 20.0, 33.3, 100.0):
        got = ride_bands(v, segs)
        for s, (band, hint) in zip(segs, got, strict=False):
            ref = ride_hint(speed_mps=v, gd_n0_m3=s.gd_n0_m3, waviness=s.waviness or 2.0,
                            n_cycles_per_m=s.raw[0], gd_m3=s.raw[1])
            assert (band, hint) == (ref.ride_band, ref.damper_hint)


def _pool_a_pass(s, seg: Segment, *, advance_time: bool) -> None:
    """What ``pool_windows`` does to a segment, in short: more weight and roughness, one more window and pass."""
    w = [x * 1.5 + (3.0 if i % 3 == 0 else 0.0) for i, x in enumerate(seg.psd_w)]
    seg.psd_wsum = [ws * 1.5 + (3.0 * 1e-3 if i % 3 == 0 else 0.0) for i, ws in enumerate(seg.psd_wsum)]
    seg.psd_w = w
    seg.n_windows += 1
    seg.passes += 1
    seg.length_m += 7.0
    if advance_time:
        seg.updated_at = seg.updated_at + timedelta(days=1)
    refit(seg)


def test_new_pooling_is_visible_to_the_next_request(world):
    db, model = world
    queries = _queries(150, seed=21)
    with db.session() as s:
        segs = s.scalars(select(Segment).order_by(Segment.segment_id)).all()
        rng = random.Random(2)
        for seg in rng.sample(segs, 80):
            # half of them late data: updated_at does not advance, as pool_windows keeps the newest pass time
            _pool_a_pass(s, seg, advance_time=rng.random() < 0.5)
        # a junction becomes the most travelled way on, and a new stretch of road appears
        links = s.scalars(select(SegmentLink).where(SegmentLink.count == 1)).all()
        for link in links[:5]:
            link.count = 10_000
        src = segs[0]
        s.add(Segment(segment_id="new-1", cell=src.cell, heading_deg=src.heading_deg, lat=src.lat + 1e-5,
                      lon=src.lon, length_m=50.0, psd_wsum=list(src.psd_wsum), psd_w=list(src.psd_w),
                      passes=1, vehicles=1, iso_class="C", gd_n0_m3=256e-6, waviness=2.0, iri_m_per_km=3.0,
                      confidence=0.2, n_windows=1, updated_at=src.updated_at))
        seq = db.write_seq
        s.commit()
    assert db.write_seq != seq and model.stale()  # the commit tells the model in this process
    _same(db, model, queries)
    assert model.refreshes == 1
    with db.session() as s:
        ref = service.road_ahead_db(session=s, lat=src.lat + 1e-5, lon=src.lon, heading_deg=src.heading_deg,
                                    speed_mps=20.0, horizon_m=500.0, resolution=RES)
    assert ref["matched_segment_id"] == "new-1"
    assert model.road_ahead(lat=src.lat + 1e-5, lon=src.lon, heading_deg=src.heading_deg, speed_mps=20.0,
                            horizon_m=500.0, resolution=RES) == ref


def test_a_write_from_another_process_is_found_by_the_change_check(world):
    db, model = world
    queries = _queries(100, seed=31)
    other = Database(db.url)  # another process's engine: this Database's write_seq does not move
    with other.engine.begin() as c:
        c.execute(update(Segment.__table__).where(Segment.__table__.c.segment_id.in_(
            select(Segment.__table__.c.segment_id).limit(50).scalar_subquery()))
            .values(iso_class="E", gd_n0_m3=4096e-6, n_windows=Segment.__table__.c.n_windows + 1))
        c.execute(SegmentLink.__table__.delete().where(SegmentLink.__table__.c["count"] == 1))
    other.dispose()
    assert not model.stale()
    model.refresh()  # what the timer thread does every second
    assert model.refreshes == 1
    _same(db, model, queries)
    model.refresh()  # nothing changed since: the snapshot is kept
    assert model.refreshes == 1
