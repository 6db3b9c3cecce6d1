"""ISO 8608 road classes: the class table, unbiased fits, octave bands, temporal view.

ISO 8608 [1] describes a road by its one-sided displacement PSD ``Gd(n)``
[m^3] at spatial frequency ``n`` [cycles/m] (thesis eq. 3.6 [2])::

    Gd(n) = Gd(n0) (n / n0)^-w,     n0 = 0.1 cycles/m                    (1)

with waviness ``w = 2`` for the classification: a road's class A-H is the
band of :data:`ISO8608_CLASSES` its ``Gd(n0)`` falls in (thesis Table 3.1,
``docs/method.md`` section 4). At a speed ``v`` [m/s] the road
excites the car at ``f = n v`` [Hz] with ``G(f) = Gd(n) / v`` [m^2/Hz]
(thesis eq. 3.7).

Fitting ``Gd(n0)`` to a Welch estimate
--------------------------------------
A Welch PSD bin ``P_k`` is, for a Gaussian road, about ``S_k chi2_nu / nu``
with ``nu`` its equivalent degrees of freedom ([3], [4]). A least-squares
line through ``ln P`` (the usual "fit on the log-log plot") is biased low,
because ``E[ln P_k] = ln S_k + psi(nu / 2) - ln(nu / 2)`` ([5]), about
``-1 / nu``: 6-16 % low for the ``nu`` of a few hundred metres of road
(method.md section 4; reproduced in ``tests/estimator/test_iso8608.py``). The fits
here are unbiased:

* :func:`fit_gd_n0` (``w`` fixed, 2 by default) is the Whittle / gamma
  maximum-likelihood estimate [6]. With ``P_k ~ S_k Gamma(nu_k / 2) / (nu_k / 2)``
  and ``S_k = G0 (n_k / n0)^-w`` the log-likelihood is
  ``-sum_k (nu_k / 2) (ln S_k + P_k / S_k)``, maximised by::

      G0 = sum_k nu_k P_k (n_k / n0)^w / sum_k nu_k                       (2)

  a weighted mean of unbiased values, hence unbiased whatever the
  distribution of ``P_k``, and with no logarithm of noisy data.
* :func:`fit_free_waviness` maximises the same likelihood over ``(G0, w)``:
  eq. (2) gives ``G0(w)``, and the profile log-likelihood
  ``-(sum nu) ln G0(w) + w sum nu_k ln(n_k / n0)`` is concave in ``w``
  (a log-sum-exp minus a linear term), so its single root is found by
  bracketing.
* :func:`fit_log_least_squares` is the plain log fit, kept to show its bias
  and, given ``dof``, corrected exactly by ``ln(nu / 2) - psi(nu / 2)`` per
  bin (the Bartlett-Kendall correction [5]).

References
----------
.. [1] ISO 8608:2016, "Mechanical vibration -- Road surface profiles --
   Reporting of measured data".
.. [2] Madhusudhana, "Road profile estimation and classification", Chalmers
   (MSc thesis, Chalmers University of Technology), section 3.2 (eq. 3.6, 3.7,
   Table 3.1, figure 3.10).
.. [3] P. D. Welch, "The use of fast Fourier transform for the estimation of
   power spectra: a method based on time averaging over short, modified
   periodograms", IEEE Trans. Audio Electroacoust. AU-15(2), 70-73, 1967.
.. [4] D. B. Percival and A. T. Walden, "Spectral Analysis for Physical
   Applications", Cambridge University Press, 1993, section 6.17.
.. [5] M. S. Bartlett and D. G. Kendall, "The statistical analysis of
   variance-heterogeneity and the logarithmic transformation",
   J. R. Stat. Soc. Suppl. 8(1), 128-138, 1946.
.. [6] P. Whittle, "Estimation and information in stationary time series",
   Ark. Mat. 2, 423-434, 1953.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, overload

import numpy as np

from .dsp import brentq

# scipy.special is imported where used (digamma): the service imports this module on its start path for
# the constants and iso_class, which need numpy only. The free-waviness root is estimator.dsp.brentq
# (scipy.optimize.brentq's iteration, bit for bit, without scipy's import on the CLI's path).

__all__ = [
    "Iso8608Error",
    "RoadClass",
    "ISO8608_CLASSES",
    "N0_CYCLES_PER_M",
    "ISO8608_WAVINESS",
    "ISO8608_BAND_CYCLES_PER_M",
    "OCTAVE_CENTRES_CYCLES_PER_M",
    "displacement_psd_m3",
    "iso_class",
    "class_index",
    "class_mean_gd_n0_m3",
    "GdFit",
    "fit_gd_n0",
    "fit_free_waviness",
    "fit_log_least_squares",
    "OctaveBand",
    "octave_bands",
    "octave_class_table",
    "temporal_psd",
]


class Iso8608Error(ValueError):
    """Input from which no ISO 8608 class or fit can be made."""


#: Reference spatial frequency ``n0`` of eq. (1) (ISO 8608 [1]; thesis eq. 3.6). [cycles/m]
N0_CYCLES_PER_M = 0.1
#: Waviness ``w`` with which ISO 8608 classes roads [1]. [-]
ISO8608_WAVINESS = 2.0
#: Spatial-frequency band of ISO 8608's classification [1] (method.md section 3):
#: the octaves centred on 1/64 ... 2 cycles/m, ``[1/64/sqrt 2, 2 sqrt 2]``. [cycles/m]
ISO8608_BAND_CYCLES_PER_M = (0.011, 2.83)
#: Octave-band centres of thesis figure 3.10 [2] (method.md section 4):
#: 1/128, 1/64, ..., 2, 4. [cycles/m]
OCTAVE_CENTRES_CYCLES_PER_M = tuple(2.0**k for k in range(-7, 3))


@dataclass(frozen=True)
class RoadClass:
    """One ISO 8608 road class: limits and geometric mean of ``Gd(n0)``. [m^3]

    A road is in the class when ``lower_gd_n0_m3 <= Gd(n0) < upper_gd_n0_m3``.
    """

    letter: str
    lower_gd_n0_m3: float
    mean_gd_n0_m3: float
    upper_gd_n0_m3: float


#: The ISO 8608 classes A-H by ``Gd(n0)`` [m^3]: ISO 8608 [1], as tabulated in
#: method.md section 4 (in 1e-6 m^3) and, for A-F means, thesis Table 3.1 [2].
#: Each class spans a factor 4, the mean is the geometric mean of its limits.
#: A has no lower and H no upper limit ("-" in the table): stored as 0 and inf.
ISO8608_CLASSES: tuple[RoadClass, ...] = (
    RoadClass("A", 0.0, 16e-6, 32e-6),
    RoadClass("B", 32e-6, 64e-6, 128e-6),
    RoadClass("C", 128e-6, 256e-6, 512e-6),
    RoadClass("D", 512e-6, 1024e-6, 2048e-6),
    RoadClass("E", 2048e-6, 4096e-6, 8192e-6),
    RoadClass("F", 8192e-6, 16384e-6, 32768e-6),
    RoadClass("G", 32768e-6, 65536e-6, 131072e-6),
    RoadClass("H", 131072e-6, 262144e-6, np.inf),
)

_LETTERS = np.array([c.letter for c in ISO8608_CLASSES])
_UPPER = np.array([c.upper_gd_n0_m3 for c in ISO8608_CLASSES[:-1]])  # boundaries A|B ... G|H


def _as_float_array(name: str, values: Any) -> np.ndarray:
    try:
        return np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise Iso8608Error(f"{name} must be numbers, {values!r} was given") from None


def _first_bad(name: str, arr: np.ndarray, bad: np.ndarray, need: str) -> Iso8608Error:
    flat = np.flatnonzero(np.ravel(bad))
    i = int(flat[0])
    return Iso8608Error(f"{name} must be {need}, {np.ravel(arr)[i]} was given at index {i} "
                        f"({flat.size} such values)")


def displacement_psd_m3(n_cycles_per_m: Any, gd_n0_m3: Any, waviness: Any = ISO8608_WAVINESS) -> np.ndarray:
    """ISO 8608 displacement PSD ``Gd(n) = Gd(n0) (n / n0)^-w`` (eq. 1; thesis eq. 3.6). [m^3]

    Parameters
    ----------
    n_cycles_per_m : array-like
        Spatial frequency, positive. [cycles/m]
    gd_n0_m3 : array-like
        ``Gd(n0)`` at ``n0 = 0.1 cycles/m``. [m^3]
    waviness : array-like, default 2
        Exponent ``w``. [-]

    Examples
    --------
    >>> print(f"{displacement_psd_m3(0.25, 512e-6):.4e}")  # class C upper limit at 0.25 cycles/m
    8.1920e-05
    """
    n = _as_float_array("n_cycles_per_m", n_cycles_per_m)
    bad = ~(np.isfinite(n) & (n > 0.0))
    if np.any(bad):
        raise _first_bad("n_cycles_per_m", n, bad, "positive and finite")
    return np.asarray(gd_n0_m3, dtype=float) * (n / N0_CYCLES_PER_M) ** (-np.asarray(waviness, dtype=float))


@overload
def iso_class(gd_n0_m3: float) -> str: ...
@overload
def iso_class(gd_n0_m3: Any) -> str | np.ndarray: ...
def iso_class(gd_n0_m3: Any) -> str | np.ndarray:
    """ISO 8608 class letter of ``Gd(n0)``, vectorised.

    Class ``X`` holds ``lower <= Gd(n0) < upper`` of :data:`ISO8608_CLASSES`
    (a value on a boundary goes to the rougher class); below 32e-6 m^3 is A,
    from 131072e-6 m^3 up is H.

    Parameters
    ----------
    gd_n0_m3 : float or array-like
        ``Gd(n0)``, positive. [m^3]

    Returns
    -------
    str for a scalar, else a numpy array of one-letter strings of the same shape.

    Examples
    --------
    >>> iso_class(300e-6), iso_class(128e-6), iso_class([1e-9, 1.0]).tolist()
    ('C', 'C', ['A', 'H'])
    """
    g = _as_float_array("gd_n0_m3", gd_n0_m3)
    bad = ~(np.isfinite(g) & (g > 0.0))
    if np.any(bad):
        raise _first_bad("gd_n0_m3", g, bad, "positive and finite")
    letters = _LETTERS[np.searchsorted(_UPPER, g, side="right")]
    return str(letters) if letters.ndim == 0 else letters


def class_index(letter: str) -> int:
    """Position of a class letter, ``'A' -> 0`` ... ``'H' -> 7`` (case-insensitive).

    Examples
    --------
    >>> class_index("C"), class_index("h")
    (2, 7)
    """
    key = letter.upper() if isinstance(letter, str) else letter
    hits = np.flatnonzero(_LETTERS == key) if isinstance(key, str) else []
    if len(hits) != 1:
        raise Iso8608Error(f"letter must be one of A-H, {letter!r} was given")
    return int(hits[0])


def class_mean_gd_n0_m3(letter: str) -> float:
    """Geometric-mean ``Gd(n0)`` of a class (:data:`ISO8608_CLASSES`). [m^3]

    Examples
    --------
    >>> class_mean_gd_n0_m3("C")
    0.000256
    """
    return ISO8608_CLASSES[class_index(letter)].mean_gd_n0_m3


@dataclass(frozen=True)
class GdFit:
    """Result of an ISO 8608 fit of eq. (1) to a PSD.

    Attributes
    ----------
    gd_n0_m3 : float
        Fitted ``Gd(n0)``. [m^3]
    waviness : float
        ``w``: fixed (2) or fitted. [-]
    n_min_cycles_per_m, n_max_cycles_per_m : float
        Lowest and highest frequency of the bins used. [cycles/m]
    iso_class : str
        Class of ``gd_n0_m3`` (:func:`iso_class`).
    n_bins : int
        Number of PSD bins used.
    method : str
        ``"whittle"``, ``"log_ls"`` (biased) or ``"log_ls_corrected"``.
    """

    gd_n0_m3: float
    waviness: float
    n_min_cycles_per_m: float
    n_max_cycles_per_m: float
    iso_class: str
    n_bins: int
    method: str


def _band_bins(n_cycles_per_m: Any, gd_m3: Any, dof: Any, band: Any, *,
               allow_zero: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate a PSD and return ``(n, gd, dof)`` of the bins with ``lo <= n <= hi``, ``n > 0``."""
    n = _as_float_array("n_cycles_per_m", n_cycles_per_m)
    gd = _as_float_array("gd_m3", gd_m3)
    if n.ndim != 1 or gd.shape != n.shape:
        raise Iso8608Error(f"n_cycles_per_m and gd_m3 must be 1-D of equal length, shapes "
                           f"{n.shape} and {gd.shape} were given")
    if n.size == 0:
        raise Iso8608Error("n_cycles_per_m is empty")
    for name, arr in (("n_cycles_per_m", n), ("gd_m3", gd)):
        bad = ~np.isfinite(arr) | (arr < 0.0)
        if np.any(bad):
            raise _first_bad(name, arr, bad, "finite and non-negative (drop empty bins first)")
    try:
        lo, hi = (float(b) for b in band)
    except (TypeError, ValueError):
        raise Iso8608Error(f"band must be (n_min, n_max) in cycles/m, {band!r} was given") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 < lo < hi):
        raise Iso8608Error(f"band must satisfy 0 < n_min < n_max, {band!r} was given")
    if dof is None:
        nu = np.ones_like(n)  # equal weights: every bin the same degrees of freedom
    else:
        nu = np.broadcast_to(_as_float_array("dof", dof), n.shape).astype(float)
        bad = ~(np.isfinite(nu) & (nu > 0.0))
        if np.any(bad):
            raise _first_bad("dof", nu, bad, "positive and finite")
    sel = (n >= lo) & (n <= hi) & (n > 0.0)
    if not np.any(sel):
        raise Iso8608Error(f"band=({lo:g}, {hi:g}) cycles/m holds no PSD bins (n_cycles_per_m spans "
                           f"{n.min():g} to {n.max():g})")
    g = gd[sel]
    if not allow_zero and np.any(g <= 0.0):
        raise Iso8608Error("gd_m3 must be positive in the band for a log fit, a zero was given")
    if not np.any(g > 0.0):
        raise Iso8608Error(f"gd_m3 is zero over the whole band=({lo:g}, {hi:g})")
    return n[sel], g, nu[sel]


