"""An in-memory read model for ``GET /v1/road-ahead``: segments by cell, the best successor of each, the PSDs.

A :class:`Snapshot` is a segment source for the walk (``app.roadahead.walk``), as the database is
(``service.DatabaseSource``, the reference; the answers of the two are pinned equal by
``tests/service/test_road_ahead_model.py``): the same answers without a query per request.

Freshness
---------
* A change check every ``refresh_s`` (1 s) in a daemon thread: ``count(*)``, ``max(updated_at)`` and
  ``sum(n_windows)`` of ``segments`` and ``count(*)``, ``sum(count)`` of ``segment_links``. Every pooled window
  adds one to its segment's ``n_windows``, so a pooled pass always changes the check (``updated_at`` alone does
  not: it is the data's time, and a late batch does not advance it).
* When it differs, an incremental refresh: one light scan of ``(segment_id, n_windows, passes, updated_at)``
  finds the changed, new and removed segments; only those rows are read in full (the links are re-read when
  their check changed). The new snapshot is built copy-on-write and swapped in one assignment, so a request
  always reads one consistent snapshot.
* Read-your-writes in this process: ``Database`` counts the commits that touched segments or links
  (``Database.write_seq``); a request that sees a count the model has not caught up with refreshes first (a
  no-op when nothing changed). Writes from other processes (Celery workers) are visible within about
  ``refresh_s`` plus one refresh.

* Road events: the active events by segment, re-read whole when their check (``count(*)``,
  ``max(updated_at)``, ``sum(passes_over)`` and the active count of ``road_events``, and ``count(*)`` of
  ``event_detections``: a pooling that rewrote an event stored a detection or a pass span) or the segments'
  check changed (a regrouping moves atoms, and their events, to another segment). A row read again unchanged
  keeps its view (the previous snapshot's, by row): building the views is most of a read's cost (a cProfile of
  the 20,000 events of ``benchmarks/bench_road_ahead.py``), fetching the rows the rest.

Stalls: a full load happens only at start (then ``gc.freeze()``, so the collector does not walk the 10,000
segments on every full collection); later refreshes read only what changed.
"""

from __future__ import annotations

import gc
import logging
import threading
import time
from typing import TYPE_CHECKING, Any

from sqlalchemy import func, select

from app.events.models import EventDetection, RoadEvent
from app.roadahead import walk
from app.roadahead.walk import EventView, Placement, SegView, event_placements, event_view, segment_view
from app.segments.models import Segment, SegmentAtom, SegmentLink

if TYPE_CHECKING:
    from sqlalchemy import Connection

    from app.db import Database

    #: What :func:`change_check` reads: the rows of segments', links' and events' counts and sums.
    ChangeCheck = tuple[tuple[Any, ...], tuple[Any, ...], tuple[Any, ...]]

log = logging.getLogger(__name__)

REFRESH_S = 1.0

_T = Segment.__table__
_L = SegmentLink.__table__
_COLS = (_T.c.segment_id, _T.c.cell, _T.c.lat, _T.c.lon, _T.c.heading_deg, _T.c.length_m, _T.c.iso_class,
         _T.c.gd_n0_m3, _T.c.waviness, _T.c.iri_m_per_km, _T.c.confidence, _T.c.passes, _T.c.updated_at,
         _T.c.psd_w, _T.c.psd_wsum, _T.c.n_windows)
_FP_COLS = (_T.c.segment_id, _T.c.n_windows, _T.c.passes, _T.c.updated_at)
_IN_CHUNK = 500
_E = RoadEvent.__table__
_A = SegmentAtom.__table__
_EVENTS = (select(_A.c.segment_id, _E.c.event_id, _E.c.kind, _E.c.amplitude_m, _E.c.length_m, _E.c.confidence,
                  _E.c.lat, _E.c.lon).join(_A, _A.c.atom_id == _E.c.atom_id).where(_E.c.status == "active"))


