"""Road events in the database: a chunk's detections stored with its windows, and pooled where they landed.

Seam with the estimator: :func:`detections_of` takes a trip processor's completed detections
(``TripProcessor.take_events()``, when the processor has it) as :class:`DetectionRecord`; processing passes them
with the chunk's windows to :meth:`EventWrites.add_chunk`, and :meth:`EventWrites.finish` writes them and pools,
in the transaction that pools the windows and marks the batch done (so a batch counts once).

Where an event belongs
----------------------
A detection goes with the H3 cell of its position and the direction bucket of its heading
(``app.segments.key``), as a window does. A fixed partition would cut the detections of a feature near a cell
border (GPS noise of a few metres) into two events; so an atom key ``K`` = (cell ``c``, bucket ``b``) pools the
detections of ``c`` *and its ring-1 cells* whose heading lies within ``NEAR_BUCKET_DEG`` of the bucket's centre,
projected on one axis (origin the centre of ``c``, direction the circular mean of those detections' headings),
with :func:`app.events.pooling.pool_events`, and keeps the events whose pooled position and heading have the key
``K`` (the owner). Each event is owned by exactly one key. (A cluster whose members' box, in the key's frame,
lies further from the cell's centre than its vertices is not pooled for that key: its pooled point, medians of
its members, lies in that box and so outside the cell; ``tests/service/test_event_store.py`` holds the events
equal to pooling every cluster.) A batch pools again the keys of ring 1 around every
cell it stored a detection or a pass span in (every key whose input changed), and replaces their events: the
stored events are a function of the stored detections and spans, whatever the order of the batches.

Passes: a pass is a trip of a car (``pass_id`` = a hash of vehicle and trip, so a detection's pass id does not
name the car). Its spans (:class:`app.events.models.EventPassSpan`) are the stretches its windows covered, one
per run of windows of one atom key; a pass is over an event's offset when one of its spans, projected on the
axis, holds it. (A trip that drives the same stretch twice in one direction is one pass there.)
"""

from __future__ import annotations

import functools
import hashlib
import math
import statistics
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any, Protocol

import h3
import numpy as np
from sqlalchemy import bindparam, delete, insert, select, update
from sqlalchemy.orm import Session

from app.events.models import EventDetection, EventPassSpan, RoadEvent
from app.events.pooling import Detection, PassIndex, PooledEvent, cluster_indices, pass_medians, pool_cluster
from app.segments.key import BUCKET_WIDTH_DEG, BUCKETS, bucket_centre_deg, segment_key
from app.segments.layout import EARTH_RADIUS_M, heading_diff_deg

#: Detections and spans whose heading lies within this of a bucket's centre are pooled for it: the bucket's
#: half width plus the heading noise of a pass (a bucket's own detections always; the opposite direction never,
#: at least 150 deg away). [deg]
NEAR_BUCKET_DEG = BUCKET_WIDTH_DEG / 2.0 + 22.5
_IN_CHUNK = 500
#: Beyond its vertices' distance from its centre, plus this, a point is not in a cell whatever the projection:
#: a pooled event is placed on a flat earth and found in H3's cells, which differ from it by far less. [m]
CELL_SLACK_M = 5.0


@dataclass(frozen=True, slots=True)
class DetectionRecord:
    """One detected feature of one pass, as processing receives it (the estimator's event, field by field)."""

    kind: str
    distance_m: float  # along the trip [m]
    center_time_s: float  # trip time when the tyre was at its centre [s]
    lat: float | None
    lon: float | None
    heading_deg: float | None
    amplitude_m: float
    length_m: float
    speed_mps: float
    score: float

    @classmethod
    def of(cls, event: Any) -> DetectionRecord:
        """The record of anything with these fields as attributes (the estimator's ``RoadEvent``)."""
        return cls(**{name: getattr(event, name) for name in cls.__slots__})


def detections_of(processor: object) -> tuple[DetectionRecord, ...]:
    """The detections ``processor`` completed since it was last asked (none when it does not detect events)."""
    take: Callable[[], Iterable[Any]] | None = getattr(processor, "take_events", None)
    return () if take is None else tuple(DetectionRecord.of(e) for e in take())


