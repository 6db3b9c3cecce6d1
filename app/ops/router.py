"""Health, readiness and metrics (open without a token)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse, Response
from prometheus_client import CONTENT_TYPE_LATEST
from sqlalchemy import text

from app.migrate import current_revision, head_revision

router = APIRouter(tags=["operations"])


@router.get("/healthz")
def healthz():
    return {"status": "ok"}


@router.get("/readyz")
def readyz(request: Request):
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
    except Exception as exc:  # noqa: BLE001 - reported, not raised
        checks["database"] = f"unreachable: {type(exc).__name__}"
    checks["worker"] = "ok" if state.dispatcher.alive() else f"{state.dispatcher.kind} unreachable"
    ok = all(v == "ok" for v in checks.values())
    return JSONResponse({"status": "ready" if ok else "not ready", "checks": checks}, status_code=200 if ok else 503)


@router.get("/metrics")
def metrics(request: Request):
    return Response(request.app.state.metrics.render(request.app.state.db), media_type=CONTENT_TYPE_LATEST)
