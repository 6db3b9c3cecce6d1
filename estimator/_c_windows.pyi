"""Types of estimator._c_windows (estimator/_c/windows.c): estimator.trip's resampling, estimator.windows' kernels."""

from typing import Any, TypeAlias

import numpy as np
from typing_extensions import Buffer

# PyArg_ParseTuple's "y*" (read) and "w*" (written): any C-contiguous buffer. ndarray is named as well:
# numpy's stubs give it __buffer__ only from Python 3.12 on. Sizes are "n" and "L" (int), reals "d"
# (float), flags "p" (bool).
_In: TypeAlias = Buffer | np.ndarray[Any, Any]
_Out: TypeAlias = Buffer | np.ndarray[Any, Any]

def resample_distance(v: _In, m: int, has_last: bool, last_t: float, last_v: float, s0: int, fs: float, x0: float,
                      x: _Out, /) -> float:
    """The distance at each sample into x (from x0, the trapezoid rule on v); returns the last one."""

def resample_grid(v: _In, y: _In, m: int, has_last: bool, last_t: float, last_v: float, last_y: float, s0: int,
                  fs: float, x: _In, k_first: int, cnt: int, spacing: float, min_speed: float, z: _Out, tg: _Out,
                  vg: _Out, /) -> None:
    """The cnt grid points from k_first on the distances x: the road z, the times tg and speeds vg there."""

def chord_removed(z: _In, nr: int, m: int, out: _Out, /) -> None:
    """out = z - np.linspace(z[:, 0], z[:, -1], m, axis=1) for z (nr, m)."""

def interp_two(lf: _In, nw: int, nq: int, nc: int, xp: _In, nx: int, fp: _In, sp: _In, fps: _In, nj: int, sps: _In,
               njs: int, j_off: int, out: _Out, outs: _Out, /) -> None:
    """np.interp(lf[w], xp, fp) into out and np.interp(lf[w], xp, fps[w]) into outs (slopes sp, sps)."""

def slope_moments(ss: _In, nss: int, i0: _In, i1: _In, k: int, m1: _Out, m2: _Out, /) -> None:
    """m1[i], m2[i] = the means of ss[i0[i]:i1[i]] and of its squares, where the run is not empty."""

def whittle_fits(n: _In, m: int, gd: _In, nr: int, n0: float, w_lo: float, w_hi: float, w_fixed: float, out: _Out,
                 /) -> None:
    """out[r] = (bins, Gd(n0) at w_fixed, free w, free Gd(n0), status) on the finite bins of gd's row r."""

def event_stats(z: _In, nz: int, first: int, count: int, step: int, geo: _In, ngeo: int, cs: _Out, out: _Out,
                /) -> None:
    """estimator.events' statistics (|r|) of a profile without NaN at every step-th point (cs: work, nz + 1)."""

def event_best(r: _In, ns: int, rstride: int, col0: int, ncol: int, bc: int, med: _In, nmed: int, row0: int, kb: int,
               factor: float, floor: float, inv: _Out, best: _Out, /) -> None:
    """estimator.events' scores on columns [col0, col0 + ncol) of r (ns rows of rstride): inv (blocks, ns), best."""

def event_shape(z: _In, nz: int, origin: int, reach: int, geo: _In, ngeo: int, stat: int, pulse: int, peak_half: int,
                fit_w: int, fit_extra: int, pad: int, rss_ratio: float, extent_level: float, edge: int, out: _Out,
                /) -> None:
    """estimator.events' measurement of one candidate at z[origin + reach] (out: 10 values, see windows.c)."""
