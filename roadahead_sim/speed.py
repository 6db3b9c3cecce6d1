"""Speed: how the car moves along the road (profiles with stops, the accepted speed forms).

:class:`SpeedProfile` and :func:`speed_profile` make a smooth speed with
stops; :func:`speed_grid` turns every form ``simulate_drive`` accepts into a
speed on a uniform time grid, and :func:`cumulative_distance` and
:func:`motion_at` integrate it exactly (the compiled loop's ``_motion`` in
:mod:`roadahead_sim.dynamics` is their per-step twin). No numba.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._checks import non_negative, positive

__all__ = ["SpeedProfile", "speed_profile", "speed_grid", "cumulative_distance", "motion_at"]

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
        xn = cumulative_distance(self.speed_mps, self.time_step_s, 0.0)
        return motion_at(np.asarray(time_s, dtype=float), self.time_step_s, self.speed_mps, xn)[0]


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
    cruise = positive("cruise_mps", cruise_mps)
    duration = positive("duration_s", duration_s)
    dt = positive("time_step_s", time_step_s)
    hold = non_negative("stop_hold_s", stop_hold_s)
    acc = positive("accel_mps2", accel_mps2)
    dec = positive("decel_mps2", decel_mps2)
    swing = non_negative("swing_mps", swing_mps)
    if swing >= cruise:
        raise ValueError(f"swing_mps must be below cruise_mps {cruise}, {swing_mps!r} was given")
    period = positive("swing_period_s", swing_period_s)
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


def cumulative_distance(v: np.ndarray, dt: float, x0: float) -> np.ndarray:
    """Distance at the grid nodes: exact integral of the piecewise-linear speed."""
    return x0 + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])


def motion_at(t: np.ndarray, dt: float, v: np.ndarray, xn: np.ndarray):
    """Vectorised twin of ``dynamics._motion``: (distance, speed) at times ``t``."""
    n = v.size
    i = np.minimum((t / dt).astype(np.int64), n - 1)
    tau = t - i * dt
    nxt = np.minimum(i + 1, n - 1)
    acc = np.where(i < n - 1, (v[nxt] - v[i]) / dt, 0.0)  # held beyond the grid
    return xn[i] + (v[i] + 0.5 * acc * tau) * tau, v[i] + acc * tau


def speed_grid(speed_mps: Any, fs: float, duration_s: float | None):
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
