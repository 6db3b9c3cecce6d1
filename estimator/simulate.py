"""Roads, drives and sensors for tests, benchmarks and the demo.

The estimator models the car as a *linear* quarter car with a nominal linear
damper plus a known force input, sees sampled data and takes a Welch PSD.
This simulator deliberately does not share those simplifications, so that a
test that passes here says something about the real thing:

- **Fine, accurate integration.** Classic fourth-order Runge-Kutta at an
  internal rate of at least ``max(10 kHz, 8 x sample_rate_hz)`` (a whole
  number of internal steps per output sample), independent of the sensor
  sample rate.
- **Nonlinear car.** The damper force is the map's bilinear, clamped
  ``force_n(v, current)`` (reimplemented in the compiled loop, equal to
  :meth:`estimator.vehicle.DamperMap.force_n`), and the tyre cannot pull:
  its total load ``N = max(0, F0 + k_t (z_r - z_us) + c_t (zd_r - zd_us))``
  with ``F0 = (m_s + m_us) g`` the static load (tyre lift-off).
- **Semi-active control** in the loop: a skyhook current law evaluated from
  the true states at a controller rate (held between updates), a first-order
  coil lag, and the applied current is what is logged (plus noise).
- **A sensor front end.** Accelerometer and deflection sensor pass an
  anti-alias low-pass at the internal rate (2nd-order Butterworth at
  ``0.4 fs`` by default, or a mean over the sample period), are then
  decimated, and get white noise, a bias with a random walk (accelerometer),
  quantisation and an offset. The current and speed get white noise.
- **GPS** at ``gps_rate_hz`` with time-correlated position error, speed and
  heading noise (heading noise grows as the car slows).

Sign convention (``docs/method.md`` section 1, as in
:mod:`estimator.vehicle`): states are deviations from static equilibrium
(gravity removed), ``d = z_s - z_us``, ``v = zd_s - zd_us``, ``F`` the
damper's resisting force with the sign of ``v``::

    m_s  zdd_s  = -k_s d - F
    m_us zdd_us =  k_s d + F + (N - F0)

(plus, optionally, a bump-stop force beside ``k_s d`` beyond a travel
limit), which, while the tyre is in contact and ``c_t = 0``, is eq. 2.1-2.2 of [1]
(``N - F0 = -k_t (z_us - z_r)``). The road under the tyre at time ``t`` is
``z_r(x(t))`` with ``x(t) = start_m + integral of speed``, interpolated
linearly on the road's fine grid.

Why numba: a nonlinear ODE (clamped table lookup, lift-off, a controller
with held output) over millions of internal steps cannot be vectorised over
time (each step needs the last); a Python loop manages ~1e5 RK4 steps per
second, the compiled loop (``@njit(cache=True)``) ~1.4e7 here, i.e. about
1400 simulated seconds per wall second at 500 Hz out (10 kHz inside).

Constants
---------
======================================  ==========================  ===========
name                                    value                       source
======================================  ==========================  ===========
``STANDARD_GRAVITY_MPS2``               9.80665 m/s^2               CGPM 1901
``ISO8608_N0_CYCLES_PER_M``             0.1 cycles/m                [2]
``ISO8608_CLASS_GD_N0_M3``              A 16e-6 ... H 262144e-6 m^3 [2], the
                                                                    geometric
                                                                    class means
``WGS84_SEMI_MAJOR_AXIS_M``             6378137 m                   WGS84
``WGS84_FLATTENING``                    1 / 298.257223563           WGS84
======================================  ==========================  ===========

References
----------
.. [1] Madhusudhana, "Road profile estimation and classification", Chalmers
   (MSc thesis, Chalmers University of Technology), eq. 2.1-2.2 and Table 2.1.
.. [2] ISO 8608:2016, "Mechanical vibration - Road surface profiles -
   Reporting of measured data".
.. [3] Dodds, C. J. and Robson, J. D., "The description of road surface
   roughness", J. Sound Vib. 31(2), 175-183, 1973.
.. [4] Shinozuka, M. and Jan, C.-M., "Digital simulation of random processes
   and its applications", J. Sound Vib. 25(1), 111-128, 1972.
.. [5] Karnopp, D., Crosby, M. J. and Harwood, R. A., "Vibration control
   using semi-active force generators", J. Eng. Ind. 96(2), 619-626, 1974.
.. [6] Tyan, F., Hong, Y.-F., Tu, S.-H. and Jeng, W. S., "Generation of
   random road profiles", J. Adv. Eng. 4(2), 2009 (filtered white noise
   and spectral methods compared).
"""

from __future__ import annotations

import math
import uuid
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime, timedelta
from typing import Any, TypedDict

import numpy as np
from numba import njit
from scipy import signal

from .iso8608 import ISO8608_CLASSES, N0_CYCLES_PER_M
from .vehicle import DamperMap, QuarterCar

__all__ = [
    "STANDARD_GRAVITY_MPS2",
    "ISO8608_N0_CYCLES_PER_M",
    "ISO8608_CLASS_GD_N0_M3",
    "EVENT_DEFAULTS",
    "Road",
    "iso8608_road",
    "shaped_noise_road",
    "add_events",
    "SpeedProfile",
    "speed_profile",
    "SensorSpec",
    "ControlLaw",
    "GpsTrack",
    "Drive",
    "simulate_drive",
    "simulate_model_error",
    "internal_substeps",
    "sensor_frontend_response",
    "damper_force_compiled",
]

#: Standard acceleration of gravity (3rd CGPM, 1901). [m/s^2]
STANDARD_GRAVITY_MPS2 = 9.80665

#: ISO 8608 reference spatial frequency [2]: the one table lives in ``estimator.iso8608``. [cycles/m]
ISO8608_N0_CYCLES_PER_M = N0_CYCLES_PER_M

#: ISO 8608 classes: the geometric mean Gd(n0) of each class [2], from ``estimator.iso8608``. [m^3]
ISO8608_CLASS_GD_N0_M3 = {c.letter: c.mean_gd_n0_m3 for c in ISO8608_CLASSES}

#: WGS84 ellipsoid (NIMA TR8350.2). [m], [-]
WGS84_SEMI_MAJOR_AXIS_M = 6378137.0
WGS84_FLATTENING = 1.0 / 298.257223563


class _EventDefaults(TypedDict):
    """The shape of :data:`EVENT_DEFAULTS`."""

    bump_fraction: float
    bump_height_m: tuple[float, float]
    bump_length_m: tuple[float, float]
    pothole_depth_m: tuple[float, float]
    pothole_length_m: tuple[float, float]


#: Random discrete events (ours, not from a standard): raised-cosine shapes.
#: Bumps like patches and joints, potholes as a tyre sees them (a tyre
#: bridges sharp edges, so the cosine is already the enveloped shape).
EVENT_DEFAULTS: _EventDefaults = {
    "bump_fraction": 0.5,             # share of events that are bumps [-]
    "bump_height_m": (0.01, 0.04),    # uniform range of bump heights [m]
    "bump_length_m": (0.5, 2.5),      # uniform range of bump lengths [m]
    "pothole_depth_m": (0.01, 0.05),  # uniform range of pothole depths [m]
    "pothole_length_m": (0.3, 1.0),   # uniform range of pothole lengths [m]
}

#: Minimum internal integration rate [Hz] and minimum internal steps per sample.
MIN_INTERNAL_RATE_HZ = 10_000.0
MIN_SUBSTEPS = 8

#: Sample-rate range of the v1 contract (api-v1.md, batches). [Hz]
SAMPLE_RATE_RANGE_HZ = (50.0, 5000.0)

_ANTIALIAS_MODES = {"none": 0, "butterworth2": 1, "mean": 2}


def _rng(rng: Any) -> np.random.Generator:
    """A Generator from a Generator, a seed, or None (fresh entropy)."""
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(rng)


