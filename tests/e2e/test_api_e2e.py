"""End to end against a real server on a loopback port: a simulated fleet drives a road of known classes.

The road: three ISO 8608 sections, class B, D and C, 600 m each, joined
into one 1800 m profile (each section shifted to start at the height where
the previous one ends), running straight from (57.70 N, 11.97 E) at a
heading of 45 degrees. Three cars with different quarter-car parameters
(the thesis car, a heavier stiffer one, a lighter softer one) drive it twice
each at 16-24 m/s, through the simulator's GPS noise (3 m, 10 s correlated,
1 degree of heading noise); each drive is uploaded in 10 s batches (one car
gzips them), the way a car would, to ``uvicorn app.main:create_app`` started
as a child process with the embedded worker.

What a user of the map and of road-ahead would notice is checked: the class
of each segment, how many passes and cars it pooled, the road ahead in
driving order, and that cutting a drive into out-of-order chunks does not
change the result.

A segment's place on the road is its centre's distance along the route from
the start point (projected on the heading). "Away from a join": the centre is
more than 100 m from a section join and from either end of the road (the
first 100 m hold the car's start transient, the last the road's end).
"""

from __future__ import annotations

import gzip
import json
import math
import random

import httpx
import numpy as np
import pytest

from estimator.vehicle import THESIS_QUARTER_CAR, VehicleModel
from roadahead_sim.drive import simulate_drive
from roadahead_sim.roads import Road, iso8608_road
from roadahead_sim.writer import to_batches
from tests.factories.service import bearer, wait_done

pytestmark = pytest.mark.timeout(300)

START = (57.70, 11.97)  # lat, lon [deg]
HEADING_DEG = 45.0
SECTIONS = (("B", 600.0), ("D", 600.0), ("C", 600.0))  # class, length [m]
JOINS_M = np.cumsum([0.0] + [length for _c, length in SECTIONS])  # 0, 600, 1200, 1800
ROUTE_M = float(JOINS_M[-1])
AWAY_M = 100.0
FS_HZ = 500.0
CHUNK_S = 10.0
EARTH_RADIUS_M = 6371008.8
CARS = (  # label, car, speeds of its two drives [m/s], uploads gzip
    ("sedan", THESIS_QUARTER_CAR, (18.0, 21.0), False),
    ("suv", THESIS_QUARTER_CAR.perturbed(mass_factor=1.3, stiffness_factor=1.2), (20.0, 24.0), True),
    ("compact", THESIS_QUARTER_CAR.perturbed(mass_factor=0.8, stiffness_factor=0.9, damper_factor=0.8),
     (16.0, 22.0), False),
)


# --------------------------------------------------------------------------- geometry


def along_m(lat: float, lon: float) -> float:
    """Distance along the route from the start point, projected on the heading. [m]"""
    north = math.radians(lat - START[0]) * EARTH_RADIUS_M
    east = math.radians(lon - START[1]) * EARTH_RADIUS_M * math.cos(math.radians(START[0]))
    h = math.radians(HEADING_DEG)
    return east * math.sin(h) + north * math.cos(h)


def point_at(distance_m: float) -> tuple[float, float]:
    """(lat, lon) ``distance_m`` along the route."""
    h = math.radians(HEADING_DEG)
    lat = START[0] + math.degrees(distance_m * math.cos(h) / EARTH_RADIUS_M)
    lon = START[1] + math.degrees(distance_m * math.sin(h) / (EARTH_RADIUS_M * math.cos(math.radians(START[0]))))
    return lat, lon


def centre_along_m(feature: dict) -> float:
    (lon1, lat1), (lon2, lat2) = feature["geometry"]["coordinates"][0], feature["geometry"]["coordinates"][-1]
    return along_m((lat1 + lat2) / 2, (lon1 + lon2) / 2)


def section_class(distance_m: float) -> str | None:
    """The class of the section at ``distance_m``, or None near a join or an end."""
    if np.min(np.abs(JOINS_M - distance_m)) <= AWAY_M:
        return None
    k = int(np.searchsorted(JOINS_M, distance_m)) - 1
    return SECTIONS[k][0] if 0 <= k < len(SECTIONS) else None


