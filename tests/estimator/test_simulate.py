"""Tests of the simulator (``roadahead_sim``).

The simulator is the yardstick for the whole estimator, so it is pinned to
outside authorities where there are any: the analytic frequency response of
the linear quarter car (its equations written out below, independently of
the module), the requested ISO 8608 PSD, static equilibrium, and
``DamperMap.force_n`` for the compiled map lookup.
"""

from __future__ import annotations

import json
from datetime import datetime

import numpy as np
import pytest
from scipy import signal

from estimator.vehicle import THESIS_QUARTER_CAR, DamperMap, QuarterCar
from roadahead_sim.drive import simulate_drive, simulate_model_error
from roadahead_sim.dynamics import STANDARD_GRAVITY_MPS2, damper_force_compiled
from roadahead_sim.gps import straight_path_lat_lon
from roadahead_sim.roads import ISO8608_CLASS_GD_N0_M3, Road, add_events, iso8608_road, shaped_noise_road
from roadahead_sim.sensors import ControlLaw, SensorSpec, sensor_frontend_response
from roadahead_sim.speed import speed_profile
from roadahead_sim.writer import to_batches, to_npz

CAR = THESIS_QUARTER_CAR


def linear_car(c_n_s_per_m: float) -> QuarterCar:
    """The thesis car with a linear damper F = c v (the map's rows are a straight line)."""
    f = c_n_s_per_m * 10.0
    damper = DamperMap([-10.0, 10.0], [0.3, 1.8], [[-f, f], [-f, f]])
    return QuarterCar(CAR.sprung_mass_kg, CAR.unsprung_mass_kg, CAR.spring_stiffness_n_per_m,
                      CAR.tire_stiffness_n_per_m, damper)


def quarter_car_response(car: QuarterCar, c: float, f_hz: np.ndarray):
    """Road -> (sprung acceleration, deflection) of the linear quarter car.

    From m_s s^2 Zs = -(k_s + c s)(Zs - Zus) and
    m_us s^2 Zus = (k_s + c s)(Zs - Zus) - k_t (Zus - Zr), s = j 2 pi f:

        [m_s s^2 + c s + k_s,   -(c s + k_s)             ] [Zs ]   [0     ]
        [-(c s + k_s),           m_us s^2 + c s + k_s + k_t] [Zus] = [k_t Zr]
    """
    s = 2j * np.pi * np.asarray(f_hz)
    ms, mus, ks, kt = car.sprung_mass_kg, car.unsprung_mass_kg, car.spring_stiffness_n_per_m, car.tire_stiffness_n_per_m
    a11 = ms * s**2 + c * s + ks
    a12 = -(c * s + ks)
    a22 = mus * s**2 + c * s + ks + kt
    det = a11 * a22 - a12 * a12
    zs = -a12 * kt / det
    zus = a11 * kt / det
    return s**2 * zs, zs - zus


def complex_amplitudes(t: np.ndarray, y: np.ndarray, f_hz: np.ndarray) -> np.ndarray:
    """Least-squares Y_i with y ~ Re(sum Y_i exp(j 2 pi f_i t)) + const."""
    w = 2 * np.pi * np.asarray(f_hz)
    basis = np.column_stack([np.cos(np.outer(t, w)), np.sin(np.outer(t, w)), np.ones_like(t)])
    coef = np.linalg.lstsq(basis, y, rcond=None)[0]
    n = len(f_hz)
    return coef[:n] - 1j * coef[n:2 * n]


# ---------------------------------------------------------------- (1) frequency response


@pytest.mark.parametrize("sensor", [SensorSpec.ideal(), SensorSpec.noiseless(),
                                    SensorSpec.noiseless(antialias="mean")],
                         ids=["point-samples", "butterworth2", "mean"])
