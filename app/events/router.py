"""HTTP edge of road events: GeoJSON Points with filters and paging, and one event with its detections."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

import orjson
from fastapi import APIRouter, Query, Request, Response
from pydantic import BaseModel
from sqlalchemy import and_, or_, true

from app.contract.constants import EventSeverity
from app.contract.validation import parse_rfc3339
from app.deps import ReaderDep, SessionDep
from app.events import read
from app.events.models import RoadEvent
from app.inputs import INT64_MAX, StoredText
from app.problems import Problem
from app.segments.router import _bbox, _json_maybe_gzip

router = APIRouter(prefix="/v1", tags=["events"])

EventKind = Literal["pothole", "bump", "joint"]


class PointGeometry(BaseModel):
    type: Literal["Point"]
    coordinates: tuple[float, float]  # lon, lat (RFC 7946)


class EventProperties(BaseModel):
    event_id: str
    kind: EventKind
    segment_id: str | None  # None: its atom holds no windows (no segment was pooled there)
    heading_deg: float
    amplitude_m: float
    length_m: float
    severity: EventSeverity
    passes_detected: int
    passes_over: int
    vehicles: int
    confidence: float
    first_seen: str
    last_seen: str
    status: Literal["active", "gone"]
    updated_at: str


class EventFeature(BaseModel):
    type: Literal["Feature"]
    id: str
    geometry: PointGeometry
    properties: EventProperties


class EventCollection(BaseModel):
    type: Literal["FeatureCollection"]
    features: list[EventFeature]
    next_cursor: str | None


class DetectionOut(BaseModel):
    detected_at: str
    pass_id: str  # a hash of the trip: names no car
    kind: EventKind
    amplitude_m: float
    length_m: float
    speed_mps: float
    position: PointGeometry
    heading_deg: float


class EventDetail(EventFeature):
    detections: list[DetectionOut]


_KINDS = "(pothole|bump|joint)"
_BANDS = "(low|medium|high)"


@router.get("/events", response_model=EventCollection)
def list_events(request: Request, session: SessionDep, _p: ReaderDep, bbox: str,
                kind: Annotated[str | None, Query(pattern=f"^{_KINDS}(,{_KINDS})*$")] = None,
                severity: Annotated[str | None, Query(pattern=f"^{_BANDS}(,{_BANDS})*$")] = None,
                status: Literal["active", "gone", "all"] = "active",
                min_confidence: Annotated[float, Query(ge=0.0, le=1.0)] = 0.0,
                updated_since: str | None = None,
                limit: Annotated[int, Query(ge=1, le=10000)] = 1000,
                cursor: StoredText | None = None) -> Response:
    """Events whose position lies in ``bbox``, as a GeoJSON FeatureCollection with ``next_cursor``.

    ``status``: ``active`` (default), ``gone``, or ``all``. ``kind`` and ``severity``: comma-separated lists.
    """
    lo_lon, lo_lat, hi_lon, hi_lat = _bbox(bbox)
    q = RoadEvent.__table__.select().where(RoadEvent.lon >= lo_lon, RoadEvent.lon <= hi_lon,
                                           RoadEvent.lat >= lo_lat, RoadEvent.lat <= hi_lat,
                                           RoadEvent.confidence >= min_confidence)
    if status != "all":
        q = q.where(RoadEvent.status == status)
    if kind:
        q = q.where(RoadEvent.kind.in_(kind.split(",")))
    if severity:
        ors = []
        for band in sorted(set(severity.split(","))):
            lower, upper = read.severity_bounds_m(band)
            cond = [] if lower is None else [RoadEvent.amplitude_m > lower]
            cond += [] if upper is None else [RoadEvent.amplitude_m <= upper]
            ors.append(and_(true(), *cond))
        q = q.where(or_(*ors))
    if updated_since:
        try:
            since: datetime = parse_rfc3339(updated_since)
        except ValueError:
            raise Problem(422, "updated_since must be an RFC 3339 time",
                          errors=[{"path": "$.query.updated_since", "message": "RFC 3339 with a zone"}]) from None
        q = q.where(RoadEvent.updated_at >= since)
    if cursor:
        q = q.where(RoadEvent.event_id > cursor)
    rows = [RoadEvent(**r._mapping) for r in session.execute(q.order_by(RoadEvent.event_id).limit(limit + 1))]
    more = len(rows) > limit
    rows = rows[:limit]
    segs = read.segment_ids_of_atoms(session, {r.atom_id for r in rows})
    body = orjson.dumps({"type": "FeatureCollection",
                         "features": [read.feature(r, segs.get(r.atom_id)) for r in rows],
                         "next_cursor": rows[-1].event_id if more else None})
    return _json_maybe_gzip(request, body)


@router.get("/events/{event_id}", response_model=EventDetail)
def get_event(event_id: StoredText, session: SessionDep, _p: ReaderDep,
              detections_limit: Annotated[int, Query(ge=1, le=1000)] = 50,
              detections_offset: Annotated[int, Query(ge=0, le=INT64_MAX)] = 0) -> Response:
    """One event (active or gone) with its detections, newest first, paged."""
    e = session.get(RoadEvent, event_id)
    if e is None:
        raise Problem(404, f"event {event_id} not found")
    out = read.feature(e, read.segment_ids_of_atoms(session, {e.atom_id}).get(e.atom_id))
    out["detections"] = read.detections(session, event_id, limit=detections_limit, offset=detections_offset)
    return Response(orjson.dumps(out), media_type="application/json")
