"""Prometheus metrics: requests, latencies, batches by status, queue depth, processing time."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest
from sqlalchemy import func, select

from app.batches.models import Batch

if TYPE_CHECKING:
    from starlette.types import ASGIApp, Message, Receive, Scope, Send

    from app.batches.processing import Outcome
    from app.db import Database


class Metrics:
    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        self.requests = Counter("roadahead_http_requests_total", "HTTP requests", ["method", "route", "status"],
                                registry=self.registry)
        self.latency = Histogram("roadahead_http_request_seconds", "HTTP request latency", ["method", "route"],
                                 buckets=(0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 10),
                                 registry=self.registry)
        self.batches_received = Counter("roadahead_batches_received_total", "Batches accepted (202)",
                                        registry=self.registry)
        self.batches = Gauge("roadahead_batches", "Batches by status", ["status"], registry=self.registry)
        self.queue_depth = Gauge("roadahead_queue_depth", "Batches queued or processing", registry=self.registry)
        self.processing = Histogram("roadahead_batch_processing_seconds", "Time to process one batch",
                                    buckets=(0.01, 0.05, 0.1, 0.25, 0.5, 1, 2, 5, 10, 30, 60),
                                    registry=self.registry)
        self.dispatch_failures = Counter("roadahead_dispatch_failures_total",
                                         "Batches stored whose dispatch to the broker failed (the sweep retries)",
                                         registry=self.registry)
        self.outcomes = Counter("roadahead_batch_outcomes_total", "Processing outcomes", ["outcome"],
                                registry=self.registry)

    def observe_outcome(self, out: Outcome) -> None:
        n = max(1, getattr(out, "batches", 1))
        self.outcomes.labels(out.status).inc(n)
        if out.status == "done":
            for _ in range(n):  # a run of n chunks: n batches of its mean time each
                self.processing.observe(out.seconds / n)

    def render(self, db: Database) -> bytes:
        with db.session() as s:
            counts = dict(s.execute(select(Batch.status, func.count()).group_by(Batch.status)).all())
        for status in ("queued", "processing", "done", "failed"):
            self.batches.labels(status).set(counts.get(status, 0))
        self.queue_depth.set(counts.get("queued", 0) + counts.get("processing", 0))
        return generate_latest(self.registry)


class MetricsMiddleware:
    """Request counts and latencies by route template, as plain ASGI.

    Not ``@app.middleware("http")`` (Starlette's BaseHTTPMiddleware): that one runs the app in a task
    of its own behind memory streams for the request and the response, a cost on every request (a
    large batch body passes through it chunk by chunk).
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        t0 = time.perf_counter()
        status = 500

        async def send_status(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, send_status)
        finally:
            route = scope.get("route")  # set by the router on this same scope
            path = getattr(route, "path", "unmatched")
            m = scope["app"].state.metrics
            m.requests.labels(scope["method"], path, str(status)).inc()
            m.latency.labels(scope["method"], path).observe(time.perf_counter() - t0)
