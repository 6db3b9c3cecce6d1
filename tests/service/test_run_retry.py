"""A run whose later chunk fails transiently: the stored trip state holds the committed chunks, no more.

Runs (several queued chunks of a trip processed together, ``app.batches.processing``) met the
transient retries of issue 9 in the merge: a chunk of a run that fails transiently is queued again,
and its retry continues from the trip state the run stored. A chunk feeds its corners one after the
other; when it fails at its second corner, its first corner's processor already holds it. That state
must not be stored (nor kept in the worker's memo): the retry would feed the chunk to that corner a
second time (on 996f69f such a chunk ended ``failed``, its retry never continuing from that state).
Real SQLite databases; the failure injected by replacing ``TripProcessor.feed``.
"""

from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import select, text, update

from app.batches import processing
from app.batches.models import Batch
from app.batches.processing import process_batch
from app.batches.trip_state import load_processor
from app.db import Database, utcnow
from app.settings import Settings
from estimator.trip import TripProcessor
from tests.factories.batches import noisy_corner, short_trip_batches
from tests.factories.service import database_with_vehicle, store_docs

CORNERS = ("FL", "RR")


def _two_corner_trip(trip_id: str) -> list[dict]:
    """Three chunks of 2 s at 200 Hz, each with FL and RR (RR: FL with noise)."""
    docs = short_trip_batches(trip_id, 6.0, road_length_m=200.0)
    rng = np.random.default_rng(5)
    for d in docs:
        d["corners"]["RR"] = noisy_corner(d["corners"]["FL"], rng)
    return docs


@pytest.fixture
def world(tmp_path):
    url, db = database_with_vehicle(tmp_path / "r.db")
    settings = Settings(database_url=url, admin_token=None, broker_url=None, chunk_wait_s=600.0,
                        max_attempts=3, retry_base_s=60.0, retry_max_s=600.0)
    processing.PROCESSORS.clear()
    yield db, settings
    processing.PROCESSORS.clear()
    db.dispose()


def _stored_samples(db: Database) -> dict[str, int]:
    with db.engine.connect() as conn:
        rows = conn.execute(text("SELECT corner, state FROM trip_states")).all()
    return {corner: load_processor(bytes(state)).samples for corner, state in rows}


def test_a_chunk_failing_at_its_second_corner_mid_run_is_not_in_the_stored_state(world, monkeypatch):
    db, settings = world
    docs = _two_corner_trip("t-run-retry")
    with db.session() as s:
        store_docs(s, "v1", docs)
    ids = [d["batch_id"] for d in docs]
    n_per_chunk = len(docs[0]["corners"]["FL"]["deflection_m"])

    real, calls = TripProcessor.feed, []

    def feed(self, **kwargs):  # the second chunk's second corner times out (a transient failure)
        calls.append(1)
        if len(calls) == len(CORNERS) + 2:
            raise TimeoutError("the second chunk's second corner did not finish")
        return real(self, **kwargs)

    monkeypatch.setattr(TripProcessor, "feed", feed)
    out = process_batch(db=db, settings=settings, batch_id=ids[0])
    assert out.status == "done" and out.covered == (ids[0],), out
    with db.session() as s:
        status = {b.batch_id: (b.status, b.next_attempt_at is not None)
                  for b in s.scalars(select(Batch).where(Batch.batch_id.in_(ids)))}
    assert status == {ids[0]: ("done", False), ids[1]: ("queued", True), ids[2]: ("queued", False)}
    # the stored state (and the memo) hold the first chunk only, at every corner
    assert _stored_samples(db) == {c: n_per_chunk for c in CORNERS}

    monkeypatch.setattr(TripProcessor, "feed", real)
    with db.session() as s:
        s.execute(update(Batch).where(Batch.batch_id == ids[1]).values(next_attempt_at=utcnow()))
        s.commit()
    again = process_batch(db=db, settings=settings, batch_id=ids[1])
    assert again.status == "done" and again.covered == (ids[1], ids[2]), again
    # every corner fed each chunk once
    assert _stored_samples(db) == {c: 3 * n_per_chunk for c in CORNERS}
