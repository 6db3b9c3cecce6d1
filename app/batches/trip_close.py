"""Closing a trip that has stopped sending: the road events of its last stretch, which the stream never decides.

The detector decides an event once the profile some 80 m past it is in (``estimator.events``), and a trip has
no last chunk on the wire: without this, the features of every trip's last ~80 m would never be stored. A trip
none of whose batches is queued or processing, and whose stored state has not changed for ``trip_close_s``
(the server's clock: each chunk's commit stamps it), is closed by the sweep (``app.worker.dispatch``):

* its processors are read back from their stored states and their detectors decide the last stretch
  (``TripProcessor.finish_events``);
* the detections are stored and pooled as a chunk's are, attached to the trip's last batch (ids
  ``<batch>:<corner>:end<i>``; no pass span: that chunk's windows left them), in one transaction that also
  drops the states, conditional on their versions: a chunk committed meanwhile keeps the trip open;
* a chunk of the trip that comes later is processed on a fresh state (its detector would otherwise go on
  from a profile it has already ended), as after a gap.

A state this code cannot read (``TripStateError``) is dropped with nothing decided, so that it is not tried at
every sweep; a trip whose closing fails otherwise (logged) is tried again ``trip_close_s`` later. Only while
``Settings.events`` is on: off, no trip is closed and the states stay.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any

import h3
from sqlalchemy import exists, func, select, text, update
from sqlalchemy.orm import Session

from app.batches.event_queue import pool_or_queue
from app.batches.locks import lock_for_pooling
from app.batches.models import Batch, TripState
from app.batches.processing import _aware, _clock, _stored_processor, _vehicle_model, corner_chain
from app.db import Database, utcnow
from app.events.service import CornerEvents, DetectionRecord, EventWrites
from app.processing_context import ProcessingContext
from app.settings import Settings

log = logging.getLogger("roadahead.worker")

#: Trips closed by one sweep at most (each reads its processors back and runs the estimator's last step) ...
TRIPS_A_SWEEP = 20
#: ... and no new one begun after this long: after an upgrade every stored trip is open and idle, and the sweep
#: (in the API process, embedded) works through them a little at a time. [s]
SWEEP_BUDGET_S = 1.0

_B, _TS = Batch.__table__, TripState.__table__
_PENDING = ("queued", "processing")


@dataclass(frozen=True)
class Closed:
    """What closing one trip did."""

    vehicle_id: str
    trip_id: str
    detections: int  # stored (those with a position)
    status: str  # "closed" | "busy" (a chunk came or is waiting: left open) | "gone" (nothing open to close)


def idle_trips(session: Session, settings: Settings, now: datetime,
               limit: int = TRIPS_A_SWEEP) -> list[tuple[str, str]]:
    """(vehicle, trip) of the open trips idle for ``trip_close_s`` with no batch waiting, oldest first."""
    cutoff = now - timedelta(seconds=settings.trip_close_s)
    waiting = exists().where(_B.c.vehicle_id == _TS.c.vehicle_id, _B.c.trip_id == _TS.c.trip_id,
                             _B.c.status.in_(_PENDING))
    rows = session.execute(
        select(_TS.c.vehicle_id, _TS.c.trip_id, func.max(_TS.c.updated_at).label("at"))
        .where(_TS.c.state.is_not(None), _TS.c.updated_at < cutoff, ~waiting)
        .group_by(_TS.c.vehicle_id, _TS.c.trip_id).order_by(text("at"), _TS.c.vehicle_id, _TS.c.trip_id)
        .limit(limit)).all()
    return [(r.vehicle_id, r.trip_id) for r in rows]


def close_idle_trips(*, db: Database, settings: Settings, context: ProcessingContext | None = None,
                     now: datetime | None = None) -> list[Closed]:
    """Close the trips :func:`idle_trips` names (at most ``TRIPS_A_SWEEP``, none begun after ``SWEEP_BUDGET_S``)
    with ``context``'s caches (None: new ones); one that fails is logged, not raised."""
    if not settings.events or settings.trip_close_s <= 0:
        return []
    with db.session() as s:
        trips = idle_trips(s, settings, now or utcnow())
    if not trips:
        return []
    context = context if context is not None else ProcessingContext()
    out: list[Closed] = []
    t0 = time.monotonic()
    for vehicle_id, trip_id in trips:
        try:
            out.append(close_trip(db=db, settings=settings, vehicle_id=vehicle_id, trip_id=trip_id, context=context))
        except Exception:
            log.exception("closing trip %s of vehicle %s failed; tried again in %.0f s", trip_id, vehicle_id,
                          settings.trip_close_s)
            _postpone(db, vehicle_id, trip_id)
        if time.monotonic() - t0 > SWEEP_BUDGET_S:
            break
    return out


