"""Transient versus permanent failures of a batch (app.db.transient_cause, app.batches.processing).

A transient failure (a synthesis timeout, a lost connection, a storage fault, a worker lost mid-batch)
leaves the batch queued with ``attempts`` and a retry time, until ``max_attempts``; a permanent one
(anything else) fails it at once. A deferred claim is no attempt. A failure that cannot be written
gives the claim back. Real SQLite databases; failures injected by replacing ``TripProcessor.feed``.
"""

from __future__ import annotations

import logging
import sqlite3
from datetime import timedelta

import pytest
from sqlalchemy import update
from sqlalchemy.exc import OperationalError

from app.batches import processing
from app.batches.models import Batch
from app.batches.processing import process_batch
from app.batches.retry import retry_delay_s
from app.db import storage_fault, transient_cause, utcnow
from app.settings import Settings
from estimator.observer import SynthesisError
from estimator.trip import TripProcessor
from tests.factories.batches import short_trip_batches
from tests.factories.service import DispatchRecorder, database_with_vehicle, store_docs

TIMEOUT_MESSAGE = "H-infinity synthesis did not finish within 30 s"  # estimator.observer's own wording


class SynthesisTimeout(SynthesisError):
    """As the subclass another change adds to estimator.observer (matched by name)."""


@pytest.fixture
def world(tmp_path):
    """A migrated SQLite database with one vehicle; ``store(docs)`` stores batches, ``row(id)`` reads one."""
    url, db = database_with_vehicle(tmp_path / "f.db")

    class World:
        settings = Settings(database_url=url, admin_token=None, broker_url=None, chunk_wait_s=600.0,
                            max_attempts=3, retry_base_s=60.0, retry_max_s=600.0)

        @staticmethod
        def store(docs):
            with db.session() as s:
                return store_docs(s, "v1", docs)

        @staticmethod
        def row(batch_id):
            with db.session() as s:
                return s.get(Batch, batch_id)

        @staticmethod
        def make_due(batch_id):  # the retry time has come (rather than waiting it out)
            with db.session() as s:
                s.execute(update(Batch).where(Batch.batch_id == batch_id)
                          .values(next_attempt_at=utcnow() - timedelta(seconds=1)))
                s.commit()

    World.db = db
    yield World
    db.dispose()


def _failing_feed(monkeypatch, exc_factory, times: int | None = None):
    """``TripProcessor.feed`` raising ``exc_factory()`` on its first ``times`` calls (None: always)."""
    real, calls = TripProcessor.feed, []

    def feed(self, **kwargs):
        calls.append(1)
        if times is None or len(calls) <= times:
            raise exc_factory()
        return real(self, **kwargs)

    monkeypatch.setattr(TripProcessor, "feed", feed)
    return calls


# --------------------------------------------------------------------------- classification


def test_the_causes_are_told_apart():
    assert transient_cause(SynthesisError(TIMEOUT_MESSAGE)) == "observer synthesis timed out"
    assert transient_cause(SynthesisTimeout("any words")) == "observer synthesis timed out"
    assert transient_cause(SynthesisError("H-infinity observer is not stable")) is None  # the model: permanent
    lost = OperationalError("SELECT 1", {}, Exception("server closed the connection"), connection_invalidated=True)
    assert transient_cause(lost) == "database connection lost"
    full = OperationalError("INSERT", {}, sqlite3.OperationalError("database or disk is full"))
    assert storage_fault(full) == "disk full" and transient_cause(full) == "disk full"
    ro = OperationalError("UPDATE", {}, sqlite3.OperationalError("attempt to write a readonly database"))
    assert storage_fault(ro) == "read-only database"
    import psycopg

    assert transient_cause(psycopg.OperationalError("connection refused")) == "database connection lost"
    for permanent in (ValueError("bad data"), KeyError("FL"), RuntimeError("a bug"), ZeroDivisionError()):
        assert transient_cause(permanent) is None and storage_fault(permanent) is None