class WindowLike(Protocol):
    """What a pass span reads of a window (``estimator.windows.Window``)."""

    @property
    def start_m(self) -> float: ...
    @property
    def end_m(self) -> float: ...
    @property
    def center_time_s(self) -> float: ...
    @property
    def lat(self) -> float | None: ...
    @property
    def lon(self) -> float | None: ...
    @property
    def heading_deg(self) -> float | None: ...


@dataclass(frozen=True, slots=True)
class CornerEvents:
    """One corner of one chunk: its detections, its windows (the pass's spans come from the counting corner's),
    and the clock that turns its trip times into absolute ones."""

    corner: str
    detections: Sequence[DetectionRecord]
    windows: Sequence[WindowLike]
    time_of: Callable[[float], datetime]  # trip time [s] -> aware datetime


def pass_id_of(vehicle_id: str, trip_id: str) -> str:
    """The pass id of a trip: a stable hash, which names no car."""
    return hashlib.blake2b(f"{vehicle_id}\x00{trip_id}".encode(), digest_size=12).hexdigest()


def offset_point(lat: float, lon: float, heading_deg: float, distance_m: float) -> tuple[float, float]:
    """The point ``distance_m`` from (lat, lon) along ``heading_deg`` (flat earth, < 1 km)."""
    rad = math.radians(heading_deg)
    dlat = distance_m * math.cos(rad) / EARTH_RADIUS_M
    dlon = distance_m * math.sin(rad) / (EARTH_RADIUS_M * math.cos(math.radians(lat)))
    return lat + math.degrees(dlat), lon + math.degrees(dlon)


def along_across_m(lat0: float, lon0: float, heading_deg: float, lat: float, lon: float) -> tuple[float, float]:
    """(along, across) of (lat, lon) from (lat0, lon0) on the axis ``heading_deg``, in metres (flat earth)."""
    north = math.radians(lat - lat0) * EARTH_RADIUS_M
    east = math.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    rad = math.radians(heading_deg)
    return east * math.sin(rad) + north * math.cos(rad), east * math.cos(rad) - north * math.sin(rad)


def circular_mean_deg(headings: Iterable[float]) -> float:
    x = y = 0.0
    for h in headings:
        x += math.sin(math.radians(h))
        y += math.cos(math.radians(h))
    return math.degrees(math.atan2(x, y)) % 360.0


@dataclass
class EventWrites:
    """The detection and span rows of one transaction's chunks, written and pooled by :meth:`finish`."""

    h3_resolution: int
    detections: list[dict[str, Any]] = field(default_factory=list)
    spans: list[dict[str, Any]] = field(default_factory=list)

    def add_chunk(self, *, batch_id: str, vehicle_id: str, trip_id: str, corners: Sequence[CornerEvents],
                  pass_corner: str, index_tag: str = "") -> None:
        """One chunk's corners: every corner's detections, and the spans of ``pass_corner``'s windows.

        A detection without a position or heading cannot be placed on a road: it is not stored. Its id is
        ``<batch_id>:<corner>:<index_tag><i>`` (a closed trip's last stretch: ``index_tag`` "end", beside the
        detections of the batch it is attached to).
        """
        pid = pass_id_of(vehicle_id, trip_id)
        for c in corners:
            for i, d in enumerate(c.detections):
                if d.lat is None or d.lon is None or d.heading_deg is None:
                    continue
                self.detections.append(dict(
                    detection_id=f"{batch_id}:{c.corner}:{index_tag}{i}", event_id=None, batch_id=batch_id,
                    vehicle_id=vehicle_id, pass_id=pid, corner=c.corner,
                    cell=h3.latlng_to_cell(d.lat, d.lon, self.h3_resolution), lat=d.lat, lon=d.lon,
                    heading_deg=d.heading_deg % 360.0, distance_m=d.distance_m, detected_at=c.time_of(d.center_time_s),
                    kind=d.kind, amplitude_m=d.amplitude_m, length_m=d.length_m, speed_mps=d.speed_mps,
                    score=d.score))
            if c.corner == pass_corner:
                self.spans += _spans(c, batch_id=batch_id, vehicle_id=vehicle_id, pass_id=pid,
                                     h3_resolution=self.h3_resolution)

    def store(self, session: Session) -> set[str]:
        """Write the rows; returns the cells they landed in (to pool: :func:`repool`)."""
        if self.detections:
            session.execute(insert(EventDetection.__table__), self.detections)
        if self.spans:
            session.execute(insert(EventPassSpan.__table__), self.spans)
        cells = {r["cell"] for r in self.detections} | {r["cell"] for r in self.spans}
        self.detections, self.spans = [], []
        return cells

    def finish(self, session: Session) -> int:
        """Write the rows and pool the events where they landed; returns the number of events rewritten."""
        cells = self.store(session)
        return repool(session, cells, self.h3_resolution) if cells else 0