def _postpone(db: Database, vehicle_id: str, trip_id: str) -> None:
    """A trip whose closing failed goes to the back of the queue (as if it had just had a chunk): tried again
    after ``trip_close_s``, not at every sweep ahead of the others."""
    try:
        with db.session() as s:
            s.execute(update(_TS).where(_TS.c.vehicle_id == vehicle_id, _TS.c.trip_id == trip_id,
                                        _TS.c.state.is_not(None)).values(updated_at=utcnow()))
            s.commit()
    except Exception:  # the database itself failed: the next sweep finds it as it was
        log.exception("postponing the close of trip %s of vehicle %s failed", trip_id, vehicle_id)


def close_trip(*, db: Database, settings: Settings, vehicle_id: str, trip_id: str,
               context: ProcessingContext) -> Closed:
    """Decide the last stretch of one trip's processors, store and pool what they find, and drop their states."""
    key = (_TS.c.vehicle_id == vehicle_id, _TS.c.trip_id == trip_id)
    with db.session() as s:
        states = s.execute(select(_TS.c.corner, _TS.c.version, _TS.c.state, _TS.c.next_seq)
                           .where(*key, _TS.c.state.is_not(None)).order_by(_TS.c.corner)).all()
        if not states:
            return Closed(vehicle_id, trip_id, 0, "gone")
        last = s.execute(select(_B.c.batch_id, _B.c.vehicle_id, _B.c.trip_id, _B.c.start_time, _B.c.n_samples,
                                _B.c.sample_rate_hz)
                         .where(_B.c.vehicle_id == vehicle_id, _B.c.trip_id == trip_id,
                                _B.c.seq == max(st.next_seq for st in states) - 1)).first()
        corners = _last_stretch(s, states, last, vehicle_id, context) if last is not None else []
        s.rollback()  # end the read before the write transaction (another connection) begins
    cells = {h3.latlng_to_cell(d.lat, d.lon, settings.h3_resolution) for c in corners for d in c.detections
             if d.lat is not None and d.lon is not None}
    with db.session() as s:
        lock_for_pooling(db, s, cells)  # as a chunk's commit does, before the checks below
        waiting = s.execute(select(func.count()).select_from(_B).where(
            _B.c.vehicle_id == vehicle_id, _B.c.trip_id == trip_id, _B.c.status.in_(_PENDING))).scalar()
        if waiting:
            s.rollback()
            return Closed(vehicle_id, trip_id, 0, "busy")
        for st in states:  # a chunk committed since they were read: the trip goes on, nothing is closed
            res: Any = s.execute(update(_TS).where(*key, _TS.c.corner == st.corner, _TS.c.version == st.version)
                                 .values(state=None, version=st.version + 1, updated_at=utcnow()))
            if res.rowcount != 1:
                s.rollback()
                return Closed(vehicle_id, trip_id, 0, "busy")
        n = 0
        if corners and last is not None:
            writes = EventWrites(settings.h3_resolution)
            writes.add_chunk(batch_id=last.batch_id, vehicle_id=vehicle_id, trip_id=trip_id, corners=corners,
                             pass_corner=corners[0].corner, index_tag="end")
            n = len(writes.detections)
            # as a chunk's commit: pooled with the queue, or queued (the sweep pools the queue after the closes)
            pool_or_queue(db, s, settings, writes.store(s))
        s.commit()
    log.info("trip %s of vehicle %s closed: %d detection(s) of its last stretch stored", trip_id, vehicle_id, n)
    return Closed(vehicle_id, trip_id, n, "closed")


def _last_stretch(s: Session, states: Sequence[Any], last: Any, vehicle_id: str,
                  context: ProcessingContext) -> list[CornerEvents]:
    """Each corner's detections of the last stretch, on the clock of the trip's last batch."""
    model = _vehicle_model(s, vehicle_id, context.models)
    now = utcnow()
    out = []
    for st in states:
        car, chain = corner_chain(s, model, vehicle_id, st.corner, float(last.sample_rate_hz), context)
        tp = _stored_processor(st.state, last, st.corner, car, chain)
        if tp is None:  # unreadable (logged): dropped with the others, nothing decided
            continue
        # the trip's time on this processor when the last batch began (that batch was its last feed)
        t_before = (tp.samples - int(last.n_samples)) / tp.fs
        detections = tuple(DetectionRecord.of(e) for e in tp.finish_events())
        out.append(CornerEvents(corner=st.corner, detections=detections, windows=(),
                                time_of=_clock(_aware(last.start_time), t_before, now)))
    return out

