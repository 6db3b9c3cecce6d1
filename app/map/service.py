"""What the map page asks of the database besides the v1 calls: where the segments are."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.segments.models import Segment


def segment_extent(*, session: Session) -> dict:
    """``{"bbox": [min_lon, min_lat, max_lon, max_lat] | None, "segments": n}`` of all segment centres. [deg]"""
    lo_lon, lo_lat, hi_lon, hi_lat, n = session.execute(
        select(func.min(Segment.lon), func.min(Segment.lat), func.max(Segment.lon), func.max(Segment.lat),
               func.count())).one()
    return {"bbox": None if not n else [lo_lon, lo_lat, hi_lon, hi_lat], "segments": int(n)}
