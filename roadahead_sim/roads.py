"""Roads: ISO 8608 random profiles (two generators), discrete events, roads of sections.

:func:`iso8608_road` draws the displacement PSD of [2] by inverse FFT with
complex Gaussian coefficients; :func:`shaped_noise_road` is the
filtered-white-noise road of [3] and [6], a second generator unlike the
first in its statistics. :func:`add_events` adds bumps and potholes,
:func:`sectioned_road` joins roads of given classes without steps. No numba.

References
----------
.. [2] ISO 8608:2016, "Mechanical vibration - Road surface profiles -
   Reporting of measured data".
.. [3] Dodds, C. J. and Robson, J. D., "The description of road surface
   roughness", J. Sound Vib. 31(2), 175-183, 1973.
.. [4] Shinozuka, M. and Jan, C.-M., "Digital simulation of random processes
   and its applications", J. Sound Vib. 25(1), 111-128, 1972.
.. [6] Tyan, F., Hong, Y.-F., Tu, S.-H. and Jeng, W. S., "Generation of
   random road profiles", J. Adv. Eng. 4(2), 2009 (filtered white noise
   and spectral methods compared).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, TypedDict

import numpy as np
from scipy import signal

from estimator.iso8608 import ISO8608_CLASSES, N0_CYCLES_PER_M

from ._checks import as_rng, non_negative, positive

__all__ = [
    "ISO8608_N0_CYCLES_PER_M",
    "ISO8608_CLASS_GD_N0_M3",
    "EVENT_DEFAULTS",
    "Road",
    "iso8608_road",
    "shaped_noise_road",
    "add_events",
    "sectioned_road",
]

#: ISO 8608 reference spatial frequency [2]: the one table lives in ``estimator.iso8608``. [cycles/m]
ISO8608_N0_CYCLES_PER_M = N0_CYCLES_PER_M

#: ISO 8608 classes: the geometric mean Gd(n0) of each class [2], from ``estimator.iso8608``. [m^3]
ISO8608_CLASS_GD_N0_M3 = {c.letter: c.mean_gd_n0_m3 for c in ISO8608_CLASSES}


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


def _gd_n0(iso_class_or_gd_n0: Any) -> float:
    """Gd(n0) [m^3] from a class letter (its geometric mean) or a number."""
    if isinstance(iso_class_or_gd_n0, str):
        key = iso_class_or_gd_n0.strip().upper()
        if key not in ISO8608_CLASS_GD_N0_M3:
            raise ValueError(f"iso_class_or_gd_n0 must be a class A-H or Gd(n0) in m^3, "
                             f"{iso_class_or_gd_n0!r} was given")
        return ISO8608_CLASS_GD_N0_M3[key]
    return positive("iso_class_or_gd_n0", iso_class_or_gd_n0)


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
    length_m = positive("length_m", length_m)
    dx = positive("spacing_m", spacing_m)
    w = positive("waviness", waviness)
    lo, hi = (float(n_band[0]), float(n_band[1]))
    nyq = 0.5 / dx
    if not (0.0 < lo < hi < nyq):
        raise ValueError(f"n_band must satisfy 0 < low < high < 1/(2 spacing_m) = {nyq:g} cycles/m, "
                         f"{n_band!r} was given")
    n_pts = int(round(length_m / dx)) + 1
    gen = as_rng(rng)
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
    length_m = positive("length_m", length_m)
    dx = positive("spacing_m", spacing_m)
    nc = positive("cutoff_cycles_per_m", cutoff_cycles_per_m)
    n0 = ISO8608_N0_CYCLES_PER_M
    n_pts = int(round(length_m / dx)) + 1
    gen = as_rng(rng)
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
    count = gen.poisson(non_negative("events_per_km", events_per_km) * road.length_m / 1000.0)
    pos = np.sort(gen.uniform(road.start_m, road.end_m - 3.0, count))
    bump = gen.random(count) < ev["bump_fraction"]
    heights = np.where(bump, gen.uniform(*ev["bump_height_m"], count), -gen.uniform(*ev["pothole_depth_m"], count))
    lengths = np.where(bump, gen.uniform(*ev["bump_length_m"], count), gen.uniform(*ev["pothole_length_m"], count))
    return add_events(road, positions_m=pos, heights_m=heights, lengths_m=lengths)


def sectioned_road(sections: Sequence[tuple[str | float, float]], *, rng: np.random.Generator | int | None,
                   spacing_m: float = 0.01, waviness: float = 2.0) -> tuple[Road, np.ndarray]:
    """A road made of sections of given classes and lengths, joined without steps.

    ``sections`` is ``[(class or Gd(n0), length_m), ...]``; each is an
    :func:`iso8608_road`, shifted to start where the previous one ended.
    Returns the road and the section boundaries (distances from the start, [m]).
    """
    gen = as_rng(rng)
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
