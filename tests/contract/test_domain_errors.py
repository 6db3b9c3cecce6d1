"""Every refusal of a service, exactly as the HTTP edge and the CLI say it: status, problem body, headers.

The services raise domain errors (``app.errors``); ``app.problems`` maps them to problem documents
in one place and the CLI prints their detail. These tests pin the whole answer (not only the status),
as the API answered when the services still raised problems themselves.
"""

from __future__ import annotations

import json
import uuid

import pytest
from sqlalchemy import update
from typer.testing import CliRunner

from app.batches.models import Batch
from app.db import Database
from estimator.observer import SynthesisError, SynthesisTimeout
from estimator.vehicle import THESIS_QUARTER_CAR, VehicleModel
from tests.factories.batches import small_batch
from tests.factories.service import bearer, post_batch, register_vehicle

PROBLEM_JSON = "application/problem+json"


def _problem(r, status: int, detail: str, *, errors: list[dict] | None = None, title: str) -> None:
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == PROBLEM_JSON, r.headers["content-type"]
    body = {"type": "about:blank", "title": title, "status": status, "detail": detail}
    if errors is not None:
        body["errors"] = errors
    assert r.json() == body
    assert list(r.json()) == list(body)  # the members in this order, as sent


def not_found(r, detail: str) -> None:
    _problem(r, 404, detail, title="Not Found")


@pytest.fixture(scope="module")
def cars(client, admin_token):
    a = register_vehicle(client, admin_token, label="errors-a")
    b = register_vehicle(client, admin_token, label="errors-b", model_id=a.model_id)
    return a, b


def _model_body() -> dict:
    return VehicleModel("m", THESIS_QUARTER_CAR, THESIS_QUARTER_CAR).to_dict()


# --------------------------------------------------------------------------- vehicles


def test_unknown_vehicle_model_of_a_new_vehicle_is_422_naming_the_field(client, admin_token):
    r = client.post("/v1/vehicles", json={"vehicle_model_id": "no-such-model", "label": "x"},
                    headers=bearer(admin_token))
    _problem(r, 422, "vehicle_model_id 'no-such-model' does not exist", title="Unprocessable Content",
             errors=[{"path": "$.vehicle_model_id", "message": "unknown vehicle model"}])


def test_unknown_or_revoked_vehicle_token_and_model_are_404(client, admin_token, cars):
    vid = str(uuid.uuid4())
    not_found(client.delete(f"/v1/vehicles/{vid}", headers=bearer(admin_token)), f"vehicle {vid} not found")
    tid = str(uuid.uuid4())
    not_found(client.delete(f"/v1/tokens/{tid}", headers=bearer(admin_token)), f"token {tid} not found")
    mid = str(uuid.uuid4())
    not_found(client.get(f"/v1/vehicle-models/{mid}", headers=bearer(admin_token)), f"vehicle model {mid} not found")
    gone = register_vehicle(client, admin_token, label="errors-gone", model_id=cars[0].model_id)
    assert client.delete(f"/v1/vehicles/{gone.id}", headers=bearer(admin_token)).status_code == 204
    not_found(client.delete(f"/v1/vehicles/{gone.id}", headers=bearer(admin_token)), f"vehicle {gone.id} not found")


def test_a_model_that_is_not_valid_is_422_naming_the_bad_field(client, admin_token):
    body = _model_body()
    body["axles"]["front"]["damper"]["force_n"] = body["axles"]["front"]["damper"]["force_n"][:-1]
    detail = ("axles.front: damper.force_n must have one row per current and one column per velocity, "
              "shape (4, 31); shape (3, 31) was given")
    _problem(client.post("/v1/vehicle-models", json=body, headers=bearer(admin_token)), 422, detail,
             title="Unprocessable Content", errors=[{"path": "$.axles.front.damper.force_n", "message": detail}])


def test_an_axle_without_an_observer_is_422_with_its_gamma(client, admin_token, monkeypatch):
    from app.vehicles import designs

    def refuse(model, *, timeout_s):
        exc = SynthesisError("no solution below gamma 1e6", gamma=12.5)
        exc.axle = "rear"
        raise exc

    monkeypatch.setattr(designs, "synthesise_axles", refuse)
    r = client.post("/v1/vehicle-models", json=_model_body(), headers=bearer(admin_token))
    _problem(r, 422, "axles.rear: the observer cannot be synthesised for this axle: no solution below gamma 1e6",
             title="Unprocessable Content",
             errors=[{"path": "$.axles.rear", "message": "no solution below gamma 1e6", "gamma": 12.5}])
    assert list(r.json()["errors"][0]) == ["path", "message", "gamma"]


