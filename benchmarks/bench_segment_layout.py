"""Segment layout stability under upload order, and pooling cost per window (``app.segments.service.pool_windows``).

Synthetic windows straight into ``pool_windows`` (no estimator, one SQLite file per order, one transaction per
upload as the worker does): ``--roads`` curved roads of 1.5 km at random headings, each driven both ways by
``--cars`` cars ``--passes`` times each way, every pass cut at its own start (windows every 50 m), with a
correlated GPS error (``--gps-m``, 1 sigma), a lane offset and a window heading error (``--heading-deg``).

Prints, for ``--orders`` random permutations of the uploads against the first order: how many segments differ
(only in one layout, or another window count, pass count or pooled spectrum), the segments per (cell, true
direction of travel) and the time per window of ``pool_windows`` alone and of pooling with ``finish`` and the
commit (wall, and the process CPU time of pool_windows). Run it against another checkout with
``PYTHONPATH=<checkout>`` (the script itself needs only what the old code had too)::

    PYTHONPATH=. .venv/bin/python benchmarks/bench_segment_layout.py
    PYTHONPATH=/tmp/old .venv/bin/python benchmarks/bench_segment_layout.py [--key-scheme cell]

Timing figures are wall times: other work on the machine makes them noisy.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import statistics
import sys
import tempfile
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

import h3
import numpy as np
from sqlalchemy import create_engine, insert, select
from sqlalchemy.orm import Session

from app import migrate
from app.batches.models import Batch
from app.segments.models import Segment, SegmentLink
from app.segments.service import PoolContext, pool_windows

sys.path.append(str(Path(__file__).resolve().parents[1]))  # tests.factories; app, estimator from PYTHONPATH
from tests.factories.segments import LANE_M, M_PER_DEG_LAT, RES, STEP_M, WINDOW_M, segment_window  # as the tests


def _uploads(args) -> list[dict]:
    gen = np.random.default_rng(args.seed)
    out = []
    length = 1500.0
    for road in range(args.roads):
        lat0, lon0 = 57.70 + 0.05 * road, 11.97
        h0 = math.radians(gen.uniform(0.0, 360.0))
        k = gen.choice([-1.0, 1.0]) / gen.uniform(800.0, 5000.0)  # curvature [1/m]
        for car in range(args.cars):
            for p in range(2 * args.passes):
                forward = p % 2 == 0
                bias = gen.normal(0.0, args.gps_m, 2)
                cut = gen.uniform(0.0, STEP_M)
                ws = []
                for i, sd in enumerate(np.arange(cut + WINDOW_M / 2.0, length - WINDOW_M / 2.0, STEP_M)):
                    s = sd if forward else length - sd
                    north = (math.sin(h0 + k * s) - math.sin(h0)) / k
                    east = (math.cos(h0) - math.cos(h0 + k * s)) / k
                    hdg = math.degrees(h0 + k * s) + (0.0 if forward else 180.0)
                    right = math.radians(hdg + 90.0)
                    err = bias + gen.normal(0.0, args.gps_m / 3.0, 2)
                    n_m = north + LANE_M * math.cos(right) + err[0]
                    e_m = east + LANE_M * math.sin(right) + err[1]
                    lat = lat0 + n_m / M_PER_DEG_LAT
                    lon = lon0 + e_m / (M_PER_DEG_LAT * math.cos(math.radians(lat0)))
                    gd = 64e-6 * 4.0 ** (1.0 + math.sin(s / 250.0))
                    w = segment_window(i, lat, lon, hdg + gen.normal(0.0, args.heading_deg), gd, i * 2.5, gen)
                    w.true_direction, w.true_s_m = (road, forward), s
                    ws.append(w)
                out.append({"batch_id": f"b-{road}-{car}-{p}", "vehicle_id": f"car-{car}",
                            "trip_id": f"t-{road}-{car}-{p}",
                            "start": datetime(2026, 12, 1, tzinfo=UTC) + timedelta(hours=len(out)), "windows": ws})
    return out


def _pool(url: str, uploads, scheme: dict) -> tuple[float, float, float]:
    """Seconds in pool_windows, in pool_windows + finish + commit (wall), and CPU seconds of pool_windows."""
    engine = create_engine(url)
    t_pool = t_all = c_pool = 0.0
    for up in uploads:
        with Session(engine) as s:
            s.execute(insert(Batch.__table__).values(
                batch_id=up["batch_id"], vehicle_id=up["vehicle_id"], trip_id=up["trip_id"], seq=0,
                body_sha256="0" * 64, sample_rate_hz=500.0, n_samples=1, start_time=up["start"], status="done"))
            s.flush()
            c0, t0 = time.process_time(), time.perf_counter()
            ctx = PoolContext(s)
            pool_windows(session=s, batch_id=up["batch_id"], vehicle_id=up["vehicle_id"], trip_id=up["trip_id"],
                         corner="FL", windows=up["windows"],
                         window_time=lambda w, t0_=up["start"]: t0_ + timedelta(seconds=w.center_time_s),
                         tau_days=30.0, h3_resolution=RES, count_passes=True, previous_segment_id=None, ctx=ctx,
                         **scheme)
            t1, c1 = time.perf_counter(), time.process_time()
            ctx.finish()
            s.commit()
            t2 = time.perf_counter()
            t_pool += t1 - t0
            t_all += t2 - t0
            c_pool += c1 - c0
    engine.dispose()
    return t_pool, t_all, c_pool


def _layout(url: str) -> tuple[dict, dict]:
    engine = create_engine(url)
    with Session(engine) as s:
        segs = {r.segment_id: (r.cell, r.n_windows, r.passes, np.asarray(r.psd_wsum), np.asarray(r.psd_w))
                for r in s.scalars(select(Segment))}
        links = {(r.from_segment_id, r.to_segment_id): r.count for r in s.scalars(select(SegmentLink))}
    engine.dispose()
    return segs, links


def _differing(a: dict, b: dict) -> int:
    n = 0
    for sid in a.keys() | b.keys():
        x, y = a.get(sid), b.get(sid)
        if x is None or y is None or x[:3] != y[:3] or not (np.allclose(x[3], y[3], rtol=1e-9, atol=0.0)
                                                            and np.allclose(x[4], y[4], rtol=1e-9, atol=0.0)):
            n += 1
    return n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--roads", type=int, default=6)
    ap.add_argument("--cars", type=int, default=3)
    ap.add_argument("--passes", type=int, default=2, help="passes each way per car and road")
    ap.add_argument("--orders", type=int, default=5)
    ap.add_argument("--gps-m", type=float, default=3.0)
    ap.add_argument("--heading-deg", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--key-scheme", default=None, help="pool_windows(key_scheme=...) of a checkout that had it "
                                                          "(before migration 0007); omitted: the code's default")
    args = ap.parse_args()
    scheme = {} if args.key_scheme is None else {"key_scheme": args.key_scheme}
    uploads = _uploads(args)
    n_windows = sum(len(u["windows"]) for u in uploads)
    print(f"code: {os.environ.get('PYTHONPATH', '.')}, key scheme {args.key_scheme or 'default'}; "
          f"{len(uploads)} uploads, {n_windows} windows; "
          f"gps {args.gps_m} m, heading {args.heading_deg} deg; load average {os.getloadavg()[0]:.2f}")
    rng = random.Random(args.seed)
    orders = [list(uploads)] + [rng.sample(uploads, len(uploads)) for _ in range(args.orders)]
    layouts, t_pool, t_all, c_pool = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for k, order in enumerate(orders):
            url = f"sqlite:///{tmp}/o{k}.db"
            migrate.upgrade(url)
            tp, ta, cp = _pool(url, order, scheme)
            c_pool.append(cp / n_windows * 1e6)
            t_pool.append(tp / n_windows * 1e6)
            t_all.append(ta / n_windows * 1e6)
            layouts.append(_layout(url))
        # the segment each atom is part of in order 0 (code with atoms: app.segments.layout; else none)
        atom_segment: dict = {}
        try:
            from app.segments.models import SegmentAtom
        except ImportError:
            SegmentAtom = None
        if SegmentAtom is not None:
            engine = create_engine(f"sqlite:///{tmp}/o0.db")
            with Session(engine) as s:
                atom_segment = dict(s.execute(select(SegmentAtom.atom_id, SegmentAtom.segment_id)).all())
            engine.dispose()
            print(f"atoms in order 0: {len(atom_segment)}, in {len(set(atom_segment.values()))} segments")
    base_segs, base_links = layouts[0]
    diffs = [_differing(base_segs, segs) for segs, _l in layouts[1:]]
    link_diffs = [len(set(base_links.items()) ^ set(links.items())) for _s, links in layouts[1:]]
    print(f"segments in order 0: {len(base_segs)}; per permutation, segments differing from order 0: {diffs}; "
          f"link rows differing: {link_diffs}")
    # segments per (cell of the window centre, true direction of travel): 1 when nothing is split
    per_cd: dict = {}
    per_seg: dict = {}  # segment -> (uploads, positions along its road [m])
    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{tmp}/one.db"
        migrate.upgrade(url)
        engine = create_engine(url)
        for up in uploads:
            with Session(engine) as s:
                s.execute(insert(Batch.__table__).values(
                    batch_id=up["batch_id"], vehicle_id=up["vehicle_id"], trip_id=up["trip_id"], seq=0,
                    body_sha256="0" * 64, sample_rate_hz=500.0, n_samples=1, start_time=up["start"],
                    status="done"))
                for w in up["windows"]:
                    ctx = PoolContext(s)  # one window at a time: the segment it went to
                    visited, _ = pool_windows(
                        session=s, batch_id=up["batch_id"], vehicle_id=up["vehicle_id"], trip_id=up["trip_id"],
                        corner="FL", windows=[w], window_time=lambda w_, t0_=up["start"]: t0_, tau_days=30.0,
                        h3_resolution=RES, count_passes=False, previous_segment_id=None, ctx=ctx, **scheme)
                    ctx.finish()
                    cell = h3.latlng_to_cell(w.lat, w.lon, RES)
                    seg_id = atom_segment.get(visited[0], visited[0])  # (with atoms: the atom's segment)
                    per_cd.setdefault((cell, w.true_direction), set()).add(seg_id)
                    ups, pos = per_seg.setdefault(seg_id, (set(), []))
                    ups.add(up["batch_id"])
                    pos.append(w.true_s_m)
                s.commit()
        engine.dispose()
    counts = [len(v) for v in per_cd.values()]
    print(f"(cell, true direction) pairs: {len(counts)}; with 1 segment {counts.count(1)}, 2 {counts.count(2)}, "
          f"more {sum(c > 2 for c in counts)}")
    # a side segment: away from the road's ends (100 m), pooling fewer passes than drove that way
    passes_each_way = args.cars * args.passes
    middle = [len(ups) for ups, pos in per_seg.values() if 100.0 < statistics.mean(pos) < 1400.0]
    print(f"segments away from the road ends: {len(middle)}; with fewer passes than drove that way "
          f"({passes_each_way}): {sum(n < passes_each_way for n in middle)}")
    print(f"pool_windows per window [us]: median {statistics.median(t_pool):.1f} (min {min(t_pool):.1f}); "
          f"with finish + commit: median {statistics.median(t_all):.1f} (min {min(t_all):.1f}); "
          f"CPU time of pool_windows: median {statistics.median(c_pool):.1f} (min {min(c_pool):.1f}); "
          f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
