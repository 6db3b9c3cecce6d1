"""Synthetic windows for pooling (``app.segments.service.pool_windows``, no estimator) and the roads they lie on.

One curved road near (57.70 N, 11.97 E), windows of 100 m every 50 m along it, each with a pooled
spectrum of the road's Gd(n0) at that place (class B to D and back) and lognormal noise.
"""

from __future__ import annotations

import math

import numpy as np

from app.segments.service import POOL_N
from estimator.windows import Window

#: The H3 resolution the segments are keyed at here (the service's default).
RES = 10
LAT0, LON0 = 57.70, 11.97
ROAD_LENGTH_M = 1500.0
ROAD_RADIUS_M = 1500.0  # a gentle curve: the heading turns 57 deg along the road
STEP_M = 50.0  # window step (estimator.trip.ProcessingConfig)
WINDOW_M = 100.0
LANE_M = 1.75  # half a lane: each direction keeps right of the centre line
M_PER_DEG_LAT = 111_320.0


def road_point(s_m: float, heading0_deg: float) -> tuple[float, float, float]:
    """(north, east, heading) [m, m, deg] at ``s_m`` along a constant-curvature centre line from the origin."""
    h0 = math.radians(heading0_deg)
    k = 1.0 / ROAD_RADIUS_M
    north = (math.sin(h0 + k * s_m) - math.sin(h0)) / k
    east = (math.cos(h0) - math.cos(h0 + k * s_m)) / k
    return north, east, math.degrees(h0 + k * s_m) % 360.0


def latlon(north_m: float, east_m: float) -> tuple[float, float]:
    """(lat, lon) [deg] of a point ``north_m`` north and ``east_m`` east of (LAT0, LON0)."""
    return LAT0 + north_m / M_PER_DEG_LAT, LON0 + east_m / (M_PER_DEG_LAT * math.cos(math.radians(LAT0)))


def gd_along(s_m: float) -> float:
    """The road's Gd(n0): class B to D and back along it, so neighbouring segments differ. [m^3]"""
    return 64e-6 * 4.0 ** (1.0 + math.sin(s_m / 250.0))


def segment_window(i: int, lat: float, lon: float, heading_deg: float, gd_n0_m3: float, t_s: float,
                   gen) -> Window:
    """Window ``i`` of a pass (``i * STEP_M`` from its start), centred at (lat, lon) at ``t_s``: an ISO 8608
    road (w = 2) of ``gd_n0_m3`` on the pool grid, with lognormal noise from ``gen``."""
    g = gd_n0_m3 * (POOL_N / 0.1) ** -2.0 * np.exp(0.2 * gen.standard_normal(POOL_N.size))
    none = np.zeros(0)
    return Window(index=i, start_m=i * STEP_M, end_m=i * STEP_M + WINDOW_M, center_time_s=t_s, lat=lat, lon=lon,
                  heading_deg=heading_deg % 360.0, mean_speed_mps=20.0, n_min_cycles_per_m=0.02,
                  n_max_cycles_per_m=2.0, gd_n0_m3=gd_n0_m3, waviness=2.0, gd_n0_free_m3=gd_n0_m3, iso_class="C",
                  iri_m_per_km=2.0 + 1e3 * gd_n0_m3, psd_n_cycles_per_m=none, psd_gd_m3=none, pool_gd_m3=g,
                  pool_dof=np.full(POOL_N.size, 2.0), periodogram_gd_m3=none)


def road_pass(*, forward: bool, cut_m: float, gps_sigma_m: float, heading_sigma_deg: float, gen,
              heading0_deg: float = 10.0, length_m: float = ROAD_LENGTH_M) -> list[Window]:
    """One drive over the road: windows centred every 50 m from its own start ``cut_m``, in driving order."""
    # GPS error wanders slowly (GNSS errors are correlated over seconds): one offset per pass plus a small walk
    bias = gen.normal(0.0, gps_sigma_m, 2)
    out = []
    s_list = np.arange(cut_m + WINDOW_M / 2.0, length_m - WINDOW_M / 2.0, STEP_M)
    for i, s_drive in enumerate(s_list):
        s = s_drive if forward else length_m - s_drive
        north, east, hdg = road_point(s, heading0_deg)
        if not forward:
            hdg += 180.0
        right = math.radians(hdg + 90.0)  # keep right
        err = bias + gen.normal(0.0, gps_sigma_m / 3.0, 2)
        lat, lon = latlon(north + LANE_M * math.cos(right) + err[0], east + LANE_M * math.sin(right) + err[1])
        out.append(segment_window(i, lat, lon, hdg + gen.normal(0.0, heading_sigma_deg), gd_along(s), i * 2.5, gen))
    return out


def straight_pass(*, origin_north_m: float, heading_deg: float, cut_m: float, length_m: float, gen) -> list[Window]:
    """A noiseless drive along a straight line from ``origin_north_m`` north of the origin."""
    h = math.radians(heading_deg)
    s_list = np.arange(cut_m + WINDOW_M / 2.0, length_m - WINDOW_M / 2.0, STEP_M)
    return [segment_window(i, *latlon(origin_north_m + s * math.cos(h), s * math.sin(h)), heading_deg, 1e-4,
                           i * 2.5, gen)
            for i, s in enumerate(s_list)]
