"""Pooling takes a pass's time as at most the server's now (app.segments.service.pooling_time).

Defence in depth behind the start_time check at the edge (tests/contract/test_input_bounds.py): a batch stored
before that check, or a window whose time runs past the clock, must not outweigh every other pass through
the recency weight exp(t / tau), nor date its segment or its history in the future.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np

from app.batches.models import Batch
from app.db import Database
from app.segments.models import Segment, SegmentPass
from app.segments.service import POOL_N, pool_windows
from app.vehicles.models import Vehicle, VehicleModelRow
from estimator.windows import Window
from tests.factories.service import fresh_sqlite_url

LAT, LON, HEADING_DEG = 57.7, 11.97, 45.0


def window(gd_n0_m3: float) -> Window:
    """One window of a road whose displacement PSD is ``gd_n0_m3 * (n / 0.1)^-2`` (ISO 8608, w = 2)."""
    gd = gd_n0_m3 * (POOL_N / 0.1) ** -2.0
    return Window(index=0, start_m=0.0, end_m=100.0, center_time_s=0.0, lat=LAT, lon=LON, heading_deg=HEADING_DEG,
                  mean_speed_mps=20.0, n_min_cycles_per_m=float(POOL_N[0]), n_max_cycles_per_m=float(POOL_N[-1]),
                  gd_n0_m3=gd_n0_m3, waviness=2.0, gd_n0_free_m3=gd_n0_m3, iso_class=None, iri_m_per_km=2.0,
                  psd_n_cycles_per_m=POOL_N, psd_gd_m3=gd, pool_gd_m3=gd, pool_dof=np.full(POOL_N.size, 10.0),
                  periodogram_gd_m3=gd)


def test_a_pass_dated_2099_weighs_as_a_pass_of_now_and_dates_nothing_in_the_future(tmp_path):
    db = Database(fresh_sqlite_url(tmp_path))
    before = datetime.now(UTC)
    try:
        with db.session() as s:
            s.add(VehicleModelRow(id="m", name="m", body={}))
            s.flush()
            for v in ("va", "vb"):
                s.add(Vehicle(id=v, vehicle_model_id="m", label=v))
                s.flush()
                s.add(Batch(batch_id=f"b-{v}", vehicle_id=v, trip_id=f"t-{v}", seq=0, body_sha256="0" * 64,
                            sample_rate_hz=500.0, n_samples=1, start_time=before, status="processing"))
            s.commit()
            # a current pass over a smooth road, then another car's over a rough one with its clock in 2099
            for vehicle, gd_n0_m3, when in (("va", 1e-5, before - timedelta(days=1)),
                                            ("vb", 1e-3, datetime(2099, 1, 1, tzinfo=UTC))):
                pool_windows(session=s, batch_id=f"b-{vehicle}", vehicle_id=vehicle, trip_id=f"t-{vehicle}",
                             corner="FL", windows=[window(gd_n0_m3)], window_time=lambda _w, t=when: t,
                             tau_days=180.0, h3_resolution=10, count_passes=True, previous_segment_id=None)
                s.commit()
            (seg,) = s.query(Segment).all()
            passes = s.query(SegmentPass).all()
            assert seg.passes == 2
            # the two passes weigh alike (exp(1 day / 180 days) apart): the pooled PSD is about their mean,
            # 5.05e-4 at n0; the 2099 weight exp(146) would have given the rough road's 1e-3 alone
            assert 3e-4 < seg.gd_n0_m3 < 7e-4, seg.gd_n0_m3
            assert all(np.isfinite(seg.psd_w)) and max(seg.psd_w) < 1e3
            aware = [t.replace(tzinfo=UTC) if t.tzinfo is None else t for t in [seg.updated_at] +
                     [p.passed_at for p in passes]]
            assert before <= max(aware) <= datetime.now(UTC)  # the server's clock when pooled
    finally:
        db.dispose()
