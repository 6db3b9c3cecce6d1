"""The caches of batch processing belong to one ProcessingContext, made by its owner (app.processing_context).

What each part keeps, its bound and what makes an entry go are those of the module-level caches they
replace (``processing.PROCESSORS``, ``processing._MODELS``, ``designs.MEMO``): pinned here. A context
given to ``process_batch`` is the one used; the process's default is only for callers that give none.
"""

from __future__ import annotations

import threading

import pytest
from fastapi.testclient import TestClient

from app.batches import processing
from app.batches.processing import process_batch
from app.processing_context import (
    DesignMemo,
    ProcessingContext,
    ProcessorMemo,
    VehicleModelMemo,
    default_context,
)
from app.settings import Settings
from app.vehicles import designs
from tests.factories.batches import short_trip_batches
from tests.factories.service import database_with_vehicle, fresh_sqlite_url, make_settings, store_docs

# --------------------------------------------------------------------------- each part alone


def test_a_processor_is_taken_once_and_only_for_the_version_it_was_left_with():
    memo = ProcessorMemo()
    key = ("sqlite:///x.db", "v1", "t1", "FL")
    memo.put(key, 3, "tp")
    assert memo.take(key, 3) == "tp"
    assert memo.take(key, 3) is None  # taken: gone
    memo.put(key, 3, "tp")
    assert memo.take(key, 4) is None  # another worker went on with the trip: not used, and dropped
    assert memo.take(key, 3) is None and len(memo) == 0


def test_the_processor_memo_keeps_512_dropping_the_least_recently_left():
    memo = ProcessorMemo()
    assert memo.size == 512
    for i in range(513):
        memo.put(("db", "v", f"t{i}", "FL"), 1, i)
    assert len(memo) == 512 and memo.take(("db", "v", "t0", "FL"), 1) is None
    memo.put(("db", "v", "t1", "FL"), 2, "again")  # left again: the most recent now
    memo.put(("db", "v", "t-new", "FL"), 1, "new")
    assert memo.take(("db", "v", "t2", "FL"), 1) is None  # the oldest went instead
    assert memo.take(("db", "v", "t1", "FL"), 2) == "again"


def test_the_model_memo_forgets_all_at_once_past_its_bound():
    memo = VehicleModelMemo()
    assert memo.size == 10000
    small = VehicleModelMemo(size=3)
    for i in range(4):
        small.put(f"v{i}", i)
    assert len(small) == 4  # as the module dict: cleared only when it holds more than the bound
    small.put("v4", 4)
    assert len(small) == 1 and small.get("v4") == 4 and small.get("v0") is None
    small.put("v4", 5)
    assert small.get("v4") == 5


def test_the_design_memo_keeps_the_first_design_and_one_lock_per_design():
    memo = DesignMemo()
    key = ("db", "model", "front")
    assert memo.design(key) is None and memo.model_of(("db", "v1")) is None
    assert memo.keep(key, "first") == "first" and memo.keep(key, "second") == "first"
    memo.remember_model(("db", "v1"), "model")
    assert memo.model_of(("db", "v1")) == "model"
    lock = memo.making(key)
    assert isinstance(lock, type(threading.Lock())) and memo.making(key) is lock
    memo.clear()
    assert memo.design(key) is None and memo.model_of(("db", "v1")) is None and memo.making(key) is not lock


def test_the_default_context_is_the_one_of_the_module_names():
    ctx = default_context()
    assert ctx is default_context()
    assert processing.PROCESSORS is ctx.processors and designs.MEMO is ctx.designs
    a, b = ProcessingContext(), ProcessingContext()
    assert a.processors is not b.processors and a.models is not b.models and a.designs is not b.designs


# --------------------------------------------------------------------------- in use


@pytest.fixture
def stored_trip(tmp_path):
    url, db = database_with_vehicle(tmp_path / "ctx.db")
    docs = short_trip_batches("t-ctx", 6.0, road_length_m=200.0)
    with db.session() as s:
        store_docs(s, "v1", docs)
    settings = Settings(database_url=url, admin_token=None, broker_url=None, chunk_wait_s=600.0)
    default_context().processors.clear()
    yield db, settings, [d["batch_id"] for d in docs]
    db.dispose()


def test_process_batch_keeps_its_caches_in_the_context_given(stored_trip, monkeypatch):
    db, settings, ids = stored_trip
    read_back = []
    real = processing._stored_processor
    monkeypatch.setattr(processing, "_stored_processor", lambda *a, **k: read_back.append(1) or real(*a, **k))
    ctx = ProcessingContext()
    assert process_batch(db=db, settings=settings, batch_id=ids[0], run_max_chunks=1, context=ctx).status == "done"
    key = (str(db.url), "v1", "t-ctx", "FL")
    assert len(ctx.processors) == 1 and ctx.models.get("v1") is not None
    assert ctx.designs.model_of((str(db.url), "v1")) is not None
    assert len(default_context().processors) == 0  # the default was not touched
    # the next chunk continues from the context's processor, not from the stored state
    assert process_batch(db=db, settings=settings, batch_id=ids[1], run_max_chunks=1, context=ctx).status == "done"
    assert read_back == [] and len(ctx.processors) == 1
    # a new context (another process) reads the stored state back
    fresh = ProcessingContext()
    assert process_batch(db=db, settings=settings, batch_id=ids[2], run_max_chunks=1, context=fresh).status == "done"
    assert read_back == [1] and ctx.processors.take(key, 2) is not None and len(fresh.processors) == 1


def test_the_app_makes_its_own_context_for_its_worker_threads(tmp_path):
    from app.main import create_app

    settings = make_settings(fresh_sqlite_url(tmp_path), "admin-token-for-the-test")
    with TestClient(create_app(settings)) as client:
        ctx = client.app.state.processing
        assert isinstance(ctx, ProcessingContext) and ctx is not default_context()
        assert client.app.state.dispatcher.context is ctx
