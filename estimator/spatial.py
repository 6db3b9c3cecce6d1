"""From time to distance: travelled distance, uniform spatial resampling, the band a car sees.

The rebuilt road is a time series; ISO 8608 speaks of space. Distance is the
integral of ground speed (trapezoidal), and the profile is interpolated onto
a uniform grid whose points are whole multiples of ``spacing_m`` from the
start of the trip, so that a trip cut into chunks lands on the same grid as
the trip fed whole. Samples slower than ``min_speed_mps`` are not valid:
grid points that fall between them are NaN, and the windows holding them
are dropped (a stopped car sees no road).

The band a car at speed ``v`` sees is ``n = f / v`` for the temporal band of
the observer, 0.3-30 Hz (thesis 3.1, method.md section 3), intersected with
ISO 8608's 0.011-2.83 cycles/m.

References
----------
.. [1] ISO 8608:2016, Mechanical vibration - Road surface profiles -
   Reporting of measured data, section 5.
.. [2] Madhusudhana (MSc thesis, Chalmers University of Technology), eq. 3.7: ``f = n v``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["SpatialResampler", "seen_band_cycles_per_m", "moving_average_gain"]

#: The observer's temporal road band (thesis 3.1; method.md section 3). [Hz]
TEMPORAL_BAND_HZ = (0.3, 30.0)


def seen_band_cycles_per_m(speed_min_mps: float, speed_max_mps: float,
                           band_hz: tuple[float, float] = TEMPORAL_BAND_HZ,
                           iso_band: tuple[float, float] = (0.011, 2.83)) -> tuple[float, float]:
    """Spatial band seen at speeds between ``speed_min_mps`` and ``speed_max_mps``. [cycles/m]

    The lowest wave every sample sees is ``f_lo / v_min``; the highest,
    ``f_hi / v_max``. Returns ``(nan, nan)`` when the intersection is empty.
    """
    lo = max(band_hz[0] / speed_min_mps, iso_band[0])
    hi = min(band_hz[1] / speed_max_mps, iso_band[1])
    return (lo, hi) if lo < hi else (float("nan"), float("nan"))


def moving_average_gain(n_cycles_per_m: np.ndarray, taps: int, spacing_m: float) -> np.ndarray:
    """Power gain ``|H(n)|^2`` of a ``taps``-point moving average on a grid of ``spacing_m``."""
    n = np.asarray(n_cycles_per_m, dtype=float)
    x = np.pi * n * spacing_m
    with np.errstate(invalid="ignore", divide="ignore"):
        h = np.where(x == 0.0, 1.0, np.sin(taps * x) / (taps * np.sin(x)))
    return h * h


@dataclass
class SpatialResampler:
    """Streaming resampler from samples to a uniform distance grid.

    Feed chunks of ``(time_s, speed_mps, value)``; each call returns the
    grid points newly covered: their distance, value (NaN where the car was
    slower than ``min_speed_mps``) and time. State (distance so far, the last
    sample) is carried between calls.
    """

    spacing_m: float
    min_speed_mps: float
    distance_m: float = 0.0
    _last_t: float | None = None
    _last_v: float = 0.0
    _last_y: float = 0.0
    _next_index: int = 0
    _last_ok: bool = False
    extra: dict = field(default_factory=dict)

    def feed(self, time_s: np.ndarray, speed_mps: np.ndarray, value: np.ndarray):
        t = np.asarray(time_s, dtype=float)
        v = np.asarray(speed_mps, dtype=float)
        y = np.asarray(value, dtype=float)
        if t.size == 0:
            return np.empty(0), np.empty(0), np.empty(0)
        # Negative speeds (reversing) travel no road: clip to 0 (and they are invalid anyway).
        v = np.maximum(v, 0.0)
        if self._last_t is None:
            tt, vv, yy = t, v, y
            x0 = self.distance_m
        else:
            tt = np.concatenate(([self._last_t], t))
            vv = np.concatenate(([self._last_v], v))
            yy = np.concatenate(([self._last_y], y))
            x0 = self.distance_m
        dx = 0.5 * (vv[1:] + vv[:-1]) * np.diff(tt)
        x = x0 + np.concatenate(([0.0], np.cumsum(dx)))
        ok = vv >= self.min_speed_mps
        # grid points k*spacing with x[0] < g <= x[-1] (x[0] already handled in the last call)
        k_first = self._next_index
        k_last = int(np.floor(x[-1] / self.spacing_m + 1e-9))
        self._last_t, self._last_v, self._last_y = float(tt[-1]), float(vv[-1]), float(yy[-1])
        self.distance_m = float(x[-1])
        if k_last < k_first:
            return np.empty(0), np.empty(0), np.empty(0)
        g = np.arange(k_first, k_last + 1) * self.spacing_m
        self._next_index = k_last + 1
        # x is non-decreasing; for equal x (stopped) searchsorted picks the first.
        j = np.clip(np.searchsorted(x, g, side="left"), 1, x.size - 1)
        x_lo, x_hi = x[j - 1], x[j]
        w = np.where(x_hi > x_lo, (g - x_lo) / np.where(x_hi > x_lo, x_hi - x_lo, 1.0), 1.0)
        z = yy[j - 1] + w * (yy[j] - yy[j - 1])
        tg = tt[j - 1] + w * (tt[j] - tt[j - 1])
        valid = ok[j - 1] & ok[j]
        z = np.where(valid, z, np.nan)
        return g, z, tg
