"""The worker stores a trip's state as a record, continues from it as from memory, and refuses what it cannot read.

A trip of three chunks on the thesis car (SQLite). Continuing from the stored record (the worker's
memo of processors cleared before each chunk) must write the rows that continuing in memory writes.
A stored state this code cannot read (a record of a newer version, a pickle left by an older version,
damaged bytes, a pickle that runs a command) must not fail the chunk (every retry would fail the same: a
crash loop): the chunk is processed on a fresh state, the refusal logged with its reason. On 996f69f such
a chunk failed (``pickle.loads``) -- or, for a pickle, ran whatever the pickle said.
"""

from __future__ import annotations

import json
import logging
import os
import pickle
from datetime import UTC, datetime, timedelta

import numpy as np
import orjson
import pytest
from sqlalchemy import text

from app.batches import processing
from app.batches.processing import process_batch
from app.batches.trip_state import MAGIC, load_processor, unpack
from app.db import Database
from app.settings import Settings
from estimator.trip_state import STATE_VERSION
from estimator.vehicle import THESIS_QUARTER_CAR as CAR
from estimator.vehicle import VehicleModel
from roadahead_sim.drive import simulate_drive
from roadahead_sim.roads import iso8608_road
from roadahead_sim.writer import to_batches
from tests.factories.service import database_with_uploads, store_docs

FS_HZ, CHUNK_S = 200.0, 12.0


@pytest.fixture(scope="module")
def uploads():
    rng = np.random.default_rng(21)
    road = iso8608_road("C", length_m=800.0, rng=rng)
    d = simulate_drive(CAR, road, speed_mps=15.0, sample_rate_hz=FS_HZ, rng=rng, duration_s=36.0)
    start = (datetime.now(UTC) - timedelta(hours=1)).isoformat().replace("+00:00", "Z")
    return to_batches(d, CHUNK_S, "trip-state", start_time=start)


def _database(tmp_path, name: str, docs) -> tuple[Database, Settings, list[str]]:
    vehicles = {"vehicle-0": ("thesis", VehicleModel("thesis", CAR, CAR).to_dict())}
    return database_with_uploads(tmp_path / (name + ".db"), vehicles, [("vehicle-0", doc) for doc in docs])


def _state(db: Database) -> bytes:
    with db.engine.connect() as conn:
        return bytes(conn.execute(text("SELECT state FROM trip_states")).scalar_one())


def _set_state(db: Database, blob: bytes) -> None:
    with db.engine.begin() as conn:
        conn.execute(text("UPDATE trip_states SET state = :s"), {"s": blob})


def _rows(db: Database, table: str) -> list[dict]:
    with db.engine.connect() as conn:
        rows = [dict(r._mapping) for r in conn.execute(text(f"SELECT * FROM {table}"))]
    for r in rows:
        for k in ("id", "state", "updated_at", "claimed_at", "processed_at", "processing_seconds", "received_at"):
            r.pop(k, None)
    return sorted(rows, key=lambda r: json.dumps(r, sort_keys=True, default=str))


def test_continuing_from_the_stored_record_writes_what_continuing_in_memory_writes(tmp_path, uploads):
    out = {}
    for name in ("memory", "record"):
        db, settings, ids = _database(tmp_path, name, uploads)
        processing.PROCESSORS.clear()
        try:
            for bid in ids:
                if name == "record":
                    processing.PROCESSORS.clear()  # the next chunk reads the stored state back
                assert process_batch(db=db, settings=settings, batch_id=bid, run_max_chunks=1).status == "done"
            tp = load_processor(_state(db))
            assert tp.samples == sum(len(d["corners"]["FL"]["deflection_m"]) for d in uploads)
            out[name] = {t: _rows(db, t) for t in ("batch_segments", "segments", "segment_passes", "trip_states")}
        finally:
            db.dispose()
    assert out["record"]["batch_segments"], "the trip pooled nothing: the test would not compare anything"
    assert out["record"] == out["memory"]


def _newer_record(blob: bytes) -> bytes:
    header, arrays = unpack(blob)
    laid = [(k, np.ascontiguousarray(a)) for k, a in arrays.items()]
    head = orjson.dumps(dict(header, version=header["version"] + 1,
                             arrays=[[k, a.dtype.str, list(a.shape)] for k, a in laid]))
    return MAGIC + len(head).to_bytes(4, "little") + head + b"".join(a.tobytes() for _k, a in laid)


class _Shell:
    """A pickle whose loading runs a shell command (what someone who can write the table could store)."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


@pytest.mark.parametrize("stored", ["newer", "pickle", "malicious", "damaged"])
def test_a_state_this_code_cannot_read_is_refused_and_the_chunk_processed_fresh(tmp_path, uploads, caplog, stored):
    marker = tmp_path / "pwned"
    db, settings, ids = _database(tmp_path, stored, uploads)
    try:
        processing.PROCESSORS.clear()
        assert process_batch(db=db, settings=settings, batch_id=ids[0]).status == "done"  # the whole trip: a run
        good = _state(db)
        bad = {"newer": _newer_record(good), "pickle": pickle.dumps({"an": "old state"}),
               "malicious": pickle.dumps(_Shell(marker)), "damaged": good[:-7]}[stored]
        _set_state(db, bad)
        with db.session() as s:  # one more chunk of the trip arrives
            doc = dict(uploads[-1], seq=len(uploads), batch_id="00000000-0000-4000-8000-00000000abcd")
            store_docs(s, "vehicle-0", [doc])
        processing.PROCESSORS.clear()
        with caplog.at_level(logging.WARNING, logger="roadahead.worker"):
            outcome = process_batch(db=db, settings=settings, batch_id=doc["batch_id"])
        assert outcome.status == "done", outcome
        reasons = [r.getMessage() for r in caplog.records if "stored state refused" in r.getMessage()]
        assert not marker.exists()  # the stored bytes were never unpickled
        newer = f"trip state version {STATE_VERSION + 1}; this code reads version {STATE_VERSION}"
        want = {"newer": newer, "pickle": "not a packed trip state",
                "malicious": "not a packed trip state", "damaged": "a damaged trip state"}[stored]
        assert len(reasons) == 1 and want in reasons[0], reasons
        tp = load_processor(_state(db))  # a fresh state, of this chunk alone, stored as a record
        assert tp.samples == len(doc["corners"]["FL"]["deflection_m"])
    finally:
        db.dispose()
