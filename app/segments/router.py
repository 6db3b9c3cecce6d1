"""HTTP edge of segments: GeoJSON with paging and filters, and one segment's detail."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Query
from sqlalchemy import select

from app.batches.validation import parse_rfc3339
from app.deps import ReaderDep, SessionDep
from app.problems import Problem
from app.segments.models import Segment
from app.segments.service import feature

router = APIRouter(prefix="/v1", tags=["segments"])


def _bbox(text: str) -> tuple[float, float, float, float]:
    try:
        parts = [float(x) for x in text.split(",")]
    except ValueError:
        parts = []
    if len(parts) != 4 or not (-180 <= parts[0] <= parts[2] <= 180 and -90 <= parts[1] <= parts[3] <= 90):
        raise Problem(422, "bbox must be min_lon,min_lat,max_lon,max_lat in WGS84 degrees",
                      errors=[{"path": "$.query.bbox", "message": "four numbers, min before max"}])
    return parts[0], parts[1], parts[2], parts[3]


@router.get("/segments")
def list_segments(session: SessionDep, _p: ReaderDep, bbox: str,
                  min_passes: Annotated[int, Query(ge=0)] = 0,
                  iso_class: Annotated[str | None, Query(pattern="^[A-H](,[A-H])*$")] = None,
                  updated_since: str | None = None,
                  limit: Annotated[int, Query(ge=1, le=10000)] = 1000,
                  cursor: str | None = None):
    """Segments whose centre lies in ``bbox``, as a GeoJSON FeatureCollection with ``next_cursor``."""
    lo_lon, lo_lat, hi_lon, hi_lat = _bbox(bbox)
    q = select(Segment).where(Segment.lon >= lo_lon, Segment.lon <= hi_lon, Segment.lat >= lo_lat,
                              Segment.lat <= hi_lat, Segment.passes >= min_passes)
    if iso_class:
        q = q.where(Segment.iso_class.in_(iso_class.split(",")))
    if updated_since:
        try:
            since: datetime = parse_rfc3339(updated_since)
        except ValueError:
            raise Problem(422, "updated_since must be an RFC 3339 time",
                          errors=[{"path": "$.query.updated_since", "message": "RFC 3339 with a zone"}]) from None
        q = q.where(Segment.updated_at >= since)
    if cursor:
        q = q.where(Segment.segment_id > cursor)
    rows = session.scalars(q.order_by(Segment.segment_id).limit(limit + 1)).all()
    more = len(rows) > limit
    rows = rows[:limit]
    return {"type": "FeatureCollection", "features": [feature(r) for r in rows],
            "next_cursor": rows[-1].segment_id if more else None}


@router.get("/segments/{segment_id}")
def get_segment(segment_id: str, session: SessionDep, _p: ReaderDep,
                history_limit: Annotated[int, Query(ge=1, le=1000)] = 50,
                history_offset: Annotated[int, Query(ge=0)] = 0):
    seg = session.get(Segment, segment_id)
    if seg is None:
        raise Problem(404, f"segment {segment_id} not found")
    return feature(seg, detail=True, session=session, history_limit=history_limit, history_offset=history_offset)
