"""Processing one batch: claim it, run the estimator with the trip's carried state, pool, mark done.

Idempotent and safe to run twice or concurrently (a task takes a batch id
and re-fetches): a batch is *claimed* by an atomic update (queued and due, to
``processing`` with a fresh claim token); the pooling, the trip state and
``done`` are written in one transaction that only commits while the claim is
still ours, so a batch processed twice is counted once. Its road events are
stored in that transaction and pooled there, or, while a backlog is worked
off, queued for a later commit (``app.batches.event_queue``).

Failures (``app.batches.retry``): a transient one (``app.db.transient_cause``:
a timeout, a lost connection, a storage fault, or a claim held longer than
``stuck_after_s``, its worker lost) puts the batch back in the queue with
``next_attempt_at`` (exponential backoff with jitter), until ``max_attempts``;
any other ends it ``failed`` at once. ``attempts`` counts the claims that went
on to process a batch: a deferred chunk's claim is given back uncounted.

Order within a trip: chunk ``seq`` continues the estimator state left by
``seq - 1``. A chunk whose predecessor has not arrived waits (it stays
queued; the sweep retries it) up to ``chunk_wait_s`` after it was received,
then is processed on a fresh state; a chunk that arrives after its
successors were processed (late) is processed on a fresh state too.

Runs: when a chunk goes on and its successors are already queued (a car
uploading a backlog, a burst after a tunnel), up to ``RUN_MAX_CHUNKS``
consecutive chunks of the trip are claimed together and processed as one
run: the estimator state stays in memory between them (not stored), their
windows are computed together at the end (``TripProcessor.feed`` with
``defer_windows``), the atoms of their cells are read once, and the pooling,
the trip state and every chunk's ``done`` are one transaction. The rows
written are those of the chunks processed one by one
(``tests/e2e/test_processing_runs.py`` compares them); a chunk whose compute
fails ends the run there: the ones before it are committed, it is failed,
the ones after it are queued again. The dispatcher waits
``dispatch_delay_s`` before it works on a received batch, so that runs form
(``app.worker.dispatch``).

Between chunks a worker keeps the trip's processors in memory, checked against
the stored state's version, so a trip it goes on with is not read back from its
stored record (``app.batches.trip_state``); that memory, the decoded vehicle
models and the observer designs are the caller's :class:`~app.processing_context.ProcessingContext`
(``context=``; the process's default when none is given).

What a chunk's compute leaves for the commit is a :class:`ChunkResult` (one
:class:`CornerResult` a corner); pooling returns what each batch contributed
to which atom, and the commit writes those rows (``batch_segments``) with
the rest.
"""

from __future__ import annotations

import logging
import os
import socket
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, replace
from datetime import UTC, datetime, timedelta
from typing import TYPE_CHECKING, Any, cast

import h3
import numpy as np
from sqlalchemy import ColumnElement, CursorResult, Row, Select, Update, bindparam, insert, or_, select, update
from sqlalchemy.exc import IntegrityError, OperationalError
from sqlalchemy.orm import Session

from app.batches.event_queue import pool_or_queue, pool_queued_events_logged
from app.batches.locks import lock_for_pooling
from app.batches.models import Batch, BatchBody, TripState
from app.batches.retry import gave_up_message, retry_delay_s
from app.batches.service import load_parsed, record_contributions
from app.contract.constants import CORNERS
from app.db import Database, storage_fault, transient_cause, utcnow
from app.events.service import CornerEvents, DetectionRecord, EventWrites, detections_of
from app.inputs import INT32_MAX
from app.processing_context import ProcessingContext, VehicleModelMemo, default_context
from app.segments.service import PoolContext, pass_time, pool_windows, pooling_time
from app.settings import Settings
from app.vehicles.models import Vehicle, VehicleModelRow

if TYPE_CHECKING:  # the estimator (numpy, its kernels) is imported by the first batch, not at the server's start
    from estimator.chain import RoadChain
    from estimator.trip import TripProcessor
    from estimator.vehicle import QuarterCar, VehicleModel
    from estimator.windows import Window

    #: A row of ``_LOAD`` and ``_LOAD_MANY``: a batch to compute (its body as stored).
    #: (batch_id, vehicle_id, trip_id, seq, body, start_time, received_at, attempts)
    LoadedBatch = Row[str, str, str, int, bytes, datetime, datetime, int]
    #: A row of ``_STATES``: a corner's trip state without the state itself. (corner, next_seq, version)
    StateRow = Row[str, int, int]

log = logging.getLogger("roadahead.worker")

#: The axle of each corner: F* front, R* rear.
AXLE_OF_CORNER: dict[str, str] = {c: "front" if c.startswith("F") else "rear" for c in CORNERS}


@dataclass(frozen=True)
class Outcome:
    status: str  # done | failed | retry (queued again after a transient failure) | deferred | skipped
    detail: str = ""
    next_batch_id: str | None = None
    seconds: float = 0.0
    samples: int = 0
    batches: int = 1  # chunks this outcome covers (a run: more than one)
    covered: tuple[str, ...] = ()  # the batch ids this run marked done (the first one's included)
    retry_in_s: float | None = None  # retry: not claimed again before this many seconds


