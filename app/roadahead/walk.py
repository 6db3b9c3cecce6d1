"""The road ahead: one walk over a source of segments, the read model's snapshot or the database.

Matching: the segments of the car's H3 cell and the ring of ``MATCH_RING`` cells around it that have a
class and a mean heading within ``HEADING_MATCH_DEG`` of the car's (so the opposite direction, about
180 deg off, is never matched); the nearest centre wins, within ``MATCH_RADIUS_M``.

By heading: the walk follows the source's best successor (the most travelled link) at each step until
``horizon_m``, an unknown stretch (no successor, or one without a class) or a segment already visited.
Offsets are metres along the path from the car: the first segment ends where its far half-length ends,
its centre projected on the car's heading; every segment counts at least ``MIN_SEGMENT_LENGTH_M``.

Along a posted route (GeoJSON LineString coordinates, lon-lat): a sample every ``ROUTE_STEP_M`` up to
``horizon_m``, each matched with its leg's bearing; consecutive samples on one segment make a run, a
segment already passed is not listed again, and the first sample off the known road ends the list.

Events: each segment of the answer lists the active road events of its atoms (``app.events``) that lie on the
path ahead, in driving order. An event's ``offset_m`` is its segment centre's distance along the path plus its
position projected on the segment's axis from that centre, held within the segment's offsets. The first centre's
distance is where the offsets put it (half its counted length before its end); each next one adds the distance
between consecutive centres, not the counted lengths: neighbouring segments overlap (a segment's length is the
stretch its passes' windows covered), so the summed lengths run ahead of the road, some 8 m in 250 m on
simulated passes (``tests/service/test_events_repair.py``), more than an event's 5 m. An event of the first
segment behind the car is left out.

``ride_band`` and ``damper_hint`` are :func:`estimator.ride.ride_hints` at the asking car's speed, for all
the answer's segments in one pass.

Constants
---------
========================  ======  =========================================================
``MATCH_RADIUS_M``        120 m   farthest segment centre a car is matched to
``HEADING_MATCH_DEG``     60 deg  largest heading difference matched (``app.segments.service``)
``MATCH_RING``            1       rings of H3 cells around the car's cell that are searched
``MIN_SEGMENT_LENGTH_M``  25 m    least length a segment adds to the offsets
``ROUTE_STEP_M``          20 m    spacing of a posted route's samples
========================  ======  =========================================================

A source (:class:`SegmentSource`) answers four questions; :class:`SegView` is the one shape of a
segment here, built by :func:`segment_view` from a database row or an ORM ``Segment``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from datetime import datetime
from typing import Any, Protocol, cast

import h3
import numpy as np
import orjson

from app.db import iso_utc
from app.events.read import severity
from app.segments.service import EARTH_RADIUS_M, HEADING_MATCH_DEG, POOL_N, heading_diff_deg
from estimator.ride import ride_curve, ride_hints

__all__ = ["MATCH_RADIUS_M", "HEADING_MATCH_DEG", "MATCH_RING", "MIN_SEGMENT_LENGTH_M", "ROUTE_STEP_M",
           "SegmentSource", "SegView", "segment_view", "EventView", "event_view", "walk_heading", "walk_route",
           "ride_bands", "answer", "answer_json", "road_ahead", "road_ahead_json", "road_ahead_route"]

# the walk's constants: the table in the module docstring says what each is
MATCH_RADIUS_M = 120.0
MATCH_RING = 1
MIN_SEGMENT_LENGTH_M = 25.0
ROUTE_STEP_M = 20.0


class Candidate(Protocol):
    """What matching reads of a candidate segment (a :class:`SegView`, an ORM ``Segment``)."""

    @property
    def segment_id(self) -> str: ...
    @property
    def lat(self) -> float: ...
    @property
    def lon(self) -> float: ...
    @property
    def heading_deg(self) -> float: ...
    @property
    def iso_class(self) -> str | None: ...


class SegmentSource(Protocol):
    """Where the walk reads segments from (``graph.Snapshot``, ``service.DatabaseSource``)."""

    def candidates(self, cells: tuple[str, ...]) -> Iterable[Candidate]:
        """The segments in these H3 cells (sorted), in the source's order: the nearest wins, ties to the first.

        Each has at least ``segment_id``, ``lat``, ``lon``, ``heading_deg`` and ``iso_class``.
        """

    def segment(self, segment_id: str) -> SegView | None:
        """The segment of this id, None if there is none."""

    def best_successor(self, segment_id: str) -> str | None:
        """The id of the most travelled link's end from this segment, ties to the smallest id; None if none."""

    def events(self, segment_id: str) -> Sequence[EventView]:
        """The active road events on this segment (any order)."""

    def placements(self, seg: SegView) -> Sequence[Placement]:
        """``event_placements(seg, self.events(seg.segment_id))`` (a source may keep them)."""


