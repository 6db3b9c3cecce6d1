"""app.events.service on a migrated database: a chunk's detections and pass spans stored and pooled in its
transaction; one feature near a cell border is one event; the events do not depend on the order of the
batches; a repaired feature turns gone; a batch stored twice is refused (it counts once)."""

from __future__ import annotations

import itertools
import math
import random
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

import h3
import pytest
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.db import make_engine
from app.events.models import EventDetection, RoadEvent
from app.events.service import CornerEvents, DetectionRecord, EventWrites, along_across_m, offset_point
from tests.factories.service import fresh_sqlite_url

RES = 10
LAT0, LON0 = 57.70, 11.97
HEADING_DEG = 90.0  # due east: the whole road in one direction bucket of every cell
T0 = datetime(2027, 3, 1, 8, 0, tzinfo=UTC)
SPEED_MPS = 15.0


@dataclass(frozen=True)
class W:
    """A window as a span reads it (estimator.windows.Window's fields)."""

    start_m: float
    end_m: float
    center_time_s: float
    lat: float | None
    lon: float | None
    heading_deg: float | None


def _point(s_m: float) -> tuple[float, float]:
    return offset_point(LAT0, LON0, HEADING_DEG, s_m)


def _border_s_m() -> float:
    """Distance along the road of its first cell border past 200 m (to 0.1 m)."""
    cell = h3.latlng_to_cell(*_point(200.0), RES)
    s = 200.0
    while h3.latlng_to_cell(*_point(s), RES) == cell:
        s += 0.1
    return s


