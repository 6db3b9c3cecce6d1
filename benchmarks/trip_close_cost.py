#!/usr/bin/env python
"""What closing an idle trip costs the sweep (app/batches/trip_close.py), next to processing one of its chunks.

Run from the repository root::

    .venv/bin/python benchmarks/trip_close_cost.py [--trips 6]

``--trips`` passes over a 1 km class B road with a feature every 60-90 m (the accuracy runs' features, the
last one 40 m before the drive's end), the three validation cars turning, processed in process one batch at a
time into a fresh SQLite database (``tests/factories/event_pooling.py``); then every trip closed, one
``close_trip`` at a time, each timed (wall and this process's CPU seconds). The baseline, from the same run:
the CPU seconds of ``process_batch`` on the trips' batches, a trip and a batch (10 s of driving).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from tests.factories.event_pooling import PassSpec, PooledRoad, rotating_passes  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trips", type=int, default=6, help="trips driven, then closed (6)")
    args = ap.parse_args(argv)

    from sqlalchemy import select

    import app.batches.processing as processing
    from app.batches.models import TripState
    from app.batches.trip_close import close_trip
    from roadahead_sim.features import Feature, place_features
    from roadahead_sim.roads import iso8608_road

    drive_m = 1000.0
    centres = np.arange(100.0, drive_m - 60.0, 75.0)
    kinds = ("pothole", "bump", "joint")
    feats = [Feature(kinds[i % 3], float(c), 0.04, 0.8 if i % 3 == 0 else 1.5) for i, c in enumerate(centres)]
    feats.append(Feature("pothole", drive_m - 40.0, 0.05, 0.8))
    road, _ = place_features(iso8608_road("B", length_m=drive_m + 200.0, rng=np.random.default_rng(3)), feats)

    per_batch: list[float] = []
    real = processing.process_batch

    def timed(**kw):
        t0 = time.process_time()
        try:
            return real(**kw)
        finally:
            per_batch.append(time.process_time() - t0)

    with tempfile.TemporaryDirectory(prefix="trip-close-") as tmp:
        pr = PooledRoad(Path(tmp))
        try:
            specs: list[PassSpec] = rotating_passes(1, seed_base=500, n=args.trips)
            processing.process_batch = timed  # PooledRoad.drive imports it from the module at each call
            try:
                for spec in specs:
                    pr.drive(road, spec, drive_m)
            finally:
                processing.process_batch = real
            with pr.db.session() as s:
                trips = sorted(set(s.execute(select(TripState.vehicle_id, TripState.trip_id)).all()))
            rows = []
            for vehicle_id, trip_id in trips:
                w0, c0 = time.perf_counter(), time.process_time()
                closed = close_trip(db=pr.db, settings=pr.settings, vehicle_id=vehicle_id, trip_id=trip_id,
                                    context=pr.context)
                rows.append((trip_id, closed.status, closed.detections, time.perf_counter() - w0,
                             time.process_time() - c0))
        finally:
            pr.dispose()

    print(f"{len(specs)} trips of {drive_m:.0f} m, class B, {len(feats)} features; "
          f"{len(per_batch)} batches processed")
    print(f"{'trip':42s} {'status':7s} {'detections':>10s} {'wall ms':>8s} {'CPU ms':>7s}")
    for trip, status, n, wall, cpu in rows:
        print(f"{trip:42s} {status:7s} {n:10d} {wall * 1e3:8.1f} {cpu * 1e3:7.1f}")
    cpu_close = [r[4] for r in rows]
    print(f"closing a trip: CPU median {statistics.median(cpu_close) * 1e3:.1f} ms "
          f"(first {cpu_close[0] * 1e3:.1f} ms: the chain's design read and discretised once per car and rate)")
    total = sum(per_batch)
    print(f"baseline, the same run: processing the trips' batches took {total:.2f} CPU s, "
          f"{total / len(specs) * 1e3:.0f} ms a trip, {total / len(per_batch) * 1e3:.1f} ms a 10 s batch "
          f"(the processing of a run of chunks counted on its first)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
