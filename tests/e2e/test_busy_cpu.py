"""Under CPU contention every batch still ends done (issue 9, defect 3).

Busy processes keep every core loaded (``BUSY_PER_CORE`` busy loops a core at normal priority, killed
at the end) while the embedded service takes a small fleet's batches. A step that times out under the
load (the observer synthesis has a wall-clock bound) is a transient failure: the batch is tried
again later, not failed for good. Nothing is asserted on durations; the deadline is a hang guard.
"""

from __future__ import annotations

import os
import subprocess
import sys
import uuid

import pytest
from fastapi.testclient import TestClient

from estimator.vehicle import THESIS_QUARTER_CAR
from roadahead_sim.drive import simulate_drive
from roadahead_sim.roads import iso8608_road
from roadahead_sim.writer import to_batches
from tests.factories.service import fresh_sqlite_url, make_settings, post_batch, register_vehicle, wait_done

pytestmark = pytest.mark.timeout(2400)

BUSY_LOOP = "while True:\n    pass\n"
#: Busy loops per core: a load average of about 4 per core, as when make demo failed 16 batches (load 8-12 on
#: 2 cores). With one per core the old code got by (its synthesis finished within its bound); with four it
#: did not.
BUSY_PER_CORE = 4


def _trip(seed: int, trip_id: str) -> list[dict]:
    road = iso8608_road("C", length_m=20.0 * 20.0 + 60.0, rng=seed)
    drive = simulate_drive(THESIS_QUARTER_CAR, road, speed_mps=20.0, sample_rate_hz=500.0, rng=seed + 1,
                           duration_s=20.0, start_lat_lon=(57.71 + 0.01 * seed, 11.97), heading_deg=90.0)
    return to_batches(drive, 10.0, trip_id)


def test_every_batch_ends_done_while_every_core_is_busy(tmp_path):
    from app.main import create_app

    admin = uuid.uuid4().hex
    # the service's own defaults: designs synthesised once at registration with one BLAS thread, retries
    # with backoff for what still times out
    settings = make_settings(fresh_sqlite_url(tmp_path), admin)
    busy = [subprocess.Popen([sys.executable, "-c", BUSY_LOOP]) for _ in range(BUSY_PER_CORE * (os.cpu_count() or 1))]
    try:
        with TestClient(create_app(settings)) as c:
            cars = [register_vehicle(c, admin, label=f"busy-{i}") for i in range(2)]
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
