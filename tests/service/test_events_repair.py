"""Road events over simulated passes through the real processing: a missed pass, a repair, and road ahead.

One class A road with four features (tests/factories/event_pooling.py: the simulator's shapes, three cars,
10-20 m/s, 200-1000 Hz, sensor, lift-off and GPS noise on). Five passes, of which the third drives the road
without the pothole at 600 m (it misses it); then four passes over the road with the pothole at 150 m
repaired. The pooling rule (app.events.pooling, RECENT_PASSES = 3): an event is gone when none of its last 3
passes detected it, so a miss of one in five leaves it active and a repair turns it gone at the third pass
after it, within the issue's 4.
"""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.events.pooling import RECENT_PASSES
from roadahead_sim.features import Feature, place_features
from roadahead_sim.roads import iso8608_road
from tests.factories.event_pooling import (
    HEADING_DEG,
    TAIL_M,
    PassSpec,
    PooledRoad,
    along_of,
    ground_point,
    match,
    truth_of,
)
from tests.factories.service import bearer, make_settings

LENGTH_M = 760.0
REPAIRED = Feature("pothole", 150.0, 0.05, 0.8)
MISSED = Feature("pothole", 600.0, 0.045, 0.9)
OTHERS = [Feature("bump", 300.0, 0.06, 1.5, shape="circular"), Feature("joint", 450.0, 0.025, step_up=True)]
SPECS = [PassSpec("thesis-sedan", 15.0, 500.0, 11), PassSpec("hatchback", 12.0, 200.0, 12),
         PassSpec("suv", 20.0, 1000.0, 13), PassSpec("thesis-sedan", 10.0, 200.0, 14),
         PassSpec("hatchback", 18.0, 500.0, 15)]
REPAIR_SPECS = [PassSpec("suv", 15.0, 500.0, 21), PassSpec("thesis-sedan", 20.0, 1000.0, 22),
                PassSpec("hatchback", 12.0, 200.0, 23), PassSpec("suv", 10.0, 500.0, 24)]
CAR_AT_M = 40.0  # where road ahead is asked from, before every feature


def _road(features):
    base = iso8608_road("A", length_m=LENGTH_M + TAIL_M + 60.0, rng=np.random.default_rng(77))
    return place_features(base, features)


@pytest.fixture(scope="module")
def history(tmp_path_factory):
    """The events after each pass: {"after_5": [...], "repair": [[...] after each repair pass]}, and the road."""
    full, placed = _road([REPAIRED, *OTHERS, MISSED])
    without_missed, _ = _road([REPAIRED, *OTHERS])
    repaired, _ = _road([*OTHERS, MISSED])
    truth = truth_of(placed, full.start_m)
    pr = PooledRoad(tmp_path_factory.mktemp("repair"))
    drive_m = LENGTH_M + TAIL_M
    out: dict = {"truth": truth, "db": pr, "after_each": []}
    for k, spec in enumerate(SPECS):
        pr.drive(without_missed if k == 2 else full, spec, drive_m)
        out["after_each"].append(pr.events())
    out["repair"] = []
    for spec in REPAIR_SPECS:
        pr.drive(repaired, spec, drive_m)
        out["repair"].append(pr.events())
    yield out
    pr.dispose()


def _by_truth(truth, events):
    rows, _extra = match(truth, events)
    return {(r["truth"].kind, round(r["truth"].center_m)): r["event"] for r in rows}


def test_five_passes_find_every_feature_and_a_missed_pass_leaves_it_active(history):
    events = history["after_each"][4]
    found = _by_truth(history["truth"], events)
    assert all(e is not None for e in found.values()), found
    assert all(found[k]["properties"]["kind"] == k[0] for k in found), found
    missed = found[("pothole", 600)]["properties"]
    assert missed["status"] == "active" and missed["passes_detected"] == 4 and missed["passes_over"] == 5, missed
    full = found[("pothole", 150)]["properties"]
    assert full["passes_detected"] == full["passes_over"] == 5 and full["status"] == "active"
    assert missed["confidence"] < full["confidence"]  # a miss costs confidence, not the status
    # the pass without it did not make it gone in between either
    after_miss = _by_truth(history["truth"], history["after_each"][2])[("pothole", 600)]
    assert after_miss is not None and after_miss["properties"]["status"] == "active"


