"""Inputs that cannot break storage: every out-of-range value answers 422 naming the field, on SQLite and PostgreSQL.

What used to reach the database and answer 500 (issue 9): integers past the column types (``seq``,
``min_passes``, ``history_offset`` >= 2^31 or 2^63), times that overflow once converted to UTC, the NUL
character (PostgreSQL's text refuses it) in any string, path id, query value or cursor, and text that is
not UTF-8. Also the loose checks: a car's clock far ahead or a batch years old, booleans or strings as
samples, GPS that does not overlap the samples, and another vehicle's ``batch_id`` answering 409 (which
told the caller that the batch exists; the contract answers 404 across vehicles).

Each backend is a fresh database migrated by Alembic behind the whole app (TestClient); PostgreSQL is
``ROADAHEAD_TEST_POSTGRES_URL``, skipped when unreachable unless ``ROADAHEAD_REQUIRE_SERVICES=1``.
"""

from __future__ import annotations

import base64
import copy
import json
import secrets
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

import pytest
from fastapi.testclient import TestClient

from app.settings import Settings
from tests.factories.batches import small_batch
from tests.factories.service import (
    RegisteredVehicle,
    bearer,
    fresh_sqlite_url,
    make_settings,
    register_model,
    register_vehicle,
    wait_done,
)
from tests.factories.services import POSTGRES_URL, require_service

INT32_OVER = 2**31
INT64_OVER = 2**63
#: Both overflow datetime once converted to UTC (years 1-9999).
TIMES_OUT_OF_RANGE = ("9999-12-31T23:59:59-12:00", "0001-01-01T00:00:00+05:00")
NUL = "\x00"


@dataclass
class Backend:
    name: str
    client: TestClient
    admin: str
    a: RegisteredVehicle
    b: RegisteredVehicle
    viewer: str


def _postgres_database():
    """A fresh migrated PostgreSQL database: (url, drop)."""
    import psycopg
    from sqlalchemy.engine import make_url

    from app import migrate

    require_service("postgresql", POSTGRES_URL)
    libpq = make_url(POSTGRES_URL).set(drivername="postgresql").render_as_string(hide_password=False)
    name = f"roadahead_bounds_{secrets.token_hex(6)}"
    with psycopg.connect(libpq, autocommit=True, connect_timeout=3) as admin:
        admin.execute(f'CREATE DATABASE "{name}"')
    url = make_url(POSTGRES_URL).set(drivername="postgresql+psycopg", database=name).render_as_string(
        hide_password=False)

    def drop():
        with psycopg.connect(libpq, autocommit=True, connect_timeout=3) as admin:
            admin.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')

    migrate.upgrade(url)
    return url, drop


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def backend(request, tmp_path_factory, admin_token):
    drop = None
    if request.param == "sqlite":
        url = fresh_sqlite_url(tmp_path_factory.mktemp("bounds"))
    else:
        url, drop = _postgres_database()
    try:
        with TestClient(create_app_for(url, admin_token)) as c:
            model_id = register_model(c, admin_token, name="bounds")
            a = register_vehicle(c, admin_token, label="car-a", model_id=model_id)
            b = register_vehicle(c, admin_token, label="car-b", model_id=model_id)
            r = c.post("/v1/tokens", json={"role": "viewer", "label": "v"}, headers=bearer(admin_token))
            assert r.status_code == 201, r.text
            yield Backend(request.param, c, admin_token, a, b, r.json()["token"])
    finally:
        if drop is not None:
            drop()


def create_app_for(url: str, admin_token: str):
    from app.main import create_app

    default_age_days = Settings.model_fields["max_batch_age_days"].default  # make_settings widens it
    return create_app(make_settings(url, admin_token, max_batch_age_days=default_age_days))


