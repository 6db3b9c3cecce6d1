"""The embedded worker's child processes: each batch processed outside the API process.

Why: processing holds the GIL for much of its time (the estimator's Python, the pooling, SQLAlchemy), and
in a thread of the API process it slows the accepting of other cars' batches (``benchmarks/README.md``,
"The embedded worker in processes of its own"). In a child process it shares only the CPU.

* ``worker_threads`` children, started on the first batch (a server that is never sent one starts none), by
  *spawn*: the API process has threads and open SQLite connections, which a fork would copy half-made.
* Each child has its own :class:`~app.db.Database` and :class:`~app.processing_context.ProcessingContext`
  and works on one batch at a time. A trip's batches go to the child that worked on its last one (that
  child holds the trip's processors, ``ProcessorMemo``); a trip not seen yet, to the least busy child.
* Read-your-writes: a child counts its commits that touch the road-ahead tables on its own counter in
  shared memory, which the API process's ``Database.write_seq`` sums; its read model sees them as its own.
* A child that dies (killed, out of memory, a fault in a compiled kernel) is replaced by a new one for the
  next batch. Its claims are taken over at once (``take_over_lost``: a transient failure, retried after the
  backoff, as the sweep does for a claim held longer than ``stuck_after_s``), unless ``worker_name`` is set:
  then every child claims under that one name, and the sweep takes them over after ``stuck_after_s``.
* The children ignore SIGINT (Ctrl-C reaches the whole process group): the API process shuts them down
  when it stops, after the batch each one is working on. A child whose API process was killed exits within
  ``PARENT_CHECK_S`` (its batch, uncommitted, is rolled back and taken over later): it would otherwise wait
  for work forever, holding its memory.
"""

from __future__ import annotations

import ctypes
import logging
import multiprocessing
import os
import signal
import threading
import time
from collections import OrderedDict
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import TYPE_CHECKING

from app.batches.processing import worker_name
from app.settings import Settings

if TYPE_CHECKING:
    from app.batches.processing import Outcome
    from app.db import Database, SharedCounters
    from app.processing_context import ProcessingContext

log = logging.getLogger("roadahead.worker")

#: the trips whose child is remembered (the least recently dispatched forgotten first)
HOMES_KEPT = 4096
#: how often a child looks whether its API process is still there [s]
PARENT_CHECK_S = 1.0


class WorkerLost(RuntimeError):
    """The child process died while it worked on the batch. ``worker``: the name its claims were made under
    (``claimed_by``), or None when it cannot be told from the other children's (``worker_name`` set)."""

    def __init__(self, message: str, worker: str | None) -> None:
        super().__init__(message)
        self.worker = worker


# In a child: its database and caches, made once by _child_start.
_child: tuple[Database, Settings, ProcessingContext] | None = None


def _exit_when_orphaned(parent_pid: int) -> None:
    while True:
        time.sleep(PARENT_CHECK_S)
        if os.getppid() != parent_pid:  # reparented: the API process is gone, nobody collects the result
            os._exit(1)


def _child_start(settings: Settings, shared_seqs: SharedCounters, slot: int) -> None:
    global _child
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_when_orphaned, args=(os.getppid(),), name="roadahead-orphan-check",
                     daemon=True).start()
    from app.db import Database
    from app.processing_context import ProcessingContext

    _child = (Database(settings.database_url, shared_seqs=shared_seqs, shared_slot=slot), settings,
              ProcessingContext())


def _child_process(batch_id: str) -> Outcome:
    from app.batches.processing import process_batch

    assert _child is not None, "the pool's initializer makes the child's state"
    db, settings, context = _child
    return process_batch(db=db, settings=settings, batch_id=batch_id, context=context)


class WorkerProcesses:
    """``n`` child processes, one batch at a time each; :meth:`run` blocks its caller (a dispatcher thread)."""

    def __init__(self, settings: Settings, n: int, db: Database) -> None:
        self.settings, self.n = settings, n
        self._mp = multiprocessing.get_context("spawn")
        # one counter a child (a replacement goes on with its predecessor's); a RawArray: one writer each, no lock
        self.shared_seqs: SharedCounters = self._mp.RawArray(ctypes.c_longlong, n)
        db.shared_seqs = self.shared_seqs  # the API process's read model sees the children's commits
        self._pools: list[ProcessPoolExecutor | None] = [None] * n
        self._busy = [0] * n
        self._homes: OrderedDict[str, int] = OrderedDict()
        self._lock = threading.Lock()
        self._closed = False
        self.replaced = 0  # children that died and were replaced

    def _pick(self, key: str | None) -> int:
        with self._lock:
            home = self._homes.get(key) if key is not None else None
            if home is None:
                home = min(range(self.n), key=self._busy.__getitem__)
            if key is not None:
                self._homes[key] = home
                self._homes.move_to_end(key)
                while len(self._homes) > HOMES_KEPT:
                    self._homes.popitem(last=False)
            self._busy[home] += 1
            return home

    def _pool(self, i: int) -> ProcessPoolExecutor:
        with self._lock:
            if self._closed:
                raise RuntimeError("the worker processes are shut down")
            pool = self._pools[i]
            if pool is None:
                pool = self._pools[i] = ProcessPoolExecutor(
                    max_workers=1, mp_context=self._mp, initializer=_child_start,
                    initargs=(self.settings, self.shared_seqs, i))
            return pool

    def run(self, batch_id: str, key: str | None = None) -> Outcome:
        """``process_batch`` on ``batch_id`` in a child (``key``: the batch's trip, for its home child)."""
        i = self._pick(key)
        pool = None
        pids: list[int] = []
        try:
            pool = self._pool(i)
            try:
                future = pool.submit(_child_process, batch_id)
            except BrokenProcessPool:  # the child died idle: the batch never reached it, so a new one takes it
                self._replace(i, pool)
                pool = self._pool(i)
                future = pool.submit(_child_process, batch_id)
            pids = list(getattr(pool, "_processes", None) or {})  # (submit has started the child)
            return future.result()
        except BrokenProcessPool as exc:
            if pool is not None:
                self._replace(i, pool)
            # the name the child claimed under, unless every child shares ROADAHEAD_WORKER_NAME
            worker = worker_name(self.settings, pids[0]) if len(pids) == 1 and not self.settings.worker_name else None
            raise WorkerLost(f"the worker process died while it worked on batch {batch_id}", worker) from exc
        finally:
            with self._lock:
                self._busy[i] -= 1

    def _replace(self, i: int, broken: ProcessPoolExecutor) -> None:
        """Child ``i``'s pool ``broken`` (its process died) dropped; the next batch starts a new one."""
        with self._lock:
            if self._pools[i] is broken:  # (not replaced already by another batch that was waiting on it)
                self._pools[i] = None
                self.replaced += 1
        broken.shutdown(wait=False, cancel_futures=True)

    def pids(self) -> list[int]:
        """The live children's process ids."""
        with self._lock:
            pools = [p for p in self._pools if p is not None]
        return [pid for p in pools for pid in getattr(p, "_processes", {})]

    def close(self) -> None:
        """Stop the children, after the batch each one is working on."""
        with self._lock:
            self._closed = True
            pools, self._pools = self._pools, [None] * self.n
        for pool in pools:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
