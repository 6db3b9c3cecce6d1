"""Road events pooled by the commit that stores them, or, while a backlog is worked off, by a later one.

A chunk's commit stores its detections and pass spans and then, in the same transaction, either pools the
events of their cells together with every cell queued before (:func:`pool_or_queue`), or, when other batches
are queued and due and the oldest queued cell is younger than ``event_pool_delay_s``, only queues its cells
(``event_pool_queue``): one of the commits to come pools them with its own. A car uploading as it drives finds
nothing else queued and its events are pooled as its batch is marked ``done``; a backlog (a fleet's depot
upload, a worker that was down) is pooled once every ``event_pool_delay_s``, or by the commit that works it
off, instead of once a commit. Pooling an atom key recomputes its events from everything stored in its ring
(``app.events.service.repool``), so pooling the union of many commits' cells once gives the events that
pooling after each of them would (the last pooling of a key reads the same rows either way).

When every batch is done, every event is pooled: the last commit finds nothing queued and pools the queue. On
SQLite a commit holds the database's write lock from before its check to its end. On PostgreSQL the event
pooling takes one advisory lock (:data:`POOL_LOCK_KEY`) exclusively, after the cell locks, and a commit that
only queues holds it shared from before its check to its end; so a pooling waits for every commit that
decided to leave its cells to a later one, and reads their rows. The queue rows are deleted, by id, in the
transaction that pools them. What a commit leaves queued with no commit to come (its successor waits for a
missing chunk, or failed) is pooled by the sweep (``app.worker.dispatch``) when no batch is queued and due, or
once the oldest row is ``event_pool_delay_s`` old. ``event_pool_delay_s = 0``: every commit pools, as before
the queue.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from datetime import datetime, timedelta

from sqlalchemy import delete, func, insert, or_, select, text
from sqlalchemy.orm import Session

from app.batches.locks import lock_for_pooling
from app.batches.models import Batch
from app.db import Database, utcnow
from app.events.models import EventPoolQueue
from app.events.service import repool
from app.settings import Settings

log = logging.getLogger("roadahead.events")

# the most queue rows one pooling takes (oldest first); more are left for the next pooling (the sweep's: it
# goes on until the queue is empty, in transactions of this many, at most POOL_ROUNDS_AT_MOST a sweep)
POOL_CELLS_AT_MOST = 2000
POOL_ROUNDS_AT_MOST = 10
#: The advisory lock of event pooling on PostgreSQL ("RAEVPOOL"): exclusive to pool, shared to queue.
POOL_LOCK_KEY = int.from_bytes(b"RAEVPOOL", "big") & 0x7FFF_FFFF_FFFF_FFFF

_Q = EventPoolQueue.__table__
_B = Batch.__table__


def enqueue(session: Session, cells: Iterable[str], now: datetime | None = None) -> None:
    """Queue ``cells`` for pooling, in ``session``'s transaction (the one that stored their rows)."""
    at = now or utcnow()
    rows = [{"cell": c, "queued_at": at} for c in sorted(set(cells))]
    if rows:
        session.execute(insert(_Q), rows)


def _batches_pending(session: Session, now: datetime) -> bool:
    """A batch queued and due: a commit to come, which will pool what is queued.

    Not one being processed: two runs that end together would each see the other still processing and both
    leave their cells queued; a run that ends pools what is queued, so the last commit of a backlog pools.
    """
    return session.execute(select(_B.c.batch_id).where(
        (_B.c.status == "queued") & or_(_B.c.next_attempt_at.is_(None), _B.c.next_attempt_at <= now)
    ).limit(1)).first() is not None


def _oldest_waited(session: Session, settings: Settings, now: datetime) -> bool:
    """Whether the oldest queued row is ``event_pool_delay_s`` old."""
    oldest: datetime | None = session.scalar(select(func.min(_Q.c.queued_at)))
    if oldest is None:
        return False
    if oldest.tzinfo is None:  # (SQLite gives naive UTC)
        oldest = oldest.replace(tzinfo=now.tzinfo)
    return now - oldest >= timedelta(seconds=settings.event_pool_delay_s)


def defer(session: Session, settings: Settings, now: datetime | None = None) -> bool:
    """Whether a commit leaves its cells queued: ``event_pool_delay_s`` > 0, a batch queued and due, and the
    oldest queued row younger than the delay."""
    now = now or utcnow()
    if settings.event_pool_delay_s <= 0 or not _batches_pending(session, now):
        return False
    return not _oldest_waited(session, settings, now)


def _lock(db: Database, session: Session, *, shared: bool) -> None:
    if not db.is_sqlite:  # (SQLite: the caller holds the write lock already)
        fn = "pg_advisory_xact_lock_shared" if shared else "pg_advisory_xact_lock"
        session.execute(text(f"SELECT {fn}(:k)"), {"k": POOL_LOCK_KEY})


def _pool_with_queue(db: Database, session: Session, settings: Settings, cells: set[str]) -> tuple[int, bool]:
    """Pool ``cells`` and the queued ones (at most :data:`POOL_CELLS_AT_MOST` rows), deleting those rows, under
    the pooling lock; (events written, whether rows were left queued)."""
    _lock(db, session, shared=False)
    rows = session.execute(select(_Q.c.id, _Q.c.cell).order_by(_Q.c.id).limit(POOL_CELLS_AT_MOST + 1)).all()
    left = len(rows) > POOL_CELLS_AT_MOST
    rows = rows[:POOL_CELLS_AT_MOST]
    todo = set(cells) | {r.cell for r in rows}
    n = repool(session, todo, settings.h3_resolution) if todo else 0
    ids = [r.id for r in rows]
    for i in range(0, len(ids), 500):
        session.execute(delete(_Q).where(_Q.c.id.in_(ids[i:i + 500])))
    return n, left


def pool_or_queue(db: Database, session: Session, settings: Settings, cells: set[str]) -> bool:
    """In a commit's transaction, after its rows are stored and its cells locked (``app.batches.locks``): pool
    ``cells`` with the queue, or queue them (:func:`defer`). True when rows are left queued for a pooling after
    the commit (more than one pooling takes, or, on PostgreSQL, the queue turned due while the shared lock was
    taken: see the module's docstring)."""
    now = utcnow()
    if defer(session, settings, now):
        _lock(db, session, shared=True)
        enqueue(session, cells, now)
        # PostgreSQL: checked again under the lock; due now, no commit to come may pool it: one after this does
        return not db.is_sqlite and not defer(session, settings, now)
    return _pool_with_queue(db, session, settings, cells)[1]


def pool_queued_events(db: Database, settings: Settings) -> int:
    """Pool what is queued, in transactions of its own (the sweep's, or after a commit that left rows), unless a
    commit would leave its cells queued now (:func:`defer`); returns the number of events written. At most
    :data:`POOL_ROUNDS_AT_MOST` transactions."""
    n = 0
    for _round in range(POOL_ROUNDS_AT_MOST):
        with db.session() as s:
            lock_for_pooling(db, s, set())  # SQLite: the write lock (PostgreSQL: no cell; _pool_with_queue's lock)
            if s.execute(select(_Q.c.id).limit(1)).first() is None or defer(s, settings):
                return n
            written, left = _pool_with_queue(db, s, settings, set())
            s.commit()
        n += written
        if not left:
            return n
    return n


def pool_queued_events_logged(db: Database, settings: Settings) -> int | None:
    """:func:`pool_queued_events`, a failure logged and not raised (its rows stay queued for the next try)."""
    try:
        return pool_queued_events(db, settings)
    except Exception:
        log.exception("pooling the queued road events failed; they stay queued")
        return None