def _result(g0: float, w: float, n: np.ndarray, method: str) -> GdFit:
    return GdFit(gd_n0_m3=float(g0), waviness=float(w), n_min_cycles_per_m=float(n.min()),
                 n_max_cycles_per_m=float(n.max()), iso_class=iso_class(g0), n_bins=int(n.size),
                 method=method)


def fit_gd_n0(n_cycles_per_m: Any, gd_m3: Any, *, dof: Any = None,
              band: tuple[float, float] = ISO8608_BAND_CYCLES_PER_M,
              waviness: float = ISO8608_WAVINESS) -> GdFit:
    """Unbiased ``Gd(n0)`` for a fixed waviness: the Whittle / gamma MLE, eq. (2).

    ``G0 = sum nu_k P_k (n_k / n0)^w / sum nu_k`` over the bins in ``band``:
    each term is an unbiased estimate of ``G0`` when the road follows eq. (1)
    and the PSD estimate is unbiased, so the fit is too (no log-fit bias;
    see the module docstring). With ``dof=None`` all bins weigh the same,
    which is the MLE for a Welch PSD (one ``nu`` for all bins).

    Parameters
    ----------
    n_cycles_per_m : array-like, shape (K,)
        Spatial frequencies of the PSD bins. [cycles/m]
    gd_m3 : array-like, shape (K,)
        One-sided displacement PSD, e.g. ``SpatialPsd.gd_m3``. [m^3]
    dof : float or array-like, optional
        Equivalent degrees of freedom per bin (the weights ``nu_k``), e.g.
        ``SpatialPsd.dof`` or ``LogGridPsd.dof``. [-]
    band : (float, float), default ISO 8608's (0.011, 2.83)
        Bins with ``n_min <= n <= n_max`` are used; pass the band the car
        saw at its speed, intersected with the resolved one. [cycles/m]
    waviness : float, default 2
        ``w`` of eq. (1). [-]

    Returns
    -------
    GdFit

    Examples
    --------
    >>> n = np.linspace(0.02, 2.0, 100)
    >>> fit = fit_gd_n0(n, displacement_psd_m3(n, 300e-6))
    >>> print(f"{fit.gd_n0_m3:.1e} {fit.iso_class}")
    3.0e-04 C
    """
    w = float(waviness)
    if not np.isfinite(w):
        raise Iso8608Error(f"waviness must be finite, {waviness!r} was given")
    n, p, nu = _band_bins(n_cycles_per_m, gd_m3, dof, band)
    g0 = np.sum(nu * p * (n / N0_CYCLES_PER_M) ** w) / np.sum(nu)
    return _result(g0, w, n, "whittle")


