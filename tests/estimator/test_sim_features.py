"""The simulator's road features and tyre envelope (roadahead_sim.features), proved by simulation."""

import numpy as np
import pytest

from estimator.vehicle import THESIS_QUARTER_CAR as CAR
from roadahead_sim.drive import simulate_drive
from roadahead_sim.features import Feature, place_features, rigid_circle_envelope, tyre_envelope
from roadahead_sim.roads import Road, iso8608_road


def _flat(length_m=200.0, dx=0.01):
    x = np.arange(0.0, length_m + 0.5 * dx, dx)
    return Road.from_profile(x, np.zeros_like(x))


def test_shapes_and_truth():
    road, truth = place_features(_flat(), [Feature("pothole", 50.0, 0.05, 1.0), Feature("bump", 100.0, 0.08, 3.0),
                                           Feature("joint", 150.0, 0.02, step_up=False)], tyre_radius_m=None)
    z = road.elevation_at
    assert z(50.0) == pytest.approx(-0.05) and z(50.45) == pytest.approx(-0.05) and z(50.6) == 0.0
    assert z(100.0) == pytest.approx(0.08) and 0.0 < z(101.0) < 0.08 and z(98.4) == 0.0
    assert z(149.0) == 0.0 and z(151.0) == pytest.approx(-0.02) and z(150.0) == pytest.approx(-0.05)
    assert [t.kind for t in truth] == ["pothole", "bump", "joint"]
    assert [t.amplitude_m for t in truth] == [0.05, 0.08, 0.02]
    with pytest.raises(ValueError, match="overlap"):
        place_features(_flat(), [Feature("pothole", 50.0, 0.05, 1.0), Feature("pothole", 50.8, 0.05, 1.0)])


def test_envelope_bridges_a_narrow_hole_and_is_the_road_for_a_tiny_radius():
    flat = _flat(20.0)
    road, truth = place_features(flat, [Feature("pothole", 10.0, 0.08, 0.3)], tyre_radius_m=None)
    env = rigid_circle_envelope(road.elevation_m, road.spacing_m, 0.3)
    # a 0.3 m wide hole under a 0.3 m radius: the circle's sag over the opening, far above the bottom
    sag = 0.3 - np.sqrt(0.3**2 - 0.15**2)  # the circle rests on the two top corners
    assert env.min() > -0.05 and env.min() == pytest.approx(-sag, abs=0.002)
    # a long hole is reached: its flat bottom is wider than the tyre
    long_road, _ = place_features(flat, [Feature("pothole", 10.0, 0.05, 1.5)], tyre_radius_m=None)
    assert rigid_circle_envelope(long_road.elevation_m, 0.01, 0.3).min() == pytest.approx(-0.05)
    # the envelope never lies below the road, and a tiny tyre is the road itself
    rough = iso8608_road("D", length_m=50.0, rng=3)
    env_r = tyre_envelope(rough).elevation_m
    assert np.all(env_r >= rough.elevation_m)
    np.testing.assert_array_equal(tyre_envelope(rough, 0.004).elevation_m, rough.elevation_m)
    small = rigid_circle_envelope(rough.elevation_m, 0.01, 0.02)
    assert np.max(small - rough.elevation_m) < 0.1 * np.max(env_r - rough.elevation_m)
    _, t_env = place_features(flat, [Feature("pothole", 10.0, 0.08, 0.3)])
    assert t_env[0].effective_amplitude_m == pytest.approx(sag, abs=0.002) and t_env[0].amplitude_m == 0.08


def test_tyre_does_not_reach_the_bottom_and_lifts_off_at_speed():
    base = iso8608_road("A", length_m=400.0, rng=5)
    deep, _ = place_features(base, [Feature("pothole", 200.0, 0.08, 0.3)])
    run = {"speed_mps": 25.0, "sample_rate_hz": 1000.0, "rng": 1, "duration_s": 14.0}
    d = simulate_drive(CAR, deep, **run)
    plain = simulate_drive(CAR, tyre_envelope(base), **run)
    near = np.abs(d.distance_m - 200.0) < 2.0
    # the road under the tyre, and the wheel, stay well above the 80 mm bottom
    base_here = base.elevation_at(200.0)
    assert d.road_elevation_at_tyre_m[near].min() - base_here > -0.06
    assert (d.states[near, 2].min() - base_here) > -0.06
    # the tyre leaves the road over the hole (load clamped at zero), and not on the plain road
    assert np.any(d.tire_load_n[near] == 0.0) and d.liftoff_fraction > 0.0
    assert plain.liftoff_fraction == 0.0
    # without lift-off the linear tyre pulls the wheel down: the two differ
    pull = simulate_drive(CAR, deep, tire_liftoff=False, **run)
    assert pull.states[near, 2].min() < d.states[near, 2].min() - 1e-3


def test_a_fleet_drives_over_its_features_and_carries_their_place_on_the_ground():
    from roadahead_sim.fleet import DEMO_HEADING_DEG, DEMO_START_LAT_LON, simulate_fleet
    from roadahead_sim.gps import straight_path_lat_lon

    kw = dict(sections=(("A", 150.0),), passes_per_car=1, cars=["thesis-sedan"], seed=4)
    feats = (Feature("bump", 60.0, 0.06, 3.0), Feature("pothole", 100.0, 0.05, 0.8))
    with_features, _ = simulate_fleet(**kw, features=feats)
    plain, _ = simulate_fleet(**kw)
    assert plain[0].features == ()
    truth = with_features[0].features
    assert [(t.placed.kind, t.placed.center_m) for t in truth] == [("bump", 60.0), ("pothole", 100.0)]
    for t in truth:
        assert (t.lat, t.lon) == straight_path_lat_lon(DEMO_START_LAT_LON, DEMO_HEADING_DEG, t.placed.center_m)
    # the same random stream and speed, another road: over the features the deflection differs by centimetres
    fs = plain[0].batches[0]["sample_rate_hz"]
    at_bump = int(fs * 55.0 / with_features[0].speed_mps)
    a = np.concatenate([b["corners"]["FL"]["deflection_m"] for b in with_features[0].batches])
    b = np.concatenate([b["corners"]["FL"]["deflection_m"] for b in plain[0].batches])
    assert with_features[0].speed_mps == plain[0].speed_mps
    assert np.max(np.abs(a[at_bump:] - b[at_bump:])) > 0.01


def test_a_fleet_of_many_passes_has_driven_every_one_by_now():
    """The server refuses a batch more than MAX_CLOCK_AHEAD_S (300 s) ahead of its clock: a fleet's trips, ten
    minutes apart, all lie in the past however many passes there are (``roadahead demo --passes 6``)."""
    from datetime import UTC, datetime, timedelta

    from roadahead_sim.fleet import simulate_fleet

    fleet, _ = simulate_fleet(sections=(("A", 60.0),), passes_per_car=6, seed=1)
    assert len(fleet) == 18
    now = datetime.now(UTC)
    for p in fleet:
        last = p.batches[-1]
        n = len(last["corners"]["FL"]["deflection_m"])
        end = datetime.fromisoformat(last["start_time"]) + timedelta(seconds=n / last["sample_rate_hz"])
        assert end < now, (p.trip_id, end, now)