def test_linear_car_matches_analytic_frequency_response(sensor):
    """A multi-sine road at 10 m/s through a linear damper gives the analytic response within 1 %.

    Tones from below the body mode (1.3 Hz) past wheel hop (12.4 Hz) to 25 Hz;
    the sensor front end's own known response multiplies the car's. 1 % is
    the brief's bound; RK4 at 10 kHz and a 1 mm road grid are ~1e-5 off.
    """
    c = 2500.0
    car = linear_car(c)
    v = 10.0
    f_hz = np.array([0.7, 1.3, 2.5, 5.0, 9.0, 12.0, 25.0])
    amp = 0.002
    x = np.arange(0.0, 320.0, 0.001)
    phases = np.linspace(0.0, 2.0, f_hz.size)
    z = sum(amp * np.sin(2 * np.pi * (f / v) * x + p) for f, p in zip(f_hz, phases, strict=False))
    road = Road.from_profile(x, z)
    drive = simulate_drive(car, road, speed_mps=v, sample_rate_hz=500.0, duration_s=30.0, rng=0,
                           sensor=sensor, control=ControlLaw.constant(1.0))
    assert drive.liftoff_fraction == 0.0  # the linear regime the analytic response describes
    keep = drive.time_s >= 8.0  # the start transient has decayed by e^-16 (body mode, zeta 0.24)
    t = drive.time_s[keep]
    zr = complex_amplitudes(t, drive.road_elevation_at_tyre_m[keep], f_hz)
    acc = complex_amplitudes(t, drive.sprung_accel_mps2[keep], f_hz) / zr
    defl = complex_amplitudes(t, drive.deflection_m[keep], f_hz) / zr
    h_acc, h_defl = quarter_car_response(car, c, f_hz)
    front = sensor_frontend_response(f_hz, sample_rate_hz=500.0, sensor=sensor)
    np.testing.assert_array_less(np.abs(acc / (h_acc * front) - 1.0), 0.01)
    np.testing.assert_array_less(np.abs(defl / (h_defl * front) - 1.0), 0.01)
    if sensor.antialias == "butterworth2":
        # The front end matters: ignoring its phase at 25 Hz would be > 1 % off.
        assert abs(acc[-1] / h_acc[-1] - 1.0) > 0.01


def test_true_states_give_back_the_road():
    """The sign convention of method.md: z_r = z_us + (m_us zdd_us - k_s d - F) / k_t, exactly."""
    road = iso8608_road("D", length_m=400.0, rng=3)
    drive = simulate_drive(CAR, road, speed_mps=20.0, sample_rate_hz=1000.0, duration_s=15.0, rng=4,
                           sensor=SensorSpec.ideal(), tire_liftoff=False)
    d = drive.true_deflection_m
    zr = drive.states[:, 2] + (CAR.unsprung_mass_kg * drive.true_unsprung_accel_mps2
                               - CAR.spring_stiffness_n_per_m * d - drive.damper_force_n) / CAR.tire_stiffness_n_per_m
    np.testing.assert_allclose(zr, drive.road_elevation_at_tyre_m, rtol=0, atol=1e-9)
    # and the sprung-mass equation: m_s zdd_s = -k_s d - F
    np.testing.assert_allclose(CAR.sprung_mass_kg * drive.true_sprung_accel_mps2,
                               -CAR.spring_stiffness_n_per_m * d - drive.damper_force_n, rtol=0, atol=1e-6)


# ---------------------------------------------------------------- (2) road generators


def _welch_ratio(roads, lo, hi):
    # Hann, not the estimator's Hamming: Hamming's far sidelobes fall only 6 dB/octave and
    # leak the steep low-n energy upwards (measured here: +10 % at 3-6 cycles/m for w = 2.5,
    # x3.4 for w = 3); Hann's fall 18 dB/octave, so this checks the generator, not the window.
    ratios = []
    for road in roads:
        n, p = signal.welch(road.elevation_m, fs=1.0 / road.spacing_m, window="hann", nperseg=8192)
        sel = (n >= lo) & (n < hi)
        ratios.append(p[sel] / road.model_psd_m3(n[sel]))
    return float(np.mean(ratios))


OCTAVES = [(0.1 * 2**k, 0.2 * 2**k) for k in range(6)]  # 0.1-6.4 cycles/m


@pytest.mark.parametrize("make", [
    lambda seed: iso8608_road("C", length_m=2000.0, rng=seed),
    lambda seed: iso8608_road(3e-4, length_m=2000.0, waviness=2.5, rng=seed),
    lambda seed: shaped_noise_road("E", length_m=2000.0, rng=seed),
], ids=["iso-C", "iso-w2.5", "shaped-E"])
def test_road_psd_matches_the_requested_spectrum(make):
    """Welch over 16 realisations recovers the model PSD: 3 % overall, 8 % per octave.

    Per bin the Welch estimate scatters ~15 % (about 45 segments a road), so
    16 roads leave ~4 % per bin, ~1-2 % per octave band (>= 8 bins) and
    ~0.3 % over all bins; the bounds are a few sigma above that.
    """
    roads = [make(seed) for seed in range(16)]
    assert abs(_welch_ratio(roads, 0.1, 6.4) - 1.0) < 0.03
    for lo, hi in OCTAVES:
        assert abs(_welch_ratio(roads, lo, hi) - 1.0) < 0.08, (lo, hi)


