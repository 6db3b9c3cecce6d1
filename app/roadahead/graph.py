"""An in-memory read model for ``GET /v1/road-ahead``: segments by cell, the best successor of each, the PSDs.

Answers are the same as the database walk (``service.road_ahead_db``, the reference; pinned by
``tests/test_road_ahead_model.py``), without a query per request.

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

Stalls: a full load happens only at start (then ``gc.freeze()``, so the collector does not walk the 10,000
segments on every full collection); later refreshes read only what changed.
"""

from __future__ import annotations

import gc
import json
import logging
import math
import threading
import time

import h3
import numpy as np
from sqlalchemy import func, select

from app.db import iso_utc
from app.roadahead.service import _dist_m
from app.segments.models import Segment, SegmentLink
from app.segments.service import EARTH_RADIUS_M, HEADING_MATCH_DEG, POOL_N, heading_diff_deg
from estimator.iso8608 import N0_CYCLES_PER_M
from estimator.ride import (_HINT, PRIMARY_BAND_HZ, PRIMARY_RATIO, SECONDARY_BAND_HZ, SECONDARY_RATIO,
                            SMOOTH_GD_N0_M3, ride_hint)

log = logging.getLogger(__name__)

REFRESH_S = 1.0
MATCH_RADIUS_M = 120.0  # as service.MATCH_RADIUS_M
_POINTS = 64  # as estimator.ride._band_power
_FP = np.geomspace(*PRIMARY_BAND_HZ, _POINTS)
_FS = np.geomspace(*SECONDARY_BAND_HZ, _POINTS)
_F = np.concatenate([_FP, _FS])
_W2 = (2 * np.pi * _F) ** 2
_ISO_RATIO = (SECONDARY_BAND_HZ[1] - SECONDARY_BAND_HZ[0]) / (PRIMARY_BAND_HZ[1] - PRIMARY_BAND_HZ[0])

_T = Segment.__table__
_L = SegmentLink.__table__
_COLS = (_T.c.segment_id, _T.c.cell, _T.c.lat, _T.c.lon, _T.c.heading_deg, _T.c.length_m, _T.c.iso_class,
         _T.c.gd_n0_m3, _T.c.waviness, _T.c.iri_m_per_km, _T.c.confidence, _T.c.passes, _T.c.updated_at,
         _T.c.psd_w, _T.c.psd_wsum, _T.c.n_windows)
_FP_COLS = (_T.c.segment_id, _T.c.n_windows, _T.c.passes, _T.c.updated_at)
_IN_CHUNK = 500


class SegView:
    """One segment as road-ahead needs it (immutable once in a snapshot)."""

    __slots__ = ("segment_id", "cell", "lat", "lon", "heading_deg", "length_m", "iso_class", "gd_n0_m3",
                 "waviness", "n", "logn", "logg", "static", "fp", "head", "tail", "ride")


def _js(x) -> str:
    """As the response is encoded (Starlette's JSONResponse; a non-finite float is null, as pydantic gives)."""
    if isinstance(x, float) and not math.isfinite(x):
        x = None
    return json.dumps(x, ensure_ascii=False, allow_nan=False, separators=(",", ":"))


def _view(r) -> SegView:
    v = SegView()
    v.segment_id, v.cell, v.lat, v.lon, v.heading_deg, v.length_m = r[0], r[1], r[2], r[3], r[4], r[5]
    v.iso_class, v.gd_n0_m3, v.waviness = r[6], r[7], r[8]
    w, ws = np.asarray(r[13], dtype=float), np.asarray(r[14], dtype=float)
    ok = w > 0
    n, g = POOL_N[ok], ws[ok] / w[ok]  # as service._entry
    keep = np.isfinite(n) & np.isfinite(g) & (n > 0) & (g > 0)  # as estimator.ride.ride_hint
    order = np.argsort(n[keep])
    v.n = n[keep][order]
    g = g[keep][order]
    v.logn, v.logg = np.log(v.n), np.log(g)
    v.ride = _ride_inputs(v)
    # the answer's fields that do not depend on the query, in the response model's order
    v.static = (r[0], r[6], r[7], r[9], round(r[10], 3), r[11], iso_utc(r[12]))
    v.fp = (r[15], r[11], r[12])
    # the answer's JSON around the offsets and the hints, encoded once
    v.head = '{"segment_id":' + _js(r[0]) + ',"offset_start_m":'
    v.tail = "".join(f',"{k}":{_js(x)}' for k, x in zip(
        ("iso_class", "gd_n0_m3", "iri_m_per_km", "confidence", "passes", "updated_at"), v.static[1:])) + \
        ',"ride_band":"'
    return v