def _two_distinct(n: np.ndarray) -> bool:
    """At least two distinct values in ``n`` (``np.unique(n).size >= 2`` for finite values, without
    np.unique, which imports numpy.ma on first use)."""
    return bool(n.size) and bool(np.any(n != n[0]))


def fit_free_waviness(n_cycles_per_m: Any, gd_m3: Any, *, dof: Any = None,
                      band: tuple[float, float] = ISO8608_BAND_CYCLES_PER_M,
                      waviness_bounds: tuple[float, float] = (0.0, 6.0)) -> GdFit:
    """Unbiased ``Gd(n0)`` and waviness ``w`` together: the Whittle MLE over ``(G0, w)``.

    For each ``w`` eq. (2) gives ``G0(w)``; the ``w`` maximising the profile
    likelihood solves (with ``x_k = ln(n_k / n0)``)::

        sum nu_k P_k x_k e^{w x_k} / sum nu_k P_k e^{w x_k} = sum nu_k x_k / sum nu_k

    whose left side rises monotonically with ``w``, so one bracketed root
    (Brent) is the answer. Measured on 200 synthetic 1 km roads per case
    (``tests/estimator/test_iso8608.py``, ``w`` = 2, 2.5, 3): ``Gd(n0)`` within +1 %
    (SE 0.4 %; the small-sample excess of extrapolating from the bins'
    centre near 1 cycle/m down to ``n0``), ``w`` within 0.003. ``Gd(n0)``
    is far noisier than with ``w`` fixed (6 % vs 2 % per km road) for the
    same reason.

    Parameters
    ----------
    n_cycles_per_m, gd_m3, dof, band
        As for :func:`fit_gd_n0`; at least two distinct frequencies are needed.
    waviness_bounds : (float, float), default (0, 6)
        Search interval for ``w``; ISO 8608 roads have ``w`` near 2 and
        measured roads roughly 1.5-3.5, so a root outside (0, 6) means the
        spectrum is not a power law (e.g. sensor noise) and raises. [-]

    Returns
    -------
    GdFit

    Examples
    --------
    >>> n = np.linspace(0.02, 2.0, 100)
    >>> fit = fit_free_waviness(n, displacement_psd_m3(n, 300e-6, 2.7))
    >>> print(f"{fit.gd_n0_m3:.1e} {fit.waviness:.2f}")
    3.0e-04 2.70
    """
    n, p, nu = _band_bins(n_cycles_per_m, gd_m3, dof, band)
    if not _two_distinct(n):
        raise Iso8608Error(f"band={tuple(band)} holds {min(n.size, 1)} distinct frequency; "
                           "a free-waviness fit needs at least 2")
    x = np.log(n / N0_CYCLES_PER_M)
    x_mean = np.sum(nu * x) / np.sum(nu)
    xc = x - x_mean  # centring keeps exp() in range and does not move the root

    def score(w: float) -> float:
        e = nu * p * np.exp(w * xc)
        return float(np.sum(e * xc) / np.sum(e))

    w_lo, w_hi = (float(b) for b in waviness_bounds)
    s_lo, s_hi = score(w_lo), score(w_hi)
    if not (s_lo < 0.0 < s_hi):
        raise Iso8608Error(f"the fitted waviness lies outside waviness_bounds={tuple(waviness_bounds)} "
                           f"(score {s_lo:.3g} at {w_lo:g}, {s_hi:.3g} at {w_hi:g}); the PSD in band "
                           f"{tuple(band)} is not a road-like power law")
    w = brentq(score, w_lo, w_hi, xtol=1e-10)
    g0 = np.sum(nu * p * (n / N0_CYCLES_PER_M) ** w) / np.sum(nu)
    return _result(g0, w, n, "whittle")


