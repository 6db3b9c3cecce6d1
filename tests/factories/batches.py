"""v1 batch documents: a small valid one, a short simulated trip cut into batches, more corners of a batch."""

from __future__ import annotations

import uuid
from datetime import UTC, datetime, timedelta


def small_batch(trip_prefix: str = "batch", **changes) -> dict:
    """A valid two-second batch at 50 Hz, started an hour ago by this clock, with a fresh id (and trip id
    ``<trip_prefix>-<random>``); ``changes`` replace its top-level members."""
    n = 100
    start = (datetime.now(UTC) - timedelta(hours=1)).isoformat().replace("+00:00", "Z")
    b = {"batch_id": str(uuid.uuid4()), "trip_id": f"{trip_prefix}-{uuid.uuid4().hex[:8]}", "seq": 0,
         "start_time": start, "sample_rate_hz": 50.0,
         "corners": {"FL": {"sprung_accel_mps2": [0.01 * (i % 7) for i in range(n)],
                            "deflection_m": [1e-4 * (i % 5) for i in range(n)],
                            "damper_current_a": [0.8] * n}},
         "gps": {"t_s": [0.0, 0.5, 1.0, 1.5], "lat": [57.7, 57.70005, 57.7001, 57.70015],
                 "lon": [11.97, 11.97005, 11.9701, 11.97015], "speed_mps": [20.0] * 4, "heading_deg": [45.0] * 4}}
    b.update(changes)
    return b


def short_trip_batches(trip_id: str, duration_s: float = 4.0, *, road_length_m: float | None = None) -> list[dict]:
    """The thesis car on a class C road (``road_length_m``, by default 60 m more than it drives) at 20 m/s,
    200 Hz, for ``duration_s``: 2 s batches of trip ``trip_id``."""
    from estimator.vehicle import THESIS_QUARTER_CAR
    from roadahead_sim.drive import simulate_drive
    from roadahead_sim.roads import iso8608_road
    from roadahead_sim.writer import to_batches

    road = iso8608_road("C", length_m=road_length_m or 20.0 * duration_s + 60.0, rng=3)
    drive = simulate_drive(THESIS_QUARTER_CAR, road, speed_mps=20.0, sample_rate_hz=200.0, rng=4,
                           duration_s=duration_s, start_lat_lon=(57.7, 11.97), heading_deg=30.0)
    return to_batches(drive, 2.0, trip_id)


def noisy_corner(corner: dict, rng, noise_mps2: float = 0.02) -> dict:
    """Another corner of the car from ``corner``'s channels: its sprung acceleration with independent
    noise (``noise_mps2``, 1 sigma) added, from ``rng``. What it costs to process does not depend on it."""
    import numpy as np

    accel = np.asarray(corner["sprung_accel_mps2"])
    return dict(corner, sprung_accel_mps2=(accel + rng.normal(0.0, noise_mps2, accel.size)).tolist())
