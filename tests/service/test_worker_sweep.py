"""Workers sweep (PostgreSQL + Celery on Redis, database 7), one sweeper at a time.

The API stores batches while its broker is unreachable (a Redis URL on a closed port): each answers
202, nothing is published. No API runs afterwards; a Celery worker on a reachable Redis finds the
queued batches by its own sweep and processes them all. On PostgreSQL the sweep takes an advisory
lock: while another session holds it, a sweep does nothing.
"""

from __future__ import annotations

import secrets
import sys
import time
import uuid

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text

from tests.factories.batches import short_trip_batches
from tests.factories.processes import Stack, free_port, service_env
from tests.factories.service import DispatchRecorder, make_settings, post_batch, register_vehicle
from tests.factories.services import libpq_url

REDIS_DB7 = "redis://127.0.0.1:6379/7"  # this project's tests' Redis database on the shared server

pytestmark = pytest.mark.timeout(300)


@pytest.fixture
def redis7():
    import redis

    client = redis.Redis.from_url(REDIS_DB7, socket_timeout=2, socket_connect_timeout=2)
    try:
        client.ping()
    except Exception as exc:
        pytest.skip(f"Redis at {REDIS_DB7} unreachable: {exc}")
    try:
        yield REDIS_DB7
    finally:
        client.close()


def test_a_worker_sweeps_batches_the_api_could_not_publish(tmp_path, pg_url, redis7):
    from app.main import create_app

    admin = secrets.token_hex(16)
    settings = make_settings(pg_url, admin, broker_url=f"redis://127.0.0.1:{free_port()}/7",
                             sweep_interval_s=60.0)
    docs = short_trip_batches(f"sweep-{uuid.uuid4().hex[:6]}", duration_s=6.0)
    with TestClient(create_app(settings)) as c:
        v = register_vehicle(c, admin)
        for d in docs:
            assert post_batch(c, v.token, d).status_code == 202
        assert "roadahead_dispatch_failures_total 3.0" in c.get("/metrics").text
    engine = create_engine(pg_url)
    queue = f"roadahead-test-sweep-{uuid.uuid4().hex[:8]}"
    stack = Stack(tmp_path)
    try:
        with engine.connect() as conn:
            assert conn.execute(text("SELECT count(*) FROM batches WHERE status = 'queued'")).scalar() == len(docs)
        env = service_env(database_url=pg_url, broker_url=redis7, sweep_interval_s=1.0, chunk_wait_s=2.0,
                        celery_queue=queue, worker_name="sweeping-worker")
        stack.start("worker", [sys.executable, "-m", "celery", "-A", "app.worker.celery_app:celery", "worker",
                               "--loglevel=info", "--concurrency=1", "-Q", queue, "-n", f"sweep-{queue}@%h",
                               "--without-mingle", "--without-gossip", "--without-heartbeat"], env)
        deadline = time.monotonic() + 240  # a hang guard only
        while True:
            with engine.connect() as conn:
                counts = dict(conn.execute(text("SELECT status, count(*) FROM batches GROUP BY status")).all())
            if counts.get("done", 0) == len(docs):
                break
            if stack.procs["worker"].poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"{counts}\n{stack.log('worker')}")
            time.sleep(0.5)
        with engine.connect() as conn:
            by = set(conn.execute(text("SELECT claimed_by FROM batches")).scalars())
        assert by == {"sweeping-worker"}
    finally:
        stack.close()
        engine.dispose()
        import redis

        client = redis.Redis.from_url(redis7)
        client.delete(queue)
        client.close()


def test_one_sweeper_at_a_time_on_postgresql(pg_url):
    import psycopg

    from app.db import Database
    from app.worker.dispatch import SWEEP_LOCK_KEY, sweep_once

    db = Database(pg_url)
    settings = make_settings(pg_url, None)
    holder = psycopg.connect(libpq_url(pg_url), autocommit=True)
    try:
        holder.execute("SELECT pg_advisory_lock(%s)", (SWEEP_LOCK_KEY,))
        assert sweep_once(db=db, settings=settings, dispatcher=DispatchRecorder()) is None  # another process sweeps
        holder.execute("SELECT pg_advisory_unlock(%s)", (SWEEP_LOCK_KEY,))
        assert sweep_once(db=db, settings=settings, dispatcher=DispatchRecorder()) == 0  # its turn (nothing queued)
        # and it let go: another session gets the lock at once
        assert holder.execute("SELECT pg_try_advisory_lock(%s)", (SWEEP_LOCK_KEY,)).fetchone()[0] is True
    finally:
        holder.close()
        db.dispose()


def test_the_sweeper_keeps_the_lock_and_another_takes_over_when_it_goes(pg_url):
    from app.db import Database
    from app.worker.dispatch import SweepLeadership, sweep_once

    db_a, db_b = Database(pg_url), Database(pg_url)
    settings = make_settings(pg_url, None)
    a, b = SweepLeadership(db_a), SweepLeadership(db_b)
    try:
        assert sweep_once(db=db_a, settings=settings, dispatcher=DispatchRecorder(), leadership=a) == 0
        for _ in range(3):  # a keeps sweeping; b never does while a lives
            assert sweep_once(db=db_b, settings=settings, dispatcher=DispatchRecorder(), leadership=b) is None
            assert sweep_once(db=db_a, settings=settings, dispatcher=DispatchRecorder(), leadership=a) == 0
        a.release()  # a's process goes (its connection closes)
        assert sweep_once(db=db_b, settings=settings, dispatcher=DispatchRecorder(), leadership=b) == 0
        assert sweep_once(db=db_a, settings=settings, dispatcher=DispatchRecorder(), leadership=a) is None
    finally:
        a.release()
        b.release()
        db_a.dispose()
        db_b.dispose()
