"""A network of stored segments for the road ahead and the map: parallel straight roads running east.

``roads`` roads 556 m apart (farther than the matching radius and the H3 ring searched), each of
``per_road`` segments of about 100 m, inserted as ``Segment`` rows with their successor links ``k -> k+1``
(counted as the passes) and, every 10th segment, a weaker link to the neighbouring road (a junction the
walk must not take). Each segment has an ISO 8608 class (B to E, changing every ~1 km), Gd(n0),
waviness, IRI, passes, vehicles, confidence, the band, and ``psd_w``/``psd_wsum`` on the pool grid.
``benchmarks/bench_road_ahead.py`` and ``bench_map.py`` load it by the thousands; the road-ahead tests
hold the read model to the database walk on it.

:func:`build_events` adds active road events on those segments (``app.events.models.RoadEvent``), each owned by
the segment's one atom (a ``SegmentAtom`` row per segment, its root, as pooling leaves a segment of one atom),
placed on the segment's axis: what road ahead lists in each segment of its answer.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import math
import random
import time

EARTH_RADIUS_M = 6371008.8
LAT0, LON0 = 57.60, 11.90
ROAD_SPACING_DEG = 0.005  # ~556 m between roads
SEGMENT_M = 100.0
HORIZON_M = 1000.0


def road_lat(r: int) -> float:
    return LAT0 + r * ROAD_SPACING_DEG


def lon_at(lat: float, x_m: float) -> float:
    return LON0 + math.degrees(x_m / (EARTH_RADIUS_M * math.cos(math.radians(lat))))


def build_segments(url: str, *, roads: int, per_road: int, seed: int, h3_resolution: int = 10) -> dict:
    """Insert ``roads x per_road`` segments and their successor links; returns counts and timing."""
    import h3
    import numpy as np
    from sqlalchemy import insert

    from app.db import Database
    from app.segments.models import Segment, SegmentLink
    from app.segments.service import POOL_N
    from estimator import iso8608

    rng = np.random.default_rng(seed)
    class_gd = {c: 16e-6 * 4 ** i for i, c in enumerate("ABCDEFGH")}  # ISO 8608 geometric class means [m^3]
    iri_of = {"B": 1.5, "C": 3.0, "D": 6.0, "E": 12.0}
    now = _dt.datetime.now(_dt.UTC)
    seg_rows, link_rows, ids = [], [], {}
    used: set[str] = set()
    t0 = time.perf_counter()
    for r in range(roads):
        lat_r = road_lat(r)
        cls = None
        for k in range(per_road):
            if k % 10 == 0:
                cls = rng.choice(list("BCDE"))
            x = (k + 0.5) * SEGMENT_M
            lat = lat_r + rng.normal(0, 1.0) / 111_000.0
            lon = lon_at(lat_r, x)
            cell = h3.latlng_to_cell(lat, lon, h3_resolution)
            heading = float(90.0 + rng.normal(0, 2.0))
            base = f"{cell}-{int(heading // 22.5):02d}"
            sid, n = base, 1
            while sid in used:
                n += 1
                sid = f"{base}-{n}"
            used.add(sid)
            ids[(r, k)] = sid
            passes = int(rng.integers(3, 40))
            gd0 = float(class_gd[cls] * rng.lognormal(0.0, 0.3))
            wav = float(rng.normal(2.0, 0.15))
            lo, hi = float(rng.uniform(0.03, 0.06)), float(rng.uniform(1.5, 2.8))
            inband = (POOL_N >= lo) & (POOL_N <= hi)
            w = np.where(inband, passes * rng.uniform(4.0, 12.0, POOL_N.size), 0.0)
            g = gd0 * (POOL_N / 0.1) ** (-wav) * rng.lognormal(0.0, 0.25, POOL_N.size)
            iri = float(iri_of[cls] * rng.lognormal(0.0, 0.2))
            rad = math.radians(heading)
            seg_rows.append(dict(
                segment_id=sid, cell=cell, heading_deg=heading % 360.0, heading_x=math.sin(rad) * passes * 2,
                heading_y=math.cos(rad) * passes * 2, lat=lat, lon=lon, lat_sum=lat * passes * 2,
                lon_sum=lon * passes * 2, n_windows=passes * 2, length_m=float(SEGMENT_M + rng.normal(0, 3.0)),
                psd_wsum=(w * g).tolist(), psd_w=w.tolist(), iri_wsum=iri * passes, iri_w=float(passes),
                log_gd_sum=math.log(gd0) * passes, log_gd_sq_sum=(math.log(gd0) ** 2 + 0.04) * passes,
                passes=passes, vehicles=int(rng.integers(1, min(passes, 12) + 1)),
                iso_class=iso8608.iso_class(gd0),
                gd_n0_m3=gd0, waviness=wav, iri_m_per_km=iri, n_min_cycles_per_m=float(POOL_N[inband].min()),
                n_max_cycles_per_m=float(POOL_N[inband].max()),
                confidence=float(min(1.0, (1 - math.exp(-passes / 3)) * 0.8)),
                updated_at=now - _dt.timedelta(hours=float(rng.uniform(1, 24 * 90)))))
    for r in range(roads):
        for k in range(per_road - 1):
            link_rows.append(dict(from_segment_id=ids[(r, k)], to_segment_id=ids[(r, k + 1)],
                                  count=seg_rows[r * per_road + k]["passes"]))
            if k % 10 == 5 and r + 1 < roads:  # a junction: a few cars turned onto the next road
                link_rows.append(dict(from_segment_id=ids[(r, k)], to_segment_id=ids[(r + 1, k + 1)], count=1))
    db = Database(url)
    with db.session() as s:
        s.execute(insert(Segment), seg_rows)
        s.execute(insert(SegmentLink), link_rows)
        s.commit()
    db.dispose()
    return {"segments": len(seg_rows), "links": len(link_rows), "seconds": time.perf_counter() - t0,
            "bins": int(POOL_N.size)}


EVENT_KINDS = ("pothole", "bump", "joint")


def build_events(url: str, *, per_segment: int, seed: int, h3_resolution: int = 10) -> dict:
    """A root atom for each stored segment and ``per_segment`` active events on it; returns counts and timing.

    The events lie on the segment's axis between 10 % and 90 % of its length (the walk holds an event's
    place within its segment, ``app.roadahead.walk``), 1 m off the axis at most; kind, amplitude (10-80 mm),
    length, confidence and passes drawn with ``seed``.
    """
    import h3
    import numpy as np
    from sqlalchemy import insert, select

    from app.db import Database
    from app.events.models import RoadEvent
    from app.events.service import offset_point
    from app.segments.models import Segment, SegmentAtom

    rng = np.random.default_rng(seed)
    now = _dt.datetime.now(_dt.UTC)
    t0 = time.perf_counter()
    db = Database(url)
    cols = [c.key for c in SegmentAtom.__table__.columns if c.key not in ("atom_id", "parent_id", "trips_bitmap")]
    atom_rows, event_rows = [], []
    with db.session() as s:
        segs = list(s.scalars(select(Segment).order_by(Segment.segment_id)))
        for seg in segs:
            atom_rows.append(dict({k: getattr(seg, k) for k in cols}, atom_id=seg.segment_id, parent_id=None,
                                  trips_bitmap=None))
            start = offset_point(seg.lat, seg.lon, seg.heading_deg, -0.5 * seg.length_m)
            for j in range(per_segment):
                u = seg.length_m * float(rng.uniform(0.1, 0.9))
                lat, lon = offset_point(*offset_point(*start, seg.heading_deg, u), seg.heading_deg + 90.0,
                                        float(rng.uniform(-1.0, 1.0)))
                kind = EVENT_KINDS[int(rng.integers(len(EVENT_KINDS)))]
                passes = int(rng.integers(3, 20))
                seen = now - _dt.timedelta(days=float(rng.uniform(1, 60)))
                event_rows.append(dict(
                    event_id=hashlib.blake2b(f"{seg.segment_id}/{j}".encode(), digest_size=16).hexdigest(),
                    atom_id=seg.segment_id,
                    cell=h3.latlng_to_cell(lat, lon, h3_resolution), kind=kind, status="active", lat=lat, lon=lon,
                    heading_deg=seg.heading_deg, amplitude_m=float(rng.uniform(0.01, 0.08)),
                    length_m=0.0 if kind == "joint" else float(rng.uniform(0.3, 3.0)),
                    confidence=round(float(rng.uniform(0.3, 1.0)), 3), offset_spread_m=float(rng.uniform(0.05, 0.5)),
                    passes_detected=passes, passes_over=passes + int(rng.integers(0, 5)),
                    vehicles=int(rng.integers(1, passes + 1)), first_seen=seen - _dt.timedelta(days=30),
                    last_seen=seen, updated_at=seen))
        for model, rows in ((SegmentAtom, atom_rows), (RoadEvent, event_rows)):
            if rows:  # an empty list would be one insert of no values
                s.execute(insert(model), rows)
        s.commit()
    db.dispose()
    return {"atoms": len(atom_rows), "events": len(event_rows), "seconds": time.perf_counter() - t0}


def make_viewer_token(url: str) -> str:
    from app.db import Database
    from app.vehicles.service import create_viewer_token

    db = Database(url)
    with db.session() as s:
        _row, raw = create_viewer_token(session=s, label="bench")
    db.dispose()
    return raw


def random_queries(n: int, *, roads: int, per_road: int, seed: int) -> list[dict]:
    rng = random.Random(seed)
    x_max = per_road * SEGMENT_M - HORIZON_M - 2 * SEGMENT_M  # the whole horizon is known road
    out = []
    for _ in range(n):
        r = rng.randrange(roads)
        x = rng.uniform(0.0, max(0.0, x_max))
        lat = road_lat(r) + rng.gauss(0, 3.0) / 111_000.0
        out.append({"lat": round(lat, 7), "lon": round(lon_at(road_lat(r), x), 7),
                    "heading_deg": round((90.0 + rng.gauss(0, 5.0)) % 360.0, 2),
                    "speed_mps": round(rng.uniform(10.0, 30.0), 2), "horizon_m": HORIZON_M})
    return out