def fit_log_least_squares(n_cycles_per_m: Any, gd_m3: Any, *, dof: Any = None,
                          band: tuple[float, float] = ISO8608_BAND_CYCLES_PER_M,
                          waviness: float | None = None) -> GdFit:
    """Least-squares line through ``ln Gd`` vs ``ln n``: biased unless ``dof`` is given.

    ``ln P_k = ln G0 - w ln(n_k / n0) + e_k`` by ordinary least squares
    (``w`` fixed when ``waviness`` is given). Because ``E[ln P_k]`` is
    ``ln S_k + psi(nu_k / 2) - ln(nu_k / 2)`` ([5]), the plain fit
    (``dof=None``) underestimates ``G0`` by about ``1 / nu``; given ``dof``
    each ``ln P_k`` is first raised by ``ln(nu_k / 2) - psi(nu_k / 2)``,
    which is exact for chi-square bins and, measured on Welch estimates of
    synthetic roads, leaves under 1 % (``tests/estimator/test_iso8608.py``).
    Prefer :func:`fit_gd_n0` / :func:`fit_free_waviness`; this is here to
    show the bias and for comparison with the thesis' figures.

    Parameters
    ----------
    n_cycles_per_m, gd_m3, band
        As for :func:`fit_gd_n0`; ``gd_m3`` must be positive in the band.
    dof : float or array-like, optional
        Equivalent degrees of freedom per bin; None fits uncorrected. [-]
    waviness : float, optional
        Fixed ``w``; None fits it. [-]

    Returns
    -------
    GdFit
        ``method`` is ``"log_ls"`` or ``"log_ls_corrected"``.

    Examples
    --------
    >>> n = np.linspace(0.02, 2.0, 100)
    >>> print(f"{fit_log_least_squares(n, displacement_psd_m3(n, 300e-6)).waviness:.2f}")
    2.00
    """
    n, p, nu = _band_bins(n_cycles_per_m, gd_m3, dof, band, allow_zero=False)
    y = np.log(p)
    if dof is not None:
        from scipy import special

        y = y + np.log(nu / 2.0) - special.digamma(nu / 2.0)
    x = np.log(n / N0_CYCLES_PER_M)
    if waviness is not None:
        w = float(waviness)
        if not np.isfinite(w):
            raise Iso8608Error(f"waviness must be finite or None, {waviness!r} was given")
        ln_g0 = np.mean(y + w * x)
    else:
        if not _two_distinct(n):
            raise Iso8608Error(f"band={tuple(band)} holds fewer than 2 distinct frequencies; "
                               "a free-waviness fit needs at least 2")
        slope, ln_g0 = np.polyfit(x, y, 1)
        w = -slope
    return _result(np.exp(ln_g0), w, n, "log_ls" if dof is None else "log_ls_corrected")


