"""The embedded dispatcher's delay: a batch is worked on ``dispatch_delay_s`` after it is dispatched, and
the chunks a run took are not claimed again (app.worker.dispatch).

The dispatcher runs on a test clock that only moves when a test moves it, so what is asserted is the
order of events on that clock, never how long anything took: a loaded machine cannot fail these tests.
"""

from __future__ import annotations

import threading
import time

import pytest

import app.worker.dispatch as dispatch_mod
from app.batches.processing import Outcome
from app.settings import Settings

HANG_GUARD_S = 30.0  # only ever reached when the behaviour under test is broken


class TestClock:
    """Monotonic seconds that move only by :meth:`advance` (which wakes the dispatcher's delay thread)."""

    __test__ = False

    def __init__(self) -> None:
        self.now = 0.0
        self.dispatcher: dispatch_mod.EmbeddedDispatcher | None = None

    def __call__(self) -> float:
        return self.now

    def advance(self, seconds: float, *, wake: bool = True) -> None:
        self.now += seconds
        later = self.dispatcher._later if self.dispatcher is not None else None
        if wake and later is not None:
            later.poke()


@pytest.fixture
def clock() -> TestClock:
    return TestClock()


@pytest.fixture
def calls(monkeypatch, clock):
    """process_batch replaced: each call recorded with the test clock's time; run:* covers the ids after it."""
    seen: list[tuple[str, float]] = []
    lock = threading.Lock()

    def fake_process_batch(*, db, settings, batch_id):
        with lock:
            seen.append((batch_id, clock()))
        covered = tuple(batch_id.split(":")[1].split(",")) if batch_id.startswith("run:") else (batch_id,)
        return Outcome("done", batches=len(covered), covered=(batch_id,) + covered)

    monkeypatch.setattr(dispatch_mod, "process_batch", fake_process_batch)
    return seen


def make(delay_s: float, clock: TestClock) -> dispatch_mod.EmbeddedDispatcher:
    settings = Settings(worker_threads=1, dispatch_delay_s=delay_s, embedded_worker="thread")
    d = dispatch_mod.EmbeddedDispatcher(None, settings, clock=clock)
    clock.dispatcher = d
    return d


def wait_for(pred) -> None:
    end = time.monotonic() + HANG_GUARD_S
    while not pred():
        assert time.monotonic() < end, "the dispatcher never got there"
        time.sleep(0.005)


def settled(d: dispatch_mod.EmbeddedDispatcher) -> bool:
    """Nothing waits out a delay and nothing is in flight."""
    return (d._later is None or not d._later._heap) and d.queue_depth() == 0


def names(calls) -> list[str]:
    return [b for b, _t in calls]


def test_a_batch_waits_out_the_delay_and_a_sweep_does_not(calls, clock):
    d = make(0.3, clock)
    try:
        d.dispatch("late")
        d.dispatch("now", delay_s=0.0)  # as the sweep dispatches
        wait_for(lambda: "now" in names(calls))
        clock.advance(0.29)
        assert names(calls) == ["now"]  # the clock has not reached late's time: it cannot have run
        clock.advance(0.01)
        wait_for(lambda: len(calls) == 2)
        assert calls == [("now", 0.0), ("late", pytest.approx(0.3))]
    finally:
        d.close()


def test_chunks_a_run_took_are_not_claimed_again(calls, clock):
    d = make(0.2, clock)
    try:
        d.dispatch("run:b,c")  # due at 0.2; its run will take b and c
        clock.advance(0.05)
        d.dispatch("b")
        d.dispatch("c")
        d.dispatch("x")  # not in the run: worked on (b, c and x are due at 0.25)
        clock.advance(0.15)
        wait_for(lambda: d.queue_depth() == 1)  # the run is done and let go of b and c; x still waits
        clock.advance(0.05)
        wait_for(lambda: settled(d))
        assert names(calls) == ["run:b,c", "x"]
        d.dispatch("b")  # dispatched again later (a reprocess): worked on
        clock.advance(0.2)
        wait_for(lambda: len(calls) == 3)
        assert names(calls)[-1] == "b"
    finally:
        d.close()


def test_the_same_batch_dispatched_twice_while_waiting_is_worked_on_once(calls, clock):
    d = make(0.1, clock)
    try:
        d.dispatch("a")
        d.dispatch("a")
        d.dispatch("a", delay_s=0.0)
        clock.advance(0.1)
        wait_for(lambda: settled(d))
        clock.advance(10.0)
        wait_for(lambda: settled(d))
        assert names(calls) == ["a"]
    finally:
        d.close()


def test_a_shorter_delay_dispatched_later_is_not_held_behind_a_longer_one(calls, clock):
    # The delay thread sleeps until the head of its queue is due: a minute here (the setting's maximum).
    # A batch due sooner must wake it. The clock moves on without waking it (wake=False), so only
    # dispatch() itself can: if it did not, the thread would sleep the minute, past the hang guard.
    d = make(60.0, clock)
    try:
        d.dispatch("slow")
        wait_for(lambda: d._later is not None and d._later.is_alive())
        d.dispatch("quick", delay_s=0.1)
        clock.advance(0.1, wake=False)
        wait_for(lambda: names(calls) == ["quick"])
        clock.advance(60.0)
        wait_for(lambda: len(calls) == 2)
        assert calls == [("quick", pytest.approx(0.1)), ("slow", pytest.approx(60.1))]
    finally:
        d.close()