def _positive(name: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, {value!r} was given") from None
    if not math.isfinite(x) or x <= 0.0:
        raise ValueError(f"{name} must be positive and finite, {value!r} was given")
    return x


def _non_negative(name: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, {value!r} was given") from None
    if not math.isfinite(x) or x < 0.0:
        raise ValueError(f"{name} must be non-negative and finite, {value!r} was given")
    return x


def _gd_n0(iso_class_or_gd_n0: Any) -> float:
    """Gd(n0) [m^3] from a class letter (its geometric mean) or a number."""
    if isinstance(iso_class_or_gd_n0, str):
        key = iso_class_or_gd_n0.strip().upper()
        if key not in ISO8608_CLASS_GD_N0_M3:
            raise ValueError(f"iso_class_or_gd_n0 must be a class A-H or Gd(n0) in m^3, "
                             f"{iso_class_or_gd_n0!r} was given")
        return ISO8608_CLASS_GD_N0_M3[key]
    return _positive("iso_class_or_gd_n0", iso_class_or_gd_n0)


# --------------------------------------------------------------------------- roads


@dataclass(frozen=True, eq=False)
class Road:
    """A road profile on a uniform distance grid.

    Parameters
    ----------
    distance_m : ndarray, shape (N,)
        Uniform, ascending distance grid. [m]
    elevation_m : ndarray, shape (N,)
        Road height at each distance. [m]
    gd_n0_m3 : float
        Gd(n0) the road was generated for (``nan`` if unknown). [m^3]
    waviness : float
        Exponent ``w`` of the generating PSD (``nan`` if unknown). [-]
    generator : str
        ``"iso8608"``, ``"shaped_noise"`` or ``"profile"``.
    n_band_cycles_per_m : tuple of float or None
        Band of the iso8608 generator. [cycles/m]
    cutoff_cycles_per_m : float or None
        Corner ``n_c`` of the shaped-noise generator. [cycles/m]
    event_positions_m : ndarray
        Starts of discrete events (bumps, potholes) added on top. [m]
    """

    distance_m: np.ndarray
    elevation_m: np.ndarray
    gd_n0_m3: float = float("nan")
    waviness: float = float("nan")
    generator: str = "profile"
    n_band_cycles_per_m: tuple | None = None
    cutoff_cycles_per_m: float | None = None
    event_positions_m: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self):
        x = np.ascontiguousarray(self.distance_m, dtype=float)
        z = np.ascontiguousarray(self.elevation_m, dtype=float)
        if x.ndim != 1 or x.shape != z.shape or x.size < 2:
            raise ValueError(f"distance_m and elevation_m must be 1-D of equal length >= 2, "
                             f"shapes {x.shape} and {z.shape} were given")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(z))):
            raise ValueError("distance_m and elevation_m must be finite")
        dx = np.diff(x)
        # The compiled loop indexes the road as x0 + i*dx: the grid must be uniform.
        if np.any(dx <= 0.0) or not np.allclose(dx, dx[0], rtol=1e-6, atol=0.0):
            raise ValueError("distance_m must be uniform and ascending (resample the profile first)")
        object.__setattr__(self, "distance_m", x)
        object.__setattr__(self, "elevation_m", z)
        object.__setattr__(self, "event_positions_m", np.asarray(self.event_positions_m, dtype=float))

    @classmethod
    def from_profile(cls, distance_m: Any, elevation_m: Any) -> Road:
        """A road from a measured or hand-made profile on a uniform grid."""
        return cls(np.asarray(distance_m, dtype=float), np.asarray(elevation_m, dtype=float))

    @property
    def spacing_m(self) -> float:
        """Grid spacing. [m]"""
        return float((self.distance_m[-1] - self.distance_m[0]) / (self.distance_m.size - 1))

    @property
    def start_m(self) -> float:
        return float(self.distance_m[0])

    @property
    def end_m(self) -> float:
        return float(self.distance_m[-1])

    @property
    def length_m(self) -> float:
        return self.end_m - self.start_m

    def elevation_at(self, distance_m: Any) -> np.ndarray:
        """Road height, linear between grid points, held beyond the ends. [m]"""
        return np.interp(distance_m, self.distance_m, self.elevation_m)

    def model_psd_m3(self, n_cycles_per_m: Any) -> np.ndarray:
        """The one-sided displacement PSD the road was generated from. [m^3]

        ``Gd(n0) (n / n0)^-w`` inside the band for ``iso8608`` roads;
        ``Gd(n0) n0^2 / (n^2 + n_c^2)`` for ``shaped_noise`` roads (valid
        well below the grid's Nyquist ``1 / (2 spacing)``, where the sampled
        process folds its tail back). Events are not included.
        """
        n = np.asarray(n_cycles_per_m, dtype=float)
        n0 = ISO8608_N0_CYCLES_PER_M
        if self.generator == "iso8608":
            assert self.n_band_cycles_per_m is not None  # an iso8608 road has its band
            lo, hi = self.n_band_cycles_per_m
            with np.errstate(divide="ignore"):
                g = self.gd_n0_m3 * (np.abs(n) / n0) ** (-self.waviness)
            return np.where((n >= lo) & (n <= hi), g, 0.0)
        if self.generator == "shaped_noise":
            nc = self.cutoff_cycles_per_m
            assert nc is not None  # a shaped_noise road has its cut-off
            return self.gd_n0_m3 * n0 ** 2 / (n ** 2 + nc ** 2)
        raise ValueError(f"a {self.generator!r} road has no model PSD")


def iso8608_road(iso_class_or_gd_n0: str | float, *, length_m: float, spacing_m: float = 0.01,
                 waviness: float = 2.0, rng: np.random.Generator | int | None,
                 n_band: tuple[float, float] = (0.005, 10.0), events_per_km: float = 0.0) -> Road:
    """A random road with the ISO 8608 displacement PSD, made by inverse FFT.

    ``Gd(n) = Gd(n0) (n / n0)^-w`` for ``n`` in ``n_band``, zero outside
    ([2], section 4 of method.md), ``n0 = 0.1 cycles/m``. Each FFT
    coefficient is complex Gaussian with ``E|Z_k|^2 = Gd(n_k) N / (2 dx)``,
    so the one-sided periodogram ``2 dx |Z_k|^2 / N`` has mean ``Gd(n_k)``
    and the chi-square-2 scatter of a real road's periodogram (the
    random-phase method of [4] with fixed amplitudes would not). The profile
    is periodic over its length.

    Parameters
    ----------
    iso_class_or_gd_n0 : str or float
        A class letter ``"A"``-``"H"`` (its geometric-mean Gd(n0), see
        ``ISO8608_CLASS_GD_N0_M3``) or Gd(n0) itself. [m^3]
    length_m : float
        Road length. [m]
    spacing_m : float, default 0.01
        Grid spacing; the band's upper end must stay below ``1 / (2 spacing)``. [m]
    waviness : float, default 2.0
        Exponent ``w``. [-]
    rng : numpy.random.Generator, int or None
        Random source or seed (``None``: fresh entropy).
    n_band : (float, float), default (0.005, 10.0)
        Spatial band carrying roughness. [cycles/m]
    events_per_km : float, default 0
        Mean rate of random bumps and potholes added (:func:`add_events`). [1/km]

    Returns
    -------
    Road

    Examples
    --------
    >>> road = iso8608_road("C", length_m=1000.0, rng=1)
    >>> round(road.gd_n0_m3 * 1e6), road.distance_m.size
    (256, 100001)
    """
    gd0 = _gd_n0(iso_class_or_gd_n0)
    length_m = _positive("length_m", length_m)
    dx = _positive("spacing_m", spacing_m)
    w = _positive("waviness", waviness)
    lo, hi = (float(n_band[0]), float(n_band[1]))
    nyq = 0.5 / dx
    if not (0.0 < lo < hi < nyq):
        raise ValueError(f"n_band must satisfy 0 < low < high < 1/(2 spacing_m) = {nyq:g} cycles/m, "
                         f"{n_band!r} was given")
    n_pts = int(round(length_m / dx)) + 1
    gen = _rng(rng)
    n = np.fft.rfftfreq(n_pts, dx)
    inside = (n >= lo) & (n <= hi)
    if not np.any(inside):
        raise ValueError(f"length_m {length_m} m resolves no frequency in n_band {n_band!r}")
    g = np.zeros_like(n)
    g[inside] = gd0 * (n[inside] / ISO8608_N0_CYCLES_PER_M) ** (-w)
    scale = np.sqrt(g * n_pts / (4.0 * dx))
    coef = scale * (gen.standard_normal(n.size) + 1j * gen.standard_normal(n.size))
    z = np.fft.irfft(coef, n=n_pts)  # Z_k is numpy's unnormalised forward sum; irfft divides by N
    road = Road(np.arange(n_pts) * dx, z, gd0, w, "iso8608", (lo, hi), None)
    if events_per_km > 0.0:
        road = _random_events(road, events_per_km, gen)
    return road


