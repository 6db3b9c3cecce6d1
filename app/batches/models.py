"""Measurement batches (the source of truth for their state) and per-trip estimator state."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import DateTime, Float, ForeignKey, Index, Integer, LargeBinary, String, Text, text
from sqlalchemy.orm import Mapped, mapped_column

from app.db import Base, utcnow


class Batch(Base):
    __tablename__ = "batches"

    batch_id: Mapped[str] = mapped_column(String(36), primary_key=True)
    vehicle_id: Mapped[str] = mapped_column(ForeignKey("vehicles.id"), index=True)
    trip_id: Mapped[str] = mapped_column(String(200))
    seq: Mapped[int] = mapped_column(Integer)
    body_sha256: Mapped[str] = mapped_column(String(64))
    sample_rate_hz: Mapped[float] = mapped_column(Float)
    n_samples: Mapped[int] = mapped_column(Integer)
    start_time: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    status: Mapped[str] = mapped_column(String(16), default="queued", index=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    received_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    claimed_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    claim_token: Mapped[str | None] = mapped_column(String(36), nullable=True)
    claimed_by: Mapped[str | None] = mapped_column(String(100), nullable=True)  # the worker (host:pid or its name)
    processed_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    attempts: Mapped[int] = mapped_column(Integer, default=0)  # claims that went on to process it (deferrals not)
    # queued after a transient failure: not claimed before this time (exponential backoff with jitter)
    next_attempt_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    last_error: Mapped[str | None] = mapped_column(Text, nullable=True)  # the newest failure, transient or not
    processing_seconds: Mapped[float | None] = mapped_column(Float, nullable=True)

    __table_args__ = (Index("ix_batches_trip", "vehicle_id", "trip_id", "seq"),)


class BatchBody(Base):
    """A batch's body, apart from its status row: its validated arrays packed (``app.batches.arrays``).

    Rows stored before migration 0003 hold the body as received, gzipped (first bytes ``\\x1f\\x8b``);
    ``app.batches.service.load_parsed`` reads both.

    Apart, because the status row is updated several times per batch and SQLite rewrites a whole
    record on update: with the body inside it, each status change would rewrite the body too
    (benchmarks/README.md, "Ingest processing: applied").
    """

    __tablename__ = "batch_bodies"

    batch_id: Mapped[str] = mapped_column(ForeignKey("batches.batch_id", ondelete="CASCADE"), primary_key=True)
    body: Mapped[bytes] = mapped_column(LargeBinary)


class BatchSegment(Base):
    """What one batch contributed to which segment (``GET /v1/batches/{id}`` lists it)."""

    __tablename__ = "batch_segments"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    batch_id: Mapped[str] = mapped_column(ForeignKey("batches.batch_id", ondelete="CASCADE"), index=True)
    segment_id: Mapped[str] = mapped_column(String(64), index=True)
    corner: Mapped[str] = mapped_column(String(2))
    iso_class: Mapped[str | None] = mapped_column(String(1), nullable=True)
    gd_n0_m3: Mapped[float | None] = mapped_column(Float, nullable=True)


class TripState(Base):
    """The estimator's state for one corner of one trip, carried from chunk to chunk."""

    __tablename__ = "trip_states"

    vehicle_id: Mapped[str] = mapped_column(String(36), primary_key=True)
    trip_id: Mapped[str] = mapped_column(String(200), primary_key=True)
    corner: Mapped[str] = mapped_column(String(2), primary_key=True)
    next_seq: Mapped[int] = mapped_column(Integer, default=0)
    last_segment_id: Mapped[str | None] = mapped_column(String(64), nullable=True)
    state: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)
    version: Mapped[int] = mapped_column(Integer, default=0)
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)

    # the open trips by age, for the sweep that closes the idle ones (app.batches.trip_close); a closed trip's
    # row (state NULL) stays out of it
    __table_args__ = (Index("ix_trip_states_open_updated_at", "updated_at", sqlite_where=text("state IS NOT NULL"),
                            postgresql_where=text("state IS NOT NULL")),)
