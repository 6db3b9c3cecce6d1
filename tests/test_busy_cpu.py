"""Under CPU contention every batch still ends done (issue 9, defect 3).

Busy processes keep every core loaded (``os.cpu_count()`` busy loops at normal priority, killed at
the end) while the embedded service takes a small fleet's batches. A step that times out under the
load (the observer synthesis has a wall-clock bound) is a transient failure: the batch is tried
again later, not failed for good. Nothing is asserted on durations; the deadline is a hang guard.
"""

from __future__ import annotations

import os
import subprocess
import sys
import uuid

import pytest
from conftest import (
    fresh_sqlite_url,
    make_settings,
    post_batch,
    register_vehicle,
    wait_done,
)
from fastapi.testclient import TestClient

from estimator import simulate as sim
from estimator.vehicle import THESIS_QUARTER_CAR

pytestmark = [pytest.mark.slow, pytest.mark.timeout(2400)]

BUSY_LOOP = "while True:\n    pass\n"


def _trip(seed: int, trip_id: str) -> list[dict]:
    road = sim.iso8608_road("C", length_m=20.0 * 20.0 + 60.0, rng=seed)
    drive = sim.simulate_drive(THESIS_QUARTER_CAR, road, speed_mps=20.0, sample_rate_hz=500.0, rng=seed + 1,
                               duration_s=20.0, start_lat_lon=(57.71 + 0.01 * seed, 11.97), heading_deg=90.0)
    return drive.to_batches(10.0, trip_id)


def test_every_batch_ends_done_while_every_core_is_busy(tmp_path):
    from app.main import create_app

    admin = uuid.uuid4().hex
    # retries soon (the defaults wait minutes), and many of them: the load lasts as long as the test, and on
    # a machine loaded beyond it the synthesis may need several tries to finish within its bound
    settings = make_settings(fresh_sqlite_url(tmp_path), admin, retry_base_s=1.0, retry_max_s=4.0,
                             max_attempts=40, stuck_after_s=300.0)
    busy = [subprocess.Popen([sys.executable, "-c", BUSY_LOOP]) for _ in range(os.cpu_count() or 1)]
    try:
        with TestClient(create_app(settings)) as c:
            cars = [register_vehicle(c, admin, label=f"busy-{i}") for i in range(1)]
            posted = {}
            for i, car in enumerate(cars):
                for doc in _trip(10 + i, f"busy-trip-{i}-{uuid.uuid4().hex[:6]}"):
                    r = post_batch(c, car.token, doc)
                    assert r.status_code == 202, r.text
                    posted.setdefault(car.token, []).append(doc["batch_id"])
            for token, ids in posted.items():
                out = wait_done(c, token, ids, timeout=2000)  # fails on any batch ended failed
                assert all(b["status"] == "done" for b in out.values())
    finally:
        for p in busy:
            p.kill()
            p.wait(10)
