"""Road features (potholes, bumps, joints) on any road, and the tyre that envelopes them.

:func:`place_features` cuts potholes, builds bumps and sets joints into a road
at given positions and returns the road with the ground truth
(:class:`PlacedFeature`: kind, centre, amplitude, length). :func:`tyre_envelope`
turns a road into the road a tyre actually follows: a tyre does not drop into a
sharp-edged hole narrower than its footprint, nor follow a step's corner.

The shapes are the simulator's own, unlike the detector's
(``estimator.events``, which fits flat-topped cosine-edged pulses and steps):

- **pothole**: a flat bottom of the given depth with steep edges, each edge a
  half-cosine over ``POTHOLE_EDGE_M`` (a broken asphalt edge is steep but
  not a vertical cliff); the length is the top opening.
- **bump**: ``"circular"`` (a circular-arc hump, chord = length: a Watts
  hump, [3]) or ``"trapezoid"`` (ramps of ``min(0.3 L, 0.6 m)``, flat top: a
  speed table / cushion).
- **joint**: a step of signed height at the centre (the road beyond sits
  higher or lower, as at a bridge deck's end), with an open gap of width
  ``gap_m`` (default 30 mm) and ``JOINT_GAP_DEPTH_M`` deep below the lower side.

Tyre model: the rigid-circle envelope, [1] section 10.1.2 and [2] chapter 3:
the wheel centre follows the upper envelope of circles of radius ``R`` resting
on the profile, ``h(x) = max_{|u| <= R} z(x + u) + sqrt(R^2 - u^2)``, and the
effective road is ``h - R``. It is the geometric limit of the enveloping
behaviour (a real tyre also deforms and smooths more with a longer contact
patch, [2]); with ``R -> 0`` it is the road itself. The quarter car then rolls
on the effective road, with lift-off in :mod:`roadahead_sim.dynamics` (the tyre
cannot pull the wheel down by more than the static load).

References
----------
.. [1] Pacejka, H. B., "Tire and Vehicle Dynamics", 3rd ed., Butterworth-Heinemann, 2012, ch. 10
   (the tyre rolling over short obstacles; the rigid-ring and enveloping models).
.. [2] Schmeitz, A. J. C., "A semi-empirical three-dimensional model of the pneumatic tyre rolling
   over arbitrarily uneven road surfaces", PhD thesis, TU Delft, 2004 (effective road inputs;
   the rigid circle as the reference envelope).
.. [3] Watts, G. R., "Road humps for the control of vehicle speeds", TRRL Report LR 597, 1973.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ._checks import non_negative, positive
from .roads import Road

__all__ = ["FEATURE_KINDS", "POTHOLE_EDGE_M", "JOINT_GAP_DEPTH_M", "TYRE_RADIUS_M", "Feature", "PlacedFeature",
           "place_features", "rigid_circle_envelope", "tyre_envelope", "feature_profile"]

FEATURE_KINDS = ("pothole", "bump", "joint")
#: Width of a pothole's rounded edge (each side). [m]
POTHOLE_EDGE_M = 0.04
#: Depth of a joint's open gap below the lower side. [m]
JOINT_GAP_DEPTH_M = 0.03
#: Rolling radius of a passenger-car tyre (e.g. 205/55 R16: 0.316 m unloaded). [m]
TYRE_RADIUS_M = 0.30


@dataclass(frozen=True)
class Feature:
    """A feature to place. ``amplitude_m`` > 0: depth, height, or the joint's step (``step_up`` its sign)."""

    kind: str
    center_m: float
    amplitude_m: float
    length_m: float = 0.0  # the joint's gap width when kind == "joint" (0: the default gap)
    shape: str = ""  # bump: "circular" (default) or "trapezoid"
    step_up: bool = True  # joint: the road beyond is higher

    def __post_init__(self):
        if self.kind not in FEATURE_KINDS:
            raise ValueError(f"kind must be one of {FEATURE_KINDS}, {self.kind!r} was given")
        positive("amplitude_m", self.amplitude_m)
        if self.kind == "joint":
            non_negative("length_m", self.length_m)
        else:
            positive("length_m", self.length_m)
        if self.kind == "bump" and self.shape not in ("", "circular", "trapezoid"):
            raise ValueError(f"a bump's shape must be 'circular' or 'trapezoid', {self.shape!r} was given")


@dataclass(frozen=True)
class PlacedFeature:
    """Ground truth of one placed feature.

    ``amplitude_m``: the geometric depth / height / step; ``effective_amplitude_m``: the same feature's
    extreme on the tyre's effective road (alone on a flat road), what a perfect sensor on the wheel sees.
    ``length_m``: the extent along the road (a joint: its gap width).
    """

    kind: str
    center_m: float
    amplitude_m: float
    length_m: float
    effective_amplitude_m: float
    shape: str