def _spans(c: CornerEvents, *, batch_id: str, vehicle_id: str, pass_id: str,
           h3_resolution: int) -> list[dict[str, Any]]:
    """The pass spans of a corner's windows: one per run of consecutive windows of one atom key."""
    runs: list[tuple[str, str, list[WindowLike]]] = []
    for w in c.windows:
        if w.lat is None or w.lon is None or w.heading_deg is None:
            continue
        cell = h3.latlng_to_cell(w.lat, w.lon, h3_resolution)
        key = segment_key(cell, w.heading_deg)
        if runs and runs[-1][0] == key:
            runs[-1][2].append(w)
        else:
            runs.append((key, cell, [w]))
    out = []
    for _key, cell, ws in runs:
        first, last = ws[0], ws[-1]
        assert first.lat is not None and first.lon is not None and first.heading_deg is not None
        assert last.lat is not None and last.lon is not None and last.heading_deg is not None
        a = offset_point(first.lat, first.lon, first.heading_deg, -(first.end_m - first.start_m) / 2.0)
        b = offset_point(last.lat, last.lon, last.heading_deg, (last.end_m - last.start_m) / 2.0)
        out.append(dict(batch_id=batch_id, pass_id=pass_id, vehicle_id=vehicle_id, cell=cell,
                        heading_deg=circular_mean_deg(w.heading_deg for w in ws if w.heading_deg is not None),
                        start_lat=a[0], start_lon=a[1], end_lat=b[0], end_lon=b[1],
                        passed_at=c.time_of(first.center_time_s)))
    return out


_D = EventDetection.__table__
_P = EventPassSpan.__table__
_E = RoadEvent.__table__
_SET_EVENT = update(_D).where(_D.c.detection_id == bindparam("k_id")).values(event_id=bindparam("k_event"))


def _rows_in_cells(session: Session, table: Any, cells: Sequence[str]) -> list[Any]:
    out: list[Any] = []
    for i in range(0, len(cells), _IN_CHUNK):
        out += session.execute(select(table).where(table.c.cell.in_(cells[i:i + _IN_CHUNK]))).all()
    return out


@dataclass(frozen=True, slots=True)
class OwnedEvent:
    key: str
    cell: str
    lat: float
    lon: float
    heading_deg: float
    pooled: PooledEvent


@dataclass(frozen=True)
class _Columns:
    """Rows of detections or pass spans with their coordinates as arrays, for the projections of many frames:
    ``lat``/``lon`` the detection's point or the span's start, ``lat1``/``lon1`` the span's end (a detection's
    point again); ``ids`` the detections' ids (none for spans), ``pass_ids``, and ``times`` the spans' (none for
    detections: a pooled detection's time is read from its row) as lists."""

    rows: Sequence[Any]
    heading: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    lat1: np.ndarray
    lon1: np.ndarray
    ids: Sequence[str]
    pass_ids: Sequence[str]
    times: Sequence[datetime]

    @classmethod
    def of_detections(cls, rows: Sequence[Any]) -> _Columns:
        a = np.array([(r.heading_deg, r.lat, r.lon) for r in rows], dtype=float).reshape(-1, 3).T
        return cls(rows, a[0], a[1], a[2], a[1], a[2], [r.detection_id for r in rows], [r.pass_id for r in rows], [])

    @classmethod
    def of_spans(cls, rows: Sequence[Any]) -> _Columns:
        a = np.array([(r.heading_deg, r.start_lat, r.start_lon, r.end_lat, r.end_lon) for r in rows],
                     dtype=float).reshape(-1, 5).T
        return cls(rows, a[0], a[1], a[2], a[3], a[4], [], [r.pass_id for r in rows], [r.passed_at for r in rows])

    def near(self, idx: np.ndarray, centre_deg: float) -> np.ndarray:
        """The indices of ``idx`` whose heading lies within ``NEAR_BUCKET_DEG`` of ``centre_deg``."""
        out: np.ndarray = idx[heading_diff_deg(self.heading[idx], centre_deg) <= NEAR_BUCKET_DEG]
        return out