#: The most consecutive queued chunks of one trip processed as one run (one claim, one transaction).
RUN_MAX_CHUNKS = 16


@dataclass(frozen=True)
class CornerResult:
    """One corner of one chunk as the estimator left it for the commit."""

    windows: tuple[Window, ...]  # completed by this chunk (a run's: filled in by _flush_windows)
    trip_time_before_s: float  # the trip's time on ``processor`` before this chunk [s]
    first_window: int  # the window indices this chunk completed on ``processor``: [first_window, end_window)
    end_window: int
    processor: TripProcessor
    detections: tuple[DetectionRecord, ...] = ()  # road events this chunk completed (app.events)


@dataclass(frozen=True)
class ChunkResult:
    """One chunk (batch) of a run, computed: what the commit pools, and where its windows lie in time."""

    batch_id: str
    vehicle_id: str
    trip_id: str
    seq: int
    start_time: datetime  # the chunk's first sample, aware (UTC)
    corners: dict[str, CornerResult]
    samples: int  # samples of the chunk, all its corners together


@dataclass(frozen=True)
class OrderDecision:
    """How a chunk goes on (:func:`_order_decision`), and the trip's states read for it."""

    action: str  # continue (from the stored state) | fresh (on a fresh state) | wait
    states: dict[str, StateRow]  # corner -> the trip state's (corner, next_seq, version) row


@dataclass(frozen=True)
class Committed:
    """What :func:`_commit` did: the outcome, and the trip state version stored for each corner it replaced."""

    outcome: Outcome
    state_versions: dict[str, int]
    pool_after: bool = False  # road-event cells left queued for a pooling after the commit (app.batches.event_queue)


# The statements run for every batch, built once (Core, on the tables: no ORM statement to build per call).
_B, _TS = Batch.__table__, TripState.__table__
# a queued batch whose retry time (if any) has come; a stuck claim is taken over by _take_over_stuck
_CLAIM = (update(_B).where(_B.c.batch_id == bindparam("b_id"), _B.c.status == "queued",
                           or_(_B.c.next_attempt_at.is_(None), _B.c.next_attempt_at <= bindparam("b_now")))
          .values(status="processing", claimed_at=bindparam("b_now"), claim_token=bindparam("b_token"),
                  claimed_by=bindparam("b_by"), attempts=_B.c.attempts + 1))
_BB = BatchBody.__table__
_LOAD = (select(_B.c.batch_id, _B.c.vehicle_id, _B.c.trip_id, _B.c.seq, _BB.c.body, _B.c.start_time,
                _B.c.received_at, _B.c.attempts)
         .join(_BB, _BB.c.batch_id == _B.c.batch_id).where(_B.c.batch_id == bindparam("b_id")))
_STATES = select(_TS.c.corner, _TS.c.next_seq, _TS.c.version).where(_TS.c.vehicle_id == bindparam("b_vid"),
                                                                    _TS.c.trip_id == bindparam("b_tid"))
_STATE_BLOB = select(_TS.c.state).where(_TS.c.vehicle_id == bindparam("b_vid"), _TS.c.trip_id == bindparam("b_tid"),
                                        _TS.c.corner == bindparam("b_corner"))
_PREV_STATUS = select(_B.c.status).where(_B.c.vehicle_id == bindparam("b_vid"), _B.c.trip_id == bindparam("b_tid"),
                                         _B.c.seq == bindparam("b_seq")).limit(1)
_DONE = (update(_B).where(_B.c.batch_id.in_(bindparam("b_ids", expanding=True)),
                          _B.c.claim_token == bindparam("b_token"), _B.c.status == "processing")
         .values(status="done", error=None, next_attempt_at=None, processed_at=bindparam("b_now"), claim_token=None,
                 processing_seconds=bindparam("b_seconds")))
_STATES_FOR_UPDATE = select(_TS.c.corner, _TS.c.next_seq, _TS.c.last_segment_id, _TS.c.version).where(
    _TS.c.vehicle_id == bindparam("b_vid"), _TS.c.trip_id == bindparam("b_tid")).with_for_update()
_TS_KEY = (_TS.c.vehicle_id == bindparam("k_vid"), _TS.c.trip_id == bindparam("k_tid"),
           _TS.c.corner == bindparam("k_corner"))
_TS_INSERT = insert(_TS).values(vehicle_id=bindparam("k_vid"), trip_id=bindparam("k_tid"), corner=bindparam("k_corner"),
                                state=bindparam("k_state"), next_seq=bindparam("k_next"),
                                last_segment_id=bindparam("k_last"), version=bindparam("k_version"),
                                updated_at=bindparam("k_at"))
_TS_UPDATE = update(_TS).where(*_TS_KEY).values(state=bindparam("k_state"), next_seq=bindparam("k_next"),
                                                last_segment_id=bindparam("k_last"), version=bindparam("k_version"),
                                                updated_at=bindparam("k_at"))
_TS_TOUCH = update(_TS).where(*_TS_KEY).values(version=bindparam("k_version"), updated_at=bindparam("k_at"))
_NEXT = select(_B.c.batch_id).where(_B.c.vehicle_id == bindparam("b_vid"), _B.c.trip_id == bindparam("b_tid"),
                                    _B.c.seq == bindparam("b_seq"), _B.c.status == "queued").limit(1)