def test_class_letter_is_the_geometric_mean_and_periodogram_is_chi_square():
    road = iso8608_road("b", length_m=500.0, rng=1)
    assert road.gd_n0_m3 == ISO8608_CLASS_GD_N0_M3["B"] == 64e-6
    # Complex Gaussian coefficients: the raw periodogram / model is exponential (chi-square 2 / 2),
    # whose std equals its mean (fixed-amplitude random phases would give std 0).
    z = road.elevation_m
    n = np.fft.rfftfreq(z.size, road.spacing_m)
    p = 2 * road.spacing_m * np.abs(np.fft.rfft(z)) ** 2 / z.size
    sel = (n > 0.05) & (n < 5.0)
    r = p[sel] / road.model_psd_m3(n[sel])
    assert abs(r.mean() - 1.0) < 0.05 and abs(r.std() - 1.0) < 0.1
    with pytest.raises(ValueError, match="iso_class_or_gd_n0"):
        iso8608_road("Z", length_m=100.0, rng=0)


# ---------------------------------------------------------------- (3) static equilibrium


def test_flat_road_is_static_equilibrium():
    """Gravity is removed: on a flat road nothing moves, the tyre carries (m_s + m_us) g."""
    road = Road.from_profile(np.arange(0.0, 700.0, 0.01), np.zeros(70000))
    drive = simulate_drive(CAR, road, speed_mps=20.0, sample_rate_hz=500.0, duration_s=30.0, rng=0,
                           sensor=SensorSpec.noiseless())
    for arr in (drive.states, drive.sprung_accel_mps2, drive.deflection_m, drive.damper_force_n):
        assert np.max(np.abs(arr)) < 1e-12
    np.testing.assert_allclose(drive.tire_load_n, (CAR.sprung_mass_kg + CAR.unsprung_mass_kg) * STANDARD_GRAVITY_MPS2)
    np.testing.assert_allclose(drive.distance_m, 20.0 * drive.time_s, rtol=0, atol=1e-9)
    # With the default ("noise on") sensors: the accelerometer reads its bias, the
    # deflection sensor its quantised noise around zero.
    noisy = simulate_drive(CAR, road, speed_mps=20.0, sample_rate_hz=500.0, duration_s=30.0, rng=1)
    spec = noisy.sensor
    assert abs(noisy.sprung_accel_mps2.mean() - spec.accel_bias_mps2) < 0.01
    q = noisy.deflection_m / spec.deflection_quantum_m
    np.testing.assert_allclose(q, np.round(q), atol=1e-6)
    assert abs(noisy.deflection_m.std() - spec.deflection_noise_std_m) < 0.1 * spec.deflection_noise_std_m


# ---------------------------------------------------------------- (4) compiled damper map


IRREGULAR_MAP = DamperMap([-2.0, -0.3, -0.05, 0.0, 0.02, 0.1, 0.5, 3.0], [0.2, 0.9, 2.0],
                          np.outer([1.0, 2.0, 3.5], [-2000, -700, -200, 0, 150, 500, 1500, 4000]))


@pytest.mark.parametrize("damper", [CAR.damper, IRREGULAR_MAP], ids=["thesis", "irregular"])
def test_compiled_damper_lookup_equals_force_n(damper):
    """Inside, outside (clamped) and exactly on the grid, in velocity and current."""
    rng = np.random.default_rng(0)
    vg, cg = damper.velocity_mps, damper.current_a
    v = np.concatenate([rng.uniform(1.5 * vg[0], 1.5 * vg[-1], 20000), np.repeat(vg, cg.size), vg])
    c = np.concatenate([rng.uniform(cg[0] - 0.5, cg[-1] + 0.5, 20000), np.tile(cg, vg.size),
                        rng.uniform(cg[0], cg[-1], vg.size)])
    np.testing.assert_allclose(damper_force_compiled(damper, v, c), damper.force_n(v, c), rtol=1e-12, atol=1e-9)


