"""The segment layout is a function of the uploads, not of their order (app.segments.service, app.segments.key).

Synthetic windows are pooled straight through ``pool_windows`` (no estimator): passes of one curved road
in both directions by three cars, each pass cut at its own start (windows every 50 m), with correlated GPS
position error, a lane offset and heading noise, and a roughness that changes along the road (so a window
pooled into a neighbouring segment changes that segment's spectrum, not only its counts).
"""

from __future__ import annotations

import itertools
import math
import random
from datetime import UTC, datetime, timedelta

import h3
import numpy as np
import pytest
from sqlalchemy import create_engine, insert, select
from sqlalchemy.orm import Session

from app import migrate
from app.batches.models import Batch
from app.segments import key
from app.segments.models import Segment, SegmentAtom, SegmentLink, SegmentPass
from app.segments.service import POOL_N, PoolContext, pool_windows
from tests.factories.segments import (
    LAT0,
    LON0,
    M_PER_DEG_LAT,
    RES,
    ROAD_LENGTH_M,
    STEP_M,
    WINDOW_M,
    road_pass,
    road_point,
    straight_pass,
)


def _uploads(seed: int = 7) -> list[dict]:
    """Twelve single-pass batches: three cars, each driving the road twice each way, on different days."""
    gen = np.random.default_rng(seed)
    out = []
    for car in range(3):
        for k in range(4):
            forward = k % 2 == 0
            ws = road_pass(forward=forward, cut_m=float(gen.uniform(0.0, STEP_M)), gps_sigma_m=3.0,
                       heading_sigma_deg=3.0, gen=gen)
            out.append({"batch_id": f"b-{car}-{k}", "vehicle_id": f"car-{car}", "trip_id": f"t-{car}-{k}",
                        "start": datetime(2026, 12, 1 + 2 * k + car, 8, tzinfo=UTC), "windows": ws})
    return out


@pytest.fixture
def engine(tmp_path):
    url = f"sqlite:///{tmp_path / 'layout.db'}"
    migrate.upgrade(url)
    eng = create_engine(url)  # (foreign keys not enforced: no vehicle rows needed)
    yield eng
    eng.dispose()


def _pool(engine, uploads) -> None:
    """Pool each upload in its own transaction, in the order given, as the worker does one batch at a time."""
    for up in uploads:
        with Session(engine) as s:
            s.execute(insert(Batch.__table__).values(
                batch_id=up["batch_id"], vehicle_id=up["vehicle_id"], trip_id=up["trip_id"], seq=0,
                body_sha256="0" * 64, sample_rate_hz=500.0, n_samples=1, start_time=up["start"], status="done"))
            ctx = PoolContext(s)
            pool_windows(session=s, batch_id=up["batch_id"], vehicle_id=up["vehicle_id"], trip_id=up["trip_id"],
                         corner="FL", windows=up["windows"],
                         window_time=lambda w, t0=up["start"]: t0 + timedelta(seconds=w.center_time_s),
                         tau_days=30.0, h3_resolution=RES, count_passes=True, previous_segment_id=None, ctx=ctx)
            ctx.finish()
            s.commit()


def _layout(engine) -> tuple[dict, dict, dict]:
    """(segments by id, links, passes by segment): everything a reader of the segments could compare."""
    with Session(engine) as s:
        segs = {r.segment_id: r for r in s.scalars(select(Segment))}
        links = {(r.from_segment_id, r.to_segment_id): r.count for r in s.scalars(select(SegmentLink))}
        passes: dict = {}
        for r in s.scalars(select(SegmentPass)):
            passes.setdefault(r.segment_id, set()).add((r.batch_id, r.windows))
        s.expunge_all()
    return segs, links, passes


