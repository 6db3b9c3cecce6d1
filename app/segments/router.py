"""HTTP edge of segments: GeoJSON with paging and filters, and one segment's detail."""

from __future__ import annotations

import gzip
from datetime import datetime
from typing import Annotated, Any

import orjson
from fastapi import APIRouter, Query, Request, Response
from sqlalchemy import select
from sqlalchemy.orm import defer

from app.contract.validation import parse_rfc3339
from app.deps import ReaderDep, SessionDep
from app.inputs import INT32_MAX, INT64_MAX, StoredText
from app.problems import Problem
from app.segments import layout
from app.segments.models import Segment
from app.segments.service import feature

router = APIRouter(prefix="/v1", tags=["segments"])

#: A listing from this size on goes gzipped to a client that accepts it (a map view's listing is megabytes
#: of JSON, a fraction of that gzipped). Here, not as a middleware: every other answer is small, and
#: a middleware costs every request. [bytes]
GZIP_MIN_BYTES = 16 * 1024


def _json_maybe_gzip(request: Request, body: bytes) -> Response:
    headers = {"Vary": "Accept-Encoding"}
    if len(body) >= GZIP_MIN_BYTES and "gzip" in request.headers.get("accept-encoding", "").lower():
        body = gzip.compress(body, compresslevel=5)
        headers["Content-Encoding"] = "gzip"
    return Response(body, media_type="application/json", headers=headers)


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
def list_segments(request: Request, session: SessionDep, _p: ReaderDep, bbox: str,
                  min_passes: Annotated[int, Query(ge=0, le=INT32_MAX)] = 0,  # passes is an INTEGER column
                  iso_class: Annotated[str | None, Query(pattern="^[A-H](,[A-H])*$")] = None,
                  updated_since: str | None = None,
                  limit: Annotated[int, Query(ge=1, le=10000)] = 1000,
                  cursor: StoredText | None = None) -> Response:
    """Segments whose centre lies in ``bbox``, as a GeoJSON FeatureCollection with ``next_cursor``."""
    lo_lon, lo_lat, hi_lon, hi_lat = _bbox(bbox)
    # the pooled spectra (two JSON lists a row) are not part of a listing: not read, not decoded
    q = (select(Segment).options(defer(Segment.psd_wsum), defer(Segment.psd_w))
         .where(Segment.lon >= lo_lon, Segment.lon <= hi_lon, Segment.lat >= lo_lat,
                Segment.lat <= hi_lat, Segment.passes >= min_passes))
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
    # orjson straight to bytes: FastAPI's jsonable_encoder and json.dumps would be most of a large page's time
    body = orjson.dumps({"type": "FeatureCollection", "features": [feature(r) for r in rows],
                         "next_cursor": rows[-1].segment_id if more else None})
    return _json_maybe_gzip(request, body)


# (response_model=None: the return annotation is for the type checker; FastAPI would make it a response model)
@router.get("/segments/{segment_id}", response_model=None)
def get_segment(segment_id: StoredText, session: SessionDep, _p: ReaderDep,
                history_limit: Annotated[int, Query(ge=1, le=1000)] = 50,
                history_offset: Annotated[int, Query(ge=0, le=INT64_MAX)] = 0,  # SQL OFFSET is 64-bit
                ) -> dict[str, Any]:
    # an atom that joined another segment answers with that segment (its id stays valid)
    group_id = layout.segment_of(session, segment_id)
    seg = None if group_id is None else session.get(Segment, group_id)
    if seg is None:
        raise Problem(404, f"segment {segment_id} not found")
    return feature(seg, detail=True, session=session, history_limit=history_limit, history_offset=history_offset)
