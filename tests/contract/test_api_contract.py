"""Every guarantee of the v1 wire contract (docs/api.md, kept in step with the v1 contract), tried against the app
in process.

The app runs whole (Alembic-migrated SQLite, embedded worker threads, the
sweep) behind starlette's TestClient. The data are simulated drives
(``roadahead_sim``) of the thesis quarter car at 20 m/s, 500 Hz:

* vehicle A drives 600 m of an ISO 8608 class C road twice (two trips),
* vehicle B drives 600 m of a class E road two days later, uploading gzip,

cut into 5 s batches (~140 kB of JSON each) so that they fit under the
module's deliberately small body limit of 200 kB, which the 413 tests then
exceed. Every error is checked for its status *and* its RFC 9457 problem
document; every 422 for the JSON path of each bad field.
"""

from __future__ import annotations

import copy
import gzip
import json
import math
import re
import time
import uuid
from datetime import datetime

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, func, select

from estimator.vehicle import THESIS_QUARTER_CAR, VehicleModel
from roadahead_sim.drive import simulate_drive
from roadahead_sim.roads import iso8608_road
from roadahead_sim.writer import to_batches
from tests.factories.service import bearer, make_settings, post_batch, register_model, register_vehicle, wait_done

MAX_BODY_BYTES = 200_000
CHUNK_S = 5.0
CONTRACT_PROPERTIES = ("segment_id", "iso_class", "gd_n0_m3", "waviness", "iri_m_per_km", "heading_deg", "length_m",
                       "passes", "vehicles", "confidence", "n_min_cycles_per_m", "n_max_cycles_per_m", "updated_at")
C_START, C_HEADING = (57.70, 11.97), 45.0
E_START, E_HEADING = (57.71, 12.00), 90.0
WHOLE_WORLD = "-180,-90,180,90"


@pytest.fixture(scope="module")
def settings_overrides():
    return {"max_body_bytes": MAX_BODY_BYTES, "chunk_wait_s": 2.0}


# --------------------------------------------------------------------------- helpers


def assert_problem(r, status: int, *paths: str) -> dict:
    """``r`` is an RFC 9457 problem with ``status``; for 422, ``errors`` names each of ``paths``."""
    assert r.status_code == status, r.text
    assert r.headers["content-type"].split(";")[0] == "application/problem+json", r.headers["content-type"]
    body = r.json()
    assert body["status"] == status
    for key in ("type", "title", "detail"):
        assert isinstance(body.get(key), str) and body[key], (key, body)
    if status == 422:
        errors = body.get("errors")
        assert isinstance(errors, list) and errors, body
        got = [e["path"] for e in errors]
        assert all(p.startswith("$") and e.get("message") for p, e in zip(got, errors, strict=False)), errors
        for p in paths:
            assert any(g == p or g.startswith((p + "[", p + ".")) for g in got), f"{p} not named in {got}"
    return body


def drive_batches(*, iso_class: str, seed: int, start, heading: float, trip_id: str, start_time: str,
                  duration_s: float = 30.0, chunk_s: float = CHUNK_S, noise_seed: int | None = None) -> list[dict]:
    """Batches of a 20 m/s drive over an ISO 8608 road (``seed``), sensor and GPS noise from ``noise_seed``."""
    road = iso8608_road(iso_class, length_m=20.0 * duration_s + 100.0, rng=seed)
    noise = seed + 1000 if noise_seed is None else noise_seed
    drive = simulate_drive(THESIS_QUARTER_CAR, road, speed_mps=20.0, sample_rate_hz=500.0, rng=noise,
                           duration_s=duration_s, start_lat_lon=start, heading_deg=heading)
    return to_batches(drive, chunk_s, trip_id, start_time=start_time)


def features(client, token: str, **params) -> list[dict]:
    r = client.get("/v1/segments", params={"bbox": WHOLE_WORLD, **params}, headers=bearer(token))
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["next_cursor"] is None, "more than one page: raise the limit"
    return body["features"]


def snapshot(client, token: str) -> dict:
    return {f["properties"]["segment_id"]: (f["properties"]["passes"], f["properties"]["vehicles"],
                                            f["properties"]["gd_n0_m3"]) for f in features(client, token)}


def metric(client, name: str, labels: str = "") -> float:
    text = client.get("/metrics").text
    m = re.search(rf"^{re.escape(name)}{re.escape(labels)} ([0-9.e+-]+)$", text, re.M)
    assert m, f"{name}{labels} not in /metrics"
    return float(m.group(1))


def new_id() -> str:
    return str(uuid.uuid4())


def batch_rows(settings, batch_ids) -> int:
    """Rows in the batches table for these ids (read straight from the database)."""
    from app.batches.models import Batch

    engine = create_engine(settings.database_url)
    try:
        with engine.connect() as conn:
            return conn.execute(select(func.count()).select_from(Batch).where(Batch.batch_id.in_(list(batch_ids)))
                                ).scalar_one()
    finally:
        engine.dispose()


# --------------------------------------------------------------------------- the world


class World:
    pass