def _trip(writes: EventWrites, k: int, features_s_m: list[float], *, gps_sd_m: float, rng: random.Random,
          road_m: float = 900.0, detected: bool = True) -> None:
    """Trip ``k`` along the road: windows every 50 m and, if ``detected``, a detection of each feature by two
    corners, its GPS position off by ``gps_sd_m``."""
    windows = [W(s - 50.0, s + 50.0, s / SPEED_MPS, *_point(s), HEADING_DEG)
               for s in [50.0 + 50.0 * i for i in range(int((road_m - 100.0) // 50.0))]]
    corners = []
    for corner in ("FL", "RL"):
        dets = []
        for s in features_s_m if detected else ():
            lat, lon = offset_point(*_point(s + rng.gauss(0.0, gps_sd_m)), HEADING_DEG + 90.0, rng.gauss(0.0, gps_sd_m))
            dets.append(DetectionRecord(kind="pothole", distance_m=s, center_time_s=s / SPEED_MPS, lat=lat, lon=lon,
                                        heading_deg=HEADING_DEG + rng.gauss(0.0, 1.0),
                                        amplitude_m=0.04 + rng.gauss(0.0, 0.003), length_m=0.8,
                                        speed_mps=SPEED_MPS, score=5.0))
        corners.append(CornerEvents(corner=corner, detections=dets, windows=windows,
                                    time_of=lambda t_s, k=k: T0 + timedelta(days=k, seconds=t_s)))
    writes.add_chunk(batch_id=f"b{k}", vehicle_id=f"v{k % 2}", trip_id=f"t{k}", corners=corners, pass_corner="FL")


def _events(session: Session) -> list[tuple]:
    return [(e.event_id, e.atom_id, e.kind, e.status, round(e.lat, 9), round(e.lon, 9), round(e.amplitude_m, 9),
             e.confidence, e.passes_detected, e.passes_over, e.vehicles)
            for e in session.scalars(select(RoadEvent).order_by(RoadEvent.event_id))]


def _store(url: str, order: list[int], features: list[float], *, seed: int = 3, repaired_from: int | None = None):
    engine = make_engine(url)
    for k in order:
        rng = random.Random(seed * 1000 + k)  # a trip's noise is its own, whatever the order
        with Session(engine) as s:
            writes = EventWrites(RES)
            _trip(writes, k, features, gps_sd_m=2.5, rng=rng,
                  detected=repaired_from is None or k < repaired_from)
            writes.finish(s)
            s.commit()
    with Session(engine) as s:
        out = _events(s)
        unpooled = s.scalars(select(EventDetection.detection_id).where(EventDetection.event_id.is_(None))).all()
    engine.dispose()
    return out, unpooled


def test_a_feature_on_a_cell_border_is_one_event_and_order_does_not_matter(tmp_path):
    border = _border_s_m()
    features = [border + 1.0, border + 120.0]
    orders = [list(range(6)), [5, 3, 1, 0, 2, 4], [2, 0, 4, 5, 1, 3]]
    results = [_store(fresh_sqlite_url(tmp_path, f"o{i}.db"), order, features) for i, order in enumerate(orders)]
    events, unpooled = results[0]
    assert not unpooled  # every detection is in an event
    assert len(events) == 2, events  # one per feature, though the first one's detections fall in two cells
    assert all(e[3] == "active" and e[8] == 6 and e[9] == 6 and e[10] == 2 for e in events)
    for other in results[1:]:
        assert other == results[0]
    lat_lon = [_point(f) for f in features]
    for e, (lat, lon) in zip(events := sorted(events, key=lambda e: e[5]), lat_lon, strict=True):
        along, across = along_across_m(lat, lon, HEADING_DEG, e[4], e[5])
        assert math.hypot(along, across) < 3.0  # GPS noise 2.5 m a detection, pooled over 6 passes x 2 corners


def test_a_repaired_feature_turns_gone_and_a_missed_pass_keeps_it(tmp_path):
    feature = [400.0]
    for n_after, status in ((1, "active"), (2, "active"), (3, "gone")):
        events, _ = _store(fresh_sqlite_url(tmp_path, f"r{n_after}.db"), list(range(5 + n_after)), feature,
                           repaired_from=5)
        assert [e[3] for e in events] == [status], (n_after, events)
        assert events[0][8] == 5 and events[0][9] == 5 + n_after


def test_a_batch_stored_twice_is_refused(tmp_path):
    engine = make_engine(fresh_sqlite_url(tmp_path))
    for attempt in range(2):
        with Session(engine) as s:
            writes = EventWrites(RES)
            _trip(writes, 0, [300.0], gps_sd_m=0.0, rng=random.Random(0))
            if attempt == 0:
                writes.finish(s)
                s.commit()
            else:
                with pytest.raises(IntegrityError):
                    writes.finish(s)
    with Session(engine) as s:
        assert s.scalars(select(RoadEvent.passes_detected)).all() == [1]
    engine.dispose()


def test_detections_without_gps_are_not_stored(tmp_path):
    engine = make_engine(fresh_sqlite_url(tmp_path))
    with Session(engine) as s:
        writes = EventWrites(RES)
        rec = DetectionRecord(kind="bump", distance_m=1.0, center_time_s=0.1, lat=None, lon=None, heading_deg=None,
                              amplitude_m=0.05, length_m=1.0, speed_mps=10.0, score=4.0)
        writes.add_chunk(batch_id="b", vehicle_id="v", trip_id="t", pass_corner="FL",
                         corners=[CornerEvents(corner="FL", detections=[rec], windows=[], time_of=lambda t: T0)])
        assert writes.finish(s) == 0
        assert s.scalars(select(EventDetection)).all() == []
    engine.dispose()


def test_permutations_of_three_batches(tmp_path):
    border = _border_s_m()
    ref = None
    for i, order in enumerate(itertools.permutations(range(3))):
        got = _store(fresh_sqlite_url(tmp_path, f"p{i}.db"), list(order), [border - 0.5])
        ref = ref or got
        assert got == ref
    assert ref is not None and len(ref[0]) == 1


def test_events_written_batch_by_batch_are_those_of_one_pooling_of_everything(tmp_path):
    """A repool rewrites only the events and detection links that change: what it leaves must be what pooling
    every stored detection and span afresh writes, row for row (a repaired feature among unchanged ones)."""
    from sqlalchemy import delete, update

    from app.events.models import EventPassSpan
    from app.events.service import repool

    url = fresh_sqlite_url(tmp_path, "incremental.db")
    engine = make_engine(url)
    features = [_border_s_m() - 0.5, 520.0, 655.0]
    # four passes over the whole road find all three; three short ones over the first only miss it
    for k in (0, 3, 1, 2, 6, 4, 5):
        with Session(engine) as s:
            writes = EventWrites(RES)
            _trip(writes, k, features, gps_sd_m=2.5, rng=random.Random(k), road_m=900.0 if k < 4 else 420.0,
                  detected=k < 4)
            writes.finish(s)
            s.commit()

    def state(s: Session) -> tuple[list, list]:
        rows = [tuple(r) for r in s.execute(select(RoadEvent.__table__).order_by(RoadEvent.event_id)).all()]
        links = s.execute(select(EventDetection.detection_id, EventDetection.event_id)
                          .order_by(EventDetection.detection_id)).all()
        return rows, [tuple(r) for r in links]

    with Session(engine) as s:
        incremental = state(s)
        cells = set(s.scalars(select(EventDetection.cell))) | set(s.scalars(select(EventPassSpan.cell)))
        s.execute(delete(RoadEvent))
        s.execute(update(EventDetection).values(event_id=None))
        repool(s, cells, RES)
        afresh = state(s)
    engine.dispose()
    assert sorted(r[4] for r in incremental[0]) == ["active", "active", "gone"]  # (status) the first: repaired
    assert incremental == afresh


def test_an_atom_keys_events_equal_those_of_pooling_every_cluster(tmp_path):
    """``pool_key`` projects its rows as arrays and skips the clusters whose box cannot reach its cell: the events
    it keeps are those of the reference (every row projected alone, every cluster pooled), field for field, for
    every key of the ring, on roads in both directions and across, with GPS noise, repaired features and short
    passes among them."""
    from types import SimpleNamespace

    from app.events.service import pool_key
    from app.segments.key import BUCKETS

    from ._event_pooling_reference import reference_pool_key

    rng = random.Random(11)
    dets, spans = [], []
    for road, heading in enumerate((90.0, 270.0, 30.0, 150.0)):
        features = [rng.uniform(20.0, 380.0) for _ in range(8)]
        for k in range(6):
            t = T0 + timedelta(hours=10 * road + k)
            start = rng.uniform(0.0, 150.0)
            end = start + rng.uniform(150.0, 400.0)
            a = offset_point(LAT0, LON0, heading, start)
            b = offset_point(LAT0, LON0, heading, end)
            spans.append(SimpleNamespace(pass_id=f"p{road}-{k}", passed_at=t, heading_deg=heading + rng.gauss(0, 5),
                                         start_lat=a[0], start_lon=a[1], end_lat=b[0], end_lon=b[1]))
            for j, s in enumerate(features):
                if not start <= s <= end or (k >= 4 and j % 3 == 0) or rng.random() < 0.15:
                    continue  # off the pass, repaired, or missed
                lat, lon = offset_point(LAT0, LON0, heading, s + rng.gauss(0.0, 2.5))
                lat, lon = offset_point(lat, lon, heading + 90.0, rng.gauss(0.0, 2.0))
                dets.append(SimpleNamespace(
                    detection_id=f"d{road}-{k}-{j}", pass_id=f"p{road}-{k}", vehicle_id=f"v{k % 3}",
                    detected_at=t + timedelta(seconds=s / SPEED_MPS), heading_deg=(heading + rng.gauss(0, 4)) % 360,
                    lat=lat, lon=lon, kind=("pothole", "bump", "joint")[j % 3],
                    amplitude_m=rng.uniform(0.01, 0.08), length_m=rng.uniform(0.3, 2.0)))
    cells = {h3.latlng_to_cell(d.lat, d.lon, RES) for d in dets}
    homes = sorted({c for cell in cells for c in h3.grid_disk(cell, 1)})
    n_owned = 0
    for home in homes:
        disk = set(h3.grid_disk(home, 1))
        near_d = [d for d in dets if h3.latlng_to_cell(d.lat, d.lon, RES) in disk]
        near_s = [s for s in spans if h3.latlng_to_cell(s.start_lat, s.start_lon, RES) in disk]
        for b in range(BUCKETS):
            want = reference_pool_key(home, b, near_d, near_s, RES)
            assert pool_key(home, b, near_d, near_s, RES) == want, (home, b)
            n_owned += len(want)
    assert len(dets) > 100 and n_owned >= 25  # the comparison covered many events
