"""The road ahead read from the database: the walk (``app.roadahead.walk``) over a session's segments.

The reference the read model (``app.roadahead.graph``) is tested against; it answers ``GET`` until the
model's first load succeeds, and answers ``POST`` (a planned route). The rules (matching, offsets, the
horizon, the route) and their constants are the walk's.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.events.models import RoadEvent
from app.roadahead import walk
from app.segments.models import Segment, SegmentAtom, SegmentLink


class DatabaseSource:
    """A ``walk.SegmentSource`` on an ORM session: one per request (it keeps what it read)."""

    def __init__(self, session: Session) -> None:
        self.session = session
        self._candidates: dict[tuple[str, ...], list[Segment]] = {}  # by cells: a route's samples share their rings
        self._views: dict[str, walk.SegView] = {}

    def candidates(self, cells: tuple[str, ...]) -> list[Segment]:
        found = self._candidates.get(cells)
        if found is None:
            found = self._candidates[cells] = list(
                self.session.scalars(select(Segment).where(Segment.cell.in_(cells))))
        return found

    def segment(self, segment_id: str) -> walk.SegView | None:
        v = self._views.get(segment_id)
        if v is None:
            seg = self.session.get(Segment, segment_id)
            if seg is None:
                return None
            v = self._views[segment_id] = walk.segment_view(seg)
        return v

    def best_successor(self, segment_id: str) -> str | None:
        return self.session.scalars(
            select(SegmentLink.to_segment_id).where(SegmentLink.from_segment_id == segment_id)
            .order_by(SegmentLink.count.desc(), SegmentLink.to_segment_id)).first()

    def events(self, segment_id: str) -> list[walk.EventView]:
        # the status is tested here, not in the query: with it there, SQLite reads every active event of the map
        # through the status index instead of the segment's own through its atoms
        # (tests/service/test_road_ahead_db_events.py)
        return [walk.event_view(e) for e in self.session.scalars(
            select(RoadEvent).join(SegmentAtom, SegmentAtom.atom_id == RoadEvent.atom_id)
            .where(SegmentAtom.segment_id == segment_id)) if e.status == "active"]

    def placements(self, seg: walk.SegView) -> tuple[walk.Placement, ...]:
        return walk.event_placements(seg, self.events(seg.segment_id))


def road_ahead(*, session: Session, lat: float, lon: float, heading_deg: float, speed_mps: float,
               horizon_m: float, resolution: int) -> dict[str, Any]:
    """``walk.road_ahead`` on the database: by position and heading."""
    return walk.road_ahead(DatabaseSource(session), lat=lat, lon=lon, heading_deg=heading_deg,
                           speed_mps=speed_mps, horizon_m=horizon_m, resolution=resolution)


#: the database walk: the reference implementation the read model (``app.roadahead.graph``) is tested against
road_ahead_db = road_ahead


def road_ahead_route(*, session: Session, coordinates: list[list[float]], speed_mps: float, horizon_m: float,
                     resolution: int) -> dict[str, Any]:
    """``walk.road_ahead_route`` on the database: along a planned route (lon-lat), a sample every ``ROUTE_STEP_M``."""
    return walk.road_ahead_route(DatabaseSource(session), coordinates=coordinates, speed_mps=speed_mps,
                                 horizon_m=horizon_m, resolution=resolution)
