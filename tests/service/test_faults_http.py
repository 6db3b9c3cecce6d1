"""Faults that stay clear at the HTTP edge: a full or read-only database, an unreachable broker.

SQLite simulates the storage faults with its own switches, set on every connection of the app's
engine: ``PRAGMA max_page_count`` at the file's current size (a write that needs a new page gets
SQLITE_FULL, "database or disk is full", as on a full disk) and ``PRAGMA query_only`` (SQLITE_READONLY,
as for a read-only file; the tests run as root here, for whom file modes do not make a file read-only).
The broker is a Redis URL on a port nothing listens on.
"""

from __future__ import annotations

import uuid

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event

from tests.factories.batches import short_trip_batches
from tests.factories.processes import free_port
from tests.factories.service import fresh_sqlite_url, make_settings, post_batch, register_vehicle


def _pragma_on_every_connection(app, pragma: str):
    """Run ``pragma`` on every new connection of the app's engine, and make every connection new."""
    db = app.state.db

    def on_connect(dbapi_conn, _record):
        cur = dbapi_conn.cursor()
        cur.execute(pragma)
        cur.close()

    event.listen(db.engine, "connect", on_connect)
    db.engine.dispose()
    db.drop_loop_connection()
    return lambda: (event.remove(db.engine, "connect", on_connect), db.engine.dispose(), db.drop_loop_connection())


def _page_count(app) -> int:
    with app.state.db.engine.connect() as conn:
        return conn.exec_driver_sql("PRAGMA page_count").scalar()


def _assert_503(r, reason: str) -> None:
    assert r.status_code == 503, r.text
    assert r.headers["content-type"].split(";")[0] == "application/problem+json"
    assert int(r.headers["retry-after"]) > 0
    body = r.json()
    assert body["status"] == 503 and reason in body["detail"] and body["title"]


@pytest.fixture
def app_client(tmp_path):
    from app.main import create_app

    admin = uuid.uuid4().hex
    settings = make_settings(fresh_sqlite_url(tmp_path), admin, sweep_interval_s=60.0)
    app = create_app(settings)
    with TestClient(app) as c:
        c.app_ = app
        c.vehicle = register_vehicle(c, admin)
        yield c


def _new_batch(trip: str) -> dict:
    doc = short_trip_batches(trip)[0]
    doc["batch_id"] = str(uuid.uuid4())
    return doc


@pytest.mark.parametrize("fault", ["disk full", "read-only database"])
def test_a_storage_fault_answers_503_and_readyz_not_ready_while_it_lasts(app_client, fault):
    c, app = app_client, app_client.app_
    assert c.get("/readyz").status_code == 200
    pragma = f"PRAGMA max_page_count={_page_count(app)}" if fault == "disk full" else "PRAGMA query_only=ON"
    lift = _pragma_on_every_connection(app, pragma)
    doc = _new_batch(f"t-{fault}")
    try:
        _assert_503(post_batch(c, c.vehicle.token, doc), fault)
        ready = c.get("/readyz")
        assert ready.status_code == 503 and ready.json()["checks"]["storage"] == fault, ready.text
        assert c.get("/readyz").json()["checks"]["storage"] == fault  # still, while it lasts
    finally:
        lift()
    ready = c.get("/readyz")
    assert ready.status_code == 200, ready.text
    assert post_batch(c, c.vehicle.token, doc).status_code == 202  # nothing of the refused one was kept
    assert c.get(f"/v1/batches/{doc['batch_id']}", headers=c.vehicle.headers).status_code == 200


def test_an_unreachable_broker_still_answers_202_and_counts_it(tmp_path):
    from app.main import create_app

    admin = uuid.uuid4().hex
    settings = make_settings(fresh_sqlite_url(tmp_path), admin, broker_url=f"redis://127.0.0.1:{free_port()}/7",
                             sweep_interval_s=60.0)
    with TestClient(create_app(settings)) as c:
        v = register_vehicle(c, admin)
        doc = _new_batch("t-broker-down")
        r = post_batch(c, v.token, doc)
        assert r.status_code == 202, r.text
        assert r.json() == {"batch_id": doc["batch_id"], "status": "queued",
                            "status_url": f"/v1/batches/{doc['batch_id']}"}
        stored = c.get(f"/v1/batches/{doc['batch_id']}", headers=v.headers).json()
        assert stored["status"] == "queued"  # durably stored: the sweep dispatches it once the broker is back
        metrics = c.get("/metrics").text
        assert "roadahead_dispatch_failures_total 1.0" in metrics, metrics[:2000]
        ready = c.get("/readyz")
        assert ready.status_code == 503 and "unreachable" in ready.json()["checks"]["worker"]


@pytest.fixture
def tiny_tmpfs(tmp_path):
    """A 4 MiB tmpfs mounted for the test (root only; skipped where mounting is not allowed)."""
    import os
    import subprocess

    mnt = tmp_path / "tiny"
    mnt.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mnt)],
                                           capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_a_really_full_disk_answers_503_until_space_is_freed(tiny_tmpfs):
    """The same with a real ENOSPC: the database on a tiny tmpfs, filled up by another file."""
    from app.main import create_app

    admin = uuid.uuid4().hex
    settings = make_settings(fresh_sqlite_url(tiny_tmpfs), admin, sweep_interval_s=60.0)
    filler = tiny_tmpfs / "filler"
    with TestClient(create_app(settings)) as c:
        v = register_vehicle(c, admin)
        with open(filler, "wb", buffering=0) as f:  # every free byte taken (unbuffered: close has nothing to flush)
            block = b"\0" * 65536
            try:
                while True:
                    f.write(block)
            except OSError:
                pass
            try:
                while True:
                    f.write(b"\0")  # the last partial block too
            except OSError:
                pass
        doc = _new_batch("t-enospc")
        _assert_503(post_batch(c, v.token, doc), "disk full")
        ready = c.get("/readyz")
        assert ready.status_code == 503 and ready.json()["checks"]["storage"] == "disk full", ready.text
        filler.unlink()
        assert c.get("/readyz").status_code == 200
        assert post_batch(c, v.token, doc).status_code == 202