@dataclass(frozen=True)
class OctaveBand:
    """Mean PSD over one octave band and its ISO 8608 class.

    Attributes
    ----------
    n_c_cycles_per_m : float
        Centre frequency. [cycles/m]
    n_lo_cycles_per_m, n_hi_cycles_per_m : float
        ``n_c / sqrt 2`` and ``n_c sqrt 2``. [cycles/m]
    gd_m3 : float
        Mean of the PSD bins in the band (and inside the available band);
        NaN when there are none. [m^3]
    iso_class : str or None
        Class of ``gd_m3`` against the limits shifted by ``(n_c / n0)^-2``;
        None when there are no bins.
    n_bins : int
        Number of PSD bins averaged.
    complete : bool
        True when the whole octave lies inside the available band; a partial
        band's mean is of the part covered only.
    """

    n_c_cycles_per_m: float
    n_lo_cycles_per_m: float
    n_hi_cycles_per_m: float
    gd_m3: float
    iso_class: str | None
    n_bins: int
    complete: bool


def octave_bands(n_cycles_per_m: Any, gd_m3: Any, *, band: tuple[float, float] | None = None,
                 centres_cycles_per_m: Any = OCTAVE_CENTRES_CYCLES_PER_M) -> list[OctaveBand]:
    """Octave-band means of a PSD, each classed as in thesis figure 3.10.

    For each centre ``n_c`` the band value is the mean PSD over
    ``n_c / sqrt 2 <= n < n_c sqrt 2`` (method.md section 4), using only the
    bins inside the available ``band``; it is classed against the
    :data:`ISO8608_CLASSES` limits shifted to ``n_c`` by eq. (1) with
    ``w = 2``, i.e. ``limit (n_c / n0)^-2`` (the table of
    :func:`octave_class_table`). For an exact ``w = 2`` road the band mean of
    evenly spaced bins equals ``Gd(n_c)``, since
    ``(1 / a - 1 / b) / (b - a) = 1 / (a b) = 1 / n_c^2``.

    Parameters
    ----------
    n_cycles_per_m, gd_m3 : array-like, shape (K,)
        The PSD. [cycles/m], [m^3]
    band : (float, float), optional
        The available band (the car's speed-limited band, the resolved
        band); by default all positive frequencies of the PSD. [cycles/m]
    centres_cycles_per_m : sequence of float
        Octave centres, default 1/128 ... 4. [cycles/m]

    Returns
    -------
    list of OctaveBand, one per centre (a band with no bins is kept, marked
    with ``n_bins == 0``, NaN and None).

    Examples
    --------
    >>> n = np.arange(1, 2000) * 0.005
    >>> bands = octave_bands(n, displacement_psd_m3(n, 256e-6), band=(0.011, 2.83))
    >>> [b.iso_class for b in bands if b.complete]    # the octaves 1/64 ... 2
    ['C', 'C', 'C', 'C', 'C', 'C', 'C', 'C']
    """
    n = _as_float_array("n_cycles_per_m", n_cycles_per_m)
    gd = _as_float_array("gd_m3", gd_m3)
    if n.ndim != 1 or gd.shape != n.shape or n.size == 0:
        raise Iso8608Error(f"n_cycles_per_m and gd_m3 must be 1-D of equal, non-zero length, shapes "
                           f"{n.shape} and {gd.shape} were given")
    for name, arr in (("n_cycles_per_m", n), ("gd_m3", gd)):
        bad = ~np.isfinite(arr) | (arr < 0.0)
        if np.any(bad):
            raise _first_bad(name, arr, bad, "finite and non-negative")
    positive = n > 0.0
    if not np.any(positive):
        raise Iso8608Error("n_cycles_per_m has no positive frequency")
    data_lo, data_hi = float(n[positive].min()), float(n.max())
    if band is None:
        lo, hi = data_lo, data_hi
    else:
        try:
            lo, hi = (float(b) for b in band)
        except (TypeError, ValueError):
            raise Iso8608Error(f"band must be (n_min, n_max) in cycles/m, {band!r} was given") from None
        if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 < lo < hi):
            raise Iso8608Error(f"band must satisfy 0 < n_min < n_max, {band!r} was given")
        lo, hi = max(lo, data_lo), min(hi, data_hi)
    centres = _as_float_array("centres_cycles_per_m", centres_cycles_per_m).ravel()
    bad = ~(np.isfinite(centres) & (centres > 0.0))
    if np.any(bad):
        raise _first_bad("centres_cycles_per_m", centres, bad, "positive and finite")
    out = []
    for nc in centres:
        b_lo, b_hi = nc / np.sqrt(2.0), nc * np.sqrt(2.0)
        sel = (n >= b_lo) & (n < b_hi) & (n >= lo) & (n <= hi) & positive
        count = int(np.count_nonzero(sel))
        if count:
            value = float(np.mean(gd[sel]))
            # Shift the band value to n0 rather than the limits to n_c: the same comparison;
            # a band of zero PSD (no roughness at all) is the smoothest class.
            cls = iso_class(value * (nc / N0_CYCLES_PER_M) ** ISO8608_WAVINESS) if value > 0 else "A"
        else:
            value, cls = float("nan"), None
        # 0.1 % slack: band edges given to a few digits (2.828 for 2 sqrt 2) still cover the octave.
        complete = bool(count) and b_lo >= lo * (1 - 1e-3) and b_hi <= hi * (1 + 1e-3)
        out.append(OctaveBand(n_c_cycles_per_m=float(nc), n_lo_cycles_per_m=float(b_lo),
                              n_hi_cycles_per_m=float(b_hi), gd_m3=value, iso_class=cls,
                              n_bins=count, complete=complete))
    return out


