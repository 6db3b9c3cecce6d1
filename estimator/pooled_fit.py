"""The ISO 8608 fits of a pooled spectrum, compiled: what a segment's refit runs after every chunk.

A segment pools its passes as two sums on the fixed grid
``estimator.pool_grid.POOL_GRID_EDGES`` (``sum weight * Gd`` and
``sum weight``, the weights being degrees of freedom times recency). Its
class, ``Gd(n0)`` and waviness are refitted from them each time a chunk
adds to them: the Whittle fits of :mod:`estimator.iso8608`
(:func:`~estimator.iso8608.fit_gd_n0` with ``w = 2`` and
:func:`~estimator.iso8608.fit_free_waviness`) on the bins with weight, each
bin weighted by its share of the largest weight. Through numpy and
``scipy.optimize.brentq`` the two fits are mostly call overhead on the grid's
few dozen bins; compiled (C, ``estimator._c_spectrum``) that overhead is gone
(benchmarks/README.md).

Same estimates as those functions: ``Gd(n0) = sum nu P (n/n0)^w / sum nu``;
the free ``w`` the root of the profile-likelihood score in ``[0, 6]``, by
Newton steps kept inside the bracket (bisection otherwise) to 1e-13 where
brentq stops at 1e-10 (``tests/estimator/test_pooled_fit.py`` compares them on random
pooled spectra, failures included).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from estimator import _c_spectrum
from estimator.iso8608 import ISO8608_WAVINESS, N0_CYCLES_PER_M

#: ``fit_pooled``'s status: both fits made (the waviness may still be NaN: no root in its bounds) ...
FIT_OK = 0
#: ... at least 3 bins, but iso8608.fit_gd_n0 would raise (a negative or non-finite value, or all zero) ...
FIT_FAILED = 1
#: ... fewer than 3 bins with weight: no fit, no band.
FIT_TOO_FEW_BINS = 2

#: Search interval of the free waviness (``fit_free_waviness``'s default). [-]
WAVINESS_BOUNDS = (0.0, 6.0)


def _fit_pooled(n, w, ws, n0, w_fixed, w_lo, w_hi, out):
    """``out = (status, Gd(n0) at w_fixed, free w, n_min, n_max)`` of the pooled sums ``w``, ``ws`` on the bins
    ``n`` (contiguous float64), the C kernel of :func:`fit_pooled` (common.h's waviness root)."""
    _c_spectrum.fit_pooled(n, w, ws, n.shape[0], n0, w_fixed, w_lo, w_hi, out)


def waviness_root(nu_p: np.ndarray, xc: np.ndarray, w_lo: float, w_hi: float, w_start: float) -> float:
    """fit_free_waviness's ``w``: the score's root in ``[w_lo, w_hi]``, NaN when the score does not change
    sign there (fit_free_waviness raises). Newton steps from ``w_start`` kept inside the bracket (bisection
    otherwise), to 1e-13; brentq stops at 1e-10. common.h's ``ra_waviness_root``, which :func:`fit_pooled`
    and ``estimator.windows``' window fits run (``nu_p``: weight x PSD, ``xc``: centred log n)."""
    nu_p = np.ascontiguousarray(nu_p, dtype=float)
    xc = np.ascontiguousarray(xc, dtype=float)
    if nu_p.shape != xc.shape or nu_p.ndim != 1:
        raise ValueError(f"nu_p and xc must be 1-D of one length, {nu_p.shape} and {xc.shape} were given")
    return _c_spectrum.waviness_root(nu_p, xc, nu_p.shape[0], float(w_lo), float(w_hi), float(w_start))


def fit_pooled(n_cycles_per_m: ArrayLike, weight: ArrayLike, weighted_sum_m3: ArrayLike
               ) -> tuple[int, float, float, float, float]:
    """``(status, Gd(n0) at w = 2 [m^3], free waviness [-], n_min, n_max [cycles/m])`` of pooled sums.

    ``weight`` and ``weighted_sum_m3`` are a segment's ``psd_w`` and
    ``psd_wsum`` on the bins ``n_cycles_per_m``. The band is that of the
    bins with weight (NaN with ``FIT_TOO_FEW_BINS``); ``Gd(n0)`` is NaN unless
    ``FIT_OK``; the waviness is NaN when its score has no root in
    ``WAVINESS_BOUNDS``.
    """
    out = np.empty(5)
    _fit_pooled(np.ascontiguousarray(n_cycles_per_m, dtype=float), np.ascontiguousarray(weight, dtype=float),
                np.ascontiguousarray(weighted_sum_m3, dtype=float), N0_CYCLES_PER_M, float(ISO8608_WAVINESS),
                WAVINESS_BOUNDS[0], WAVINESS_BOUNDS[1], out)
    return int(out[0]), float(out[1]), float(out[2]), float(out[3]), float(out[4])
