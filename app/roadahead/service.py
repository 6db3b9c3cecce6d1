"""The road ahead: match the car to a segment, walk successors (or the posted route), hint per segment.

Matching: the segments of the car's H3 cell and its neighbours whose heading
is within ``HEADING_MATCH_DEG``; the nearest centre wins, within
``MATCH_RADIUS_M``. Without a route, the walk follows the most travelled
successor link at each step until ``horizon_m``, an unknown stretch (no
successor) or a segment already visited. Offsets are metres along the path
from the car: the first segment ends where its far half-length ends.
``ride_band`` and ``damper_hint`` come from ``estimator.ride`` at the asking
car's speed.
"""

from __future__ import annotations

import math

import h3
import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.segments.models import Segment, SegmentLink
from app.db import iso_utc
from app.segments.service import EARTH_RADIUS_M, HEADING_MATCH_DEG, POOL_N, heading_diff_deg
from estimator.ride import ride_hint

MATCH_RADIUS_M = 120.0
ROUTE_STEP_M = 20.0


def _dist_m(lat1, lon1, lat2, lon2) -> float:
    x = math.radians(lon2 - lon1) * math.cos(math.radians((lat1 + lat2) / 2))
    y = math.radians(lat2 - lat1)
    return EARTH_RADIUS_M * math.hypot(x, y)


def _bearing_deg(lat1, lon1, lat2, lon2) -> float:
    x = math.radians(lon2 - lon1) * math.cos(math.radians((lat1 + lat2) / 2))
    y = math.radians(lat2 - lat1)
    return math.degrees(math.atan2(x, y)) % 360.0


def match_segment(*, session: Session, lat: float, lon: float, heading_deg: float, resolution: int,
                  cache: dict | None = None) -> Segment | None:
    cells = h3.grid_disk(h3.latlng_to_cell(lat, lon, resolution), 1)
    if cache is not None:
        key = tuple(sorted(cells))
        cands = cache.get(key)
        if cands is None:
            cands = cache[key] = list(session.scalars(select(Segment).where(Segment.cell.in_(cells))))
    else:
        cands = session.scalars(select(Segment).where(Segment.cell.in_(cells))).all()
    best, best_d = None, MATCH_RADIUS_M
    for seg in cands:
        if heading_diff_deg(seg.heading_deg, heading_deg) > HEADING_MATCH_DEG or seg.iso_class is None:
            continue
        d = _dist_m(lat, lon, seg.lat, seg.lon)
        if d < best_d:
            best, best_d = seg, d
    return best


def _entry(seg: Segment, start_m: float, end_m: float, speed_mps: float) -> dict:
    w, ws = np.asarray(seg.psd_w), np.asarray(seg.psd_wsum)
    ok = w > 0
    hint = ride_hint(speed_mps=speed_mps, gd_n0_m3=seg.gd_n0_m3, waviness=seg.waviness or 2.0,
                     n_cycles_per_m=POOL_N[ok], gd_m3=ws[ok] / w[ok])
    return {"segment_id": seg.segment_id, "offset_start_m": round(start_m, 1), "offset_end_m": round(end_m, 1),
            "iso_class": seg.iso_class, "gd_n0_m3": seg.gd_n0_m3, "iri_m_per_km": seg.iri_m_per_km,
            "confidence": round(seg.confidence, 3), "passes": seg.passes,
            "updated_at": iso_utc(seg.updated_at), "ride_band": hint.ride_band,
            "damper_hint": hint.damper_hint}


def road_ahead(*, session: Session, lat: float, lon: float, heading_deg: float, speed_mps: float,
               horizon_m: float, resolution: int) -> dict:
    seg = match_segment(session=session, lat=lat, lon=lon, heading_deg=heading_deg, resolution=resolution)
    if seg is None:
        return {"matched_segment_id": None, "segments": []}
    along = ((seg.lat - lat) * math.cos(math.radians(heading_deg)) * math.pi / 180 * EARTH_RADIUS_M
             + (seg.lon - lon) * math.sin(math.radians(heading_deg)) * math.pi / 180 * EARTH_RADIUS_M
             * math.cos(math.radians(lat)))
    end = max(0.0, along + max(seg.length_m, 25.0) / 2.0)
    out = [_entry(seg, 0.0, end, speed_mps)]
    seen = {seg.segment_id}
    while end < horizon_m:
        link = session.scalars(select(SegmentLink).where(SegmentLink.from_segment_id == seg.segment_id)
                               .order_by(SegmentLink.count.desc(), SegmentLink.to_segment_id)).first()
        if link is None or link.to_segment_id in seen:
            break
        seg = session.get(Segment, link.to_segment_id)
        if seg is None or seg.iso_class is None:
            break
        seen.add(seg.segment_id)
        start, end = end, end + max(seg.length_m, 25.0)
        out.append(_entry(seg, start, end, speed_mps))
    return {"matched_segment_id": out[0]["segment_id"], "segments": out}


#: the database walk: the reference implementation the read model (``app.roadahead.graph``) is tested against
road_ahead_db = road_ahead


def road_ahead_route(*, session: Session, coordinates: list, speed_mps: float, horizon_m: float,
                     resolution: int) -> dict:
    """Along a planned route (GeoJSON LineString coordinates, lon-lat), sampled every ``ROUTE_STEP_M``."""
    pts = []  # (distance along, lat, lon, heading)
    total = 0.0
    for (lon1, lat1), (lon2, lat2) in zip(coordinates, coordinates[1:]):
        d = _dist_m(lat1, lon1, lat2, lon2)
        if d <= 0:
            continue
        hd = _bearing_deg(lat1, lon1, lat2, lon2)
        k = 0.0
        while k < d and total + k <= horizon_m:
            f = k / d
            pts.append((total + k, lat1 + f * (lat2 - lat1), lon1 + f * (lon2 - lon1), hd))
            k += ROUTE_STEP_M
        total += d
        if total > horizon_m:
            break
    cache: dict = {}
    runs: list[list] = []
    for i, (dist, lat, lon, hd) in enumerate(pts):
        seg = match_segment(session=session, lat=lat, lon=lon, heading_deg=hd, resolution=resolution, cache=cache)
        if seg is None:
            break  # an unknown stretch ends the list
        # a sample stands for the path up to the next one (closer than ROUTE_STEP_M at a vertex of the route)
        upto = pts[i + 1][0] if i + 1 < len(pts) else dist + ROUTE_STEP_M
        if runs and runs[-1][0].segment_id == seg.segment_id:
            runs[-1][2] = upto
        else:
            if any(r[0].segment_id == seg.segment_id for r in runs):
                continue
            runs.append([seg, dist, upto])
    out = []
    for seg, start, end in runs:
        out.append(_entry(seg, start, min(end, horizon_m, total), speed_mps))
    return {"matched_segment_id": out[0]["segment_id"] if out else None, "segments": out}