def octave_class_table(centres_cycles_per_m: Any = OCTAVE_CENTRES_CYCLES_PER_M) -> dict[str, dict[str, np.ndarray]]:
    """Class limits and means of ``Gd(n_c)`` at octave centres: thesis figure 3.10, recomputed. [m^3]

    ``table[letter][key][j] = ISO8608_CLASSES[letter].<key> (n_c[j] / n0)^-2``
    for ``key`` in ``"lower"``, ``"mean"``, ``"upper"``. The numbers match
    the thesis' printed columns (to its rounding), but its row labels are
    shifted: e.g. the row it labels "D Upper" (81.92e-6 m^3 at 0.25
    cycles/m) is class C's upper limit, and its last rows, labelled E, F,
    are classes E and F's limits continued.

    Examples
    --------
    >>> t = octave_class_table()
    >>> print(f"{t['C']['upper'][5] * 1e6:.2f}")   # n_c = 0.25 cycles/m
    81.92
    """
    nc = _as_float_array("centres_cycles_per_m", centres_cycles_per_m).ravel()
    bad = ~(np.isfinite(nc) & (nc > 0.0))
    if np.any(bad):
        raise _first_bad("centres_cycles_per_m", nc, bad, "positive and finite")
    shift = (nc / N0_CYCLES_PER_M) ** -ISO8608_WAVINESS
    return {c.letter: {"lower": c.lower_gd_n0_m3 * shift, "mean": c.mean_gd_n0_m3 * shift,
                       "upper": c.upper_gd_n0_m3 * shift} for c in ISO8608_CLASSES}