def test_force_in_the_loop_is_the_map_force():
    """The force the loop applied equals force_n(true v, applied current), skyhook-controlled."""
    road = iso8608_road("E", length_m=600.0, rng=5)
    drive = simulate_drive(CAR, road, speed_mps=25.0, sample_rate_hz=500.0, duration_s=20.0, rng=6)
    v = drive.states[:, 1] - drive.states[:, 3]
    np.testing.assert_allclose(drive.damper_force_n, CAR.damper.force_n(v, drive.applied_current_a),
                               rtol=1e-12, atol=1e-9)
    cur = drive.applied_current_a
    assert cur.min() >= CAR.damper.current_a[0] - 1e-12 and cur.max() <= CAR.damper.current_a[-1] + 1e-12
    assert np.mean(cur < 0.35) > 0.2 and np.mean(cur > 1.7) > 0.05  # the law uses its whole range


def test_skyhook_command_is_held_at_the_controller_rate():
    road = iso8608_road("D", length_m=300.0, rng=7)
    drive = simulate_drive(CAR, road, speed_mps=20.0, sample_rate_hz=500.0, duration_s=10.0, rng=8,
                           control=ControlLaw.skyhook(current_time_constant_s=0.0))
    assert drive.controller_rate_hz == 100.0
    changes = np.flatnonzero(np.diff(drive.commanded_current_a) != 0.0) + 1
    assert changes.size > 50 and np.all(changes % 5 == 0)  # 100 Hz updates at 500 Hz samples
    np.testing.assert_array_equal(drive.applied_current_a, drive.commanded_current_a)  # no coil lag asked


def test_tyre_lifts_off_over_a_pothole():
    flat = Road.from_profile(np.arange(0.0, 300.0, 0.01), np.zeros(30000))
    road = add_events(flat, positions_m=[100.0], heights_m=[-0.06], lengths_m=[0.5])
    kw = dict(speed_mps=20.0, sample_rate_hz=1000.0, duration_s=10.0, rng=0, sensor=SensorSpec.ideal())
    lifted = simulate_drive(CAR, road, **kw)
    assert lifted.tire_load_n.min() == 0.0 and lifted.liftoff_fraction > 0.0
    pulling = simulate_drive(CAR, road, tire_liftoff=False, **kw)
    assert pulling.tire_load_n.min() < 0.0  # the linear tyre would have pulled the wheel down
    assert np.max(np.abs(lifted.states[:, 2] - pulling.states[:, 2])) > 1e-3


def test_bump_stop_limits_travel_on_a_rough_road():
    road = iso8608_road("F", length_m=500.0, rng=9)
    kw = dict(speed_mps=20.0, sample_rate_hz=500.0, duration_s=20.0, rng=0, sensor=SensorSpec.ideal())
    free = simulate_drive(CAR, road, **kw)
    stopped = simulate_drive(CAR, road, travel_limit_m=0.08, **kw)
    assert np.abs(free.true_deflection_m).max() > 0.2  # an F road at 20 m/s: far past real travel
    assert np.abs(stopped.true_deflection_m).max() < 0.5 * np.abs(free.true_deflection_m).max()
    # The logged force stays the damper's own (the bump stop is a separate force).
    v = stopped.states[:, 1] - stopped.states[:, 3]
    np.testing.assert_allclose(stopped.damper_force_n, CAR.damper.force_n(v, stopped.applied_current_a),
                               rtol=1e-12, atol=1e-9)


# ---------------------------------------------------------------- (5) formats


