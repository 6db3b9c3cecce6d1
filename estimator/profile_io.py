"""Longitudinal road profiles: reading two-column files, uniform resampling.

A profile is a pair of arrays, ``distance_m`` (strictly increasing) and
``elevation_m``, both in metres. Files hold two columns, distance and
elevation, separated by commas and/or whitespace, as written by profilers
and by the authors of the data sets in ``tests/data`` (``michalsorel-iri``:
space separated, metres; ``sayers-wtp46-reference``: CSV with a header,
elevation in millimetres).

``ProfileError`` is raised for any profile that cannot be used (here and in
:mod:`estimator.iri`); it subclasses ``ValueError``.
"""

from __future__ import annotations

import os
import re
from typing import Any

import numpy as np

__all__ = [
    "ProfileError",
    "ELEVATION_UNITS_M",
    "MIN_PROFILE_POINTS",
    "load_profile",
    "resample_uniform",
]


class ProfileError(ValueError):
    """A road profile (or a parameter applied to it) that cannot be used."""


#: Metres per unit of the elevation column, by the name accepted in files.
ELEVATION_UNITS_M = {"m": 1.0, "mm": 1e-3}

#: Fewest points a profile may have: one interval, the least that has a slope.
MIN_PROFILE_POINTS = 2

# Fields are separated by commas, whitespace or both ("1.0, 2.0").
_SEPARATOR = re.compile(r"\s*,\s*|\s+")


def _parse_two_numbers(line: str) -> tuple[float, float] | None:
    fields = _SEPARATOR.split(line.strip())
    if len(fields) != 2:
        return None
    try:
        return float(fields[0]), float(fields[1])
    except ValueError:
        return None


def _check_profile(distance_m: np.ndarray, elevation_m: np.ndarray, *, min_points: int, where: str) -> None:
    if distance_m.ndim != 1 or elevation_m.ndim != 1 or distance_m.shape != elevation_m.shape:
        raise ProfileError(
            f"distance_m and elevation_m must be 1-D arrays of equal length, "
            f"shapes {distance_m.shape} and {elevation_m.shape} were given{where}"
        )
    if distance_m.size < min_points:
        raise ProfileError(f"a profile needs at least {min_points} points, {distance_m.size} were given{where}")
    for name, arr in (("distance_m", distance_m), ("elevation_m", elevation_m)):
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise ProfileError(f"{name} must be finite, {name}[{bad[0]}] = {float(arr[bad[0]])!r}{where}")
    steps = np.diff(distance_m)
    bad = np.flatnonzero(steps <= 0.0)
    if bad.size:
        i = bad[0]
        raise ProfileError(
            f"distance_m must be strictly increasing, distance_m[{i}] = {float(distance_m[i])!r} "
            f"is followed by distance_m[{i + 1}] = {float(distance_m[i + 1])!r}{where}"
        )


def load_profile(
    path: str | os.PathLike, elevation_unit: str = "m", *, min_points: int = MIN_PROFILE_POINTS
) -> tuple[np.ndarray, np.ndarray]:
    """Read a two-column profile file: distance [m] and elevation.

    Blank lines and lines starting with ``#`` are skipped anywhere; lines at
    the top that do not parse as two numbers (a header such as
    ``x_m,elevation_mm``) are skipped too. After the first data line, a line
    that does not parse as two numbers is an error: it is a damaged file,
    not a header.

    Parameters
    ----------
    path : str or path-like
        The file. Columns separated by commas and/or whitespace.
    elevation_unit : {"m", "mm"}, default "m"
        Unit of the elevation column; the result is always in metres.
    min_points : int, default ``MIN_PROFILE_POINTS`` (2)
        Fewest data lines accepted.

    Returns
    -------
    distance_m : numpy.ndarray
        Distance along the road, strictly increasing. [m]
    elevation_m : numpy.ndarray
        Elevation. [m]

    Raises
    ------
    ProfileError
        Unknown unit, a damaged line, too few points, non-finite values or
        distances that do not strictly increase; the message names the file
        and, where it can, the line.

    Examples
    --------
    >>> x, y = load_profile("tests/data/sayers-wtp46-reference/"
    ...                     "wtp46_test_profile_0.25m.csv", elevation_unit="mm")  # doctest: +SKIP
    >>> float(y.max())  # doctest: +SKIP
    0.02
    """
    if elevation_unit not in ELEVATION_UNITS_M:
        raise ProfileError(
            f"elevation_unit must be one of {sorted(ELEVATION_UNITS_M)}, {elevation_unit!r} was given"
        )
    rows: list[tuple[float, float]] = []
    with open(path, encoding="utf-8") as f:
        for line_no, line in enumerate(f, start=1):
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            pair = _parse_two_numbers(text)
            if pair is None:
                if rows:
                    raise ProfileError(
                        f"{os.fspath(path)} line {line_no} must hold two numbers (distance, elevation), "
                        f"{text[:60]!r} was found"
                    )
                continue  # a header line above the data
            rows.append(pair)
    data = np.array(rows, dtype=float).reshape(-1, 2)
    distance_m = data[:, 0].copy()
    elevation_m = data[:, 1] * ELEVATION_UNITS_M[elevation_unit]
    _check_profile(distance_m, elevation_m, min_points=min_points, where=f" (in {os.fspath(path)})")
    return distance_m, elevation_m


def resample_uniform(
    distance_m: Any, elevation_m: Any, spacing_m: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Resample a profile onto a uniform grid by linear interpolation.

    The grid starts at ``distance_m[0]`` and runs in steps of ``spacing_m``
    up to the last point (a grid point within ``1e-9 spacing_m`` of the last
    distance is kept: it is the end, up to rounding).

    Parameters
    ----------
    distance_m : array-like
        Distance along the road, strictly increasing. [m]
    elevation_m : array-like
        Elevation at each distance. [m]
    spacing_m : float, optional
        Grid step. Default: the median spacing of ``distance_m``. [m]

    Returns
    -------
    distance_m : numpy.ndarray
        The uniform grid. [m]
    elevation_m : numpy.ndarray
        Elevation linearly interpolated on it. [m]

    Raises
    ------
    ProfileError
        An unusable profile, or a ``spacing_m`` that is not positive and
        finite or longer than the profile.

    Examples
    --------
    >>> x, y = resample_uniform([0.0, 0.3, 1.0], [0.0, 0.003, 0.010], spacing_m=0.5)
    >>> x.tolist(), np.round(y, 6).tolist()
    ([0.0, 0.5, 1.0], [0.0, 0.005, 0.01])
    """
    x = np.asarray(distance_m, dtype=float)
    y = np.asarray(elevation_m, dtype=float)
    _check_profile(x, y, min_points=MIN_PROFILE_POINTS, where="")
    if spacing_m is None:
        spacing_m = float(np.median(np.diff(x)))
    else:
        try:
            spacing_m = float(spacing_m)
        except (TypeError, ValueError):
            raise ProfileError(f"spacing_m must be a number, {spacing_m!r} was given") from None
    length_m = x[-1] - x[0]
    if not np.isfinite(spacing_m) or spacing_m <= 0.0 or spacing_m > length_m:
        raise ProfileError(
            f"spacing_m must be positive, finite and at most the profile length {length_m!r} m, "
            f"{spacing_m!r} was given"
        )
    # Tolerance: a grid point that misses the end by rounding only is the end.
    n = int(np.floor(length_m / spacing_m * (1.0 + 1e-9))) + 1
    grid = x[0] + spacing_m * np.arange(n)
    grid[-1] = min(grid[-1], x[-1])  # never extrapolate past the last point
    return grid, np.interp(grid, x, y)
