"""One walk, two sources (``app.roadahead.walk``): the read model's snapshot and the database answer alike.

The answer's JSON is encoded from dicts (orjson): checked against the fragment encoder the read model had
before (kept here as the reference) and against the response model through Starlette's ``JSONResponse``,
on the benchmark's roads (``tests/factories/network.py``) and on segments made to hold the values the two
encoders could spell apart.
"""

from __future__ import annotations

import json
import math
import random
from datetime import UTC, datetime, timedelta
from types import SimpleNamespace

import orjson
import pytest
from fastapi.responses import JSONResponse
from sqlalchemy import select, update

from app import migrate
from app.db import Database
from app.roadahead import service, walk
from app.roadahead.graph import RoadModel
from app.roadahead.router import RoadAheadOut
from app.segments.models import Segment
from app.segments.service import POOL_N
from tests.factories import network
from tests.factories.services import fresh_postgres_url

ROADS, PER_ROAD, RES = 6, 40, 10


def _js(x) -> str:
    """The former encoder's value (a non-finite float as null)."""
    if isinstance(x, float) and not math.isfinite(x):
        x = None
    return json.dumps(x, ensure_ascii=False, allow_nan=False, separators=(",", ":"))


def former_json(ans: dict) -> bytes:
    """The read model's body as its fragment encoder made it, from the answer's dict."""
    if not ans["segments"]:
        return b'{"matched_segment_id":null,"segments":[]}'
    parts = []
    for e in ans["segments"]:
        head = '{"segment_id":' + _js(e["segment_id"]) + ',"offset_start_m":'
        tail = "".join(f',"{k}":{_js(e[k])}' for k in (
            "iso_class", "gd_n0_m3", "iri_m_per_km", "confidence", "passes", "updated_at")) + ',"ride_band":"'
        parts.append(head + repr(e["offset_start_m"]) + ',"offset_end_m":' + repr(e["offset_end_m"]) + tail
                     + e["ride_band"] + '","damper_hint":"' + e["damper_hint"] + '","events":'
                     + json.dumps(e["events"], separators=(",", ":")) + "}")
    return ('{"matched_segment_id":' + _js(ans["matched_segment_id"]) + ',"segments":[' + ",".join(parts)
            + "]}").encode("utf-8")


def _finite(ans: dict) -> bool:
    return all(not isinstance(x, float) or math.isfinite(x) for e in ans["segments"] for x in e.values())


@pytest.fixture(params=["sqlite", "postgresql"])
def world(request, tmp_path):
    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path / 'ra.db'}"
    else:  # the database source's queries on the production database
        ctx = fresh_postgres_url("roadahead_walk")
        url = ctx.__enter__()
        request.addfinalizer(lambda: ctx.__exit__(None, None, None))
    migrate.upgrade(url)
    network.build_segments(url, roads=ROADS, per_road=PER_ROAD, seed=5)
    db = Database(url)
    # values orjson and json.dumps spell differently (small and large floats), and empty ones
    rng = random.Random(8)
    with db.session() as s:
        for seg in rng.sample(s.scalars(select(Segment).order_by(Segment.segment_id)).all(), 120):
            seg.gd_n0_m3 = rng.choice([2.5e-7, 1.6e-5, 6.4e-05, 9.99e-5, 1e-4, 1.234567e-6, 3e-9, seg.gd_n0_m3])
            seg.iri_m_per_km = rng.choice([None, 1e-5, 0.0, 2e16, 1.5e22, 123456.789, seg.iri_m_per_km])
            seg.confidence = rng.choice([0.0, 1e-4, seg.confidence])
        s.commit()
    model = RoadModel(db, refresh_s=3600)
    model.refresh()
    yield db, model
    db.dispose()