class EventView:
    """One active road event as road ahead reads it (immutable once made): built by :func:`event_view`."""

    __slots__ = ("event_id", "lat", "lon", "item", "wire_item")
    event_id: str
    lat: float
    lon: float
    # the answer's item (its keys in the response's order; offset_m set per answer), and the same as the
    # response encodes it
    item: dict[str, object]
    wire_item: dict[str, object]


def event_view(e: Any) -> EventView:
    """An :class:`EventView` of ``e``: anything with the ``road_events`` columns as attributes."""
    v = EventView()
    v.event_id, v.lat, v.lon = e.event_id, e.lat, e.lon
    v.item = {"event_id": e.event_id, "kind": e.kind, "severity": severity(e.amplitude_m), "offset_m": None,
              "amplitude_m": round(e.amplitude_m, 4), "length_m": round(e.length_m, 2), "confidence": e.confidence}
    v.wire_item = {k: _as_sent(x) for k, x in v.item.items()}
    return v


class SegView:
    """One segment as road ahead reads it (immutable once made).

    ``n``, ``logn``, ``logg``: the measured spectrum's usable bins as :func:`estimator.ride.ride_curve`
    gives them; ``static``: the answer's fields that do not depend on the query, in the response's order,
    and ``wire`` the same as the response encodes them; ``fp``: what the read model's change scan compares.
    """

    __slots__ = ("segment_id", "cell", "lat", "lon", "heading_deg", "length_m", "iso_class", "gd_n0_m3",
                 "waviness", "n", "logn", "logg", "static", "wire", "fp")
    # declarations only, the slots hold the values
    segment_id: str
    cell: str
    lat: float
    lon: float
    heading_deg: float
    length_m: float
    iso_class: str | None
    gd_n0_m3: float | None
    waviness: float | None
    n: np.ndarray
    logn: np.ndarray
    logg: np.ndarray
    # segment_id, iso_class, gd_n0_m3, iri_m_per_km, confidence, passes, updated_at (RFC 3339)
    static: tuple[str, str | None, float | None, float | None, float, int, str | None]
    wire: tuple[object, ...]
    fp: tuple[int, int, datetime]  # n_windows, passes, updated_at


#: a walk's path: (segment, start_m, end_m) from the car
WalkPath = list[tuple[SegView, float, float]]


def _as_sent(x: object) -> object:
    """``x`` for orjson so that it writes what Starlette's ``JSONResponse`` (``json.dumps``) would.

    The two spell some floats differently (``6.4e-05`` against ``0.000064``): those go as a pre-encoded
    ``orjson.Fragment`` of ``repr``, which is ``json.dumps``'s spelling. Non-finite floats stay: orjson
    writes ``null`` (``json.dumps`` with ``allow_nan=False`` refuses them).
    """
    if type(x) is float and math.isfinite(x):
        spelled = repr(x).encode()
        if orjson.dumps(x) != spelled:
            return orjson.Fragment(spelled)
    return x


def segment_view(s: Any) -> SegView:
    """A :class:`SegView` of ``s``: anything with the ``segments`` columns as attributes (a row, a ``Segment``)."""
    v = SegView()
    v.segment_id, v.cell, v.lat, v.lon, v.heading_deg, v.length_m = (
        s.segment_id, s.cell, s.lat, s.lon, s.heading_deg, s.length_m)
    v.iso_class, v.gd_n0_m3, v.waviness = s.iso_class, s.gd_n0_m3, s.waviness
    w, ws = np.asarray(s.psd_w, dtype=float), np.asarray(s.psd_wsum, dtype=float)
    ok = w > 0
    v.n, v.logn, v.logg = ride_curve(POOL_N[ok], ws[ok] / w[ok])
    v.static = (s.segment_id, s.iso_class, s.gd_n0_m3, s.iri_m_per_km, round(s.confidence, 3), s.passes,
                iso_utc(s.updated_at))
    v.wire = tuple(_as_sent(x) for x in v.static)
    v.fp = (s.n_windows, s.passes, s.updated_at)
    return v


def _dist_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    x = math.radians(lon2 - lon1) * math.cos(math.radians((lat1 + lat2) / 2))
    y = math.radians(lat2 - lat1)
    return EARTH_RADIUS_M * math.hypot(x, y)


