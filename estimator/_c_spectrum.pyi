"""Types of estimator._c_spectrum (estimator/_c/spectrum.c): the Welch batch, the grid sums, the pooled fit."""

from typing import Any, TypeAlias

import numpy as np
from typing_extensions import Buffer

# PyArg_ParseTuple's "y*" (read) and "w*" (written): any C-contiguous buffer. ndarray is named as well:
# numpy's stubs give it __buffer__ only from Python 3.12 on. Sizes are "n" (int), reals "d" (float).
_In: TypeAlias = Buffer | np.ndarray[Any, Any]
_Out: TypeAlias = Buffer | np.ndarray[Any, Any]

def slopes(z: _In, rows: int, cols: int, dx: float, out: _Out, /) -> None:
    """out = np.diff(z, axis=1, prepend=2 z[:, :1] - z[:, 1:2]) / dx for z (rows, cols), cols >= 2."""

def detrended_segments(y: _In, rows: int, cols: int, win: _In, nperseg: int, step: int, k: int, out: _Out,
                       /) -> None:
    """out[r, j] = (segment j of row r minus its mean) * win, out (rows, k, nperseg)."""

def segment_power(x: _In, rows: int, k: int, nf: int, factor: _In, out: _Out, /) -> None:
    """out[r, f] = sum over the k segments of |x[r, j, f]|^2, times factor[f]; x complex128."""

def binned_sums(use: _In, gd: _In, rows: int, nf: int, cols: _In, ncols: int, bin_of: _In, m: int, sums: _Out,
                counts: _Out, /) -> None:
    """Where use[r, cols[c]]: sums[r, bin_of[c]] += gd[r, cols[c]], counts[r, bin_of[c]] += 1 (int64)."""

def waviness_root(nu_p: _In, xc: _In, m: int, w_lo: float, w_hi: float, w_start: float, /) -> float:
    """fit_free_waviness's w: the score's root in [w_lo, w_hi], NaN when there is none."""

def fit_pooled(n: _In, w: _In, ws: _In, m: int, n0: float, w_fixed: float, w_lo: float, w_hi: float, out: _Out,
               /) -> None:
    """out[:5] = (status, Gd(n0) at w_fixed, free w, n_min, n_max) of the pooled sums on m bins."""