def assert_problem(r, status: int, *paths: str) -> dict:
    """``r`` is an RFC 9457 problem with ``status``; for 422, ``errors`` names each of ``paths``."""
    assert r.status_code == status, r.text
    assert r.headers["content-type"].split(";")[0] == "application/problem+json"
    body = r.json()
    assert body["status"] == status and all(body.get(k) for k in ("type", "title", "detail")), body
    got = [e["path"] for e in body.get("errors") or []]
    for p in paths:
        assert any(g == p or g.startswith((p + "[", p + ".")) for g in got), f"{p} not named in {got}"
    return body


def post_raw(backend: Backend, token: str, text: str):
    return backend.client.post("/v1/batches", content=text.encode("utf-8", "surrogatepass"),
                               headers={**bearer(token), "Content-Type": "application/json"})


def post(backend: Backend, batch: dict, token: str | None = None):
    return post_raw(backend, token or backend.a.token, json.dumps(batch))


def _iso(t: datetime) -> str:
    return t.isoformat().replace("+00:00", "Z")


def _with(path: str, value):
    """A mutation setting ``path`` (dots, ``[i]`` for an index) of a batch to ``value``."""
    def mutate(b):
        keys = [int(k) if k.isdigit() else k for k in path.replace("[", ".").replace("]", "").split(".")]
        node = b
        for k in keys[:-1]:
            node = node[k]
        node[keys[-1]] = value
    return mutate


BAD_BODIES = {
    # name: (mutation of a valid batch, the path the 422 names)
    "seq_2_31": (_with("seq", INT32_OVER), "$.seq"),
    "seq_2_31_minus_1": (_with("seq", INT32_OVER - 1), "$.seq"),  # the worker stores seq + 1 as an INTEGER
    "seq_2_63": (_with("seq", INT64_OVER), "$.seq"),
    "start_time_overflows_late": (_with("start_time", TIMES_OUT_OF_RANGE[0]), "$.start_time"),
    "start_time_overflows_early": (_with("start_time", TIMES_OUT_OF_RANGE[1]), "$.start_time"),
    "start_time_2099": (_with("start_time", "2099-01-01T00:00:00Z"), "$.start_time"),
    "start_time_ten_minutes_ahead": (lambda b: _with("start_time", _iso(datetime.now(UTC) + timedelta(minutes=10)))(b),
                                     "$.start_time"),
    "start_time_two_years_old": (lambda b: _with("start_time", _iso(datetime.now(UTC) - timedelta(days=730)))(b),
                                 "$.start_time"),
    "trip_id_nul": (_with("trip_id", "trip" + NUL + "x"), "$.trip_id"),
    "sample_true": (_with("corners.FL.deflection_m[3]", True), "$.corners.FL.deflection_m[3]"),
    "sample_false": (_with("corners.FL.damper_current_a[0]", False), "$.corners.FL.damper_current_a[0]"),
    "gps_true": (_with("gps.speed_mps[1]", True), "$.gps.speed_mps[1]"),
    "sample_string": (_with("gps.lat[0]", "57.7"), "$.gps.lat[0]"),
    "sample_int_past_float64": (_with("corners.FL.sprung_accel_mps2[2]", 10**400), "$.corners.FL.sprung_accel_mps2[2]"),
    "sample_int_past_float64_after_a_large_one": (
        lambda b: (_with("gps.lon[0]", 2**1023)(b), _with("gps.lon[2]", 10**309)(b)), "$.gps.lon[2]"),
    "rate_int_past_float64": (_with("sample_rate_hz", 10**400), "$.sample_rate_hz"),
    "gps_after_the_samples": (lambda b: _with("gps.t_s", [t + 100.0 for t in b["gps"]["t_s"]])(b), "$.gps"),
    "gps_before_the_samples": (lambda b: _with("gps.t_s", [t - 100.0 for t in b["gps"]["t_s"]])(b), "$.gps"),
}


@pytest.mark.parametrize("case", list(BAD_BODIES))
def test_a_batch_field_storage_or_the_contract_cannot_take_gets_422_naming_it(backend, case):
    mutate, path = BAD_BODIES[case]
    b = small_batch("bounds")
    mutate(b)
    r = post(backend, b)
    assert_problem(r, 422, path)
    assert_problem(backend.client.get(f"/v1/batches/{b['batch_id']}", headers=backend.a.headers), 404)


