"""estimator._c_spectrum, the C kernels of estimator.spectrum and estimator.pooled_fit, against numpy and scipy.

Each Welch and grid kernel does the arithmetic of the numpy expression it replaces, in the same order:
equal bit for bit (NaN and infinities included). The waviness root matches scipy's brentq on the same score
to its tolerance. A buffer shorter than the sizes stated, or an index outside them, raises ValueError.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from estimator import _c_spectrum as C
from estimator import pooled_fit, spectrum

ROOT = Path(__file__).resolve().parents[2]


def _spiced(rng, a):
    """``a`` with a few NaN, infinities, zeros and extremes where the draw says so."""
    a = np.array(a, dtype=float)
    if a.size and rng.uniform() < 0.4:
        f = a.reshape(-1)
        f[rng.integers(f.size, size=max(1, f.size // 40))] = rng.choice([np.nan, np.inf, -np.inf, 0.0, 1e300, 5e-324])
    return a


def _same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("rows, cols", [(0, 2), (1, 2), (3, 7), (4, 2001)])
def test_slopes_are_numpys_diff(rows, cols):
    rng = np.random.default_rng(cols)
    for _ in range(4):
        z = _spiced(rng, rng.normal(size=(rows, cols)) * 10 ** rng.uniform(-4, 2))
        dx = rng.uniform(0.01, 0.2)
        out = np.empty_like(z)
        spectrum._slopes(z, dx, out)
        with np.errstate(invalid="ignore"):
            ref = np.diff(z, axis=1, prepend=2.0 * z[:, :1] - z[:, 1:2]) / dx
        assert _same(out, ref)


@pytest.mark.parametrize("nperseg", [1, 7, 8, 9, 127, 128, 129, 1000, 2000])
def test_detrended_segments_are_numpys_mean_and_window(nperseg):
    rng = np.random.default_rng(nperseg)
    for rows in (0, 1, 3):
        step = int(rng.integers(1, nperseg + 1))
        cols = nperseg + int(rng.integers(0, 3 * nperseg + 2))
        k = (cols - nperseg) // step + 1
        y = _spiced(rng, rng.normal(size=(rows, cols)) * 10 ** rng.uniform(-3, 3) + rng.normal() * 100)
        win = _spiced(rng, rng.uniform(0.0, 1.0, nperseg))
        out = np.empty((rows, k, nperseg))
        spectrum._detrended_segments(y, win, step, out)
        segs = np.lib.stride_tricks.sliding_window_view(y, nperseg, axis=1)[:, ::step][:, :k]
        with np.errstate(invalid="ignore"):
            ref = (segs - segs.mean(axis=2, keepdims=True)) * win
        assert _same(out, ref)


@pytest.mark.parametrize("rows, k, nf", [(0, 1, 5), (1, 1, 1), (1, 1, 0), (3, 2, 65), (5, 19, 1001)])
def test_segment_power_is_numpys_sum_over_the_segments(rows, k, nf):
    rng = np.random.default_rng(rows * 1000 + k)
    for _ in range(4):
        x = np.empty((rows, k, nf), dtype=complex)
        x.real, x.imag = _spiced(rng, rng.normal(size=x.shape)), _spiced(rng, rng.normal(size=x.shape))
        factor = _spiced(rng, rng.uniform(0.0, 3.0, nf))
        out = np.empty((rows, nf))
        spectrum._segment_power(x, factor, out)
        with np.errstate(invalid="ignore"):
            ref = (x.real * x.real + x.imag * x.imag).sum(axis=1) * factor
        assert _same(out, ref)


@pytest.mark.parametrize("rows, nf, m", [(0, 10, 3), (1, 1, 1), (4, 1001, 40), (30, 129, 12)])
def test_binned_sums_are_bincount_row_by_row(rows, nf, m):
    rng = np.random.default_rng(nf)
    for _ in range(4):
        ncols = int(rng.integers(0, nf + 1))
        cols = np.sort(rng.choice(nf, size=ncols, replace=False)).astype(np.int64)
        bin_of = np.sort(rng.integers(0, m, size=ncols)).astype(np.int64)
        use = rng.uniform(size=(rows, nf)) < 0.7
        gd = _spiced(rng, rng.gamma(1.0, 1e-6, (rows, nf)))
        sums = np.zeros((rows, m))
        counts = np.zeros((rows, m), dtype=np.int64)
        spectrum._binned_sums(use, gd, cols, bin_of, sums, counts)
        for r in range(rows):
            u = use[r, cols]
            ref = np.bincount(bin_of[u], weights=gd[r, cols][u], minlength=m).astype(float)  # int when empty
            assert _same(sums[r], ref)
            assert _same(counts[r], np.bincount(bin_of[u], minlength=m).astype(np.int64))


def _score(nu_p, xc, w):
    e = nu_p * np.exp(w * xc)
    return np.sum(e * xc) / np.sum(e)


def test_waviness_root_is_the_scores_root():
    from scipy.optimize import brentq

    rng = np.random.default_rng(8608)
    seen = {True: 0, False: 0}
    for _i in range(300):
        m = int(rng.integers(3, 60))
        x = np.sort(rng.uniform(-3.0, 3.0, m))
        xc = x - x.mean()
        wav = rng.uniform(-1.0, 7.0)  # outside [0, 6] now and then: no root
        nu_p = np.exp(-wav * xc) * rng.gamma(4.0, 0.25, m) * 10 ** rng.uniform(-8, 0)
        w = C.waviness_root(nu_p, xc, m, 0.0, 6.0, 2.0)
        has_root = _score(nu_p, xc, 0.0) < 0.0 < _score(nu_p, xc, 6.0)
        seen[has_root] += 1
        if has_root:
            assert w == pytest.approx(brentq(partial(_score, nu_p, xc), 0.0, 6.0, xtol=1e-13), abs=1e-10)
        else:
            assert np.isnan(w)
    assert seen[True] and seen[False]
    assert np.isnan(C.waviness_root(np.empty(0), np.empty(0), 0, 0.0, 6.0, 2.0))


def _raises(fn, *args):
    with pytest.raises(ValueError):
        fn(*args)


def test_wrong_sizes_raise_value_error():
    z, out = np.zeros((3, 10)), np.zeros((3, 10))
    C.slopes(z, 3, 10, 0.1, out)
    _raises(C.slopes, z, 3, 11, 0.1, out)
    _raises(C.slopes, z, 4, 10, 0.1, out)
    _raises(C.slopes, z, 3, 10, 0.1, np.zeros(29))
    _raises(C.slopes, z, 3, 1, 0.1, out)  # one sample: no slope
    _raises(C.slopes, z, -1, 10, 0.1, out)
    _raises(C.slopes, z, 2**62, 4, 0.1, out)  # a size whose bytes overflow

    y, win, segs = np.zeros((2, 20)), np.ones(8), np.zeros((2, 3, 8))
    C.detrended_segments(y, 2, 20, win, 8, 6, 3, segs)
    _raises(C.detrended_segments, y, 2, 20, win, 8, 7, 3, segs)  # the third segment ends past the row
    _raises(C.detrended_segments, y, 2, 20, win, 21, 1, 1, np.zeros(42))  # a segment longer than a row
    _raises(C.detrended_segments, y, 2, 20, win, 8, 0, 3, segs)
    _raises(C.detrended_segments, y, 2, 20, np.ones(7), 8, 6, 3, segs)
    _raises(C.detrended_segments, y, 2, 20, win, 8, 6, 3, np.zeros((2, 3, 7)))
    _raises(C.detrended_segments, y, 3, 20, win, 8, 6, 3, segs)

    x, factor, p = np.zeros((2, 3, 5), complex), np.ones(5), np.zeros((2, 5))
    C.segment_power(x, 2, 3, 5, factor, p)
    _raises(C.segment_power, x.real.copy(), 2, 3, 5, factor, p)  # float64, not complex128: half the bytes
    _raises(C.segment_power, x, 2, 3, 6, factor, p)
    _raises(C.segment_power, x, 2, 0, 5, factor, p)  # no segment
    _raises(C.segment_power, x, 2, 3, 5, np.ones(4), p)
    _raises(C.segment_power, x, 2, 3, 5, factor, np.zeros((2, 4)))

    use, gd = np.ones((2, 6), bool), np.zeros((2, 6))
    cols, bin_of = np.array([1, 2, 5], np.int64), np.array([0, 0, 1], np.int64)
    sums, counts = np.zeros((2, 2)), np.zeros((2, 2), np.int64)
    C.binned_sums(use, gd, 2, 6, cols, 3, bin_of, 2, sums, counts)
    _raises(C.binned_sums, use, gd, 2, 6, np.array([1, 2, 6], np.int64), 3, bin_of, 2, sums, counts)
    _raises(C.binned_sums, use, gd, 2, 6, np.array([-1, 2, 5], np.int64), 3, bin_of, 2, sums, counts)
    _raises(C.binned_sums, use, gd, 2, 6, cols, 3, np.array([0, 0, 2], np.int64), 2, sums, counts)
    _raises(C.binned_sums, use, gd, 2, 6, cols.astype(np.int32), 3, bin_of, 2, sums, counts)
    _raises(C.binned_sums, use, gd, 2, 6, cols, 3, bin_of, 2, sums, counts.astype(np.int32))
    _raises(C.binned_sums, use[:1].copy(), gd, 2, 6, cols, 3, bin_of, 2, sums, counts)
    _raises(C.binned_sums, use, gd, 3, 6, cols, 3, bin_of, 2, sums, counts)

    v = np.ones(4)
    _raises(C.waviness_root, v, v, 5, 0.0, 6.0, 2.0)
    C.fit_pooled(v, v, v, 4, 0.1, 2.0, 0.0, 6.0, np.zeros(5))
    _raises(C.fit_pooled, v, v, v, 5, 0.1, 2.0, 0.0, 6.0, np.zeros(5))
    _raises(C.fit_pooled, v, v, np.ones(3), 4, 0.1, 2.0, 0.0, 6.0, np.zeros(5))
    _raises(C.fit_pooled, v, v, v, 4, 0.1, 2.0, 0.0, 6.0, np.zeros(4))
    _raises(C.fit_pooled, v, v, v, -1, 0.1, 2.0, 0.0, 6.0, np.zeros(5))


def test_outputs_must_be_writable():
    out = np.zeros((3, 10))
    out.setflags(write=False)
    with pytest.raises((TypeError, BufferError, ValueError)):
        C.slopes(np.zeros((3, 10)), 3, 10, 0.1, out)


def test_the_kernels_modules_import_without_numba():
    """The spectrum and the pooled fit run on estimator._c_spectrum alone."""
    code = ("import json, sys\nimport estimator.spectrum, estimator.pooled_fit\n"
            "print(json.dumps('numba' in sys.modules))")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=120, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) is False
    assert np.isnan(pooled_fit.fit_pooled(np.ones(2), np.ones(2), np.ones(2))[1])


def test_the_python_waviness_root_is_the_kernels():
    rng = np.random.default_rng(5)
    for m in (3, 9, 40):
        nu_p, xc = rng.uniform(0.1, 2.0, m), np.sort(rng.normal(size=m))
        xc -= xc.mean()
        got = pooled_fit.waviness_root(nu_p, xc, 0.0, 6.0, 2.0)
        want = C.waviness_root(nu_p, xc, m, 0.0, 6.0, 2.0)
        assert got == want or (np.isnan(got) and np.isnan(want))
    with pytest.raises(ValueError):
        pooled_fit.waviness_root(np.ones(3), np.ones(4), 0.0, 6.0, 2.0)
