"""Pooling's plain rows carry every column of the atoms table, and of the segments table (app.segments.service)."""

from app.segments.models import Segment, SegmentAtom
from app.segments.service import PooledSegment


def test_pooled_segment_has_the_columns_of_the_tables():
    assert set(PooledSegment.__slots__) == {c.key for c in SegmentAtom.__table__.columns}
    assert {c.key for c in Segment.__table__.columns} <= set(PooledSegment.__slots__)


def test_a_pooled_segment_refits_like_an_orm_one():
    from app.segments.service import POOL_N, refit

    cols = {c.key: None for c in Segment.__table__.columns}
    n = POOL_N.size
    base = dict(cols, segment_id="x", cell="c", heading_deg=0.0, psd_w=[2.0] * n,
                psd_wsum=[2.0 * 300e-6 * (float(v) / 0.1) ** -2 for v in POOL_N], iri_wsum=3.0, iri_w=1.0,
                log_gd_sum=0.0, log_gd_sq_sum=0.0, passes=2, vehicles=1, confidence=0.0)
    a, b = PooledSegment(**base), Segment(**base)
    refit(a)
    refit(b)
    for c in ("gd_n0_m3", "iso_class", "waviness", "n_min_cycles_per_m", "n_max_cycles_per_m", "confidence",
              "iri_m_per_km"):
        assert getattr(a, c) == getattr(b, c), c
    assert a.iso_class == "C" and abs(a.gd_n0_m3 / 300e-6 - 1) < 1e-9