class Snapshot:
    __slots__ = ("by_cell", "by_id", "nxt", "links", "check")

    def __init__(self, by_cell: dict, by_id: dict, nxt: dict, links: dict, check: tuple):
        self.by_cell, self.by_id, self.nxt, self.links, self.check = by_cell, by_id, nxt, links, check


def _best_successors(links: dict) -> dict:
    """``from -> to`` of the most travelled link, ties to the smallest ``to`` (the reference's ORDER BY)."""
    best: dict = {}
    for (a, b), n in links.items():
        cur = best.get(a)
        if cur is None or n > cur[1] or (n == cur[1] and b < cur[0]):
            best[a] = (b, n)
    return {a: b for a, (b, _n) in best.items()}


def _by_cell(views) -> dict:
    out: dict = {}
    for v in views:
        out.setdefault(v.cell, []).append(v)
    return {c: tuple(vs) for c, vs in out.items()}


def change_check(conn) -> tuple:
    seg = conn.execute(select(func.count(), func.max(_T.c.updated_at), func.sum(_T.c.n_windows))).one()
    lnk = conn.execute(select(func.count(), func.sum(_L.c["count"]))).one()
    return tuple(seg), tuple(lnk)


def _read_links(conn) -> dict:
    return {(a, b): n for a, b, n in conn.execute(select(_L.c.from_segment_id, _L.c.to_segment_id, _L.c["count"]))}


def load_snapshot(db) -> Snapshot:
    with db.engine.connect() as conn:
        check = change_check(conn)
        views = [_view(r) for r in conn.execute(select(*_COLS).order_by(_T.c.cell))]
        links = _read_links(conn)
    return Snapshot(_by_cell(views), {v.segment_id: v for v in views}, _best_successors(links), links, check)


def refresh_snapshot(db, snap: Snapshot) -> Snapshot:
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
                fresh = []
                for i in range(0, len(changed), _IN_CHUNK):
                    fresh += [_view(r) for r in conn.execute(
                        select(*_COLS).where(_T.c.segment_id.in_(changed[i:i + _IN_CHUNK])))]
                by_id = dict(by_id)
                cells = set()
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
                touched = {c: [] for c in cells}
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
    return Snapshot(by_cell, by_id, nxt, links, check)


#: Offset of log n between the segments' curves laid end to end for one ``np.interp`` (log n spans < 20). [-]
_CURVE_SHIFT = 64.0


def _ride_inputs(s) -> tuple:
    """What :func:`ride_bands` reads of a segment: (Gd(n0), waviness, n_lo, n_hi) as floats, None if unusable."""
    g0 = s.gd_n0_m3
    if g0 is None or not (math.isfinite(g0) and g0 > 0):
        return None
    ww = s.waviness or 2.0
    has_curve = np.asarray(s.n).size >= 2
    return (float(g0), float(ww) if math.isfinite(ww) else 2.0,
            float(s.n[0]) if has_curve else math.inf, float(s.n[-1]) if has_curve else -math.inf)


def ride_bands(speed_mps: float, segs) -> list[tuple[str, str]]:
    """``estimator.ride.ride_hint`` (band, hint) for many segments at one speed: the same arithmetic, one pass.

    The segments' measured log-PSD curves are laid end to end along log n (``_CURVE_SHIFT`` apart), so one
    ``np.interp`` evaluates all of them; the model and the masks are one numpy expression for all segments.
    """
    v = float(speed_mps)
    n_f = _F / v
    log_nf = np.log(n_f)
    x = n_f / N0_CYCLES_PER_M
    inputs = []
    xs, ys = [], []
    for i, s in enumerate(segs):
        r = getattr(s, "ride", None) or _ride_inputs(s)
        if r is None:  # the reference raises: so do we
            ride_hint(speed_mps=v, gd_n0_m3=s.gd_n0_m3, waviness=s.waviness or 2.0)
        inputs.append(r)
        if r[2] <= r[3]:
            xs.append(np.asarray(s.logn, dtype=float) + _CURVE_SHIFT * i)
            ys.append(s.logg)
    gd0, w, lo, hi = (np.array(c) for c in zip(*inputs))
    G = gd0[:, None] * x[None, :] ** (-w[:, None])
    if xs:
        shifted = log_nf[None, :] + _CURVE_SHIFT * np.arange(len(segs))[:, None]
        measured = np.exp(np.interp(shifted, np.concatenate(xs), np.concatenate(ys)))
        inside = (n_f[None, :] >= lo[:, None]) & (n_f[None, :] <= hi[:, None])
        G = np.where(inside, measured, G)
    y = _W2 * (G / v)
    e_p = np.trapezoid(y[:, :_POINTS], _FP, axis=1)
    e_s = np.trapezoid(y[:, _POINTS:], _FS, axis=1)
    out = []
    for g0, ep, es in zip(gd0.tolist(), e_p.tolist(), e_s.tolist()):
        r = (es / ep) / _ISO_RATIO if ep > 0 else float("inf")
        band = "secondary" if r > SECONDARY_RATIO else "primary" if r < PRIMARY_RATIO else "broadband"
        out.append((band, "normal" if g0 < SMOOTH_GD_N0_M3 else _HINT[band]))
    return out