def test_a_lone_surrogate_in_trip_id_gets_422(backend):
    b = small_batch("bounds")
    text = json.dumps(b).replace(json.dumps(b["trip_id"]), '"trip\\ud800"')  # JSON's escape of a lone surrogate
    assert_problem(post_raw(backend, backend.a.token, text), 422, "$.trip_id")


@pytest.mark.parametrize("key_json", ['"\\ud800"', '"a\\u0000"'], ids=["surrogate", "nul"])
def test_an_unknown_key_that_is_not_text_is_named_escaped(backend, key_json):
    b = small_batch("bounds")
    b["corners"]["XX"] = {}
    b["corners"]["FL"]["zz"] = 1
    text = json.dumps(b).replace('"XX"', key_json).replace('"zz"', key_json)
    body = assert_problem(post_raw(backend, backend.a.token, text), 422)
    escaped = json.loads(key_json).encode("utf-16", "surrogatepass").decode("utf-16", "surrogatepass")
    want = json.dumps(escaped)[1:-1]  # the key as JSON escapes it
    assert {e["path"] for e in body["errors"]} >= {f"$.corners.{want}", f"$.corners.FL.{want}"}, body


def test_a_batch_started_a_minute_ahead_or_a_month_ago_is_accepted(backend):
    for t in (datetime.now(UTC) + timedelta(minutes=1), datetime.now(UTC) - timedelta(days=30)):
        r = post(backend, small_batch("bounds", start_time=_iso(t)))
        assert r.status_code == 202, r.text


def test_gps_overlapping_the_samples_by_one_fix_is_accepted(backend):
    b = small_batch("bounds")
    b["gps"]["t_s"] = [-1.5, -1.0, -0.5, 0.0]  # only the last fix lies in the samples' 0-2 s
    assert post(backend, b).status_code == 202


# --------------------------------------------------------------------------- another vehicle's batch_id


def test_another_vehicles_batch_id_gets_404_and_the_owner_keeps_409(backend):
    b = small_batch("bounds")
    assert post(backend, b).status_code == 202
    other = copy.deepcopy(b)
    other["corners"]["FL"]["deflection_m"][0] = 0.5
    for body in (b, other):  # the same bytes or others: vehicle B learns nothing of A's batch
        body_b = assert_problem(post(backend, body, backend.b.token), 404)
        read_b = assert_problem(backend.client.get(f"/v1/batches/{b['batch_id']}", headers=backend.b.headers), 404)
        assert body_b["detail"] == read_b["detail"]
    assert_problem(post(backend, other), 409)  # the owner, same id, another body
    assert post(backend, b).status_code == 200  # the owner, the same body


# --------------------------------------------------------------------------- query values, path ids, cursors

BAD_QUERIES = [
    ("/v1/segments", {"bbox": "-180,-90,180,90", "min_passes": INT32_OVER}, "$.query.min_passes"),
    ("/v1/segments", {"bbox": "-180,-90,180,90", "min_passes": INT64_OVER}, "$.query.min_passes"),
    ("/v1/segments", {"bbox": "-180,-90,180,90", "updated_since": TIMES_OUT_OF_RANGE[0]}, "$.query.updated_since"),
    ("/v1/segments", {"bbox": "-180,-90,180,90", "updated_since": TIMES_OUT_OF_RANGE[1]}, "$.query.updated_since"),
    ("/v1/segments", {"bbox": "-180,-90,180,90", "cursor": "a" + NUL}, "$.query.cursor"),
    ("/v1/segments/some-segment", {"history_offset": INT64_OVER}, "$.query.history_offset"),
    ("/v1/batches", {"cursor": "a" + NUL}, "$.query.cursor"),
    ("/v1/batches", {"cursor": base64.urlsafe_b64encode(b"2026-12-13T10:00:00Z|a\x00b").decode()}, "$.query.cursor"),
    ("/v1/batches", {"cursor": base64.urlsafe_b64encode(f"{TIMES_OUT_OF_RANGE[0]}|x".encode()).decode()},
     "$.query.cursor"),
    ("/v1/road-ahead", {"lat": "57.7" + NUL, "lon": 11.97, "heading_deg": 45, "speed_mps": 20}, "$.query.lat"),
]