def shaped_noise_road(iso_class_or_gd_n0: str | float, *, length_m: float, spacing_m: float = 0.01,
                      cutoff_cycles_per_m: float = 0.01, rng: np.random.Generator | int | None,
                      events_per_km: float = 0.0) -> Road:
    """A random road from white noise through a first-order spatial filter.

    The filtered-white-noise road of [3] and [6]: ``dz/dx + 2 pi n_c z``
    driven by white noise, sampled exactly (an AR(1) recursion with
    ``a = exp(-2 pi n_c dx)``, started from its stationary distribution).
    Its one-sided PSD is::

        G(n) = Gd(n0) n0^2 / (n^2 + n_c^2)

    i.e. ISO 8608's ``w = 2`` above ``n_c`` and flat below, with no upper band
    limit (energy up to the grid's Nyquist, folded slightly near it). A
    second generator, unlike :func:`iso8608_road` in its statistics (time
    recursion, not FFT; no band edges), so tests do not rest on one.

    Parameters
    ----------
    iso_class_or_gd_n0 : str or float
        Class letter or Gd(n0). [m^3]
    length_m, spacing_m : float
        Length and grid spacing. [m]
    cutoff_cycles_per_m : float, default 0.01
        Corner ``n_c`` below which the PSD flattens. [cycles/m]
    rng : numpy.random.Generator, int or None
    events_per_km : float, default 0
        Random bumps and potholes (:func:`add_events`). [1/km]

    Examples
    --------
    >>> road = shaped_noise_road("B", length_m=200.0, rng=2)
    >>> road.generator, round(road.spacing_m, 3)
    ('shaped_noise', 0.01)
    """
    gd0 = _gd_n0(iso_class_or_gd_n0)
    length_m = _positive("length_m", length_m)
    dx = _positive("spacing_m", spacing_m)
    nc = _positive("cutoff_cycles_per_m", cutoff_cycles_per_m)
    n0 = ISO8608_N0_CYCLES_PER_M
    n_pts = int(round(length_m / dx)) + 1
    gen = _rng(rng)
    a = math.exp(-2.0 * math.pi * nc * dx)
    var = gd0 * n0 ** 2 * math.pi / (2.0 * nc)  # integral of G(n) over n >= 0 [m^2]
    u = gen.standard_normal(n_pts) * math.sqrt(var * (1.0 - a * a))
    u[0] = gen.standard_normal() * math.sqrt(var)  # stationary start
    z = signal.lfilter([1.0], [1.0, -a], u)
    road = Road(np.arange(n_pts) * dx, z, gd0, 2.0, "shaped_noise", None, nc)
    if events_per_km > 0.0:
        road = _random_events(road, events_per_km, gen)
    return road


def add_events(road: Road, *, positions_m: Any, heights_m: Any, lengths_m: Any) -> Road:
    """The road with raised-cosine bumps (height > 0) and potholes (< 0) added.

    Each event adds ``h (1 - cos(2 pi (x - x_e) / L)) / 2`` over
    ``x_e <= x <= x_e + L``. The road's ``gd_n0_m3`` stays the value it was
    generated for (the events are extra, not part of the PSD model).

    Parameters
    ----------
    road : Road
    positions_m, heights_m, lengths_m : array-like
        Start, signed height and length of each event. [m]
    """
    x0 = np.atleast_1d(np.asarray(positions_m, dtype=float))
    h = np.broadcast_to(np.asarray(heights_m, dtype=float), x0.shape)
    L = np.broadcast_to(np.asarray(lengths_m, dtype=float), x0.shape)
    if np.any(L <= 0.0):
        raise ValueError(f"lengths_m must be positive, {L.tolist()} was given")
    z = road.elevation_m.copy()
    x = road.distance_m
    for xe, he, le in zip(x0, h, L, strict=False):
        i0, i1 = np.searchsorted(x, [xe, xe + le])
        u = (x[i0:i1] - xe) / le
        z[i0:i1] += he * 0.5 * (1.0 - np.cos(2.0 * np.pi * u))
    return replace(road, elevation_m=z,
                   event_positions_m=np.sort(np.concatenate([road.event_positions_m, x0])))


def _random_events(road: Road, events_per_km: float, gen: np.random.Generator) -> Road:
    ev = EVENT_DEFAULTS
    count = gen.poisson(_non_negative("events_per_km", events_per_km) * road.length_m / 1000.0)
    pos = np.sort(gen.uniform(road.start_m, road.end_m - 3.0, count))
    bump = gen.random(count) < ev["bump_fraction"]
    heights = np.where(bump, gen.uniform(*ev["bump_height_m"], count), -gen.uniform(*ev["pothole_depth_m"], count))
    lengths = np.where(bump, gen.uniform(*ev["bump_length_m"], count), gen.uniform(*ev["pothole_length_m"], count))
    return add_events(road, positions_m=pos, heights_m=heights, lengths_m=lengths)


# --------------------------------------------------------------------------- speed


@dataclass(frozen=True, eq=False)
class SpeedProfile:
    """Ground speed on a uniform time grid, linear in between.

    Parameters
    ----------
    time_s : ndarray, shape (K,)
        ``0, dt, 2 dt, ...``. [s]
    speed_mps : ndarray, shape (K,)
        Speed, >= 0; exactly 0 while stopped. [m/s]
    """

    time_s: np.ndarray
    speed_mps: np.ndarray

    @property
    def time_step_s(self) -> float:
        return float(self.time_s[1] - self.time_s[0])

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1])

    def __call__(self, time_s: Any) -> np.ndarray:
        """Speed at ``time_s``, held beyond the ends. [m/s]"""
        return np.interp(time_s, self.time_s, self.speed_mps)

    def distance_m(self, time_s: Any) -> np.ndarray:
        """Distance travelled since t = 0 (exact integral of the linear speed). [m]"""
        xn = _cumulative_distance(self.speed_mps, self.time_step_s, 0.0)
        return _motion_np(np.asarray(time_s, dtype=float), self.time_step_s, self.speed_mps, xn)[0]


def speed_profile(cruise_mps: float, *, duration_s: float, stops_s: Sequence[float] = (),
                  stop_hold_s: float = 5.0, accel_mps2: float = 1.5, decel_mps2: float = 2.5,
                  swing_mps: float = 0.0, swing_period_s: float = 30.0, start_from_rest: bool = False,
                  time_step_s: float = 0.01) -> SpeedProfile:
    """A smooth speed profile: cruise, a slow swing, stops, a start from rest.

    ``v(t) = (cruise + swing sin(2 pi t / period)) e(t)``, where the envelope
    ``e`` falls as a half cosine from 1 to 0 before each stop (peak
    deceleration ``decel_mps2``, plus what the swing adds), is exactly 0 for
    ``stop_hold_s`` and rises back as a half cosine (peak ``accel_mps2``).

    Parameters
    ----------
    cruise_mps : float
        Cruising speed. [m/s]
    duration_s : float
        Length of the profile. [s]
    stops_s : sequence of float
        Times at which the car comes to rest. [s]
    stop_hold_s : float, default 5
        Standstill time at each stop. [s]
    accel_mps2, decel_mps2 : float
        Peak acceleration and deceleration of the ramps. [m/s^2]
    swing_mps, swing_period_s : float
        Amplitude and period of a sinusoidal speed variation. [m/s], [s]
    start_from_rest : bool
        Start at 0 and accelerate.
    time_step_s : float, default 0.01
        Grid step. [s]

    Examples
    --------
    >>> p = speed_profile(15.0, duration_s=60.0, stops_s=[30.0])
    >>> float(p(32.0)), round(float(p(10.0)), 1)
    (0.0, 15.0)
    """
    cruise = _positive("cruise_mps", cruise_mps)
    duration = _positive("duration_s", duration_s)
    dt = _positive("time_step_s", time_step_s)
    hold = _non_negative("stop_hold_s", stop_hold_s)
    acc = _positive("accel_mps2", accel_mps2)
    dec = _positive("decel_mps2", decel_mps2)
    swing = _non_negative("swing_mps", swing_mps)
    if swing >= cruise:
        raise ValueError(f"swing_mps must be below cruise_mps {cruise}, {swing_mps!r} was given")
    period = _positive("swing_period_s", swing_period_s)
    t = np.arange(int(math.ceil(duration / dt)) + 1) * dt
    base = cruise + swing * np.sin(2.0 * np.pi * t / period)

    def base_at(tt):
        return cruise + swing * math.sin(2.0 * math.pi * tt / period)

    env = np.ones_like(t)
    for t0 in stops_s:
        t0 = float(t0)
        if not (0.0 <= t0 <= duration):
            raise ValueError(f"stops_s must lie within 0-{duration} s, {t0!r} was given")
        # Half-cosine ramps: a ramp of length T from speed V has peak slope V pi / (2 T).
        t_brake = math.pi * base_at(t0) / (2.0 * dec)
        t_go = math.pi * base_at(t0 + hold) / (2.0 * acc)
        e = np.ones_like(t)
        brake = (t >= t0 - t_brake) & (t < t0)
        e[brake] = 0.5 * (1.0 + np.cos(np.pi * (t[brake] - (t0 - t_brake)) / t_brake))
        e[(t >= t0) & (t <= t0 + hold)] = 0.0
        go = (t > t0 + hold) & (t < t0 + hold + t_go)
        e[go] = 0.5 * (1.0 - np.cos(np.pi * (t[go] - t0 - hold) / t_go))
        env *= e
    if start_from_rest:
        t_go = math.pi * base_at(0.0) / (2.0 * acc)
        go = t < t_go
        env[go] *= 0.5 * (1.0 - np.cos(np.pi * t[go] / t_go))
    return SpeedProfile(t, base * env)


