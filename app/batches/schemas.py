"""The answers of the batch routes as the OpenAPI document shows them (the body: ``app.contract.schemas``)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field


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