_SUCCESSORS = select(_B.c.seq, _B.c.batch_id).where(
    _B.c.vehicle_id == bindparam("b_vid"), _B.c.trip_id == bindparam("b_tid"), _B.c.status == "queued",
    _B.c.seq > bindparam("b_lo"), _B.c.seq <= bindparam("b_hi")).order_by(_B.c.seq, _B.c.batch_id)
_CLAIM_MANY = (update(_B).where(_B.c.batch_id.in_(bindparam("b_ids", expanding=True)), _B.c.status == "queued")
               .values(status="processing", claimed_at=bindparam("b_now"), claim_token=bindparam("b_token"),
                       claimed_by=bindparam("b_by"), attempts=_B.c.attempts + 1))
_LOAD_MANY = (select(_B.c.batch_id, _B.c.vehicle_id, _B.c.trip_id, _B.c.seq, _BB.c.body, _B.c.start_time,
                     _B.c.received_at, _B.c.attempts).join(_BB, _BB.c.batch_id == _B.c.batch_id)
              .where(_B.c.batch_id.in_(bindparam("b_ids", expanding=True)), _B.c.claim_token == bindparam("b_token")))
# a claim given back unused (a deferred chunk, a run's tail): not an attempt
_RELEASE = (update(_B).where(_B.c.batch_id == bindparam("b_id"), _B.c.claim_token == bindparam("b_token"))
            .values(status="queued", claim_token=None, claimed_at=None, claimed_by=None, attempts=_B.c.attempts - 1))
# a claim whose failure could not be recorded: back in the queue, the attempt counted
_RELEASE_TRIED = (update(_B).where(_B.c.batch_id == bindparam("b_id"), _B.c.claim_token == bindparam("b_token"))
                  .values(status="queued", claim_token=None, claimed_at=None, claimed_by=None))
_STUCK = select(_B.c.attempts, _B.c.claim_token, _B.c.claimed_by, _B.c.claimed_at).where(
    _B.c.batch_id == bindparam("b_id"), _B.c.status == "processing", _B.c.claimed_at < bindparam("b_stuck_before"))
# the claims of a worker known to be dead (take_over_lost)
_LOST = (select(_B.c.batch_id, _B.c.attempts, _B.c.claim_token, _B.c.claimed_by, _B.c.claimed_at)
         .where(_B.c.status == "processing", _B.c.claimed_by == bindparam("b_by")).order_by(_B.c.batch_id))


def _others_stmt(sqlite: bool) -> Select[Any, Any]:
    # SQLite: through the status index (few rows are processing), not the trip's (``|| ''`` keeps SQLite off
    # it): that one reads every chunk of the trip, and status and claimed_at sit behind the stored body in the
    # row, in its overflow pages.
    vid: ColumnElement[str] = _B.c.vehicle_id
    tid: ColumnElement[str] = _B.c.trip_id
    if sqlite:
        vid, tid = vid.concat(""), tid.concat("")
    return select(_B.c.seq, _B.c.batch_id).where(
        vid == bindparam("b_vid"), tid == bindparam("b_tid"), _B.c.status == "processing",
        _B.c.batch_id != bindparam("b_id"), _B.c.claimed_at >= bindparam("b_fresh"))


_OTHERS = {True: _others_stmt(True), False: _others_stmt(False)}


def worker_name(settings: Settings, pid: int | None = None) -> str:
    """Who claims: ``ROADAHEAD_WORKER_NAME``, else this host and process ``pid`` (default this one: a Celery
    prefork child's own pid; the embedded worker names a child it lost by its pid)."""
    return settings.worker_name or f"{socket.gethostname()}:{os.getpid() if pid is None else pid}"


def _claim(session: Session, batch_id: str, by: str) -> str | None:
    token = str(uuid.uuid4())
    # (an UPDATE's result is a CursorResult, which has the rowcount)
    res = cast(CursorResult[Any], session.execute(_CLAIM, {"b_id": batch_id, "b_now": utcnow(), "b_token": token,
                                                            "b_by": by}))
    session.commit()
    return token if res.rowcount == 1 else None


def _take_over_stuck(db: Database, settings: Settings, batch_id: str) -> Outcome | None:
    """A claim held longer than ``stuck_after_s`` (its worker was lost mid-batch): a transient failure.

    The batch goes back to the queue with a retry time, or ends failed after ``max_attempts``;
    None if it is not stuck. Conditional on the stuck claim's token, so two sweeps take it over once.
    """
    with db.session() as s:
        now = utcnow()
        row = s.execute(_STUCK, {"b_id": batch_id,
                                 "b_stuck_before": now - timedelta(seconds=settings.stuck_after_s)}).first()
        if row is None:
            return None
        out = _lost(s, settings, batch_id, row, now)
        s.commit()
    return out