class Snapshot:
    """One consistent state of the read model: a ``walk.SegmentSource`` over dictionaries."""

    __slots__ = ("by_cell", "by_id", "nxt", "links", "check", "events_by_segment", "event_rows", "_placed")

    def __init__(self, by_cell: dict[str, tuple[SegView, ...]], by_id: dict[str, SegView], nxt: dict[str, str],
                 links: dict[tuple[str, str], int], check: ChangeCheck,
                 events_by_segment: dict[str, tuple[EventView, ...]] | None = None,
                 event_rows: dict[tuple[Any, ...], EventView] | None = None) -> None:
        self.by_cell, self.by_id, self.nxt, self.links, self.check = by_cell, by_id, nxt, links, check
        self.events_by_segment = events_by_segment or {}
        # each event's view by the row it was built from (without the segment id): reused by the next read
        self.event_rows = event_rows or {}
        # each segment's events placed on its axis, made at its first answer (a snapshot never changes)
        self._placed: dict[str, tuple[Placement, ...]] = {}

    def candidates(self, cells: tuple[str, ...]) -> list[SegView]:
        """The segments of ``cells``, cell by cell, each cell's in load order (new ones last)."""
        by_cell = self.by_cell
        return [v for c in cells for v in by_cell.get(c, ())]

    def segment(self, segment_id: str) -> SegView | None:
        return self.by_id.get(segment_id)

    def best_successor(self, segment_id: str) -> str | None:
        return self.nxt.get(segment_id)

    def events(self, segment_id: str) -> tuple[EventView, ...]:
        return self.events_by_segment.get(segment_id, ())

    def placements(self, seg: SegView) -> tuple[Placement, ...]:
        hit = self._placed.get(seg.segment_id)
        if hit is None:
            hit = self._placed[seg.segment_id] = event_placements(seg, self.events(seg.segment_id))
        return hit


def _best_successors(links: dict[tuple[str, str], int]) -> dict[str, str]:
    """``from -> to`` of the most travelled link, ties to the smallest ``to`` (the reference's ORDER BY)."""
    best: dict[str, tuple[str, int]] = {}
    for (a, b), n in links.items():
        cur = best.get(a)
        if cur is None or n > cur[1] or (n == cur[1] and b < cur[0]):
            best[a] = (b, n)
    return {a: b for a, (b, _n) in best.items()}


def _by_cell(views: list[SegView]) -> dict[str, tuple[SegView, ...]]:
    out: dict[str, list[SegView]] = {}
    for v in views:
        out.setdefault(v.cell, []).append(v)
    return {c: tuple(vs) for c, vs in out.items()}


def change_check(conn: Connection) -> ChangeCheck:
    seg = conn.execute(select(func.count(), func.max(_T.c.updated_at), func.sum(_T.c.n_windows))).one()
    lnk = conn.execute(select(func.count(), func.sum(_L.c["count"]))).one()
    ev = conn.execute(select(func.count(), func.max(_E.c.updated_at), func.sum(_E.c.passes_over),
                             func.count().filter(_E.c.status == "active"))).one()
    n_det = conn.execute(select(func.count()).select_from(EventDetection.__table__)).scalar()
    return tuple(seg), tuple(lnk), (*ev, n_det)


def _read_events(conn: Connection, known: dict[tuple[Any, ...], EventView] | None = None
                 ) -> tuple[dict[str, tuple[EventView, ...]], dict[tuple[Any, ...], EventView]]:
    """The active events by segment, and their views by row; a row in ``known`` (the last read's) keeps its view."""
    known = known or {}
    out: dict[str, list[EventView]] = {}
    rows: dict[tuple[Any, ...], EventView] = {}
    for r in conn.execute(_EVENTS):
        key = tuple(r)[1:]  # what the view is made of: every column but the segment id
        v = known.get(key)
        if v is None:
            v = event_view(r)
        rows[key] = v
        out.setdefault(r.segment_id, []).append(v)
    return {sid: tuple(vs) for sid, vs in out.items()}, rows


def _read_links(conn: Connection) -> dict[tuple[str, str], int]:
    return {(a, b): n for a, b, n in conn.execute(select(_L.c.from_segment_id, _L.c.to_segment_id, _L.c["count"]))}


def load_snapshot(db: Database) -> Snapshot:
    with db.engine.connect() as conn:
        check = change_check(conn)
        views = [segment_view(r) for r in conn.execute(select(*_COLS).order_by(_T.c.cell))]
        links = _read_links(conn)
        events, event_rows = _read_events(conn)
    return Snapshot(_by_cell(views), {v.segment_id: v for v in views}, _best_successors(links), links, check,
                    events, event_rows)