def route_road(seed: int) -> Road:
    """The three sections' profiles end to end, each shifted to start where the previous one ends."""
    gen = np.random.default_rng(seed)
    parts: list[np.ndarray] = []
    for cls, length in SECTIONS:
        z = iso8608_road(cls, length_m=length, rng=gen).elevation_m
        if parts:
            z = (z - z[0] + parts[-1][-1])[1:]  # the first point is the previous section's last
        parts.append(z)
    z = np.concatenate(parts)
    spacing = SECTIONS[0][1] / (parts[0].size - 1)
    return Road.from_profile(np.arange(z.size) * spacing, z)


# --------------------------------------------------------------------------- the fleet


def post(http: httpx.Client, token: str, batch: dict, *, gzip_body: bool) -> httpx.Response:
    data = json.dumps(batch).encode()
    headers = {**bearer(token), "Content-Type": "application/json"}
    if gzip_body:
        data, headers["Content-Encoding"] = gzip.compress(data, compresslevel=5), "gzip"
    return http.post("/v1/batches", content=data, headers=headers)


def register(http: httpx.Client, admin: str, label: str, car) -> str:
    r = http.post("/v1/vehicle-models", json=VehicleModel(label, car, car).to_dict(), headers=bearer(admin))
    assert r.status_code == 201, r.text
    r = http.post("/v1/vehicles", json={"vehicle_model_id": r.json()["id"], "label": label}, headers=bearer(admin))
    assert r.status_code == 201, r.text
    return r.json()["token"]


def all_features(http: httpx.Client, token: str) -> list[dict]:
    r = http.get("/v1/segments", params={"bbox": "11.9,57.6,12.1,57.8", "limit": 10000}, headers=bearer(token))
    assert r.status_code == 200, r.text
    assert r.json()["next_cursor"] is None
    return r.json()["features"]


class Fleet:
    pass


@pytest.fixture(scope="module")
def road():
    return route_road(seed=2026)


@pytest.fixture(scope="module")
def fleet(live_server, road):
    f = Fleet()
    f.server = live_server
    f.http = httpx.Client(base_url=live_server.url, timeout=60.0)
    admin = live_server.admin_token
    r = f.http.post("/v1/tokens", json={"role": "viewer", "label": "e2e"}, headers=bearer(admin))
    assert r.status_code == 201, r.text
    f.viewer = r.json()["token"]
    f.drives = []  # (car label, trip_id, token, [batch ids])
    uploads = []  # (token, batch, gzip)
    for k, (label, car, speeds, use_gzip) in enumerate(CARS):
        token = register(f.http, admin, label, car)
        for j, speed in enumerate(speeds):
            drive = simulate_drive(car, road, speed_mps=speed, sample_rate_hz=FS_HZ, rng=100 * k + j,
                                   start_lat_lon=START, heading_deg=HEADING_DEG)
            trip = f"{label}-{j}"
            batches = to_batches(drive, CHUNK_S, trip, start_time=f"2026-12-{10 + j:02d}T{8 + k:02d}:00:00.000Z")
            f.drives.append((label, trip, token, [b["batch_id"] for b in batches]))
            uploads.append([(token, b, use_gzip) for b in batches])
    # the cars upload side by side: one chunk of each drive in turn
    for i in range(max(len(u) for u in uploads)):
        for u in uploads:
            if i < len(u):
                token, b, use_gzip = u[i]
                r = post(f.http, token, b, gzip_body=use_gzip)
                assert r.status_code == 202, r.text
    for _label, _trip, token, ids in f.drives:
        wait_done(f.http, token, ids, timeout=150)
    # read once every drive is done: a batch names its segments as they are now, and a later commit's layout
    # can regroup the atoms of an earlier drive's batches (the worker processes drives side by side)
    f.batches = {}
    for _label, _trip, token, ids in f.drives:
        f.batches.update(wait_done(f.http, token, ids, timeout=10))
    f.features = all_features(f.http, f.viewer)
    yield f
    f.http.close()


# --------------------------------------------------------------------------- what the map shows