def take_over_lost(db: Database, settings: Settings, worker: str) -> dict[str, Outcome]:
    """Every claim of ``worker`` (a ``claimed_by``), a process known to be dead (the embedded worker's child,
    ``app.worker.processes``), taken over at once as :func:`_take_over_stuck` takes over a claim held too
    long; ``{batch_id: outcome}``. Conditional on each claim's token, as there."""
    with db.session() as s:
        now = utcnow()
        rows = s.execute(_LOST, {"b_by": worker}).all()
        outs = {row.batch_id: _lost(s, settings, row.batch_id, row, now) for row in rows}
        s.commit()
    return outs


def _lost(s: Session, settings: Settings, batch_id: str, row: Any, now: datetime) -> Outcome:
    """Record that the claim ``row`` of ``batch_id`` was lost with its worker (a transient failure)."""
    message = f"worker {row.claimed_by or '?'} lost mid-batch (claimed at {row.claimed_at}, not finished)"
    out = _failure_outcome(settings, attempts=row.attempts, cause="worker lost", message=message)
    s.execute(_outcome_update(out, message, now).where(Batch.batch_id == batch_id,
                                                        Batch.claim_token == row.claim_token))
    log.warning("batch %s: %s; %s", batch_id, message, out.detail)
    return out


def _release(session: Session, batch_id: str, token: str) -> None:
    session.execute(_RELEASE, {"b_id": batch_id, "b_token": token})
    session.commit()


def _failure_outcome(settings: Settings, *, attempts: int, cause: str | None, message: str) -> Outcome:
    """What a failure after ``attempts`` attempts makes of a batch: ``failed`` or ``retry`` (``cause``: transient)."""
    if cause is None:
        return Outcome("failed", message)
    if attempts >= settings.max_attempts:
        return Outcome("failed", gave_up_message(cause=cause, attempts=attempts, error=message))
    delay = retry_delay_s(attempts=attempts, base_s=settings.retry_base_s, max_s=settings.retry_max_s)
    return Outcome("retry", f"transient failure ({cause}), attempt {attempts} of {settings.max_attempts}: {message}",
                   retry_in_s=delay)


def _outcome_update(out: Outcome, message: str, now: datetime) -> Update:
    if out.status == "failed":
        values = {"status": "failed", "error": out.detail[:2000], "processed_at": now, "next_attempt_at": None}
    else:
        assert out.retry_in_s is not None, "a retry outcome has its delay"
        values = {"status": "queued", "claimed_at": None, "next_attempt_at": now + timedelta(seconds=out.retry_in_s)}
    return update(Batch).values(claim_token=None, last_error=message[:2000], **values)


def _fail(db: Database, settings: Settings, batch_id: str, token: str, exc: BaseException, *, attempts: int) -> Outcome:
    """Record a failure of the claimed batch: ``failed`` at once when permanent, else queued for a retry.

    A permanent failure's traceback is logged. When the failure cannot be written (the database
    refuses writes), the claim is given back (queued, the attempt counted), so the batch is not
    left ``processing``; when even that fails, the sweep takes it over after ``stuck_after_s``.
    """
    message = f"{type(exc).__name__}: {exc}"
    cause = transient_cause(exc)
    out = _failure_outcome(settings, attempts=attempts, cause=cause, message=message)
    if cause is None:
        log.error("batch %s failed", batch_id, exc_info=exc)
    else:
        log.warning("batch %s: %s", batch_id, out.detail)
    fault = storage_fault(exc)
    if fault is not None:
        db.note_storage_fault(fault)
    try:
        with db.session() as s:
            s.execute(_outcome_update(out, message, utcnow()).where(Batch.batch_id == batch_id,
                                                                     Batch.claim_token == token))
            s.commit()
    except Exception as write_exc:  # the failure stays unwritten: give the claim back at least
        log.error("batch %s: its failure could not be recorded (%s); released", batch_id, write_exc)
        write_fault = storage_fault(write_exc)
        if write_fault is not None:
            db.note_storage_fault(write_fault)
        try:
            with db.session() as s:
                s.execute(_RELEASE_TRIED, {"b_id": batch_id, "b_token": token})
                s.commit()
        except Exception:  # nothing can be written: the sweep's takeover will
            log.exception("batch %s: its claim could not be released either", batch_id)
        return Outcome("retry", f"failure not recorded, released: {message}", retry_in_s=settings.retry_base_s)
    return out


def _aware(t: datetime) -> datetime:
    return t if t.tzinfo else t.replace(tzinfo=UTC)


