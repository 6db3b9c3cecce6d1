"""``ROADAHEAD_EVENTS`` (``Settings.events``, default on): off, processing detects no road events and stores
neither detections nor pass spans, and pools the windows exactly as with it on (benchmarks/bench_ingest.py
compares the two)."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select

from app.batches.models import Batch
from app.batches.processing import process_batch
from app.events.models import EventDetection, EventPassSpan, RoadEvent
from app.segments.models import Segment
from app.settings import Settings
from estimator.vehicle import THESIS_QUARTER_CAR, VehicleModel
from tests.factories.service import database_with_uploads


def _trip_with_features() -> list[dict]:
    """The thesis car at 15 m/s over 360 m of a class A road with two potholes and a bump, 10 s batches."""
    from roadahead_sim.drive import simulate_drive
    from roadahead_sim.features import Feature, place_features
    from roadahead_sim.roads import iso8608_road
    from roadahead_sim.writer import to_batches

    road, _truth = place_features(iso8608_road("A", length_m=420.0, rng=5),
                                  [Feature("pothole", 120.0, 0.05, 0.8), Feature("bump", 200.0, 0.07, 2.0),
                                   Feature("pothole", 290.0, 0.06, 1.0)])
    drive = simulate_drive(THESIS_QUARTER_CAR, road, speed_mps=15.0, sample_rate_hz=500.0, rng=6,
                           duration_s=24.0, start_lat_lon=(57.7, 11.97), heading_deg=60.0)
    return to_batches(drive, 10.0, "events-setting")


def _processed(tmp_path, name: str, docs: list[dict], events: bool) -> dict:
    model = VehicleModel("thesis", THESIS_QUARTER_CAR, THESIS_QUARTER_CAR).to_dict()
    db, settings, ids = database_with_uploads(tmp_path / f"{name}.db", {"v1": ("car", model)},
                                              [("v1", d) for d in docs])
    settings = settings.model_copy(update={"events": events})
    try:
        for bid in ids:  # the first claims the trip's queued chunks as one run; the others are skipped then
            process_batch(db=db, settings=settings, batch_id=bid)
        with db.session() as s:
            def count(table) -> int:
                return int(s.scalar(select(func.count()).select_from(table)) or 0)

            return {"statuses": list(s.scalars(select(Batch.status).order_by(Batch.seq))),
                    "detections": count(EventDetection), "spans": count(EventPassSpan), "events": count(RoadEvent),
                    "segments": sorted((r.segment_id, r.n_windows, r.passes, round(r.gd_n0_m3 or 0.0, 15))
                                       for r in s.scalars(select(Segment)))}
    finally:
        db.dispose()


def test_the_setting_is_on_by_default_and_read_from_the_environment(monkeypatch):
    monkeypatch.delenv("ROADAHEAD_EVENTS", raising=False)
    assert Settings().events is True
    monkeypatch.setenv("ROADAHEAD_EVENTS", "false")
    assert Settings().events is False


@pytest.mark.slow
def test_events_off_stores_no_events_and_pools_the_windows_the_same(tmp_path):
    docs = _trip_with_features()
    on = _processed(tmp_path, "on", docs, events=True)
    off = _processed(tmp_path, "off", docs, events=False)
    assert on["statuses"] == off["statuses"] == ["done"] * len(docs)
    assert on["detections"] > 0 and on["spans"] > 0 and on["events"] > 0  # the features were found and pooled
    assert (off["detections"], off["spans"], off["events"]) == (0, 0, 0)
    assert off["segments"] and off["segments"] == on["segments"]
