"""The database walk's events (``app.roadahead.service.DatabaseSource.events``): found through the segment's
atoms, not by scanning every active event.

The database walk answers ``POST /v1/road-ahead`` and the GET until the read model has loaded. With the
status in the query, SQLite read the events through ``ix_road_events_status_lat_lon``: every active event of
the map for each segment of an answer (20,000 events: some 20 ms a segment, benchmarks/README.md).
"""

from __future__ import annotations

from sqlalchemy import event, select

from app.db import Database
from app.events.models import RoadEvent
from app.migrate import upgrade
from app.roadahead.service import DatabaseSource
from app.segments.models import Segment, SegmentAtom
from tests.factories.network import build_events, build_segments
from tests.factories.service import fresh_sqlite_url


def test_a_segments_events_are_read_through_its_atoms_and_are_the_active_ones(tmp_path):
    url = fresh_sqlite_url(tmp_path, "walk-events.db")
    upgrade(url)
    build_segments(url, roads=2, per_road=20, seed=0)
    build_events(url, per_segment=2, seed=1)
    db = Database(url)
    on_segment = (select(RoadEvent).join(SegmentAtom, SegmentAtom.atom_id == RoadEvent.atom_id)
                  .order_by(RoadEvent.event_id))
    with db.session() as s:
        segment_id = s.scalars(select(Segment.segment_id).order_by(Segment.segment_id)).first()
        gone = s.scalars(on_segment.where(SegmentAtom.segment_id == segment_id)).first()
        assert gone is not None
        gone.status = "gone"  # one of the segment's events gone: not in its answer
        s.commit()
        want = sorted(e.event_id for e in s.scalars(on_segment.where(SegmentAtom.segment_id == segment_id,
                                                                     RoadEvent.status == "active")))
        statements: list[tuple[str, object]] = []

        def seen(_conn, _cursor, statement, parameters, _context, _many):
            statements.append((statement, parameters))

        event.listen(db.engine, "before_cursor_execute", seen)
        try:
            views = DatabaseSource(s).events(segment_id)
        finally:
            event.remove(db.engine, "before_cursor_execute", seen)
        ids = sorted(v.event_id for v in views)
        plans = [" ".join(str(r[-1]) for r in s.connection().exec_driver_sql(f"EXPLAIN QUERY PLAN {q}", p))
                 for q, p in statements if "road_events" in q]
    db.dispose()
    assert plans and all("ix_road_events_status_lat_lon" not in p and "ix_road_events_atom_id" in p
                         for p in plans), plans
    assert ids == want and want and gone.event_id not in ids