@pytest.fixture(scope="module")
def world(client, admin_token):
    w = World()
    w.admin = admin_token
    w.model_id = register_model(client, admin_token, name="thesis")
    w.a = register_vehicle(client, admin_token, label="car-a", model_id=w.model_id)
    w.b = register_vehicle(client, admin_token, label="car-b", model_id=w.model_id)
    r = client.post("/v1/tokens", json={"role": "viewer", "label": "map"}, headers=bearer(admin_token))
    assert r.status_code == 201, r.text
    w.viewer = r.json()["token"]
    w.viewer_id = r.json()["id"]
    w.c1 = drive_batches(iso_class="C", seed=1, start=C_START, heading=C_HEADING, trip_id="c-1",
                         start_time="2026-12-13T10:00:00.000Z")
    # the same road (seed 1) driven again, with other GPS and sensor noise
    w.c2 = drive_batches(iso_class="C", seed=1, noise_seed=7, start=C_START, heading=C_HEADING, trip_id="c-2",
                         start_time="2026-12-13T11:00:00.000Z")
    w.e1 = drive_batches(iso_class="E", seed=2, start=E_START, heading=E_HEADING, trip_id="e-1",
                         start_time="2026-12-15T10:00:00.000Z")
    for b in w.c1 + w.c2 + w.e1:
        assert len(json.dumps(b)) < MAX_BODY_BYTES
    w.accepted = []
    for b in w.c1 + w.c2:
        r = post_batch(client, w.a.token, b)
        w.accepted.append(r)
    for b in w.e1:
        w.accepted.append(post_batch(client, w.b.token, b, gzip_body=True))
    assert all(r.status_code == 202 for r in w.accepted), [r.text for r in w.accepted if r.status_code != 202]
    w.done_a = wait_done(client, w.a.token, [b["batch_id"] for b in w.c1 + w.c2], timeout=90)
    w.done_b = wait_done(client, w.b.token, [b["batch_id"] for b in w.e1], timeout=90)
    return w


# --------------------------------------------------------------------------- authentication and roles


def test_missing_malformed_and_unknown_tokens_get_401(client, world):
    assert_problem(client.get("/v1/segments", params={"bbox": WHOLE_WORLD}), 401)
    assert_problem(client.get("/v1/segments", params={"bbox": WHOLE_WORLD},
                              headers={"Authorization": f"Basic {world.viewer}"}), 401)
    r = client.get("/v1/segments", params={"bbox": WHOLE_WORLD}, headers=bearer("ra_veh_" + "x" * 43))
    assert_problem(r, 401)
    assert r.headers.get("www-authenticate", "").lower().startswith("bearer")
    assert_problem(client.post("/v1/batches", json=world.c1[0]), 401)
    assert_problem(client.post("/v1/vehicle-models", json=VehicleModel("x", THESIS_QUARTER_CAR,
                                                                       THESIS_QUARTER_CAR).to_dict()), 401)


def test_revoking_a_vehicle_makes_its_token_fail_at_once(client, world):
    v = register_vehicle(client, world.admin, label="to-revoke", model_id=world.model_id)
    assert client.get("/v1/segments", params={"bbox": WHOLE_WORLD}, headers=v.headers).status_code == 200
    assert client.delete(f"/v1/vehicles/{v.id}", headers=bearer(world.admin)).status_code == 204
    assert_problem(client.get("/v1/segments", params={"bbox": WHOLE_WORLD}, headers=v.headers), 401)
    b = copy.deepcopy(world.c1[0])
    b["batch_id"], b["trip_id"] = new_id(), "revoked"
    assert_problem(post_batch(client, v.token, b), 401)
    assert_problem(client.delete(f"/v1/vehicles/{v.id}", headers=bearer(world.admin)), 404)  # already revoked


def test_revoking_a_viewer_token_makes_it_fail_at_once(client, world):
    r = client.post("/v1/tokens", json={"role": "viewer", "label": "short-lived"}, headers=bearer(world.admin))
    assert r.status_code == 201, r.text
    tok = r.json()
    assert tok["role"] == "viewer" and tok["token"]
    assert client.get("/v1/segments", params={"bbox": WHOLE_WORLD}, headers=bearer(tok["token"])).status_code == 200
    assert client.delete(f"/v1/tokens/{tok['id']}", headers=bearer(world.admin)).status_code == 204
    assert_problem(client.get("/v1/segments", params={"bbox": WHOLE_WORLD}, headers=bearer(tok["token"])), 401)
    assert_problem(client.get("/v1/road-ahead", params=dict(lat=57.7, lon=11.97, heading_deg=45, speed_mps=20),
                              headers=bearer(tok["token"])), 401)


def test_known_tokens_without_the_right_get_403(client, world):
    assert_problem(post_batch(client, world.viewer, {**world.c1[0], "batch_id": new_id()}), 403)
    model = VehicleModel("by-a-car", THESIS_QUARTER_CAR, THESIS_QUARTER_CAR).to_dict()
    assert_problem(client.post("/v1/vehicle-models", json=model, headers=world.a.headers), 403)
    assert_problem(client.post("/v1/tokens", json={"role": "viewer"}, headers=world.a.headers), 403)
    assert_problem(client.post("/v1/tokens", json={"role": "viewer"}, headers=bearer(world.viewer)), 403)
    assert_problem(client.post("/v1/vehicles", json={"vehicle_model_id": world.model_id},
                               headers=world.a.headers), 403)
    assert_problem(client.delete(f"/v1/vehicles/{world.b.id}", headers=world.a.headers), 403)
    # B is untouched by A's attempt
    assert client.get("/v1/segments", params={"bbox": WHOLE_WORLD}, headers=world.b.headers).status_code == 200


