"""Segments: keyed by an H3 cell and a direction of travel; passes pooled into a weighted spectrum.

Key. A window is pooled into the atom of its centre's H3 cell (resolution 10)
and direction bucket, ``app.segments.key.segment_key``: a pure function of the
window, so what is pooled where does not depend on the order of the uploads.
What is read is a segment, a group of atoms (``app.segments.layout``): an
atom that GPS error or a grazed cell gave part of the passes over a stretch
joins the atom that holds the stretch, by a rule that reads the atoms alone.
``PoolContext.finish`` writes the atoms, then regroups and rewrites the
segments where the batch pooled. It returns what each corner of the batch
added to each atom (:class:`BatchContribution`): the batches domain writes
those rows (``batch_segments``), in the same transaction; pooling writes
nothing of the batches tables.

Atom ids are stable (an id never changes) and shard by cell.

Pooling. Each window adds its PSD, on the fixed log grid
``estimator.pool_grid.POOL_GRID_EDGES``, with weight ``dof * exp((t - t0)/tau)``
(``tau`` = ``ROADAHEAD_RECENCY_TAU_DAYS``): a sum, so pooling is commutative
and segments merge by adding; recent passes weigh more. The class, Gd(n0) and
waviness are refitted from the pooled spectrum (Whittle fits of
``estimator.iso8608``); IRI is the weighted mean of the windows'.

Confidence, 0-1: ``(1 - exp(-passes / 3)) * exp(-spread) * coverage`` where
``spread`` is the standard deviation of ln Gd(n0) between passes (a factor 2
between passes halves it) and ``coverage`` the share of ISO 8608's band (in
octaves) the pooled spectrum covers.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from datetime import UTC, datetime, timedelta
from typing import TYPE_CHECKING, Any, Protocol

import h3
import numpy as np
from sqlalchemy import Row, bindparam, insert, select, update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from app.batches.models import Batch
from app.db import iso_utc, utcnow
from app.segments import layout
from app.segments.key import segment_key
from app.segments.models import AtomLink, Segment, SegmentAtom, SegmentPass, SegmentVehicle
from estimator import iso8608
from estimator.pool_grid import POOL_GRID_EDGES

if TYPE_CHECKING:  # the processing chain (numpy, its kernels) stays off the service's start path
    from types import ModuleType

    import numpy.typing as npt

    from estimator.windows import Window

    class WindowTime(Protocol):
        """A window's absolute time (``pool_windows``); a protocol, so a lambda binding its loop values as
        defaults (``lambda w, t0=t0: ...``) type-checks."""

        def __call__(self, window: Window, /) -> datetime: ...

#: Road ahead matches a car to a segment whose mean heading is within this of its own. [deg]
HEADING_MATCH_DEG = 60.0
POOL_N = np.sqrt(POOL_GRID_EDGES[:-1] * POOL_GRID_EDGES[1:])  # geometric bin centres [cycles/m]
_T0 = datetime(2026, 1, 1, tzinfo=UTC)
_ISO_OCTAVES = math.log2(iso8608.ISO8608_BAND_CYCLES_PER_M[1] / iso8608.ISO8608_BAND_CYCLES_PER_M[0])
# (defined with the layout, which measures offsets between atoms; road ahead imports them from here)
EARTH_RADIUS_M = layout.EARTH_RADIUS_M
heading_diff_deg = layout.heading_diff_deg


class PooledSegment:
    """A ``segment_atoms`` row as pooling reads and changes it: plain attributes named as the columns, no ORM.

    (Pooling touches tens of segments a chunk; ORM instances add their identity map, attribute
    instrumentation and flush bookkeeping to every read and change of them.)
    """

    __slots__ = ("atom_id", "parent_id", "segment_id", "trips_bitmap", "cell", "heading_deg", "heading_x",
                 "heading_y", "lat", "lon", "lat_sum", "lon_sum", "n_windows", "length_m", "psd_wsum", "psd_w",
                 "iri_wsum", "iri_w", "log_gd_sum", "log_gd_sq_sum", "passes", "vehicles", "iso_class", "gd_n0_m3",
                 "waviness", "iri_m_per_km", "n_min_cycles_per_m", "n_max_cycles_per_m", "confidence", "updated_at")
    # the columns' types (app.segments.models.SegmentAtom); declarations only, the slots hold the values
    atom_id: str
    parent_id: str | None
    segment_id: str
    trips_bitmap: bytes | None
    cell: str
    heading_deg: float
    heading_x: float
    heading_y: float
    lat: float
    lon: float
    lat_sum: float
    lon_sum: float
    n_windows: int
    length_m: float
    psd_wsum: list[float]
    psd_w: list[float]
    iri_wsum: float
    iri_w: float
    log_gd_sum: float
    log_gd_sq_sum: float
    passes: int
    vehicles: int
    iso_class: str | None
    gd_n0_m3: float | None
    waviness: float | None
    iri_m_per_km: float | None
    n_min_cycles_per_m: float | None
    n_max_cycles_per_m: float | None
    confidence: float
    updated_at: datetime

    def __init__(self, **columns: Any) -> None:
        for name in self.__slots__:
            setattr(self, name, columns.get(name))

    @classmethod
    def from_row(cls, row: Row[Any]) -> PooledSegment:
        return cls(**row._mapping)


def load_cells(session: Session, cells: Iterable[str]) -> dict[str, list[PooledSegment]]:
    """The atoms of ``cells``, by cell (every cell given is a key), read with Core in one query per 500."""
    out: dict[str, list[PooledSegment]] = {c: [] for c in cells}
    want = sorted(out)
    for i in range(0, len(want), 500):
        for row in session.execute(_SEGS_OF_CELLS, {"k_cells": want[i:i + 500]}):
            out[row.cell].append(PooledSegment.from_row(row))
    return out


def segment_for(*, cell: str, heading_deg: float, ctx: PoolContext, updated_at: datetime) -> PooledSegment:
    """The atom of a window centred in ``cell`` heading ``heading_deg`` [deg]: its key's row, made if missing.

    ``ctx.cache[cell]`` is loaded (:meth:`PoolContext.prefetch`): it holds every stored atom of the cell,
    so a key not among them (nor made in this transaction) is new. A new atom's ``updated_at`` is its first
    window's time; it is the root of its own group until :func:`app.segments.layout.regroup` says otherwise.
    """
    seg_id = segment_key(cell, heading_deg)
    seg = ctx.by_id.get(seg_id)
    if seg is not None:
        return seg
    if cell not in ctx.cache:
        ctx.prefetch([cell])
    nbins = POOL_N.size
    lat, lon = h3.cell_to_latlng(cell)
    seg = PooledSegment(atom_id=seg_id, parent_id=None, segment_id=seg_id, trips_bitmap=None, cell=cell,
                        heading_deg=heading_deg % 360.0, heading_x=0.0, heading_y=0.0, lat=lat, lon=lon,
                        lat_sum=0.0, lon_sum=0.0, n_windows=0, length_m=0.0,
                        psd_wsum=[0.0] * nbins, psd_w=[0.0] * nbins, iri_wsum=0.0, iri_w=0.0, log_gd_sum=0.0,
                        log_gd_sq_sum=0.0, passes=0, vehicles=0, confidence=0.0, updated_at=updated_at)
    ctx.created.add(seg_id)
    ctx.cache[cell].append(seg)
    ctx.by_id[seg_id] = seg
    return seg


@dataclass(frozen=True, slots=True)
class PsdSums:
    """A pooled spectrum on the pool grid (:data:`POOL_N`): two sums per bin, the mean being their ratio."""

    weighted_gd_m3: npt.NDArray[np.float64]  # sum over the windows of weight x Gd(n) [m^3]
    weight: npt.NDArray[np.float64]  # sum of the weights (dof x recency weight)


@dataclass(frozen=True, slots=True)
class SegmentSums:
    """The sums pooling adds to for one atom (its columns of the same meaning), kept by :class:`PoolContext`
    over a batch and written back by :meth:`PoolContext.finish`."""

    psd: PsdSums  # psd_wsum, psd_w
    heading_sin_sum: float  # sum of sin(heading) of the windows (heading_x)
    heading_cos_sum: float  # sum of cos(heading) (heading_y)
    lat_sum_deg: float  # sum of the windows' centre latitudes [deg] (lat_sum)
    lon_sum_deg: float  # (lon_sum) [deg]
    iri_weighted_sum_m_per_km: float  # sum of recency weight x IRI [m/km] (iri_wsum)
    iri_weight: float  # sum of those weights (iri_w)
    corner_psds: tuple[PsdSums, ...] = ()  # psd after each corner pooled so far (the refit's fallbacks)

    @classmethod
    def of(cls, seg: PooledSegment) -> SegmentSums:
        """The sums an atom holds as read (or as made)."""
        return cls(PsdSums(np.asarray(seg.psd_wsum), np.asarray(seg.psd_w)), seg.heading_x, seg.heading_y,
                   seg.lat_sum, seg.lon_sum, seg.iri_wsum, seg.iri_w)

    def plus_window(self, *, bin_weight: npt.NDArray[np.float64], gd_m3: npt.NDArray[np.float64], recency: float,
                    iri_m_per_km: float | None, heading_rad: float, lat_deg: float, lon_deg: float) -> SegmentSums:
        """These sums and one window: ``bin_weight`` (dof x recency) per bin of its ``gd_m3`` [m^3], its
        ``recency`` weight, IRI [m/km] (None or not finite: not counted), heading [rad] and centre [deg]."""
        if iri_m_per_km is not None and math.isfinite(iri_m_per_km):
            iri_sum, iri_weight = self.iri_weighted_sum_m_per_km + recency * iri_m_per_km, self.iri_weight + recency
        else:
            iri_sum, iri_weight = self.iri_weighted_sum_m_per_km, self.iri_weight
        return SegmentSums(
            PsdSums(self.psd.weighted_gd_m3 + bin_weight * gd_m3, self.psd.weight + bin_weight),
            self.heading_sin_sum + math.sin(heading_rad), self.heading_cos_sum + math.cos(heading_rad),
            self.lat_sum_deg + lat_deg, self.lon_sum_deg + lon_deg, iri_sum, iri_weight, self.corner_psds)


@dataclass(frozen=True, slots=True)
class BatchContribution:
    """What one corner of a batch pooled into one atom: a ``batch_segments`` row, written by the batches
    domain (``app.batches.service.record_contributions``)."""

    batch_id: str
    atom_id: str  # (the row's segment_id: ``GET /v1/batches/{id}`` names the segment the atom is part of)
    corner: str
    iso_class: str | None
    gd_n0_m3: float | None  # the geometric mean of the corner's windows' Gd(n0) there [m^3]


class PoolContext:
    """What the pooling of one batch (all its corners, one transaction holding the locks) keeps between calls.

    The atoms of every cell the batch touches, read in one query (:meth:`prefetch`, as :class:`PooledSegment`
    rows); the sums pooling adds to (:class:`SegmentSums`), written back once (:meth:`finish`, which then
    refits each touched segment once and writes every row with Core); the (segment, vehicle) pairs known to
    exist, the link traversals to add, and the batch's contributions (returned by :meth:`finish`).
    """

    def __init__(self, session: Session) -> None:
        self.session = session
        self.cache: dict[str, list[PooledSegment]] = {}
        self.by_id: dict[str, PooledSegment] = {}  # the atoms of the loaded cells, by id
        self.created: set[str] = set()
        # the atoms pooled into, in the order first pooled, and their sums (written back by finish())
        self.touched: dict[str, PooledSegment] = {}
        self.sums: dict[str, SegmentSums] = {}
        self.seg_vehicles: set[tuple[str, str]] = set()
        self.links: dict[tuple[str, str], int] = {}  # (from, to) -> traversals to add (an upsert in finish)
        self.contributions: list[BatchContribution] = []  # in the order pooled; finish() returns them
        # rows written by finish(), in this order
        self.passes: list[dict[str, Any]] = []
        # the newest pass of each (segment, vehicle, corner) this context wrote or extended: a pending row
        # (a dict of self.passes) or one read from the database (a _PassRow, written back by finish()); a
        # later chunk of the same trip pooled in this context extends it there, not the stale stored row
        self.last_pass: dict[tuple[str, str, str], dict[str, Any] | _PassRow] = {}
        self.vehicle_rows: list[dict[str, str]] = []

    def prefetch(self, cells: Iterable[str]) -> None:
        """Load the atoms of ``cells`` (those not loaded yet)."""
        want = sorted(set(cells) - self.cache.keys())
        if want:
            loaded = load_cells(self.session, want)
            self.cache.update(loaded)
            self.by_id.update((sg.atom_id, sg) for segs in loaded.values() for sg in segs)

    def sums_of(self, seg: PooledSegment) -> SegmentSums:
        """The sums of ``seg`` in this batch so far (its stored ones when first pooled into)."""
        sums = self.sums.get(seg.atom_id)
        if sums is None:
            self.touched[seg.atom_id] = seg
            sums = self.sums[seg.atom_id] = SegmentSums.of(seg)
        return sums

    def vehicles_known(self, seg_ids: Iterable[str], vehicle_id: str) -> None:
        ask = [i for i in seg_ids if (i, vehicle_id) not in self.seg_vehicles and i not in self.created]
        for i in range(0, len(ask), 500):
            self.seg_vehicles.update((r, vehicle_id) for r in self.session.scalars(
                _VEHICLES_OF, {"k_vid": vehicle_id, "k_segs": ask[i:i + 500]}))

    def snapshot(self, seg_ids: Iterable[str]) -> None:
        """After one corner: the sums its refit would have seen (replayed only if the last fit fails)."""
        for sid in seg_ids:
            sums = self.sums[sid]
            self.sums[sid] = replace(sums, corner_psds=sums.corner_psds + (sums.psd,))

    def finish(self) -> tuple[BatchContribution, ...]:
        """Write the pooled spectra back and refit each touched segment once (as after its last corner).

        Returns the batch's contributions, in the order pooled, for the batches domain to write in the
        same transaction.
        """
        for sid, sums in self.sums.items():
            seg = self.touched[sid]
            seg.psd_wsum = sums.psd.weighted_gd_m3.tolist()
            seg.psd_w = sums.psd.weight.tolist()
            seg.heading_x, seg.heading_y = sums.heading_sin_sum, sums.heading_cos_sum
            seg.lat_sum, seg.lon_sum = sums.lat_sum_deg, sums.lon_sum_deg
            seg.iri_wsum, seg.iri_w = sums.iri_weighted_sum_m_per_km, sums.iri_weight
            if not _refit_fit_failed(seg):
                continue
            # the last corner's fit failed: the class stays as the latest earlier corner's refit left it
            for psd in reversed(sums.corner_psds[:-1]):
                fit = _fit_pooled(psd.weight, psd.weighted_gd_m3)
                if fit is not None:
                    seg.gd_n0_m3, seg.iso_class, seg.waviness = fit
                    break
        # The touched atoms written in one statement each way, before the rows that refer to them.
        old: list[dict[str, Any]] = []
        new: list[dict[str, Any]] = []
        touched = list(self.touched.values())
        for seg in touched:
            row = {"k_" + c: getattr(seg, c) for c in _SEG_COLUMNS}
            (new if seg.atom_id in self.created else old).append(row)
        if new:
            self.session.execute(_SEG_INSERT, new)
        if old:
            self.session.execute(_SEG_UPDATE, old)
        self.touched, self.sums = {}, {}
        # the links as one upsert, in key order (two writers on one link row lock it in the same order)
        links = [{"k_from": a, "k_to": b, "k_count": c} for (a, b), c in sorted(self.links.items())]
        pass_updates = [{"k_id": r.id, **{"k_" + c: getattr(r, c) for c in _PASS_FIELDS}}
                        for r in self.last_pass.values() if isinstance(r, _PassRow)]
        for stmt, rows in ((_PASS_INSERT, self.passes), (_VEHICLE_INSERT, self.vehicle_rows),
                           (_LINK_UPSERT[self.session.get_bind().dialect.name], links),
                           (_PASS_UPDATE, pass_updates)):
            if rows:
                self.session.execute(stmt, rows)
        contributions, self.contributions = tuple(self.contributions), []
        self.passes, self.vehicle_rows = [], []
        self.last_pass = {}
        self.links = {}
        if touched:  # the read model, where this batch pooled
            layout.regroup(self.session, {seg.atom_id: seg.cell for seg in touched})
        return contributions


_SEG_TABLE = SegmentAtom.__table__
_SEG_COLUMNS = [c.key for c in _SEG_TABLE.columns]
_SEG_INSERT = insert(_SEG_TABLE).values({c: bindparam("k_" + c) for c in _SEG_COLUMNS})
# (an atom's id and cell never change: not set, so SQLite leaves the cell index alone; its group is the layout's)
_SEG_UPDATE = update(_SEG_TABLE).where(_SEG_TABLE.c.atom_id == bindparam("k_atom_id")).values(
    {c: bindparam("k_" + c) for c in _SEG_COLUMNS if c not in ("atom_id", "cell", "parent_id", "segment_id")})
_PASS_TABLE, _LINK_TABLE = SegmentPass.__table__, AtomLink.__table__
_PASS_INSERT = insert(_PASS_TABLE)
_PASS_FIELDS = ["windows", "iso_class", "gd_n0_m3", "waviness", "iri_m_per_km", "speed_mps"]
_PASS_UPDATE = update(_PASS_TABLE).where(_PASS_TABLE.c.id == bindparam("k_id")).values(
    {c: bindparam("k_" + c) for c in _PASS_FIELDS})
# the newest pass of one trip over a segment (its batches name the trip: a car's other trips, uploaded later
# or earlier, may hold newer passes of the same segment)
_BATCH_TABLE = Batch.__table__
_PASS_LAST = select(_PASS_TABLE.c.id, *[_PASS_TABLE.c[c] for c in _PASS_FIELDS]).join(
    _BATCH_TABLE, _BATCH_TABLE.c.batch_id == _PASS_TABLE.c.batch_id).where(
    _PASS_TABLE.c.segment_id == bindparam("k_seg"), _PASS_TABLE.c.vehicle_id == bindparam("k_vid"),
    _PASS_TABLE.c.corner == bindparam("k_corner"), _BATCH_TABLE.c.trip_id == bindparam("k_tid")).order_by(
    _PASS_TABLE.c.passed_at.desc(), _PASS_TABLE.c.id.desc()).limit(1)
_VEHICLE_INSERT = insert(SegmentVehicle.__table__)


def _link_upsert(dialect: ModuleType) -> sqlite.Insert | postgresql.Insert:
    """Add ``k_count`` traversals to the atom link ``(k_from, k_to)``, made if missing (no read first)."""
    ins: sqlite.Insert | postgresql.Insert = dialect.insert(_LINK_TABLE).values(
        from_atom_id=bindparam("k_from"), to_atom_id=bindparam("k_to"), count=bindparam("k_count"))
    return ins.on_conflict_do_update(index_elements=[_LINK_TABLE.c.from_atom_id, _LINK_TABLE.c.to_atom_id],
                                     set_={"count": _LINK_TABLE.c.count + ins.excluded.count})


_LINK_UPSERT = {"sqlite": _link_upsert(sqlite), "postgresql": _link_upsert(postgresql)}
_VEHICLES_OF = select(SegmentVehicle.__table__.c.segment_id).where(
    SegmentVehicle.__table__.c.vehicle_id == bindparam("k_vid"),
    SegmentVehicle.__table__.c.segment_id.in_(bindparam("k_segs", expanding=True)))
_SEGS_OF_CELLS = select(_SEG_TABLE).where(_SEG_TABLE.c.cell.in_(bindparam("k_cells", expanding=True)))


def pooling_time(t: datetime, now: datetime) -> datetime:
    """A pass's time as pooling uses it: never after ``now``.

    The recency weight grows as exp(t / tau): a car whose clock is ahead would decide its segments alone (with
    tau = 180 days a chunk dated 2099 weighs e^146, some 1e63 times a pass of today), and date them in the future.
    """
    return min(t, now)


def recency_weight(t: datetime, tau_days: float) -> float:
    return math.exp((t - _T0).total_seconds() / (tau_days * 86400.0))


def _fit_pooled(w: npt.NDArray[np.float64], ws: npt.NDArray[np.float64]) -> tuple[float, str, float | None] | None:
    """(gd_n0_m3, iso_class, waviness) fitted from pooled sums, None if the fit fails or has < 3 bins."""
    # compiled (estimator/_c): imported on first use, not at the server's start
    from estimator import pooled_fit

    status, g0, wav, _lo, _hi = pooled_fit.fit_pooled(POOL_N, w, ws)
    if status != pooled_fit.FIT_OK:
        return None
    return g0, iso8608.iso_class(g0), (wav if math.isfinite(wav) else None)


def refit(seg: Segment | PooledSegment) -> None:
    """Class, Gd(n0), waviness, band and confidence from the pooled sums."""
    _refit_fit_failed(seg)


def _refit_fit_failed(seg: Segment | PooledSegment) -> bool:
    """:func:`refit`; True when there were >= 3 bins but the Gd(n0) fit failed (the class was kept).

    The fits are those of ``estimator.iso8608`` (``fit_gd_n0``, ``fit_free_waviness``, each bin weighted
    by its share of the largest weight, over the band of the bins with weight), compiled
    (``estimator.pooled_fit``).
    """
    # compiled (estimator/_c): imported on first use, not at the server's start
    from estimator import pooled_fit

    status, g0, wav, lo, hi = pooled_fit.fit_pooled(POOL_N, seg.psd_w, seg.psd_wsum)
    if status == pooled_fit.FIT_OK:
        seg.gd_n0_m3, seg.iso_class = g0, iso8608.iso_class(g0)
        seg.waviness = wav if math.isfinite(wav) else None
    if status != pooled_fit.FIT_TOO_FEW_BINS:
        seg.n_min_cycles_per_m, seg.n_max_cycles_per_m = lo, hi
        coverage = min(1.0, math.log2(hi / lo) / _ISO_OCTAVES) if hi > lo else 0.0
    else:
        coverage = 0.0
    seg.iri_m_per_km = seg.iri_wsum / seg.iri_w if seg.iri_w > 0 else None
    spread = 0.0
    if seg.passes >= 2:
        mean = seg.log_gd_sum / seg.passes
        spread = math.sqrt(max(0.0, seg.log_gd_sq_sum / seg.passes - mean * mean))
    seg.confidence = float((1.0 - math.exp(-seg.passes / 3.0)) * math.exp(-spread) * coverage)
    return status == pooled_fit.FIT_FAILED


def pool_windows(*, session: Session, batch_id: str, vehicle_id: str, trip_id: str, corner: str,
                 windows: Sequence[Window],
                 window_time: WindowTime, tau_days: float, h3_resolution: int, count_passes: bool,
                 previous_segment_id: str | None,
                 ctx: PoolContext | None = None, now: datetime | None = None) -> tuple[list[str], str | None]:
    """Pool one corner's windows of one batch; returns the atoms visited, in order, and the last one.

    ``window_time(w)`` gives a window's absolute time, taken as at most ``now`` (default: the server's
    clock; :func:`pooling_time`). ``count_passes``: this
    corner counts traversals (one corner per car does). A traversal that
    continues the previous chunk's last segment is not counted again.

    ``ctx``: a :class:`PoolContext` shared by the calls of one batch (its corners, in order); the caller
    calls ``ctx.finish()`` after the last, before the commit, and writes the contributions it returns
    (``app.batches.service.record_contributions``). Without one, a call is complete by itself, its
    contributions left unwritten.

    ``previous_segment_id``: the atom where the trip's previous chunk ended.
    """
    now = now or utcnow()
    own_ctx = ctx is None
    if ctx is None:
        ctx = PoolContext(session)
    visited: list[str] = []
    per_segment: dict[str, list[Window]] = defaultdict(list)
    segs: dict[str, PooledSegment] = {}
    usable = [w for w in windows
              if not (w.lat is None or w.lon is None or w.heading_deg is None or w.gd_n0_m3 is None)]
    cells = [h3.latlng_to_cell(w.lat, w.lon, h3_resolution) for w in usable]
    ctx.prefetch(set(cells))
    trip_bit = layout.trip_bitmap(vehicle_id, trip_id) if count_passes else None
    for w, cell in zip(usable, cells, strict=False):
        assert w.heading_deg is not None and w.lat is not None and w.lon is not None  # usable: filtered above
        t = pooling_time(window_time(w), now)  # a new atom's updated_at is its first pass's time
        seg = segment_for(cell=cell, heading_deg=w.heading_deg, ctx=ctx, updated_at=t)
        if trip_bit is not None:
            seg.trips_bitmap = layout.bitmap_or(seg.trips_bitmap, trip_bit)
        rw = recency_weight(t, tau_days)
        dof = np.nan_to_num(np.asarray(w.pool_dof, dtype=float))
        val = np.nan_to_num(np.asarray(w.pool_gd_m3, dtype=float))
        sums = ctx.sums[seg.atom_id] = ctx.sums_of(seg).plus_window(
            bin_weight=dof * rw, gd_m3=val, recency=rw, iri_m_per_km=w.iri_m_per_km,
            heading_rad=math.radians(w.heading_deg), lat_deg=w.lat, lon_deg=w.lon)
        seg.heading_deg = math.degrees(math.atan2(sums.heading_sin_sum, sums.heading_cos_sum)) % 360.0
        n = seg.n_windows = seg.n_windows + 1
        seg.lat, seg.lon = sums.lat_sum_deg / n, sums.lon_sum_deg / n
        if seg.updated_at is None or t > _aware(seg.updated_at):
            seg.updated_at = t
        if not visited or visited[-1] != seg.atom_id:
            visited.append(seg.atom_id)
        per_segment[seg.atom_id].append(w)
        segs[seg.atom_id] = seg
    # traversals, history, vehicles, batch contributions
    if count_passes:
        ctx.vehicles_known([sid for sid in per_segment
                            if not (sid == previous_segment_id and visited and visited[0] == sid)], vehicle_id)
    for seg_id, ws in per_segment.items():
        seg = segs[seg_id]
        gds = [w.gd_n0_m3 for w in ws if w.gd_n0_m3]
        gd = float(np.exp(np.mean(np.log(gds)))) if gds else None
        step_m = ws[0].end_m - ws[0].start_m if ws else 100.0
        continuing = seg_id == previous_segment_id and visited and visited[0] == seg_id
        if count_passes and not continuing:
            seg.passes += 1
            if gd:
                seg.log_gd_sum += math.log(gd)
                seg.log_gd_sq_sum += math.log(gd) ** 2
            # a segment's length: the mean length of road its passes covered (windows are 50 m apart)
            covered = max(step_m / 2.0, len(ws) * step_m / 2.0)
            seg.length_m = seg.length_m + (covered - seg.length_m) / seg.passes
            row = dict(segment_id=seg_id, batch_id=batch_id, vehicle_id=vehicle_id, corner=corner,
                       passed_at=pooling_time(window_time(ws[0]), now), windows=len(ws),
                       iso_class=iso8608.iso_class(gd) if gd else None,
                       gd_n0_m3=gd, waviness=_mean([w.waviness for w in ws]),
                       iri_m_per_km=_mean([w.iri_m_per_km for w in ws]),
                       speed_mps=_mean([w.mean_speed_mps for w in ws]))
            ctx.passes.append(row)
            ctx.last_pass[(seg_id, vehicle_id, corner)] = row
            if (seg_id, vehicle_id) not in ctx.seg_vehicles:
                ctx.seg_vehicles.add((seg_id, vehicle_id))
                ctx.vehicle_rows.append({"segment_id": seg_id, "vehicle_id": vehicle_id})
                seg.vehicles += 1
        elif count_passes:  # the traversal began in the previous chunk: that pass grows, as if uncut
            _extend_pass(session=session, seg=seg, vehicle_id=vehicle_id, trip_id=trip_id, corner=corner, ws=ws,
                         step_m=step_m, ctx=ctx)
        ctx.contributions.append(BatchContribution(batch_id=batch_id, atom_id=seg_id, corner=corner,
                                                   iso_class=iso8608.iso_class(gd) if gd else None, gd_n0_m3=gd))
    ctx.snapshot(per_segment)
    # successor links along the traversal, including across the chunk boundary
    if count_passes:
        chain = ([previous_segment_id] if previous_segment_id else []) + visited
        for pair in zip(chain, chain[1:], strict=False):
            if pair[0] != pair[1]:
                ctx.links[pair] = ctx.links.get(pair, 0) + 1
    if own_ctx:
        ctx.finish()
    return visited, (visited[-1] if visited else previous_segment_id)


class _PassRow:
    """The fields of a stored ``segment_passes`` row that :func:`_extend_pass` reads and changes."""

    # _PASS_FIELDS, set by name below (app.segments.models.SegmentPass's types)
    windows: int
    iso_class: str | None
    gd_n0_m3: float | None
    waviness: float | None
    iri_m_per_km: float | None
    speed_mps: float | None

    def __init__(self, row: Any) -> None:
        self.id: int = row.id
        for c in _PASS_FIELDS:
            setattr(self, c, getattr(row, c))


class _PendingPass:
    """A pass row not inserted yet (a dict of ``PoolContext.passes``), with the attribute access of _PassRow."""

    def __init__(self, row: dict[str, Any]) -> None:
        self.__dict__["row"] = row

    def __getattr__(self, name: str) -> Any:
        return self.__dict__["row"][name]

    def __setattr__(self, name: str, value: Any) -> None:
        self.__dict__["row"][name] = value


def _extend_pass(*, session: Session, seg: PooledSegment, vehicle_id: str, trip_id: str, corner: str,
                 ws: list[Window], step_m: float, ctx: PoolContext) -> None:
    """Add a chunk's windows to the pass its trip's previous chunk began: length, Gd(n0), spread, history.

    The pass is the newest of (segment, vehicle, corner): the one this context holds if it wrote or
    extended it (an earlier chunk of the same trip pooled in the same transaction), else the trip's newest
    stored one over this segment.
    """
    key = (seg.atom_id, vehicle_id, corner)
    held = ctx.last_pass.get(key)
    if held is None:
        row = session.execute(_PASS_LAST, {"k_seg": seg.atom_id, "k_vid": vehicle_id, "k_corner": corner,
                                           "k_tid": trip_id}).first()
        if row is None:
            return
        held = ctx.last_pass[key] = _PassRow(row)
    if not seg.passes:
        return
    prev = _PendingPass(held) if isinstance(held, dict) else held
    n_old, n_new = prev.windows or 0, len(ws)
    seg.length_m += n_new * step_m / 2.0 / seg.passes  # this pass covered n_new more windows
    gds = [w.gd_n0_m3 for w in ws if w.gd_n0_m3]
    if prev.gd_n0_m3 and gds:
        old_log = math.log(prev.gd_n0_m3)
        new_log = (n_old * old_log + sum(math.log(g) for g in gds)) / (n_old + len(gds))
        seg.log_gd_sum += new_log - old_log
        seg.log_gd_sq_sum += new_log ** 2 - old_log ** 2
        prev.gd_n0_m3 = math.exp(new_log)
        prev.iso_class = iso8608.iso_class(prev.gd_n0_m3)

    def merged(old: float | None, values: list[float | None]) -> float | None:
        new = _mean(values)
        if old is None or new is None:
            return old if new is None else new
        return (n_old * old + n_new * new) / (n_old + n_new)

    prev.waviness = merged(prev.waviness, [w.waviness for w in ws])
    prev.iri_m_per_km = merged(prev.iri_m_per_km, [w.iri_m_per_km for w in ws])
    prev.speed_mps = merged(prev.speed_mps, [w.mean_speed_mps for w in ws])
    prev.windows = n_old + n_new


def _mean(xs: Iterable[float | None]) -> float | None:
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return float(np.mean(xs)) if xs else None


def _aware(t: datetime) -> datetime:
    return t if t.tzinfo else t.replace(tzinfo=UTC)


def offset_point(lat: float, lon: float, heading_deg: float, distance_m: float) -> tuple[float, float]:
    """The point ``distance_m`` from (lat, lon) along ``heading_deg`` (local flat-earth, fine for < 1 km)."""
    rad = math.radians(heading_deg)
    dlat = distance_m * math.cos(rad) / EARTH_RADIUS_M
    dlon = distance_m * math.sin(rad) / (EARTH_RADIUS_M * math.cos(math.radians(lat)))
    return lat + math.degrees(dlat), lon + math.degrees(dlon)


def feature(seg: Segment, *, detail: bool = False, session: Session | None = None, history_limit: int = 50,
            history_offset: int = 0) -> dict[str, Any]:
    half = max(seg.length_m, 25.0) / 2.0
    a = offset_point(seg.lat, seg.lon, seg.heading_deg, -half)
    b = offset_point(seg.lat, seg.lon, seg.heading_deg, half)
    props = {
        "segment_id": seg.segment_id, "iso_class": seg.iso_class, "gd_n0_m3": seg.gd_n0_m3,
        "waviness": seg.waviness, "iri_m_per_km": seg.iri_m_per_km, "heading_deg": round(seg.heading_deg, 2),
        "length_m": round(max(seg.length_m, 25.0), 1), "passes": seg.passes, "vehicles": seg.vehicles,
        "confidence": round(seg.confidence, 3), "n_min_cycles_per_m": seg.n_min_cycles_per_m,
        "n_max_cycles_per_m": seg.n_max_cycles_per_m, "updated_at": iso_utc(seg.updated_at),
    }
    feat: dict[str, Any] = {"type": "Feature", "id": seg.segment_id,
            "geometry": {"type": "LineString", "coordinates": [[a[1], a[0]], [b[1], b[0]]]},
            "properties": props}
    if detail:
        assert session is not None, "detail=True reads the history: pass the session"
        w, ws = np.asarray(seg.psd_w), np.asarray(seg.psd_wsum)
        ok = w > 0
        n, g = POOL_N[ok], ws[ok] / w[ok]
        feat["psd"] = {"n_cycles_per_m": n.tolist(), "gd_m3": g.tolist()}
        bands = iso8608.octave_bands(n, g, band=(float(n.min()), float(n.max()))) if n.size >= 2 else []
        feat["octave_bands"] = [{"n_c_cycles_per_m": b_.n_c_cycles_per_m, "gd_m3": b_.gd_m3, "iso_class": b_.iso_class}
                                for b_ in bands if b_.n_bins > 0]
        rows = session.scalars(select(SegmentPass)
                               .where(SegmentPass.segment_id.in_(layout.members(session, seg.segment_id)))
                               .order_by(SegmentPass.passed_at.desc(), SegmentPass.id.desc())
                               .offset(history_offset).limit(history_limit)).all()
        feat["history"] = [{"passed_at": iso_utc(r.passed_at), "batch_id": r.batch_id,
                            "vehicle_id": r.vehicle_id, "corner": r.corner, "iso_class": r.iso_class,
                            "gd_n0_m3": r.gd_n0_m3, "waviness": r.waviness, "iri_m_per_km": r.iri_m_per_km,
                            "speed_mps": r.speed_mps, "windows": r.windows} for r in rows]
    return feat


def pass_time(start: datetime, seconds: float) -> datetime:
    return start + timedelta(seconds=float(seconds))