def test_a_synthesis_out_of_time_is_503_with_retry_after(client, admin_token, monkeypatch):
    from app.vehicles import designs

    def too_slow(model, *, timeout_s):
        exc = SynthesisTimeout("did not finish within 30 s")
        exc.axle = "front"
        raise exc

    monkeypatch.setattr(designs, "synthesise_axles", too_slow)
    r = client.post("/v1/vehicle-models", json=_model_body(), headers=bearer(admin_token))
    _problem(r, 503, "axles.front: did not finish within 30 s; try again later", title="Service Unavailable")
    assert r.headers["retry-after"] == "30"


# --------------------------------------------------------------------------- batches


def test_a_stored_batch_id_with_another_body_is_409_and_another_vehicles_is_404(client, cars):
    a, b = cars
    doc = small_batch("errors")
    assert post_batch(client, a.token, doc).status_code == 202
    other = dict(doc, seq=1)
    _problem(post_batch(client, a.token, other), 409,
             f"batch {doc['batch_id']} was already stored with a different body", title="Conflict")
    not_found(post_batch(client, b.token, other), f"batch {doc['batch_id']} not found")
    not_found(post_batch(client, b.token, doc), f"batch {doc['batch_id']} not found")
    not_found(client.get(f"/v1/batches/{doc['batch_id']}", headers=b.headers), f"batch {doc['batch_id']} not found")


def test_reprocess_of_an_unknown_batch_is_404_and_of_a_done_one_409(client, admin_token, settings, cars):
    unknown = str(uuid.uuid4())
    not_found(client.post(f"/v1/batches/{unknown}/reprocess", headers=bearer(admin_token)),
              f"batch {unknown} not found")
    doc = small_batch("errors")
    assert post_batch(client, cars[0].token, doc).status_code == 202
    db = Database(settings.database_url)
    try:
        with db.session() as s:
            s.execute(update(Batch).where(Batch.batch_id == doc["batch_id"]).values(status="done"))
            s.commit()
    finally:
        db.dispose()
    _problem(client.post(f"/v1/batches/{doc['batch_id']}/reprocess", headers=bearer(admin_token)), 409,
             f"batch {doc['batch_id']} is done; only failed or queued batches are re-run", title="Conflict")


def test_a_cursor_not_of_the_listing_is_422_naming_it(client, admin_token):
    r = client.get("/v1/batches", params={"cursor": "bm90IGEgY3Vyc29y"}, headers=bearer(admin_token))
    _problem(r, 422, "not a cursor of this listing", title="Unprocessable Content",
             errors=[{"path": "$.query.cursor", "message": "not a cursor of this listing"}])


# --------------------------------------------------------------------------- the CLI says the same


runner = CliRunner()


@pytest.fixture
def cli_env(tmp_path, monkeypatch):
    from app.cli import app

    monkeypatch.setenv("ROADAHEAD_DATABASE_URL", f"sqlite:///{tmp_path / 'cli.db'}")
    monkeypatch.delenv("ROADAHEAD_BROKER_URL", raising=False)
    assert runner.invoke(app, ["db", "upgrade"]).exit_code == 0
    return app, tmp_path


def _cli_error(result, line: str) -> None:
    assert result.exit_code == 2, result.output
    assert result.output == f"roadahead: error: {line}\n"


def test_the_cli_prints_a_services_refusal_as_one_line_and_exits_2(cli_env, monkeypatch):
    app, tmp = cli_env
    _cli_error(runner.invoke(app, ["admin", "add-vehicle", "--model-id", "nope"]),
               "vehicle_model_id 'nope' does not exist")
    _cli_error(runner.invoke(app, ["admin", "revoke-token", "t-1"]), "token t-1 not found")
    _cli_error(runner.invoke(app, ["admin", "revoke-vehicle", "v-1"]), "vehicle v-1 not found")
    body = _model_body()
    body["axles"]["front"]["damper"]["force_n"] = body["axles"]["front"]["damper"]["force_n"][:-1]
    bad = tmp / "bad.json"
    bad.write_text(json.dumps(body))
    _cli_error(runner.invoke(app, ["admin", "add-model", str(bad)]),
               "axles.front: damper.force_n must have one row per current and one column per velocity, "
               "shape (4, 31); shape (3, 31) was given")
    from app.vehicles import designs

    def too_slow(model, *, timeout_s):
        exc = SynthesisTimeout("did not finish within 30 s")
        exc.axle = "front"
        raise exc

    monkeypatch.setattr(designs, "synthesise_axles", too_slow)
    good = tmp / "good.json"
    good.write_text(json.dumps(_model_body()))
    _cli_error(runner.invoke(app, ["admin", "add-model", str(good)]),
               "axles.front: did not finish within 30 s; try again later")


def test_a_kind_of_refusal_without_a_status_is_an_internal_error_not_the_callers():
    from app.errors import DomainError
    from app.problems import domain_problem

    class Odd(DomainError):
        pass

    r = domain_problem(Odd("something the service did not say"))
    assert r.status_code == 500 and r.media_type == PROBLEM_JSON
    assert json.loads(r.body) == {"type": "about:blank", "title": "Internal Server Error", "status": 500,
                                  "detail": "internal error (Odd)"}