def test_viewer_and_vehicles_read_segments_and_road_ahead(client, world):
    for token in (world.viewer, world.a.token, world.b.token, world.admin):
        assert client.get("/v1/segments", params={"bbox": WHOLE_WORLD}, headers=bearer(token)).status_code == 200
        r = client.get("/v1/road-ahead", params=dict(lat=C_START[0], lon=C_START[1], heading_deg=C_HEADING,
                                                     speed_mps=20), headers=bearer(token))
        assert r.status_code == 200, r.text
        assert r.json()["matched_segment_id"] is not None


def test_one_vehicle_never_sees_another_vehicles_batch(client, world):
    bid = world.c1[0]["batch_id"]
    assert client.get(f"/v1/batches/{bid}", headers=world.a.headers).status_code == 200
    assert client.get(f"/v1/batches/{bid}", headers=bearer(world.admin)).status_code == 200
    body_b = assert_problem(client.get(f"/v1/batches/{bid}", headers=world.b.headers), 404)
    body_none = assert_problem(client.get(f"/v1/batches/{new_id()}", headers=world.b.headers), 404)
    # another car's batch and a batch that does not exist look alike
    assert body_b["title"] == body_none["title"] and body_b["type"] == body_none["type"]


def test_unknown_segment_and_model_get_404(client, world):
    assert_problem(client.get("/v1/segments/8a1f00000000fff-03", headers=bearer(world.viewer)), 404)
    assert_problem(client.get(f"/v1/vehicle-models/{new_id()}", headers=bearer(world.admin)), 404)
    assert_problem(client.delete(f"/v1/tokens/{new_id()}", headers=bearer(world.admin)), 404)


def test_admin_calls_are_refused_when_the_server_has_no_admin_token(database_url, admin_token, world):
    settings = make_settings(database_url, None)
    from app.main import create_app

    with TestClient(create_app(settings)) as c:
        model = VehicleModel("nope", THESIS_QUARTER_CAR, THESIS_QUARTER_CAR).to_dict()
        for token in (admin_token, "x" * 32):
            assert_problem(c.post("/v1/vehicle-models", json=model, headers=bearer(token)), 401)
            assert_problem(c.post("/v1/tokens", json={"role": "viewer"}, headers=bearer(token)), 401)
            assert_problem(c.post("/v1/vehicles", json={"vehicle_model_id": world.model_id},
                                  headers=bearer(token)), 401)
        # the other roles still work on that server
        assert c.get("/v1/segments", params={"bbox": WHOLE_WORLD}, headers=world.a.headers).status_code == 200


# --------------------------------------------------------------------------- vehicle models


def test_vehicle_model_is_echoed_with_an_id_and_rear_defaults_to_front(client, world):
    body = VehicleModel("sedan-2026", THESIS_QUARTER_CAR, THESIS_QUARTER_CAR).to_dict()
    del body["axles"]["rear"]
    r = client.post("/v1/vehicle-models", json=body, headers=bearer(world.admin))
    assert r.status_code == 201, r.text
    out = r.json()
    assert out["id"] and out["name"] == "sedan-2026"
    assert out["axles"]["front"] == body["axles"]["front"]
    assert out["axles"]["rear"] == body["axles"]["front"]
    got = client.get(f"/v1/vehicle-models/{out['id']}", headers=bearer(world.admin))
    assert got.status_code == 200 and got.json() == out


@pytest.mark.parametrize("case, path", [
    ("negative_mass", "$.axles.front.sprung_mass_kg"),
    ("unsorted_velocity", "$.axles.front.damper.velocity_mps"),
    ("wrong_table_shape", "$.axles.front.damper.force_n"),
    ("bad_rear", "$.axles.rear.tire_stiffness_n_per_m"),
])
def test_invalid_vehicle_model_gets_422_naming_the_field(client, world, case, path):
    body = VehicleModel("bad", THESIS_QUARTER_CAR, THESIS_QUARTER_CAR).to_dict()
    front = body["axles"]["front"]
    if case == "negative_mass":
        front["sprung_mass_kg"] = -400.0
    elif case == "unsorted_velocity":
        v = front["damper"]["velocity_mps"]
        v[3], v[4] = v[4], v[3]
    elif case == "wrong_table_shape":
        front["damper"]["force_n"] = front["damper"]["force_n"][:-1]
    else:
        body["axles"]["rear"]["tire_stiffness_n_per_m"] = 0
    assert_problem(client.post("/v1/vehicle-models", json=body, headers=bearer(world.admin)), 422, path)


# --------------------------------------------------------------------------- batches: accepted


def test_batches_are_accepted_with_202_and_a_status_url(client, world):
    for b, r in zip(world.c1 + world.c2 + world.e1, world.accepted, strict=False):
        body = r.json()
        assert body == {"batch_id": b["batch_id"], "status": "queued", "status_url": f"/v1/batches/{b['batch_id']}"}
    token = world.a.token
    r = client.get(world.accepted[0].json()["status_url"], headers=bearer(token))
    assert r.status_code == 200
    out = r.json()
    assert out["status"] == "done" and out["error"] is None and out["trip_id"] == "c-1" and out["seq"] == 0
    assert datetime.fromisoformat(out["received_at"].replace("Z", "+00:00")) <= \
        datetime.fromisoformat(out["processed_at"].replace("Z", "+00:00"))
    # every batch of the drive produced segments (5 s at 20 m/s = 100 m, one 100 m window every 50 m)
    segs = [s for bid in [b["batch_id"] for b in world.c1[1:]] for s in world.done_a[bid]["segments"]]
    assert segs and all(s["corner"] == "FL" and s["iso_class"] in "ABCDEFGH" and s["gd_n0_m3"] > 0 for s in segs)