def temporal_psd(n_cycles_per_m: Any, gd_m3: Any, speed_mps: Any) -> tuple[np.ndarray, np.ndarray]:
    """The road PSD as the car sees it in time at a speed (thesis eq. 3.7).

    ``f = n v`` [Hz] and ``G(f) = Gd(n) / v`` [m^2/Hz], so that
    ``integral G df = integral Gd dn`` (the variance is unchanged).

    Parameters
    ----------
    n_cycles_per_m : array-like
        Spatial frequency. [cycles/m]
    gd_m3 : array-like
        Displacement PSD at those frequencies (broadcast with ``n``). [m^3]
    speed_mps : float or array-like
        Ground speed, positive (broadcast). [m/s]

    Returns
    -------
    f_hz : numpy.ndarray
        Temporal frequency. [Hz]
    g_m2_per_hz : numpy.ndarray
        Temporal displacement PSD. [m^2/Hz]

    Examples
    --------
    >>> f, g = temporal_psd(0.1, 256e-6, 20.0)
    >>> print(f"{float(f):.1f} Hz {float(g):.2e} m^2/Hz")
    2.0 Hz 1.28e-05 m^2/Hz
    """
    v = _as_float_array("speed_mps", speed_mps)
    bad = ~(np.isfinite(v) & (v > 0.0))
    if np.any(bad):
        raise _first_bad("speed_mps", v, bad, "positive and finite")
    n = _as_float_array("n_cycles_per_m", n_cycles_per_m)
    gd = _as_float_array("gd_m3", gd_m3)
    return n * v, gd / v