def feature_profile(f: Feature, x_m: np.ndarray) -> np.ndarray:
    """The feature's added height at road positions ``x_m`` (a step holds beyond the joint). [m]"""
    u = np.asarray(x_m, dtype=float) - f.center_m
    out = np.zeros_like(u)
    if f.kind == "pothole":
        half, e = 0.5 * f.length_m, min(POTHOLE_EDGE_M, 0.25 * f.length_m)
        a = np.abs(u)
        inner = a <= half - e
        edge = (a > half - e) & (a < half)
        out[inner] = -f.amplitude_m
        out[edge] = -f.amplitude_m * 0.5 * (1.0 + np.cos(np.pi * (a[edge] - (half - e)) / e))
    elif f.kind == "bump" and f.shape == "trapezoid":
        half = 0.5 * f.length_m
        ramp = min(0.3 * f.length_m, 0.6)
        a = np.abs(u)
        out = f.amplitude_m * np.clip((half - a) / ramp, 0.0, 1.0)
    elif f.kind == "bump":  # circular arc with chord L and rise h
        half, h = 0.5 * f.length_m, f.amplitude_m
        radius = (half * half + h * h) / (2.0 * h)
        inside = np.abs(u) < half
        out[inside] = np.sqrt(radius * radius - u[inside] ** 2) - (radius - h)
    else:  # joint: the step, and its gap below the lower side
        gap = f.length_m if f.length_m > 0.0 else 0.03
        step = f.amplitude_m if f.step_up else -f.amplitude_m
        out[u >= 0.5 * gap] = step
        in_gap = np.abs(u) < 0.5 * gap
        out[in_gap] = min(0.0, step) - JOINT_GAP_DEPTH_M
    return out


def _extent_m(f: Feature) -> float:
    return f.length_m if f.kind != "joint" else (f.length_m if f.length_m > 0.0 else 0.03)


def rigid_circle_envelope(elevation_m: np.ndarray, spacing_m: float, radius_m: float) -> np.ndarray:
    """The effective road of a rigid circle of ``radius_m`` rolling on the profile (held at the ends). [m]

    ``max_{|u| <= R} z(x + u) + sqrt(R^2 - u^2) - R`` over the grid offsets ``u``; one numpy pass per
    offset (2 R / spacing + 1 of them). A radius below half the spacing returns the profile itself.
    """
    z = np.asarray(elevation_m, dtype=float)
    r = non_negative("radius_m", radius_m)
    m = int(math.floor(r / positive("spacing_m", spacing_m)))
    if m == 0:
        return z.copy()
    pad = np.concatenate((np.full(m, z[0]), z, np.full(m, z[-1])))
    out = z.copy()
    n = z.size
    for j in range(1, m + 1):
        lift = math.sqrt(max(r * r - (j * spacing_m) ** 2, 0.0)) - r
        np.maximum(out, pad[m + j:m + j + n] + lift, out=out)
        np.maximum(out, pad[m - j:m - j + n] + lift, out=out)
    return out


def tyre_envelope(road: Road, radius_m: float = TYRE_RADIUS_M) -> Road:
    """The road as the tyre's centre sees it (:func:`rigid_circle_envelope`), as a :class:`Road`."""
    return replace(road, elevation_m=rigid_circle_envelope(road.elevation_m, road.spacing_m, radius_m))


def place_features(road: Road, features: Sequence[Feature], *,
                   tyre_radius_m: float | None = TYRE_RADIUS_M) -> tuple[Road, list[PlacedFeature]]:
    """The road with ``features`` added and, unless ``tyre_radius_m`` is None, enveloped by the tyre.

    Returns the road to drive on and the truth, in ``center_m`` order. Features must lie on the road
    and not overlap (their extents plus 1 m apart).
    """
    feats = sorted(features, key=lambda f: f.center_m)
    x = road.distance_m
    z = road.elevation_m.copy()
    dx = road.spacing_m
    placed: list[PlacedFeature] = []
    last_end = -math.inf
    for f in feats:
        ext = _extent_m(f)
        lo, hi = f.center_m - 0.5 * ext, f.center_m + 0.5 * ext
        if lo < road.start_m or hi > road.end_m:
            raise ValueError(f"a {f.kind} at {f.center_m} m does not lie on the road ({road.start_m}-{road.end_m} m)")
        if lo < last_end + 1.0:
            raise ValueError(f"features overlap near {f.center_m} m (keep them 1 m apart)")
        last_end = hi
        if f.kind == "joint":
            z += feature_profile(f, x)
        else:
            i0, i1 = np.searchsorted(x, [lo - dx, hi + dx])
            z[i0:i1] += feature_profile(f, x[i0:i1])
        # the effective amplitude: the feature alone on a flat road, enveloped
        local = np.arange(-ext - 1.0, ext + 1.0 + 0.5 * dx, dx) + f.center_m
        alone = feature_profile(f, local)
        env = alone if tyre_radius_m is None else rigid_circle_envelope(alone, dx, tyre_radius_m)
        if f.kind == "pothole":
            eff = -float(env.min())
        elif f.kind == "bump":
            eff = float(env.max())
        else:
            eff = abs(float(env[-1] - env[0]))
        shape = f.shape or ("circular" if f.kind == "bump" else "")
        placed.append(PlacedFeature(f.kind, float(f.center_m), float(f.amplitude_m), float(ext), eff, shape))
    out = replace(road, elevation_m=z,
                  event_positions_m=np.sort(np.concatenate([road.event_positions_m,
                                                            [p.center_m for p in placed]])))
    if tyre_radius_m is not None:
        out = tyre_envelope(out, tyre_radius_m)
    return out, placed