def _queries(n: int, seed: int) -> list[dict]:
    qs = network.random_queries(n, roads=ROADS, per_road=PER_ROAD, seed=seed)
    rng = random.Random(seed)
    for q in qs[: n // 3]:
        q["heading_deg"] = rng.choice([q["heading_deg"], (q["heading_deg"] + 180) % 360, 45.0])
        q["horizon_m"] = rng.choice([10.0, 300.0, 5000.0])
        q["lon"] += rng.choice([0.0, 0.0005, 0.003])
        q["speed_mps"] = rng.choice([q["speed_mps"], 0.5, 100.0])
    return qs


def test_the_body_is_the_former_encoders_and_the_response_models(world):
    db, model = world
    spelled_apart = matched = 0
    for q in _queries(500, seed=12):
        got = model.road_ahead_json(resolution=RES, **q)
        ans = model.road_ahead(resolution=RES, **q)
        assert got == former_json(ans), q
        assert _finite(ans)  # none stored here
        assert got == JSONResponse(RoadAheadOut(**ans).model_dump(mode="json")).body
        with db.session() as s:
            assert ans == service.road_ahead_db(session=s, resolution=RES, **q)
        spelled_apart += got != orjson.dumps(ans)
        matched += bool(ans["segments"])
    assert matched > 300 and spelled_apart > 50  # the spelling matters in many answers


def test_values_spelled_as_json_dumps_does_over_magnitudes():
    """Made-up segments: floats from 1e-12 to 1e22, non-finite ones (null, as before), offsets of 0.1 m."""
    rng = random.Random(3)
    t0 = datetime(2026, 12, 1, tzinfo=UTC)

    def fl():
        return rng.choice([10 ** rng.uniform(-12, 22), rng.uniform(0, 10), 0.0, None, math.nan, math.inf])

    for _ in range(300):
        path, end = [], rng.uniform(0, 100)
        for i in range(rng.randrange(1, 12)):
            g0 = 16e-6 * 4 ** rng.uniform(-3, 6)
            row = SimpleNamespace(segment_id=f"8a{rng.getrandbits(40):x}-{i}", cell="x", lat=57.0, lon=11.0,
                                  heading_deg=90.0, length_m=100.0, iso_class=rng.choice("ABCDEFGH"),
                                  gd_n0_m3=g0, waviness=rng.choice([None, 2.0, 2.7]), iri_m_per_km=fl(),
                                  confidence=rng.choice([rng.random(), 0.0, math.nan]), passes=rng.randrange(1, 10**6),
                                  updated_at=t0 - timedelta(seconds=rng.uniform(0, 1e8)),
                                  psd_w=[1.0] * POOL_N.size, psd_wsum=[g0 * (n / 0.1) ** -2 for n in POOL_N],
                                  n_windows=1)
            v = walk.segment_view(row)
            start, end = end, end + rng.uniform(0.01, 300)
            path.append((v, start, end))
        speed = rng.uniform(0.5, 100)
        ans = walk.answer(path, speed)
        body = walk.answer_json(path, speed)
        assert body == former_json(ans)
        assert orjson.loads(body) == json.loads(former_json(ans))
        if _finite(ans):
            assert body == JSONResponse(RoadAheadOut(**ans).model_dump(mode="json")).body
    assert walk.answer_json([], 20.0) == former_json(walk.answer([], 20.0))


def test_offsets_need_no_care():
    """Every offset of 0.1 m to 100 km: orjson writes it as json.dumps does."""
    xs = [round(k / 10, 1) for k in range(1_000_001)]
    assert orjson.dumps(xs) == json.dumps(xs, separators=(",", ":")).encode()


def _routes(n: int, seed: int) -> list[tuple[list, float, float]]:
    rng = random.Random(seed)
    out = []
    for _ in range(n):
        r, x = rng.randrange(ROADS), rng.uniform(-300.0, PER_ROAD * network.SEGMENT_M)
        coords = []
        for _k in range(rng.randrange(2, 7)):
            coords.append([network.lon_at(network.road_lat(r), x), network.road_lat(r) + rng.gauss(0, 4.0) / 111_000.0])
            x += rng.choice([1, 1, 1, -1]) * rng.uniform(5.0, 600.0)
            if rng.random() < 0.15:
                r = min(ROADS - 1, r + 1)  # over to the next road: off the known road between them
        out.append((coords, rng.uniform(1.0, 40.0), rng.choice([100.0, 1000.0, 5000.0])))
    return out


def test_a_route_walks_alike_on_the_snapshot_and_the_database(world):
    db, model = world
    matched = 0
    for coords, speed, horizon in _routes(200, seed=4):
        with db.session() as s:
            ref = service.road_ahead_route(session=s, coordinates=coords, speed_mps=speed, horizon_m=horizon,
                                           resolution=RES)
        got = walk.road_ahead_route(model.snap, coordinates=coords, speed_mps=speed, horizon_m=horizon,
                                    resolution=RES)
        assert got == ref and repr(got) == repr(ref)
        matched += bool(ref["segments"])
    assert matched > 100


def test_both_sources_answer_the_three_questions_alike(world):
    db, model = world
    snap = model.snap
    with db.session() as s:
        src = service.DatabaseSource(s)
        for sid, v in snap.by_id.items():
            assert src.best_successor(sid) == snap.best_successor(sid)
            d = src.segment(sid)
            plain = [k for k in walk.SegView.__slots__ if k not in ("n", "logn", "logg", "wire")]
            assert [getattr(d, k) for k in plain] == [getattr(v, k) for k in plain]
            assert orjson.dumps(d.wire) == orjson.dumps(v.wire)
            assert (d.n.tolist(), d.logn.tolist(), d.logg.tolist()) == (v.n.tolist(), v.logn.tolist(),
                                                                       v.logg.tolist())
        # the same candidates; their order within a cell is the database's (PostgreSQL: any), which decides only
        # between two at exactly the same distance
        for cell in snap.by_cell:
            cells = (cell,)
            assert sorted(c.segment_id for c in src.candidates(cells)) == sorted(
                c.segment_id for c in snap.candidates(cells))
        assert src.segment("no-such-segment") is None and snap.segment("no-such-segment") is None
        assert src.best_successor("no-such-segment") is None and snap.best_successor("no-such-segment") is None


def test_a_segment_without_a_class_ends_the_walk_on_both(world):
    db, model = world
    qs = network.random_queries(60, roads=ROADS, per_road=PER_ROAD, seed=2)
    with db.session() as s:
        paths = [service.road_ahead_db(session=s, resolution=RES, **q)["segments"] for q in qs]
    cut = {p[3]["segment_id"] for p in paths if len(p) > 4}
    t = Segment.__table__
    with db.engine.begin() as c:  # n_windows moves, as pooling moves it: the change check sees it
        c.execute(update(t).where(t.c.segment_id.in_(cut)).values(iso_class=None, n_windows=t.c.n_windows + 1))
    model.refresh()
    shorter = 0
    for q, before in zip(qs, paths, strict=False):
        with db.session() as s:
            ref = service.road_ahead_db(session=s, resolution=RES, **q)
        assert model.road_ahead(resolution=RES, **q) == ref
        assert not cut & {e["segment_id"] for e in ref["segments"]}
        shorter += len(ref["segments"]) < len(before)
    assert shorter >= len(cut)
