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

``celery`` is built on first access (PEP 562 module ``__getattr__``), so
importing this module without ``ROADAHEAD_BROKER_URL`` costs and breaks nothing.
"""

from __future__ import annotations

import os
import threading

from celery import Celery

from app.settings import Settings, get_settings

QUEUE = "roadahead"
TASK = "roadahead.process_batch"

_DB: dict = {}
_DB_LOCK = threading.Lock()
_APP: Celery | None = None
_APP_LOCK = threading.Lock()


def _database(url: str):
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
    if not settings.broker_url:
        raise RuntimeError("ROADAHEAD_BROKER_URL is not set: the Celery worker needs a broker "
                           "(redis://... or amqp://...)")
    app = Celery("roadahead", broker=settings.broker_url)
    app.conf.update(task_acks_late=True, task_reject_on_worker_lost=True, worker_prefetch_multiplier=1,
                    task_default_queue=queue_name(settings), broker_connection_retry_on_startup=True,
                    task_ignore_result=True)  # no result backend: the database is the source of truth

    @app.task(name=TASK, bind=True)
    def process_batch_task(self, batch_id: str) -> str:
        from app.batches.processing import process_batch

        out = process_batch(db=_database(settings.database_url), settings=settings, batch_id=batch_id)
        if out.next_batch_id:
            self.app.send_task(TASK, args=[out.next_batch_id])
        return out.status

    return app


def celery_from_env() -> Celery:
    """A Celery app from the ``ROADAHEAD_*`` environment (a new one each call)."""
    return make_celery(get_settings())


def __getattr__(name: str):
    # ``-A app.worker.celery_app`` looks up ``app`` then ``celery``; only ``celery`` is served
    if name == "celery":
        global _APP
        with _APP_LOCK:
            if _APP is None:
                _APP = celery_from_env()
            return _APP
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