def _differences(a, b) -> list[str]:
    """What differs between two layouts, one line per segment (empty when they agree)."""
    (sa, la, pa), (sb, lb, pb) = a, b
    out = []
    for sid in sorted(sa.keys() | sb.keys()):
        x, y = sa.get(sid), sb.get(sid)
        if x is None or y is None:
            out.append(f"{sid}: only in {'the first' if y is None else 'the second'} layout")
            continue
        for col in ("cell", "n_windows", "passes", "vehicles", "iso_class"):
            if getattr(x, col) != getattr(y, col):
                out.append(f"{sid}: {col} {getattr(x, col)} != {getattr(y, col)}")
        for col in ("heading_deg", "lat", "lon", "length_m", "gd_n0_m3", "iri_m_per_km", "confidence"):
            u, v = getattr(x, col), getattr(y, col)
            if (u is None) != (v is None) or (u is not None and not math.isclose(u, v, rel_tol=1e-9, abs_tol=1e-9)):
                out.append(f"{sid}: {col} {u} != {v}")
        if not np.allclose(x.psd_wsum, y.psd_wsum, rtol=1e-9, atol=0.0) or \
                not np.allclose(x.psd_w, y.psd_w, rtol=1e-9, atol=0.0):
            out.append(f"{sid}: pooled spectrum differs")
        if pa.get(sid) != pb.get(sid):
            out.append(f"{sid}: passes {sorted(pa.get(sid, ()))} != {sorted(pb.get(sid, ()))}")
    if la != lb:
        out.append(f"links differ: {sorted(set(la.items()) ^ set(lb.items()))}")
    return out


def test_the_same_uploads_in_any_order_give_the_same_segments_and_links(tmp_path):
    uploads = _uploads()
    orders = [list(uploads), list(reversed(uploads))]
    rng = random.Random(3)
    for _ in range(2):
        orders.append(rng.sample(uploads, len(uploads)))
    layouts = []
    for k, order in enumerate(orders):
        url = f"sqlite:///{tmp_path / f'order{k}.db'}"
        migrate.upgrade(url)
        eng = create_engine(url)
        _pool(eng, order)
        layouts.append(_layout(eng))
        eng.dispose()
    total_windows = sum(len(u["windows"]) for u in uploads)
    for k, lay in enumerate(layouts):
        assert sum(sg.n_windows for sg in lay[0].values()) == total_windows  # nothing lost in any order
        assert _differences(layouts[0], lay) == [], f"order {k} differs from order 0"
    # and the atoms are the ones the key gives: every window in its own centre's cell and direction bucket
    want: dict = {}
    for up in uploads:
        for w in up["windows"]:
            sid = key.segment_key(h3.latlng_to_cell(w.lat, w.lon, RES), w.heading_deg)
            want[sid] = want.get(sid, 0) + 1
    eng = create_engine(f"sqlite:///{tmp_path / 'order0.db'}")
    with Session(eng) as s:
        atoms = {a.atom_id: a for a in s.scalars(select(SegmentAtom))}
    eng.dispose()
    assert {aid: a.n_windows for aid, a in atoms.items()} == want
    # each segment is a group of atoms, named by its root, and holds their windows
    segs = layouts[0][0]
    for sid, sg in segs.items():
        assert atoms[sid].parent_id is None
        assert sg.n_windows == sum(a.n_windows for a in atoms.values() if a.segment_id == sid)
    assert {a.segment_id for a in atoms.values()} == set(segs)


def _along_m(lat: float, lon: float) -> float:
    """Distance along the road of the point nearest (lat, lon) (the test road's arc from the origin). [m]"""
    north = (lat - LAT0) * M_PER_DEG_LAT
    east = (lon - LON0) * M_PER_DEG_LAT * math.cos(math.radians(LAT0))
    s_grid = np.arange(0.0, ROAD_LENGTH_M, 1.0)
    pts = np.array([road_point(s, 10.0)[:2] for s in s_grid])
    return float(s_grid[np.argmin(np.hypot(pts[:, 0] - north, pts[:, 1] - east))])


@pytest.mark.parametrize("seed", [7, 11, 13])
def test_every_pass_over_a_stretch_lands_in_its_segment(engine, seed):
    """GPS error of 3 m and heading noise of 3 deg: no segment away from the road's ends pools only part of the
    passes that drove that way (a cell the road grazes, a bucket border or a cell border crossed by GPS error
    would each give one with the atoms alone)."""
    uploads = _uploads(seed)
    _pool(engine, uploads)
    each_way = len(uploads) // 2
    with Session(engine) as s:
        segs = list(s.scalars(select(Segment)))
        atoms = list(s.scalars(select(SegmentAtom)))
    side = [(sg.segment_id, sg.passes) for sg in segs
            if WINDOW_M < _along_m(sg.lat, sg.lon) < ROAD_LENGTH_M - WINDOW_M and sg.passes < each_way]
    assert side == []
    assert len(atoms) > len(segs)  # (the atoms alone would have split some: the rule had work to do)