def process_batch(*, db: Database, settings: Settings, batch_id: str, run_max_chunks: int = RUN_MAX_CHUNKS,
                  context: ProcessingContext | None = None) -> Outcome:
    """Process a batch, and its queued successors with it as one run (see the module's docstring).

    ``context``: the caller's caches (trip processors, vehicle models, observer designs); None: the
    process's default (``app.processing_context.default_context``).
    """
    context = default_context() if context is None else context
    t0 = time.perf_counter()
    with db.session() as s:
        token = _claim(s, batch_id, worker_name(settings))
        if token is None:
            taken = _take_over_stuck(db, settings, batch_id)
            return taken or Outcome("skipped", "not queued (done, failed, being processed, or waiting to retry)")
        batch = s.execute(_LOAD, {"b_id": batch_id}).one()
        try:
            decision = _order_decision(s, batch, settings)
        except Exception as exc:  # any failure is recorded on the batch
            s.rollback()
            return _fail(db, settings, batch_id, token, exc, attempts=batch.attempts)
        if decision.action == "wait":
            _release(s, batch_id, token)
            return Outcome("deferred", "waiting for the previous chunk")
        late = decision.action == "fresh" and batch.seq < _trip_next_seq(decision.states)
        run = [batch] + ([] if late else _claim_successors(s, batch, token, run_max_chunks, worker_name(settings)))
        try:
            # the compute reads the batches and the trip states the order decision just read (same session)
            return _run(db=db, settings=settings, run=run, token=token, continue_state=decision.action == "continue",
                        t0=t0, session=s, states=decision.states, context=context)
        except Exception as exc:  # one bad batch never stops the others
            s.rollback()
            out = _fail(db, settings, batch_id, token, exc, attempts=batch.attempts)
            try:
                _release_all(db, [b.batch_id for b in run[1:]], token)
            except Exception:  # unreleased, they are taken over when stuck
                log.exception("batch %s: the run's other chunks could not be released", batch_id)
            if out.status == "failed" and len(run) > 1:  # a retry goes on with the trip in order, later
                out = replace(out, next_batch_id=run[1].batch_id)
            return out


def _claim_successors(s: Session, batch: LoadedBatch, token: str, run_max_chunks: int, by: str) -> list[LoadedBatch]:
    """Claim the queued chunks ``seq + 1, seq + 2, ...`` that follow ``batch`` without a gap (at most
    ``run_max_chunks - 1``), under ``batch``'s claim token; returns them loaded, in order."""
    if run_max_chunks <= 1:
        return []
    queued = s.execute(_SUCCESSORS, {"b_vid": batch.vehicle_id, "b_tid": batch.trip_id, "b_lo": batch.seq,
                                     "b_hi": min(batch.seq + run_max_chunks - 1, INT32_MAX)}).all()  # an INTEGER
    ids, expected = [], batch.seq + 1
    for row in queued:
        if row.seq != expected:  # a gap, or two chunks with one seq: the run ends before it
            break
        ids.append(row.batch_id)
        expected += 1
    if not ids:
        return []
    s.execute(_CLAIM_MANY, {"b_ids": ids, "b_now": utcnow(), "b_token": token, "b_by": by})
    s.commit()
    got = {r.batch_id: r for r in s.execute(_LOAD_MANY, {"b_ids": ids, "b_token": token})}
    run = []
    for bid in ids:  # another worker may have taken one meanwhile: the run stops before it
        if bid not in got:
            break
        run.append(got[bid])
    for bid in ids[len(run):]:
        if bid in got:
            s.execute(_RELEASE, {"b_id": bid, "b_token": token})
    if len(run) < len(got):
        s.commit()
    return run


def _release_all(db: Database, batch_ids: list[str], token: str) -> None:
    if batch_ids:
        with db.session() as s:
            s.execute(_RELEASE, [{"b_id": b, "b_token": token} for b in batch_ids])
            s.commit()


#: The processors of the default processing context (callers that pass no context; tests clear it).
PROCESSORS = default_context().processors


def _trip_states(s: Session, batch: LoadedBatch) -> dict[str, StateRow]:
    """The trip's states by corner: rows of (corner, next_seq, version) (the state itself is read when needed)."""
    return {st.corner: st for st in s.execute(_STATES, {"b_vid": batch.vehicle_id, "b_tid": batch.trip_id})}


def _trip_next_seq(states: dict[str, StateRow]) -> int:
    return max((st.next_seq for st in states.values()), default=0)


def _order_decision(s: Session, batch: LoadedBatch, settings: Settings) -> OrderDecision:
    """``continue`` (seq is next), ``fresh`` (a gap waited out, or a late chunk) or ``wait``.

    One chunk of a trip at a time: among the trip's batches being processed,
    only the one with the smallest ``(seq, batch_id)`` goes on; the others
    wait (every claimant computes the same order, so exactly one proceeds).
    Also returns the trip's states, read after that check (the compute continues from them).
    """
    fresh_claim = utcnow() - timedelta(seconds=settings.stuck_after_s)
    others = s.execute(_OTHERS[s.get_bind().dialect.name == "sqlite"],
                       {"b_vid": batch.vehicle_id, "b_tid": batch.trip_id, "b_id": batch.batch_id,
                        "b_fresh": fresh_claim}).all()
    if any((o.seq, o.batch_id) < (batch.seq, batch.batch_id) for o in others):
        return OrderDecision("wait", {})
    states = _trip_states(s, batch)
    nxt = _trip_next_seq(states)
    if batch.seq == nxt:
        return OrderDecision("continue", states)
    if batch.seq < nxt:
        return OrderDecision("fresh", states)  # late: its successors were processed without it
    waited = (utcnow() - _aware(batch.received_at)).total_seconds()
    prev = s.execute(_PREV_STATUS, {"b_vid": batch.vehicle_id, "b_tid": batch.trip_id,
                                    "b_seq": batch.seq - 1}).first()
    if prev is not None and prev.status in ("queued", "processing"):
        # it has arrived and will be processed (a stuck one is swept): only a missing one times out
        return OrderDecision("wait", states)
    if prev is None and waited < settings.chunk_wait_s:
        return OrderDecision("wait", states)
    return OrderDecision("fresh", states)


