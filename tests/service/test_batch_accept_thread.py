"""``POST /v1/batches`` reads its body on the event loop and does what blocks off it (app.batches.router).

Decoding, validation, the store and its commit, and the dispatch (a broker's publish over the network)
run on the threadpool, so one large batch does not stall every other request of the process; one batch
at a time (that work holds the GIL: several threads at once only contend for it). The answers are
those of before (tests/contract/test_api_contract.py, tests/contract/test_domain_errors.py).
"""

from __future__ import annotations

import asyncio
import threading
import time

import pytest

import app.batches.router as router
import app.batches.service as service
from app.worker.dispatch import SWEEPER_THREAD_NAME
from tests.factories.batches import small_batch
from tests.factories.service import post_batch, register_vehicle

HANG_GUARD_S = 30.0  # only ever reached when the behaviour under test is broken


def _on_the_loop() -> bool:
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return False
    return True


@pytest.fixture
def seen(client, monkeypatch):
    """Where each blocking step of the accept path ran: (step, on an event loop, thread name).

    The sweeper's own dispatches are left out: every ``sweep_interval_s`` it dispatches the batches still
    queued (app.worker.dispatch), and a batch in its dispatch delay is one; that is not the accept path.
    """
    steps: list[tuple[str, bool, str]] = []

    def watched(name, fn):
        def call(*a, **k):
            if threading.current_thread().name != SWEEPER_THREAD_NAME:
                steps.append((name, _on_the_loop(), threading.current_thread().name))
            return fn(*a, **k)
        return call

    monkeypatch.setattr(router, "decode_batch_json", watched("decode", router.decode_batch_json))
    monkeypatch.setattr(router, "validate_batch", watched("validate", router.validate_batch))
    monkeypatch.setattr(service, "store_batch", watched("store", service.store_batch))
    dispatcher = client.app.state.dispatcher
    monkeypatch.setattr(dispatcher, "dispatch", watched("dispatch", dispatcher.dispatch))
    return steps


def test_decoding_validation_store_and_dispatch_run_off_the_event_loop(client, admin_token, seen):
    car = register_vehicle(client, admin_token, label="thread")
    doc = small_batch("thread")
    assert post_batch(client, car.token, doc).status_code == 202
    assert [s[0] for s in seen] == ["decode", "validate", "store", "dispatch"]
    assert not any(on_loop for _name, on_loop, _thread in seen), seen
    assert len({thread for *_rest, thread in seen}) == 1, seen  # one thread hop, not one a step
    seen.clear()
    assert post_batch(client, car.token, doc, gzip_body=True).status_code == 200  # the repeat: stored already
    assert [s[0] for s in seen] == ["decode", "validate", "store"] and not any(s[1] for s in seen), seen


def test_batches_are_accepted_one_at_a_time_while_the_loop_serves_others(client, admin_token, monkeypatch):
    car = register_vehicle(client, admin_token, label="thread-serial")
    spans: list[tuple[float, float]] = []
    decoding, served, served_meanwhile = threading.Event(), threading.Event(), []
    real = router.decode_batch_json

    def held_decode(raw):
        t0 = time.monotonic()
        if not decoding.is_set():  # the first batch: decoding until another request was answered
            decoding.set()
            served_meanwhile.append(served.wait(HANG_GUARD_S))
        time.sleep(0.05)  # long enough for a second batch to overlap, were two decoded at once
        out = real(raw)
        spans.append((t0, time.monotonic()))
        return out

    monkeypatch.setattr(router, "decode_batch_json", held_decode)
    codes = []
    posts = [threading.Thread(
        target=lambda: codes.append(post_batch(client, car.token, small_batch("thread")).status_code))
        for _ in range(3)]
    for t in posts:
        t.start()
    assert decoding.wait(HANG_GUARD_S)
    assert client.get("/healthz").status_code == 200  # the event loop answers while a batch is decoded
    served.set()
    for t in posts:
        t.join()
    assert served_meanwhile == [True] and codes == [202] * 3
    spans.sort()
    assert all(a[1] <= b[0] for a, b in zip(spans, spans[1:], strict=False)), spans  # never two at once
