"""Shared fixtures for the service tests: real SQLite databases, the app, a real server on a loopback port.

Every module gets its own freshly migrated SQLite database (Alembic, as in
production), its own random admin token and the embedded worker (threads in
the API process). ``live_server`` runs ``uvicorn app.main:create_app
--factory`` as a child process on a free 127.0.0.1 port, configured only
through ``ROADAHEAD_*`` environment variables, as a deployment would be.

``ROADAHEAD_REQUIRE_SERVICES=1`` turns a missing PostgreSQL or Redis from a
skip into a failure (CI sets it where those services run): see
:func:`require_service`.
"""

from __future__ import annotations

import gzip
import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlsplit

import httpx
import pytest
from fastapi.testclient import TestClient

from estimator.vehicle import THESIS_QUARTER_CAR, QuarterCar, VehicleModel

ROOT = Path(__file__).resolve().parents[1]
TERMINAL = ("done", "failed")

POSTGRES_URL = os.environ.get("ROADAHEAD_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres")
REDIS_URL = os.environ.get("ROADAHEAD_TEST_REDIS_URL", "redis://127.0.0.1:6379/0")


# --------------------------------------------------------------------------- outside services


def _require_services() -> bool:
    return os.environ.get("ROADAHEAD_REQUIRE_SERVICES", "").strip().lower() in ("1", "true", "yes")


def _reachable(name: str, url: str) -> str | None:
    """None if the service answers, else why not."""
    try:
        if name.lower().startswith("postgres"):
            from sqlalchemy import create_engine, text

            from app.db import normalize_url

            engine = create_engine(normalize_url(url), connect_args={"connect_timeout": 3})
            try:
                with engine.connect() as conn:
                    conn.execute(text("SELECT 1"))
            finally:
                engine.dispose()
        elif name.lower() == "redis":
            import redis

            client = redis.Redis.from_url(url, socket_connect_timeout=3, socket_timeout=3)
            try:
                client.ping()
            finally:
                client.close()
        else:
            parts = urlsplit(url)
            with socket.create_connection((parts.hostname or "127.0.0.1", parts.port or 80), timeout=3):
                pass
    except Exception as exc:  # any failure means "not reachable"
        return f"{type(exc).__name__}: {exc}"
    return None


def require_service(name: str, url: str) -> str:
    """``url`` if the service ``name`` ("postgresql", "redis", or any TCP service) answers.

    If it does not: ``pytest.fail`` when ``ROADAHEAD_REQUIRE_SERVICES=1``
    (CI, where the service must be there), else ``pytest.skip``.
    """
    why = _reachable(name, url)
    if why is not None:
        msg = f"{name} at {url} is not reachable ({why})"
        if _require_services():
            pytest.fail(msg + "; ROADAHEAD_REQUIRE_SERVICES=1 requires it", pytrace=False)
        pytest.skip(msg + " (set ROADAHEAD_REQUIRE_SERVICES=1 to fail instead)")
    return url


# --------------------------------------------------------------------------- databases and settings