#: Attempts of the pooling transaction before the batch is failed (a concurrent writer, a deadlock).
COMMIT_ATTEMPTS = 6


_MODEL_OF = select(VehicleModelRow.__table__.c.body).select_from(
    Vehicle.__table__.join(VehicleModelRow.__table__)).where(Vehicle.__table__.c.id == bindparam("b_vid"))


def _vehicle_model(s: Session, vehicle_id: str, models: VehicleModelMemo) -> VehicleModel:
    model = models.get(vehicle_id)
    if model is None:
        from estimator.vehicle import VehicleModel

        model = VehicleModel.from_dict(s.execute(_MODEL_OF, {"b_vid": vehicle_id}).scalar_one())
        models.put(vehicle_id, model)
    return model


def _compute(*, s: Session, model: VehicleModel, batch: LoadedBatch, tps: dict[str, TripProcessor],
             continue_state: bool, states: dict[str, StateRow], context: ProcessingContext, db_url: str = "",
             defer_windows: bool = False, events: bool = True) -> ChunkResult:
    """Run the estimator on one chunk, continuing the processors in ``tps`` (by corner; updated in place).

    ``tps`` holds the run's processors; a corner not in it continues from its stored state (``states``)
    when ``continue_state``, taken from ``context.processors`` when it holds it. With ``defer_windows``
    the windows are left to :func:`_flush_windows` (none until then). ``events`` (``Settings.events``):
    whether a processor started here detects road events (a continued one keeps its trip's configuration).
    """
    parsed = load_parsed(batch.body)
    fs = parsed.sample_rate_hz
    t = np.arange(parsed.n_samples) / fs
    speed = np.interp(t, parsed.gps_t_s, parsed.gps_speed_mps)
    corners = {}
    for name, corner in parsed.corners.items():
        # (the chain first, so a stored state read back finds it cached)
        car, chain = corner_chain(s, model, batch.vehicle_id, name, fs, context)
        tp = tps.get(name)
        if tp is None and continue_state:
            st = states.get(name)
            if st is not None:
                tp = context.processors.take((db_url, batch.vehicle_id, batch.trip_id, name), st.version)
                if tp is None:
                    blob = s.execute(_STATE_BLOB, {"b_vid": batch.vehicle_id, "b_tid": batch.trip_id,
                                                   "b_corner": name}).scalar()
                    tp = _stored_processor(blob, batch, name, car, chain) if blob is not None else None
        if tp is not None and (tp.fs != fs or tp.car.key() != car.key()):
            tp = None
        if tp is None:
            from estimator.trip import ProcessingConfig, TripProcessor

            tp = TripProcessor(car, fs, None if events else ProcessingConfig(events=False),
                               force_measured=corner.damper_force_n is not None, chain=chain)
        t_before = tp.samples / fs
        k_first = tp.windows_completed
        # The GPS fixes themselves, on the trip's clock: a window centre is placed between fixes that may
        # sit in different chunks (per-sample positions interpolated within one batch would hold the
        # last fix over the chunk's tail and move windows near chunk ends by up to a fix interval).
        windows = tp.feed(sprung_accel_mps2=corner.sprung_accel_mps2, deflection_m=corner.deflection_m,
                          speed_mps=speed, damper_current_a=corner.damper_current_a,
                          damper_force_n=corner.damper_force_n, lat=parsed.gps_lat, lon=parsed.gps_lon,
                          heading_deg=parsed.gps_heading_deg, gps_time_s=t_before + parsed.gps_t_s,
                          defer_windows=defer_windows)
        tp.windows = []  # the trip state carries filters and tails, not the windows already pooled
        tps[name] = tp
        corners[name] = CornerResult(windows=tuple(windows), trip_time_before_s=t_before, first_window=k_first,
                                     end_window=tp.windows_completed, processor=tp, detections=detections_of(tp))
    return ChunkResult(batch_id=batch.batch_id, vehicle_id=batch.vehicle_id, trip_id=batch.trip_id, seq=batch.seq,
                       start_time=_aware(batch.start_time), corners=corners,
                       samples=parsed.n_samples * len(parsed.corners))


def corner_chain(s: Session, model: VehicleModel, vehicle_id: str, corner: str, fs: float,
                 context: ProcessingContext) -> tuple[QuarterCar, RoadChain]:
    """The quarter car of ``corner``'s axle and the axle's stored design, discretised at ``fs`` [Hz]."""
    from app.vehicles.designs import axle_chain  # the estimator, on the first batch (not at start)

    car = model.axle(AXLE_OF_CORNER[corner])
    return car, axle_chain(session=s, vehicle_id=vehicle_id, axle=AXLE_OF_CORNER[corner], car=car,
                           sample_rate_hz=fs, memo=context.designs)


