"""Road segments (a cell of the H3 grid and a direction of travel), their passes and successor links."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import JSON, DateTime, Float, ForeignKey, Index, Integer, String
from sqlalchemy.orm import Mapped, mapped_column

from app.db import Base, utcnow


class Segment(Base):
    __tablename__ = "segments"

    segment_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    cell: Mapped[str] = mapped_column(String(20), index=True)
    heading_deg: Mapped[float] = mapped_column(Float)  # circular mean of the passes' headings
    heading_x: Mapped[float] = mapped_column(Float, default=0.0)  # sums of unit vectors (commutative)
    heading_y: Mapped[float] = mapped_column(Float, default=0.0)
    lat: Mapped[float] = mapped_column(Float, index=True)
    lon: Mapped[float] = mapped_column(Float, index=True)
    lat_sum: Mapped[float] = mapped_column(Float, default=0.0)
    lon_sum: Mapped[float] = mapped_column(Float, default=0.0)
    n_windows: Mapped[int] = mapped_column(Integer, default=0)
    length_m: Mapped[float] = mapped_column(Float, default=0.0)
    # pooled PSD on estimator.pipeline.POOL_GRID_EDGES: sum of weight * value, and sum of weights
    psd_wsum: Mapped[list] = mapped_column(JSON)
    psd_w: Mapped[list] = mapped_column(JSON)
    iri_wsum: Mapped[float] = mapped_column(Float, default=0.0)
    iri_w: Mapped[float] = mapped_column(Float, default=0.0)
    log_gd_sum: Mapped[float] = mapped_column(Float, default=0.0)  # for the spread between passes
    log_gd_sq_sum: Mapped[float] = mapped_column(Float, default=0.0)
    passes: Mapped[int] = mapped_column(Integer, default=0)
    vehicles: Mapped[int] = mapped_column(Integer, default=0)
    iso_class: Mapped[str | None] = mapped_column(String(1), nullable=True, index=True)
    gd_n0_m3: Mapped[float | None] = mapped_column(Float, nullable=True)
    waviness: Mapped[float | None] = mapped_column(Float, nullable=True)
    iri_m_per_km: Mapped[float | None] = mapped_column(Float, nullable=True)
    n_min_cycles_per_m: Mapped[float | None] = mapped_column(Float, nullable=True)
    n_max_cycles_per_m: Mapped[float | None] = mapped_column(Float, nullable=True)
    confidence: Mapped[float] = mapped_column(Float, default=0.0)
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow, index=True)


class SegmentVehicle(Base):
    __tablename__ = "segment_vehicles"

    segment_id: Mapped[str] = mapped_column(ForeignKey("segments.segment_id"), primary_key=True)
    vehicle_id: Mapped[str] = mapped_column(String(36), primary_key=True)


class SegmentPass(Base):
    """One traversal's estimate for a segment (the history)."""

    __tablename__ = "segment_passes"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    segment_id: Mapped[str] = mapped_column(ForeignKey("segments.segment_id"), index=True)
    batch_id: Mapped[str] = mapped_column(String(36), index=True)
    vehicle_id: Mapped[str] = mapped_column(String(36))
    corner: Mapped[str] = mapped_column(String(2))
    passed_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    windows: Mapped[int] = mapped_column(Integer, default=1)
    iso_class: Mapped[str | None] = mapped_column(String(1), nullable=True)
    gd_n0_m3: Mapped[float | None] = mapped_column(Float, nullable=True)
    waviness: Mapped[float | None] = mapped_column(Float, nullable=True)
    iri_m_per_km: Mapped[float | None] = mapped_column(Float, nullable=True)
    speed_mps: Mapped[float | None] = mapped_column(Float, nullable=True)

    __table_args__ = (Index("ix_segment_passes_segment_time", "segment_id", "passed_at"),)


class SegmentLink(Base):
    """Traversals that went from one segment to the next (what road-ahead walks)."""

    __tablename__ = "segment_links"

    from_segment_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    to_segment_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    count: Mapped[int] = mapped_column(Integer, default=0)
