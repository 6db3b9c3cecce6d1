"""Health, readiness and metrics (open without a token)."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse, Response
from prometheus_client import CONTENT_TYPE_LATEST
from pydantic import BaseModel, Field
from sqlalchemy import text

from app.migrate import current_revision, head_revision

router = APIRouter(tags=["operations"])


# (response_model=None: the return annotation is for the type checker; FastAPI would make it a response model)
@router.get("/healthz", response_model=None)
def healthz() -> dict[str, str]:
    return {"status": "ok"}


class Readiness(BaseModel):
    status: Literal["ready", "not ready"]
    checks: dict[str, str] = Field(description="database, migrations, worker: 'ok' or what is wrong")


@router.get("/readyz", response_model=Readiness,
            responses={503: {"model": Readiness, "description": "a check failed: its entry says which"}})
def readyz(request: Request) -> JSONResponse:
    state = request.app.state
    checks = {}
    try:
        with state.db.engine.connect() as conn:
            conn.execute(text("SELECT 1"))
        checks["database"] = "ok"
        cur, head = current_revision(state.db.engine), head_revision()
        checks["migrations"] = "ok" if cur == head else f"at {cur}, head is {head}"
        storage = state.db.storage_problem()  # a full or read-only database: not ready while it lasts
        checks["storage"] = "ok" if storage is None else storage
    except Exception as exc:  # reported, not raised
        checks["database"] = f"unreachable: {type(exc).__name__}"
    checks["worker"] = "ok" if state.dispatcher.alive() else f"{state.dispatcher.kind} unreachable"
    ok = all(v == "ok" for v in checks.values())
    return JSONResponse({"status": "ready" if ok else "not ready", "checks": checks}, status_code=200 if ok else 503)


class PrometheusText(Response):
    """The Prometheus text exposition format (its media type documents ``/metrics`` in the OpenAPI)."""

    media_type = CONTENT_TYPE_LATEST


@router.get("/metrics", response_class=PrometheusText)
def metrics(request: Request) -> PrometheusText:
    return PrometheusText(request.app.state.metrics.render(request.app.state.db))