def test_retry_delays_double_with_jitter_up_to_the_cap():
    import random

    rng = random.Random(1)
    for attempts, d in ((1, 5.0), (2, 10.0), (3, 20.0), (10, 600.0), (500, 600.0)):
        got = [retry_delay_s(attempts=attempts, base_s=5.0, max_s=600.0, rng=rng) for _ in range(200)]
        assert all(d / 2 <= g <= d for g in got), (attempts, min(got), max(got))
        assert len(set(got)) > 1  # jittered


# --------------------------------------------------------------------------- processing outcomes


@pytest.mark.parametrize("exc_factory", [lambda: SynthesisError(TIMEOUT_MESSAGE), lambda: SynthesisTimeout("slow")])
def test_a_synthesis_timeout_leaves_the_batch_queued_for_a_later_attempt(world, monkeypatch, exc_factory):
    (bid,) = world.store(short_trip_batches("t-timeout")[:1])
    _failing_feed(monkeypatch, exc_factory, times=1)
    before = utcnow()
    out = process_batch(db=world.db, settings=world.settings, batch_id=bid)
    assert out.status == "retry" and 30.0 <= out.retry_in_s <= 60.0  # the first delay: retry_base_s, jittered
    row = world.row(bid)
    assert row.status == "queued" and row.attempts == 1 and row.claim_token is None and row.error is None
    assert "Synthesis" in row.last_error
    assert row.next_attempt_at.replace(tzinfo=before.tzinfo) >= before + timedelta(seconds=30)
    # not claimed before its time, neither by a dispatch nor by the sweep's query
    assert process_batch(db=world.db, settings=world.settings, batch_id=bid).status == "skipped"
    assert world.row(bid).attempts == 1
    world.make_due(bid)
    again = process_batch(db=world.db, settings=world.settings, batch_id=bid)
    assert again.status == "done", again
    row = world.row(bid)
    assert row.status == "done" and row.attempts == 2 and row.next_attempt_at is None and row.error is None


def test_after_max_attempts_a_transient_failure_ends_failed_saying_so(world, monkeypatch):
    (bid,) = world.store(short_trip_batches("t-give-up")[:1])
    _failing_feed(monkeypatch, lambda: SynthesisError(TIMEOUT_MESSAGE))
    outs = []
    for _ in range(world.settings.max_attempts):
        outs.append(process_batch(db=world.db, settings=world.settings, batch_id=bid).status)
        world.make_due(bid)
    assert outs == ["retry", "retry", "failed"]
    row = world.row(bid)
    assert row.status == "failed" and row.attempts == 3
    assert "transient" in row.error and "3 attempt" in row.error and "did not finish within" in row.error


def test_a_permanent_failure_fails_at_once_with_its_traceback_logged(world, monkeypatch, caplog):
    (bid,) = world.store(short_trip_batches("t-bug")[:1])
    _failing_feed(monkeypatch, lambda: ValueError("a poisoned batch"))
    with caplog.at_level(logging.ERROR, logger="roadahead.worker"):
        out = process_batch(db=world.db, settings=world.settings, batch_id=bid)
    assert out.status == "failed"
    row = world.row(bid)
    assert row.status == "failed" and row.attempts == 1 and "ValueError: a poisoned batch" in row.error
    assert any(r.exc_info and "a poisoned batch" in str(r.exc_info[1]) for r in caplog.records)


def test_a_deferred_claim_is_not_an_attempt(world):
    second = short_trip_batches("t-wait")[1]  # seq 1, its predecessor never sent (chunk_wait_s is 600 s)
    (bid,) = world.store([second])
    for _ in range(5):
        assert process_batch(db=world.db, settings=world.settings, batch_id=bid).status == "deferred"
    row = world.row(bid)
    assert row.status == "queued" and row.attempts == 0


