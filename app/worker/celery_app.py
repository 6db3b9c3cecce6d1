"""The Celery application of the scaled deployment (``roadahead worker``).

Late acknowledgement and rejection on a lost worker: a message is acked only
after the task returns, so a killed worker's batch is delivered again; the
task itself is idempotent (``app.batches.processing``). Whatever the broker
loses, the API's sweep re-dispatches from the database (``app.worker.dispatch``).

A worker from the command line (the settings come from ``ROADAHEAD_*``)::

    python -m celery -A app.worker.celery_app:celery worker --concurrency=1 --loglevel=info

The default prefork pool works: the observer synthesis forks with ``os.fork``, which a
daemonic pool child may do (``multiprocessing`` refuses). It consumes the queue
``roadahead``, or ``ROADAHEAD_CELERY_QUEUE`` when set (deployments sharing one
broker keep apart); pass ``-Q`` only to override.

Workers sweep too (``app.worker.dispatch.sweep_once``, every ``sweep_interval_s``, from the
worker's main process): a deployment whose API is down or restarting still retries and recovers
its batches. On PostgreSQL one sweeper runs at a time (an advisory lock); on SQLite the embedded
API process is the only sweeper, and workers do not sweep.

``celery`` is built on first access (PEP 562 module ``__getattr__``), so
importing this module without ``ROADAHEAD_BROKER_URL`` costs and breaks nothing.
"""

from __future__ import annotations

import os
import threading
from typing import TYPE_CHECKING

from celery import Celery
from celery.signals import worker_ready, worker_shutdown

from app.processing_context import ProcessingContext
from app.settings import Settings, get_settings

if TYPE_CHECKING:
    from celery import Task
    from celery.worker.consumer import Consumer

    from app.db import Database
    from app.ops.metrics import Metrics
    from app.worker.dispatch import Sweeper

QUEUE = "roadahead"
TASK = "roadahead.process_batch"

_DB: dict[str, Database] = {}
_DB_LOCK = threading.Lock()
_APP: Celery | None = None
_APP_LOCK = threading.Lock()


def _database(url: str) -> Database:
    from app.db import Database

    with _DB_LOCK:
        db = _DB.get(url)
        if db is None:
            db = _DB[url] = Database(url)
        return db


def queue_name(settings: Settings) -> str:
    """The queue the API publishes to and a worker consumes by default (``ROADAHEAD_CELERY_QUEUE``)."""
    return getattr(settings, "celery_queue", None) or os.environ.get("ROADAHEAD_CELERY_QUEUE") or QUEUE


def make_celery(settings: Settings) -> Celery:
    """The Celery app; its task processes on a ProcessingContext of its own (one per worker process: a
    prefork child starts with a copy of this one, empty, as the parent processes nothing)."""
    if not settings.broker_url:
        raise RuntimeError("ROADAHEAD_BROKER_URL is not set: the Celery worker needs a broker "
                           "(redis://... or amqp://...)")
    app = Celery("roadahead", broker=settings.broker_url)
    app.conf.update(task_acks_late=True, task_reject_on_worker_lost=True, worker_prefetch_multiplier=1,
                    task_default_queue=queue_name(settings), broker_connection_retry_on_startup=True,
                    task_ignore_result=True)  # no result backend: the database is the source of truth
    context = ProcessingContext()

    @app.task(name=TASK, bind=True)  # type: ignore[untyped-decorator]  # celery ships no type information
    def process_batch_task(self: Task, batch_id: str) -> str:
        from app.batches.processing import process_batch

        out = process_batch(db=_database(settings.database_url), settings=settings, batch_id=batch_id,
                            context=context)
        if out.next_batch_id:
            self.app.send_task(TASK, args=[out.next_batch_id])
        if out.status == "retry" and out.retry_in_s is not None:  # the sweep would too, once due
            self.app.send_task(TASK, args=[batch_id], countdown=out.retry_in_s)
        return out.status

    return app


class _AppPublisher:
    """A dispatcher (``dispatch(batch_id, delay_s=...)``) that publishes on the worker's own Celery app."""

    def __init__(self, celery: Celery, metrics: Metrics | None = None) -> None:
        self.celery, self.metrics = celery, metrics

    def dispatch(self, batch_id: str, *, delay_s: float | None = None) -> None:
        from app.worker.dispatch import PUBLISH_RETRY, DispatchFailed

        try:
            self.celery.send_task(TASK, args=[batch_id], countdown=delay_s or None, retry=True,
                                  retry_policy=PUBLISH_RETRY)
        except Exception as exc:  # the transport's errors: the next sweep tries again
            raise DispatchFailed(f"publishing batch {batch_id} failed: {type(exc).__name__}: {exc}") from exc


_SWEEPER: list[Sweeper] = []


@worker_ready.connect  # type: ignore[untyped-decorator]  # celery ships no type information
def _start_sweeper(sender: Consumer | None = None, **_kwargs: object) -> None:
    """In the worker's main process: sweep on PostgreSQL (one sweeper at a time, ``sweep_once``'s lock)."""
    from app.db import Database
    from app.worker.dispatch import Sweeper

    settings = get_settings()
    if settings.database_url.startswith("sqlite") or _SWEEPER:
        return
    app = getattr(sender, "app", None) or celery_from_env()
    # its own Database, not _database(): pool children forked later must not share its connections
    sweeper = Sweeper(db=Database(settings.database_url), settings=settings, dispatcher=_AppPublisher(app))
    sweeper.start()
    _SWEEPER.append(sweeper)


@worker_shutdown.connect  # type: ignore[untyped-decorator]  # celery ships no type information
def _stop_sweeper(**_kwargs: object) -> None:
    while _SWEEPER:
        _SWEEPER.pop().stop()


def celery_from_env() -> Celery:
    """A Celery app from the ``ROADAHEAD_*`` environment (a new one each call)."""
    return make_celery(get_settings())


def __getattr__(name: str) -> Celery:
    # ``-A app.worker.celery_app`` looks up ``app`` then ``celery``; only ``celery`` is served
    if name == "celery":
        global _APP
        with _APP_LOCK:
            if _APP is None:
                _APP = celery_from_env()
            return _APP
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