@contextmanager
def fresh_postgres_url(prefix: str = "roadahead_test"):
    """A new, empty PostgreSQL database on ``ROADAHEAD_TEST_POSTGRES_URL``'s server, dropped afterwards.

    Unreachable: skipped, or failed with ``ROADAHEAD_REQUIRE_SERVICES=1`` (:func:`require_service`).
    """
    import sqlalchemy as sa

    require_service("postgresql", POSTGRES_URL)
    admin = sa.create_engine(POSTGRES_URL, isolation_level="AUTOCOMMIT")
    name = f"{prefix}_{uuid.uuid4().hex[:8]}"
    with admin.connect() as c:
        c.execute(sa.text(f'CREATE DATABASE "{name}"'))
    try:
        yield POSTGRES_URL.rsplit("/", 1)[0] + "/" + name
    finally:
        with admin.connect() as c:
            c.execute(sa.text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


def fresh_sqlite_url(directory: Path, name: str = "roadahead.db") -> str:
    """A new SQLite database in ``directory``, migrated to head by Alembic."""
    from app import migrate

    url = f"sqlite:///{directory / name}"
    migrate.upgrade(url)
    return url


#: The tests' batches carry fixed dates (December 2026), so that their ids and the times they check are the
#: same in every run; the service's bound on a batch's age (365 days by default) would refuse them a year on.
#: tests/test_input_bounds.py checks that bound with its default.
TEST_MAX_BATCH_AGE_DAYS = 36500


def database_with_vehicle(path: Path, vehicle_id: str = "v1"):
    """A migrated SQLite database at ``path`` with the thesis car registered (its observer designed) and
    one vehicle ``vehicle_id`` of it; ``(url, Database)``. For tests that drive processing directly."""
    from app import migrate
    from app.db import Database
    from app.vehicles.models import Vehicle
    from app.vehicles.service import register_model as register_model_row

    url = f"sqlite:///{path}"
    migrate.upgrade(url)
    db = Database(url)
    with db.session() as s:
        model = register_model_row(session=s, body=VehicleModel("thesis", THESIS_QUARTER_CAR,
                                                                THESIS_QUARTER_CAR).to_dict())
        s.add(Vehicle(id=vehicle_id, vehicle_model_id=model.id, label="car"))
        s.commit()
    return url, db


def make_settings(database_url: str, admin_token: str | None, **overrides):
    """Test settings: embedded worker (no broker even if the environment names one), fast sweep."""
    from app.settings import Settings

    values = dict(database_url=database_url, admin_token=admin_token, broker_url=None, chunk_wait_s=2.0,
                  sweep_interval_s=0.5, worker_threads=2, max_batch_age_days=TEST_MAX_BATCH_AGE_DAYS)
    values.update(overrides)
    return Settings(**values)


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


# --------------------------------------------------------------------------- API helpers


def bearer(token: str) -> dict:
    return {"Authorization": f"Bearer {token}"}


@dataclass
class RegisteredVehicle:
    id: str
    token: str
    model_id: str
    car: QuarterCar = field(repr=False)

    @property
    def headers(self) -> dict:
        return bearer(self.token)


def register_model(client, admin_token: str, *, name: str = "thesis", car: QuarterCar = THESIS_QUARTER_CAR,
                   rear: QuarterCar | None = None) -> str:
    body = VehicleModel(name, car, rear or car).to_dict()
    r = client.post("/v1/vehicle-models", json=body, headers=bearer(admin_token))
    assert r.status_code == 201, r.text
    return r.json()["id"]


def register_vehicle(client, admin_token: str, *, label: str = "car", car: QuarterCar = THESIS_QUARTER_CAR,
                     model_id: str | None = None) -> RegisteredVehicle:
    """Register a vehicle (and a model for ``car`` unless ``model_id`` is given); its token is ``.token``."""
    model_id = model_id or register_model(client, admin_token, name=f"model-{label}", car=car)
    r = client.post("/v1/vehicles", json={"vehicle_model_id": model_id, "label": label}, headers=bearer(admin_token))
    assert r.status_code == 201, r.text
    body = r.json()
    return RegisteredVehicle(id=body["id"], token=body["token"], model_id=model_id, car=car)


def post_batch(client, token: str, batch: dict, *, gzip_body: bool = False):
    data = json.dumps(batch).encode()
    headers = {**bearer(token), "Content-Type": "application/json"}
    if gzip_body:
        data = gzip.compress(data, compresslevel=5)
        headers["Content-Encoding"] = "gzip"
    return client.post("/v1/batches", content=data, headers=headers)


def wait_done(client, token: str, batch_ids, timeout: float = 60.0, *, allow_failed: bool = False) -> dict:
    """Poll ``GET /v1/batches/{id}`` until every batch is done (or failed); ``{batch_id: body}``.

    Fails the test if any batch is still queued/processing after ``timeout``
    seconds, or (unless ``allow_failed``) if any ended ``failed``.
    """
    pending = list(dict.fromkeys(batch_ids))
    out: dict = {}
    deadline = time.monotonic() + timeout
    while pending:
        still = []
        for bid in pending:
            r = client.get(f"/v1/batches/{bid}", headers=bearer(token))
            assert r.status_code == 200, r.text
            body = r.json()
            if body["status"] in TERMINAL:
                out[bid] = body
            else:
                still.append(bid)
        pending = still
        if pending:
            if time.monotonic() > deadline:
                pytest.fail(f"{len(pending)} batch(es) not processed after {timeout} s: {pending[:5]}")
            time.sleep(0.2)
    if not allow_failed:
        failed = {b: v["error"] for b, v in out.items() if v["status"] == "failed"}
        assert not failed, f"batches failed: {failed}"
    return out


# --------------------------------------------------------------------------- a real server


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class LiveServer:
    url: str
    admin_token: str
    database_url: str
    log_path: Path
    process: subprocess.Popen = field(repr=False)

    def log_tail(self, n: int = 40) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""

    def stop(self, timeout: float = 20.0) -> None:
        """SIGTERM (uvicorn shuts down and runs the lifespan's cleanup), then SIGKILL if it hangs."""
        if self.process.poll() is not None:
            return
        self.process.send_signal(signal.SIGTERM)
        try:
            self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(5)


def start_live_server(directory: Path, *, admin_token: str | None = None, ready_timeout: float = 60.0,
                      **env_overrides) -> LiveServer:
    """A fresh migrated SQLite database and ``uvicorn app.main:create_app --factory`` serving it.

    ``env_overrides``: settings by field name (``chunk_wait_s=120``) set as
    ``ROADAHEAD_<NAME>`` in the child's environment.
    """
    directory.mkdir(parents=True, exist_ok=True)
    admin_token = admin_token or secrets.token_hex(16)
    db_url = fresh_sqlite_url(directory)
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROADAHEAD_")}
    values = dict(database_url=db_url, admin_token=admin_token, chunk_wait_s=2.0, sweep_interval_s=0.5,
                  worker_threads=2, max_batch_age_days=TEST_MAX_BATCH_AGE_DAYS)
    values.update(env_overrides)
    env.update({f"ROADAHEAD_{k.upper()}": str(v) for k, v in values.items()})
    log_path = directory / "server.log"
    last_error = ""
    for _attempt in range(3):  # the port is free when picked; another process could take it first
        port = free_port()
        with open(log_path, "ab") as log:
            proc = subprocess.Popen(
                [sys.executable, "-m", "uvicorn", "app.main:create_app", "--factory", "--host", "127.0.0.1",
                 "--port", str(port), "--log-level", "warning", "--no-access-log"],
                cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
        server = LiveServer(f"http://127.0.0.1:{port}", admin_token, db_url, log_path, proc)
        deadline = time.monotonic() + ready_timeout
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                if httpx.get(server.url + "/readyz", timeout=2.0).status_code == 200:
                    return server
            except httpx.TransportError:
                pass
            time.sleep(0.1)
        last_error = server.log_tail()
        server.stop()
    raise RuntimeError(f"the live server did not become ready:\n{last_error}")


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
