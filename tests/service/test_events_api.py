"""GET /v1/events and /v1/events/{id} (filters, paging, every status the contract names), and the events of
road ahead: the database walk and the read model agree, offsets within 5 m of the truth, gone ones left out."""

from __future__ import annotations

import math
import random
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest
from sqlalchemy import update
from sqlalchemy.orm import Session

from app.db import make_engine
from app.events.models import RoadEvent
from app.events.read import severity
from app.events.service import CornerEvents, DetectionRecord, EventWrites, offset_point
from app.roadahead import graph, service, walk
from app.segments.service import PoolContext, pool_windows
from tests.factories.segments import straight_pass
from tests.factories.service import bearer

RES = 10
LAT0, LON0 = 57.70, 11.97
T0 = datetime(2026, 12, 1, 8, 0, tzinfo=UTC)
#: features: (distance along the road from its start [m], kind, amplitude [m])
FEATURES = [(180.0, "pothole", 0.02), (420.0, "bump", 0.04), (700.0, "joint", 0.08), (1010.0, "pothole", 0.03)]
ROAD_M = 1500.0


def _detections(k: int, rng: random.Random) -> list[DetectionRecord]:
    out = []
    for s, kind, amp in FEATURES:
        lat, lon = offset_point(LAT0, LON0, 90.0, s + rng.gauss(0.0, 2.0))
        out.append(DetectionRecord(kind=kind, distance_m=s, center_time_s=s / 20.0, lat=lat, lon=lon,
                                   heading_deg=90.0, amplitude_m=amp * (1 + rng.gauss(0.0, 0.05)), length_m=0.9,
                                   speed_mps=20.0, score=6.0))
    return out


@pytest.fixture(scope="module")
def stored(client, database_url):
    """Four passes east along a straight road, segments pooled and events stored, in one transaction a pass."""
    engine = make_engine(database_url)
    gen, rng = np.random.default_rng(2), random.Random(2)
    for k in range(4):
        ws = straight_pass(origin_north_m=0.0, heading_deg=90.0, cut_m=0.0, length_m=ROAD_M, gen=gen)
        # the windows' times: the pass's start plus 2.5 s a window
        with Session(engine) as s:
            ctx = PoolContext(s)
            pool_windows(session=s, batch_id=f"b{k}", vehicle_id=f"v{k % 2}", trip_id=f"t{k}", corner="FL",
                         windows=ws, window_time=lambda w, k=k: T0 + timedelta(days=k, seconds=w.center_time_s),
                         tau_days=30.0, h3_resolution=RES, count_passes=True, previous_segment_id=None, ctx=ctx)
            ctx.finish()
            writes = EventWrites(RES)
            writes.add_chunk(batch_id=f"b{k}", vehicle_id=f"v{k % 2}", trip_id=f"t{k}", pass_corner="FL",
                             corners=[CornerEvents(corner="FL", detections=_detections(k, rng), windows=ws,
                                                   time_of=lambda t_s, k=k: T0 + timedelta(days=k, seconds=t_s))])
            writes.finish(s)
            s.commit()
    yield engine
    engine.dispose()


BBOX = "11.9,57.6,12.1,57.8"


def test_listing_is_geojson_points_with_the_contract_properties(client, admin_token, stored):
    r = client.get("/v1/events", params={"bbox": BBOX}, headers=bearer(admin_token))
    assert r.status_code == 200 and r.headers["content-type"] == "application/json"
    body = r.json()
    assert body["type"] == "FeatureCollection" and body["next_cursor"] is None
    feats = sorted(body["features"], key=lambda f: f["geometry"]["coordinates"][0])
    assert [f["properties"]["kind"] for f in feats] == [k for _s, k, _a in FEATURES]
    assert [f["properties"]["severity"] for f in feats] == ["low", "medium", "high", "medium"]
    for f, (s, _k, _a) in zip(feats, FEATURES, strict=True):
        p = f["properties"]
        assert f["geometry"]["type"] == "Point" and f["id"] == p["event_id"]
        lat, lon = offset_point(LAT0, LON0, 90.0, s)
        lon_e, lat_e = f["geometry"]["coordinates"]
        assert math.hypot((lon_e - lon) * 111320 * math.cos(math.radians(lat)), (lat_e - lat) * 111320) < 3.0
        assert p["passes_detected"] == p["passes_over"] == 4 and p["vehicles"] == 2 and p["status"] == "active"
        assert p["segment_id"] is not None and 0 < p["confidence"] <= 1
        assert set(p) >= {"event_id", "kind", "segment_id", "heading_deg", "amplitude_m", "length_m", "severity",
                          "passes_detected", "passes_over", "vehicles", "confidence", "first_seen", "last_seen",
                          "status"}


