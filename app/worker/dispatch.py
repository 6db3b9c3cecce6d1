"""Getting batches worked on: embedded threads, or Celery; and the sweep that loses nothing.

The database is the source of truth; a dispatcher only carries "work on
batch X". The sweep re-dispatches batches left ``queued`` (a lost message,
a deferred chunk) or stuck ``processing`` (a worker died) every
``sweep_interval_s``.
"""

from __future__ import annotations

import logging
import threading
from concurrent.futures import ThreadPoolExecutor
from datetime import timedelta

from sqlalchemy import or_, select

from app.batches.models import Batch
from app.batches.processing import process_batch
from app.db import Database, utcnow
from app.settings import Settings

log = logging.getLogger("roadahead.worker")


class EmbeddedDispatcher:
    """Threads inside the API process (the embedded default)."""

    kind = "embedded"

    def __init__(self, db: Database, settings: Settings, metrics=None):
        self.db, self.settings, self.metrics = db, settings, metrics
        self.pool = ThreadPoolExecutor(max_workers=settings.worker_threads, thread_name_prefix="roadahead-worker")
        self._inflight: set[str] = set()
        self._lock = threading.Lock()

    def dispatch(self, batch_id: str) -> None:
        with self._lock:
            if batch_id in self._inflight:
                return
            self._inflight.add(batch_id)
        self.pool.submit(self._work, batch_id)

    def _work(self, batch_id: str) -> None:
        try:
            out = process_batch(db=self.db, settings=self.settings, batch_id=batch_id)
            if self.metrics is not None:
                self.metrics.observe_outcome(out)
        except Exception:  # noqa: BLE001 - a worker thread never dies of one batch
            log.exception("batch %s: worker error", batch_id)
            out = None
        finally:
            with self._lock:
                self._inflight.discard(batch_id)
        if out is not None and out.next_batch_id:
            self.dispatch(out.next_batch_id)

    def alive(self) -> bool:
        return not self.pool._shutdown  # noqa: SLF001

    def queue_depth(self) -> int:
        return len(self._inflight)

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


class CeleryDispatcher:
    """Celery on the broker (scaled)."""

    kind = "celery"

    def __init__(self, settings: Settings):
        from app.worker.celery_app import make_celery

        self.celery = make_celery(settings)

    def dispatch(self, batch_id: str) -> None:
        self.celery.send_task("roadahead.process_batch", args=[batch_id])

    def alive(self) -> bool:
        try:
            with self.celery.connection_for_write() as conn:
                conn.ensure_connection(max_retries=1, timeout=2)
            return True
        except Exception:  # noqa: BLE001 - readiness reports it
            return False

    def queue_depth(self) -> int:
        return 0

    def close(self) -> None:
        pass


def sweep_once(*, db: Database, settings: Settings, dispatcher) -> int:
    """Dispatch every batch left queued, or processing for longer than ``stuck_after_s``."""
    now = utcnow()
    with db.session() as s:
        ids = s.scalars(select(Batch.batch_id).where(or_(
            Batch.status == "queued",
            (Batch.status == "processing") & (Batch.claimed_at < now - timedelta(seconds=settings.stuck_after_s)),
        )).order_by(Batch.vehicle_id, Batch.trip_id, Batch.seq).limit(10000)).all()
    for bid in ids:
        dispatcher.dispatch(bid)
    return len(ids)


class Sweeper(threading.Thread):
    def __init__(self, *, db: Database, settings: Settings, dispatcher):
        super().__init__(name="roadahead-sweep", daemon=True)
        self.db, self.settings, self.dispatcher = db, settings, dispatcher
        self.stop_event = threading.Event()

    def run(self) -> None:
        while not self.stop_event.wait(self.settings.sweep_interval_s):
            try:
                sweep_once(db=self.db, settings=self.settings, dispatcher=self.dispatcher)
            except Exception:  # noqa: BLE001 - the sweep keeps going
                log.exception("sweep failed")

    def stop(self) -> None:
        self.stop_event.set()