@pytest.mark.parametrize("duration_s,expected_lengths_s", [(34.0, [10, 10, 10, 4]), (30.5, [10, 10, 10.5])])
def test_batches_follow_the_contract_and_reassemble_the_drive(duration_s, expected_lengths_s):
    road = iso8608_road("C", length_m=800.0, rng=2)
    drive = simulate_drive(CAR, road, speed_mps=20.0, sample_rate_hz=500.0, duration_s=duration_s, rng=3)
    batches = to_batches(drive, 10.0, "trip-1", corner="FR", start_time="2026-12-13T10:00:00.000Z")
    json.dumps(batches)  # JSON-serialisable as is
    assert [b["seq"] for b in batches] == list(range(len(batches)))
    assert len({b["batch_id"] for b in batches}) == len(batches)
    t_first = datetime.fromisoformat(batches[0]["start_time"].replace("Z", "+00:00"))
    offset = 0
    for b in batches:
        corner = b["corners"]["FR"]
        lengths = {len(a) for a in corner.values()}
        assert len(lengths) == 1 and set(corner) == {"sprung_accel_mps2", "deflection_m", "damper_current_a"}
        n = lengths.pop()
        assert n >= b["sample_rate_hz"]  # at least one second
        t0 = (datetime.fromisoformat(b["start_time"].replace("Z", "+00:00")) - t_first).total_seconds()
        assert t0 == pytest.approx(offset / 500.0, abs=1e-6)
        g = b["gps"]
        ts = np.array(g["t_s"])
        assert len(ts) >= 2 and np.all(np.diff(ts) > 0) and ts[0] >= 0.0 and ts[-1] < n / 500.0
        assert np.max(np.diff(np.concatenate([ts, [n / 500.0]]))) <= 1.0 + 1e-9  # at least 1 Hz
        assert {len(v) for v in g.values()} == {len(ts)}
        assert all(0.0 <= h < 360.0 for h in g["heading_deg"])
        offset += n
    assert [len(b["corners"]["FR"]["deflection_m"]) / 500.0 for b in batches] == expected_lengths_s
    for key, whole in (("sprung_accel_mps2", drive.sprung_accel_mps2), ("deflection_m", drive.deflection_m),
                       ("damper_current_a", drive.damper_current_a)):
        np.testing.assert_array_equal(np.concatenate([b["corners"]["FR"][key] for b in batches]), whole)
    starts = np.cumsum([0] + [len(b["corners"]["FR"]["deflection_m"]) for b in batches[:-1]]) / 500.0
    t_gps = np.concatenate([np.array(b["gps"]["t_s"]) + s for b, s in zip(batches, starts, strict=False)])
    np.testing.assert_allclose(t_gps, drive.gps.t_s, atol=1e-9)
    np.testing.assert_array_equal(np.concatenate([b["gps"]["lat"] for b in batches]), drive.gps.lat)


def test_batches_can_carry_force_and_npz_has_the_cli_keys(tmp_path):
    road = iso8608_road("C", length_m=400.0, rng=2)
    drive = simulate_drive(CAR, road, speed_mps=15.0, sample_rate_hz=200.0, duration_s=12.0, rng=3)
    b = to_batches(drive, 5.0, "trip-2", damper_channel="force")
    assert set(b[0]["corners"]["FL"]) == {"sprung_accel_mps2", "deflection_m", "damper_force_n"}
    with pytest.raises(ValueError, match="chunk_s"):
        to_batches(drive, 0.5, "trip-2")
    to_npz(drive, tmp_path / "drive.npz")
    data = np.load(tmp_path / "drive.npz")
    assert set(data.files) == {"sample_rate_hz", "sprung_accel_mps2", "deflection_m", "damper_current_a",
                               "speed_mps", "lat", "lon", "heading_deg"}
    assert data["sample_rate_hz"].shape == () and float(data["sample_rate_hz"]) == 200.0
    assert {data[k].size for k in data.files if k != "sample_rate_hz"} == {drive.n_samples}
    np.testing.assert_array_equal(data["speed_mps"], drive.measured_speed_mps)


def test_gps_track_follows_the_drive():
    road = iso8608_road("C", length_m=1500.0, rng=2)
    kw = dict(speed_mps=20.0, sample_rate_hz=100.0, duration_s=60.0, rng=3, gps_noise_m=0.0,
              gps_speed_noise_mps=0.0, gps_heading_noise_deg=0.0)
    straight = simulate_drive(CAR, road, **kw)
    g = straight.gps
    assert np.allclose(np.diff(g.t_s), 0.1) and np.allclose(g.heading_deg, 45.0) and np.allclose(g.speed_mps, 20.0)
    # Distance between the first and last fix along a straight line: ~1180 m (flat-earth local frame).
    dn = np.deg2rad(g.lat[-1] - g.lat[0]) * 6.381e6  # WGS84 meridional radius at 57.7 deg
    de = np.deg2rad(g.lon[-1] - g.lon[0]) * 6.393e6 * np.cos(np.deg2rad(57.7))  # prime vertical
    assert np.hypot(dn, de) == pytest.approx(straight.distance_m[-1] - straight.distance_m[0], rel=2e-3)
    curved = simulate_drive(CAR, road, curve_radius_m=1000.0, **kw)
    turned = np.rad2deg((curved.distance_m[-1]) / 1000.0)
    assert curved.gps.heading_deg[-1] == pytest.approx(45.0 + turned, abs=0.2)
    # the noise-free track is the straight path's point at the distance driven (the fleet's feature truth)
    path_m = np.interp(g.t_s, straight.time_s, straight.distance_m - straight.distance_m[0])
    for k in (0, 150, g.t_s.size - 1):
        lat, lon = straight_path_lat_lon((57.7, 11.97), 45.0, float(path_m[k]))
        assert (lat, lon) == (pytest.approx(g.lat[k], abs=1e-9), pytest.approx(g.lon[k], abs=1e-9))