def test_a_repaired_pothole_turns_gone_within_four_passes_and_the_rest_stays_active(history):
    truth = history["truth"]
    statuses = []
    for events in history["repair"]:
        e = _by_truth(truth, events)[("pothole", 150)]
        assert e is not None  # it is kept, as gone, not dropped
        statuses.append(e["properties"]["status"])
    assert statuses == ["active"] * (RECENT_PASSES - 1) + ["gone"] * (len(REPAIR_SPECS) - RECENT_PASSES + 1), statuses
    assert "gone" in statuses[:4]
    last = _by_truth(truth, history["repair"][-1])
    for key, e in last.items():
        if key != ("pothole", 150):
            assert e is not None and e["properties"]["status"] == "active", (key, e)
    gone = last[("pothole", 150)]["properties"]
    assert gone["passes_detected"] == 5 and gone["passes_over"] == 9
    # no event on the repaired spot but the gone one
    assert sum(1 for f in history["repair"][-1] if f["properties"]["status"] == "active"
               and abs(along_of(f) - REPAIRED.center_m) < 10.0) == 0


@pytest.fixture(scope="module")
def client(history):
    settings = make_settings(history["db"].settings.database_url, "admin-token-for-repair")
    from app.main import create_app

    with TestClient(create_app(settings)) as c:
        yield c


def test_gone_events_are_listed_with_status_gone_and_readable_by_id(history, client):
    h = bearer("admin-token-for-repair")
    lat, lon = ground_point(REPAIRED.center_m)
    bbox = f"{lon - 0.01},{lat - 0.01},{lon + 0.02},{lat + 0.02}"
    default = client.get("/v1/events", params={"bbox": bbox}, headers=h).json()["features"]
    gone = client.get("/v1/events", params={"bbox": bbox, "status": "gone"}, headers=h).json()["features"]
    every = client.get("/v1/events", params={"bbox": bbox, "status": "all"}, headers=h).json()["features"]
    (g,) = [f for f in gone if abs(along_of(f) - REPAIRED.center_m) < 10.0]
    assert g["properties"]["status"] == "gone" and g["properties"]["kind"] == "pothole"
    assert g["id"] not in {f["id"] for f in default} and g["id"] in {f["id"] for f in every}
    assert all(f["properties"]["status"] == "active" for f in default) and len(default) >= 3  # the three not repaired
    r = client.get(f"/v1/events/{g['id']}", headers=h)
    assert r.status_code == 200
    body = r.json()
    assert body["properties"]["status"] == "gone" and len(body["detections"]) >= 5


def test_road_ahead_lists_the_active_events_with_offsets_within_5_m_of_the_truth(history, client):
    lat, lon = ground_point(CAR_AT_M)
    r = client.get("/v1/road-ahead", params=dict(lat=lat, lon=lon, heading_deg=HEADING_DEG, speed_mps=15.0,
                                                 horizon_m=1000.0), headers=bearer("admin-token-for-repair"))
    assert r.status_code == 200, r.text
    segs = r.json()["segments"]
    listed = [e for s in segs for e in s["events"]]
    reach_m = segs[-1]["offset_end_m"] if segs else 0.0
    # the truth still on the road after the repair, within the answer's reach
    want = [(f.center_m - CAR_AT_M, f.kind) for f in sorted([*OTHERS, MISSED], key=lambda f: f.center_m)
            if f.center_m - CAR_AT_M <= reach_m - 5.0]
    assert len(want) >= 3, (reach_m, want)
    assert [e["kind"] for e in listed] == [k for _d, k in want], (listed, want)
    for e, (d, _k) in zip(listed, want, strict=True):
        assert abs(e["offset_m"] - d) <= 5.0, (e, d)
    offsets = [e["offset_m"] for e in listed]
    assert offsets == sorted(offsets)
