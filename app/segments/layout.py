"""Segments as groups of atoms: a layout that reads the pooled atoms alone, so it does not depend on upload order.

Why two layers
--------------
Pooling adds each window to the atom of its centre's cell and direction
bucket (``app.segments.key``): sums, so the atoms are the same for every
order of the uploads. But a fixed partition cuts roads: a cell the road only
grazes, or one that a few metres of GPS error move some passes' windows into,
gets an atom with part of the passes (``benchmarks/bench_segment_layout.py``
counts them), against the contract's "passes a few metres apart land in one
segment". Telling such an atom from a stretch of its own needs the pooled
data; read while pooling, it would make the layout depend on what arrived
first. Here the rule reads only the atoms, after pooling, so it gives the
same layout for every order.

The rule
--------
An atom ``a`` joins (takes as its parent) an atom ``b`` of its own cell or a
neighbouring cell (H3 ring 1) that ranks above it (rank = (passes, windows,
id)), runs the same way (mean headings within
``JOIN_HEADING_DEG``), holds ``a`` on its stretch (``a``'s centre within
``LATERAL_M`` of ``b``'s axis and within ``b``'s half-length, at least
``MIN_HALF_LENGTH_M``, plus ``ALONG_SLACK_M`` along it), and for which one of:

* ``b`` has more passes: ``a`` holds part of the passes over ``b``'s stretch
  (a grazed cell, or a pass's start or end);
* the two are in one cell with headings within ``SAME_CELL_HEADING_DEG``: one
  road's passes cut by a direction-bucket border;
* their trips barely overlap (at most half of the smaller set): the passes
  over one stretch split between two cells by GPS error. Consecutive cells of
  a road are never joined this way: every pass drives through both.

Of the atoms that qualify it joins one of its own cell if there is one, else
the best-ranked. The root of an atom (follow the parents: ranks rise, so it
ends) names its segment. A segment's row (``segments``) is the sum of its atoms' rows, refitted;
its passes and vehicles are the distinct trips and vehicles of its atoms;
``segment_links`` are the atom links between different segments.

The trips of an atom are kept as a bitmap of ``BITMAP_BITS`` bits (a bit per
hash of vehicle and trip, OR-ed: commutative and of fixed size, however many
passes); set sizes are estimated by linear counting (Whang et al. [1]):
``n = -m ln(z / m)`` for ``z`` zero bits of ``m``.

Where it runs
-------------
``regroup(session, cells)`` after a batch's atoms are written, in the same
transaction: the parents of the atoms within ring 1 of the touched cells can
change (a parent depends on an atom and its ring-1 neighbours), read against
the atoms of ring 2; every member of a group that one of them belonged to is
re-rooted, and every group that gained, lost or changed a member is rewritten.

References
----------
[1] K.-Y. Whang, B. T. Vander-Zanden, H. M. Taylor, "A linear-time
    probabilistic counting algorithm for database applications", ACM TODS
    15(2), 208-229 (1990).
"""

from __future__ import annotations

import hashlib
import math
from collections import defaultdict
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any, cast, overload

import h3
import numpy as np
from sqlalchemy import Row, bindparam, delete, func, insert, select, update
from sqlalchemy.orm import Session

from app.batches.models import Batch
from app.segments.models import AtomLink, Segment, SegmentAtom, SegmentLink, SegmentPass, SegmentVehicle

if TYPE_CHECKING:
    from sqlalchemy import ColumnElement

#: Atoms of one road and direction: mean headings within this (opposite directions are ~180 deg apart). [deg]
JOIN_HEADING_DEG = 45.0
#: In one cell, atoms whose mean headings are this close are one road cut by a bucket border. [deg]
SAME_CELL_HEADING_DEG = 30.0
#: An atom lies on another's stretch within this distance of its axis (GPS error, lanes) [m] and within
#: its half-length (at least MIN_HALF_LENGTH_M) plus ALONG_SLACK_M along it [m].
LATERAL_M = 15.0
MIN_HALF_LENGTH_M = 50.0
ALONG_SLACK_M = 15.0
#: Size of an atom's trip bitmap (64 bytes): linear counting is within a few per cent up to ~500 trips.
BITMAP_BITS = 512
EARTH_RADIUS_M = 6371008.8

_A = SegmentAtom.__table__
_S = Segment.__table__
_POOLED = [c.key for c in _S.columns if c.key != "segment_id"]
_SUMMED = ["heading_x", "heading_y", "lat_sum", "lon_sum", "n_windows", "iri_wsum", "iri_w"]


