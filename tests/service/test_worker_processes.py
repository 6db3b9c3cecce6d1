"""The embedded worker in child processes (``embedded_worker="process"``, the default; app/worker/processes.py).

The batches are processed in a child of the API process, by spawn; the read model sees the child's commits
as its own; a trip's chunks go to one child; a child killed between batches is replaced and nothing is
lost; the children stop with the app, and exit when the API process is killed.
"""

from __future__ import annotations

import os
import signal
import time

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text

from tests.factories.batches import short_trip_batches
from tests.factories.processes import child_pids, start_live_server
from tests.factories.service import fresh_sqlite_url, make_settings, post_batch, register_vehicle, wait_done

pytestmark = pytest.mark.timeout(180)

ADMIN = "admin-token-for-worker-processes"


def _app(tmp_path, **overrides):
    from app.main import create_app

    return create_app(make_settings(fresh_sqlite_url(tmp_path), ADMIN, embedded_worker="process", **overrides))


def _claimed_by(url: str) -> dict[str, str]:
    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            return dict(conn.execute(text("SELECT batch_id, claimed_by FROM batches")).all())
    finally:
        engine.dispose()


def test_batches_are_processed_in_a_child_process_and_the_read_model_sees_them(tmp_path):
    app = _app(tmp_path, worker_threads=2)
    with TestClient(app) as c:
        dispatcher, db = c.app.state.dispatcher, c.app.state.db
        assert dispatcher.processes is not None and dispatcher.processes.pids() == []  # none until a batch comes
        car = register_vehicle(c, ADMIN)
        seq0 = db.write_seq
        docs = short_trip_batches("proc-a", duration_s=8.0) + short_trip_batches("proc-b", duration_s=8.0)
        ids = [post_batch(c, car.token, d).json()["batch_id"] for d in docs]
        wait_done(c, car.token, ids, timeout=120.0)
        pids = dispatcher.processes.pids()
        assert 1 <= len(pids) <= 2 and os.getpid() not in pids
        by = _claimed_by(db.url)
        workers = {by[b] for b in ids}
        # claimed_by is host:pid of the process that processed the batch: a child, never the API process
        assert all(int(w.rsplit(":", 1)[1]) in pids for w in workers), (workers, pids)
        for trip in ("proc-a", "proc-b"):  # a trip's chunks in one child (its trip processors live there)
            trip_ids = [i for i, d in zip(ids, docs, strict=True) if d["trip_id"] == trip]
            assert len({by[b] for b in trip_ids}) == 1, trip
        # the child's commits moved this process's write_seq (this process committed nothing the read model
        # watches), which the model checks on every request: it reads them at once, not after refresh_s
        assert db.write_seq != seq0
        listed = c.get("/v1/segments", params={"bbox": "-180,-90,180,90"},
                       headers={"Authorization": f"Bearer {car.token}"})
        assert listed.status_code == 200 and listed.json()["features"], listed.text
    assert dispatcher.processes.pids() == []  # stopped with the app
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_a_child_killed_between_batches_is_replaced_and_nothing_is_lost(tmp_path):
    # no sweep within the test's wait: the batches sent to the dead child must reach a new one at once
    app = _app(tmp_path, worker_threads=1, sweep_interval_s=3600.0)
    with TestClient(app) as c:
        processes = c.app.state.dispatcher.processes
        car = register_vehicle(c, ADMIN)
        first, *rest = short_trip_batches("proc-kill", duration_s=8.0)
        wait_done(c, car.token, [post_batch(c, car.token, first).json()["batch_id"]], timeout=120.0)
        (pid,) = processes.pids()
        os.kill(pid, signal.SIGKILL)
        ids = [post_batch(c, car.token, d).json()["batch_id"] for d in rest]
        done = wait_done(c, car.token, ids, timeout=60.0)
        assert {b["status"] for b in done.values()} == {"done"}
        (new_pid,) = processes.pids()
        assert new_pid != pid and processes.replaced == 1


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has exited
    except OSError:
        return False


def test_the_children_of_a_killed_api_process_exit(tmp_path):
    import httpx

    server = start_live_server(tmp_path / "live", admin_token=ADMIN, worker_threads=1)
    try:
        with httpx.Client(base_url=server.url, timeout=30) as c:
            car = register_vehicle(c, ADMIN)
            ids = [post_batch(c, car.token, d).json()["batch_id"] for d in short_trip_batches("orphan", 4.0)]
            wait_done(c, car.token, ids, timeout=120.0)
        kids = child_pids(server.process.pid)
        assert kids, "the worker's child process"
        server.process.kill()  # SIGKILL: no lifespan shutdown, nothing tells the children
        server.process.wait(10)
        deadline = time.monotonic() + 10
        while any(_alive(k) for k in kids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(k) for k in kids)
    finally:
        server.stop()


def test_the_claims_of_a_child_killed_mid_batch_are_taken_over_at_once(tmp_path):
    import sqlite3

    # stuck_after_s far beyond the test's wait: only the immediate take-over can make the batches done in time
    app = _app(tmp_path, worker_threads=1, stuck_after_s=3600.0, retry_base_s=0.2, dispatch_delay_s=0.0)
    with TestClient(app) as c:
        processes = c.app.state.dispatcher.processes
        car = register_vehicle(c, ADMIN)
        path = c.app.state.db.url.removeprefix("sqlite:///")
        lost: list[str] = []
        for attempt in range(8):  # until a kill lands while a batch is being processed (the runs are short)
            ids = [post_batch(c, car.token, d).json()["batch_id"]
                   for d in short_trip_batches(f"mid-{attempt}", duration_s=40.0)]
            conn = sqlite3.connect(path, timeout=10)
            try:
                deadline = time.monotonic() + 30
                row = None
                while row is None and time.monotonic() < deadline:
                    row = conn.execute("SELECT claimed_by FROM batches WHERE status = 'processing'").fetchone()
                if row is None:
                    continue
                os.kill(int(row[0].rsplit(":", 1)[1]), signal.SIGKILL)
                lost = [b for (b,) in conn.execute("SELECT batch_id FROM batches WHERE status = 'processing' "
                                                   "AND claimed_by = ?", (row[0],))]
            finally:
                conn.close()
            wait_done(c, car.token, ids, timeout=60.0)  # well before stuck_after_s
            if lost:
                break
        assert lost, "no kill landed while a batch was being processed"
        by_id = {b: c.get(f"/v1/batches/{b}", headers={"Authorization": f"Bearer {car.token}"}).json()
                 for b in lost}
        assert all(v["status"] == "done" and v["attempts"] >= 2 for v in by_id.values()), by_id
        assert all("lost mid-batch" in (v.get("last_error") or "") for v in by_id.values()), by_id
        assert processes.replaced >= 1