def test_segment_classes_match_the_road_sections(fleet):
    judged = [(centre_along_m(ft), section_class(centre_along_m(ft)), ft["properties"]["iso_class"])
              for ft in fleet.features]
    judged = [(d, want, got) for d, want, got in judged if want is not None]
    # 1800 m of road, ~100-130 m segments, 100 m kept clear of each join and end: about 8-12 remain
    assert len(judged) >= 8, "too few segments away from the joins"
    right = sum(want == got for _d, want, got in judged)
    accuracy = right / len(judged)
    print(f"\nsegment class accuracy away from joins: {right}/{len(judged)} = {accuracy:.1%}")
    wrong = sorted((round(d), want, got) for d, want, got in judged if want != got)
    assert accuracy >= 0.9, f"wrong: {wrong}"
    # every section is represented
    assert {want for _d, want, _g in judged} == {c for c, _l in SECTIONS}
    # all segments lie on the road and point along it
    for ft in fleet.features:
        assert -60 < centre_along_m(ft) < ROUTE_M + 60
        assert abs((ft["properties"]["heading_deg"] - HEADING_DEG + 180) % 360 - 180) < 30


def test_passes_and_vehicles_are_counted_per_drive_and_car(fleet):
    crossed: dict[str, set] = {}  # segment -> drives that contributed to it
    cars: dict[str, set] = {}
    for label, trip, _token, ids in fleet.drives:
        for bid in ids:
            for s in fleet.batches[bid]["segments"]:
                crossed.setdefault(s["segment_id"], set()).add(trip)
                cars.setdefault(s["segment_id"], set()).add(label)
    props = {ft["properties"]["segment_id"]: ft["properties"] for ft in fleet.features}
    assert set(props) == set(crossed)
    wrong = {sid: (p["passes"], len(crossed[sid]), p["vehicles"], len(cars[sid]))
             for sid, p in props.items() if (p["passes"], p["vehicles"]) != (len(crossed[sid]), len(cars[sid]))}
    assert not wrong, f"(passes, expected, vehicles, expected): {wrong}"
    # on a straight road every drive crosses the segments in the middle of it: 6 passes by 3 cars
    middle = [p for ft, p in ((ft, ft["properties"]) for ft in fleet.features)
              if AWAY_M < centre_along_m(ft) < ROUTE_M - AWAY_M]
    full = [p for p in middle if p["passes"] == len(fleet.drives) and p["vehicles"] == len(CARS)]
    print(f"\nsegments pooling all {len(fleet.drives)} drives: {len(full)}/{len(middle)}")
    assert len(full) >= 0.6 * len(middle)
    # each segment's history holds one entry per pass
    sid = full[0]["segment_id"]
    hist = fleet.http.get(f"/v1/segments/{sid}", headers=bearer(fleet.viewer)).json()["history"]
    assert len(hist) == len(fleet.drives) and len({h["vehicle_id"] for h in hist}) == len(CARS)


# --------------------------------------------------------------------------- road ahead


def _check_sequence(fleet, segments: list[dict]) -> list[float]:
    """Offsets increasing and contiguous, segments in driving order, classes of the sections; their places."""
    assert segments
    by_id = {ft["properties"]["segment_id"]: ft for ft in fleet.features}
    places = [centre_along_m(by_id[s["segment_id"]]) for s in segments]
    assert all(b > a for a, b in zip(places, places[1:], strict=False)), [round(p) for p in places]
    for s in segments:
        assert s["offset_end_m"] > s["offset_start_m"] >= 0
    for a, b in zip(segments, segments[1:], strict=False):
        assert b["offset_start_m"] >= a["offset_end_m"] - 1e-6
        assert b["offset_start_m"] > a["offset_start_m"]
    judged = [(section_class(p), s["iso_class"]) for p, s in zip(places, segments, strict=False) if section_class(p)]
    assert judged and sum(w == g for w, g in judged) >= 0.9 * len(judged), judged
    for s in segments:
        assert s["ride_band"] in ("primary", "secondary", "broadband")
        assert s["damper_hint"] in ("firm", "normal", "soft")
        assert s["passes"] >= 1 and 0 <= s["confidence"] <= 1
    return places


