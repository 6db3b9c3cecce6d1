"""Pooling's sums and contributions (app.segments.service): SegmentSums, PoolContext.finish.

``SegmentSums.plus_window`` is held to the arithmetic pooling did on its ten-slot lists (a copy of it
here, the reference), bit for bit; ``finish`` returns each corner's contributions and writes no row of
the batches tables, which ``app.batches.service.record_contributions`` writes in the caller's transaction.
"""

from __future__ import annotations

import math
from datetime import UTC, datetime

import numpy as np
import pytest
from sqlalchemy import create_engine, func, select
from sqlalchemy.orm import Session

from app import migrate
from app.batches.models import BatchSegment
from app.batches.service import record_contributions
from app.segments.service import (
    POOL_N,
    BatchContribution,
    PoolContext,
    PooledSegment,
    SegmentSums,
    pool_windows,
)
from tests.factories.segments import road_pass


def _reference_acc(seg: PooledSegment, windows, weights) -> list:
    """The slots pooling kept per atom before SegmentSums, updated as it updated them."""
    acc = [seg, np.asarray(seg.psd_wsum), np.asarray(seg.psd_w), [], seg.heading_x, seg.heading_y, seg.lat_sum,
           seg.lon_sum, seg.iri_wsum, seg.iri_w]
    for w, rw in zip(windows, weights, strict=False):
        dof = np.nan_to_num(np.asarray(w.pool_dof, dtype=float))
        val = np.nan_to_num(np.asarray(w.pool_gd_m3, dtype=float))
        wt = dof * rw
        acc[1] = acc[1] + wt * val
        acc[2] = acc[2] + wt
        if w.iri_m_per_km is not None and math.isfinite(w.iri_m_per_km):
            acc[8] += rw * w.iri_m_per_km
            acc[9] += rw
        rad = math.radians(w.heading_deg)
        acc[4] += math.sin(rad)
        acc[5] += math.cos(rad)
        acc[6] += w.lat
        acc[7] += w.lon
    return acc


def test_segment_sums_add_a_window_as_the_slots_did():
    gen = np.random.default_rng(3)
    windows = road_pass(forward=True, cut_m=10.0, gps_sigma_m=3.0, heading_sigma_deg=5.0, gen=gen)
    windows[2].pool_gd_m3[4] = np.nan  # nan_to_num'd
    windows[3].iri_m_per_km = float("nan")  # not counted
    windows[4].iri_m_per_km = None
    weights = gen.uniform(0.5, 2e3, len(windows))
    seg = PooledSegment(psd_wsum=gen.uniform(0, 1e-3, POOL_N.size).tolist(),
                        psd_w=gen.uniform(0, 9, POOL_N.size).tolist(), heading_x=0.3, heading_y=-1.2, lat_sum=57.1,
                        lon_sum=11.9, iri_wsum=17.0, iri_w=3.0)
    ref = _reference_acc(seg, windows, weights)
    sums = SegmentSums.of(seg)
    for w, rw in zip(windows, weights, strict=False):
        sums = sums.plus_window(bin_weight=np.nan_to_num(np.asarray(w.pool_dof, dtype=float)) * rw,
                                gd_m3=np.nan_to_num(np.asarray(w.pool_gd_m3, dtype=float)), recency=rw,
                                iri_m_per_km=w.iri_m_per_km, heading_rad=math.radians(w.heading_deg),
                                lat_deg=w.lat, lon_deg=w.lon)
    assert np.array_equal(sums.psd.weighted_gd_m3, ref[1]) and np.array_equal(sums.psd.weight, ref[2])
    assert (sums.heading_sin_sum, sums.heading_cos_sum, sums.lat_sum_deg, sums.lon_sum_deg,
            sums.iri_weighted_sum_m_per_km, sums.iri_weight) == tuple(ref[4:10])
    with pytest.raises(AttributeError):  # frozen: a new one per window
        sums.iri_weight = 0.0


@pytest.fixture
def engine(tmp_path):
    url = f"sqlite:///{tmp_path / 'pool.db'}"
    migrate.upgrade(url)
    eng = create_engine(url)  # (foreign keys not enforced: no batch or vehicle rows needed)
    yield eng
    eng.dispose()


def _batch_segment_rows(engine) -> int:
    with Session(engine) as s:
        return s.scalar(select(func.count()).select_from(BatchSegment))


def test_finish_returns_the_contributions_and_writes_no_batch_rows(engine):
    gen = np.random.default_rng(5)
    start = datetime(2026, 12, 1, 8, tzinfo=UTC)
    with Session(engine) as s:
        ctx = PoolContext(s)
        last = None
        for corner in ("FL", "RR"):
            ws = road_pass(forward=True, cut_m=20.0, gps_sigma_m=2.0, heading_sigma_deg=2.0, gen=gen, length_m=600.0)
            visited, last = pool_windows(session=s, batch_id="b-1", vehicle_id="car", trip_id="t", corner=corner,
                                         windows=ws, window_time=lambda w: start, tau_days=180.0, h3_resolution=10,
                                         count_passes=corner == "FL", previous_segment_id=None, ctx=ctx)
        got = ctx.finish()
        s.commit()
    assert got and all(isinstance(c, BatchContribution) for c in got)
    assert [c.corner for c in got] == sorted(c.corner for c in got)  # the corners in the order pooled
    assert {c.batch_id for c in got} == {"b-1"} and last in {c.atom_id for c in got}
    assert all(c.iso_class is not None and c.gd_n0_m3 > 0 for c in got)
    assert _batch_segment_rows(engine) == 0  # pooling writes nothing of the batches tables
    assert ctx.contributions == [] and ctx.sums == {} and ctx.touched == {}
    with Session(engine) as s:
        record_contributions(s, got)
        s.commit()
        rows = s.scalars(select(BatchSegment).order_by(BatchSegment.id)).all()
    assert [(r.batch_id, r.segment_id, r.corner, r.iso_class, r.gd_n0_m3) for r in rows] == [
        (c.batch_id, c.atom_id, c.corner, c.iso_class, c.gd_n0_m3) for c in got]