def trip_bitmap(vehicle_id: str, trip_id: str) -> bytes:
    """The bitmap of one trip: one bit, chosen by a stable hash of (vehicle, trip)."""
    digest = hashlib.blake2b(f"{vehicle_id}\x00{trip_id}".encode(), digest_size=8).digest()
    return (1 << (int.from_bytes(digest, "big") % BITMAP_BITS)).to_bytes(BITMAP_BITS // 8, "big")


@overload
def bitmap_or(a: bytes | None, b: bytes) -> bytes: ...
@overload
def bitmap_or(a: bytes | None, b: bytes | None) -> bytes | None: ...
def bitmap_or(a: bytes | None, b: bytes | None) -> bytes | None:
    if a is None or b is None:
        return b if a is None else a
    return (int.from_bytes(a, "big") | int.from_bytes(b, "big")).to_bytes(BITMAP_BITS // 8, "big")


def estimated_trips(bitmap: bytes) -> float:
    """Distinct trips in ``bitmap``, by linear counting."""
    zeros = BITMAP_BITS - int.from_bytes(bitmap, "big").bit_count()
    return BITMAP_BITS * math.log(BITMAP_BITS / max(zeros, 0.5))


def trips_overlap_little(a: bytes | None, b: bytes | None) -> bool:
    """True when at most half of the smaller trip set is shared (False when either is unknown)."""
    if a is None or b is None:
        return False
    na, nb = estimated_trips(a), estimated_trips(b)
    shared = na + nb - estimated_trips(bitmap_or(a, b))
    return 2.0 * shared <= min(na, nb)


@overload
def heading_diff_deg(a: float, b: float) -> float: ...
@overload
def heading_diff_deg(a: np.ndarray, b: float) -> np.ndarray: ...
def heading_diff_deg(a: Any, b: float) -> Any:
    """The angle between two headings, 0-180 deg (elementwise when ``a`` is an array)."""
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _offset_m(lat0: float, lon0: float, lat: float, lon: float, heading_deg: float) -> tuple[float, float]:
    """(along, across) of a point from (lat0, lon0) in metres, along ``heading_deg`` (flat earth, < 1 km)."""
    north = math.radians(lat - lat0) * EARTH_RADIUS_M
    east = math.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    rad = math.radians(heading_deg)
    return east * math.sin(rad) + north * math.cos(rad), east * math.cos(rad) - north * math.sin(rad)


def _rank(a: Row[Any]) -> tuple[int, int, str]:
    return (a.passes, a.n_windows, a.atom_id)


def choose_parent(atom: Row[Any], neighbours: Iterable[Row[Any]]) -> str | None:
    """The atom ``atom`` joins among ``neighbours`` (atoms of its cell and ring 1), or None (it is a root)."""
    best = None
    for o in neighbours:
        if o.atom_id == atom.atom_id or _rank(o) <= _rank(atom):
            continue
        hd = heading_diff_deg(o.heading_deg, atom.heading_deg)
        if hd > JOIN_HEADING_DEG:
            continue
        if not (o.passes > atom.passes or (o.cell == atom.cell and hd <= SAME_CELL_HEADING_DEG)
                or trips_overlap_little(o.trips_bitmap, atom.trips_bitmap)):
            continue
        along, across = _offset_m(o.lat, o.lon, atom.lat, atom.lon, o.heading_deg)
        if abs(across) > LATERAL_M or abs(along) > max(o.length_m / 2.0, MIN_HALF_LENGTH_M) + ALONG_SLACK_M:
            continue
        if best is None or (o.cell == atom.cell, _rank(o)) > (best.cell == atom.cell, _rank(best)):
            best = o
    return None if best is None else best.atom_id


def _atoms_where(session: Session, clause: ColumnElement[bool]) -> dict[str, Row[Any]]:
    """The atoms ``clause`` selects, by id, without their spectra (the layout reads positions and counts)."""
    return {r.atom_id: r for r in session.execute(select(*_LIGHT).where(clause))}


def regroup(session: Session, touched: dict[str, str]) -> set[str]:
    """Recompute the parents near the atoms a batch pooled into and rewrite the segments that change.

    ``touched``: atom id -> cell, the atoms whose sums the batch changed (already written). Returns the ids
    of the segments rewritten or removed: those of the touched atoms, and the former and new segments of
    every atom whose parent or root changed.
    """
    cells = set(touched.values())
    ring1 = {c for cell in cells for c in h3.grid_disk(cell, 1)}
    ring2 = sorted({c for cell in ring1 for c in h3.grid_disk(cell, 1)})
    atoms: dict[str, Row[Any]] = {}
    for i in range(0, len(ring2), 500):
        atoms.update(_atoms_where(session, _A.c.cell.in_(ring2[i:i + 500])))
    by_cell: dict[str, list[Row[Any]]] = defaultdict(list)
    for a in atoms.values():
        by_cell[a.cell].append(a)
    parent = {aid: a.parent_id for aid, a in atoms.items()}
    near = [a for a in atoms.values() if a.cell in ring1]
    moved: list[Row[Any]] = []
    for a in near:
        p = parent[a.atom_id] = choose_parent(a, [o for c in h3.grid_disk(a.cell, 1) for o in by_cell.get(c, ())])
        if p != a.parent_id:
            moved.append(a)
    # every member of a group that a moved atom was in may change its root: load them
    old_groups = {a.segment_id for a in moved}
    if old_groups:
        for aid, a in _atoms_where(session, _A.c.segment_id.in_(sorted(old_groups))).items():
            if aid not in atoms:
                atoms[aid] = a
                parent[aid] = a.parent_id

    def root(aid: str) -> str:
        for _ in range(100_000):  # ranks rise along parents: no cycle, unless the rows were damaged
            p = parent.get(aid)
            if p is None:
                return aid
            if p not in parent:  # a stored parent outside what is loaded: its own stored parent goes on
                got = session.execute(select(_A.c.parent_id).where(_A.c.atom_id == p)).first()
                parent[p] = None if got is None else got.parent_id
            aid = p
        raise RuntimeError(f"segment_atoms: a parent cycle through {aid}")

    groups = set(old_groups)
    changes: list[dict[str, str | None]] = []
    candidates = {a.atom_id for a in moved} | {aid for aid, a in atoms.items() if a.segment_id in old_groups}
    for aid in sorted(candidates):
        a = atoms[aid]
        new_root = root(aid)
        if (parent[aid], new_root) != (a.parent_id, a.segment_id):
            changes.append({"k_id": aid, "k_parent": parent[aid], "k_root": new_root})
            groups.update((a.segment_id, new_root))
    for aid in touched:
        groups.add(root(aid))
    if changes:
        session.execute(_SET_GROUP, changes)
    _materialise(session, groups)
    return groups


_SET_GROUP = update(_A).where(_A.c.atom_id == bindparam("k_id")).values(
    parent_id=bindparam("k_parent"), segment_id=bindparam("k_root"))


def _distinct_counts(session: Session, groups: list[str]) -> dict[str, tuple[int, int]]:
    """(distinct trips, distinct vehicles) that passed the atoms of each of ``groups``, by group."""
    trips = select(_A.c.segment_id.label("g"), SegmentPass.vehicle_id, Batch.trip_id, SegmentPass.corner).join(
        SegmentPass, SegmentPass.segment_id == _A.c.atom_id).join(
        Batch, Batch.batch_id == SegmentPass.batch_id).where(_A.c.segment_id.in_(groups)).distinct().subquery()
    vehicles = select(_A.c.segment_id.label("g"), SegmentVehicle.vehicle_id).join(
        SegmentVehicle, SegmentVehicle.segment_id == _A.c.atom_id).where(
        _A.c.segment_id.in_(groups)).distinct().subquery()
    n_trips = dict(session.execute(select(trips.c.g, func.count()).group_by(trips.c.g)).all())
    n_vehicles = dict(session.execute(select(vehicles.c.g, func.count()).group_by(vehicles.c.g)).all())
    return {g: (int(n_trips.get(g, 0)), int(n_vehicles.get(g, 0))) for g in groups}


_LIGHT = [c for c in _A.c if c.key not in ("psd_wsum", "psd_w")]


def _materialise(session: Session, groups: set[str]) -> None:
    """Rewrite the ``segments`` rows of ``groups`` from their atoms, and the links that touch them.

    A segment of one atom is its atom's row, copied in the database; a segment of several is summed here.
    """
    # (imported here: service imports this module)
    from app.segments.service import PooledSegment, refit

    want = sorted(groups)
    size: dict[str, int] = {}
    for i in range(0, len(want), 500):
        size.update(session.execute(select(_A.c.segment_id, func.count()).where(
            _A.c.segment_id.in_(want[i:i + 500])).group_by(_A.c.segment_id)).all())
    for i in range(0, len(want), 500):
        session.execute(delete(_S).where(_S.c.segment_id.in_(want[i:i + 500])))
    singles = sorted(g for g, n in size.items() if n == 1)
    for i in range(0, len(singles), 500):
        session.execute(insert(_S).from_select(["segment_id", *_POOLED], select(_A.c.atom_id, *[
            _A.c[c] for c in _POOLED]).where(_A.c.atom_id.in_(singles[i:i + 500]), _A.c.segment_id == _A.c.atom_id)))
    multis = sorted(g for g, n in size.items() if n > 1)
    rows: dict[str, list[Row[Any]]] = defaultdict(list)
    for i in range(0, len(multis), 500):
        for r in session.execute(select(_A).where(_A.c.segment_id.in_(multis[i:i + 500]))):
            rows[r.segment_id].append(r)
    counts = _distinct_counts(session, multis) if multis else {}
    out: list[dict[str, Any]] = []
    for gid, mem in rows.items():
        root = next((r for r in mem if r.atom_id == gid), None)
        if root is None:  # a group whose root atom is gone (not made by this code): nothing to show
            continue
        seg = PooledSegment(**{c: getattr(root, c) for c in _POOLED}, segment_id=gid)
        for c in _SUMMED:
            setattr(seg, c, sum(getattr(r, c) for r in mem))
        seg.psd_wsum = np.sum([r.psd_wsum for r in mem], axis=0).tolist()
        seg.psd_w = np.sum([r.psd_w for r in mem], axis=0).tolist()
        seg.passes, seg.vehicles = counts[gid]
        atom_passes = sum(r.passes for r in mem)
        # a pass over two atoms covered both: the mean length a pass covered is the sum over atoms
        seg.length_m = sum(r.length_m * r.passes for r in mem) / max(seg.passes, 1)
        # the spread between passes, over the passes of each atom (refit divides by seg.passes)
        scale = seg.passes / atom_passes if atom_passes else 0.0
        seg.log_gd_sum = sum(r.log_gd_sum for r in mem) * scale
        seg.log_gd_sq_sum = sum(r.log_gd_sq_sum for r in mem) * scale
        seg.heading_deg = math.degrees(math.atan2(seg.heading_x, seg.heading_y)) % 360.0
        seg.lat, seg.lon = seg.lat_sum / seg.n_windows, seg.lon_sum / seg.n_windows
        seg.updated_at = max(r.updated_at for r in mem)
        refit(seg)
        out.append({c: getattr(seg, c) for c in ["segment_id", *_POOLED]})
    if out:
        session.execute(insert(_S), out)
    _relink(session, want)


def _relink(session: Session, groups: list[str]) -> None:
    """``segment_links`` from and to ``groups``: their atoms' links, between different segments."""
    L, FA, TA = AtomLink.__table__, _A.alias("fa"), _A.alias("ta")
    # (the count labelled: a Row's .count is also Sequence.count to a type checker)
    q = select(L.c.from_atom_id, L.c.to_atom_id, L.c.count.label("n"), FA.c.segment_id.label("g_from"),
               TA.c.segment_id.label("g_to")).join(FA, FA.c.atom_id == L.c.from_atom_id).join(
        TA, TA.c.atom_id == L.c.to_atom_id)
    links: dict[tuple[str, str], int] = defaultdict(int)
    seen = set()
    for i in range(0, len(groups), 500):
        part = groups[i:i + 500]
        for col in (FA.c.segment_id, TA.c.segment_id):
            for r in session.execute(q.where(col.in_(part))):
                if (r.from_atom_id, r.to_atom_id) in seen:
                    continue
                seen.add((r.from_atom_id, r.to_atom_id))
                if r.g_from != r.g_to:
                    links[(r.g_from, r.g_to)] += r.n
    SL = SegmentLink.__table__
    for i in range(0, len(groups), 500):
        part = groups[i:i + 500]
        session.execute(delete(SL).where(SL.c.from_segment_id.in_(part)))
        session.execute(delete(SL).where(SL.c.to_segment_id.in_(part)))
    if links:
        session.execute(insert(SL), [{"from_segment_id": a, "to_segment_id": b, "count": n}
                                     for (a, b), n in sorted(links.items())])


def segment_of(session: Session, segment_or_atom_id: str) -> str | None:
    """The id of the segment that ``segment_or_atom_id`` is (or is an atom of), None if unknown.

    An atom that joined another keeps its id: a client holding it is answered with its segment.
    """
    got: str | None = session.execute(select(_S.c.segment_id).where(_S.c.segment_id == segment_or_atom_id)).scalar()
    if got is not None:
        return got
    return cast("str | None",
                session.execute(select(_A.c.segment_id).where(_A.c.atom_id == segment_or_atom_id)).scalar())


def members(session: Session, segment_id: str) -> list[str]:
    """The atoms of segment ``segment_id`` (the id itself for a segment stored before atoms existed)."""
    ids = list(session.scalars(select(_A.c.atom_id).where(_A.c.segment_id == segment_id).order_by(_A.c.atom_id)))
    return ids or [segment_id]