# ---------------------------------------------------------------- (6) speed profile


def test_a_stop_gives_zero_distance_advance():
    profile = speed_profile(15.0, duration_s=60.0, stops_s=[30.0], stop_hold_s=5.0, swing_mps=2.0)
    road = iso8608_road("C", length_m=900.0, rng=4)
    drive = simulate_drive(CAR, road, speed_mps=profile, sample_rate_hz=500.0, rng=5)
    assert drive.duration_s == pytest.approx(60.0, abs=0.01)
    # Inside the standstill (its two ends are where the car stops and starts, to rounding).
    stopped = (drive.time_s > 30.0 + 1e-6) & (drive.time_s < 35.0 - 1e-6)
    assert np.all(drive.speed_mps[stopped] == 0.0) and np.all(drive.measured_speed_mps[stopped] == 0.0)
    assert np.ptp(drive.distance_m[stopped]) == 0.0
    assert np.ptp(drive.road_elevation_at_tyre_m[stopped]) == 0.0
    assert np.all(np.diff(drive.distance_m) >= 0.0)
    np.testing.assert_allclose(drive.distance_m, profile.distance_m(drive.time_s), atol=1e-9)
    moving = drive.time_s < 20.0
    assert drive.speed_mps[moving].min() > 12.0 and drive.speed_mps.max() <= 17.0 + 1e-9
    # Peak deceleration is the one asked for (2.5 m/s^2 by default; the swing adds up to 0.42).
    assert np.max(-np.diff(profile.speed_mps) / profile.time_step_s) == pytest.approx(2.5, abs=0.45)


def test_start_from_rest_and_speed_forms():
    p = speed_profile(20.0, duration_s=30.0, start_from_rest=True)
    assert p(0.0) == 0.0 and p(29.0) == pytest.approx(20.0)
    road = iso8608_road("B", length_m=700.0, rng=1)
    per_sample = np.full(5000, 12.0)
    a = simulate_drive(CAR, road, speed_mps=per_sample, sample_rate_hz=500.0, rng=0, sensor=SensorSpec.ideal())
    b = simulate_drive(CAR, road, speed_mps=lambda t: 12.0 + 0.0 * t, duration_s=10.0, sample_rate_hz=500.0,
                       rng=0, sensor=SensorSpec.ideal())
    c = simulate_drive(CAR, road, speed_mps=12.0, duration_s=10.0, sample_rate_hz=500.0, rng=0,
                       sensor=SensorSpec.ideal())
    np.testing.assert_allclose(a.distance_m, c.distance_m, atol=1e-9)
    np.testing.assert_allclose(b.deflection_m, c.deflection_m, atol=1e-12)
    until_end = simulate_drive(CAR, road, speed_mps=25.0, sample_rate_hz=100.0, rng=0)
    assert until_end.distance_m[-1] <= road.end_m and until_end.distance_m[-1] > road.end_m - 1.0


# ---------------------------------------------------------------- model error and input checks


def test_model_error_drive_keeps_the_told_car():
    road = iso8608_road("C", length_m=300.0, rng=1)
    drive = simulate_model_error(CAR, road, mass_factor=1.1, damper_factor=0.8, speed_mps=20.0,
                                 sample_rate_hz=500.0, duration_s=5.0, rng=2)
    assert drive.model_car is CAR
    assert drive.car.sprung_mass_kg == pytest.approx(1.1 * CAR.sprung_mass_kg)
    np.testing.assert_allclose(drive.car.damper.force_table_n, 0.8 * CAR.damper.force_table_n)


def test_bad_inputs_name_the_argument():
    road = iso8608_road("C", length_m=100.0, rng=1)
    with pytest.raises(ValueError, match="sample_rate_hz must be 50-5000"):
        simulate_drive(CAR, road, speed_mps=10.0, sample_rate_hz=20.0, rng=0)
    with pytest.raises(ValueError, match="road ends"):
        simulate_drive(CAR, road, speed_mps=10.0, sample_rate_hz=100.0, duration_s=60.0, rng=0)
    with pytest.raises(ValueError, match="speed_mps must be finite and >= 0"):
        simulate_drive(CAR, road, speed_mps=-1.0, sample_rate_hz=100.0, duration_s=5.0, rng=0)
    with pytest.raises(ValueError, match="gps_rate_hz"):
        simulate_drive(CAR, road, speed_mps=10.0, sample_rate_hz=100.0, duration_s=5.0, rng=0, gps_rate_hz=0.5)
