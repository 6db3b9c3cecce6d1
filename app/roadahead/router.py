"""HTTP edge of the road ahead, by position and heading or along a posted route."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Request
from fastapi.responses import Response
from pydantic import BaseModel, Field, field_validator
from starlette.concurrency import run_in_threadpool

from app.deps import ReaderDep, SessionDep
from app.roadahead import service

router = APIRouter(prefix="/v1", tags=["road-ahead"])
MAX_HORIZON_M = 5000.0


class RoadAheadSegment(BaseModel):
    segment_id: str
    offset_start_m: float
    offset_end_m: float
    iso_class: str | None
    gd_n0_m3: float | None
    iri_m_per_km: float | None
    confidence: float
    passes: int
    updated_at: str
    ride_band: Literal["primary", "secondary", "broadband"]
    damper_hint: Literal["firm", "normal", "soft"]


class RoadAheadOut(BaseModel):
    matched_segment_id: str | None
    segments: list[RoadAheadSegment]


class LineString(BaseModel):
    type: Literal["LineString"]
    coordinates: list[tuple[float, float]] = Field(min_length=2)

    @field_validator("coordinates")
    @classmethod
    def _in_range(cls, v):
        for lon, lat in v:
            if not (-180 <= lon <= 180 and -90 <= lat <= 90):
                raise ValueError("coordinates must be [lon, lat] in WGS84 degrees")
        return v


class RouteIn(BaseModel):
    route: LineString
    speed_mps: float = Field(gt=0, le=100, allow_inf_nan=False)
    horizon_m: float = Field(1000.0, gt=0, le=MAX_HORIZON_M, allow_inf_nan=False)


def _road_ahead_db(db, **kw) -> dict:
    with db.session() as session:
        return service.road_ahead_db(session=session, **kw)


@router.get("/road-ahead", response_model=RoadAheadOut)
async def get_road_ahead(request: Request, _p: ReaderDep,
                         lat: Annotated[float, Query(ge=-90, le=90, allow_inf_nan=False)],
                         lon: Annotated[float, Query(ge=-180, le=180, allow_inf_nan=False)],
                         heading_deg: Annotated[float, Query(ge=0, lt=360, allow_inf_nan=False)],
                         speed_mps: Annotated[float, Query(gt=0, le=100, allow_inf_nan=False)],
                         horizon_m: Annotated[float, Query(gt=0, le=MAX_HORIZON_M, allow_inf_nan=False)] = 1000.0):
    """From the in-memory read model (``app.roadahead.graph``): no query, no thread hop, when it is current.

    The model refreshes first when this process committed segment changes it has not seen (read-your-writes);
    until its first load succeeds, the database walk answers.
    """
    kw = dict(lat=lat, lon=lon, heading_deg=heading_deg, speed_mps=speed_mps, horizon_m=horizon_m,
              resolution=request.app.state.settings.h3_resolution)
    model = getattr(request.app.state, "road_model", None)
    if model is not None:
        if model.stale():
            try:
                await run_in_threadpool(model.refresh)
            except Exception:  # noqa: BLE001 - the database walk answers instead
                model = None
        if model is not None and model.ready:
            # the model encodes exactly RoadAheadOut's JSON (tests/test_road_ahead_model.py): not validated again
            return Response(model.road_ahead_json(**kw), media_type="application/json")
    return await run_in_threadpool(_road_ahead_db, request.app.state.db, **kw)


@router.post("/road-ahead", response_model=RoadAheadOut)
def post_road_ahead(body: RouteIn, request: Request, session: SessionDep, _p: ReaderDep):
    return service.road_ahead_route(session=session, coordinates=[list(c) for c in body.route.coordinates],
                                    speed_mps=body.speed_mps, horizon_m=body.horizon_m,
                                    resolution=request.app.state.settings.h3_resolution)
