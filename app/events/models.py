"""Road events' tables: the detections as stored, the passes' covered stretches, and the pooled events.

* ``event_detections``: one row per detection (per corner of a pass), as the estimator gave it; ``event_id``
  names the event it was pooled into (rewritten whenever its neighbourhood is pooled again).
* ``event_pass_spans``: where each pass went, per chunk and atom key: the stretch from the first window's start
  to the last window's end of a run of windows with one key. The passes over an event's position are those whose
  spans hold it (stored here, not derived from ``segment_passes``, which keeps no positions).
* ``road_events``: the events, recomputed from the two tables above (``app.events.service``); ``atom_id`` is the
  key of the atom that owns the event (the one its pooled position and heading fall in).
* ``event_pool_queue``: cells whose rows were stored and not pooled yet (``app.batches.event_queue``); a row per
  cell and commit, deleted by the pooling that took it.
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import DateTime, Float, Index, Integer, String
from sqlalchemy.orm import Mapped, mapped_column

from app.db import Base


class RoadEvent(Base):
    __tablename__ = "road_events"

    event_id: Mapped[str] = mapped_column(String(32), primary_key=True)
    atom_id: Mapped[str] = mapped_column(String(64), index=True)
    cell: Mapped[str] = mapped_column(String(20), index=True)
    kind: Mapped[str] = mapped_column(String(16))
    status: Mapped[str] = mapped_column(String(8))
    lat: Mapped[float] = mapped_column(Float)
    lon: Mapped[float] = mapped_column(Float)
    heading_deg: Mapped[float] = mapped_column(Float)
    amplitude_m: Mapped[float] = mapped_column(Float)
    length_m: Mapped[float] = mapped_column(Float)
    confidence: Mapped[float] = mapped_column(Float)
    offset_spread_m: Mapped[float] = mapped_column(Float)
    passes_detected: Mapped[int] = mapped_column(Integer)
    passes_over: Mapped[int] = mapped_column(Integer)
    vehicles: Mapped[int] = mapped_column(Integer)
    first_seen: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    last_seen: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    # the newest pass over it, detected or not (a status turns gone with a pass): what updated_since filters
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), index=True)

    __table_args__ = (Index("ix_road_events_status_lat_lon", "status", "lat", "lon"),)


class EventDetection(Base):
    __tablename__ = "event_detections"

    detection_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    event_id: Mapped[str | None] = mapped_column(String(32), nullable=True)
    batch_id: Mapped[str] = mapped_column(String(36), index=True)
    vehicle_id: Mapped[str] = mapped_column(String(36))
    pass_id: Mapped[str] = mapped_column(String(32))
    corner: Mapped[str] = mapped_column(String(2))
    cell: Mapped[str] = mapped_column(String(20), index=True)
    lat: Mapped[float] = mapped_column(Float)
    lon: Mapped[float] = mapped_column(Float)
    heading_deg: Mapped[float] = mapped_column(Float)
    distance_m: Mapped[float] = mapped_column(Float)  # along the trip
    detected_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    kind: Mapped[str] = mapped_column(String(16))
    amplitude_m: Mapped[float] = mapped_column(Float)
    length_m: Mapped[float] = mapped_column(Float)
    speed_mps: Mapped[float] = mapped_column(Float)
    score: Mapped[float] = mapped_column(Float)

    __table_args__ = (Index("ix_event_detections_event_time", "event_id", "detected_at"),)


class EventPassSpan(Base):
    __tablename__ = "event_pass_spans"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    batch_id: Mapped[str] = mapped_column(String(36), index=True)
    pass_id: Mapped[str] = mapped_column(String(32))
    vehicle_id: Mapped[str] = mapped_column(String(36))
    cell: Mapped[str] = mapped_column(String(20), index=True)
    heading_deg: Mapped[float] = mapped_column(Float)
    start_lat: Mapped[float] = mapped_column(Float)
    start_lon: Mapped[float] = mapped_column(Float)
    end_lat: Mapped[float] = mapped_column(Float)
    end_lon: Mapped[float] = mapped_column(Float)
    passed_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))


class EventPoolQueue(Base):
    __tablename__ = "event_pool_queue"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    cell: Mapped[str] = mapped_column(String(20))
    queued_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), index=True)
