"""Spatial displacement PSD of a road profile: Welch estimate, log grid, synthesis.

The road profile ``z(x)`` [m] on a uniform grid of spacing ``dx`` [m] has the
one-sided displacement PSD ``Gd(n)`` [m^3 = m^2 / (cycle/m)] at spatial
frequency ``n`` [cycles/m], normalised so that its integral is the variance::

    integral_0^inf Gd(n) dn = var(z)                                  (1)

(ISO 8608:2016, the "displacement power spectral density" [1]; the thesis'
``Gq``/``Gd`` [2], section 3.2).

* :func:`welch_displacement_psd` is the estimator of thesis section 3.2:
  Welch's averaged, modified periodogram [3] with a Hamming window and 50 %
  overlap, with ``scipy.signal.welch`` underneath and each segment's linear
  trend removed (:func:`welch_displacement_psd_batch`, the processing path's,
  is the same estimate on numpy alone: this module imports no scipy, see
  :mod:`estimator.dsp`). It also reports the equivalent degrees of freedom of each
  bin (Welch's formula for overlapped segments [3], [5]), which the
  unbiased fits of :mod:`estimator.iso8608` and the pooling use.
* :func:`to_log_grid` band-averages a PSD onto fixed log-spaced bins so
  that estimates from different drives (different speeds, segment lengths)
  can be pooled bin by bin, weighted by their degrees of freedom.
* :func:`synthesize_profile` makes a Gaussian random road with a given
  one-sided PSD by FFT synthesis with random complex Gaussian coefficients
  [4], for tests and the simulator.

References
----------
.. [1] ISO 8608:2016, "Mechanical vibration -- Road surface profiles --
   Reporting of measured data".
.. [2] Madhusudhana, "Road profile estimation and classification", Chalmers
   (MSc thesis, Chalmers University of Technology), section 3.2.
.. [3] P. D. Welch, "The use of fast Fourier transform for the estimation of
   power spectra: a method based on time averaging over short, modified
   periodograms", IEEE Trans. Audio Electroacoust. AU-15(2), 70-73, 1967.
.. [4] M. Shinozuka and C.-M. Jan, "Digital simulation of random processes
   and its applications", J. Sound Vib. 25(1), 111-128, 1972.
.. [5] D. B. Percival and A. T. Walden, "Spectral Analysis for Physical
   Applications", Cambridge University Press, 1993, section 6.17.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import _c_spectrum
from ._checks import positive_float
from .dsp import hamming

__all__ = [
    "SpectrumError",
    "SpatialPsd",
    "LogGridPsd",
    "WELCH_WINDOW",
    "WELCH_OVERLAP",
    "welch_displacement_psd",
    "welch_displacement_psd_batch",
    "welch_equivalent_dof",
    "log_grid_edges",
    "to_log_grid",
    "to_log_grid_batch",
    "synthesize_profile",
]

#: Window of the thesis' Welch estimate (section 3.2 of [2]): low side lobes.
WELCH_WINDOW = "hamming"


def _get_window(window: str, nperseg: int) -> np.ndarray:
    """``scipy.signal.get_window(window, nperseg)``: the Hamming window without importing scipy.signal."""
    if window == "hamming":
        return hamming(nperseg)
    from scipy import signal  # another window: only off the processing path

    return signal.get_window(window, nperseg)
#: Segment overlap of the thesis' Welch estimate (section 3.2 of [2]).
WELCH_OVERLAP = 0.5
#: Lowest bin index (``n = k / segment_length``) whose (prewhitened) Welch value
#: is within 4 % of the true PSD for ISO-like spectra (w = 1.5-3): below it the
#: Hamming main lobe (+-2 bins) spans a steep spectrum and the per-segment
#: linear detrend removes part of the longest waves. Measured by Monte Carlo
#: in ``tests/estimator/test_spectrum.py``.
MIN_RESOLVED_BIN = 3


class SpectrumError(ValueError):
    """A profile, spacing or grid from which no PSD can be estimated."""


@dataclass(frozen=True, eq=False)
class SpatialPsd:
    """One-sided spatial displacement PSD of a profile.

    Attributes
    ----------
    n_cycles_per_m : numpy.ndarray
        Spatial frequencies, ``k / segment_length_m`` from 0 to the Nyquist
        frequency ``1 / (2 spacing_m)``. [cycles/m]
    gd_m3 : numpy.ndarray
        One-sided displacement PSD; its integral over ``n`` is the variance
        of the (segment-detrended) profile. [m^3]
    n_segments : int
        Number of (overlapping) Welch segments averaged.
    dof : numpy.ndarray
        Equivalent degrees of freedom of each bin's estimate (Welch's formula
        [3]); the 0 and Nyquist bins have half of it. [-]
    spacing_m : float
        Sample spacing of the profile. [m]
    segment_length_m : float
        Length of one Welch segment, ``nperseg * spacing_m``. [m]
    overlap : float
        Overlap fraction of consecutive segments. [-]
    n_min_resolved_cycles_per_m : float
        Lowest frequency at which the estimate is trusted,
        ``MIN_RESOLVED_BIN / segment_length_m``. [cycles/m]
    window : str
        The Welch window (``scipy.signal.get_window`` name).
    """

    n_cycles_per_m: np.ndarray
    gd_m3: np.ndarray
    n_segments: int
    dof: np.ndarray
    spacing_m: float
    segment_length_m: float
    overlap: float
    n_min_resolved_cycles_per_m: float
    window: str = WELCH_WINDOW

    @property
    def nperseg(self) -> int:
        """Samples per Welch segment."""
        return int(round(self.segment_length_m / self.spacing_m))


@dataclass(frozen=True, eq=False)
class LogGridPsd:
    """A PSD band-averaged onto fixed log-spaced bins (see :func:`to_log_grid`).

    Attributes
    ----------
    edges_cycles_per_m : numpy.ndarray, shape (M + 1,)
        Bin edges. [cycles/m]
    n_cycles_per_m : numpy.ndarray, shape (M,)
        Geometric centres of the bins. [cycles/m]
    gd_m3 : numpy.ndarray, shape (M,)
        Mean of the PSD bins whose frequency falls in ``[lo, hi)``; NaN where
        none does. [m^3]
    n_bins : numpy.ndarray of int, shape (M,)
        Number of raw PSD bins averaged.
    dof : numpy.ndarray, shape (M,)
        Equivalent degrees of freedom of each averaged value, accounting for
        the correlation of neighbouring bins of the window; 0 where empty.
        Use it as the weight when pooling several estimates. [-]
    """

    edges_cycles_per_m: np.ndarray
    n_cycles_per_m: np.ndarray
    gd_m3: np.ndarray
    n_bins: np.ndarray
    dof: np.ndarray


def _positive_float(name: str, value: Any) -> float:
    return positive_float(name, value, SpectrumError)


def _finite_1d(name: str, values: Any) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise SpectrumError(f"{name} must be an array of numbers") from None
    if arr.ndim != 1:
        raise SpectrumError(f"{name} must be one-dimensional, shape {arr.shape} was given")
    bad = ~np.isfinite(arr)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise SpectrumError(f"{name} must be finite, {arr[i]} was given at index {i} "
                            f"({int(bad.sum())} non-finite values)")
    return arr


def welch_equivalent_dof(n_segments: int, nperseg: int, noverlap: int,
                         window: str = WELCH_WINDOW) -> float:
    """Equivalent degrees of freedom of a Welch estimate with overlapped segments.

    Welch's variance of the averaged periodogram of ``K`` segments shifted by
    ``D = nperseg - noverlap`` samples ([3], eq. for overlapped segments;
    [5] eq. 292b)::

        var / S^2 = (1 / K) [1 + 2 sum_{j=1}^{K-1} (K - j) / K rho(j)]
        rho(j)    = (sum_m w[m] w[m + j D])^2 / (sum_m w[m]^2)^2
        nu        = 2 / (var / S^2)

    which is exact for a Gaussian process whose spectrum is flat over the
    window's band, and holds away from ``n = 0`` and the Nyquist frequency.

    Parameters
    ----------
    n_segments : int
        Number of segments ``K``. [-]
    nperseg, noverlap : int
        Samples per segment and samples shared by consecutive segments. [-]
    window : str
        A ``scipy.signal.get_window`` name.

    Returns
    -------
    nu : float
        Equivalent degrees of freedom (2 for one segment). [-]

    Examples
    --------
    >>> print(f"{welch_equivalent_dof(9, 1000, 500):.1f}")  # Hamming, 50 % overlap
    16.4
    """
    if n_segments < 1:
        raise SpectrumError(f"n_segments must be at least 1, {n_segments} was given")
    w = _get_window(window, nperseg)
    step = nperseg - noverlap
    s2 = np.sum(w * w) ** 2
    ratio = 1.0
    for j in range(1, n_segments):
        lag = j * step
        if lag >= nperseg:
            break  # segments no longer overlap: uncorrelated
        rho = np.sum(w[:nperseg - lag] * w[lag:]) ** 2 / s2
        ratio += 2.0 * (n_segments - j) / n_segments * rho
    return 2.0 * n_segments / ratio


def welch_displacement_psd(elevation_m: Any, spacing_m: float, *, segment_length_m: float,
                           overlap: float = WELCH_OVERLAP, prewhiten: bool = True) -> SpatialPsd:
    """One-sided spatial displacement PSD of a profile by Welch's method.

    Welch's averaged modified periodogram [3] as chosen in thesis section 3.2
    [2]: segments of ``segment_length_m`` overlapping by ``overlap``, each
    detrended and Hamming-windowed, averaged, with density scaling so that
    eq. (1) holds::

        P(n_k) = 2 dx / (K sum w^2) sum_segments |sum_m w[m] y[m] e^{-2 pi i k m / N}|^2

    at ``n_k = k / (N dx)`` (the factor 2, one-sided, is not applied at
    ``n = 0`` and the Nyquist frequency), with ``y`` the profile itself
    (``prewhiten=False``) or, by default, its slope
    ``s[m] = (z[m] - z[m - 1]) / dx`` (``s[0] = s[1]``), recoloured exactly by the first
    difference's response ([5], section 6.5, "prewhitening")::

        Gd(n) = P_s(n) / |H(n)|^2,   |H(n)|^2 = (2 sin(pi n dx) / dx)^2      (2)

    Why prewhiten: road PSDs fall like ``n^-2`` or steeper (ISO 8608), over
    six decades across the ISO band. The Hamming window's far side lobes
    fall only as ``n^-2`` in power, so leakage from the long waves swamps the
    short ones of a steep road: measured here on synthetic ``w = 3`` roads
    (100 m segments), the plain estimate is 1.8 times the truth at 2.83
    cycles/m and 1.8 times at the second bin. The slope of an ISO road is
    nearly white (``n^0`` for ``w = 2``, ``n^-1`` for ``w = 3``), so its
    estimate leaks little; the same test gives 1.00 +- 0.02 from the fifth
    bin up and at most +4 % at the third for ``w`` = 1.5-3. Use ``prewhiten=False`` for a white-ish signal
    (e.g. sensor noise), whose low bins prewhitening would inflate instead.

    Why detrend linearly: most of a road segment's variance sits in waves
    longer than the segment; through the segment they look like an offset
    and a slope, which the window would smear over every bin. Each segment's
    straight line is removed: with ``prewhiten=True`` that is done as
    removing the segment's mean slope (``detrend='constant'`` on ``s``), with
    ``prewhiten=False`` as ``detrend='linear'`` on ``z``. It costs part of
    the lowest bin, which is why the result reports
    ``n_min_resolved_cycles_per_m``.

    Parameters
    ----------
    elevation_m : array-like, shape (N,)
        Road profile on a uniform distance grid. [m]
    spacing_m : float
        Grid spacing. [m]
    segment_length_m : float
        Length of one Welch segment; the frequency resolution is its inverse.
        Rounded to a whole number of samples. [m]
    overlap : float, default 0.5
        Overlap fraction of consecutive segments, in [0, 1). [-]
    prewhiten : bool, default True
        Estimate from the slope and recolour by eq. (2) (see above).

    Returns
    -------
    SpatialPsd
        ``gd_m3[0]`` is 0 when prewhitening (the mean is removed either way).

    References
    ----------
    See the module docstring: [2] section 3.2, [3], [5].

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> z = rng.normal(0.0, 0.01, 20000)   # white, variance 1e-4 m^2, dx = 0.05 m
    >>> psd = welch_displacement_psd(z, 0.05, segment_length_m=50.0, prewhiten=False)
    >>> print(f"{np.trapezoid(psd.gd_m3, psd.n_cycles_per_m):.2e}")
    9.90e-05
    """
    dx = _positive_float("spacing_m", spacing_m)
    seg = _positive_float("segment_length_m", segment_length_m)
    try:
        ov = float(overlap)
    except (TypeError, ValueError):
        raise SpectrumError(f"overlap must be a number, {overlap!r} was given") from None
    if not (0.0 <= ov < 1.0):
        raise SpectrumError(f"overlap must be in [0, 1), {overlap!r} was given")
    z = _finite_1d("elevation_m", elevation_m)
    nperseg = int(round(seg / dx))
    if nperseg < 8:
        raise SpectrumError(f"segment_length_m must span at least 8 samples of spacing_m={dx}, "
                            f"{seg} was given ({nperseg} samples)")
    if prewhiten and z.size >= 2:
        # N samples give N slopes, so the segment count is the plain estimate's: the
        # first slope repeats the second (a linear extrapolation of z by one sample).
        y = np.diff(z, prepend=2.0 * z[0] - z[1]) / dx
    else:
        y = z
    if y.size < nperseg:
        raise SpectrumError(f"elevation_m has {z.size} samples ({z.size * dx:g} m), too few for one "
                            f"segment of segment_length_m={seg:g} ({nperseg} samples)")
    noverlap = int(round(ov * nperseg))
    noverlap = min(noverlap, nperseg - 1)  # scipy needs at least one new sample per segment
    from scipy import signal  # here, not at import: the processing path runs the batch function

    n, p = signal.welch(y, fs=1.0 / dx, window=WELCH_WINDOW, nperseg=nperseg, noverlap=noverlap,
                        nfft=nperseg, detrend="constant" if prewhiten else "linear",
                        return_onesided=True, scaling="density", average="mean")
    if prewhiten:
        h2 = (2.0 * np.sin(np.pi * n[1:] * dx) / dx) ** 2  # > 0: 0 < n dx <= 1/2
        gd = np.concatenate(([0.0], p[1:] / h2))
    else:
        gd = p
    step = nperseg - noverlap
    n_segments = (y.size - noverlap) // step
    nu = welch_equivalent_dof(n_segments, nperseg, noverlap)
    dof = np.full(n.size, nu)
    dof[0] = nu / 2.0  # the 0 bin is real: one degree of freedom per segment
    if nperseg % 2 == 0:
        dof[-1] = nu / 2.0  # likewise the Nyquist bin
    seg_m = nperseg * dx
    return SpatialPsd(n_cycles_per_m=n, gd_m3=gd, n_segments=int(n_segments), dof=dof,
                      spacing_m=dx, segment_length_m=seg_m, overlap=noverlap / nperseg,
                      n_min_resolved_cycles_per_m=MIN_RESOLVED_BIN / seg_m)


def _slopes(z, dx, out):
    """``np.diff(z, axis=1, prepend=2 z[:, :1] - z[:, 1:2]) / dx``, the same operations (compiled)."""
    _c_spectrum.slopes(z, z.shape[0], z.shape[1], dx, out)


def _detrended_segments(y, win, step, out):
    """``out[r, j] = (seg - seg.mean()) * win`` for segment ``j`` of row ``r`` (numpy's mean, bit for bit)."""
    _c_spectrum.detrended_segments(y, y.shape[0], y.shape[1], win, win.shape[0], step, out.shape[1], out)


def _segment_power(x, factor, out):
    """``out[r] = sum_j |x[r, j]|^2 * factor`` (the segments summed in order; ``x`` complex128)."""
    x = np.ascontiguousarray(x, dtype=np.complex128)
    _c_spectrum.segment_power(x, x.shape[0], x.shape[1], x.shape[2], factor, out)


def _binned_sums(use, gd, cols, bin_of, sums, counts):
    """Per row, the used values of ``gd[:, cols]`` summed into their bins, in column order."""
    _c_spectrum.binned_sums(use, gd, gd.shape[0], gd.shape[1], cols, cols.shape[0], bin_of, sums.shape[1], sums,
                            counts)


@functools.lru_cache(maxsize=32)
def _welch_plan(n_samples: int, nperseg: int, noverlap: int, dx: float):
    """What a prewhitened Welch estimate of ``n_samples`` needs, made once per length.

    Returns ``(window, step, n_segments, n, factor, dof)``: ``factor`` folds the
    density scale ``1 / (fs sum w^2)``, the one-sided doubling, the mean over
    the segments and the first difference's ``1 / |H(n)|^2`` (0 at ``n = 0``).
    """
    win = _get_window(WELCH_WINDOW, nperseg)
    step = nperseg - noverlap
    k = (n_samples - noverlap) // step
    n = np.fft.rfftfreq(nperseg, dx)
    one = np.full(n.size, 2.0)
    one[0] = 1.0
    if nperseg % 2 == 0:
        one[-1] = 1.0
    h2 = np.ones(n.size)
    h2[1:] = (2.0 * np.sin(np.pi * n[1:] * dx) / dx) ** 2
    factor = one / (1.0 / dx * np.sum(win * win)) / h2 / k
    factor[0] = 0.0
    nu = welch_equivalent_dof(k, nperseg, noverlap)
    dof = np.full(n.size, nu)
    dof[0] = nu / 2.0
    if nperseg % 2 == 0:
        dof[-1] = nu / 2.0
    for a in (win, n, factor, dof):
        a.setflags(write=False)
    return win, step, k, n, factor, dof


def welch_displacement_psd_batch(elevations_m: Any, spacing_m: float, *, segment_length_m: float,
                                 overlap: float = WELCH_OVERLAP) -> SpatialPsd:
    """:func:`welch_displacement_psd` (prewhitened) of several equal-length profiles at once.

    ``elevations_m`` has one profile per row, shape ``(W, N)``. The result is
    one :class:`SpatialPsd` whose ``gd_m3`` has shape ``(W, len(n))``, row
    ``i`` being ``welch_displacement_psd(elevations_m[i], ...)``'s ``gd_m3`` to
    rounding (the same slope, segment means, Hamming window and density
    scale; one ``numpy.fft.rfft`` over every segment of every row, and the
    window, scale and degrees of freedom made once per length). Measured
    difference: below 1e-13 relative.

    Why: the pipeline estimates two PSDs of every 100 m window; one call per
    window rebuilds ``scipy.signal.welch``'s set-up, the window and the dof each
    time, where a batch makes them once and runs slope, detrend and power in C
    (``estimator._c_spectrum``) around one rfft. The rfft
    is numpy's, not ``scipy.fft``'s: the same pocketfft, equal to it bit for
    bit on these lengths (``tests/estimator/test_dsp.py``), without importing scipy.
    """
    dx = _positive_float("spacing_m", spacing_m)
    seg = _positive_float("segment_length_m", segment_length_m)
    ov = float(overlap)
    if not (0.0 <= ov < 1.0):
        raise SpectrumError(f"overlap must be in [0, 1), {overlap!r} was given")
    z = np.asarray(elevations_m, dtype=float)
    if z.ndim != 2:
        raise SpectrumError(f"elevations_m must be two-dimensional (one profile per row), shape {z.shape} was given")
    if not np.all(np.isfinite(z)):
        raise SpectrumError("elevations_m must be finite")
    nperseg = int(round(seg / dx))
    noverlap = min(int(round(ov * nperseg)), nperseg - 1)
    if nperseg < 8 or z.shape[1] < max(nperseg, 2):
        raise SpectrumError(f"segment_length_m={seg:g} needs 8 to {z.shape[1]} samples of spacing_m={dx:g}, "
                            f"{nperseg} were asked")
    win, step, k, n, factor, dof = _welch_plan(z.shape[1], nperseg, noverlap, dx)
    # np.diff, the segments' mean removal and windowing, then |rfft|^2 summed over the segments: the same
    # operations in C, without numpy's temporaries
    y = np.empty(z.shape)
    _slopes(np.ascontiguousarray(z), dx, y)
    segs = np.empty((z.shape[0], k, nperseg))
    _detrended_segments(y, win, step, segs)
    x = np.fft.rfft(segs, axis=2)
    p = np.empty((z.shape[0], n.size))
    _segment_power(x, factor, p)
    seg_m = nperseg * dx
    return SpatialPsd(n_cycles_per_m=n, gd_m3=p, n_segments=int(k), dof=dof, spacing_m=dx,
                      segment_length_m=seg_m, overlap=noverlap / nperseg,
                      n_min_resolved_cycles_per_m=MIN_RESOLVED_BIN / seg_m)


def log_grid_edges(n_min_cycles_per_m: float, n_max_cycles_per_m: float,
                   bins_per_octave: int = 3) -> np.ndarray:
    """Log-spaced bin edges from ``n_min`` to at least ``n_max``. [cycles/m]

    Edges are ``n_min * 2^(j / bins_per_octave)``; fixing ``n_min`` and
    ``bins_per_octave`` project-wide gives every drive the same grid.

    Examples
    --------
    >>> log_grid_edges(0.25, 1.0, 1)
    array([0.25, 0.5 , 1.  ])
    """
    lo = _positive_float("n_min_cycles_per_m", n_min_cycles_per_m)
    hi = _positive_float("n_max_cycles_per_m", n_max_cycles_per_m)
    if hi <= lo:
        raise SpectrumError(f"n_max_cycles_per_m must exceed n_min_cycles_per_m={lo:g}, {hi:g} was given")
    if int(bins_per_octave) != bins_per_octave or bins_per_octave < 1:
        raise SpectrumError(f"bins_per_octave must be a positive integer, {bins_per_octave!r} was given")
    m = int(np.ceil(np.log2(hi / lo) * bins_per_octave - 1e-9))
    return lo * 2.0 ** (np.arange(m + 1) / bins_per_octave)


def _neighbour_correlation(window: str, nperseg: int, max_lag: int) -> np.ndarray:
    """Correlation of two periodogram bins ``k`` apart, ``k = 0..max_lag``.

    For a Gaussian process with a locally flat spectrum the correlation of
    ``|X(f_j)|^2`` and ``|X(f_{j+k})|^2`` is ``|sum w^2 e^{-2 pi i k m/N}|^2 / (sum w^2)^2``
    ([5], section 6.6); for the Hamming window it is 0.39 at one bin, 0.02
    at two and negligible beyond.
    """
    w2 = _get_window(window, nperseg) ** 2
    spec = np.abs(np.fft.rfft(w2)) ** 2
    rho = spec[: max_lag + 1] / spec[0]
    return rho


def to_log_grid(psd: SpatialPsd, edges_cycles_per_m: Any) -> LogGridPsd:
    """Band-average a Welch PSD onto fixed log-spaced bins.

    Each output bin ``[lo, hi)`` takes the plain mean of the PSD bins whose
    frequency falls in it (an unbiased estimate of the band's mean PSD), and
    its equivalent degrees of freedom from the variance of a mean of ``m``
    correlated bins (relative variance ``2 / nu_j`` each)::

        var = (1 / m^2) sum_j sum_l sqrt(2 / nu_j) sqrt(2 / nu_l) rho(|j - l|)
        nu_bin = 2 / var

    i.e. for ``m`` bins of ``nu`` each, ``nu m^2 / sum_{j,l} rho(|j - l|)``
    (about ``0.55 nu m`` for the Hamming window), with ``rho`` the
    correlation of neighbouring bins of the window (see
    ``_neighbour_correlation``). Pool several drives' values of one bin by
    weighting them with ``dof``.

    Parameters
    ----------
    psd : SpatialPsd
    edges_cycles_per_m : array-like, shape (M + 1,)
        Strictly ascending positive bin edges, e.g. :func:`log_grid_edges`. [cycles/m]

    Returns
    -------
    LogGridPsd

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> psd = welch_displacement_psd(rng.normal(0, 0.01, 20000), 0.05, segment_length_m=50.0)
    >>> grid = to_log_grid(psd, log_grid_edges(0.5, 4.0, 1))
    >>> grid.n_bins.tolist()
    [25, 50, 100]
    """
    edges = _finite_1d("edges_cycles_per_m", edges_cycles_per_m)
    if edges.size < 2 or np.any(edges <= 0.0) or np.any(np.diff(edges) <= 0.0):
        raise SpectrumError(f"edges_cycles_per_m must be at least 2 positive, strictly ascending "
                            f"values, {edges.tolist()[:6]} was given")
    n, gd, dof = psd.n_cycles_per_m, psd.gd_m3, psd.dof
    idx = np.searchsorted(edges, n, side="right") - 1  # bin j holds edges[j] <= n < edges[j + 1]
    inside = (idx >= 0) & (idx < edges.size - 1)
    m_bins = edges.size - 1
    counts = np.bincount(idx[inside], minlength=m_bins)
    sums = np.bincount(idx[inside], weights=gd[inside], minlength=m_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
    # Degrees of freedom of a mean of m neighbouring, correlated bins.
    rho = _neighbour_correlation(psd.window, psd.nperseg, max_lag=4)
    out_dof = np.zeros(m_bins)
    for j in np.flatnonzero(counts):
        out_dof[j] = _mean_dof(dof[inside & (idx == j)], rho)
    centres = np.sqrt(edges[:-1] * edges[1:])
    return LogGridPsd(edges_cycles_per_m=edges, n_cycles_per_m=centres, gd_m3=mean,
                      n_bins=counts.astype(int), dof=out_dof)


def _mean_dof(nu: np.ndarray, rho: np.ndarray) -> float:
    """Degrees of freedom of the mean of ``len(nu)`` neighbouring, correlated bins (see :func:`to_log_grid`)."""
    m = nu.size
    lag = np.abs(np.subtract.outer(np.arange(m), np.arange(m)))
    r = np.where(lag < rho.size, rho[np.minimum(lag, rho.size - 1)], 0.0)
    # var(mean) = (1/m^2) sum_jl sqrt(v_j v_l) rho_jl with v_j = 2 / nu_j (relative variance)
    v = 2.0 / nu
    var = np.sum(np.sqrt(np.outer(v, v)) * r) / m**2
    return float(2.0 / var)


@functools.lru_cache(maxsize=256)
def _mean_dof_table(nu: float, m_max: int, window: str, nperseg: int) -> np.ndarray:
    """``[0, _mean_dof(m bins of nu each) for m = 1..m_max]`` (memoised: the same numbers as ``to_log_grid``)."""
    rho = _neighbour_correlation(window, nperseg, max_lag=4)
    table = np.array([0.0] + [_mean_dof(np.full(m, nu), rho) for m in range(1, m_max + 1)])
    table.setflags(write=False)
    return table


@functools.lru_cache(maxsize=16)
def _grid_layout(n_bytes: bytes, dof_bytes: bytes, edges_bytes: bytes, window: str, nperseg: int):
    """Which raw bins fall in an output bin (their columns, and each column's bin), and the dof of a mean
    per bin and count.

    ``table[j, m]`` is the dof of a mean of ``m`` of bin ``j``'s raw bins when
    they share one ``dof`` (NaN in a row whose raw bins do not: ``mixed``).
    """
    n, dof, edges = (np.frombuffer(b) for b in (n_bytes, dof_bytes, edges_bytes))
    m_bins = edges.size - 1
    idx = np.searchsorted(edges, n, side="right") - 1  # bin j holds edges[j] <= n < edges[j + 1]
    cols = np.flatnonzero((idx >= 0) & (idx < m_bins))
    bounds = np.searchsorted(idx[cols], np.arange(m_bins + 1))  # n ascending: each bin's columns are a run
    width = int(np.max(np.diff(bounds), initial=0))
    table = np.zeros((m_bins, width + 1))
    mixed = []
    for j in np.flatnonzero(np.diff(bounds)):
        cj = cols[bounds[j]:bounds[j + 1]]
        if np.all(dof[cj] == dof[cj[0]]):
            table[j, :cj.size + 1] = _mean_dof_table(float(dof[cj[0]]), int(cj.size), window, nperseg)
        else:
            table[j] = np.nan
            mixed.append((int(j), cj))
    bin_of = np.ascontiguousarray(idx[cols])  # the output bin of each column
    for a in (cols, table, bin_of):
        a.setflags(write=False)
    return cols, table, tuple(mixed), bin_of


def to_log_grid_batch(psd: SpatialPsd, use: Any, edges_cycles_per_m: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`to_log_grid` of several PSDs on one frequency grid, each restricted to its own bins.

    ``psd.gd_m3`` has shape ``(W, F)`` (e.g. from :func:`welch_displacement_psd_batch`)
    and ``use`` is a boolean ``(W, F)`` mask; row ``i`` gives what
    ``to_log_grid`` gives for the PSD made of ``psd``'s bins where ``use[i]``
    (frequencies, values and ``dof``). Returns ``(gd_m3, n_bins, dof)``, each
    ``(W, M)``: the means (each row's used values summed into their bins in
    column order, compiled: ``to_log_grid``'s sums, and a row's numbers do not
    depend on the other rows), the counts and the degrees of freedom. A bin whose raw bins share one ``dof``
    (all but the ones holding ``n = 0`` or the Nyquist bin) has a dof that
    depends only on the count: computed once per count by the same code
    (equal to the last bit); other bins are done one by one.
    """
    edges = _finite_1d("edges_cycles_per_m", edges_cycles_per_m)
    if edges.size < 2 or np.any(edges <= 0.0) or np.any(np.diff(edges) <= 0.0):
        raise SpectrumError(f"edges_cycles_per_m must be at least 2 positive, strictly ascending "
                            f"values, {edges.tolist()[:6]} was given")
    n = np.ascontiguousarray(psd.n_cycles_per_m, dtype=float)
    dof = np.ascontiguousarray(np.broadcast_to(psd.dof, n.shape), dtype=float)
    gd = np.atleast_2d(np.asarray(psd.gd_m3, dtype=float))
    use = np.broadcast_to(np.asarray(use, dtype=bool), gd.shape)
    cols, table, mixed, bin_of = _grid_layout(n.tobytes(), dof.tobytes(), edges.tobytes(), psd.window, psd.nperseg)
    m_bins = edges.size - 1
    # each row's sums in column order, as to_log_grid's bincount adds them: a row's result does not
    # depend on the other rows (a matrix product's blocking does, by an ulp: a run of chunks batched
    # together would not give the numbers of the chunks one by one)
    sums = np.zeros((gd.shape[0], m_bins))
    counts = np.zeros((gd.shape[0], m_bins), dtype=np.int64)
    _binned_sums(np.ascontiguousarray(use), np.ascontiguousarray(gd), cols, bin_of, sums, counts)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
    out_dof = table[np.arange(m_bins)[None, :], counts]
    if mixed:
        rho = _neighbour_correlation(psd.window, psd.nperseg, max_lag=4)
        for j, cj in mixed:
            for i in range(gd.shape[0]):
                out_dof[i, j] = _mean_dof(dof[cj[use[i, cj]]], rho) if counts[i, j] else 0.0
    return mean, counts, out_dof


def synthesize_profile(gd_func: Callable[[np.ndarray], Any], length_m: float, spacing_m: float,
                       rng: np.random.Generator | int | None = None) -> np.ndarray:
    """Gaussian random road profile with a given one-sided displacement PSD.

    FFT synthesis with random complex Gaussian coefficients (random amplitude
    and phase, [4]): on ``N = round(length_m / spacing_m)`` samples,
    ``n_k = k / (N dx)`` and ``dn = 1 / (N dx)``::

        z[m] = Re sum_{k=1}^{N/2-1} c_k e^{2 pi i k m / N},
        c_k = sqrt(Gd(n_k) dn) (a_k + i b_k),   a_k, b_k ~ N(0, 1)

    so each harmonic has variance ``Gd(n_k) dn`` and the total is eq. (1)'s
    Riemann sum. Because the amplitudes are random (not fixed at
    ``sqrt(2 Gd dn)`` with only a random phase) the periodogram of the result
    is exponentially distributed, as for a real Gaussian road. The profile is
    periodic with period ``length_m``; there is no energy at ``n = 0`` or at
    the Nyquist frequency.

    Parameters
    ----------
    gd_func : callable
        ``gd_func(n_cycles_per_m) -> Gd`` [m^3], vectorised over an array of
        positive spatial frequencies [cycles/m]; e.g.
        ``lambda n: iso8608.displacement_psd_m3(n, 256e-6)``.
    length_m : float
        Profile length. [m]
    spacing_m : float
        Sample spacing. [m]
    rng : numpy.random.Generator or int or None
        Random source (or seed).

    Returns
    -------
    elevation_m : numpy.ndarray, shape (N,)
        Profile at distances ``arange(N) * spacing_m``. [m]

    Examples
    --------
    >>> z = synthesize_profile(lambda n: np.full_like(n, 1e-6), 1000.0, 0.05, rng=0)
    >>> print(f"{z.var():.1e}")   # about 1e-6 m^3 * 10 cycles/m
    9.9e-06
    """
    length = _positive_float("length_m", length_m)
    dx = _positive_float("spacing_m", spacing_m)
    n_samples = int(round(length / dx))
    if n_samples < 4:
        raise SpectrumError(f"length_m={length:g} must span at least 4 samples of spacing_m={dx:g}")
    rng = np.random.default_rng(rng)
    dn = 1.0 / (n_samples * dx)
    k = np.arange(1, (n_samples - 1) // 2 + 1)  # strictly below Nyquist
    n = k * dn
    gd = np.asarray(gd_func(n), dtype=float)
    if gd.shape != n.shape:
        gd = np.broadcast_to(gd, n.shape)
    if not np.all(np.isfinite(gd)) or np.any(gd < 0.0):
        raise SpectrumError("gd_func must return finite, non-negative values for n > 0")
    coef = np.sqrt(gd * dn) * (rng.standard_normal(k.size) + 1j * rng.standard_normal(k.size))
    spec = np.zeros(n_samples // 2 + 1, dtype=complex)
    spec[k] = coef * (n_samples / 2.0)  # irfft(Y)[m] = (2/N) Re sum Y_k e^{...} for 0 < k < N/2
    return np.fft.irfft(spec, n=n_samples)
