"""The app for tests: settings, migrated databases with vehicles and batches, and the HTTP API as a client calls it.

The API helpers take any client with httpx's interface: starlette's ``TestClient`` (the app in process) or an
``httpx.Client`` on a live server's URL.
"""

from __future__ import annotations

import gzip
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from estimator.vehicle import THESIS_QUARTER_CAR, QuarterCar, VehicleModel

TERMINAL = ("done", "failed")


def fresh_sqlite_url(directory: Path, name: str = "roadahead.db") -> str:
    """A new SQLite database in ``directory``, migrated to head by Alembic."""
    from app import migrate

    url = f"sqlite:///{directory / name}"
    migrate.upgrade(url)
    return url


#: The tests' batches carry fixed dates (December 2026), so that their ids and the times they check are the
#: same in every run; the service's bound on a batch's age (365 days by default) would refuse them a year on.
#: tests/contract/test_input_bounds.py checks that bound with its default.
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
    """Test settings: embedded worker (no broker even if the environment names one), fast sweep.

    The worker in threads of this process (``embedded_worker="thread"``): no child process started for each
    test's app, and a test's patches reach the processing. The live servers (``tests.factories.processes``) and
    ``tests/service/test_worker_processes.py`` run the default, child processes.
    """
    from app.settings import Settings

    values = dict(database_url=database_url, admin_token=admin_token, broker_url=None, chunk_wait_s=2.0,
                  sweep_interval_s=0.5, worker_threads=2, max_batch_age_days=TEST_MAX_BATCH_AGE_DAYS,
                  embedded_worker="thread")
    values.update(overrides)
    return Settings(**values)


class DispatchRecorder:
    """A dispatcher for ``sweep_once`` that only records the batch ids it is given, in order."""

    def __init__(self):
        self.ids: list[str] = []

    def dispatch(self, batch_id: str, *, delay_s: float | None = None) -> None:
        self.ids.append(batch_id)


def insert_vehicle_rows(conn, created_at: str = "2026-12-13 10:00:00") -> None:
    """Vehicle model ``m1`` and its vehicle ``v1`` written in SQL on ``conn``: for a database at an older
    revision, where the models of this code (and registration) do not fit the tables."""
    import sqlalchemy as sa

    conn.execute(sa.text("INSERT INTO vehicle_models (id, name, body, created_at) VALUES ('m1', 'm', '{}', :t)"),
                 {"t": created_at})
    conn.execute(sa.text("INSERT INTO vehicles (id, vehicle_model_id, label, created_at) VALUES ('v1', 'm1', '', :t)"),
                 {"t": created_at})


def store_docs(session, vehicle_id: str, docs) -> list[str]:
    """Store each v1 batch document of ``docs`` for ``vehicle_id`` as ``POST /v1/batches`` does; their ids."""
    from app.batches.service import store_batch
    from app.contract.validation import validate_batch

    for doc in docs:
        store_batch(session=session, vehicle_id=vehicle_id, raw=json.dumps(doc).encode(), parsed=validate_batch(doc))
    return [doc["batch_id"] for doc in docs]


def database_with_uploads(path: Path, vehicles: dict[str, tuple[str, dict]], uploads):
    """A migrated SQLite database at ``path`` for processing batches directly; ``(Database, Settings, batch ids)``.

    ``vehicles``: vehicle id -> (label, vehicle model body), each model registered (its observers designed)
    and the vehicle added under that fixed id (no tokens: nothing authenticates), so that rows compare
    across databases. ``uploads``: (vehicle id, v1 batch document) pairs, stored in that order. The ids are
    in (vehicle, trip, seq) order. The settings: embedded, no chunk wait.
    """
    from sqlalchemy import select

    from app import migrate
    from app.batches.models import Batch
    from app.db import Database
    from app.settings import Settings
    from app.vehicles.models import Vehicle
    from app.vehicles.service import register_model as register_model_row

    url = f"sqlite:///{path}"
    migrate.upgrade(url)
    db = Database(url)
    settings = Settings(database_url=url, admin_token=None, broker_url=None, chunk_wait_s=0.0)
    with db.session() as s:
        for vehicle_id, (label, body) in vehicles.items():
            row = register_model_row(session=s, body=body)
            s.add(Vehicle(id=vehicle_id, vehicle_model_id=row.id, label=label))
        s.commit()
        for vehicle_id, doc in uploads:
            store_docs(s, vehicle_id, [doc])
        ids = list(s.scalars(select(Batch.batch_id).order_by(Batch.vehicle_id, Batch.trip_id, Batch.seq)))
    return db, settings, ids


# --------------------------------------------------------------------------- the HTTP API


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
