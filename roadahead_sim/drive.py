"""The drive: a nonlinear quarter car driven over a road and logged through noisy sensors.

:func:`simulate_drive` composes the other modules: the road
(:mod:`roadahead_sim.roads`) and the speed (:mod:`roadahead_sim.speed`) go
into the compiled fine-step loop (:mod:`roadahead_sim.dynamics`) with the
control law and the anti-alias front end (:mod:`roadahead_sim.sensors`); the
loop's true channels are then read through the sensors and GPS fixes are made
along the path (:mod:`roadahead_sim.gps`). :class:`Drive` holds what the car
logs and the truth; :mod:`roadahead_sim.writer` writes it as the CLI's
``.npz`` or as v1 batches.

References
----------
.. [1] Madhusudhana, "Road profile estimation and classification", Chalmers
   (MSc thesis, Chalmers University of Technology), eq. 2.1-2.2 and Table 2.1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.contract.constants import SAMPLE_RATE_RANGE_HZ
from estimator.vehicle import QuarterCar

from ._checks import as_rng, non_negative, positive
from .dynamics import CHANNEL, CHANNELS, STANDARD_GRAVITY_MPS2, damper_slopes, drive_kernel, internal_substeps
from .gps import GpsTrack, gps_track
from .roads import Road
from .sensors import ANTIALIAS_MODES, ControlLaw, SensorSpec, antialias_coefficients, measure
from .speed import cumulative_distance, motion_at, speed_grid

__all__ = ["SAMPLE_RATE_RANGE_HZ", "Drive", "simulate_drive", "simulate_model_error"]


@dataclass(frozen=True, eq=False)
class Drive:
    """One corner's simulated drive: what the car logs, and the truth.

    Measured (what a car would send): ``sprung_accel_mps2``, ``deflection_m``,
    ``damper_current_a``, ``measured_damper_force_n``,
    ``measured_speed_mps``, ``gps``.

    Truth (for checks), per sample at ``time_s``: ``damper_force_n``,
    ``speed_mps``, ``distance_m``, ``road_elevation_at_tyre_m``, ``states``
    (columns ``z_s, zd_s, z_us, zd_us`` [m, m/s, m, m/s]),
    ``true_sprung_accel_mps2``, ``true_unsprung_accel_mps2``,
    ``true_deflection_m``, ``applied_current_a`` (coil current),
    ``commanded_current_a``, ``tire_load_n`` (total, 0 while lifted off).

    ``car`` is the car simulated; ``model_car`` the one an estimator should
    be told (``car`` itself unless :func:`simulate_model_error` made it).
    ``liftoff_fraction`` is the share of internal steps with tyre load <= 0.
    """

    sample_rate_hz: float
    time_s: np.ndarray
    sprung_accel_mps2: np.ndarray
    deflection_m: np.ndarray
    damper_current_a: np.ndarray
    measured_damper_force_n: np.ndarray
    measured_speed_mps: np.ndarray
    damper_force_n: np.ndarray
    speed_mps: np.ndarray
    distance_m: np.ndarray
    road_elevation_at_tyre_m: np.ndarray
    states: np.ndarray
    true_sprung_accel_mps2: np.ndarray
    true_unsprung_accel_mps2: np.ndarray
    true_deflection_m: np.ndarray
    applied_current_a: np.ndarray
    commanded_current_a: np.ndarray
    tire_load_n: np.ndarray
    gps: GpsTrack
    car: QuarterCar
    model_car: QuarterCar
    road: Road
    sensor: SensorSpec
    control: ControlLaw
    internal_rate_hz: float
    controller_rate_hz: float
    liftoff_fraction: float

    @property
    def n_samples(self) -> int:
        return int(self.time_s.size)

    @property
    def duration_s(self) -> float:
        return self.n_samples / self.sample_rate_hz


def simulate_drive(car: QuarterCar, road: Road, *, speed_mps: Any, sample_rate_hz: float,
                   rng: np.random.Generator | int | None, duration_s: float | None = None,
                   start_m: float | None = None, sensor: SensorSpec | None = None,
                   control: ControlLaw | None = None, internal_rate_hz: float | None = None,
                   tire_liftoff: bool = True, tire_damping_n_s_per_m: float = 0.0,
                   travel_limit_m: float | None = None, bump_stop_stiffness_n_per_m: float | None = None,
                   start_lat_lon: tuple[float, float] = (57.7, 11.97), heading_deg: float = 45.0,
                   curve_radius_m: float | None = None, gps_rate_hz: float = 10.0, gps_noise_m: float = 3.0,
                   gps_noise_correlation_s: float = 10.0, gps_speed_noise_mps: float = 0.1,
                   gps_heading_noise_deg: float = 1.0, model_car: QuarterCar | None = None) -> Drive:
    """Drive a nonlinear quarter car over a road and log it through noisy sensors.

    RK4 at ``internal_substeps(fs) * fs`` (>= 10 kHz and >= 8 fs) of::

        m_s  zdd_s  = -k_s d - F(v, i)
        m_us zdd_us =  k_s d + F(v, i) + (N - F0)
        N = max(0, F0 + k_t (z_r - z_us) + c_t (zd_r - zd_us)),  F0 = (m_s + m_us) g

    (eq. 2.1-2.2 of [1] while the tyre is in contact and ``c_t = 0``), with
    ``F`` the damper map's bilinear, clamped force, ``i`` the coil current
    of ``control`` and ``z_r`` the road at ``x(t) = start_m + integral of
    speed``. The car starts at rest in static equilibrium over the road (a
    short start transient follows; skip ~2 s in accuracy checks). Sensors:
    see :class:`SensorSpec`; GPS: fixes at ``gps_rate_hz``.

    Parameters
    ----------
    car : QuarterCar
        The car simulated (the truth).
    road : Road
    speed_mps : float, SpeedProfile, callable, array or (time_s, speed_mps)
        Ground speed, >= 0: a constant; a profile; a function of time [s];
        one value per output sample; or samples at given times. [m/s]
    sample_rate_hz : float
        Output rate, 50-5000 (the v1 contract). [Hz]
    rng : numpy.random.Generator, int or None
        Random source for sensor and GPS noise.
    duration_s : float, optional
        Drive length; default: the profile's length, or until the road ends
        for a constant speed. The road must cover it. [s]
    start_m : float, optional
        Where on the road the tyre starts (default the road's start). [m]
    sensor : SensorSpec, default SensorSpec()
    control : ControlLaw, default ControlLaw.skyhook()
    internal_rate_hz : float, optional
        Override of the internal rate (rounded up to whole steps per sample). [Hz]
    tire_liftoff : bool, default True
        Whether the tyre load is clamped at zero (False: a linear tyre that pulls).
    tire_damping_n_s_per_m : float, default 0
        Tyre damping ``c_t`` (the estimator's model has none). [N s/m]
    travel_limit_m : float, optional
        Free travel from the static position each way; beyond it a linear
        bump stop of ``bump_stop_stiffness_n_per_m`` (default 10 k_s) acts.
        Default: unlimited (classes F-H at speed then deflect far more than a
        real suspension, ~0.1 m, could). [m]
    start_lat_lon, heading_deg : GPS start [deg] and initial course [deg from north].
    curve_radius_m : float, optional
        Constant-curvature path (positive turns right); default straight. [m]
    gps_rate_hz : float, default 10
        At least 1 Hz (the contract). [Hz]
    gps_noise_m, gps_noise_correlation_s : float
        Position error std per axis and its correlation time. [m], [s]
    gps_speed_noise_mps, gps_heading_noise_deg : float
        Speed and course noise std (course noise grows below 2 m/s). [m/s], [deg]
    model_car : QuarterCar, optional
        The car an estimator is told (stored on the drive; default ``car``).

    Returns
    -------
    Drive

    Examples
    --------
    >>> from estimator.vehicle import THESIS_QUARTER_CAR
    >>> from roadahead_sim.roads import iso8608_road
    >>> road = iso8608_road("C", length_m=300.0, rng=1)
    >>> drive = simulate_drive(THESIS_QUARTER_CAR, road, speed_mps=20.0, sample_rate_hz=500.0,
    ...                        duration_s=10.0, rng=2)
    >>> drive.n_samples, drive.internal_rate_hz
    (5000, 10000.0)
    """
    fs = positive("sample_rate_hz", sample_rate_hz)
    lo_hz, hi_hz = SAMPLE_RATE_RANGE_HZ
    if not (lo_hz <= fs <= hi_hz):
        raise ValueError(f"sample_rate_hz must be {lo_hz:g}-{hi_hz:g}, {sample_rate_hz!r} was given")
    gps_rate = positive("gps_rate_hz", gps_rate_hz)
    if gps_rate < 1.0:
        raise ValueError(f"gps_rate_hz must be at least 1 Hz (the v1 contract), {gps_rate_hz!r} was given")
    if duration_s is not None:
        duration_s = positive("duration_s", duration_s)
    sensor = SensorSpec() if sensor is None else sensor
    control = ControlLaw.skyhook() if control is None else control
    gen = as_rng(rng)
    substeps = internal_substeps(fs, internal_rate_hz)
    fi = fs * substeps
    h = 1.0 / fi
    x_start = road.start_m if start_m is None else float(start_m)
    if not (road.start_m <= x_start < road.end_m):
        raise ValueError(f"start_m must lie on the road ({road.start_m}-{road.end_m} m), {start_m!r} was given")

    dt, v_grid, dur = speed_grid(speed_mps, fs, duration_s)
    v_grid = np.ascontiguousarray(v_grid, dtype=float)
    if not np.all(np.isfinite(v_grid)) or np.any(v_grid < 0.0):
        raise ValueError("speed_mps must be finite and >= 0 (the car drives forward)")
    xn = cumulative_distance(v_grid, dt, x_start)
    road_end = road.end_m
    if dur is None:  # a constant speed: until the road ends
        if v_grid[0] <= 0.0:
            raise ValueError("duration_s is required when the speed is 0")
        dur = (road_end - x_start) / v_grid[0]
        n_out = int(math.floor(dur * fs))
        x_end = motion_at(np.array([n_out / fs]), dt, v_grid, xn)[0][0]
        while n_out > 0 and x_end > road_end:
            n_out -= 1
            x_end = motion_at(np.array([n_out / fs]), dt, v_grid, xn)[0][0]
    else:
        n_out = int(math.floor(dur * fs + 1e-9))
        x_end = motion_at(np.array([n_out / fs]), dt, v_grid, xn)[0][0]
        if x_end > road_end + 1e-9:
            raise ValueError(f"the road ends at {road_end:.1f} m but the drive reaches {x_end:.1f} m; "
                             f"shorten duration_s or lengthen the road")
    if n_out < 2:
        raise ValueError(f"the drive is shorter than two samples ({dur!r} s at {fs} Hz)")

    damper = car.damper
    i_lo = float(damper.current_a[0]) if control.min_current_a is None else float(control.min_current_a)
    i_hi = float(damper.current_a[-1]) if control.max_current_a is None else float(control.max_current_a)
    ctrl_steps = max(1, int(round(fi / control.rate_hz)))
    tau = control.current_time_constant_s
    lag = 0.0 if tau == 0.0 else math.exp(-h / tau)  # exact first-order step for a held command
    ctrl = np.array([0.0 if control.kind == "constant" else 1.0,
                     control.current_a if control.current_a is not None else i_lo,
                     i_lo, i_hi, control.saturation_velocity_mps, float(ctrl_steps), lag])
    f0 = (car.sprung_mass_kg + car.unsprung_mass_kg) * STANDARD_GRAVITY_MPS2
    p = np.array([1.0 / car.sprung_mass_kg, 1.0 / car.unsprung_mass_kg, car.spring_stiffness_n_per_m,
                  car.tire_stiffness_n_per_m, non_negative("tire_damping_n_s_per_m", tire_damping_n_s_per_m),
                  f0, 1.0 if tire_liftoff else 0.0,
                  math.inf if travel_limit_m is None else positive("travel_limit_m", travel_limit_m),
                  non_negative("bump_stop_stiffness_n_per_m", bump_stop_stiffness_n_per_m)
                  if bump_stop_stiffness_n_per_m is not None else 10.0 * car.spring_stiffness_n_per_m])
    aa_b, aa_a = antialias_coefficients(sensor, fs, substeps)
    out = np.empty((len(CHANNELS), n_out))
    n_lift = drive_kernel(n_out, substeps, h, p, road.start_m, 1.0 / road.spacing_m, road.elevation_m, dt, v_grid, xn,
                          damper.velocity_mps, damper.current_a, np.ascontiguousarray(damper.force_table_n),
                          damper_slopes(damper), ctrl, ANTIALIAS_MODES[sensor.antialias], aa_b, aa_a, out)

    col = {name: out[i] for name, i in CHANNEL.items()}
    t = np.arange(n_out) / fs
    readings = measure(sensor, col, fs, gen)

    gps = gps_track(t, col["x"] - x_start, col["speed"], start_lat_lon=start_lat_lon, heading_deg=heading_deg,
                    curve_radius_m=curve_radius_m, gps_rate_hz=gps_rate, gps_noise_m=non_negative(
                        "gps_noise_m", gps_noise_m), gps_noise_correlation_s=non_negative(
                        "gps_noise_correlation_s", gps_noise_correlation_s),
                    gps_speed_noise_mps=non_negative("gps_speed_noise_mps", gps_speed_noise_mps),
                    gps_heading_noise_deg=non_negative("gps_heading_noise_deg", gps_heading_noise_deg), gen=gen)
    return Drive(
        sample_rate_hz=fs, time_s=t, sprung_accel_mps2=readings.sprung_accel_mps2,
        deflection_m=readings.deflection_m, damper_current_a=readings.damper_current_a,
        measured_damper_force_n=readings.measured_damper_force_n, measured_speed_mps=readings.measured_speed_mps,
        damper_force_n=col["force"],
        speed_mps=col["speed"], distance_m=col["x"], road_elevation_at_tyre_m=col["z_r"],
        states=out[0:4].T.copy(), true_sprung_accel_mps2=col["zdd_s"], true_unsprung_accel_mps2=col["zdd_us"],
        true_deflection_m=col["z_s"] - col["z_us"], applied_current_a=col["current"],
        commanded_current_a=col["current_cmd"], tire_load_n=col["tire_load"], gps=gps, car=car,
        model_car=car if model_car is None else model_car, road=road, sensor=sensor, control=control,
        internal_rate_hz=fi, controller_rate_hz=fi / ctrl_steps,
        liftoff_fraction=n_lift / float(n_out * substeps))


def simulate_model_error(model_car: QuarterCar, road: Road, *, mass_factor: float = 1.0,
                         stiffness_factor: float = 1.0, damper_factor: float = 1.0, **kwargs) -> Drive:
    """A drive of a car that differs from the one the estimator is told.

    The simulated car is ``model_car.perturbed(mass_factor=..., stiffness_factor=...,
    damper_factor=...)``; the drive's ``model_car`` is ``model_car``, the
    one to give the estimator. Other keywords go to :func:`simulate_drive`.
    """
    true_car = model_car.perturbed(mass_factor=positive("mass_factor", mass_factor),
                                   stiffness_factor=positive("stiffness_factor", stiffness_factor),
                                   damper_factor=positive("damper_factor", damper_factor))
    return simulate_drive(true_car, road, model_car=model_car, **kwargs)
