"""Vehicle models (one quarter car per axle) and vehicles."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, DateTime, Float, ForeignKey, Integer, String
from sqlalchemy.orm import Mapped, mapped_column

from app.db import Base, utcnow


class VehicleModelRow(Base):
    __tablename__ = "vehicle_models"

    id: Mapped[str] = mapped_column(String(36), primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    body: Mapped[dict[str, Any]] = mapped_column(JSON)  # the validated v1 body, rear filled in
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)


class Vehicle(Base):
    __tablename__ = "vehicles"

    id: Mapped[str] = mapped_column(String(36), primary_key=True)
    vehicle_model_id: Mapped[str] = mapped_column(ForeignKey("vehicle_models.id"), index=True)
    label: Mapped[str] = mapped_column(String(200), default="")
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    revoked_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


class ObserverDesignRow(Base):
    """The observer design of one axle of a vehicle model (``estimator.observer.ObserverDesign.to_dict``).

    Synthesised once (at registration, or by the first worker needing it for a model registered before
    designs were stored); workers discretise it per sample rate. ``car_key`` is a digest of the axle's
    quarter-car parameters, ``weights_key`` of the weights: a row that matches neither is synthesised again.
    """

    __tablename__ = "observer_designs"

    vehicle_model_id: Mapped[str] = mapped_column(ForeignKey("vehicle_models.id", ondelete="CASCADE"),
                                                  primary_key=True)
    axle: Mapped[str] = mapped_column(String(8), primary_key=True)  # front | rear
    kind: Mapped[str] = mapped_column(String(16), primary_key=True)  # hinf | kalman
    format_version: Mapped[int] = mapped_column(Integer)
    car_key: Mapped[str] = mapped_column(String(64))
    weights_key: Mapped[str] = mapped_column(String(64))
    gamma: Mapped[float | None] = mapped_column(Float, nullable=True)
    design: Mapped[dict[str, Any]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