def test_a_stuck_claim_taken_over_is_a_transient_failure(world):
    (bid,) = world.store(short_trip_batches("t-stuck")[:1])
    with world.db.session() as s:  # a worker claimed it, then died
        s.execute(update(Batch).where(Batch.batch_id == bid).values(
            status="processing", claim_token="dead-worker-token", claimed_by="host:4242", attempts=1,
            claimed_at=utcnow() - timedelta(seconds=world.settings.stuck_after_s + 5)))
        s.commit()
    out = process_batch(db=world.db, settings=world.settings, batch_id=bid)
    assert out.status == "retry"
    row = world.row(bid)
    assert row.status == "queued" and row.claim_token is None and row.attempts == 1
    assert "host:4242" in row.last_error and row.next_attempt_at is not None
    world.make_due(bid)
    assert process_batch(db=world.db, settings=world.settings, batch_id=bid).status == "done"
    assert world.row(bid).attempts == 2


def test_a_stuck_claim_past_max_attempts_ends_failed(world):
    (bid,) = world.store(short_trip_batches("t-stuck-max")[:1])
    with world.db.session() as s:
        s.execute(update(Batch).where(Batch.batch_id == bid).values(
            status="processing", claim_token="t", claimed_by="host:1", attempts=world.settings.max_attempts,
            claimed_at=utcnow() - timedelta(seconds=world.settings.stuck_after_s + 5)))
        s.commit()
    assert process_batch(db=world.db, settings=world.settings, batch_id=bid).status == "failed"
    row = world.row(bid)
    assert row.status == "failed" and "worker lost" in row.error and f"{row.attempts} attempt" in row.error


def test_a_failure_that_cannot_be_recorded_releases_the_claim(world, monkeypatch):
    """The database refuses the write of the failure (disk full): the batch goes back to queued, not processing."""
    (bid,) = world.store(short_trip_batches("t-unrecorded")[:1])
    _failing_feed(monkeypatch, lambda: ValueError("boom"))
    refused = []

    def refusing(*_a, **_k):
        refused.append(1)
        raise OperationalError("UPDATE batches", {}, sqlite3.OperationalError("database or disk is full"))

    monkeypatch.setattr(processing, "_outcome_update", refusing)
    out = process_batch(db=world.db, settings=world.settings, batch_id=bid)
    assert refused and out.status == "retry"
    row = world.row(bid)
    assert row.status == "queued" and row.claim_token is None and row.claimed_at is None and row.attempts == 1


def test_the_sweep_skips_batches_not_due(world, monkeypatch):
    from app.worker.dispatch import sweep_once

    a, b = world.store(short_trip_batches("t-sweep-a")[:1] + short_trip_batches("t-sweep-b")[:1])
    _failing_feed(monkeypatch, lambda: SynthesisError(TIMEOUT_MESSAGE), times=1)
    assert process_batch(db=world.db, settings=world.settings, batch_id=a).status == "retry"

    rec = DispatchRecorder()
    assert sweep_once(db=world.db, settings=world.settings, dispatcher=rec) == 1 and rec.ids == [b]
    world.make_due(a)
    rec.ids.clear()
    sweep_once(db=world.db, settings=world.settings, dispatcher=rec)
    assert sorted(rec.ids) == sorted([a, b])


def test_get_batch_shows_attempts_next_attempt_and_last_error(world, monkeypatch):
    from app.batches.service import batch_out, list_batches

    (bid,) = world.store(short_trip_batches("t-out")[:1])
    _failing_feed(monkeypatch, lambda: SynthesisError(TIMEOUT_MESSAGE), times=1)
    process_batch(db=world.db, settings=world.settings, batch_id=bid)
    with world.db.session() as s:
        body = batch_out(session=s, batch=s.get(Batch, bid))
        listed = list_batches(session=s, vehicle_id=None, status="queued", limit=10, cursor=None)["batches"][0]
    assert body["status"] == "queued" and body["attempts"] == 1 and body["error"] is None
    assert body["next_attempt_at"].endswith("Z") and "did not finish within" in body["last_error"]
    assert listed["attempts"] == 1 and listed["next_attempt_at"] == body["next_attempt_at"]
