"""Road segments: atoms (an H3 cell and a direction bucket) that pooling adds to, and the segments read.

Two layers (``app.segments.layout`` says why and how):

* ``segment_atoms``: what pooling writes. An atom's id is the pure key of its windows
  (``app.segments.key.segment_key``), its columns are sums, so the atoms do not depend on the order of
  the uploads. ``segment_passes``, ``segment_vehicles`` and ``atom_links`` refer to atoms.
* ``segments`` and ``segment_links``: the read model (the API, road ahead, the map). A segment is a
  group of atoms (an atom that holds part of the passes over a stretch joins the atom that holds them
  all), its columns the sums of its atoms', its id the id of its group's root atom. The grouping is a
  function of the atoms alone, recomputed where a batch pooled.
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import JSON, DateTime, Float, ForeignKey, Index, Integer, LargeBinary, String
from sqlalchemy.orm import Mapped, mapped_column

from app.db import Base, utcnow


class _Pooled:
    """The pooled columns that atoms and segments share (sums, so atoms add up to their segment)."""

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
    # pooled PSD on estimator.pool_grid.POOL_GRID_EDGES: sum of weight * value, and sum of weights
    psd_wsum: Mapped[list[float]] = mapped_column(JSON)
    psd_w: Mapped[list[float]] = mapped_column(JSON)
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


class Segment(_Pooled, Base):
    """A segment as read: a group of atoms, keyed by its root atom's id."""

    __tablename__ = "segments"

    segment_id: Mapped[str] = mapped_column(String(64), primary_key=True)


class SegmentAtom(_Pooled, Base):
    """What pooling adds to: the windows of one H3 cell and direction bucket (``app.segments.key``)."""

    __tablename__ = "segment_atoms"

    atom_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    # the atom this one joins (None: a root), and its group's root: the id of the segment it is part of
    parent_id: Mapped[str | None] = mapped_column(String(64), nullable=True)
    segment_id: Mapped[str] = mapped_column(String(64), index=True)
    # the trips that passed, as a bitmap (bit = hash of vehicle and trip, OR-ed: commutative); None: unknown
    trips_bitmap: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)


class AtomLink(Base):
    """Traversals from one atom to the next (``segment_links`` is made from these, between segments)."""

    __tablename__ = "atom_links"

    from_atom_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    to_atom_id: Mapped[str] = mapped_column(String(64), primary_key=True, index=True)
    count: Mapped[int] = mapped_column(Integer, default=0)


class SegmentVehicle(Base):
    """A vehicle that passed an atom (``segment_id`` holds the atom's id)."""

    __tablename__ = "segment_vehicles"

    segment_id: Mapped[str] = mapped_column(ForeignKey("segment_atoms.atom_id"), primary_key=True)
    vehicle_id: Mapped[str] = mapped_column(String(36), primary_key=True)


class SegmentPass(Base):
    """One traversal's estimate for an atom (the history; ``segment_id`` holds the atom's id)."""

    __tablename__ = "segment_passes"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    segment_id: Mapped[str] = mapped_column(ForeignKey("segment_atoms.atom_id"), index=True)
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
    """Traversals that went from one segment to the next (what road-ahead walks), summed from ``atom_links``."""

    __tablename__ = "segment_links"

    from_segment_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    to_segment_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    count: Mapped[int] = mapped_column(Integer, default=0)