def _cumulative_distance(v: np.ndarray, dt: float, x0: float) -> np.ndarray:
    """Distance at the grid nodes: exact integral of the piecewise-linear speed."""
    return x0 + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])


def _motion_np(t: np.ndarray, dt: float, v: np.ndarray, xn: np.ndarray):
    """Vectorised twin of ``_motion``: (distance, speed) at times ``t``."""
    n = v.size
    i = np.minimum((t / dt).astype(np.int64), n - 1)
    tau = t - i * dt
    nxt = np.minimum(i + 1, n - 1)
    acc = np.where(i < n - 1, (v[nxt] - v[i]) / dt, 0.0)  # held beyond the grid
    return xn[i] + (v[i] + 0.5 * acc * tau) * tau, v[i] + acc * tau


# --------------------------------------------------------------------------- sensors and control


@dataclass(frozen=True)
class SensorSpec:
    """The car's sensors: noise, bias, quantisation and the anti-alias front end.

    Defaults ("noise on") describe an ordinary production car: a 16-bit MEMS
    accelerometer at +-2 g, a Hall-type ride-height sensor read to 0.05 mm,
    the damper ECU's current measurement, wheel-speed-based speed.

    Parameters
    ----------
    accel_noise_std_mps2 : float, default 0.02
        White noise per sample (about 150 ug/sqrt(Hz) over 250 Hz). [m/s^2]
    accel_bias_mps2 : float, default 0.05
        Constant bias. [m/s^2]
    accel_bias_random_walk_mps2_per_sqrt_s : float, default 0.001
        Bias random walk: its std grows as this times sqrt(t). [m/s^2/sqrt(s)]
    accel_quantum_mps2 : float, default 0.0006
        Resolution (4 g over 2^16 counts). [m/s^2]
    deflection_noise_std_m : float, default 1e-4
        White noise per sample. [m]
    deflection_quantum_m : float, default 5e-5
        Resolution. [m]
    deflection_offset_m : float, default 0
        Ride-height calibration offset. [m]
    current_noise_std_a : float, default 0.01
        White noise on the logged coil current. [A]
    force_noise_std_n : float, default 20
        White noise on a measured damper force (when a batch carries
        ``damper_force_n``). [N]
    speed_noise_std_mps : float, default 0.05
        White noise on the car's per-sample speed. [m/s]
    speed_scale_error : float, default 0
        Relative speed error (tyre radius): 0.01 reads 1 % fast. [-]
    antialias : {"butterworth2", "mean", "none"}
        Low-pass before decimation, run at the internal rate on acceleration
        and deflection: a 2nd-order Butterworth (bilinear, prewarped) at
        ``antialias_cutoff_ratio * fs``; the mean over the sample period
        (an integrating ADC); or point samples.
    antialias_cutoff_ratio : float, default 0.4
        Butterworth corner as a fraction of the sample rate. [-]
    """

    accel_noise_std_mps2: float = 0.02
    accel_bias_mps2: float = 0.05
    accel_bias_random_walk_mps2_per_sqrt_s: float = 0.001
    accel_quantum_mps2: float = 4.0 * STANDARD_GRAVITY_MPS2 / 2 ** 16
    deflection_noise_std_m: float = 1e-4
    deflection_quantum_m: float = 5e-5
    deflection_offset_m: float = 0.0
    current_noise_std_a: float = 0.01
    force_noise_std_n: float = 20.0
    speed_noise_std_mps: float = 0.05
    speed_scale_error: float = 0.0
    antialias: str = "butterworth2"
    antialias_cutoff_ratio: float = 0.4

    def __post_init__(self):
        for name in ("accel_noise_std_mps2", "accel_bias_random_walk_mps2_per_sqrt_s", "accel_quantum_mps2",
                     "deflection_noise_std_m", "deflection_quantum_m", "current_noise_std_a",
                     "force_noise_std_n", "speed_noise_std_mps"):
            _non_negative(name, getattr(self, name))
        if self.antialias not in _ANTIALIAS_MODES:
            raise ValueError(f"antialias must be one of {sorted(_ANTIALIAS_MODES)}, {self.antialias!r} was given")
        if not (0.0 < self.antialias_cutoff_ratio < 0.5):
            raise ValueError(f"antialias_cutoff_ratio must be in (0, 0.5), {self.antialias_cutoff_ratio!r} was given")

    @classmethod
    def noiseless(cls, **overrides) -> SensorSpec:
        """No noise, bias, offset or quantisation; the anti-alias front end kept."""
        zero: dict[str, Any] = dict(
                    accel_noise_std_mps2=0.0, accel_bias_mps2=0.0, accel_bias_random_walk_mps2_per_sqrt_s=0.0,
                    accel_quantum_mps2=0.0, deflection_noise_std_m=0.0, deflection_quantum_m=0.0,
                    deflection_offset_m=0.0, current_noise_std_a=0.0, force_noise_std_n=0.0,
                    speed_noise_std_mps=0.0, speed_scale_error=0.0)
        zero.update(overrides)
        return cls(**zero)

    @classmethod
    def ideal(cls) -> SensorSpec:
        """Noiseless point samples of the truth (no anti-alias filter)."""
        return cls.noiseless(antialias="none")


@dataclass(frozen=True)
class ControlLaw:
    """The damper's current law, run inside the simulation loop.

    ``kind="skyhook"``: a continuous skyhook [5] on the true states, updated
    at ``rate_hz`` and held::

        i = i_min + (i_max - i_min) min(1, |zd_s| / v_sat)   if zd_s v > 0
        i = i_min                                              otherwise

    (the damper can only supply the skyhook force ``-c zd_s`` when it
    resists the relative motion; ``v_sat`` sets how fast it firms up).
    ``kind="constant"``: ``current_a`` throughout. The coil follows the
    command with a first-order lag ``current_time_constant_s``; the coil
    current is what the force map sees and what is logged.

    Parameters
    ----------
    kind : {"skyhook", "constant"}
    current_a : float or None
        The constant current. [A]
    saturation_velocity_mps : float, default 0.1
        ``v_sat``. [m/s]
    rate_hz : float, default 100
        Controller rate (rounded to whole internal steps). [Hz]
    current_time_constant_s : float, default 0.005
        Coil lag (0: instantaneous). [s]
    min_current_a, max_current_a : float or None
        Current range (default: the damper map's grid ends). [A]
    """

    kind: str = "skyhook"
    current_a: float | None = None
    saturation_velocity_mps: float = 0.1
    rate_hz: float = 100.0
    current_time_constant_s: float = 0.005
    min_current_a: float | None = None
    max_current_a: float | None = None

    def __post_init__(self):
        if self.kind not in ("skyhook", "constant"):
            raise ValueError(f"kind must be 'skyhook' or 'constant', {self.kind!r} was given")
        if self.kind == "constant" and self.current_a is None:
            raise ValueError("a constant control law needs current_a")
        _positive("saturation_velocity_mps", self.saturation_velocity_mps)
        _positive("rate_hz", self.rate_hz)
        _non_negative("current_time_constant_s", self.current_time_constant_s)

    @classmethod
    def constant(cls, current_a: float, **kwargs) -> ControlLaw:
        return cls(kind="constant", current_a=float(current_a), **kwargs)

    @classmethod
    def skyhook(cls, **kwargs) -> ControlLaw:
        return cls(kind="skyhook", **kwargs)


# --------------------------------------------------------------------------- compiled core
#
# The leaf helpers are compiled with ``_nrt=False``: they never allocate, and
# without numba's runtime their array arguments carry no atomic reference
# counting, which otherwise cost ~40 ns per call here (measured: 48 ns vs 9 ns
# per damper lookup). The RK4 stages are a chain of dependent evaluations, so
# the loop is latency-bound: reciprocals replace divisions where the result
# need not match numpy bit for bit.