def test_gzip_batches_are_accepted_and_processed(world):
    assert len(world.done_b) == len(world.e1)
    assert all(v["status"] == "done" and v["segments"] for v in list(world.done_b.values())[1:])


def test_repeating_a_batch_answers_200_with_the_stored_batch_and_processes_nothing_twice(client, world):
    b = world.c1[2]
    stored = client.get(f"/v1/batches/{b['batch_id']}", headers=world.a.headers).json()
    before = snapshot(client, world.viewer)
    received = metric(client, "roadahead_batches_received_total")
    r = post_batch(client, world.a.token, b)
    assert r.status_code == 200, r.text
    assert r.json() == stored
    r = post_batch(client, world.a.token, b, gzip_body=True)  # same body, other encoding
    assert r.status_code == 200 and r.json() == stored
    # the same values in other bytes (whitespace, number spelling): compared by value, not a conflict
    respelled = json.dumps(b, indent=1).replace('"seq": ' + str(b["seq"]), '"seq": ' + str(b["seq"]) + ' ').encode()
    r = client.post("/v1/batches", content=respelled, headers={**world.a.headers, "Content-Type": "application/json"})
    assert r.status_code == 200 and r.json() == stored, r.text
    time.sleep(4 * 0.5)  # four sweep intervals: a re-dispatch would have been processed by now
    assert snapshot(client, world.viewer) == before
    assert metric(client, "roadahead_batches_received_total") == received
    assert client.get(f"/v1/batches/{b['batch_id']}", headers=world.a.headers).json() == stored


def test_same_batch_id_with_another_body_gets_409_and_keeps_the_stored_one(client, world):
    b = copy.deepcopy(world.c1[3])
    stored = client.get(f"/v1/batches/{b['batch_id']}", headers=world.a.headers).json()
    b["corners"]["FL"]["deflection_m"][10] += 1e-4
    assert_problem(post_batch(client, world.a.token, b), 409)
    assert client.get(f"/v1/batches/{b['batch_id']}", headers=world.a.headers).json() == stored
    assert post_batch(client, world.a.token, world.c1[3]).status_code == 200


# --------------------------------------------------------------------------- batches: refused


def test_body_over_the_limit_gets_413_plain_and_streamed(client, world):
    big = drive_batches(iso_class="C", seed=3, start=(57.75, 12.1), heading=0.0, trip_id="big",
                        start_time="2026-12-13T12:00:00.000Z", duration_s=10.0, chunk_s=10.0)[0]
    data = json.dumps(big).encode()
    assert len(data) > MAX_BODY_BYTES
    headers = {**world.a.headers, "Content-Type": "application/json"}
    assert_problem(client.post("/v1/batches", content=data, headers=headers), 413)
    # no Content-Length (chunked transfer): counted while read
    assert_problem(client.post("/v1/batches", content=iter([data[i:i + 65536] for i in range(0, len(data), 65536)]),
                               headers=headers), 413)
    assert_problem(client.get(f"/v1/batches/{big['batch_id']}", headers=world.a.headers), 404)
    assert batch_rows(client.app.state.settings, [big["batch_id"]]) == 0


def test_gzip_bomb_gets_413_by_its_inflated_size(client, world):
    doc = copy.deepcopy(world.c1[0])
    doc["batch_id"] = new_id()
    doc["padding"] = " " * (20 * MAX_BODY_BYTES)
    bomb = gzip.compress(json.dumps(doc).encode(), compresslevel=9)
    assert len(bomb) < MAX_BODY_BYTES  # small on the wire
    r = client.post("/v1/batches", content=bomb, headers={**world.a.headers, "Content-Type": "application/json",
                                                              "Content-Encoding": "gzip"})
    assert "inflated" in assert_problem(r, 413)["detail"]
    assert_problem(client.get(f"/v1/batches/{doc['batch_id']}", headers=world.a.headers), 404)


def test_wrong_content_type_or_encoding_gets_415(client, world):
    b = {**world.c1[0], "batch_id": new_id()}
    data = json.dumps(b).encode()
    assert_problem(client.post("/v1/batches", content=data, headers={**world.a.headers,
                                                                     "Content-Type": "text/plain"}), 415)
    assert_problem(client.post("/v1/batches", content=data, headers={**world.a.headers,
                                                                     "Content-Type": "application/json",
                                                                     "Content-Encoding": "br"}), 415)
    assert_problem(client.get(f"/v1/batches/{b['batch_id']}", headers=world.a.headers), 404)


def _base(world) -> dict:
    """A valid 5 s batch of a trip never posted, with a fresh batch_id."""
    b = copy.deepcopy(world.c1[1])
    b["batch_id"], b["trip_id"] = new_id(), f"rejected-{uuid.uuid4().hex[:8]}"
    return b


def _set(b: dict, key_path: str, value):
    *parents, last = key_path.split(".")
    node = b
    for k in parents:
        node = node[k]
    node[last] = value