def test_opposite_directions_never_share_a_segment(engine):
    _pool(engine, _uploads(seed=11))
    with Session(engine) as s:
        dirs: dict = {}
        for p in s.scalars(select(SegmentPass)):
            dirs.setdefault(p.segment_id, set()).add(int(p.batch_id.rsplit("-", 1)[1]) % 2)  # 0 forward, 1 back
    assert dirs and all(len(d) == 1 for d in dirs.values())


def test_a_straight_pass_gives_one_segment_per_cell_crossed_in_order_with_links(engine):
    gen = np.random.default_rng(5)
    for k, heading in enumerate((0.0, 37.0, 90.0, 251.0)):  # 5 km apart: no cell shared
        ws = straight_pass(origin_north_m=5000.0 * k, heading_deg=heading, cut_m=13.0, length_m=2000.0, gen=gen)
        with Session(engine) as sess:
            ctx = PoolContext(sess)
            visited, last = pool_windows(
                session=sess, batch_id=f"straight-{heading}", vehicle_id="car", trip_id=f"t-{heading}", corner="FL",
                windows=ws, window_time=lambda w: datetime(2026, 12, 1, tzinfo=UTC), tau_days=30.0,
                h3_resolution=RES, count_passes=True, previous_segment_id=None, ctx=ctx)
            ctx.finish()
            sess.commit()
            cells = [h3.latlng_to_cell(w.lat, w.lon, RES) for w in ws]
            crossed = [c for i, c in enumerate(cells) if i == 0 or c != cells[i - 1]]
            assert len(set(crossed)) == len(crossed)  # a straight line enters a (convex) cell once
            assert [sid.rsplit("-", 1)[0] for sid in visited] == crossed
            assert visited == [key.segment_key(c, heading) for c in crossed] and last == visited[-1]
            segs = {r.segment_id: r for r in sess.scalars(select(Segment).where(Segment.segment_id.in_(visited)))}
            assert [segs[sid].cell for sid in visited] == crossed
            assert all(segs[sid].passes == 1 for sid in visited)
            links = {(r.from_segment_id, r.to_segment_id): r.count for r in sess.scalars(
                select(SegmentLink).where(SegmentLink.from_segment_id.in_(visited)))}
            assert links == {(a, b): 1 for a, b in itertools.pairwise(visited)}


def _add_former(s: Session, **cols) -> None:
    """A segment stored before atoms existed, as migration 0007 leaves it: its row, and an atom of the same id."""
    s.add(Segment(**cols))
    s.add(SegmentAtom(atom_id=cols["segment_id"], parent_id=None, trips_bitmap=None, **cols))


def test_a_segment_under_a_former_id_keeps_its_sums_and_its_id_for_the_new_windows_on_its_stretch(engine):
    ws = road_pass(forward=True, cut_m=0.0, gps_sigma_m=0.0, heading_sigma_deg=0.0, gen=np.random.default_rng(1))
    cell = h3.latlng_to_cell(ws[3].lat, ws[3].lon, RES)
    old_id = f"{cell}-00"  # the former form: <cell>-<sector of 22.5 deg>
    n = POOL_N.size
    with Session(engine) as s:
        _add_former(s, segment_id=old_id, cell=cell, heading_deg=ws[3].heading_deg, lat=ws[3].lat, lon=ws[3].lon,
                      n_windows=4, length_m=100.0, psd_wsum=[1e-6] * n, psd_w=[1.0] * n, passes=2, vehicles=1,
                      iso_class="C", gd_n0_m3=256e-6, confidence=0.3,
                      updated_at=datetime(2026, 11, 1, tzinfo=UTC))
        s.commit()
    _pool(engine, [{"batch_id": "b-new", "vehicle_id": "car", "trip_id": "t", "windows": ws,
                    "start": datetime(2026, 12, 1, tzinfo=UTC)}])
    with Session(engine) as s:
        old = s.get(SegmentAtom, old_id)
        assert (old.n_windows, old.passes, old.iso_class, old.segment_id) == (4, 2, "C", old_id)
        # the new windows of its cell and direction go to an atom of the new key, which joins the former segment
        # (it holds more passes, in the same cell and direction): the segment keeps its id and gains the pass
        new_id = key.segment_key(cell, ws[3].heading_deg)
        new = s.get(SegmentAtom, new_id)
        assert (new.passes, new.parent_id, new.segment_id) == (1, old_id, old_id)
        assert s.get(Segment, new_id) is None
        seg = s.get(Segment, old_id)
        # passes: the distinct trips of its pass rows (none stored here for the former)
        assert seg.n_windows == 4 + new.n_windows and seg.passes == 1


