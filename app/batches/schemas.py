"""The batch body as the OpenAPI document shows it (validated by ``validation.py``) and the answers."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

from app.batches.validation import MAX_SEQ


class CornerIn(BaseModel):
    sprung_accel_mps2: list[float] = Field(
        description="Vertical body acceleration, up positive, gravity removed [m/s^2]")
    deflection_m: list[float] = Field(description="Sprung minus unsprung position, extension positive [m]")
    damper_current_a: list[float] | None = Field(None, description="Coil current [A] (or damper_force_n)")
    damper_force_n: list[float] | None = Field(None, description="Measured resisting force [N] (or damper_current_a)")


class GpsIn(BaseModel):
    t_s: list[float] = Field(description="Seconds from start_time, increasing, at least 1 Hz; at least one fix "
                                         "within the samples' time span (+- 1 s)")
    lat: list[float]
    lon: list[float]
    speed_mps: list[float]
    heading_deg: list[float] = Field(description="Clockwise from north [deg]")


class BatchIn(BaseModel):
    batch_id: str = Field(description="Client UUID, the idempotency key")
    trip_id: str = Field(min_length=1, max_length=200, description="No NUL character")
    seq: int = Field(ge=0, le=MAX_SEQ)
    start_time: str = Field(description="RFC 3339 UTC; at most ROADAHEAD_MAX_CLOCK_AHEAD_S (300 s) after the "
                                        "server's clock and ROADAHEAD_MAX_BATCH_AGE_DAYS (365) before it")
    sample_rate_hz: float = Field(ge=50, le=5000)
    corners: dict[Literal["FL", "FR", "RL", "RR"], CornerIn]
    gps: GpsIn


class BatchAccepted(BaseModel):
    batch_id: str
    status: str
    status_url: str


class BatchSegmentOut(BaseModel):
    segment_id: str
    corner: str
    iso_class: str | None
    gd_n0_m3: float | None


class BatchOut(BaseModel):
    batch_id: str
    trip_id: str
    seq: int
    status: Literal["queued", "processing", "done", "failed"]
    error: str | None
    received_at: str
    processed_at: str | None
    segments: list[BatchSegmentOut]
    attempts: int = Field(0, description="attempts at processing it (a chunk waiting for its predecessor is none)")
    next_attempt_at: str | None = Field(None, description="queued after a transient failure: not tried before this")
    last_error: str | None = Field(None, description="the newest failure, also a transient one retried since")


class BatchListItem(BaseModel):
    batch_id: str
    trip_id: str
    seq: int
    vehicle_id: str
    status: Literal["queued", "processing", "done", "failed"]
    error: str | None
    received_at: str
    processed_at: str | None
    attempts: int
    claimed_by: str | None = Field(description="the worker holding it (processing) or that processed it last")
    next_attempt_at: str | None = None
    last_error: str | None = None


class BatchCounts(BaseModel):
    queued: int
    processing: int
    done: int
    failed: int


class BatchList(BaseModel):
    batches: list[BatchListItem]
    next_cursor: str | None
    counts: BatchCounts
