"""Ride band and damper hint for a car at its own speed (thesis 4.3.3, method.md section 6).

A road's spatial spectrum ``Gd(n)`` seen at speed ``v`` is the temporal
spectrum ``G(f) = Gd(f / v) / v`` (thesis eq. 3.7). The thesis splits the
ride into the *primary* ride, below about 6 Hz (body motion over
undulations: wants more damping), and the *secondary* ride, about 8 Hz and up
(small, fast irregularities: wants less).

The rule (documented here, pinned by ``tests/estimator/test_ride.py``)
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

:func:`ride_hint` gives the rule's figures for one road; :func:`ride_hints`
the band and hint of many roads at one speed in one numpy pass (road ahead:
every segment of an answer), the same arithmetic. :func:`ride_curve` prepares
a road's measured spectrum for either, once.

References
----------
.. [1] Madhusudhana (MSc thesis, Chalmers University of Technology), section 4.3.3 and eq. 3.7.
.. [2] ISO 8608:2016.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .iso8608 import ISO8608_CLASSES, N0_CYCLES_PER_M

__all__ = ["RideHint", "RideCurve", "ride_hint", "ride_hints", "ride_curve", "PRIMARY_BAND_HZ",
           "SECONDARY_BAND_HZ"]

#: Primary ride (thesis 4.3.3: below about 6 Hz), from the body's lowest useful frequency. [Hz]
PRIMARY_BAND_HZ = (0.5, 6.0)
#: Secondary ride (thesis 4.3.3: about 8 Hz and up), to the observer's upper band edge. [Hz]
SECONDARY_BAND_HZ = (8.0, 30.0)
#: Ratio thresholds around the ISO 8608 w = 2 shape (see the module docstring).
SECONDARY_RATIO = 2.0
PRIMARY_RATIO = 0.5
#: Below this Gd(n0) (the upper limit of class B) the hint is always "normal". [m^3]
SMOOTH_GD_N0_M3 = ISO8608_CLASSES[1].upper_gd_n0_m3
#: Points of each band's geometric frequency grid for the trapezoid integrals. [-]
BAND_POINTS = 64

_HINT = {"primary": "firm", "secondary": "soft", "broadband": "normal"}
#: The velocity-power ratio of a w = 2 road: the bands' width ratio (22 / 5.5 = 4). [-]
_ISO_RATIO = (SECONDARY_BAND_HZ[1] - SECONDARY_BAND_HZ[0]) / (PRIMARY_BAND_HZ[1] - PRIMARY_BAND_HZ[0])
# both bands' grids end to end, made once rather than per call (np.geomspace is a large part of a call); read-only
_F_PRIMARY_HZ = np.geomspace(*PRIMARY_BAND_HZ, BAND_POINTS)
_F_SECONDARY_HZ = np.geomspace(*SECONDARY_BAND_HZ, BAND_POINTS)
_F_HZ = np.concatenate([_F_PRIMARY_HZ, _F_SECONDARY_HZ])
_OMEGA2 = (2 * np.pi * _F_HZ) ** 2  # (2 pi f)^2 on the grids [rad^2/s^2]
#: The trapezoids' widths over both grids, 0 between the bands (that term is never summed). [Hz]
_DF_HZ = np.concatenate([np.diff(_F_PRIMARY_HZ), [0.0], np.diff(_F_SECONDARY_HZ)])
#: Offset of log n between roads' curves laid end to end for one ``np.interp``: each curve's log n must
#: span less than this (any n between 1e-13 and 1e13 cycles/m). [-]
_CURVE_SHIFT = 64.0
_SHIFTS = (_CURVE_SHIFT * np.arange(256.0))[:, None]  # the shifts of the first 256 roads, a column
for _a in (_F_PRIMARY_HZ, _F_SECONDARY_HZ, _F_HZ, _OMEGA2, _DF_HZ, _SHIFTS):
    _a.setflags(write=False)


@dataclass(frozen=True)
class RideHint:
    ride_band: str
    damper_hint: str
    ratio_to_iso: float
    primary_velocity_power_m2_per_s2: float
    secondary_velocity_power_m2_per_s2: float


class RideCurve(NamedTuple):
    """A road's measured spectrum as the rule reads it: the usable bins, ascending in n (:func:`ride_curve`)."""

    n_cycles_per_m: np.ndarray
    log_n: np.ndarray  # ln of n_cycles_per_m
    log_gd_m3: np.ndarray  # ln of Gd(n)


#: what ride_hints takes as a road's measured spectrum: a RideCurve or any (n, log n, log Gd) triple
CurveLike = RideCurve | tuple[np.ndarray, np.ndarray, np.ndarray]


def ride_curve(n_cycles_per_m, gd_m3) -> RideCurve:
    """The usable bins of a road's PSD (finite, positive), sorted by n, with their logs.

    Parameters
    ----------
    n_cycles_per_m, gd_m3 : array-like
        The road's (pooled) PSD: spatial frequencies [cycles/m] and ``Gd(n)`` [m^3]; NaN or non-positive
        bins are dropped.
    """
    n = np.asarray(n_cycles_per_m, dtype=float)
    g = np.asarray(gd_m3, dtype=float)
    ok = np.isfinite(n) & np.isfinite(g) & (n > 0) & (g > 0)
    order = np.argsort(n[ok])
    n, g = n[ok][order], g[ok][order]
    return RideCurve(n, np.log(n), np.log(g))