@njit(cache=True, _nrt=False)  # type: ignore[call-overload]  # _nrt: numba's private flag
def _current_bracket(c, cgrid):  # pragma: no cover - compiled
    """(k, t): the current clamped to the grid, its bracket and blend weight.

    As ``DamperMap.force_n``: ``k = searchsorted(grid, c, 'right') - 1``
    clipped to ``[0, I - 2]``, ``t = (c - grid[k]) / (grid[k + 1] - grid[k])``.
    (DamperMap guarantees at least two currents.)
    """
    ni = cgrid.shape[0]
    cc = c
    if cc < cgrid[0]:
        cc = cgrid[0]
    elif cc > cgrid[ni - 1]:
        cc = cgrid[ni - 1]
    k = 0
    while k < ni - 2 and cgrid[k + 1] <= cc:
        k += 1
    return k, (cc - cgrid[k]) / (cgrid[k + 1] - cgrid[k])


@njit(cache=True, _nrt=False)  # type: ignore[call-overload]  # _nrt: numba's private flag
def _damper_force_kt(v, k, t, vel, vel_scale, table, slopes):  # pragma: no cover - compiled
    """Map force at velocity v between current rows k and k + 1 (weight t).

    Each row as ``np.interp(v, vel, row)`` computes it (held beyond the ends;
    ``slope * (v - vel[j]) + row[j]`` inside, with numpy's slopes), then
    ``lo + t * (hi - lo)``. ``vel_scale = (J - 1) / (vel[-1] - vel[0])``
    only seeds the bracket search; the search itself is exact for any
    ascending grid.
    """
    nj = vel.shape[0]
    if v <= vel[0]:
        lo_f = table[k, 0]
        hi_f = table[k + 1, 0]
    elif v >= vel[nj - 1]:
        lo_f = table[k, nj - 1]
        hi_f = table[k + 1, nj - 1]
    else:
        j = int((v - vel[0]) * vel_scale)
        if j > nj - 2:
            j = nj - 2
        while j > 0 and vel[j] > v:
            j -= 1
        while j < nj - 2 and vel[j + 1] <= v:
            j += 1
        if v == vel[j]:
            lo_f = table[k, j]
            hi_f = table[k + 1, j]
        else:
            dv = v - vel[j]
            lo_f = slopes[k, j] * dv + table[k, j]
            hi_f = slopes[k + 1, j] * dv + table[k + 1, j]
    return lo_f + t * (hi_f - lo_f)


@njit(cache=True, _nrt=False)  # type: ignore[call-overload]  # _nrt: numba's private flag
def _damper_force(v, c, vel, cgrid, table, slopes):  # pragma: no cover - compiled
    """``DamperMap.force_n`` for one (velocity, current), same arithmetic. [N]"""
    k, t = _current_bracket(c, cgrid)
    scale = (vel.shape[0] - 1) / (vel[vel.shape[0] - 1] - vel[0])
    return _damper_force_kt(v, k, t, vel, scale, table, slopes)


def _slopes(damper: DamperMap) -> np.ndarray:
    """Per-interval slopes of each map row, computed as np.interp computes them. [N s/m]"""
    f = damper.force_table_n
    return np.ascontiguousarray(np.diff(f, axis=1) / np.diff(damper.velocity_mps)[None, :])


@njit(cache=True)
def _damper_force_many(v, c, vel, cgrid, table, slopes):  # pragma: no cover - compiled
    out = np.empty(v.shape[0])
    for i in range(v.shape[0]):
        out[i] = _damper_force(v[i], c[i], vel, cgrid, table, slopes)
    return out


@njit(cache=True, _nrt=False)  # type: ignore[call-overload]  # _nrt: numba's private flag
def _road_height(x, x0, inv_dx, z):  # pragma: no cover - compiled
    """Road height and slope at distance x, linear on the grid, held beyond it."""
    n = z.shape[0]
    u = (x - x0) * inv_dx
    if u <= 0.0:
        return z[0], 0.0
    i = int(u)
    if i >= n - 1:
        return z[n - 1], 0.0
    dz = z[i + 1] - z[i]
    return z[i] + (u - i) * dz, dz * inv_dx


@njit(cache=True, _nrt=False)  # type: ignore[call-overload]  # _nrt: numba's private flag
def _motion(t, dt, v, xn):  # pragma: no cover - compiled
    """Distance and speed at time t from a piecewise-linear speed on a uniform grid."""
    n = v.shape[0]
    i = int(t / dt)
    if i >= n - 1:
        return xn[n - 1] + v[n - 1] * (t - (n - 1) * dt), v[n - 1]
    tau = t - i * dt
    acc = (v[i + 1] - v[i]) / dt
    return xn[i] + (v[i] + 0.5 * acc * tau) * tau, v[i] + acc * tau


@njit(cache=True, _nrt=False)  # type: ignore[call-overload]  # _nrt: numba's private flag
def _rhs(zs, vs, zus, vus, zr, zrd, k, t, p, vel, vel_scale, table, slopes):  # pragma: no cover - compiled
    """Accelerations of both masses, damper force and tyre load.

    ``p = [1/m_s, 1/m_us, k_s, k_t, c_t, F0, liftoff, travel, k_bump]``; (k, t)
    the current's bracket. Past ``+-travel`` a bump stop adds ``k_bump`` to the spring.
    """
    d = zs - zus
    F = _damper_force_kt(vs - vus, k, t, vel, vel_scale, table, slopes)
    fb = 0.0  # bump-stop force, acting like the spring (with d)
    if d > p[7]:
        fb = p[8] * (d - p[7])
    elif d < -p[7]:
        fb = p[8] * (d + p[7])
    dyn = p[3] * (zr - zus) + p[4] * (zrd - vus)  # tyre load minus the static load [N]
    if p[6] > 0.5 and dyn < -p[5]:
        dyn = -p[5]  # lift-off: the tyre cannot pull
    a_s = (-p[2] * d - F - fb) * p[0]
    a_us = (p[2] * d + F + fb + dyn) * p[1]
    return a_s, a_us, F, p[5] + dyn


# Output channels of the compiled loop (rows of `out`).
_CH = ("z_s", "zd_s", "z_us", "zd_us", "zdd_s", "zdd_us", "force", "current", "z_r", "x", "speed",
       "tire_load", "accel_aa", "defl_aa", "current_cmd")
_C = {name: i for i, name in enumerate(_CH)}


@njit(cache=True)
def _drive_kernel(n_out, substeps, h, p, road_x0, road_inv_dx, road_z, spd_dt, spd_v, spd_x,
                  vel, cgrid, table, slopes, ctrl, aa_mode, aa_b, aa_a, out):  # pragma: no cover - compiled
    """The fine-step loop: RK4, controller, coil lag, anti-alias; fills ``out[channel, sample]``.

    Returns the number of internal steps with tyre load <= 0.
    """
    mode = int(ctrl[0])
    i_min = ctrl[2]
    i_max = ctrl[3]
    v_sat = ctrl[4]
    ctrl_steps = int(ctrl[5])
    lag = ctrl[6]
    vel_scale = (vel.shape[0] - 1) / (vel[vel.shape[0] - 1] - vel[0])
    x, sp = _motion(0.0, spd_dt, spd_v, spd_x)
    zr, slope = _road_height(x, road_x0, road_inv_dx, road_z)
    zrd = sp * slope
    zs = zr  # start at rest in static equilibrium over the road
    zus = zr
    vs = 0.0
    vus = 0.0
    i_cmd = ctrl[1] if mode == 0 else i_min
    i_coil = i_cmd
    s1a = 0.0
    s2a = 0.0
    s1d = 0.0
    s2d = 0.0
    suma = 0.0
    sumd = 0.0
    cnt = 0
    n_lift = 0
    k = 0
    ctrl_count = 0
    half = 0.5 * h
    sixth = h / 6.0
    for j in range(n_out):
        for s in range(substeps):
            t = k * h
            if mode == 1 and ctrl_count == 0:
                vrel = vs - vus
                if vs * vrel > 0.0:
                    r = abs(vs) / v_sat
                    if r > 1.0:
                        r = 1.0
                    i_cmd = i_min + (i_max - i_min) * r
                else:
                    i_cmd = i_min
            ctrl_count += 1
            if ctrl_count == ctrl_steps:
                ctrl_count = 0
            i_coil = i_cmd + lag * (i_coil - i_cmd)  # first-order coil lag, then held over the step
            kc, tc = _current_bracket(i_coil, cgrid)  # the coil current is held over the step
            a1s, a1us, F, N = _rhs(zs, vs, zus, vus, zr, zrd, kc, tc, p, vel, vel_scale, table, slopes)
            if N <= 0.0:
                n_lift += 1
            d = zs - zus
            if aa_mode == 1:  # biquad, transposed direct form II
                ya = aa_b[0] * a1s + s1a
                s1a = aa_b[1] * a1s - aa_a[1] * ya + s2a
                s2a = aa_b[2] * a1s - aa_a[2] * ya
                yd = aa_b[0] * d + s1d
                s1d = aa_b[1] * d - aa_a[1] * yd + s2d
                s2d = aa_b[2] * d - aa_a[2] * yd
            elif aa_mode == 2:  # mean over the sample period
                suma += a1s
                sumd += d
                cnt += 1
                ya = suma / cnt
                yd = sumd / cnt
            else:
                ya = a1s
                yd = d
            if s == 0:
                out[0, j] = zs
                out[1, j] = vs
                out[2, j] = zus
                out[3, j] = vus
                out[4, j] = a1s
                out[5, j] = a1us
                out[6, j] = F
                out[7, j] = i_coil
                out[8, j] = zr
                out[9, j] = x
                out[10, j] = sp
                out[11, j] = N
                out[12, j] = ya
                out[13, j] = yd
                out[14, j] = i_cmd
                if aa_mode == 2:
                    suma = 0.0
                    sumd = 0.0
                    cnt = 0
            # RK4 over [t, t + h]; the road at the half and the full step.
            x2, sp2 = _motion(t + half, spd_dt, spd_v, spd_x)
            zr2, sl2 = _road_height(x2, road_x0, road_inv_dx, road_z)
            zrd2 = sp2 * sl2
            x3, sp3 = _motion(t + h, spd_dt, spd_v, spd_x)
            zr3, sl3 = _road_height(x3, road_x0, road_inv_dx, road_z)
            zrd3 = sp3 * sl3
            v2s = vs + half * a1s
            v2us = vus + half * a1us
            b2s, b2us, _, _ = _rhs(zs + half * vs, v2s, zus + half * vus, v2us,
                                   zr2, zrd2, kc, tc, p, vel, vel_scale, table, slopes)
            v3s = vs + half * b2s
            v3us = vus + half * b2us
            b3s, b3us, _, _ = _rhs(zs + half * v2s, v3s, zus + half * v2us, v3us,
                                   zr2, zrd2, kc, tc, p, vel, vel_scale, table, slopes)
            v4s = vs + h * b3s
            v4us = vus + h * b3us
            b4s, b4us, _, _ = _rhs(zs + h * v3s, v4s, zus + h * v3us, v4us,
                                   zr3, zrd3, kc, tc, p, vel, vel_scale, table, slopes)
            zs += sixth * (vs + 2.0 * v2s + 2.0 * v3s + v4s)
            zus += sixth * (vus + 2.0 * v2us + 2.0 * v3us + v4us)
            vs += sixth * (a1s + 2.0 * b2s + 2.0 * b3s + b4s)
            vus += sixth * (a1us + 2.0 * b2us + 2.0 * b3us + b4us)
            zr = zr3
            zrd = zrd3
            x = x3
            sp = sp3
            k += 1
    return n_lift


