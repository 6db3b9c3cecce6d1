"""Ride band and damper hint for a car at its own speed (thesis 4.3.3, method.md section 6).

A road's spatial spectrum ``Gd(n)`` seen at speed ``v`` is the temporal
spectrum ``G(f) = Gd(f / v) / v`` (thesis eq. 3.7). The thesis splits the
ride into the *primary* ride, below about 6 Hz (body motion over
undulations: wants more damping), and the *secondary* ride, about 8 Hz and up
(small, fast irregularities: wants less).

The rule (documented here, pinned by ``tests/test_ride.py``)
--------------------------------------------------------------
1. Road *velocity* power in each band, ``E = integral (2 pi f)^2 G(f) df``,
   over ``PRIMARY_BAND_HZ`` and ``SECONDARY_BAND_HZ``. Velocity, not
   displacement: it is what drives the suspension, and for the reference
   ISO 8608 shape (``w = 2``) it is flat in ``f`` at any speed, so the rule
   does not drift with speed.
2. The ratio ``r = (E_secondary / E_primary) / R_ISO`` where ``R_ISO`` is the
   same ratio for a ``w = 2`` road (the bands' width ratio, 22 / 5.5 = 4).
   ``r > SECONDARY_RATIO`` -> ``"secondary"``; ``r < PRIMARY_RATIO`` ->
   ``"primary"``; otherwise ``"broadband"``. The thresholds 2 and 1/2 sit a
   factor of two either side of the ISO shape; over the two bands (about
   2.3 octaves apart) a factor of two is a waviness departure of about 0.3.
3. Damper hint: ``primary`` -> ``"firm"``, ``secondary`` -> ``"soft"``,
   ``broadband`` -> ``"normal"``; but a smooth road (``Gd(n0)`` in class A or
   B, i.e. below ``SMOOTH_GD_N0_M3``) always gets ``"normal"``: its
   excitation is too small to be worth a change of damping.

Where the segment's spectrum does not cover a band at this speed, it is
extended with its fitted ``Gd(n0) (n / n0)^-w`` line.

References
----------
.. [1] Madhusudhana (MSc thesis, Chalmers University of Technology), section 4.3.3 and eq. 3.7.
.. [2] ISO 8608:2016.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .iso8608 import ISO8608_CLASSES, N0_CYCLES_PER_M

__all__ = ["RideHint", "ride_hint", "PRIMARY_BAND_HZ", "SECONDARY_BAND_HZ"]

#: Primary ride (thesis 4.3.3: below about 6 Hz), from the body's lowest useful frequency. [Hz]
PRIMARY_BAND_HZ = (0.5, 6.0)
#: Secondary ride (thesis 4.3.3: about 8 Hz and up), to the observer's upper band edge. [Hz]
SECONDARY_BAND_HZ = (8.0, 30.0)
#: Ratio thresholds around the ISO 8608 w = 2 shape (see the module docstring).
SECONDARY_RATIO = 2.0
PRIMARY_RATIO = 0.5
#: Below this Gd(n0) (the upper limit of class B) the hint is always "normal". [m^3]
SMOOTH_GD_N0_M3 = ISO8608_CLASSES[1].upper_gd_n0_m3

_HINT = {"primary": "firm", "secondary": "soft", "broadband": "normal"}


@dataclass(frozen=True)
class RideHint:
    ride_band: str
    damper_hint: str
    ratio_to_iso: float
    primary_velocity_power_m2_per_s2: float
    secondary_velocity_power_m2_per_s2: float


_GRIDS: dict = {}


def _grid(f_lo, f_hi, points):
    """The band's frequency grid, made once (read-only): ``np.geomspace`` was most of a call's time."""
    key = (f_lo, f_hi, points)
    f = _GRIDS.get(key)
    if f is None:
        f = np.geomspace(f_lo, f_hi, points)
        f.setflags(write=False)
        _GRIDS[key] = f
    return f


def _band_power(f_lo, f_hi, speed_mps, n, gd, gd_n0_m3, waviness, points=64):
    f = _grid(f_lo, f_hi, points)
    n_f = f / speed_mps
    model = gd_n0_m3 * (n_f / N0_CYCLES_PER_M) ** (-waviness)
    if n is not None and n.size >= 2:
        inside = (n_f >= n[0]) & (n_f <= n[-1])
        measured = np.exp(np.interp(np.log(n_f), np.log(n), np.log(gd)))
        g_n = np.where(inside, measured, model)
    else:
        g_n = model
    g_f = g_n / speed_mps
    return float(np.trapezoid((2 * np.pi * f) ** 2 * g_f, f))


def ride_hint(*, speed_mps: float, gd_n0_m3: float, waviness: float = 2.0,
              n_cycles_per_m=None, gd_m3=None) -> RideHint:
    """Ride band and damper hint of a road for a car at ``speed_mps``.

    Parameters
    ----------
    speed_mps : float
        The asking car's speed, > 0. [m/s]
    gd_n0_m3 : float
        The road's ``Gd(n0)`` (w = 2 fit; decides "smooth"). [m^3]
    waviness : float
        Free-fit waviness, used where the spectrum does not reach. [-]
    n_cycles_per_m, gd_m3 : array-like, optional
        The road's (pooled) PSD; NaN or non-positive bins are ignored.

    Examples
    --------
    >>> ride_hint(speed_mps=20.0, gd_n0_m3=1024e-6, waviness=2.0).ride_band
    'broadband'
    >>> ride_hint(speed_mps=20.0, gd_n0_m3=1024e-6, waviness=3.0).damper_hint
    'firm'
    """
    v = float(speed_mps)
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"speed_mps must be positive, {speed_mps!r} was given")
    if not (np.isfinite(gd_n0_m3) and gd_n0_m3 > 0):
        raise ValueError(f"gd_n0_m3 must be positive, {gd_n0_m3!r} was given")
    w = float(waviness) if waviness is not None and np.isfinite(waviness) else 2.0
    n = g = None
    if n_cycles_per_m is not None and gd_m3 is not None:
        n = np.asarray(n_cycles_per_m, dtype=float)
        g = np.asarray(gd_m3, dtype=float)
        ok = np.isfinite(n) & np.isfinite(g) & (n > 0) & (g > 0)
        order = np.argsort(n[ok])
        n, g = n[ok][order], g[ok][order]
    e_p = _band_power(*PRIMARY_BAND_HZ, v, n, g, gd_n0_m3, w)
    e_s = _band_power(*SECONDARY_BAND_HZ, v, n, g, gd_n0_m3, w)
    iso_ratio = (SECONDARY_BAND_HZ[1] - SECONDARY_BAND_HZ[0]) / (PRIMARY_BAND_HZ[1] - PRIMARY_BAND_HZ[0])
    r = (e_s / e_p) / iso_ratio if e_p > 0 else float("inf")
    band = "secondary" if r > SECONDARY_RATIO else "primary" if r < PRIMARY_RATIO else "broadband"
    hint = "normal" if gd_n0_m3 < SMOOTH_GD_N0_M3 else _HINT[band]
    return RideHint(band, hint, float(r), e_p, e_s)