def _speed(speed_mps) -> float:
    v = float(speed_mps)
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"speed_mps must be positive, {speed_mps!r} was given")
    return v


def _check_gd_n0(gd_n0_m3) -> None:
    if not (np.isfinite(gd_n0_m3) and gd_n0_m3 > 0):
        raise ValueError(f"gd_n0_m3 must be positive, {gd_n0_m3!r} was given")


def _velocity_powers(v: float, gd_n0_m3: np.ndarray, waviness: np.ndarray, curves) -> tuple:
    """Road velocity power in the primary and the secondary band of each road at ``v``. [m^2/s^2]

    The measured log-PSD curves are laid end to end along log n (``_CURVE_SHIFT`` apart), so one
    ``np.interp`` evaluates all of them; outside its curve's bins a road has its fitted line. The
    integrals are ``np.trapezoid``'s arithmetic (the same numbers), both bands in one expression.
    """
    k = len(curves)
    n_f = _F_HZ / v
    g = gd_n0_m3[:, None] * (n_f / N0_CYCLES_PER_M)[None, :] ** (-waviness[:, None])
    lo, hi, xs, ys = [], [], [], []
    for i, c in enumerate(curves):
        n = None if c is None else c[0]
        if n is not None and len(n) >= 2:
            lo.append(n[0])
            hi.append(n[-1])
            xs.append(np.add(c[1], _CURVE_SHIFT * i, dtype=float))
            ys.append(c[2])
        else:
            lo.append(np.inf)
            hi.append(-np.inf)
    if xs:
        shifts = _SHIFTS[:k] if k <= len(_SHIFTS) else (_CURVE_SHIFT * np.arange(float(k)))[:, None]
        measured = np.exp(np.interp(np.log(n_f)[None, :] + shifts, np.concatenate(xs), np.concatenate(ys)))
        inside = (n_f >= np.array(lo)[:, None]) & (n_f <= np.array(hi)[:, None])
        g = np.where(inside, measured, g)
    y = _OMEGA2 * (g / v)  # G(f) = Gd(f / v) / v
    t = _DF_HZ * (y[:, 1:] + y[:, :-1]) / 2.0
    return t[:, :BAND_POINTS - 1].sum(axis=1), t[:, BAND_POINTS:].sum(axis=1)


def _rule(gd_n0_m3: list, e_p: list, e_s: list) -> list[tuple[str, str, float]]:
    """(band, hint, ratio to ISO) of each road from its Gd(n0) and band velocity powers (the module's rule)."""
    out = []
    for g0, ep, es in zip(gd_n0_m3, e_p, e_s, strict=False):
        r = (es / ep) / _ISO_RATIO if ep > 0 else float("inf")
        band = "secondary" if r > SECONDARY_RATIO else "primary" if r < PRIMARY_RATIO else "broadband"
        out.append((band, "normal" if g0 < SMOOTH_GD_N0_M3 else _HINT[band], r))
    return out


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
    v = _speed(speed_mps)
    _check_gd_n0(gd_n0_m3)
    w = float(waviness) if waviness is not None and np.isfinite(waviness) else 2.0
    curve = ride_curve(n_cycles_per_m, gd_m3) if n_cycles_per_m is not None and gd_m3 is not None else None
    e_p, e_s = _velocity_powers(v, np.array([gd_n0_m3], dtype=float), np.array([w]), [curve])
    e_p, e_s = float(e_p[0]), float(e_s[0])
    ((band, hint, r),) = _rule([gd_n0_m3], [e_p], [e_s])
    return RideHint(band, hint, float(r), e_p, e_s)


def ride_hints(speed_mps: float, gd_n0_m3: Sequence[float], waviness: Sequence[float | None],
               curves: Sequence[CurveLike | None]) -> list[tuple[str, str]]:
    """``(ride_band, damper_hint)`` of :func:`ride_hint` for many roads at one speed, in one pass.

    Parameters
    ----------
    speed_mps : float
        The asking car's speed, > 0. [m/s]
    gd_n0_m3 : sequence of float
        Each road's ``Gd(n0)``, > 0. [m^3]
    waviness : sequence of float or None
        Each road's free-fit waviness; None or NaN is 2. [-]
    curves : sequence of RideCurve or None
        Each road's measured spectrum from :func:`ride_curve` (any ``(n, log n, log Gd)`` triple of
        ascending bins); None, or fewer than 2 bins: the fitted line alone.

    Examples
    --------
    >>> ride_hints(20.0, [1024e-6, 1024e-6, 40e-6], [2.0, 3.0, None], [None, None, None])
    [('broadband', 'normal'), ('primary', 'firm'), ('broadband', 'normal')]
    """
    v = _speed(speed_mps)
    if not len(gd_n0_m3):
        return []
    gd0 = np.array(gd_n0_m3, dtype=float)  # None is NaN
    if not (gd0.min() > 0 and gd0.max() < np.inf):  # NaN fails the first
        for x in gd_n0_m3:
            _check_gd_n0(x)  # raises as ride_hint does
    w = np.array(waviness, dtype=float)
    finite = np.isfinite(w)
    if not finite.all():
        w[~finite] = 2.0
    e_p, e_s = _velocity_powers(v, gd0, w, curves)
    return [(band, hint) for band, hint, _r in _rule(gd0.tolist(), e_p.tolist(), e_s.tolist())]