@pytest.mark.parametrize("path, params, named", BAD_QUERIES, ids=[f"{p}:{n}:{i}" for i, (p, _q, n) in
                                                                    enumerate(BAD_QUERIES)])
def test_a_query_value_storage_cannot_take_gets_422_naming_it(backend, path, params, named):
    assert_problem(backend.client.get(path, params=params, headers=bearer(backend.admin)), 422, named)


PATH_IDS = [
    ("GET", "/v1/segments/a%00b", "$.path.segment_id"),
    ("GET", "/v1/batches/a%00b", "$.path.batch_id"),
    ("POST", "/v1/batches/a%00b/reprocess", "$.path.batch_id"),
    ("GET", "/v1/vehicle-models/a%00b", "$.path.model_id"),
    ("DELETE", "/v1/vehicles/a%00b", "$.path.vehicle_id"),
    ("DELETE", "/v1/tokens/a%00b", "$.path.token_id"),
]


@pytest.mark.parametrize("method, path, named", PATH_IDS, ids=[p for _m, p, _n in PATH_IDS])
def test_a_nul_in_a_path_id_gets_422_naming_it(backend, method, path, named):
    assert_problem(backend.client.request(method, path, headers=bearer(backend.admin)), 422, named)


BAD_ADMIN_BODIES = [
    ("/v1/vehicles", lambda be: {"vehicle_model_id": be.a.model_id, "label": "car" + NUL}, "$.label"),
    ("/v1/vehicles", lambda be: {"vehicle_model_id": "m" + NUL, "label": "car"}, "$.vehicle_model_id"),
    ("/v1/tokens", lambda be: {"role": "viewer", "label": "map" + NUL}, "$.label"),
]


@pytest.mark.parametrize("path, body, named", BAD_ADMIN_BODIES, ids=[n + p for p, _b, n in BAD_ADMIN_BODIES])
def test_a_nul_in_an_admin_body_gets_422_naming_it(backend, path, body, named):
    r = backend.client.post(path, json=body(backend), headers=bearer(backend.admin))
    assert_problem(r, 422, named)


def test_a_nul_in_a_vehicle_model_name_gets_422(backend):
    body = backend.client.get(f"/v1/vehicle-models/{backend.a.model_id}", headers=bearer(backend.admin)).json()
    r = backend.client.post("/v1/vehicle-models", json={"name": "m" + NUL, "axles": body["axles"]},
                            headers=bearer(backend.admin))
    assert_problem(r, 422, "$.name")


def test_the_service_answers_on_the_same_connection_after_all_of_it(backend):
    """No 500 dropped the keep-alive connection; the ranges' own edges are taken."""
    c = backend.client
    r = c.get("/v1/segments", params={"bbox": "-180,-90,180,90", "min_passes": INT32_OVER - 1},
              headers=bearer(backend.viewer))
    assert r.status_code == 200 and r.json()["features"] == []
    r = c.get("/v1/segments", params={"bbox": "-180,-90,180,90", "updated_since": "9999-12-31T11:59:59-12:00"},
              headers=bearer(backend.viewer))
    assert r.status_code == 200, r.text
    last = small_batch("bounds", seq=INT32_OVER - 2)
    assert post(backend, last).status_code == 202
    (done,) = wait_done(c, backend.a.token, [last["batch_id"]], allow_failed=True).values()
    assert "range" not in (done["error"] or ""), done  # the trip's next seq, seq + 1, was stored too