def _stored_processor(blob: bytes, batch: LoadedBatch, corner: str, car: QuarterCar,
                      chain: RoadChain | None = None) -> TripProcessor | None:
    """The processor a stored trip state describes, or None (logged, why) when this code cannot read it.

    A state of an unknown or newer version, a damaged one, one of another car (the model changed), or
    a pickle an older version left (the migration 0006 converts those): the chunk then goes on a fresh
    processor (a fresh state is re-derived from the samples), instead of failing every time it is tried.
    """
    from app.batches.trip_state import TripStateError, load_processor  # the estimator: not at start

    try:
        return load_processor(blob, car=car, chain=chain)
    except TripStateError as exc:
        log.warning("batch %s: trip %s corner %s: stored state refused (%s); processed on a fresh state",
                    batch.batch_id, batch.trip_id, corner, exc)
        return None


def _flush_windows(chunks: list[ChunkResult]) -> list[ChunkResult]:
    """Compute the windows a run's chunks left undone (one batch per processor); the chunks with them.

    Every processor the chunks used is flushed, also one a chunk replaced (a corner whose sample rate or
    model changed within the run starts a new processor, counting its windows from 0 again): a window
    goes to the chunk that completed it on the same processor.
    """
    # by processor: the (chunk, corner) that completed each range of its window indices
    owners: dict[int, tuple[TripProcessor, list[tuple[int, int, int, str]]]] = {}
    for i, chunk in enumerate(chunks):
        for name, c in chunk.corners.items():
            owners.setdefault(id(c.processor), (c.processor, []))[1].append((c.first_window, c.end_window, i, name))
    flushed: dict[tuple[int, str], list[Window]] = {}
    for tp, ranges in owners.values():
        done = tp.flush_windows()
        tp.windows = []
        for w in done:
            for k0, k1, i, name in ranges:
                if k0 <= w.index < k1:
                    flushed.setdefault((i, name), []).append(w)
                    break
    return [replace(chunk, corners={name: replace(c, windows=c.windows + tuple(flushed.get((i, name), ())))
                                    for name, c in chunk.corners.items()})
            for i, chunk in enumerate(chunks)]


def _run(*, db: Database, settings: Settings, run: list[LoadedBatch], token: str, continue_state: bool, t0: float,
         session: Session, states: dict[str, StateRow], context: ProcessingContext) -> Outcome:
    # 1. compute: the run's chunks in order, the estimator state carried in memory (no write, no lock held)
    s = session
    model = _vehicle_model(s, run[0].vehicle_id, context.models)
    tps: dict[str, TripProcessor] = {}
    chunks: list[ChunkResult] = []
    failed, failure = None, None  # the chunk that ended the run, and why
    defer = len(run) > 1  # a run's windows computed together at its end (estimator.trip: feed, defer_windows)

    def compute(batch: LoadedBatch, defer_windows: bool) -> ChunkResult:
        return _compute(s=s, model=model, batch=batch, tps=tps, continue_state=continue_state, states=states,
                        context=context, db_url=str(db.url), defer_windows=defer_windows, events=settings.events)

    for i, batch in enumerate(run):
        try:
            chunks.append(compute(batch, defer))
        except Exception as exc:  # the first chunk's failure is the caller's; a later one ends the run
            if i == 0:
                raise
            failed, failure = batch, exc
            break
    if failed is not None:
        # The failed chunk may have fed some of its corners before it failed: their processors hold part of
        # it, and a retry would continue from that stored state (the chunk fed twice). The chunks before it
        # are computed again on processors of their own (the stored states are unchanged, still theirs).
        tps.clear()
        chunks = [compute(b, defer) for b in run[:len(chunks)]]
    if defer:
        try:
            chunks = _flush_windows(chunks)
        except Exception:  # the run's windows failed together: the first chunk alone, as if no run
            log.exception("batch %s: the run's windows failed; its first chunk is processed alone", run[0].batch_id)
            tps.clear()
            chunks, failed, failure = [compute(run[0], False)], None, None
    from app.batches.trip_state import dump_processor

    blobs = {name: dump_processor(tp) for name, tp in tps.items()}
    s.rollback()  # end the read transaction before the write one (another connection) begins
    done_ids = [c.batch_id for c in chunks]
    rest = [b.batch_id for b in run[len(chunks) + (failed is not None):]]
    # 2. commit: pooling, trip states and done in one transaction, retried on a concurrent writer
    for attempt in range(COMMIT_ATTEMPTS):
        try:
            committed = _commit(db=db, settings=settings, token=token, chunks=chunks, blobs=blobs,
                                continue_state=continue_state, t0=t0)
            break
        except (IntegrityError, OperationalError) as exc:
            if attempt == COMMIT_ATTEMPTS - 1:
                raise
            log.info("batch %s: pooling retried after %s", done_ids[0], type(exc.orig).__name__)
            time.sleep(0.05 * (attempt + 1))
    outcome = committed.outcome
    if outcome.status == "done":  # the processors whose state was stored, for the trip's next chunk
        for name, version in committed.state_versions.items():
            context.processors.put((str(db.url), run[0].vehicle_id, run[0].trip_id, name), version, tps[name])
    if failed is not None and failure is not None:  # (set together)
        _fail(db, settings, failed.batch_id, token, failure, attempts=failed.attempts)
    _release_all(db, rest, token)
    if outcome.status == "done" and (failed is not None or rest):
        outcome = replace(outcome, next_batch_id=rest[0] if rest else outcome.next_batch_id)
    if committed.pool_after:
        pool_queued_events_logged(db, settings)
    return outcome


