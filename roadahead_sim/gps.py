"""GPS: fixes along a straight or constant-curvature path, with time-correlated errors.

:func:`gps_track` places fixes at ``gps_rate_hz`` along the path the car
drove (flat earth around the start, WGS84 radii of curvature): the position
error is a first-order Gauss-Markov process per axis, speed and course get
white noise, the course's growing as the car slows. :class:`GpsTrack` holds
the fixes. No numba.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["WGS84_SEMI_MAJOR_AXIS_M", "WGS84_FLATTENING", "GpsTrack", "gps_track", "straight_path_lat_lon"]

#: WGS84 ellipsoid (NIMA TR8350.2). [m], [-]
WGS84_SEMI_MAJOR_AXIS_M = 6378137.0
WGS84_FLATTENING = 1.0 / 298.257223563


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


def _radii_m(lat_deg: float) -> tuple[float, float]:
    """The WGS84 meridional and prime-vertical radii of curvature at ``lat_deg``. [m]"""
    a = WGS84_SEMI_MAJOR_AXIS_M
    e2 = WGS84_FLATTENING * (2.0 - WGS84_FLATTENING)
    sl = math.sin(math.radians(lat_deg))
    return a * (1.0 - e2) / (1.0 - e2 * sl * sl) ** 1.5, a / math.sqrt(1.0 - e2 * sl * sl)


def straight_path_lat_lon(start_lat_lon: tuple[float, float], heading_deg: float,
                          distance_m: float) -> tuple[float, float]:
    """The true (noise-free) point ``distance_m`` along a straight path from ``start_lat_lon`` on
    ``heading_deg``, on the flat earth that :func:`gps_track` uses. [deg]"""
    lat0, lon0 = float(start_lat_lon[0]), float(start_lat_lon[1])
    m_radius, n_radius = _radii_m(lat0)
    rad = math.radians(float(heading_deg))
    north, east = distance_m * math.cos(rad), distance_m * math.sin(rad)
    return (lat0 + math.degrees(north / m_radius),
            lon0 + math.degrees(east / (n_radius * math.cos(math.radians(lat0)))))


def gps_track(t: np.ndarray, path_m: np.ndarray, speed: np.ndarray, *, start_lat_lon, heading_deg,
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
    m_radius, n_radius = _radii_m(lat0)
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
