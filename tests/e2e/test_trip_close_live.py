"""A live server's sweep closes a trip that stopped sending, and the event of its last ~80 m is then listed.

A real ``uvicorn`` process (the default embedded worker, in a child process; SQLite) with
``ROADAHEAD_TRIP_CLOSE_S=1``: one drive over a class A road whose pothole lies 40 m before the drive's end is
posted as v1 batches. Once they are done the bump in mid-drive is listed, and within some seconds the sweep
closes the trip and ``GET /v1/events`` lists the pothole too (app/batches/trip_close.py). That the pothole is
not decided before the close is shown in tests/service/test_trip_close.py (here the close may come at once).
"""

from __future__ import annotations

import time
from datetime import timedelta

import httpx
import numpy as np
import pytest

from app.db import utcnow
from estimator.vehicle import THESIS_QUARTER_CAR
from roadahead_sim.drive import simulate_drive
from roadahead_sim.features import Feature, place_features
from roadahead_sim.roads import iso8608_road
from roadahead_sim.writer import to_batches
from tests.factories.event_pooling import HEADING_DEG, LAT0, LON0, along_of
from tests.factories.processes import start_live_server
from tests.factories.service import bearer, post_batch, register_vehicle, wait_done

pytestmark = pytest.mark.timeout(240)

ADMIN = "admin-token-for-the-trip-close-test"
DRIVE_M = 420.0
BUMP = Feature("bump", 200.0, 0.06, 1.5, shape="circular")
LAST = Feature("pothole", DRIVE_M - 40.0, 0.05, 0.8)
SPEED_MPS = 12.0


def _kinds_near(http: httpx.Client, token: str) -> dict[str, list[str]]:
    r = http.get("/v1/events", params={"bbox": "11.9,57.6,12.1,57.8", "status": "all"}, headers=bearer(token))
    assert r.status_code == 200, r.text
    out: dict[str, list[str]] = {"bump": [], "last": []}
    for f in r.json()["features"]:
        at = along_of(f)
        if abs(at - BUMP.center_m) < 5:
            out["bump"].append(f["properties"]["kind"])
        if abs(at - LAST.center_m) < 5:
            out["last"].append(f["properties"]["kind"])
    return out


def test_the_sweep_closes_an_idle_trip_and_its_last_event_is_listed(tmp_path):
    road, _ = place_features(iso8608_road("A", length_m=DRIVE_M + 200.0, rng=np.random.default_rng(5)), [BUMP, LAST])
    drive = simulate_drive(THESIS_QUARTER_CAR, road, speed_mps=SPEED_MPS, sample_rate_hz=500.0, rng=31,
                           duration_s=DRIVE_M / SPEED_MPS, start_lat_lon=(LAT0, LON0), heading_deg=HEADING_DEG)
    docs = to_batches(drive, 10.0, "trip-that-stops", start_time=utcnow() - timedelta(minutes=5))
    server = start_live_server(tmp_path / "live", admin_token=ADMIN, trip_close_s=1.0, sweep_interval_s=0.5)
    try:
        with httpx.Client(base_url=server.url, timeout=30) as http:
            car = register_vehicle(http, ADMIN)
            ids = [post_batch(http, car.token, d).json()["batch_id"] for d in docs]
            wait_done(http, car.token, ids, timeout=120.0)
            first = _kinds_near(http, car.token)
            deadline = time.monotonic() + 60.0
            seen = first
            while not seen["last"] and time.monotonic() < deadline:
                time.sleep(0.5)
                seen = _kinds_near(http, car.token)
        assert first["bump"] == ["bump"]
        assert seen["last"] == ["pothole"], (first, seen)
    finally:
        server.stop()