@functools.lru_cache(maxsize=4096)
def _cell_radius_m(cell: str) -> float:
    """The largest distance from ``cell``'s centre to its boundary's vertices [m] (flat earth, as the frames)."""
    lat0, lon0 = h3.cell_to_latlng(cell)
    b = np.array(h3.cell_to_boundary(cell), dtype=float)
    u, v = _along_across(lat0, lon0, 0.0, b[:, 0], b[:, 1])
    return float(np.hypot(u, v).max())


def _box_distance_m(along_m: Sequence[float] | np.ndarray, across_m: Sequence[float] | np.ndarray) -> float:
    """The distance from the frame's origin to the box of the points (along, across) [m] (0 inside it)."""
    if isinstance(along_m, np.ndarray) and isinstance(across_m, np.ndarray):
        u0, u1, v0, v1 = float(along_m.min()), float(along_m.max()), float(across_m.min()), float(across_m.max())
    else:
        u0, u1, v0, v1 = min(along_m), max(along_m), min(across_m), max(across_m)
    return math.hypot(max(u0, -u1, 0.0), max(v0, -v1, 0.0))


def _along_across(lat0: float, lon0: float, heading_deg: float, lat: np.ndarray,
                  lon: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`along_across_m` of many points: the same operations in the same order, so the same numbers."""
    north = np.radians(lat - lat0) * EARTH_RADIUS_M
    east = np.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    rad = math.radians(heading_deg)
    return east * math.sin(rad) + north * math.cos(rad), east * math.cos(rad) - north * math.sin(rad)


def pool_key(cell: str, bucket: int, detections: Sequence[Any], spans: Sequence[Any],
             h3_resolution: int) -> list[OwnedEvent]:
    """The events atom key (``cell``, ``bucket``) owns, from the detections and spans of its ring 1 (rows)."""
    d, p = _Columns.of_detections(detections), _Columns.of_spans(spans)
    return _pool_key(cell, bucket, d, np.arange(len(detections)), p, np.arange(len(spans)), h3_resolution)


def _pool_key(cell: str, bucket: int, d: _Columns, d_idx: np.ndarray, p: _Columns, p_idx: np.ndarray,
              h3_resolution: int) -> list[OwnedEvent]:
    """:func:`pool_key` on the rows ``d_idx`` of ``d`` and ``p_idx`` of ``p``.

    Clustered on columns; a cluster's point is placed first, as :func:`pool_cluster` places it, and only a
    cluster whose point the key owns is pooled: its :class:`Detection` and :class:`PassOver` objects made, and
    the key's spans projected (most of a key's rows are its neighbours' and every pass leaves spans: this keeps
    a key's cost from growing with them).
    """
    centre = bucket_centre_deg(cell, bucket)
    near = d.near(d_idx, centre)
    if not near.size:
        return []
    key = segment_key(cell, centre)
    axis = circular_mean_deg(sorted(d.heading[near].tolist()))
    lat0, lon0 = h3.cell_to_latlng(cell)
    along_a, across_a = _along_across(lat0, lon0, axis, d.lat[near], d.lon[near])
    reach_m = _cell_radius_m(cell) + CELL_SLACK_M
    if _box_distance_m(along_a, across_a) > reach_m:  # no cluster's box (below) can reach the cell either
        return []
    rows = near.tolist()
    along, across = along_a.tolist(), across_a.tolist()
    ids = [d.ids[i] for i in rows]
    groups = [g for g in cluster_indices(along, ids, [d.pass_ids[i] for i in rows])
              # the pooled point (medians) lies in the box of its members': a box that cannot reach the cell makes
              # an event the key does not own, so it is not pooled here
              if _box_distance_m([along[k] for k in g], [across[k] for k in g]) <= reach_m]
    if not groups:
        return []
    over: PassIndex | None = None
    out = []
    for g in groups:
        # where the event would lie, as pool_cluster places it (its offset from pass_medians; the median across):
        # a cluster whose point falls in another key is not pooled for this one
        offset = statistics.median(pass_medians([along[k] for k in g], [d.pass_ids[rows[k]] for k in g]))
        mid = statistics.median(across[k] for k in g)
        lat, lon = offset_point(lat0, lon0, axis, offset)
        lat, lon = offset_point(lat, lon, (axis + 90.0) % 360.0, mid)
        heading = circular_mean_deg(sorted(d.heading[[rows[k] for k in g]].tolist()))
        home = h3.latlng_to_cell(lat, lon, h3_resolution)
        if segment_key(home, heading) != key:
            continue
        if over is None:  # the key's passes, on its axis
            sp = p.near(p_idx, centre)
            a, _ = _along_across(lat0, lon0, axis, p.lat[sp], p.lon[sp])
            b, _ = _along_across(lat0, lon0, axis, p.lat1[sp], p.lon1[sp])
            sp_rows = sp.tolist()
            over = PassIndex.of_columns([p.pass_ids[i] for i in sp_rows], [p.times[i] for i in sp_rows],
                                        np.minimum(a, b), np.maximum(a, b))
        members = []
        for k in g:
            r = d.rows[rows[k]]
            members.append(Detection(detection_id=ids[k], offset_m=along[k], time=r.detected_at, pass_id=r.pass_id,
                                     vehicle_id=r.vehicle_id, kind=r.kind, amplitude_m=r.amplitude_m,
                                     length_m=r.length_m))
        ev = pool_cluster(members, over)
        out.append(OwnedEvent(key=key, cell=home, lat=lat, lon=lon, heading_deg=heading, pooled=ev))
    return out


def repool(session: Session, cells: set[str], h3_resolution: int) -> int:
    """Pool again every atom key of ring 1 around ``cells`` and replace their events; returns how many are written."""
    homes = sorted({c for cell in cells for c in h3.grid_disk(cell, 1)})
    ring = sorted({c for home in homes for c in h3.grid_disk(home, 1)})
    d_rows, p_rows = _rows_in_cells(session, _D, ring), _rows_in_cells(session, _P, ring)
    d_of_cell: dict[str, list[int]] = defaultdict(list)
    p_of_cell: dict[str, list[int]] = defaultdict(list)
    for i, r in enumerate(d_rows):
        d_of_cell[r.cell].append(i)
    for i, r in enumerate(p_rows):
        p_of_cell[r.cell].append(i)
    d, p = _Columns.of_detections(d_rows), _Columns.of_spans(p_rows)
    keys: list[str] = []
    owned: dict[str, OwnedEvent] = {}
    for home in homes:
        disk = sorted(h3.grid_disk(home, 1))
        d_idx = np.array([i for c in disk for i in d_of_cell.get(c, ())], dtype=np.intp)
        p_idx = np.array([i for c in disk for i in p_of_cell.get(c, ())], dtype=np.intp)
        for b in range(BUCKETS):
            keys.append(segment_key(home, bucket_centre_deg(home, b)))
            for ev in _pool_key(home, b, d, d_idx, p, p_idx, h3_resolution) if d_idx.size else ():
                owned.setdefault(ev.pooled.event_id, ev)  # (one owner; a tie of two frames: the first key)
    for i in range(0, len(keys), _IN_CHUNK):
        session.execute(delete(_E).where(_E.c.atom_id.in_(keys[i:i + _IN_CHUNK])))
    ids = sorted(owned)
    for i in range(0, len(ids), _IN_CHUNK):
        session.execute(delete(_E).where(_E.c.event_id.in_(ids[i:i + _IN_CHUNK])))
    if owned:
        session.execute(insert(_E), [_event_row(owned[i]) for i in ids])
        session.execute(_SET_EVENT, [{"k_id": d, "k_event": i} for i in ids for d in owned[i].pooled.detection_ids])
    return len(owned)


def _event_row(o: OwnedEvent) -> dict[str, Any]:
    e = o.pooled
    return dict(event_id=e.event_id, atom_id=o.key, cell=o.cell, kind=e.kind, status=e.status, lat=o.lat, lon=o.lon,
                heading_deg=o.heading_deg, amplitude_m=e.amplitude_m, length_m=e.length_m, confidence=e.confidence,
                offset_spread_m=e.offset_spread_m, passes_detected=e.passes_detected, passes_over=e.passes_over,
                vehicles=e.vehicles, first_seen=e.first_seen, last_seen=e.last_seen, updated_at=e.last_pass)