def test_road_ahead_from_the_start_follows_the_route_in_driving_order(fleet):
    r = fleet.http.get("/v1/road-ahead", params=dict(lat=START[0], lon=START[1], heading_deg=HEADING_DEG,
                                                     speed_mps=20, horizon_m=1500), headers=bearer(fleet.viewer))
    assert r.status_code == 200, r.text
    ahead = r.json()
    segs = ahead["segments"]
    assert ahead["matched_segment_id"] == segs[0]["segment_id"]
    assert segs[0]["offset_start_m"] == 0
    places = _check_sequence(fleet, segs)
    # the walk reaches the horizon and the offsets say where the segments are (within a segment's length)
    assert segs[-1]["offset_end_m"] >= 1500 or places[-1] > ROUTE_M - 150
    errors = [abs((s["offset_start_m"] + s["offset_end_m"]) / 2 - p) for s, p in zip(segs, places, strict=False)]
    print(f"\nroad ahead: {len(segs)} segments to {segs[-1]['offset_end_m']:.0f} m, last centre at "
          f"{places[-1]:.0f} m along; offset error median {np.median(errors):.0f} m, max {max(errors):.0f} m")
    assert places[-1] > 1300
    assert max(errors) < 75  # segments are 50-150 m long; before the pass-length fix the drift reached 225 m
    # the classes come in the order of the sections
    order = [c for c, _l in SECTIONS]
    seen = [section_class(p) for p in places if section_class(p)]
    assert [c for i, c in enumerate(seen) if i == 0 or seen[i - 1] != c] == order