def _walk(snap: Snapshot, *, lat: float, lon: float, heading_deg: float, speed_mps: float, horizon_m: float,
          resolution: int) -> tuple[list, list]:
    """``service.road_ahead_db``'s match and walk on a snapshot: [(segment, start, end)], [(band, hint)]."""
    best, best_d = None, MATCH_RADIUS_M
    by_cell = snap.by_cell
    for cell in sorted(h3.grid_disk(h3.latlng_to_cell(lat, lon, resolution), 1)):
        for seg in by_cell.get(cell, ()):
            if heading_diff_deg(seg.heading_deg, heading_deg) > HEADING_MATCH_DEG or seg.iso_class is None:
                continue
            d = _dist_m(lat, lon, seg.lat, seg.lon)
            if d < best_d:
                best, best_d = seg, d
    if best is None:
        return [], []
    seg = best
    along = ((seg.lat - lat) * math.cos(math.radians(heading_deg)) * math.pi / 180 * EARTH_RADIUS_M
             + (seg.lon - lon) * math.sin(math.radians(heading_deg)) * math.pi / 180 * EARTH_RADIUS_M
             * math.cos(math.radians(lat)))
    end = max(0.0, along + max(seg.length_m, 25.0) / 2.0)
    path = [(seg, 0.0, end)]
    seen = {seg.segment_id}
    nxt, by_id = snap.nxt, snap.by_id
    while end < horizon_m:
        nid = nxt.get(seg.segment_id)
        if nid is None or nid in seen:
            break
        seg = by_id.get(nid)
        if seg is None or seg.iso_class is None:
            break
        seen.add(nid)
        start, end = end, end + max(seg.length_m, 25.0)
        path.append((seg, start, end))
    return path, ride_bands(speed_mps, [p[0] for p in path])


def road_ahead_snapshot(snap: Snapshot, **kw) -> dict:
    """``service.road_ahead_db`` on a snapshot (the same dict)."""
    path, bands = _walk(snap, **kw)
    out = []
    for (seg, start, end), (band, hint) in zip(path, bands):
        sid, iso, gd, iri, conf, passes, upd = seg.static
        out.append({"segment_id": sid, "offset_start_m": round(start, 1), "offset_end_m": round(end, 1),
                    "iso_class": iso, "gd_n0_m3": gd, "iri_m_per_km": iri, "confidence": conf, "passes": passes,
                    "updated_at": upd, "ride_band": band, "damper_hint": hint})
    return {"matched_segment_id": out[0]["segment_id"] if out else None, "segments": out}


def road_ahead_json(snap: Snapshot, **kw) -> bytes:
    """The endpoint's body: the bytes ``JSONResponse(RoadAheadOut(**road_ahead_snapshot(...)))`` would send."""
    path, bands = _walk(snap, **kw)
    if not path:
        return b'{"matched_segment_id":null,"segments":[]}'
    parts = [seg.head + repr(round(start, 1)) + ',"offset_end_m":' + repr(round(end, 1)) + seg.tail + band +
             '","damper_hint":"' + hint + '"}' for (seg, start, end), (band, hint) in zip(path, bands)]
    return ('{"matched_segment_id":' + _js(path[0][0].segment_id) + ',"segments":[' + ",".join(parts)
            + "]}").encode("utf-8")


class RoadModel:
    """The snapshot, its refresher thread, and the freshness rule (see the module docstring)."""

    def __init__(self, db, *, refresh_s: float = REFRESH_S):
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
        except Exception:  # noqa: BLE001 - e.g. not migrated yet: the database path answers meanwhile
            log.exception("road-ahead read model: first load failed, retrying in the background")
        self._thread = threading.Thread(target=self._loop, name="roadahead-model", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.wait(self.refresh_s):
            try:
                self.refresh()
            except Exception:  # noqa: BLE001 - the next round tries again
                log.exception("road-ahead read model: refresh failed")

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def road_ahead(self, **kw) -> dict:
        return road_ahead_snapshot(self.snap, **kw)

    def road_ahead_json(self, **kw) -> bytes:
        return road_ahead_json(self.snap, **kw)