def test_a_trip_going_on_from_a_former_segment_links_into_the_new_ones_and_road_ahead_walks_them(engine):
    """A trip in flight over the upgrade: its stored last segment has a former id; its next chunk's windows go
    to keys, the traversal links the former segment to the first of them, and road ahead walks across."""
    from app.roadahead.service import road_ahead_db

    gen = np.random.default_rng(2)
    ws = straight_pass(origin_north_m=0.0, heading_deg=90.0, cut_m=0.0, length_m=800.0, gen=gen)
    w0 = ws[0]
    cell0 = h3.latlng_to_cell(w0.lat, w0.lon, RES)
    old_id = f"{cell0}-04"  # 90 deg in the former 22.5 deg sectors
    n = POOL_N.size
    with Session(engine) as s:
        _add_former(s, segment_id=old_id, cell=cell0, heading_deg=90.0, lat=w0.lat, lon=w0.lon, n_windows=3,
                      length_m=100.0, psd_wsum=[256e-6 * float(v / 0.1) ** -2 for v in POOL_N], psd_w=[1.0] * n,
                      passes=1, vehicles=1, iso_class="C", gd_n0_m3=256e-6, confidence=0.3,
                      updated_at=datetime(2026, 11, 1, tzinfo=UTC))
        s.commit()
    later = ws[2:]  # the next chunk begins past the former segment's stretch
    with Session(engine) as s:
        s.execute(insert(Batch.__table__).values(
            batch_id="b-next", vehicle_id="car", trip_id="t", seq=1, body_sha256="0" * 64, sample_rate_hz=500.0,
            n_samples=1, start_time=datetime(2026, 12, 1, tzinfo=UTC), status="done"))
        ctx = PoolContext(s)
        visited, _ = pool_windows(session=s, batch_id="b-next", vehicle_id="car", trip_id="t", corner="FL",
                                  windows=later, window_time=lambda w: datetime(2026, 12, 1, tzinfo=UTC),
                                  tau_days=30.0, h3_resolution=RES, count_passes=True,
                                  previous_segment_id=old_id, ctx=ctx)
        ctx.finish()
        s.commit()
        assert old_id not in visited
        assert s.get(SegmentLink, (old_id, visited[0])).count == 1
        got = road_ahead_db(session=s, lat=w0.lat, lon=w0.lon, heading_deg=90.0, speed_mps=20.0,
                            horizon_m=5000.0, resolution=RES)
    assert got["matched_segment_id"] == old_id
    assert [e["segment_id"] for e in got["segments"]] == [old_id, *visited]


def test_an_atom_that_joined_a_segment_still_names_it(engine):
    """An atom id handed out before its atom joined another (e.g. in a batch's segments) still resolves."""
    from app.segments import layout

    _pool(engine, _uploads(seed=13))
    with Session(engine) as s:
        joined = [a for a in s.scalars(select(SegmentAtom)) if a.parent_id is not None]
        assert joined
        for a in joined:
            assert layout.segment_of(s, a.atom_id) == a.segment_id != a.atom_id
            assert s.get(Segment, a.atom_id) is None and s.get(Segment, a.segment_id) is not None
            assert a.atom_id in layout.members(s, a.segment_id)
        assert layout.segment_of(s, "no-such-id") is None


def test_trip_bitmaps_count_and_overlap():
    from app.segments import layout

    def bitmap(trips):
        out = None
        for t in trips:
            out = layout.bitmap_or(out, layout.trip_bitmap("car", t))
        return out

    a, b = bitmap(f"t{i}" for i in range(40)), bitmap(f"u{i}" for i in range(40))
    assert abs(layout.estimated_trips(a) - 40) < 4 and layout.bitmap_or(a, a) == a
    assert layout.trips_overlap_little(a, b)  # disjoint sets
    assert not layout.trips_overlap_little(a, bitmap(f"t{i}" for i in range(10, 50)))  # 30 of 40 shared
    assert not layout.trips_overlap_little(a, None)  # unknown (a former segment): never "disjoint"
    assert layout.bitmap_or(layout.bitmap_or(a, b), a) == layout.bitmap_or(b, a)  # commutative, idempotent
