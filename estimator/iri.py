"""International Roughness Index (IRI) by the Golden Car, ASTM E1926.

The IRI is the mean absolute relative velocity of the Golden Car's sprung
and unsprung masses divided by the speed, i.e. the accumulated suspension
stroke per distance travelled, driven at 80 km/h over the profile ([1]_,
[2]_). In the slope form of [1]_ (eq. 8-13, Appendix A) the state is
``Z = [z_s', z_s'', z_u', z_u'']`` (the displacement states differentiated
once and divided by the speed, so ``z'`` are slopes [m/m]) and the input is
the profile slope ``Y'``::

    Z_{i+1} = S Z_i + P Y'_i,   S = expm(A dt),   P = A^-1 (S - I) B
    RS_i    = |Z_{i+1,1} - Z_{i+1,3}|          (rectified slope [m/m])
    IRI     = 1000 mean(RS_i)                  [m/km]

with ``dt = spacing_m / speed_mps`` and, for the Golden Car normalised by
the sprung mass (``k1 = k_t/m_s``, ``k2 = k_s/m_s``, ``c = c_s/m_s``,
``mu = m_u/m_s``)::

    A = [[0, 1, 0, 0], [-k2, -c, k2, c], [0, 0, 0, 1],
         [k2/mu, c/mu, -(k1 + k2)/mu, -c/mu]],   B = [0, 0, 0, k1/mu]^T

``Y'_i = (y_{i+k} - y_i) / (k dx)`` is the slope of the profile smoothed by
the 250 mm moving average, ``k = max(1, round(0.25 m / dx))`` ([2]_,
section 8). The state starts at ``Z_0 = [s0, 0, s0, 0]`` where ``s0`` is the
profile's slope over its first 11 m ([1]_, p. 41; [2]_). ``S`` and ``P`` are
exact for a profile slope held constant over each step: no integration
error, for any spacing.

Speed: the recursion is linear, so it is run in the modal coordinates of
``S`` (two complex first-order recursions, one per conjugate pole pair),
compiled (``_modal_chunk``, C, the arithmetic of ``scipy.signal.lfilter`` with the
modal initial state as ``zi``; ``tests/estimator/test_dsp.py`` compares the
two). ``S = expm(A dt)`` is :func:`estimator.dsp.expm`: no scipy is
imported by this module (``roadahead process`` is a fresh process per drive,
and importing scipy.signal is a large share of its run: :mod:`estimator.dsp`).

References
----------
.. [1] Sayers, M. W., Gillespie, T. D., Paterson, W. D. O., "Guidelines for
   Conducting and Calibrating Road Roughness Measurements", World Bank
   Technical Paper 46, 1986 (the Golden Car, its 80 km/h speed, the test
   profile of pp. 41-42 and its cumulative IRI).
.. [2] ASTM E1926-08 (2015), "Standard Practice for Computing International
   Roughness Index of Roads from Longitudinal Profile Measurements".
.. [3] Sroubek, F., Sorel, M., Zak, J., "Precise International Roughness
   Index calculation", Int. J. Pavement Res. Technol., 2021
   (``tests/data/michalsorel-iri``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import _c_filters
from ._checks import positive_float
from .dsp import expm
from .profile_io import ProfileError

__all__ = [
    "ProfileError",
    "GoldenCar",
    "GOLDEN_CAR",
    "iri_m_per_km",
    "iri_m_per_km_batch",
    "cumulative_iri_m_per_km",
    "iri_intervals_m_per_km",
    "golden_car_slope_gain",
    "iri_from_psd_m_per_km",
]


@dataclass(frozen=True)
class GoldenCar:
    """The Golden Car quarter-car and the IRI computation constants.

    All values are the published ones of [1]_ (p. 40, eq. A-1) and [2]_;
    the masses are normalised by the sprung mass.

    Attributes
    ----------
    k1_per_s2 : float
        Tyre spring rate over sprung mass, ``k_t / m_s``. 653 [1/s^2]
    k2_per_s2 : float
        Suspension spring rate over sprung mass, ``k_s / m_s``. 63.3 [1/s^2]
    c_per_s : float
        Damping over sprung mass, ``c_s / m_s``. 6.0 [1/s]
    mu : float
        Unsprung over sprung mass, ``m_u / m_s``. 0.15 [-]
    speed_kmh : float
        Simulated speed. 80 [km/h]
    base_length_m : float
        Moving-average base length (tyre enveloping). 0.25 [m]
    initial_slope_length_m : float
        Length over which the initial slope is taken. 11 [m]

    References
    ----------
    .. [1] Sayers, Gillespie, Paterson, World Bank Technical Paper 46, 1986.
    .. [2] ASTM E1926-08 (2015).
    """

    k1_per_s2: float = 653.0
    k2_per_s2: float = 63.3
    c_per_s: float = 6.0
    mu: float = 0.15
    speed_kmh: float = 80.0
    base_length_m: float = 0.25
    initial_slope_length_m: float = 11.0

    @property
    def speed_mps(self) -> float:
        """Simulated speed. [m/s]"""
        return self.speed_kmh / 3.6

    def state_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Continuous-time ``A``, ``B`` and output row ``C`` (``z_s - z_u``)."""
        k1, k2, c, mu = self.k1_per_s2, self.k2_per_s2, self.c_per_s, self.mu
        a = np.array(
            [
                [0.0, 1.0, 0.0, 0.0],
                [-k2, -c, k2, c],
                [0.0, 0.0, 0.0, 1.0],
                [k2 / mu, c / mu, -(k1 + k2) / mu, -c / mu],
            ]
        )
        b = np.array([0.0, 0.0, 0.0, k1 / mu])
        c_out = np.array([1.0, 0.0, -1.0, 0.0])
        return a, b, c_out