BAD_BATCHES = {
    # name: (mutation, paths that the 422 must name)
    "nan": (lambda b: b["corners"]["FL"]["deflection_m"].__setitem__(7, math.nan), ["$.corners.FL.deflection_m[7]"]),
    "infinite": (lambda b: b["gps"]["speed_mps"].__setitem__(4, math.inf), ["$.gps.speed_mps[4]"]),
    "unequal_corner_arrays": (lambda b: _set(b, "corners.FL.deflection_m", b["corners"]["FL"]["deflection_m"][:-5]),
                              ["$.corners.FL.deflection_m"]),
    "unequal_gps_arrays": (lambda b: _set(b, "gps.lat", b["gps"]["lat"][:-1]), ["$.gps.lat"]),
    "rate_20_hz": (lambda b: _set(b, "sample_rate_hz", 20), ["$.sample_rate_hz"]),
    "rate_6000_hz": (lambda b: _set(b, "sample_rate_hz", 6000), ["$.sample_rate_hz"]),
    "lat_95": (lambda b: b["gps"]["lat"].__setitem__(2, 95.0), ["$.gps.lat[2]"]),
    "t_not_increasing": (lambda b: b["gps"]["t_s"].__setitem__(3, b["gps"]["t_s"][2]), ["$.gps.t_s[3]"]),
    "unknown_corner": (lambda b: b["corners"].__setitem__("XX", {k: v[:10] for k, v in b["corners"]["FL"].items()}),
                       ["$.corners.XX"]),
    "one_gps_fix": (lambda b: b.__setitem__("gps", {k: v[:1] for k, v in b["gps"].items()}), ["$.gps.t_s"]),
    "under_one_second": (lambda b: (b["corners"].__setitem__("FL", {k: v[:400] for k, v in b["corners"]["FL"].items()}),
                                    b.__setitem__("gps", {k: v[:4] for k, v in b["gps"].items()})), ["$.corners"]),
    "no_damper_channel": (lambda b: b["corners"]["FL"].pop("damper_current_a"), ["$.corners.FL.damper_current_a"]),
    "both_damper_channels": (lambda b: _set(b, "corners.FL.damper_force_n", [500.0] * len(b["corners"]["FL"]
                                                                                         ["deflection_m"])),
                             ["$.corners.FL.damper_current_a"]),
    "many_problems_at_once": (lambda b: (b["corners"]["FL"]["sprung_accel_mps2"].__setitem__(0, math.nan),
                                         b["gps"]["lon"].__setitem__(1, 200.0), _set(b, "sample_rate_hz", 6000),
                                         b.pop("trip_id")),
                              ["$.corners.FL.sprung_accel_mps2[0]", "$.gps.lon[1]", "$.sample_rate_hz", "$.trip_id"]),
}


@pytest.fixture(scope="module")
def rejected_ids():
    return []


@pytest.mark.parametrize("case", list(BAD_BATCHES))
def test_bad_batch_gets_422_naming_each_field(client, world, rejected_ids, case):
    mutate, paths = BAD_BATCHES[case]
    b = _base(world)
    mutate(b)
    text = json.dumps(b)  # NaN and Infinity go out as the bare JSON words NaN / Infinity
    if case == "nan":
        assert "NaN" in text
    r = client.post("/v1/batches", content=text.encode(), headers={**world.a.headers,
                                                                   "Content-Type": "application/json"})
    assert_problem(r, 422, *paths)
    rejected_ids.append(b["batch_id"])


def test_body_that_is_not_json_gets_422(client, world):
    r = client.post("/v1/batches", content=b'{"batch_id": ', headers={**world.a.headers,
                                                                      "Content-Type": "application/json"})
    assert_problem(r, 422, "$")


def test_a_rejected_batch_leaves_nothing_and_stops_nothing(client, world, rejected_ids):
    assert len(rejected_ids) == len(BAD_BATCHES)
    for bid in rejected_ids:
        assert_problem(client.get(f"/v1/batches/{bid}", headers=world.a.headers), 404)
        assert_problem(client.get(f"/v1/batches/{bid}", headers=bearer(world.admin)), 404)
    assert batch_rows(client.app.state.settings, rejected_ids) == 0
    # a bad body under a stored batch's id does not touch the stored batch
    stored_b = world.c1[4]
    stored = client.get(f"/v1/batches/{stored_b['batch_id']}", headers=world.a.headers).json()
    bad = copy.deepcopy(stored_b)
    bad["sample_rate_hz"] = 20
    assert_problem(post_batch(client, world.a.token, bad), 422, "$.sample_rate_hz")
    assert client.get(f"/v1/batches/{stored_b['batch_id']}", headers=world.a.headers).json() == stored
    # and a good batch right after is processed to the end
    good = drive_batches(iso_class="C", seed=4, start=(57.73, 12.05), heading=180.0, trip_id="after-rejects",
                         start_time="2026-12-13T13:00:00.000Z", duration_s=10.0)
    for b in good:
        assert post_batch(client, world.a.token, b).status_code == 202
    done = wait_done(client, world.a.token, [b["batch_id"] for b in good], timeout=60)
    assert all(v["status"] == "done" for v in done.values())
    assert any(v["segments"] for v in done.values())


# --------------------------------------------------------------------------- batches: failing in processing

SENTINEL_DEFLECTION_M = 0.0123456789