def damper_force_compiled(damper: DamperMap, velocity_mps: Any, current_a: Any) -> np.ndarray:
    """The compiled loop's damper lookup, vectorised (to check it against ``DamperMap.force_n``). [N]"""
    v, c = np.broadcast_arrays(np.asarray(velocity_mps, dtype=float), np.asarray(current_a, dtype=float))
    f = _damper_force_many(np.ascontiguousarray(v.ravel()), np.ascontiguousarray(c.ravel()),
                           damper.velocity_mps, damper.current_a, np.ascontiguousarray(damper.force_table_n),
                           _slopes(damper))
    return f.reshape(v.shape)


def internal_substeps(sample_rate_hz: float, internal_rate_hz: float | None = None) -> int:
    """Internal steps per output sample: ``ceil(max(10 kHz, 8 fs) / fs)`` unless given."""
    fs = _positive("sample_rate_hz", sample_rate_hz)
    if internal_rate_hz is None:
        return int(math.ceil(max(MIN_INTERNAL_RATE_HZ, MIN_SUBSTEPS * fs) / fs - 1e-9))
    return max(1, int(math.ceil(_positive("internal_rate_hz", internal_rate_hz) / fs - 1e-9)))


def _antialias_coefficients(sensor: SensorSpec, fs: float, substeps: int):
    if sensor.antialias == "butterworth2":
        b, a = signal.butter(2, sensor.antialias_cutoff_ratio * fs, btype="low", fs=fs * substeps)
        return np.ascontiguousarray(b, dtype=float), np.ascontiguousarray(a, dtype=float)
    return np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])


def sensor_frontend_response(frequency_hz: Any, *, sample_rate_hz: float, sensor: SensorSpec,
                             internal_rate_hz: float | None = None) -> np.ndarray:
    """Complex response of the anti-alias front end at ``frequency_hz`` [-].

    What the simulator's sensors do to acceleration and deflection before
    decimation (for checks, and for a chain that wants to model it).
    """
    f = np.asarray(frequency_hz, dtype=float)
    m = internal_substeps(sample_rate_hz, internal_rate_hz)
    fi = sample_rate_hz * m
    w = 2.0 * np.pi * f / fi
    if sensor.antialias == "butterworth2":
        b, a = _antialias_coefficients(sensor, sample_rate_hz, m)
        return signal.freqz(b, a, worN=w)[1]
    if sensor.antialias == "mean":
        k = np.arange(m)
        return np.exp(-1j * np.outer(np.atleast_1d(w), k)).mean(axis=1).reshape(f.shape)
    return np.ones_like(f, dtype=complex)


# --------------------------------------------------------------------------- the drive


