"""The batch body as the OpenAPI document shows it (``BatchIn``); :mod:`app.contract.validation` validates it."""

from __future__ import annotations

from pydantic import BaseModel, Field

from app.contract.constants import MAX_SEQ, SAMPLE_RATE_RANGE_HZ, TRIP_ID_MAX_CHARS, CornerName

# whole numbers: the document shows the range as 50 and 5000, as the validator's message does
_RATE_MIN_HZ, _RATE_MAX_HZ = (int(x) for x in SAMPLE_RATE_RANGE_HZ)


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
    trip_id: str = Field(min_length=1, max_length=TRIP_ID_MAX_CHARS, description="No NUL character")
    seq: int = Field(ge=0, le=MAX_SEQ)
    start_time: str = Field(description="RFC 3339 UTC; at most ROADAHEAD_MAX_CLOCK_AHEAD_S (300 s) after the "
                                        "server's clock and ROADAHEAD_MAX_BATCH_AGE_DAYS (365) before it")
    sample_rate_hz: float = Field(ge=_RATE_MIN_HZ, le=_RATE_MAX_HZ)
    corners: dict[CornerName, CornerIn]
    gps: GpsIn
