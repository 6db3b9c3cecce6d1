"""HTTP edge of the road ahead, by position and heading or along a posted route."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Annotated, Any, Literal

from fastapi import APIRouter, Request
from fastapi.responses import Response
from pydantic import BaseModel, Field
from starlette.concurrency import run_in_threadpool

from app.contract.constants import EventSeverity
from app.deps import ReaderDep, SessionDep, current_principal
from app.problems import Problem
from app.roadahead import service

if TYPE_CHECKING:
    from app.db import Database

router = APIRouter(prefix="/v1", tags=["road-ahead"])
MAX_HORIZON_M = 5000.0


class RoadAheadEvent(BaseModel):
    event_id: str
    kind: Literal["pothole", "bump", "joint"]
    severity: EventSeverity
    offset_m: float  # along the path ahead from the car, as the segment offsets
    amplitude_m: float
    length_m: float
    confidence: float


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
    events: list[RoadAheadEvent]  # the active road events on it ahead of the car, in driving order


class RoadAheadOut(BaseModel):
    matched_segment_id: str | None
    segments: list[RoadAheadSegment]


#: A position of a GeoJSON LineString (RFC 7946 section 3.1.1): [lon, lat] in WGS84 degrees.
#: Strict: a JSON boolean is not a number (pydantic's lax mode would take false as 0.0).
Position = tuple[Annotated[float, Field(ge=-180, le=180, strict=True)],
                 Annotated[float, Field(ge=-90, le=90, strict=True)]]


class LineString(BaseModel):
    type: Literal["LineString"]
    coordinates: list[Position] = Field(min_length=2)  # the ranges in the type: the OpenAPI document states them


class RouteIn(BaseModel):
    route: LineString
    speed_mps: float = Field(gt=0, le=100, allow_inf_nan=False, strict=True)
    horizon_m: float = Field(1000.0, gt=0, le=MAX_HORIZON_M, allow_inf_nan=False, strict=True)


def _road_ahead_db(db: Database, **kw: Any) -> dict[str, Any]:
    with db.session() as session:
        return service.road_ahead_db(session=session, **kw)


#: GET /v1/road-ahead's query: (name, lower bound, lower inclusive, upper bound, upper inclusive, default).
ROAD_AHEAD_QUERY = (("lat", -90.0, True, 90.0, True, None), ("lon", -180.0, True, 180.0, True, None),
                    ("heading_deg", 0.0, True, 360.0, False, None), ("speed_mps", 0.0, False, 100.0, True, None),
                    ("horizon_m", 0.0, False, MAX_HORIZON_M, True, 1000.0))


def _query_parameters_openapi() -> list[dict[str, Any]]:
    out = []
    for name, lo, lo_in, hi, hi_in, default in ROAD_AHEAD_QUERY:
        schema = {"type": "number", "title": name, ("minimum" if lo_in else "exclusiveMinimum"): lo,
                  ("maximum" if hi_in else "exclusiveMaximum"): hi}
        if default is not None:
            schema["default"] = default
        out.append({"name": name, "in": "query", "required": default is None, "schema": schema})
    return out


def parse_road_ahead_query(params: Mapping[str, str]) -> dict[str, float]:
    """The five numbers of the query, checked as the OpenAPI document states; 422 naming each bad one.

    By hand rather than as FastAPI parameters: their per-parameter validation and the dependency
    resolution are a large part of this endpoint's time in the server, the hottest path of the service
    (``benchmarks/bench_road_ahead.py``, benchmarks/README.md).
    """
    values: dict[str, float]
    errors: list[dict[str, Any]]
    values, errors = {}, []
    for name, lo, lo_in, hi, hi_in, default in ROAD_AHEAD_QUERY:
        raw = params.get(name)
        path = f"$.query.{name}"
        if raw is None:
            if default is None:
                errors.append({"path": path, "message": "Field required"})
            else:
                values[name] = default
            continue
        try:
            x = float(raw)
        except ValueError:
            errors.append({"path": path, "message": "Input should be a valid number"})
            continue
        if not math.isfinite(x):
            errors.append({"path": path, "message": "Input should be a finite number"})
        elif (x < lo if lo_in else x <= lo) or (x > hi if hi_in else x >= hi):
            errors.append({"path": path, "message": f"Input should be {'>=' if lo_in else '>'} {lo:g} and "
                                                    f"{'<=' if hi_in else '<'} {hi:g}"})
        else:
            values[name] = x
    if errors:
        raise Problem(422, f"{len(errors)} invalid field(s)", errors=errors)
    return values


@router.get("/road-ahead", response_model=RoadAheadOut, openapi_extra={"parameters": _query_parameters_openapi()},
            responses={401: {}, 422: {}})
async def get_road_ahead(request: Request) -> Response | dict[str, Any]:
    """The road ahead of a car at (``lat``, ``lon``) heading ``heading_deg`` at ``speed_mps``, to ``horizon_m``.

    From the in-memory read model (``app.roadahead.graph``): no query, no thread hop, when it is current.
    The model refreshes first when this process committed segment changes it has not seen (read-your-writes);
    until its first load succeeds, the database walk answers. Any token.
    """
    await current_principal(request)  # any role may ask (the contract); 401 without a known token
    kw = parse_road_ahead_query(request.query_params)
    kw["resolution"] = request.app.state.settings.h3_resolution
    model = getattr(request.app.state, "road_model", None)
    if model is not None:
        if model.stale():
            try:
                await run_in_threadpool(model.refresh)
            except Exception:  # the database walk answers instead
                model = None
        if model is not None and model.ready:
            # the model encodes RoadAheadOut's JSON exactly (tests/service/test_road_ahead_model.py): not re-validated
            return Response(model.road_ahead_json(**kw), media_type="application/json")
    return await run_in_threadpool(_road_ahead_db, request.app.state.db, **kw)


@router.post("/road-ahead", response_model=RoadAheadOut)
def post_road_ahead(body: RouteIn, request: Request, session: SessionDep, _p: ReaderDep) -> dict[str, Any]:
    return service.road_ahead_route(session=session, coordinates=[list(c) for c in body.route.coordinates],
                                    speed_mps=body.speed_mps, horizon_m=body.horizon_m,
                                    resolution=request.app.state.settings.h3_resolution)
