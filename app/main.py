"""The FastAPI application factory: ``create_app()``; uvicorn serves ``app.main:create_app --factory``."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

import anyio
from fastapi import FastAPI

from app import problems
from app.batches.router import router as batches_router
from app.db import Database
from app.errors import DomainError
from app.events.router import router as events_router
from app.guard import RequestGuard
from app.map.router import mount_static as mount_map_static
from app.map.router import router as map_router
from app.openapi import build_openapi
from app.ops.metrics import Metrics, MetricsMiddleware
from app.ops.router import router as ops_router
from app.processing_context import ProcessingContext
from app.roadahead.graph import RoadModel
from app.roadahead.router import router as roadahead_router
from app.segments.router import router as segments_router
from app.settings import Settings, get_settings
from app.vehicles.router import router as vehicles_router
from app.worker.dispatch import CeleryDispatcher, EmbeddedDispatcher, Sweeper


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        db = Database(settings.database_url)
        metrics = Metrics()
        # the caches of the embedded worker's threads (trip processors, vehicle models, observer designs): this
        # app's own (with the worker in child processes, each child has its own: app.worker.processes)
        processing = app.state.processing = ProcessingContext()
        dispatcher = (EmbeddedDispatcher(db, settings, metrics, context=processing) if settings.embedded
                      else CeleryDispatcher(settings, metrics))
        sweeper = Sweeper(db=db, settings=settings, dispatcher=dispatcher)
        app.state.db, app.state.settings, app.state.metrics = db, settings, metrics
        app.state.dispatcher = dispatcher
        # the batch bodies decoded, validated and stored one at a time, off the event loop (app.batches.router)
        app.state.batch_accept_limiter = anyio.CapacityLimiter(1)
        road_model = app.state.road_model = RoadModel(db)  # road-ahead's read model, kept fresh by a thread
        road_model.start()
        sweeper.start()
        try:
            yield
        finally:
            road_model.stop()
            sweeper.stop()
            dispatcher.close()
            db.dispose()

    app = FastAPI(title="RoadAhead", version="1.0.0", lifespan=lifespan,
                  description="Road roughness (ISO 8608, IRI) from cars' suspension sensors: the v1 contract.")
    problems.install(app)
    # the services' refusals (app.errors), mapped to problem documents in one place
    # (Starlette types a handler's exception as Exception; this one is registered for DomainError only)
    app.add_exception_handler(DomainError, problems.domain_error_handler)  # type: ignore[arg-type]

    app.add_middleware(RequestGuard)  # inside the metrics: its refusals are counted
    app.add_middleware(MetricsMiddleware)

    for r in (ops_router, vehicles_router, batches_router, segments_router, events_router, roadahead_router,
              map_router):
        app.include_router(r)
    mount_map_static(app, settings.node_modules_dir)  # /map/static (ours) and /map/vendor/leaflet (node_modules)

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = build_openapi(app)  # true to what is sent: app/openapi.py
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]  # FastAPI's documented way to replace the schema
    return app
