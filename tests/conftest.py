"""Fixtures for every folder of tests/: real SQLite databases, the app, a real server on a loopback port.

Every module gets its own freshly migrated SQLite database (Alembic, as in
production), its own random admin token and the embedded worker (threads in
the API process). ``live_server`` runs ``uvicorn app.main:create_app
--factory`` as a child process on a free 127.0.0.1 port, configured only
through ``ROADAHEAD_*`` environment variables, as a deployment would be.
The helpers these are made of, and that tests and benchmarks call directly,
are in ``tests/factories``.

``ROADAHEAD_REQUIRE_SERVICES=1`` turns a missing PostgreSQL or Redis from a
skip into a failure (CI sets it where those services run): see
:func:`tests.factories.services.require_service`.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from tests.factories.processes import LiveServer, start_live_server
from tests.factories.service import fresh_sqlite_url, make_settings
from tests.factories.services import migrated_postgres_url

# --------------------------------------------------------------------------- the app in process


@pytest.fixture(scope="module")
def admin_token() -> str:
    return secrets.token_hex(16)  # 32 random characters


@pytest.fixture(scope="module")
def database_url(tmp_path_factory) -> str:
    return fresh_sqlite_url(tmp_path_factory.mktemp("db"))


@pytest.fixture(scope="module")
def settings_overrides() -> dict:
    """Override in a test module to change the settings of its ``client``."""
    return {}


@pytest.fixture(scope="module")
def settings(database_url, admin_token, settings_overrides):
    return make_settings(database_url, admin_token, **settings_overrides)


@pytest.fixture(scope="module")
def client(settings):
    """The app in process; ``with`` runs the lifespan (database, worker threads, sweep)."""
    from app.main import (
        create_app,  # imported here: a broken app must not stop the estimator's tests
    )

    with TestClient(create_app(settings)) as c:
        yield c


# --------------------------------------------------------------------------- a real server


@pytest.fixture(scope="module")
def live_server_factory(tmp_path_factory):
    """``start(**settings) -> LiveServer``: each call a new server on a new database; all stopped at the end."""
    servers: list[LiveServer] = []

    def start(**env_overrides) -> LiveServer:
        server = start_live_server(tmp_path_factory.mktemp("live"), **env_overrides)
        servers.append(server)
        return server

    yield start
    for s in servers:
        s.stop()


@pytest.fixture(scope="module")
def live_server(live_server_factory) -> LiveServer:
    """One real server for the module; ``.url`` is its base URL, ``.admin_token`` its admin token."""
    return live_server_factory()


@pytest.fixture
def pg_url():
    """A fresh PostgreSQL database migrated to head; its SQLAlchemy URL. Dropped afterwards."""
    with migrated_postgres_url() as url:
        yield url


# --------------------------------------------------------------------------- fast and whole runs

#: Where the tests that run the service as a whole live (live servers, real brokers, a built wheel, long simulated
#: fleets): each is marked ``integration``, which ``make test`` runs and ``make test-fast`` (unit and contract tests)
#: leaves out. The map's browser tests mark themselves (tests/browser also holds quick checks of the page).
E2E = Path(__file__).resolve().parent / "e2e"


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.resolve().is_relative_to(E2E):
            item.add_marker(pytest.mark.integration)


@pytest.fixture(scope="session", autouse=True)
def _design_cache_in_a_temp_dir(tmp_path_factory):
    """The CLI's observer-design cache (estimator.design_cache) in the run's temp folder, not ~/.cache:
    set in the environment, so the CLI run in process and the subprocesses the tests start both use it."""
    old = os.environ.get("ROADAHEAD_CACHE_DIR")
    os.environ["ROADAHEAD_CACHE_DIR"] = str(tmp_path_factory.mktemp("design-cache"))
    yield
    if old is None:
        os.environ.pop("ROADAHEAD_CACHE_DIR", None)
    else:
        os.environ["ROADAHEAD_CACHE_DIR"] = old
