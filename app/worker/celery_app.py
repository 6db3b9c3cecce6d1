"""The Celery application of the scaled deployment (``roadahead worker``).

Late acknowledgement and rejection on a lost worker: a message is acked only
after the task returns, so a killed worker's batch is delivered again; the
task itself is idempotent (``app.batches.processing``).
"""

from __future__ import annotations

from celery import Celery

from app.settings import Settings, get_settings

_DB = {}


def make_celery(settings: Settings) -> Celery:
    app = Celery("roadahead", broker=settings.broker_url)
    app.conf.update(task_acks_late=True, task_reject_on_worker_lost=True, worker_prefetch_multiplier=1,
                    task_default_queue="roadahead", broker_connection_retry_on_startup=True,
                    task_ignore_result=True)

    @app.task(name="roadahead.process_batch", bind=True)
    def process_batch_task(self, batch_id: str) -> str:
        from app.batches.processing import process_batch
        from app.db import Database

        db = _DB.get(settings.database_url)
        if db is None:
            db = _DB[settings.database_url] = Database(settings.database_url)
        out = process_batch(db=db, settings=settings, batch_id=batch_id)
        if out.next_batch_id:
            self.app.send_task("roadahead.process_batch", args=[out.next_batch_id])
        return out.status

    return app


def celery_from_env() -> Celery:
    return make_celery(get_settings())