def test_filters_and_paging(client, admin_token, stored):
    h = bearer(admin_token)

    def ids(**params):
        r = client.get("/v1/events", params={"bbox": BBOX, **params}, headers=h)
        assert r.status_code == 200, r.text
        return [f["properties"]["event_id"] for f in r.json()["features"]]

    assert len(ids(kind="pothole")) == 2 and len(ids(kind="bump,joint")) == 2
    assert len(ids(severity="medium")) == 2 and len(ids(severity="low,high")) == 2
    assert ids(status="gone") == [] and len(ids(status="all")) == 4
    assert ids(min_confidence=1.0) == []
    assert len(ids(updated_since="2026-12-01T00:00:00Z")) == 4 and ids(updated_since="2027-06-01T00:00:00Z") == []
    assert ids(bbox="0,0,1,1") == []
    pages, cursor = [], None
    while True:
        r = client.get("/v1/events", params={"bbox": BBOX, "limit": 3, **({"cursor": cursor} if cursor else {})},
                       headers=h).json()
        pages.append([f["id"] for f in r["features"]])
        cursor = r["next_cursor"]
        if cursor is None:
            break
    assert [len(p) for p in pages] == [3, 1] and sorted(sum(pages, [])) == sorted(ids())


def test_one_event_with_its_detections_newest_first_paged(client, admin_token, stored):
    h = bearer(admin_token)
    eid = client.get("/v1/events", params={"bbox": BBOX}, headers=h).json()["features"][0]["id"]
    r = client.get(f"/v1/events/{eid}", headers=h)
    assert r.status_code == 200
    body = r.json()
    assert body["properties"]["event_id"] == eid and len(body["detections"]) == 4
    times = [d["detected_at"] for d in body["detections"]]
    assert times == sorted(times, reverse=True)
    assert {"detected_at", "pass_id", "amplitude_m", "length_m", "position"} <= set(body["detections"][0])
    page = client.get(f"/v1/events/{eid}", params={"detections_limit": 2, "detections_offset": 1}, headers=h).json()
    assert [d["detected_at"] for d in page["detections"]] == times[1:3]


def test_status_codes(client, admin_token, stored):
    h = bearer(admin_token)
    assert client.get("/v1/events", params={"bbox": BBOX}).status_code == 401
    assert client.get("/v1/events", params={"bbox": BBOX}, headers=bearer("nope")).status_code == 401
    assert client.get("/v1/events/ev-x").status_code == 401
    r = client.get("/v1/events/ev-unknown", headers=h)
    assert r.status_code == 404 and r.headers["content-type"] == "application/problem+json"
    for bad in ({"bbox": "1,2,3"}, {"bbox": BBOX, "kind": "crater"}, {"bbox": BBOX, "severity": "huge"},
                {"bbox": BBOX, "status": "maybe"}, {"bbox": BBOX, "min_confidence": "2"},
                {"bbox": BBOX, "limit": "0"}, {"bbox": BBOX, "limit": "10001"},
                {"bbox": BBOX, "updated_since": "yesterday"}, {}):
        r = client.get("/v1/events", params=bad, headers=h)
        assert r.status_code == 422 and r.headers["content-type"] == "application/problem+json", bad


def test_severity_bands():
    assert [severity(a) for a in (0.001, 0.025, 0.0251, 0.05, 0.0501, 1.0)] == [
        "low", "low", "medium", "medium", "high", "high"]


def test_road_ahead_lists_the_events_in_driving_order_the_model_equal_to_the_database(client, admin_token, stored):
    snap = graph.load_snapshot(client.app.state.db)
    car_s_m = 100.0
    lat, lon = offset_point(LAT0, LON0, 90.0, car_s_m)
    q = dict(lat=lat, lon=lon, heading_deg=90.0, speed_mps=20.0, horizon_m=1200.0, resolution=RES)
    with Session(stored) as s:
        db_answer = service.road_ahead_db(session=s, **q)
    assert walk.road_ahead(snap, **q) == db_answer
    events = [(seg["offset_start_m"], seg["offset_end_m"], e) for seg in db_answer["segments"] for e in seg["events"]]
    offsets = [e["offset_m"] for _a, _b, e in events]
    assert offsets == sorted(offsets) and all(a <= e["offset_m"] <= b for a, b, e in events)
    want = [(s - car_s_m, k) for s, k, _a in FEATURES if s - car_s_m <= db_answer["segments"][-1]["offset_end_m"]]
    assert len(want) >= 3
    assert [e["kind"] for _a, _b, e in events] == [k for _d, k in want]
    for (_a, _b, e), (d, _k) in zip(events, want, strict=True):
        assert abs(e["offset_m"] - d) <= 5.0, (e, d)
    r = client.get("/v1/road-ahead", params={k: v for k, v in q.items() if k != "resolution"},
                   headers=bearer(admin_token))
    assert r.status_code == 200 and all("events" in seg for seg in r.json()["segments"])
    # a gone event leaves road ahead
    gone = events[0][2]["event_id"]
    with Session(stored) as s:
        s.execute(update(RoadEvent).where(RoadEvent.event_id == gone).values(status="gone"))
        s.commit()
        after = service.road_ahead_db(session=s, **q)
    assert gone not in {e["event_id"] for seg in after["segments"] for e in seg["events"]}
    assert walk.road_ahead(graph.refresh_snapshot(client.app.state.db, snap), **q) == after
