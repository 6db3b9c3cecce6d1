"""Observer designs are synthesised at registration, stored, and only discretised by workers (issue 9).

Syntheses are counted (``estimator.observer.synthesis_count``), not timed.
"""

from __future__ import annotations

import copy
import threading
import uuid
from datetime import UTC, datetime

import numpy as np
import pytest
import sqlalchemy as sa
from sqlalchemy import delete, select

from app import migrate
from app.batches.models import Batch
from app.batches.processing import PROCESSORS, process_batch
from app.db import Database, make_engine
from app.settings import Settings
from app.vehicles import designs
from app.vehicles.models import ObserverDesignRow, Vehicle
from app.vehicles.service import register_model
from estimator.chain import clear_chain_cache
from estimator.observer import ObserverDesign, SynthesisTimeout, synthesis_count
from estimator.vehicle import THESIS_QUARTER_CAR as CAR
from estimator.vehicle import VehicleModel
from roadahead_sim.fleet import simulate_fleet
from tests.factories.batches import noisy_corner
from tests.factories.service import bearer, store_docs
from tests.factories.services import fresh_postgres_url

REAR = CAR.perturbed(mass_factor=0.8, stiffness_factor=1.1)


def _forget_designs() -> None:
    """What a new worker process knows: nothing in memory."""
    clear_chain_cache()
    designs.MEMO.clear()
    PROCESSORS.clear()


@pytest.fixture
def fresh(tmp_path):
    url = f"sqlite:///{tmp_path / 'd.db'}"
    migrate.upgrade(url)
    db = Database(url)
    _forget_designs()
    yield db, Settings(database_url=url, admin_token=None, broker_url=None, chunk_wait_s=0.0)
    db.dispose()


def _register(db: Database, rear=REAR) -> tuple[str, str]:
    body = VehicleModel("m", CAR, rear or CAR).to_dict()
    if rear is None:
        del body["axles"]["rear"]
    with db.session() as s:
        row = register_model(session=s, body=body)
        vid = f"vehicle-{uuid.uuid4().hex[:6]}"
        s.add(Vehicle(id=vid, vehicle_model_id=row.id, label="v"))
        s.commit()
        return row.id, vid


def _rows(db: Database, model_id: str) -> dict[str, ObserverDesignRow]:
    with db.session() as s:
        rows = s.scalars(select(ObserverDesignRow).where(ObserverDesignRow.vehicle_model_id == model_id)).all()
        s.expunge_all()
        return {r.axle: r for r in rows}


def _trip(sample_rate_hz: float, seed: int) -> list[dict]:
    """A short drive, front-left and (a copy, other noise) rear-right corners, as v1 batches."""
    passes, _ = simulate_fleet(sections=(("C", 150.0),), passes_per_car=1, seed=seed, sample_rate_hz=sample_rate_hz,
                               cars=["thesis-sedan"])
    rng = np.random.default_rng(seed)
    out = copy.deepcopy(passes[0].batches)
    for b in out:
        fl = b["corners"]["FL"]
        b["corners"]["RR"] = noisy_corner(fl, rng)
    return out


def _process(db: Database, settings: Settings, vehicle_id: str, batches: list[dict]) -> None:
    with db.session() as s:
        store_docs(s, vehicle_id, batches)
    for doc in batches:
        out = process_batch(db=db, settings=settings, batch_id=doc["batch_id"])
        assert out.status in ("done", "skipped"), out
    with db.session() as s:
        status = s.scalars(select(Batch.status).where(Batch.batch_id.in_([b["batch_id"] for b in batches]))).all()
    assert set(status) == {"done"}


def test_registration_synthesises_and_stores_one_design_per_axle(fresh):
    db, _ = fresh
    n0 = synthesis_count()
    model_id, _vid = _register(db)
    assert synthesis_count() == n0 + 2  # front and rear differ
    rows = _rows(db, model_id)
    assert set(rows) == {"front", "rear"}
    for axle, car in (("front", CAR), ("rear", REAR)):
        row = rows[axle]
        assert row.kind == "hinf" and row.format_version == 1 and row.car_key == designs.car_key(car)
        design = ObserverDesign.from_dict(row.design)
        assert row.gamma == design.gamma > 0
        assert np.all(np.real(np.linalg.eigvals(design.a)) < 0)
    assert rows["front"].design != rows["rear"].design


def test_rear_omitted_shares_the_front_design(fresh):
    db, _ = fresh
    n0 = synthesis_count()
    model_id, _vid = _register(db, rear=None)
    assert synthesis_count() == n0 + 1
    rows = _rows(db, model_id)
    assert set(rows) == {"front", "rear"} and rows["front"].design == rows["rear"].design


def test_workers_discretise_the_stored_designs_and_never_synthesise(fresh):
    db, settings = fresh
    _model_id, vid = _register(db)
    _forget_designs()  # a worker process started after the registration
    n0 = synthesis_count()
    _process(db, settings, vid, _trip(500.0, seed=1))
    _process(db, settings, vid, _trip(250.0, seed=2))  # another rate: a discretisation, no synthesis
    assert synthesis_count() == n0


