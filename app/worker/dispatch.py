"""Getting batches worked on: embedded threads, or Celery; and the sweep that loses nothing.

The database is the source of truth; a dispatcher only carries "work on
batch X". The sweep re-dispatches batches left ``queued`` (a lost message,
a deferred chunk) or stuck ``processing`` (a worker died) every
``sweep_interval_s``.

Dispatch delay. A received batch (and the next chunk a run leaves queued) is
worked on ``dispatch_delay_s`` after it is dispatched, not at once: a car
uploading a backlog (after a tunnel, or on the depot's Wi-Fi) sends its chunks
back to back, and the ones that arrive meanwhile are claimed with it and
processed as one run (``app.batches.processing``), at less cost a chunk than
processing them one by one (``benchmarks/bench_ingest.py``). A car
uploading as it drives (one chunk every 10 s) only sees its chunk pooled that
much later. The sweep dispatches at once.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from datetime import timedelta
from typing import TYPE_CHECKING, Any, Protocol

from sqlalchemy import Connection, or_, select, text

from app.batches.event_queue import pool_queued_events_logged
from app.batches.models import Batch
from app.batches.processing import process_batch, take_over_lost
from app.batches.trip_close import close_idle_trips
from app.db import Database, utcnow
from app.processing_context import ProcessingContext
from app.settings import Settings
from app.worker.processes import WorkerLost, WorkerProcesses

if TYPE_CHECKING:
    from app.ops.metrics import Metrics

    class Dispatcher(Protocol):
        """What the sweep dispatches with (this module's dispatchers, the Celery worker's publisher)."""

        def dispatch(self, batch_id: str, *, delay_s: float | None = None) -> None: ...

log = logging.getLogger("roadahead.worker")


class _Later(threading.Thread):
    """Calls ``submit(item)`` for each item at its due time: one thread and a heap (not a timer a batch)."""

    def __init__(self, submit: Callable[[str], None], clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__(name="roadahead-dispatch-delay", daemon=True)
        self.submit, self.clock = submit, clock
        self._heap: list[tuple[float, int, str]] = []
        self._order = itertools.count()
        self._cond = threading.Condition()
        self._stopped = False

    def add(self, due: float, item: str) -> None:
        with self._cond:
            entry = (due, next(self._order), item)
            heapq.heappush(self._heap, entry)
            if self._heap[0] is entry:  # due before everything waiting: wake the thread to wait less
                self._cond.notify()  # (with one delay for all, only when the heap was empty: no wake a batch)

    def run(self) -> None:
        while True:
            with self._cond:
                while not self._stopped and (not self._heap or self._heap[0][0] > self.clock()):
                    self._cond.wait(None if not self._heap else self._heap[0][0] - self.clock())
                if self._stopped:
                    return
                _due, _n, item = heapq.heappop(self._heap)
            try:
                self.submit(item)
            except RuntimeError:  # the pool was shut down: the sweep of the next start finds the batch queued
                return

    def poke(self) -> None:
        """Look at the clock again now (a test's clock that was moved on)."""
        with self._cond:
            self._cond.notify()

    def stop(self) -> None:
        with self._cond:
            self._stopped = True
            self._cond.notify()


class EmbeddedDispatcher:
    """The embedded default: ``worker_threads`` threads of the API process, each working on one batch at a
    time, in a child process of its own (``embedded_worker="process"``: ``app.worker.processes``) or in the
    thread itself (``"thread"``).

    ``context``: the caches the threads share between batches (``app.processing_context``; the app makes
    one); None: ``process_batch``'s process-wide default. Each child process has its own.
    """

    kind = "embedded"

    def __init__(self, db: Database, settings: Settings, metrics: Metrics | None = None, *,
                 clock: Callable[[], float] = time.monotonic, context: ProcessingContext | None = None) -> None:
        self.db, self.settings, self.metrics = db, settings, metrics
        self.context = context
        # without one, process_batch is called with (db, settings, batch_id) only: its default context
        self._process_kwargs: dict[str, Any] = {} if context is None else {"context": context}
        self.processes = (WorkerProcesses(settings, settings.worker_threads, db)
                          if settings.embedded_worker == "process" else None)
        self.clock = clock  # seconds, monotonic; the dispatch delay is measured on it
        self.pool = ThreadPoolExecutor(max_workers=settings.worker_threads, thread_name_prefix="roadahead-worker")
        self._keys: dict[str, str] = {}  # batch id -> its trip, while in flight (the home child of the trip)
        self._inflight: set[str] = set()
        self._delayed: set[str] = set()  # dispatched with a delay, not submitted yet
        self._lock = threading.Lock()
        self._later: _Later | None = None

    def dispatch(self, batch_id: str, *, delay_s: float | None = None, key: str | None = None) -> None:
        """Work on ``batch_id`` after ``delay_s`` (default ``dispatch_delay_s``; see the module's docstring).

        ``key``: the batch's trip (``vehicle/trip``), when the caller knows it: the trip's batches then go to
        one child process.
        """
        delay = self.settings.dispatch_delay_s if delay_s is None else delay_s
        later = None
        with self._lock:
            if batch_id in self._inflight:
                return
            self._inflight.add(batch_id)
            if key is not None:
                self._keys[batch_id] = key
            if delay > 0:
                self._delayed.add(batch_id)
                if self._later is None:
                    self._later = _Later(self._due, self.clock)
                    self._later.start()
                later = self._later
        if later is not None:  # (delay > 0)
            later.add(self.clock() + delay, batch_id)
        else:
            self.pool.submit(self._work, batch_id)

    def _due(self, batch_id: str) -> None:
        with self._lock:
            if batch_id not in self._delayed:  # a run took it meanwhile (see _work): nothing to claim
                return
            self._delayed.discard(batch_id)
        self.pool.submit(self._work, batch_id)

    def _work(self, batch_id: str) -> None:
        key = self._keys.get(batch_id)
        retries: dict[str, float] = {}
        try:
            if self.processes is not None:
                out = self.processes.run(batch_id, key)
            else:
                out = process_batch(db=self.db, settings=self.settings, batch_id=batch_id, **self._process_kwargs)
            if self.metrics is not None:
                self.metrics.observe_outcome(out)
        except WorkerLost as exc:
            log.error("batch %s: %s", batch_id, exc)
            out, retries = None, self._take_over(exc)
            retries.setdefault(batch_id, 0.0)  # not claimed yet when the child died (or done): claimed now, if due
        except Exception:  # a worker thread never dies of one batch
            log.exception("batch %s: worker error", batch_id)
            out = None
        finally:
            with self._lock:
                self._inflight.discard(batch_id)
                self._keys.pop(batch_id, None)
                # the run's other chunks, still waiting out their own delay: done, so not claimed again
                for bid in (out.covered if out is not None else ()):
                    if bid in self._delayed:
                        self._delayed.discard(bid)
                        self._inflight.discard(bid)
        if out is not None and out.next_batch_id:
            self.dispatch(out.next_batch_id, key=key)  # the run's next chunk: the same trip
        if out is not None and out.status == "retry" and out.retry_in_s is not None:
            retries[batch_id] = out.retry_in_s
        for bid, delay in retries.items():
            self.dispatch(bid, delay_s=delay)  # the sweep would too, once due

    def _take_over(self, lost: WorkerLost) -> dict[str, float]:
        """The dead child's claims queued again now, not after ``stuck_after_s``: ``{batch_id: retry delay}``."""
        if lost.worker is None:  # not to be told from the other children's: the sweep takes them over later
            log.warning("the lost child's claims are taken over after %.0f s", self.settings.stuck_after_s)
            return {}
        try:
            outs = take_over_lost(self.db, self.settings, lost.worker)
        except Exception:  # the sweep takes them over after stuck_after_s
            log.exception("taking over the claims of %s failed", lost.worker)
            return {}
        if self.metrics is not None:
            for out in outs.values():
                self.metrics.observe_outcome(out)
        return {bid: out.retry_in_s for bid, out in outs.items()
                if out.status == "retry" and out.retry_in_s is not None}

    def alive(self) -> bool:
        return not self.pool._shutdown

    def queue_depth(self) -> int:
        return len(self._inflight)

    def close(self) -> None:
        if self._later is not None:
            self._later.stop()
        self.pool.shutdown(wait=True, cancel_futures=True)
        if self.processes is not None:
            self.processes.close()


class DispatchFailed(RuntimeError):
    """The broker did not take the task (the batch stays queued in the database for the sweep)."""


#: kombu's publish retry policy: one retry after 0.2 s, so an unreachable broker costs a request ~0.2 s, not ~1 s.
PUBLISH_RETRY = {"max_retries": 1, "interval_start": 0.2, "interval_step": 0.2, "interval_max": 0.2}


class CeleryDispatcher:
    """Celery on the broker (scaled)."""

    kind = "celery"

    def __init__(self, settings: Settings, metrics: Metrics | None = None) -> None:
        from app.worker.celery_app import make_celery

        self.settings, self.metrics = settings, metrics
        self.celery = make_celery(settings)

    def dispatch(self, batch_id: str, *, delay_s: float | None = None, key: str | None = None) -> None:
        """Publish the task, due ``delay_s`` from now (default ``dispatch_delay_s``: Celery's countdown).

        ``key`` (the batch's trip) is not used: the broker hands tasks to whichever worker is free.

        Raises :class:`DispatchFailed` when the broker cannot be reached (after one quick retry: the
        batch is stored, and the sweep dispatches it later).
        """
        delay = self.settings.dispatch_delay_s if delay_s is None else delay_s
        try:
            self.celery.send_task("roadahead.process_batch", args=[batch_id], countdown=delay if delay > 0 else None,
                                  retry=True, retry_policy=PUBLISH_RETRY)
        except Exception as exc:  # kombu's and the transport's errors alike
            raise DispatchFailed(f"publishing batch {batch_id} failed: {type(exc).__name__}: {exc}") from exc

    def alive(self) -> bool:
        try:
            with self.celery.connection_for_write() as conn:
                conn.ensure_connection(max_retries=1, timeout=2)
            return True
        except Exception:  # readiness reports it
            return False

    def queue_depth(self) -> int:
        return 0

    def close(self) -> None:
        pass


#: The advisory lock key of the sweep on PostgreSQL (one sweeper at a time per database): "RASWEEP1".
SWEEP_LOCK_KEY = int.from_bytes(b"RASWEEP1", "big") & 0x7FFF_FFFF_FFFF_FFFF


class SweepLeadership:
    """PostgreSQL: this process is the deployment's sweeper while it holds the session advisory lock
    ``SWEEP_LOCK_KEY`` on a connection of its own (``pg_try_advisory_lock``); if that connection
    breaks, the lock goes with it and another process's next try takes over."""

    def __init__(self, db: Database) -> None:
        self.db = db
        self._conn: Connection | None = None

    def held(self) -> bool:
        if self._conn is not None:
            try:
                self._conn.exec_driver_sql("SELECT 1")
                self._conn.rollback()
                return True
            except Exception:  # the lock went with the connection
                log.warning("sweep: the sweeper's connection broke; trying for the lock again")
                self.release()
        conn = self.db.engine.connect()
        try:
            got = conn.execute(text("SELECT pg_try_advisory_lock(:k)"), {"k": SWEEP_LOCK_KEY}).scalar()
            conn.commit()
        except Exception:
            conn.invalidate()
            conn.close()
            raise
        if got:
            self._conn = conn
            return True
        conn.close()
        return False

    def release(self) -> None:
        conn, self._conn = self._conn, None
        if conn is not None:
            conn.invalidate()  # closed, not returned to the pool: a pooled connection must not keep the lock
            conn.close()


def sweep_once(*, db: Database, settings: Settings, dispatcher: Dispatcher,
               leadership: SweepLeadership | None = None, context: ProcessingContext | None = None) -> int | None:
    """Dispatch every batch queued and due, or processing for longer than ``stuck_after_s``; then close the
    trips idle for ``trip_close_s`` (``app.batches.trip_close``, with ``context``'s caches; None: a new one);
    then pool the road events queued, when due (``app.batches.event_queue``).

    On PostgreSQL only one process sweeps at a time: the holder of ``leadership`` (the sweeper
    thread's), else whoever takes the advisory lock for this one sweep; None when another process
    holds it. A batch whose dispatch fails stays queued for the next sweep.
    """
    kw: dict[str, Any] = {"db": db, "settings": settings, "dispatcher": dispatcher, "context": context}
    if db.is_sqlite:
        return _sweep(**kw)
    if leadership is not None:
        return _sweep(**kw) if leadership.held() else None
    with db.engine.connect() as conn:
        if not conn.execute(text("SELECT pg_try_advisory_lock(:k)"), {"k": SWEEP_LOCK_KEY}).scalar():
            return None
        try:
            return _sweep(**kw)
        finally:
            conn.execute(text("SELECT pg_advisory_unlock(:k)"), {"k": SWEEP_LOCK_KEY})
            conn.commit()


def _sweep(*, db: Database, settings: Settings, dispatcher: Dispatcher, context: ProcessingContext | None) -> int:
    n = _sweep_batches(db=db, settings=settings, dispatcher=dispatcher)
    close_idle_trips(db=db, settings=settings, context=context)
    pool_queued_events_logged(db, settings)  # cells left queued with no commit to come (app.batches.event_queue)
    return n


def _sweep_batches(*, db: Database, settings: Settings, dispatcher: Dispatcher) -> int:
    now = utcnow()
    with db.session() as s:
        ids = s.scalars(select(Batch.batch_id).where(or_(
            (Batch.status == "queued") & or_(Batch.next_attempt_at.is_(None), Batch.next_attempt_at <= now),
            (Batch.status == "processing") & (Batch.claimed_at < now - timedelta(seconds=settings.stuck_after_s)),
        )).order_by(Batch.vehicle_id, Batch.trip_id, Batch.seq).limit(10000)).all()
    for i, bid in enumerate(ids):
        try:
            dispatcher.dispatch(bid, delay_s=0.0)
        except DispatchFailed as exc:  # the broker is down: the rest wait for the next sweep too
            log.warning("sweep: %s; %d batch(es) left for the next sweep", exc, len(ids) - i)
            if (metrics := getattr(dispatcher, "metrics", None)) is not None:  # (not every dispatcher counts)
                metrics.dispatch_failures.inc()
            return i
    return len(ids)


SWEEPER_THREAD_NAME = "roadahead-sweep"


class Sweeper(threading.Thread):
    """:func:`sweep_once` every ``sweep_interval_s``; ``context``: the caches of the trips it closes (its own)."""

    def __init__(self, *, db: Database, settings: Settings, dispatcher: Dispatcher) -> None:
        super().__init__(name=SWEEPER_THREAD_NAME, daemon=True)
        self.db, self.settings, self.dispatcher = db, settings, dispatcher
        self.context = ProcessingContext()
        self.stop_event = threading.Event()

    def run(self) -> None:
        leadership = None if self.db.is_sqlite else SweepLeadership(self.db)
        try:
            while not self.stop_event.wait(self.settings.sweep_interval_s):
                try:
                    sweep_once(db=self.db, settings=self.settings, dispatcher=self.dispatcher, leadership=leadership,
                               context=self.context)
                except Exception:  # the sweep keeps going
                    log.exception("sweep failed")
        finally:
            if leadership is not None:
                leadership.release()

    def stop(self) -> None:
        self.stop_event.set()