@dataclass(frozen=True, eq=False)
class GpsTrack:
    """GPS fixes: times from the drive's start, position, speed, course.

    ``t_s`` [s], ``lat``, ``lon`` [deg WGS84], ``speed_mps`` [m/s],
    ``heading_deg`` [deg clockwise from north, 0-360].
    """

    t_s: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    speed_mps: np.ndarray
    heading_deg: np.ndarray

    def at(self, time_s: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lat, lon, heading_deg) interpolated at ``time_s`` (heading unwrapped first)."""
        lat = np.interp(time_s, self.t_s, self.lat)
        lon = np.interp(time_s, self.t_s, self.lon)
        hd = np.mod(np.interp(time_s, self.t_s, np.rad2deg(np.unwrap(np.deg2rad(self.heading_deg)))), 360.0)
        return lat, lon, hd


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

    def to_npz(self, path: Any, *, include_truth: bool = False) -> None:
        """Write the CLI input format (``numpy.savez``).

        Keys: ``sample_rate_hz`` (scalar), and per sample
        ``sprung_accel_mps2``, ``deflection_m``, ``damper_current_a``,
        ``speed_mps`` (the car's measured speed), ``lat``, ``lon``,
        ``heading_deg`` (GPS interpolated to the samples). With
        ``include_truth`` also ``time_s`` and ``true_*`` arrays.
        """
        lat, lon, hd = self.gps.at(self.time_s)
        data: dict[str, Any] = dict(
                    sample_rate_hz=np.float64(self.sample_rate_hz), sprung_accel_mps2=self.sprung_accel_mps2,
                    deflection_m=self.deflection_m, damper_current_a=self.damper_current_a,
                    speed_mps=self.measured_speed_mps, lat=lat, lon=lon, heading_deg=hd)
        if include_truth:
            data.update(time_s=self.time_s, true_sprung_accel_mps2=self.true_sprung_accel_mps2,
                        true_deflection_m=self.true_deflection_m, true_damper_force_n=self.damper_force_n,
                        true_speed_mps=self.speed_mps, true_distance_m=self.distance_m,
                        true_road_elevation_m=self.road_elevation_at_tyre_m)
        np.savez(path, **data)

    def to_batches(self, chunk_s: float, trip_id: str, *, corner: str = "FL",
                   start_time: str | datetime = "2026-12-13T10:00:00.000Z",
                   damper_channel: str = "current") -> list[dict]:
        """The drive cut into v1-contract batch bodies (JSON-serialisable dicts).

        Chunks of ``round(chunk_s * fs)`` samples numbered ``seq`` from 0; a
        remainder shorter than the contract's minimum (1 s, and two GPS
        fixes) joins the last chunk, so concatenating the chunks gives the
        drive back exactly. Each GPS fix goes to the chunk whose time span
        ``[start, next start)`` holds it; ``t_s`` is relative to the chunk's
        ``start_time``. ``batch_id`` is a UUID5 of (trip_id, seq, chunk
        length): re-cutting the same drive the same way is idempotent; use a
        new ``trip_id`` for a different drive.

        Parameters
        ----------
        chunk_s : float
            Chunk length. [s]
        trip_id : str
        corner : {"FL", "FR", "RL", "RR"}
        start_time : str (RFC 3339) or datetime
            Time of the drive's first sample.
        damper_channel : {"current", "force"}
            Send ``damper_current_a`` or ``damper_force_n`` (measured, noisy).
        """
        if corner not in ("FL", "FR", "RL", "RR"):
            raise ValueError(f"corner must be FL, FR, RL or RR, {corner!r} was given")
        if damper_channel not in ("current", "force"):
            raise ValueError(f"damper_channel must be 'current' or 'force', {damper_channel!r} was given")
        fs = self.sample_rate_hz
        gps_dt = float(np.max(np.diff(self.gps.t_s))) if self.gps.t_s.size > 1 else math.inf
        min_len = int(math.ceil(max(1.0, 2.0 * gps_dt) * fs - 1e-9))
        n_chunk = int(round(_positive("chunk_s", chunk_s) * fs))
        if n_chunk < min_len:
            raise ValueError(f"chunk_s must be at least {min_len / fs:g} s (1 s and two GPS fixes), "
                             f"{chunk_s!r} was given")
        n = self.n_samples
        if n < min_len:
            raise ValueError(f"the drive ({n / fs:g} s) is shorter than one batch ({min_len / fs:g} s)")
        bounds = list(range(0, n, n_chunk)) + [n]
        if len(bounds) > 2 and bounds[-1] - bounds[-2] < min_len:
            del bounds[-2]  # a short tail joins the previous chunk
        if isinstance(start_time, str):
            t_start = datetime.fromisoformat(start_time.replace("Z", "+00:00"))
        else:
            t_start = start_time
        if t_start.tzinfo is None:
            raise ValueError(f"start_time must carry a time zone, {start_time!r} was given")
        t_start = t_start.astimezone(UTC)
        values = {"sprung_accel_mps2": self.sprung_accel_mps2, "deflection_m": self.deflection_m}
        if damper_channel == "current":
            values["damper_current_a"] = self.damper_current_a
        else:
            values["damper_force_n"] = self.measured_damper_force_n
        g = self.gps
        fix_pos = g.t_s * fs  # fix times in samples, to compare with the integer chunk bounds
        batches = []
        for seq, (i0, i1) in enumerate(zip(bounds[:-1], bounds[1:], strict=False)):
            last = i1 == n
            sel = (fix_pos >= i0 - 1e-6) & ((fix_pos < i1 - 1e-6) | last)
            t0 = i0 / fs
            stamp = t_start + timedelta(seconds=t0)
            batches.append({
                "batch_id": str(uuid.uuid5(uuid.NAMESPACE_URL, f"roadahead-sim/{trip_id}/{seq}/{n_chunk}")),
                "trip_id": trip_id,
                "seq": seq,
                "start_time": _rfc3339(stamp),
                "sample_rate_hz": int(fs) if float(fs).is_integer() else float(fs),
                "corners": {corner: {k: v[i0:i1].tolist() for k, v in values.items()}},
                "gps": {
                    # A fix at the chunk start may compute as -1e-17: it is at 0.
                    "t_s": np.maximum(g.t_s[sel] - t0, 0.0).tolist(),
                    "lat": g.lat[sel].tolist(),
                    "lon": g.lon[sel].tolist(),
                    "speed_mps": g.speed_mps[sel].tolist(),
                    "heading_deg": g.heading_deg[sel].tolist(),
                },
            })
        return batches


def _rfc3339(t: datetime) -> str:
    frac = f"{t.microsecond // 1000:03d}" if t.microsecond % 1000 == 0 else f"{t.microsecond:06d}"
    return t.strftime("%Y-%m-%dT%H:%M:%S.") + frac + "Z"


def _speed_grid(speed_mps: Any, fs: float, duration_s: float | None):
    """(dt, speed on a uniform grid from t = 0, duration or None) from the accepted speed forms."""
    if isinstance(speed_mps, SpeedProfile):
        return speed_mps.time_step_s, speed_mps.speed_mps, (duration_s if duration_s is not None
                                                            else speed_mps.duration_s)
    if callable(speed_mps):
        if duration_s is None:
            raise ValueError("duration_s is required when speed_mps is a callable")
        t = np.arange(int(math.ceil(duration_s * fs)) + 2) / fs
        return 1.0 / fs, np.asarray(speed_mps(t), dtype=float) * np.ones_like(t), duration_s
    if isinstance(speed_mps, tuple) and len(speed_mps) == 2:
        ts = np.asarray(speed_mps[0], dtype=float)
        vs = np.asarray(speed_mps[1], dtype=float)
        if ts.ndim != 1 or ts.shape != vs.shape or ts.size < 2 or np.any(np.diff(ts) <= 0.0):
            raise ValueError("speed_mps as (time_s, speed_mps) needs two equal 1-D arrays, time ascending")
        dur = duration_s if duration_s is not None else float(ts[-1])
        t = np.arange(int(math.ceil(dur * fs)) + 2) / fs
        return 1.0 / fs, np.interp(t, ts, vs), dur
    arr = np.asarray(speed_mps, dtype=float)
    if arr.ndim == 0:
        return 1.0, np.array([float(arr), float(arr)]), duration_s
    if arr.ndim == 1 and arr.size >= 2:  # one per output sample
        dur = duration_s if duration_s is not None else arr.size / fs
        return 1.0 / fs, arr, dur
    raise ValueError(f"speed_mps must be a number, SpeedProfile, callable, per-sample array or "
                     f"(time_s, speed_mps); shape {arr.shape} was given")


def _gps_track(t: np.ndarray, path_m: np.ndarray, speed: np.ndarray, *, start_lat_lon, heading_deg,
               curve_radius_m, gps_rate_hz, gps_noise_m, gps_noise_correlation_s, gps_speed_noise_mps,
               gps_heading_noise_deg, gen: np.random.Generator) -> GpsTrack:
    """GPS fixes along a straight or constant-curvature path (flat earth, WGS84 radii)."""
    lat0, lon0 = (float(start_lat_lon[0]), float(start_lat_lon[1]))
    if not (-89.0 <= lat0 <= 89.0 and -180.0 <= lon0 <= 180.0):
        raise ValueError(f"start_lat_lon must be (lat, lon) in degrees away from the poles, "
                         f"{start_lat_lon!r} was given")
    heading = np.deg2rad(float(heading_deg)) + (path_m / curve_radius_m if curve_radius_m else 0.0 * path_m)
    ds = np.diff(path_m)
    east = np.concatenate([[0.0], np.cumsum(0.5 * (np.sin(heading[1:]) + np.sin(heading[:-1])) * ds)])
    north = np.concatenate([[0.0], np.cumsum(0.5 * (np.cos(heading[1:]) + np.cos(heading[:-1])) * ds)])
    t_fix = np.arange(int(math.floor(t[-1] * gps_rate_hz + 1e-9)) + 1) / gps_rate_hz
    n_fix = t_fix.size
    e_true = np.interp(t_fix, t, east)
    n_true = np.interp(t_fix, t, north)
    # Position error: first-order Gauss-Markov per axis (GNSS errors wander, they are not white).
    phi = math.exp(-1.0 / (gps_rate_hz * gps_noise_correlation_s)) if gps_noise_correlation_s > 0 else 0.0
    err = np.empty((n_fix, 2))
    w = gen.standard_normal((n_fix, 2)) * gps_noise_m
    err[0] = w[0]
    for k in range(1, n_fix):
        err[k] = phi * err[k - 1] + math.sqrt(1.0 - phi * phi) * w[k]
    a = WGS84_SEMI_MAJOR_AXIS_M
    e2 = WGS84_FLATTENING * (2.0 - WGS84_FLATTENING)
    sl = math.sin(math.radians(lat0))
    m_radius = a * (1.0 - e2) / (1.0 - e2 * sl * sl) ** 1.5  # meridional radius of curvature
    n_radius = a / math.sqrt(1.0 - e2 * sl * sl)  # prime-vertical radius of curvature
    lat = lat0 + np.rad2deg((n_true + err[:, 1]) / m_radius)
    lon = lon0 + np.rad2deg((e_true + err[:, 0]) / (n_radius * math.cos(math.radians(lat0))))
    v_fix = np.interp(t_fix, t, speed)
    # Ground speed is a magnitude: noise below zero reads as zero.
    spd = np.maximum(v_fix + gps_speed_noise_mps * gen.standard_normal(n_fix), 0.0)
    hd_true = np.rad2deg(np.interp(t_fix, t, heading))
    # Course over ground degrades as the car slows (undefined at rest): std ~ 1/v, capped at 30 deg.
    hd_std = np.minimum(gps_heading_noise_deg * np.maximum(1.0, 2.0 / np.maximum(v_fix, 1e-3)), 30.0)
    hd = np.mod(hd_true + hd_std * gen.standard_normal(n_fix), 360.0)
    return GpsTrack(t_fix, lat, lon, spd, hd)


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
    >>> road = iso8608_road("C", length_m=300.0, rng=1)
    >>> drive = simulate_drive(THESIS_QUARTER_CAR, road, speed_mps=20.0, sample_rate_hz=500.0,
    ...                        duration_s=10.0, rng=2)
    >>> drive.n_samples, drive.internal_rate_hz
    (5000, 10000.0)
    """
    fs = _positive("sample_rate_hz", sample_rate_hz)
    if not (SAMPLE_RATE_RANGE_HZ[0] <= fs <= SAMPLE_RATE_RANGE_HZ[1]):
        raise ValueError(f"sample_rate_hz must be 50-5000, {sample_rate_hz!r} was given")
    gps_rate = _positive("gps_rate_hz", gps_rate_hz)
    if gps_rate < 1.0:
        raise ValueError(f"gps_rate_hz must be at least 1 Hz (the v1 contract), {gps_rate_hz!r} was given")
    if duration_s is not None:
        duration_s = _positive("duration_s", duration_s)
    sensor = SensorSpec() if sensor is None else sensor
    control = ControlLaw.skyhook() if control is None else control
    gen = _rng(rng)
    substeps = internal_substeps(fs, internal_rate_hz)
    fi = fs * substeps
    h = 1.0 / fi
    x_start = road.start_m if start_m is None else float(start_m)
    if not (road.start_m <= x_start < road.end_m):
        raise ValueError(f"start_m must lie on the road ({road.start_m}-{road.end_m} m), {start_m!r} was given")

    dt, v_grid, dur = _speed_grid(speed_mps, fs, duration_s)
    v_grid = np.ascontiguousarray(v_grid, dtype=float)
    if not np.all(np.isfinite(v_grid)) or np.any(v_grid < 0.0):
        raise ValueError("speed_mps must be finite and >= 0 (the car drives forward)")
    xn = _cumulative_distance(v_grid, dt, x_start)
    road_end = road.end_m
    if dur is None:  # a constant speed: until the road ends
        if v_grid[0] <= 0.0:
            raise ValueError("duration_s is required when the speed is 0")
        dur = (road_end - x_start) / v_grid[0]
        n_out = int(math.floor(dur * fs))
        x_end = _motion_np(np.array([n_out / fs]), dt, v_grid, xn)[0][0]
        while n_out > 0 and x_end > road_end:
            n_out -= 1
            x_end = _motion_np(np.array([n_out / fs]), dt, v_grid, xn)[0][0]
    else:
        n_out = int(math.floor(dur * fs + 1e-9))
        x_end = _motion_np(np.array([n_out / fs]), dt, v_grid, xn)[0][0]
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
                  car.tire_stiffness_n_per_m, _non_negative("tire_damping_n_s_per_m", tire_damping_n_s_per_m),
                  f0, 1.0 if tire_liftoff else 0.0,
                  math.inf if travel_limit_m is None else _positive("travel_limit_m", travel_limit_m),
                  _non_negative("bump_stop_stiffness_n_per_m", bump_stop_stiffness_n_per_m)
                  if bump_stop_stiffness_n_per_m is not None else 10.0 * car.spring_stiffness_n_per_m])
    aa_b, aa_a = _antialias_coefficients(sensor, fs, substeps)
    out = np.empty((len(_CH), n_out))
    n_lift = _drive_kernel(n_out, substeps, h, p, road.start_m, 1.0 / road.spacing_m, road.elevation_m, dt, v_grid, xn,
                           damper.velocity_mps, damper.current_a, np.ascontiguousarray(damper.force_table_n),
                           _slopes(damper), ctrl, _ANTIALIAS_MODES[sensor.antialias], aa_b, aa_a, out)

    col = {name: out[i] for name, i in _C.items()}
    t = np.arange(n_out) / fs
    s = sensor
    # Accelerometer: front end, then bias (constant + random walk), white noise, quantisation.
    walk = np.concatenate([[0.0], np.cumsum(gen.standard_normal(n_out - 1))]) \
        * s.accel_bias_random_walk_mps2_per_sqrt_s * math.sqrt(1.0 / fs)
    accel = col["accel_aa"] + s.accel_bias_mps2 + walk + s.accel_noise_std_mps2 * gen.standard_normal(n_out)
    defl = col["defl_aa"] + s.deflection_offset_m + s.deflection_noise_std_m * gen.standard_normal(n_out)
    accel = _quantise(accel, s.accel_quantum_mps2)
    defl = _quantise(defl, s.deflection_quantum_m)
    current = col["current"] + s.current_noise_std_a * gen.standard_normal(n_out)
    force_meas = col["force"] + s.force_noise_std_n * gen.standard_normal(n_out)
    speed_meas = col["speed"] * (1.0 + s.speed_scale_error) + s.speed_noise_std_mps * gen.standard_normal(n_out)
    speed_meas = np.where(col["speed"] == 0.0, 0.0, speed_meas)  # wheel speed reads exactly 0 at rest

    gps = _gps_track(t, col["x"] - x_start, col["speed"], start_lat_lon=start_lat_lon, heading_deg=heading_deg,
                     curve_radius_m=curve_radius_m, gps_rate_hz=gps_rate, gps_noise_m=_non_negative(
                         "gps_noise_m", gps_noise_m), gps_noise_correlation_s=_non_negative(
                         "gps_noise_correlation_s", gps_noise_correlation_s),
                     gps_speed_noise_mps=_non_negative("gps_speed_noise_mps", gps_speed_noise_mps),
                     gps_heading_noise_deg=_non_negative("gps_heading_noise_deg", gps_heading_noise_deg), gen=gen)
    return Drive(
        sample_rate_hz=fs, time_s=t, sprung_accel_mps2=accel, deflection_m=defl, damper_current_a=current,
        measured_damper_force_n=force_meas, measured_speed_mps=speed_meas, damper_force_n=col["force"],
        speed_mps=col["speed"], distance_m=col["x"], road_elevation_at_tyre_m=col["z_r"],
        states=out[0:4].T.copy(), true_sprung_accel_mps2=col["zdd_s"], true_unsprung_accel_mps2=col["zdd_us"],
        true_deflection_m=col["z_s"] - col["z_us"], applied_current_a=col["current"],
        commanded_current_a=col["current_cmd"], tire_load_n=col["tire_load"], gps=gps, car=car,
        model_car=car if model_car is None else model_car, road=road, sensor=sensor, control=control,
        internal_rate_hz=fi, controller_rate_hz=fi / ctrl_steps,
        liftoff_fraction=n_lift / float(n_out * substeps))