def test_a_model_without_a_stored_design_is_synthesised_once_and_stored(fresh):
    """A model registered before designs were stored (an upgraded database): the first worker makes them."""
    db, settings = fresh
    model_id, vid = _register(db)
    with db.session() as s:
        s.execute(delete(ObserverDesignRow))
        s.commit()
    _forget_designs()
    n0 = synthesis_count()
    _process(db, settings, vid, _trip(500.0, seed=3))
    _process(db, settings, vid, _trip(250.0, seed=4))
    assert synthesis_count() == n0 + 2  # front and rear, once each, whatever the rates
    assert set(_rows(db, model_id)) == {"front", "rear"}
    _forget_designs()  # another worker process
    _process(db, settings, vid, _trip(500.0, seed=5))
    assert synthesis_count() == n0 + 2


def test_threads_needing_one_missing_design_share_one_synthesis(fresh):
    db, _ = fresh
    _model_id, vid = _register(db)
    with db.session() as s:
        s.execute(delete(ObserverDesignRow))
        s.commit()
    _forget_designs()
    n0 = synthesis_count()
    start, got = threading.Barrier(2), []

    def need():
        with db.session() as s:
            start.wait()
            got.append(designs.axle_design(session=s, vehicle_id=vid, axle="front", car=CAR))

    threads = [threading.Thread(target=need) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(got) == 2 and got[0] is got[1]
    assert synthesis_count() == n0 + 1


def test_worker_synthesis_timeout_is_a_synthesis_timeout(fresh, monkeypatch):
    """At worker time a missing design's timeout is transient: SynthesisTimeout, nothing stored."""
    db, _ = fresh
    model_id, vid = _register(db)
    with db.session() as s:
        s.execute(delete(ObserverDesignRow))
        s.commit()
    _forget_designs()
    monkeypatch.setattr(designs, "SYNTHESIS_TIMEOUT_S", 0.0)
    with db.session() as s, pytest.raises(SynthesisTimeout):
        designs.axle_chain(session=s, vehicle_id=vid, axle="front", car=CAR, sample_rate_hz=500.0)
    assert _rows(db, model_id) == {}




@pytest.fixture(params=["sqlite", "postgresql"])
def empty_database(request, tmp_path):
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'u.db'}"
        return
    with fresh_postgres_url("roadahead_designs") as url:
        yield url


def test_upgrade_to_0004_keeps_models_and_adds_no_design(empty_database):
    """The migration runs no synthesis: a model stored before it has no design after it; down and up again."""
    url = empty_database
    migrate.upgrade(url, "0003")
    engine = make_engine(url)
    models = sa.table("vehicle_models", sa.column("id"), sa.column("name"), sa.column("body", sa.JSON),
                      sa.column("created_at", sa.DateTime(timezone=True)))
    with engine.begin() as c:
        c.execute(sa.insert(models).values(id="m-old", name="old", body=VehicleModel("old", CAR, CAR).to_dict(),
                                           created_at=datetime(2026, 12, 1, tzinfo=UTC)))
    migrate.upgrade(url)
    with engine.connect() as c:
        assert c.execute(sa.text("SELECT count(*) FROM observer_designs")).scalar() == 0
        assert c.execute(sa.text("SELECT name FROM vehicle_models")).scalar() == "old"
    migrate.downgrade(url, "0003")
    assert "observer_designs" not in sa.inspect(engine).get_table_names()
    with engine.connect() as c:
        assert c.execute(sa.text("SELECT count(*) FROM vehicle_models")).scalar() == 1
    engine.dispose()


# --------------------------------------------------------------------------- the HTTP edge


def test_unsynthesisable_model_is_422_with_reason_and_gamma(client, admin_token):
    tiny = CAR.perturbed(mass_factor=1e-9)  # 0.6 ug: SB10AD finds D21 rank-deficient
    r = client.post("/v1/vehicle-models", json=VehicleModel("tiny", tiny, CAR).to_dict(),
                    headers=bearer(admin_token))
    assert r.status_code == 422, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    body = r.json()
    assert "cannot be synthesised" in body["detail"] and "axles.front" in body["detail"]
    (err,) = body["errors"]
    assert err["path"] == "$.axles.front" and "gamma" in err and err["message"]


def test_synthesis_timeout_at_registration_is_503_with_retry_after(client, admin_token, monkeypatch):
    monkeypatch.setattr(designs, "SYNTHESIS_TIMEOUT_S", 0.0)
    r = client.post("/v1/vehicle-models", json=VehicleModel("slow", CAR, CAR).to_dict(), headers=bearer(admin_token))
    assert r.status_code == 503, r.text
    assert r.headers["retry-after"] == "30"
    assert r.headers["content-type"].startswith("application/problem+json")
    assert "did not finish within" in r.json()["detail"]