def _bearing_deg(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    x = math.radians(lon2 - lon1) * math.cos(math.radians((lat1 + lat2) / 2))
    y = math.radians(lat2 - lat1)
    return math.degrees(math.atan2(x, y)) % 360.0


def _nearest(src: SegmentSource, lat: float, lon: float, heading_deg: float, resolution: int) -> Candidate | None:
    """The matched candidate (see the module docstring), None when there is none."""
    cells = tuple(sorted(h3.grid_disk(h3.latlng_to_cell(lat, lon, resolution), MATCH_RING)))
    best: Candidate | None = None
    best_d = MATCH_RADIUS_M
    for seg in src.candidates(cells):
        if heading_diff_deg(seg.heading_deg, heading_deg) > HEADING_MATCH_DEG or seg.iso_class is None:
            continue
        d = _dist_m(lat, lon, seg.lat, seg.lon)
        if d < best_d:
            best, best_d = seg, d
    return best


def walk_heading(src: SegmentSource, *, lat: float, lon: float, heading_deg: float, horizon_m: float,
                 resolution: int) -> WalkPath:
    """The path ahead of a car at (``lat``, ``lon``) heading ``heading_deg``: [(segment, start_m, end_m)]."""
    best = _nearest(src, lat, lon, heading_deg, resolution)
    seg = None if best is None else src.segment(best.segment_id)
    if seg is None:
        return []
    along = ((seg.lat - lat) * math.cos(math.radians(heading_deg)) * math.pi / 180 * EARTH_RADIUS_M
             + (seg.lon - lon) * math.sin(math.radians(heading_deg)) * math.pi / 180 * EARTH_RADIUS_M
             * math.cos(math.radians(lat)))
    end = max(0.0, along + max(seg.length_m, MIN_SEGMENT_LENGTH_M) / 2.0)
    path: WalkPath = [(seg, 0.0, end)]
    seen = {seg.segment_id}
    while end < horizon_m:
        nid = src.best_successor(seg.segment_id)
        if nid is None or nid in seen:
            break
        seg = src.segment(nid)
        if seg is None or seg.iso_class is None:
            break
        seen.add(nid)
        start, end = end, end + max(seg.length_m, MIN_SEGMENT_LENGTH_M)
        path.append((seg, start, end))
    return path


def walk_route(src: SegmentSource, *, coordinates: Sequence[Sequence[float]], horizon_m: float,
               resolution: int) -> WalkPath:
    """The path along a planned route (lon-lat positions): [(segment, start_m, end_m)]."""
    pts: list[tuple[float, float, float, float]] = []  # (distance along, lat, lon, heading)
    total = 0.0
    for (lon1, lat1), (lon2, lat2) in zip(coordinates, coordinates[1:], strict=False):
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
    runs: list[tuple[str, float, float]] = []  # (segment id, start, end)
    for i, (dist, lat, lon, hd) in enumerate(pts):
        seg = _nearest(src, lat, lon, hd, resolution)
        if seg is None:
            break  # an unknown stretch ends the list
        # a sample stands for the path up to the next one (closer than ROUTE_STEP_M at a vertex of the route)
        upto = pts[i + 1][0] if i + 1 < len(pts) else dist + ROUTE_STEP_M
        if runs and runs[-1][0] == seg.segment_id:
            runs[-1] = (runs[-1][0], runs[-1][1], upto)
        else:
            if any(r[0] == seg.segment_id for r in runs):
                continue
            runs.append((seg.segment_id, dist, upto))
    path: WalkPath = []
    for sid, start, end in runs:
        seg = src.segment(sid)
        if seg is None:
            break
        path.append((seg, start, min(end, horizon_m, total)))
    return path


def ride_bands(speed_mps: float, segs: Sequence[SegView]) -> list[tuple[str, str]]:
    """(ride band, damper hint) of each segment at ``speed_mps``: ``estimator.ride.ride_hints`` of their curves.

    A segment without a waviness (None or 0) has 2, as everywhere in the service.
    """
    # (the walks keep segments with a class, and a segment with a class has its Gd(n0))
    return ride_hints(speed_mps, cast(list[float], [s.gd_n0_m3 for s in segs]), [s.waviness or 2.0 for s in segs],
                      [(s.n, s.logn, s.logg) for s in segs])


#: One event of a segment placed on the segment's axis: (east x sin(heading), north x cos(heading)) of the
#: event from the segment's point [m], its id, its view. A function of the segment and the event alone.
Placement = tuple[float, float, str, EventView]


def event_placements(seg: SegView, events: Sequence[EventView]) -> tuple[Placement, ...]:
    """The :data:`Placement` of each of ``events`` on ``seg``'s axis (flat earth around the segment's point)."""
    if not events:
        return ()
    cos_lat = math.cos(math.radians(seg.lat))
    hs, hc = math.sin(math.radians(seg.heading_deg)), math.cos(math.radians(seg.heading_deg))
    out = []
    for e in events:
        north = math.radians(e.lat - seg.lat) * EARTH_RADIUS_M
        east = math.radians(e.lon - seg.lon) * EARTH_RADIUS_M * cos_lat
        out.append((east * hs, north * hc, e.event_id, e))
    return tuple(out)


def _events_ahead(lo: float, hi: float, centre: float, first: bool, placements: Sequence[Placement],
                  wire: bool) -> list[dict[str, Any]]:
    """The placed events of a segment on the path from ``lo`` to ``hi`` [m] (its offsets as answered), its centre
    at ``centre`` along the path, in driving order (module docstring); ``first``: the car's segment (an event
    behind the car is left out)."""
    if not placements:
        return []
    placed = []
    for a, b, eid, e in placements:
        along = round(centre + a + b, 1)
        if first and along < lo:
            continue
        placed.append((min(max(along, lo), hi), eid, e))
    placed.sort()  # by offset, then id (ids are unique: the views are never compared)
    return [{**(e.wire_item if wire else e.item), "offset_m": offset} for offset, _eid, e in placed]


def _no_events(seg: SegView) -> Sequence[Placement]:
    return ()


def _answer(path: WalkPath, speed_mps: float, wire: bool,
            events: Callable[[SegView], Sequence[Placement]] = _no_events) -> dict[str, Any]:
    if not path:
        return {"matched_segment_id": None, "segments": []}
    out: list[dict[str, Any]] = []
    first_seg, _first_start, first_end = path[0]
    centre = first_end - max(first_seg.length_m, MIN_SEGMENT_LENGTH_M) / 2.0
    prev: SegView | None = None
    for (seg, start, end), (band, hint) in zip(path, ride_bands(speed_mps, [p[0] for p in path]), strict=False):
        if prev is not None:  # the centres' distance, not the counted lengths (module docstring)
            centre += _dist_m(prev.lat, prev.lon, seg.lat, seg.lon)
        sid, iso, gd, iri, conf, passes, upd = seg.wire if wire else seg.static
        lo, hi = round(start, 1), round(end, 1)
        out.append({"segment_id": sid, "offset_start_m": lo, "offset_end_m": hi,
                    "iso_class": iso, "gd_n0_m3": gd, "iri_m_per_km": iri, "confidence": conf, "passes": passes,
                    "updated_at": upd, "ride_band": band, "damper_hint": hint,
                    "events": _events_ahead(lo, hi, centre, prev is None, events(seg), wire)})
        prev = seg
    return {"matched_segment_id": out[0]["segment_id"], "segments": out}


def answer(path: WalkPath, speed_mps: float,
           events: Callable[[SegView], Sequence[Placement]] = _no_events) -> dict[str, Any]:
    """The answer (``RoadAheadOut``'s fields, in its order) for a path at the car's speed, with each segment's
    ``events`` from ``events`` (a source's :meth:`SegmentSource.placements`; default: none)."""
    return _answer(path, speed_mps, wire=False, events=events)


def answer_json(path: WalkPath, speed_mps: float,
                events: Callable[[SegView], Sequence[Placement]] = _no_events) -> bytes:
    """The answer's body: the bytes ``JSONResponse(RoadAheadOut(**answer(...)).model_dump(mode="json"))`` has.

    Offsets need no care: rounded to 0.1 m and between 0 and 1e16, orjson and ``json.dumps`` spell them alike.
    """
    return orjson.dumps(_answer(path, speed_mps, wire=True, events=events))


def road_ahead(src: SegmentSource, *, lat: float, lon: float, heading_deg: float, speed_mps: float,
               horizon_m: float, resolution: int) -> dict[str, Any]:
    """The road ahead of a car by position and heading, to ``horizon_m`` metres."""
    return answer(walk_heading(src, lat=lat, lon=lon, heading_deg=heading_deg, horizon_m=horizon_m,
                               resolution=resolution), speed_mps, src.placements)


def road_ahead_json(src: SegmentSource, *, lat: float, lon: float, heading_deg: float, speed_mps: float,
                    horizon_m: float, resolution: int) -> bytes:
    """:func:`road_ahead` as the response's body."""
    return answer_json(walk_heading(src, lat=lat, lon=lon, heading_deg=heading_deg, horizon_m=horizon_m,
                                    resolution=resolution), speed_mps, src.placements)


def road_ahead_route(src: SegmentSource, *, coordinates: Sequence[Sequence[float]], speed_mps: float,
                     horizon_m: float, resolution: int) -> dict[str, Any]:
    """The road ahead along a planned route (GeoJSON LineString coordinates, lon-lat)."""
    return answer(walk_route(src, coordinates=coordinates, horizon_m=horizon_m, resolution=resolution), speed_mps,
                  src.placements)