def _quantise(x: np.ndarray, quantum: float) -> np.ndarray:
    return x if quantum <= 0.0 else np.round(x / quantum) * quantum


def simulate_model_error(model_car: QuarterCar, road: Road, *, mass_factor: float = 1.0,
                         stiffness_factor: float = 1.0, damper_factor: float = 1.0, **kwargs) -> Drive:
    """A drive of a car that differs from the one the estimator is told.

    The simulated car is ``model_car.perturbed(mass_factor=..., stiffness_factor=...,
    damper_factor=...)``; the drive's ``model_car`` is ``model_car``, the
    one to give the estimator. Other keywords go to :func:`simulate_drive`.
    """
    true_car = model_car.perturbed(mass_factor=_positive("mass_factor", mass_factor),
                                   stiffness_factor=_positive("stiffness_factor", stiffness_factor),
                                   damper_factor=_positive("damper_factor", damper_factor))
    return simulate_drive(true_car, road, model_car=model_car, **kwargs)


def sectioned_road(sections: Sequence[tuple[str | float, float]], *, rng: np.random.Generator | int | None,
                   spacing_m: float = 0.01, waviness: float = 2.0) -> tuple[Road, np.ndarray]:
    """A road made of sections of given classes and lengths, joined without steps.

    ``sections`` is ``[(class or Gd(n0), length_m), ...]``; each is an
    :func:`iso8608_road`, shifted to start where the previous one ended.
    Returns the road and the section boundaries (distances from the start, [m]).
    """
    gen = _rng(rng)
    parts: list[tuple[np.ndarray, np.ndarray]] = []
    joins, z_end, x0 = [0.0], 0.0, 0.0
    for cls, length in sections:
        r = iso8608_road(cls, length_m=float(length), spacing_m=spacing_m, waviness=waviness, rng=gen)
        z = r.elevation_m - r.elevation_m[0] + z_end
        x = r.distance_m - r.distance_m[0] + x0
        if parts:  # drop the duplicate first point of each later section
            x, z = x[1:], z[1:]
        parts.append((x, z))
        z_end, x0 = float(z[-1]), float(x[-1])
        joins.append(x0)
    x = np.concatenate([p[0] for p in parts])
    z = np.concatenate([p[1] for p in parts])
    return Road.from_profile(x, z), np.asarray(joins)
