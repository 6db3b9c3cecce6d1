"""The request guard meets the database's faults: a token lookup that cannot reach the database is a 503.

The guard (``app.guard``, issue 9) authenticates a body-taking request before the app reads its body,
in an ASGI middleware; the 503 for a database that cannot serve (``app.problems``: a lost connection,
a full disk; issue 9 too) is an exception handler of the app, which a middleware's exception never
reaches (Starlette's ``ExceptionMiddleware`` sits inside the user middlewares). A POST while PostgreSQL
is unreachable answered 500 "internal error"; a GET (the token checked by a dependency) 503. Both must
say 503 with ``Retry-After``. The database is made unreachable by pointing the app at a closed port.
"""

from __future__ import annotations

import uuid

import pytest
from fastapi.testclient import TestClient

from app import migrate
from app.db import Database
from tests.factories.batches import short_trip_batches
from tests.factories.processes import free_port
from tests.factories.service import make_settings, post_batch, register_vehicle
from tests.factories.services import fresh_postgres_url


@pytest.fixture
def pg_app():
    from app.main import create_app

    with fresh_postgres_url("roadahead_guard") as url:
        migrate.upgrade(url)
        admin = uuid.uuid4().hex
        app = create_app(make_settings(url, admin, sweep_interval_s=60.0))
        with TestClient(app, raise_server_exceptions=False) as c:  # as a server answers: no re-raise
            c.vehicle = register_vehicle(c, admin)
            yield c, app


def _assert_503(r) -> None:
    assert r.status_code == 503, r.text
    assert r.headers["content-type"].split(";")[0] == "application/problem+json"
    assert int(r.headers["retry-after"]) > 0
    assert "database connection lost" in r.json()["detail"]


def test_an_unreachable_database_is_503_before_the_body_too(pg_app):
    c, app = pg_app
    doc = short_trip_batches("t-db-down")[0]
    doc["batch_id"] = str(uuid.uuid4())
    reachable = app.state.db
    down = Database(f"postgresql://postgres@127.0.0.1:{free_port()}/roadahead")
    app.state.db = down
    try:
        _assert_503(c.get("/v1/segments", headers=c.vehicle.headers))  # the token read by a dependency
        _assert_503(post_batch(c, c.vehicle.token, doc))  # ... and by the guard, before the body
    finally:
        app.state.db = reachable
        down.dispose()
    assert post_batch(c, c.vehicle.token, doc).status_code == 202