def test_a_batch_failing_in_processing_ends_failed_readably_others_go_on_and_a_rerun_after_the_fix_is_done(
        client, world, monkeypatch):
    from estimator.trip import TripProcessor

    real_feed = TripProcessor.feed

    def feed(self, *, deflection_m, **kwargs):
        if np.asarray(deflection_m)[0] == SENTINEL_DEFLECTION_M:
            raise RuntimeError("simulated estimator failure on a poisoned batch")
        return real_feed(self, deflection_m=deflection_m, **kwargs)

    monkeypatch.setattr(TripProcessor, "feed", feed)
    doomed = copy.deepcopy(world.c1[1])
    doomed["batch_id"], doomed["trip_id"], doomed["seq"] = new_id(), "doomed", 0
    doomed["corners"]["FL"]["deflection_m"][0] = SENTINEL_DEFLECTION_M
    doomed["gps"]["lat"] = [x + 0.05 for x in doomed["gps"]["lat"]]  # 5.6 km north: its re-run pools elsewhere
    others = drive_batches(iso_class="C", seed=5, start=(57.74, 12.07), heading=270.0, trip_id="beside-doomed",
                           start_time="2026-12-13T14:00:00.000Z", duration_s=10.0)
    assert post_batch(client, world.a.token, doomed).status_code == 202
    for b in others:
        assert post_batch(client, world.a.token, b).status_code == 202
    out = wait_done(client, world.a.token, [doomed["batch_id"]] + [b["batch_id"] for b in others], timeout=60,
                    allow_failed=True)
    failed = out[doomed["batch_id"]]
    assert failed["status"] == "failed"
    assert "simulated estimator failure" in failed["error"]
    assert failed["processed_at"] is not None and failed["segments"] == []
    assert all(out[b["batch_id"]]["status"] == "done" for b in others)
    assert metric(client, "roadahead_batches", '{status="failed"}') >= 1
    time.sleep(1.0)  # the sweep does not lose it or retry it into oblivion: it stays stored and failed
    again = client.get(f"/v1/batches/{doomed['batch_id']}", headers=world.a.headers)
    assert again.status_code == 200 and again.json()["status"] == "failed"
    # re-posting it answers with the stored (failed) batch, not a new one
    assert post_batch(client, world.a.token, doomed).json()["status"] == "failed"

    # the operators' listing: the admin sees it among the failed with its error, counts by status
    listed = client.get("/v1/batches", params={"status": "failed"}, headers=bearer(world.admin))
    assert listed.status_code == 200, listed.text
    body = listed.json()
    row = next(b for b in body["batches"] if b["batch_id"] == doomed["batch_id"])
    assert "simulated estimator failure" in row["error"] and row["vehicle_id"] == world.a.id
    assert all(b["status"] == "failed" for b in body["batches"]) and body["counts"]["failed"] >= 1
    assert set(body["counts"]) == {"queued", "processing", "done", "failed"}
    # a vehicle lists only its own; a viewer may not list; only the admin may re-run
    mine_b = client.get("/v1/batches", params={"status": "failed"}, headers=world.b.headers).json()
    assert doomed["batch_id"] not in {b["batch_id"] for b in mine_b["batches"]}
    assert_problem(client.get("/v1/batches", headers=bearer(world.viewer)), 403)
    assert_problem(client.post(f"/v1/batches/{doomed['batch_id']}/reprocess", headers=world.a.headers), 403)
    assert_problem(client.post(f"/v1/batches/{new_id()}/reprocess", headers=bearer(world.admin)), 404)
    # after the fix, a re-run makes it done; a done batch is not re-run (it is pooled already)
    monkeypatch.undo()
    r = client.post(f"/v1/batches/{doomed['batch_id']}/reprocess", headers=bearer(world.admin))
    assert r.status_code == 202 and r.json()["status"] == "queued", r.text
    redone = wait_done(client, world.a.token, [doomed["batch_id"]], timeout=60)[doomed["batch_id"]]
    assert redone["status"] == "done" and redone["error"] is None and redone["segments"]
    assert_problem(client.post(f"/v1/batches/{doomed['batch_id']}/reprocess", headers=bearer(world.admin)), 409)


def test_batch_listing_pages_newest_first_without_repeats(client, world):
    seen, cursor, received = [], None, []
    while True:
        params = {"limit": 7} | ({"cursor": cursor} if cursor else {})
        r = client.get("/v1/batches", params=params, headers=bearer(world.admin))
        assert r.status_code == 200, r.text
        page = r.json()
        seen += [b["batch_id"] for b in page["batches"]]
        received += [b["received_at"] for b in page["batches"]]
        cursor = page["next_cursor"]
        if cursor is None:
            break
    assert len(seen) == len(set(seen)) == sum(page["counts"].values())
    assert received == sorted(received, reverse=True)
    assert_problem(client.get("/v1/batches", params={"cursor": "nonsense"}, headers=bearer(world.admin)), 422,
                   "$.query.cursor")
    assert_problem(client.get("/v1/batches", params={"status": "lost"}, headers=bearer(world.admin)), 422)


# --------------------------------------------------------------------------- segments


def _bearing_deg(lon1, lat1, lon2, lat2) -> float:
    x = math.radians(lon2 - lon1) * math.cos(math.radians((lat1 + lat2) / 2))
    y = math.radians(lat2 - lat1)
    return math.degrees(math.atan2(x, y)) % 360.0