def test_road_ahead_along_a_posted_route_gives_the_same_sequence(fleet):
    get = fleet.http.get("/v1/road-ahead", params=dict(lat=START[0], lon=START[1], heading_deg=HEADING_DEG,
                                                       speed_mps=20, horizon_m=1500),
                         headers=bearer(fleet.viewer)).json()["segments"]
    route = [[lon, lat] for lat, lon in (point_at(d) for d in np.arange(0.0, 1501.0, 250.0))]
    r = fleet.http.post("/v1/road-ahead", json={"route": {"type": "LineString", "coordinates": route},
                                                "speed_mps": 20, "horizon_m": 1500}, headers=bearer(fleet.viewer))
    assert r.status_code == 200, r.text
    body = r.json()
    posted = body["segments"]
    assert body["matched_segment_id"] == posted[0]["segment_id"] == get[0]["segment_id"]
    _check_sequence(fleet, posted)
    assert posted[-1]["offset_end_m"] == pytest.approx(1500, abs=1)
    a, b = [s["segment_id"] for s in get], [s["segment_id"] for s in posted]
    extra = [s for s in posted if s["segment_id"] not in set(a)]
    print(f"\nroad ahead by heading: {len(a)} segments; along the posted route: {len(b)}, "
          f"{len(extra)} more (passes {[s['passes'] for s in extra]})")
    # The route sees every segment the heading walk does, in the same order ...
    assert [x for x in b if x in set(a)] == a
    # ... and besides them only the side segments (see test_all_passes_over_a_stretch_land_in_one_segment)
    # that a minority of the passes fell into when GPS noise put a window across an H3 cell border.
    assert all(s["passes"] <= len(fleet.drives) // 2 for s in extra), extra
    assert sum(s["offset_end_m"] - s["offset_start_m"] for s in extra) <= 0.2 * 1500


def test_all_passes_over_a_stretch_land_in_one_segment(fleet):
    middle = [ft["properties"] for ft in fleet.features if AWAY_M < centre_along_m(ft) < ROUTE_M - AWAY_M]
    side = [(round(centre_along_m(ft)), ft["properties"]["passes"]) for ft in fleet.features
            if ft["properties"]["passes"] < len(fleet.drives) and AWAY_M < centre_along_m(ft) < ROUTE_M - AWAY_M]
    print(f"\nside segments in the middle of the road (along m, passes): {side} of {len(middle)}")
    assert not side


def test_the_opposite_direction_is_not_matched(fleet):
    for d in (0.0, 300.0, 900.0, 1500.0):
        lat, lon = point_at(d)
        r = fleet.http.get("/v1/road-ahead", params=dict(lat=lat, lon=lon, heading_deg=HEADING_DEG + 180,
                                                         speed_mps=20), headers=bearer(fleet.viewer))
        assert r.status_code == 200
        assert r.json() == {"matched_segment_id": None, "segments": []}
        # ... while the driven direction is
        r = fleet.http.get("/v1/road-ahead", params=dict(lat=lat, lon=lon, heading_deg=HEADING_DEG, speed_mps=20),
                           headers=bearer(fleet.viewer))
        assert r.json()["matched_segment_id"] is not None
    back = [[lon, lat] for lat, lon in (point_at(d) for d in (1500.0, 750.0, 0.0))]
    r = fleet.http.post("/v1/road-ahead", json={"route": {"type": "LineString", "coordinates": back},
                                                "speed_mps": 20}, headers=bearer(fleet.viewer))
    assert r.status_code == 200 and r.json() == {"matched_segment_id": None, "segments": []}


def test_the_server_reports_the_fleets_batches(fleet):
    text = fleet.http.get("/metrics").text
    n = sum(len(ids) for *_x, ids in fleet.drives)
    assert f'roadahead_batches{{status="done"}} {float(n)}' in text
    assert fleet.http.get("/readyz").json()["status"] == "ready"


# --------------------------------------------------------------------------- how a trip is cut


def test_one_batch_or_shuffled_chunks_give_the_same_segments(live_server_factory, road):
    drive = simulate_drive(THESIS_QUARTER_CAR, road, speed_mps=20.0, sample_rate_hz=FS_HZ, rng=7,
                           start_lat_lon=START, heading_deg=HEADING_DEG, duration_s=85.0)
    whole = to_batches(drive, 1000.0, "whole", start_time="2026-12-12T09:00:00.000Z")
    chunks = to_batches(drive, CHUNK_S, "chunked", start_time="2026-12-12T09:00:00.000Z")
    assert len(whole) == 1 and len(chunks) >= 8
    order = list(chunks)
    random.Random(3).shuffle(order)
    order.sort(key=lambda b: b["seq"] == 0)  # the first chunk arrives last: every other one has to wait
    assert order[-1]["seq"] == 0 and [b["seq"] for b in order] != sorted(b["seq"] for b in order)

    # a chunk waits for its predecessor up to chunk_wait_s: long enough here that none is processed without it
    servers = [live_server_factory(chunk_wait_s=120), live_server_factory(chunk_wait_s=120)]
    results = []
    clients = [httpx.Client(base_url=s.url, timeout=60.0) for s in servers]
    try:
        tokens = [register(c, s.admin_token, "sedan", THESIS_QUARTER_CAR)
                  for c, s in zip(clients, servers, strict=False)]
        assert post(clients[0], tokens[0], whole[0], gzip_body=True).status_code == 202
        for b in order:
            assert post(clients[1], tokens[1], b, gzip_body=False).status_code == 202
        for c, tok, batches in zip(clients, tokens, (whole, chunks), strict=False):
            wait_done(c, tok, [b["batch_id"] for b in batches], timeout=120)
            results.append({ft["properties"]["segment_id"]: ft["properties"] for ft in all_features(c, tok)})
    finally:
        for c in clients:
            c.close()
    one, cut = results
    common = set(one) & set(cut)
    overlap = len(common) / len(set(one) | set(cut))
    diffs = {sid: abs(cut[sid]["gd_n0_m3"] / one[sid]["gd_n0_m3"] - 1.0) for sid in common}
    print(f"\nwhole vs shuffled 10 s chunks: {len(one)} vs {len(cut)} segments, overlap {overlap:.0%}; "
          f"Gd(n0) differences median {np.median(list(diffs.values())):.2%}, max {max(diffs.values()):.2%}")
    assert overlap >= 0.9
    assert max(diffs.values()) <= 0.10, {k: round(v, 3) for k, v in diffs.items() if v > 0.10}
    assert all(one[sid]["iso_class"] == cut[sid]["iso_class"] for sid in common)
    assert all(one[sid]["passes"] == cut[sid]["passes"] == 1 for sid in common)
    # a traversal cut by a chunk boundary is still one pass of the whole length
    assert all(abs(one[sid]["length_m"] - cut[sid]["length_m"]) < 1.0 for sid in common), \
        {sid: (one[sid]["length_m"], cut[sid]["length_m"]) for sid in common}
