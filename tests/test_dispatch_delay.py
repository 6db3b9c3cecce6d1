"""The embedded dispatcher's delay: a batch is worked on ``dispatch_delay_s`` after it is dispatched, and
the chunks a run took are not claimed again (app.worker.dispatch)."""

from __future__ import annotations

import threading
import time

import pytest

import app.worker.dispatch as dispatch_mod
from app.batches.processing import Outcome
from app.settings import Settings


@pytest.fixture
def calls(monkeypatch):
    """process_batch replaced: each call recorded with its time; a batch named run:* covers the ids after it."""
    seen: list[tuple[str, float]] = []
    lock = threading.Lock()

    def fake_process_batch(*, db, settings, batch_id):
        with lock:
            seen.append((batch_id, time.monotonic()))
        covered = tuple(batch_id.split(":")[1].split(",")) if batch_id.startswith("run:") else (batch_id,)
        return Outcome("done", batches=len(covered), covered=(batch_id,) + covered)

    monkeypatch.setattr(dispatch_mod, "process_batch", fake_process_batch)
    return seen


def make(delay_s: float) -> dispatch_mod.EmbeddedDispatcher:
    return dispatch_mod.EmbeddedDispatcher(None, Settings(worker_threads=1, dispatch_delay_s=delay_s))


def wait_for(pred, timeout_s=5.0):
    end = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.01)


def test_a_batch_waits_out_the_delay_and_a_sweep_does_not(calls):
    d = make(0.3)
    try:
        t0 = time.monotonic()
        d.dispatch("late")
        d.dispatch("now", delay_s=0.0)  # as the sweep dispatches
        wait_for(lambda: len(calls) == 2)
        when = dict(calls)
        assert when["now"] - t0 < 0.2
        assert when["late"] - t0 >= 0.3
        assert calls[0][0] == "now"
    finally:
        d.close()


def test_chunks_a_run_took_are_not_claimed_again(calls):
    d = make(0.2)
    try:
        d.dispatch("run:b,c")  # its run will take b and c
        time.sleep(0.05)
        d.dispatch("b")
        d.dispatch("c")
        d.dispatch("x")  # not in the run: worked on
        wait_for(lambda: any(b == "x" for b, _t in calls))
        time.sleep(0.3)  # past b's and c's own delays
        assert [b for b, _t in calls] == ["run:b,c", "x"]
        assert d.queue_depth() == 0  # nothing left in flight
        d.dispatch("b")  # dispatched again later (a reprocess): worked on
        wait_for(lambda: len(calls) == 3)
    finally:
        d.close()


def test_the_same_batch_dispatched_twice_while_waiting_is_worked_on_once(calls):
    d = make(0.1)
    try:
        d.dispatch("a")
        d.dispatch("a")
        d.dispatch("a", delay_s=0.0)
        time.sleep(0.4)
        assert [b for b, _t in calls] == ["a"]
    finally:
        d.close()


def test_a_shorter_delay_dispatched_later_is_not_held_behind_a_longer_one(calls):
    d = make(0.5)
    try:
        t0 = time.monotonic()
        d.dispatch("slow")
        d.dispatch("quick", delay_s=0.1)  # due before the head of the queue: the waiting thread must wake
        wait_for(lambda: len(calls) == 2)
        when = dict(calls)
        assert 0.1 <= when["quick"] - t0 < 0.4 and when["slow"] - t0 >= 0.5
    finally:
        d.close()