#: The Golden Car of WTP-46 / ASTM E1926 (the only car that gives the IRI).
GOLDEN_CAR = GoldenCar()

# Steps per chunk of the modal filter: bounds the complex work arrays
# (16 bytes a step) to ~16 MB whatever the profile length.
_CHUNK_STEPS = 1 << 20

# Relative tolerance for "this length is a whole number of samples"
# (11 m / 0.05 m = 220.00000000000003 in floating point).
_GRID_RTOL = 1e-9


@functools.lru_cache(maxsize=64)
def _discrete_modes(dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Exact discretisation of the Golden Car at step ``dt_s`` in modal form.

    Returns ``S, P`` and, for one pole of each conjugate pair, the discrete
    pole ``lam``, the input gain ``g = (V^-1 P)``, the output weight
    ``w = (C V)`` and the map ``T`` from state to modal coordinates.
    """
    a, b, c_out = GOLDEN_CAR.state_matrices()
    s = expm(a * dt_s)
    p = np.linalg.solve(a, (s - np.eye(4)) @ b)  # zero-order hold of the slope
    lam, v = np.linalg.eig(s)
    keep = lam.imag > 0.0
    # The Golden Car has two underdamped modes (body ~1.2 Hz, wheel ~10 Hz):
    # two conjugate pairs, so half the modes carry the whole real response.
    if keep.sum() != 2:
        raise AssertionError(f"Golden Car poles should be two conjugate pairs, got {lam}")
    t = np.linalg.inv(v)
    return s, p, lam[keep], (t @ p)[keep], (c_out @ v)[keep], t[keep]


def _as_spacing(spacing_m: Any) -> float:
    return positive_float("spacing_m", spacing_m, ProfileError)


def _as_elevation(elevation_m: Any) -> np.ndarray:
    try:
        y = np.asarray(elevation_m, dtype=float)
    except (TypeError, ValueError):
        raise ProfileError("elevation_m must be an array of numbers") from None
    if y.ndim != 1:
        raise ProfileError(f"elevation_m must be 1-D, shape {y.shape} was given")
    bad = np.flatnonzero(~np.isfinite(y))
    if bad.size:
        raise ProfileError(
            f"elevation_m must be finite, elevation_m[{bad[0]}] = {float(y[bad[0]])!r} "
            f"({bad.size} non-finite values); fill or cut gaps before computing IRI"
        )
    return y


def _samples(length_m: float, dx: float) -> float:
    """``length_m / dx``, snapped to an integer when it is one up to rounding."""
    q = length_m / dx
    r = round(q)
    return float(r) if abs(q - r) <= _GRID_RTOL * max(1.0, q) else q


def _startup(dx: float, initial_slope_length_m) -> tuple[float, int, float, int]:
    """The start-up of ASTM E1926: ``(l0, k, q0, needed)``.

    ``l0`` the initial-slope length [m], ``k`` the moving-average length in
    samples (section 8: ``max(1, nint(0.25 / dx))``; floor(+0.5) is Fortran's
    NINT for positive values, Python's round() would take 2.5 to 2), ``q0``
    the initial-slope length in samples and ``needed`` the fewest points.
    """
    l0 = GOLDEN_CAR.initial_slope_length_m if initial_slope_length_m is None else initial_slope_length_m
    l0 = positive_float("initial_slope_length_m", l0, ProfileError)
    k = max(1, int(np.floor(GOLDEN_CAR.base_length_m / dx + 0.5)))
    q0 = _samples(l0, dx)
    return l0, k, q0, max(int(np.ceil(q0)), k) + 1


def _rectified_slope(
    elevation_m: Any, spacing_m: Any, *, start_index: int = 0, initial_slope_length_m: float | None = None
) -> np.ndarray:
    """``RS_i`` [m/m] for each step of the Golden Car, after validation."""
    dx = _as_spacing(spacing_m)
    y_all = _as_elevation(elevation_m)
    if isinstance(start_index, bool) or not isinstance(start_index, (int, np.integer)):
        raise ProfileError(f"start_index must be an integer, {start_index!r} was given")
    if not 0 <= start_index < y_all.size:
        raise ProfileError(f"start_index must be in [0, {y_all.size}), {start_index!r} was given")
    y = y_all[start_index:]

    l0, k, q0, needed = _startup(dx, initial_slope_length_m)
    if y.size < needed:
        raise ProfileError(
            f"elevation_m must hold at least {needed} points from start_index={start_index} "
            f"(the {l0:g} m initial slope at spacing_m={dx:g}), {y.size} were given"
        )

    # Initial slope over the first l0 metres; linear interpolation when l0 is
    # not on the grid (ASTM's 11 m is on it for 0.25 m, 0.1 m, 0.05 m ...).
    i0 = int(np.floor(q0))
    frac = q0 - i0
    y_l0 = y[i0] if frac == 0.0 else (1.0 - frac) * y[i0] + frac * y[i0 + 1]
    slope0 = (y_l0 - y[0]) / l0
    z0 = np.array([slope0, 0.0, slope0, 0.0])

    u = (y[k:] - y[:-k]) / (k * dx)  # slope of the 250 mm moving average
    _, _, lam, g, w, t = _discrete_modes(dx / GOLDEN_CAR.speed_mps)
    state = t @ z0  # modal initial state, one value per kept mode
    rs = np.empty(u.size)
    for lo in range(0, u.size, _CHUNK_STEPS):
        uc = u[lo : lo + _CHUNK_STEPS]
        out = np.zeros(uc.size)
        _modal_chunk(np.ascontiguousarray(uc), lam, g, w, state, out)
        rs[lo : lo + uc.size] = np.abs(out)
    return rs


def iri_m_per_km(elevation_m: Any, spacing_m: float, *, initial_slope_length_m: float | None = None) -> float:
    """IRI of a whole, uniformly sampled profile (ASTM E1926).

    ``IRI = 1000 / (n - k) * sum_i |Z_{i,1} - Z_{i,3}|`` over the ``n - k``
    steps of the Golden Car (eq. A-9 in [1]_; [2]_ section 8), see the
    module docstring for ``Z``, ``k`` and the initial state.

    Parameters
    ----------
    elevation_m : array-like, shape (n,)
        Profile elevation at uniform spacing; any grade is fine (the IRI
        ignores a constant slope). [m]
    spacing_m : float
        Sample spacing. [m]
    initial_slope_length_m : float, optional
        Length of the initial slope; default ``GOLDEN_CAR`` 's 11 m. [m]

    Returns
    -------
    float
        International Roughness Index. [m/km]

    Raises
    ------
    ProfileError
        Non-positive spacing, non-finite elevations, or a profile shorter
        than the initial slope length.

    References
    ----------
    .. [1] Sayers, Gillespie, Paterson, World Bank Technical Paper 46, 1986.
    .. [2] ASTM E1926-08 (2015).

    Examples
    --------
    >>> x = np.arange(0, 40.001, 0.25)
    >>> bump_m = np.interp(x, [0, 1, 3, 5, 40], [0, 0, 0.02, 0, 0])
    >>> round(iri_m_per_km(bump_m[:121], 0.25), 5)  # WTP-46 p. 42, 30 m
    2.04955
    """
    rs = _rectified_slope(elevation_m, spacing_m, initial_slope_length_m=initial_slope_length_m)
    return float(1000.0 * rs.mean())


def _writable(a: np.ndarray, dtype, name: str) -> np.ndarray:
    """``a`` itself (a kernel writes into it): C-contiguous of ``dtype``, else TypeError."""
    if not (isinstance(a, np.ndarray) and a.dtype == dtype and a.flags.c_contiguous):
        raise TypeError(f"{name} must be a C-contiguous {np.dtype(dtype).name} array")
    return a


def _modal_chunk(u, lam, g, w, state, out):
    """``out += 2 Re(w_j m_j)`` over the modes of one chunk, ``m_j[i] = lam_j m_j[i-1] + g_j u[i]``
    from ``m_j[-1] = state[j]``; ``state`` updated to each mode's last ``m_j`` (the next chunk's start).

    What ``scipy.signal.lfilter([g], [1, -lam], u, zi=[lam * s])`` computes on a real ``u``, in its
    order: the initial ``z = lam s``, then per sample ``y = z + g u`` and ``z = lam y`` (complex,
    per component), the modes accumulated one after the other as ``out += 2 Re(w y)``
    (``tests/estimator/test_dsp.py`` compares it with lfilter). C (estimator/_c/filters.c); ``u`` and ``out``
    float64, ``lam``, ``g``, ``w`` and ``state`` complex128.
    """
    u = np.ascontiguousarray(u, dtype=np.float64)
    lam, g, w = (np.ascontiguousarray(a, dtype=np.complex128) for a in (lam, g, w))
    _c_filters.modal_chunk(u, lam, g, w, _writable(state, np.complex128, "state"),
                           _writable(out, np.float64, "out"), u.shape[0], lam.shape[0])


def _modal_rs(u, lam, g, w, state, rs):
    """``RS`` of each row: the modal recursions of ``_rectified_slope`` with lfilter's arithmetic.

    ``scipy.signal.lfilter([g], [1, -lam], u, zi=[lam * s])`` on a real
    ``u`` computes ``y = z + g u`` and then ``z = lam y`` (complex); this is
    written out per component in the same order, and the output summed
    over the modes in their order, ``(0 + 2 Re(w0 y0)) + 2 Re(w1 y1)``. The
    recursion is latency-bound, so two rows and both modes of the Golden
    Car run in one loop (four independent chains). C (estimator/_c/filters.c):
    ``u``, ``rs`` float64 (rows, steps), ``state`` complex128 (rows, modes).
    """
    u = np.ascontiguousarray(u, dtype=np.float64)
    lam, g, w = (np.ascontiguousarray(a, dtype=np.complex128) for a in (lam, g, w))
    state = np.ascontiguousarray(state, dtype=np.complex128)
    if u.ndim != 2 or rs.shape != u.shape or state.shape != (u.shape[0], lam.shape[0]):
        raise ValueError(f"u and rs must be (rows, steps) and state (rows, modes): {u.shape}, {rs.shape}, "
                         f"{state.shape} were given")
    _c_filters.modal_rs(u, lam, g, w, state, _writable(rs, np.float64, "rs"), u.shape[0], u.shape[1],
                        lam.shape[0])


def iri_m_per_km_batch(elevations_m: Any, spacing_m: float, *,
                       initial_slope_length_m: float | None = None) -> np.ndarray:
    """:func:`iri_m_per_km` of several equal-length profiles (one per row) at once. [m/km]

    The same steps and arithmetic as :func:`iri_m_per_km` (initial slope,
    250 mm slope, the Golden Car's two modal recursions as ``lfilter`` runs
    them), compiled over all rows: equal to it to rounding
    (``tests/estimator/test_c_filters.py``). Why: the pipeline takes the IRI of every
    100 m window, and one ``iri_m_per_km`` call per window costs many times
    a row of a batch.

    Raises
    ------
    ProfileError
        As :func:`iri_m_per_km`, for the rows' common length or any non-finite value.
    """
    dx = _as_spacing(spacing_m)
    try:
        y = np.asarray(elevations_m, dtype=float)
    except (TypeError, ValueError):
        raise ProfileError("elevations_m must be an array of numbers") from None
    if y.ndim != 2:
        raise ProfileError(f"elevations_m must be 2-D (one profile per row), shape {y.shape} was given")
    if y.shape[0] == 0:
        return np.empty(0)
    if not np.all(np.isfinite(y)):
        bad = np.argwhere(~np.isfinite(y))[0]
        raise ProfileError(f"elevation_m must be finite, elevations_m[{bad[0]}, {bad[1]}] = "
                           f"{float(y[bad[0], bad[1]])!r}; fill or cut gaps before computing IRI")
    l0, k, q0, needed = _startup(dx, initial_slope_length_m)
    if y.shape[1] < needed:
        raise ProfileError(
            f"elevation_m must hold at least {needed} points from start_index=0 "
            f"(the {l0:g} m initial slope at spacing_m={dx:g}), {y.shape[1]} were given"
        )
    i0 = int(np.floor(q0))
    frac = q0 - i0
    y_l0 = y[:, i0] if frac == 0.0 else (1.0 - frac) * y[:, i0] + frac * y[:, i0 + 1]
    slope0 = (y_l0 - y[:, 0]) / l0
    z0 = np.zeros((y.shape[0], 4))
    z0[:, 0] = slope0
    z0[:, 2] = slope0
    _, _, lam, g, w, t = _discrete_modes(dx / GOLDEN_CAR.speed_mps)
    state = np.ascontiguousarray(z0 @ t.T)  # row i: t @ z0[i]
    u = (y[:, k:] - y[:, :-k]) / (k * dx)  # slope of the 250 mm moving average (vectorised division)
    rs = np.empty(u.shape)
    _modal_rs(u, np.ascontiguousarray(lam), np.ascontiguousarray(g), np.ascontiguousarray(w), state, rs)
    return 1000.0 * rs.mean(axis=1)


def cumulative_iri_m_per_km(
    elevation_m: Any, spacing_m: float, *, initial_slope_length_m: float | None = None
) -> np.ndarray:
    """IRI from the start of the profile to each step (as tabulated in [1]_).

    ``IRI_j = 1000 / j * sum_{i <= j} RS_i``: element ``j - 1`` is the IRI
    over the first ``j * spacing_m`` metres. The car starts from the slope
    over the first 11 m of the *whole* profile, as in [1]_ p. 41.

    Parameters
    ----------
    elevation_m : array-like, shape (n,)
        Profile elevation at uniform spacing. [m]
    spacing_m : float
        Sample spacing. [m]
    initial_slope_length_m : float, optional
        Length of the initial slope; default 11 m. [m]

    Returns
    -------
    numpy.ndarray, shape (n - k,)
        Cumulative IRI; ``k = max(1, round(0.25 m / spacing_m))``. [m/km]

    Raises
    ------
    ProfileError
        As :func:`iri_m_per_km`.

    References
    ----------
    .. [1] Sayers, Gillespie, Paterson, World Bank Technical Paper 46, 1986,
       pp. 41-42.

    Examples
    --------
    >>> x = np.arange(0, 40.001, 0.25)
    >>> bump_m = np.interp(x, [0, 1, 3, 5, 40], [0, 0, 0.02, 0, 0])
    >>> round(float(cumulative_iri_m_per_km(bump_m, 0.25)[4]), 5)  # 1.25 m
    0.44424
    """
    rs = _rectified_slope(elevation_m, spacing_m, initial_slope_length_m=initial_slope_length_m)
    return 1000.0 * np.cumsum(rs) / np.arange(1, rs.size + 1)


def iri_intervals_m_per_km(
    elevation_m: Any,
    spacing_m: float,
    interval_m: float,
    start_index: int = 0,
    *,
    initial_slope_length_m: float | None = None,
) -> np.ndarray:
    """IRI of consecutive intervals, the car running on across them.

    The car starts at ``start_index`` from the slope over the next
    ``initial_slope_length_m``, and is not reset between intervals
    (the state at the end of one is the start of the next, [2]_ section 8
    for a continuous run). Interval ``j`` covers
    ``[x_s + j L, x_s + (j + 1) L]`` with ``x_s = start_index * spacing_m``;
    only whole intervals are returned.

    Reproducing ``tests/data/michalsorel-iri`` (the Sayers method of [3]_):
    ``start_index=2`` (478.5 m) and ``initial_slope_length_m=80 / 3.6 * 0.5``
    (their initial slope over 0.5 s at 80 km/h, 11.11 m, by linear
    interpolation) reproduce the 27 values to their 4 printed decimals;
    ASTM's 11 m moves the first interval by 6e-4 m/km (beyond the rounding), the
    others by less than 1.2e-4; starting at 478 m (``start_index=0``) gives other
    intervals altogether.

    Parameters
    ----------
    elevation_m : array-like, shape (n,)
        Profile elevation at uniform spacing. [m]
    spacing_m : float
        Sample spacing. [m]
    interval_m : float
        Interval length, a whole number of samples (20 m or 100 m are
        usual). [m]
    start_index : int, default 0
        Index of the sample where the first interval (and the car) starts.
    initial_slope_length_m : float, optional
        Length of the initial slope; default 11 m. [m]

    Returns
    -------
    numpy.ndarray, shape (floor((n - start_index - k) / (interval_m / spacing_m)),)
        IRI of each interval. [m/km]

    Raises
    ------
    ProfileError
        As :func:`iri_m_per_km`; ``interval_m`` not a positive whole number
        of samples; ``start_index`` out of range; no whole interval.

    References
    ----------
    .. [2] ASTM E1926-08 (2015).
    .. [3] Sroubek, Sorel, Zak, Int. J. Pavement Res. Technol., 2021.

    Examples
    --------
    >>> x = np.arange(0, 40.001, 0.25)
    >>> bump_m = np.interp(x, [0, 1, 3, 5, 40], [0, 0, 0.02, 0, 0])
    >>> [round(float(v), 3) for v in iri_intervals_m_per_km(bump_m, 0.25, 10.0)]
    [5.087, 0.816, 0.246, 0.074]
    """
    dx = _as_spacing(spacing_m)
    try:
        length = float(interval_m)
    except (TypeError, ValueError):
        raise ProfileError(f"interval_m must be a number, {interval_m!r} was given") from None
    q = _samples(length, dx) if np.isfinite(length) and length > 0.0 else 0.0
    if q < 1.0 or q != round(q):
        raise ProfileError(
            f"interval_m must be a positive whole number of samples of spacing_m={dx:g}, "
            f"{interval_m!r} was given"
        )
    steps = int(q)
    rs = _rectified_slope(
        elevation_m, dx, start_index=start_index, initial_slope_length_m=initial_slope_length_m
    )
    count = rs.size // steps
    if count == 0:
        raise ProfileError(
            f"interval_m={interval_m!r} is longer than the {rs.size * dx:g} m profile after start_index={start_index}"
        )
    return 1000.0 * rs[: count * steps].reshape(count, steps).mean(axis=1)


def golden_car_slope_gain(n_cycles_per_m: Any) -> np.ndarray:
    """Gain from profile elevation to the Golden Car's slope output.

    The output is ``(z_s' - z_u')``, the quantity rectified and averaged by
    the IRI, including the 250 mm moving average::

        |H(n)| = 2 pi n |sinc(n b)| |H_qc(j 2 pi n v)|
        H_qc(s) = -k1 s^2 / (mu s^4 + (1 + mu) c s^3 + (k1 + (1 + mu) k2) s^2
                              + k1 c s + k1 k2)

    ``H_qc`` is the Golden Car's relative displacement ``z_s - z_u`` over
    the road elevation (from the state equations of [1]_ eq. A-1), ``v`` the
    80 km/h speed, ``b`` the 0.25 m base length, ``sinc(x) = sin(pi x)/(pi x)``
    the moving average's response and ``2 pi n`` the derivative along the road.

    Parameters
    ----------
    n_cycles_per_m : array-like
        Spatial frequency, non-negative. [cycles/m]

    Returns
    -------
    numpy.ndarray
        ``|H(n)|``, slope output per elevation amplitude. [1/m]

    Raises
    ------
    ValueError
        Negative or non-finite frequencies.

    References
    ----------
    .. [1] Sayers, Gillespie, Paterson, World Bank Technical Paper 46, 1986.

    Examples
    --------
    >>> round(float(golden_car_slope_gain(0.054)), 3)  # body resonance, ~1.2 Hz
    0.474
    """
    n = np.asarray(n_cycles_per_m, dtype=float)
    if not np.all(np.isfinite(n)) or np.any(n < 0.0):
        raise ValueError(f"n_cycles_per_m must be non-negative and finite, min {np.min(n)!r} was given")
    car = GOLDEN_CAR
    k1, k2, c, mu = car.k1_per_s2, car.k2_per_s2, car.c_per_s, car.mu
    s = 2j * np.pi * n * car.speed_mps
    den = mu * s**4 + (1 + mu) * c * s**3 + (k1 + (1 + mu) * k2) * s**2 + k1 * c * s + k1 * k2
    h_qc = -k1 * s**2 / den
    return 2.0 * np.pi * n * np.abs(np.sinc(n * car.base_length_m)) * np.abs(h_qc)


def iri_from_psd_m_per_km(n_cycles_per_m: Any, gd_m3: Any) -> float:
    """Expected IRI of a Gaussian road of given displacement PSD.

    For a stationary Gaussian profile the slope output is Gaussian with
    variance ``sigma^2 = int |H(n)|^2 Gd(n) dn`` (``H`` from
    :func:`golden_car_slope_gain`), and ``E|X| = sqrt(2/pi) sigma``, so::

        IRI = 1000 sqrt(2 / pi) sqrt(int |H(n)|^2 Gd(n) dn)    [m/km]

    The integral is the trapezoid rule on the given grid, which must cover
    the band where ``|H|^2 Gd`` matters (about 0.005-5 cycles/m for ISO 8608
    roads) finely enough (a log grid of a few hundred points does).

    Parameters
    ----------
    n_cycles_per_m : array-like, shape (m,)
        Spatial frequency, strictly increasing, non-negative. [cycles/m]
    gd_m3 : array-like, shape (m,)
        One-sided displacement PSD, ``int Gd dn`` = elevation variance. [m^3]

    Returns
    -------
    float
        Expected IRI. [m/km]

    Raises
    ------
    ValueError
        Arrays of different length or shorter than 2, a grid not strictly
        increasing, negative or non-finite values.

    Examples
    --------
    >>> n = np.geomspace(1e-3, 1e2, 4000)
    >>> round(iri_from_psd_m_per_km(n, 64e-6 * (n / 0.1) ** -2.0), 2)  # ISO 8608 class B
    4.35
    """
    n = np.asarray(n_cycles_per_m, dtype=float)
    gd = np.asarray(gd_m3, dtype=float)
    if n.ndim != 1 or n.shape != gd.shape or n.size < 2:
        raise ValueError(
            f"n_cycles_per_m and gd_m3 must be 1-D of equal length >= 2, shapes {n.shape} and {gd.shape} were given"
        )
    if not np.all(np.isfinite(n)) or n[0] < 0.0 or np.any(np.diff(n) <= 0.0):
        raise ValueError("n_cycles_per_m must be finite, non-negative and strictly increasing")
    if not np.all(np.isfinite(gd)) or np.any(gd < 0.0):
        raise ValueError(f"gd_m3 must be non-negative and finite, min {np.min(gd)!r} was given")
    variance = np.trapezoid(golden_car_slope_gain(n) ** 2 * gd, n)
    return float(1000.0 * np.sqrt(2.0 / np.pi) * np.sqrt(variance))