def _clock(start_time: datetime, trip_time_before_s: float, now: datetime) -> Callable[[float], datetime]:
    """A chunk's trip time [s] as an absolute time, as pooling takes a window's (at most ``now``)."""
    return lambda t_s: pooling_time(pass_time(start_time, t_s - trip_time_before_s), now)


def _store_events(s: Session, chunks: list[ChunkResult], h3_resolution: int) -> set[str]:
    """The chunks' road-event detections and pass spans stored; the cells they landed in."""
    events = EventWrites(h3_resolution)
    now = utcnow()
    for chunk in chunks:
        events.add_chunk(batch_id=chunk.batch_id, vehicle_id=chunk.vehicle_id, trip_id=chunk.trip_id,
                         pass_corner=sorted(chunk.corners)[0], corners=[CornerEvents(
                             corner=name, detections=c.detections, windows=c.windows,
                             time_of=_clock(chunk.start_time, c.trip_time_before_s, now))
                             for name, c in chunk.corners.items()])
    return events.store(s)


def _commit(*, db: Database, settings: Settings, token: str, chunks: list[ChunkResult], blobs: dict[str, bytes],
            continue_state: bool, t0: float) -> Committed:
    """Pool, store the trip states and mark the chunks done, in one transaction."""
    vehicle_id, trip_id = chunks[0].vehicle_id, chunks[0].trip_id
    batch_ids = [c.batch_id for c in chunks]
    every_window = [w for c in chunks for corner in c.corners.values() for w in corner.windows]
    # the cells the run pools into (pooling skips a window without position, heading or Gd(n0))
    cells = {h3.latlng_to_cell(w.lat, w.lon, settings.h3_resolution) for w in every_window
             if not (w.lat is None or w.lon is None or w.heading_deg is None or w.gd_n0_m3 is None)}
    with db.session() as s:
        lock_for_pooling(db, s, cells)
        # every chunk's and corner's atoms in one query, under the lock
        ctx = PoolContext(s)
        ctx.prefetch(cells)
        # (the carried state itself is not read: it is only replaced)
        states = {st.corner: st for st in s.execute(_STATES_FOR_UPDATE, {"b_vid": vehicle_id, "b_tid": trip_id})}
        last_segment = {name: st.last_segment_id for name, st in states.items()} if continue_state else {}
        last_seq: dict[str, int] = {}
        samples = 0
        for chunk in chunks:
            primary = sorted(chunk.corners)[0]
            for name, corner in chunk.corners.items():
                _visited, last_segment[name] = pool_windows(
                    session=s, batch_id=chunk.batch_id, vehicle_id=vehicle_id, trip_id=trip_id, corner=name,
                    windows=corner.windows,
                    window_time=lambda w, tb=corner.trip_time_before_s, t0_=chunk.start_time: pass_time(
                        t0_, w.center_time_s - tb),
                    tau_days=settings.recency_tau_days, h3_resolution=settings.h3_resolution,
                    count_passes=name == primary, previous_segment_id=last_segment.get(name), ctx=ctx)
                last_seq[name] = chunk.seq
            samples += chunk.samples
        # the pooled spectra written back, each touched segment refitted once; then what each batch added where
        record_contributions(s, ctx.finish())
        pool_after = False
        if settings.events:  # off: no detection, no pass spans, no event pooling (Settings.events)
            # pooled here with the queued cells, or queued while a backlog is worked off (app.batches.event_queue)
            pool_after = pool_or_queue(db, s, settings, _store_events(s, chunks, settings.h3_resolution))
        full, late, new = [], [], []
        written: dict[str, int] = {}
        for name, seq in last_seq.items():
            st = states.get(name)
            version = ((st.version or 0) if st is not None else 0) + 1
            row = {"k_vid": vehicle_id, "k_tid": trip_id, "k_corner": name, "k_at": utcnow(), "k_version": version}
            if st is None:
                new.append(dict(row, k_state=blobs[name], k_next=seq + 1, k_last=last_segment[name]))
                written[name] = version
            elif seq >= (st.next_seq or 0):  # a late chunk does not rewind the trip
                full.append(dict(row, k_state=blobs[name], k_next=seq + 1, k_last=last_segment[name]))
                written[name] = version
            else:
                late.append(row)
        for stmt, rows in ((_TS_INSERT, new), (_TS_UPDATE, full), (_TS_TOUCH, late)):
            if rows:
                s.execute(stmt, rows)
        seconds = time.perf_counter() - t0
        now = utcnow()
        res = cast(CursorResult[Any], s.execute(_DONE, {"b_ids": batch_ids, "b_token": token, "b_now": now,
                                                        "b_seconds": seconds / len(batch_ids)}))
        if res.rowcount != len(batch_ids):
            s.rollback()
            return Committed(Outcome("skipped", "the claim was taken over; nothing written"), {})
        s.commit()
        nxt = s.execute(_NEXT, {"b_vid": vehicle_id, "b_tid": trip_id, "b_seq": chunks[-1].seq + 1}).scalar()
        return Committed(Outcome("done", next_batch_id=nxt, seconds=seconds, samples=samples, batches=len(batch_ids),
                                 covered=tuple(batch_ids)), written, pool_after)