def _heading_diff(a, b) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def test_segments_are_a_geojson_feature_collection_with_the_contract_properties(client, world):
    bbox = "11.96,57.69,11.99,57.71"  # around the class C road only
    r = client.get("/v1/segments", params={"bbox": bbox}, headers=bearer(world.viewer))
    assert r.status_code == 200
    body = r.json()
    assert body["type"] == "FeatureCollection" and "next_cursor" in body and body["next_cursor"] is None
    feats = body["features"]
    assert 6 <= len(feats) <= 20  # 600 m of road in 50-200 m segments
    for f in feats:
        assert f["type"] == "Feature" and f["geometry"]["type"] == "LineString"
        coords = f["geometry"]["coordinates"]
        assert len(coords) >= 2
        for lon, lat in coords:  # RFC 7946: lon, lat -- the road is at lon 11.97, lat 57.70
            assert 11.96 < lon < 11.99 and 57.69 < lat < 57.71, (lon, lat)
        p = f["properties"]
        assert set(CONTRACT_PROPERTIES) <= set(p), set(CONTRACT_PROPERTIES) - set(p)
        # the line runs in the direction of travel
        assert _heading_diff(_bearing_deg(*coords[0], *coords[-1]), C_HEADING) < 30
        assert _heading_diff(p["heading_deg"], C_HEADING) < 30
        assert p["iso_class"] in "ABCDEFGH" and p["gd_n0_m3"] > 0 and p["iri_m_per_km"] > 0
        assert 25 <= p["length_m"] <= 250 and 0 <= p["confidence"] <= 1
        assert 1 <= p["passes"] <= 2 and p["vehicles"] == 1  # car A only, two trips
        assert 0 < p["n_min_cycles_per_m"] < p["n_max_cycles_per_m"]
        # updated_at is the time of the newest pass (trip c-1 drove 10:00:00-10:00:30, c-2 11:00:00-11:00:30)
        newest = "2026-12-13T11:00:" if p["passes"] == 2 else "2026-12-13T1"
        assert p["updated_at"].endswith("Z") and p["updated_at"].startswith(newest), p["updated_at"]
        assert p["updated_at"][:16] in ("2026-12-13T10:00", "2026-12-13T11:00"), p["updated_at"]
    # the two passes of one car over a class C road say C
    assert sum(f["properties"]["iso_class"] == "C" for f in feats) >= 0.8 * len(feats)
    assert any(f["properties"]["passes"] == 2 for f in feats)


def test_segment_paging_walks_every_feature_exactly_once(client, world):
    everything = [f["properties"]["segment_id"] for f in features(client, world.viewer)]
    assert len(everything) > 4
    seen, cursor, pages = [], None, 0
    while True:
        params = {"bbox": WHOLE_WORLD, "limit": 2, **({"cursor": cursor} if cursor else {})}
        body = client.get("/v1/segments", params=params, headers=bearer(world.viewer)).json()
        pages += 1
        assert len(body["features"]) <= 2
        seen += [f["properties"]["segment_id"] for f in body["features"]]
        cursor = body["next_cursor"]
        if cursor is None:
            break
        assert pages < 1000
    assert len(seen) == len(set(seen)) and sorted(seen) == sorted(everything)
    assert pages == math.ceil(len(everything) / 2) or pages == math.ceil(len(everything) / 2) + 1


def test_segment_filters(client, world):
    allf = features(client, world.viewer)
    props = [f["properties"] for f in allf]

    def ids(pred):
        return {p["segment_id"] for p in props if pred(p)}

    got = {f["properties"]["segment_id"] for f in features(client, world.viewer, min_passes=2)}
    assert got == ids(lambda p: p["passes"] >= 2) and 0 < len(got) < len(props)
    classes = sorted({p["iso_class"] for p in props})
    assert len(classes) >= 2  # class C and class E roads
    for cls in classes:
        got = {f["properties"]["segment_id"] for f in features(client, world.viewer, iso_class=cls)}
        assert got == ids(lambda p, c=cls: p["iso_class"] == c) and got
    got = {f["properties"]["segment_id"] for f in features(client, world.viewer, iso_class=",".join(classes[:2]))}
    assert got == ids(lambda p: p["iso_class"] in classes[:2])
    # the class E road was driven on 2026-12-15; everything else on 2026-12-13
    got = {f["properties"]["segment_id"] for f in features(client, world.viewer, updated_since="2026-12-14T00:00:00Z")}
    e_segments = {s["segment_id"] for v in world.done_b.values() for s in v["segments"]}
    assert got == e_segments and got
    assert features(client, world.viewer, updated_since="2027-01-01T00:00:00Z") == []


@pytest.mark.parametrize("params, path", [
    ({"bbox": "12,57"}, "$.query.bbox"),
    ({"bbox": "a,b,c,d"}, "$.query.bbox"),
    ({"bbox": "12,58,11,57"}, "$.query.bbox"),  # min after max
    ({"bbox": "11,57,200,58"}, "$.query.bbox"),
    ({}, "$.query.bbox"),
    ({"bbox": WHOLE_WORLD, "limit": 10001}, "$.query.limit"),
    ({"bbox": WHOLE_WORLD, "iso_class": "Z"}, "$.query.iso_class"),
    ({"bbox": WHOLE_WORLD, "updated_since": "yesterday"}, "$.query.updated_since"),
])
def test_bad_segment_query_gets_422(client, world, params, path):
    assert_problem(client.get("/v1/segments", params=params, headers=bearer(world.viewer)), 422, path)