def refresh_snapshot(db: Database, snap: Snapshot) -> Snapshot:
    """``snap`` brought up to date, reading only what changed (``snap`` itself when nothing did)."""
    with db.engine.connect() as conn:
        check = change_check(conn)
        if check == snap.check:
            return snap
        by_id, links, nxt = snap.by_id, snap.links, snap.nxt
        if check[0] != snap.check[0]:
            fps = {sid: (nw, p, t) for sid, nw, p, t in conn.execute(select(*_FP_COLS))}
            changed = [sid for sid, fp in fps.items() if (old := by_id.get(sid)) is None or old.fp != fp]
            removed = [sid for sid in by_id if sid not in fps]
            if changed or removed:
                fresh: list[SegView] = []
                for i in range(0, len(changed), _IN_CHUNK):
                    fresh += [segment_view(r) for r in conn.execute(
                        select(*_COLS).where(_T.c.segment_id.in_(changed[i:i + _IN_CHUNK])))]
                by_id = dict(by_id)
                cells: set[str] = set()
                for sid in removed:
                    cells.add(by_id.pop(sid).cell)
                for v in fresh:
                    old = by_id.get(v.segment_id)
                    if old is not None:
                        cells.add(old.cell)
                    cells.add(v.cell)
                    by_id[v.segment_id] = v
                by_cell = dict(snap.by_cell)
                for c in cells:
                    by_cell.pop(c, None)
                # in a cell, the segments in load order (new ones last), as the reference reads them
                touched: dict[str, list[SegView]] = {c: [] for c in cells}
                for c in cells:
                    for v in snap.by_cell.get(c, ()):
                        cur = by_id.get(v.segment_id)
                        if cur is not None and cur.cell == c:
                            touched[c].append(cur)
                known = {v.segment_id for vs in touched.values() for v in vs}
                for v in fresh:
                    if v.segment_id not in known:
                        touched[v.cell].append(v)
                by_cell.update({c: tuple(vs) for c, vs in touched.items() if vs})
            else:
                by_cell = snap.by_cell
        else:
            by_cell = snap.by_cell
        if check[1] != snap.check[1]:
            links = _read_links(conn)
            nxt = _best_successors(links)
        events, event_rows = snap.events_by_segment, snap.event_rows
        if check[2] != snap.check[2] or check[0] != snap.check[0]:
            events, event_rows = _read_events(conn, event_rows)
    return Snapshot(by_cell, by_id, nxt, links, check, events, event_rows)


class RoadModel:
    """The snapshot, its refresher thread, and the freshness rule (see the module docstring)."""

    def __init__(self, db: Database, *, refresh_s: float = REFRESH_S) -> None:
        self.db, self.refresh_s = db, refresh_s
        self.snap: Snapshot | None = None
        self.seen_seq = -1
        self.refreshes = 0
        self.last_refresh_s = 0.0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def ready(self) -> bool:
        return self.snap is not None

    def stale(self) -> bool:
        """True when this process committed segment changes the snapshot has not caught up with."""
        return self.snap is None or self.db.write_seq != self.seen_seq

    def refresh(self) -> None:
        with self._lock:
            seq = self.db.write_seq  # read before the data: a commit after it makes us stale again
            t0 = time.perf_counter()
            if self.snap is None:
                self.snap = load_snapshot(self.db)
                gc.collect()
                gc.freeze()  # the snapshot is long-lived: keep it out of the collector's full passes
            else:
                new = refresh_snapshot(self.db, self.snap)
                if new is not self.snap:
                    self.snap = new
                    self.refreshes += 1
            self.last_refresh_s = time.perf_counter() - t0
            self.seen_seq = seq

    def start(self) -> None:
        try:
            self.refresh()
        except Exception:  # e.g. not migrated yet: the database path answers meanwhile
            log.exception("road-ahead read model: first load failed, retrying in the background")
        self._thread = threading.Thread(target=self._loop, name="roadahead-model", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.wait(self.refresh_s):
            try:
                self.refresh()
            except Exception:  # the next round tries again
                log.exception("road-ahead read model: refresh failed")

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def road_ahead(self, **kw: Any) -> dict[str, Any]:
        """``walk.road_ahead`` on the current snapshot (the keywords of ``service.road_ahead``, no session)."""
        snap = self.snap
        assert snap is not None, "the read model is not loaded yet (ready is False)"
        return walk.road_ahead(snap, **kw)

    def road_ahead_json(self, **kw: Any) -> bytes:
        """``walk.road_ahead_json`` on the current snapshot: the endpoint's body."""
        snap = self.snap
        assert snap is not None, "the read model is not loaded yet (ready is False)"
        return walk.road_ahead_json(snap, **kw)