def test_one_segment_has_psd_octave_bands_and_history(client, world):
    best = max(features(client, world.viewer, min_passes=2), key=lambda f: f["properties"]["passes"])
    sid = best["properties"]["segment_id"]
    r = client.get(f"/v1/segments/{sid}", headers=bearer(world.b.token))
    assert r.status_code == 200
    f = r.json()
    assert f["type"] == "Feature" and f["geometry"] == best["geometry"] and f["properties"] == best["properties"]
    n, g = np.asarray(f["psd"]["n_cycles_per_m"]), np.asarray(f["psd"]["gd_m3"])
    assert n.size == g.size >= 5 and np.all(np.diff(n) > 0) and np.all(g > 0)
    # the pooled PSD of a class C road is near Gd(n0) = 256e-6 m^3 at 0.1 cycles/m, falling as n^-2
    assert 64e-6 < float(np.exp(np.interp(np.log(0.1), np.log(n), np.log(g)))) < 1024e-6
    assert g[0] > 10 * g[-1]
    bands = f["octave_bands"]
    assert bands and all({"n_c_cycles_per_m", "gd_m3", "iso_class"} <= set(b) for b in bands)
    assert all(b["iso_class"] in "ABCDEFGH" and b["gd_m3"] > 0 for b in bands)
    assert [b["n_c_cycles_per_m"] for b in bands] == sorted(b["n_c_cycles_per_m"] for b in bands)
    hist = f["history"]
    assert len(hist) == best["properties"]["passes"] == 2
    times = [h["passed_at"] for h in hist]
    assert times == sorted(times, reverse=True)  # newest first
    assert {h["batch_id"] for h in hist} <= {b["batch_id"] for b in world.c1 + world.c2}
    page = client.get(f"/v1/segments/{sid}", params={"history_limit": 1, "history_offset": 1},
                      headers=bearer(world.viewer)).json()["history"]
    assert page == hist[1:2]


@pytest.mark.parametrize("change, paths", [
    ({"lat": None}, ["$.query.lat"]),
    ({"lon": "east"}, ["$.query.lon"]),
    ({"heading_deg": 360}, ["$.query.heading_deg"]),
    ({"speed_mps": 0}, ["$.query.speed_mps"]),
    ({"speed_mps": "nan", "lat": 91}, ["$.query.speed_mps", "$.query.lat"]),
    ({"horizon_m": "inf"}, ["$.query.horizon_m"]),
])
def test_road_ahead_query_gets_422_naming_each_bad_parameter(client, world, change, paths):
    params = dict(lat=C_START[0], lon=C_START[1], heading_deg=C_HEADING, speed_mps=20) | change
    params = {k: v for k, v in params.items() if v is not None}
    body = assert_problem(client.get("/v1/road-ahead", params=params, headers=bearer(world.viewer)), 422, *paths)
    assert len(body["errors"]) == len(paths)


def test_road_ahead_rejects_a_horizon_over_5000_m(client, world):
    r = client.get("/v1/road-ahead", params=dict(lat=C_START[0], lon=C_START[1], heading_deg=C_HEADING, speed_mps=20,
                                                 horizon_m=6000), headers=bearer(world.viewer))
    assert_problem(r, 422, "$.query.horizon_m")
    r = client.post("/v1/road-ahead", json={"route": {"type": "LineString", "coordinates": [[11.97, 57.7]]},
                                            "speed_mps": 20}, headers=bearer(world.viewer))
    assert_problem(r, 422, "$.route.coordinates")


# --------------------------------------------------------------------------- operations


def test_health_readiness_and_metrics_are_open(client, world):
    assert client.get("/healthz").status_code == 200
    r = client.get("/readyz")
    assert r.status_code == 200
    body = r.json()
    assert body["checks"] and all(v == "ok" for v in body["checks"].values())
    assert {"database", "migrations", "worker"} <= set(body["checks"])
    r = client.get("/metrics")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    done = metric(client, "roadahead_batches", '{status="done"}')
    assert done >= len(world.c1 + world.c2 + world.e1)
    assert re.search(r'^roadahead_http_requests_total\{method="POST",route="/v1/batches",status="202"\} [1-9]',
                     r.text, re.M)
    assert re.search(r'^roadahead_http_requests_total\{method="GET",route="/v1/segments",status="200"\} [1-9]',
                     r.text, re.M)
    assert "roadahead_http_request_seconds_bucket" in r.text
    assert "roadahead_queue_depth" in r.text and "roadahead_batch_processing_seconds" in r.text


CONTRACT_PATHS = {
    "/v1/vehicle-models": {"post"}, "/v1/vehicle-models/{}": {"get"}, "/v1/vehicles": {"post"},
    "/v1/vehicles/{}": {"delete"}, "/v1/tokens": {"post"}, "/v1/tokens/{}": {"delete"},
    "/v1/batches": {"post"}, "/v1/batches/{}": {"get"}, "/v1/segments": {"get"}, "/v1/segments/{}": {"get"},
    "/v1/road-ahead": {"get", "post"}, "/healthz": {"get"}, "/readyz": {"get"}, "/metrics": {"get"},
}


def test_openapi_describes_the_contract_and_docs_are_open(client):
    r = client.get("/openapi.json")
    assert r.status_code == 200
    doc = r.json()
    paths = {re.sub(r"\{[^}]+\}", "{}", p): {m for m in ops if m in ("get", "post", "delete")}
             for p, ops in doc["paths"].items()}
    for p, methods in CONTRACT_PATHS.items():
        assert p in paths, f"{p} missing from /openapi.json"
        assert methods <= paths[p], (p, paths[p])
    schemas = doc["components"]["schemas"]
    batch_in = schemas["BatchIn"]
    assert {"batch_id", "trip_id", "seq", "start_time", "sample_rate_hz", "corners", "gps"} <= \
        set(batch_in["properties"])
    body = doc["paths"]["/v1/batches"]["post"]["requestBody"]["content"]["application/json"]["schema"]
    assert body == {"$ref": "#/components/schemas/BatchIn"}
    docs = client.get("/docs")
    assert docs.status_code == 200 and "text/html" in docs.headers["content-type"]
