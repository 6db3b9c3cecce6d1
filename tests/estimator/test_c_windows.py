"""estimator._c_windows, the compiled kernels of estimator.trip and estimator.windows, against numpy.

Each wrapper (``trip._resample``, the others in ``windows``) claims numpy's arithmetic: ``_resample`` is
``SpatialResampler.feed`` and ``np.interp``, ``_chord_removed`` is ``z - np.linspace(...)``, ``_interp_two``
is ``np.interp``, ``_slope_moments`` is ``mean`` (numpy's pairwise sum); checked here bit for bit on random
inputs.
``_whittle_fits`` is held bit for bit to a plain-Python transcription (libm's log, exp and pow, as the
kernel) and to iso8608's fits within their root tolerance. A buffer shorter than the sizes given must
raise ValueError, never touch memory.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from estimator import _c_windows, iso8608, trip, windows
from estimator.spatial import SpatialResampler


def _same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _speeds(rng, n, kind):
    if kind == "cruise":
        return 20.0 + 4.0 * np.sin(np.arange(n) / 900.0) + rng.normal(0.0, 0.1, n)
    if kind == "stops":  # stretches at 0 and below the minimum speed
        v = 15.0 + 10.0 * np.sin(np.arange(n) / 300.0)
        return np.where(v < 5.0, 0.0, v)
    return rng.normal(0.5, 3.0, n)  # reversing: negative speeds clipped to 0


@pytest.mark.parametrize("kind", ["cruise", "stops", "reverse"])
@pytest.mark.parametrize("chunk", [1, 2, 7, 500, 20000])
def test_resample_is_feed_and_interp(kind, chunk):
    rng = np.random.default_rng(len(kind) * 1000 + chunk)
    fs, total = 500.0, max(40 * chunk, 3000) if chunk < 20000 else 60000
    v, road = _speeds(rng, total, kind), rng.normal(0.0, 1e-3, total)
    res, ref = SpatialResampler(0.05, 2.0), SpatialResampler(0.05, 2.0)
    for s0 in range(0, total, chunk):
        vv, yy = v[s0:s0 + chunk], road[s0:s0 + chunk]
        z, tg, vg = trip._resample(res, s0, fs, vv, yy)
        t = (s0 + np.arange(vv.size)) / fs
        g, z_ref, tg_ref = ref.feed(t, vv, yy)
        vg_ref = np.interp(tg_ref, t, vv) if g.size else np.empty(0)
        assert _same(z, z_ref) and _same(tg, tg_ref) and _same(vg, vg_ref), s0
        assert vars(res) == vars(ref), s0  # the state feed leaves


def test_resample_non_finite_speed_goes_through_feed():
    res, ref = SpatialResampler(0.05, 2.0), SpatialResampler(0.05, 2.0)
    v = np.full(100, 20.0)
    trip._resample(res, 0, 100.0, v, np.zeros(100))
    ref.feed(np.arange(100) / 100.0, v, np.zeros(100))
    v[50] = np.nan
    t = (100 + np.arange(100)) / 100.0
    with pytest.raises(ValueError) as want:
        copy.deepcopy(ref).feed(t, v, np.zeros(100))
    with pytest.raises(ValueError) as got:
        trip._resample(res, 100, 100.0, v, np.zeros(100))
    assert str(got.value) == str(want.value)


@pytest.mark.parametrize("shape", [(0, 5), (3, 1), (4, 2), (5, 2000), (7, 129)])
@pytest.mark.parametrize("variant", ["random", "equal_ends", "denormal"])
def test_chord_removed_is_z_minus_linspace(shape, variant):
    rng = np.random.default_rng(shape[1])
    z = rng.normal(0.0, 1.0, shape)
    if variant == "equal_ends" and z.size:  # one row's step 0: numpy's other formula for all rows
        z[shape[0] // 2, -1] = z[shape[0] // 2, 0]
    if variant == "denormal":
        z *= 1e-310
    out = np.empty(shape)
    windows._chord_removed(z, out)
    assert _same(out, z - np.linspace(z[:, 0], z[:, -1], shape[1], axis=1))


@pytest.mark.parametrize("seed", range(40))
def test_interp_two_is_np_interp(seed):
    rng = np.random.default_rng(seed)
    xp = np.unique(rng.normal(0.0, 3.0, int(rng.integers(2, 300))))
    nx = xp.size
    fp, table = rng.normal(0.0, 1.0, nx), rng.normal(0.0, 1.0, (3, nx))
    nw, nq, nc = 3, int(rng.integers(1, 17)), int(rng.integers(1, 40))
    lf = rng.normal(xp.mean(), 0.8 * (xp[-1] - xp[0]), (nw, nq, nc))
    k = rng.integers(0, lf.size, 6)
    lf.flat[k[:4]] = xp[rng.integers(0, nx, 4)]  # on grid points
    lf.flat[k[4]] = xp[-1] if seed % 2 else xp[0]
    if seed % 3 == 0:
        lf.flat[k[5]] = np.nan
    lf = np.sort(lf, axis=2)  # along c the abscissae rise, as in the batch
    j0 = max(int(np.searchsorted(xp, np.nanmin(lf), side="right")) - 2, 0)
    j1 = min(int(np.searchsorted(xp, np.nanmax(lf), side="left")) + 2, nx)
    fps = table[:, j0:j1].copy()
    sps = (fps[:, 1:] - fps[:, :-1]) / (xp[1:] - xp[:-1])[j0:j1 - 1]
    out, outs = np.empty(lf.shape), np.empty(lf.shape)
    windows._interp_two(lf, xp, fp, (fp[1:] - fp[:-1]) / (xp[1:] - xp[:-1]), fps, sps, j0, out, outs)
    for w in range(nw):
        assert _same(out[w], np.interp(lf[w], xp, fp))
        assert _same(outs[w], np.interp(lf[w], xp, table[w]))


def test_interp_two_edge_columns_only():
    """Every frequency at or beyond the table's ends: the one column each end needs is enough."""
    xp = np.linspace(0.0, 1.0, 11)
    fp, row = xp * 2.0, xp**2
    sp = np.diff(fp) / np.diff(xp)
    for lf, j_off, cols in ((np.array([[[1.0, 1.5, 3.0]]]), 10, slice(10, 11)),
                            (np.array([[[-2.0, -1.0, 0.0]]]), 0, slice(0, 1))):
        out, outs = np.empty(lf.shape), np.empty(lf.shape)
        windows._interp_two(lf, xp, fp, sp, row[None, cols], np.empty((1, 0)), j_off, out, outs)
        assert _same(out[0], np.interp(lf[0], xp, fp)) and _same(outs[0], np.interp(lf[0], xp, row))


def test_interp_two_column_outside_the_table_raises():
    xp = np.linspace(0.0, 1.0, 11)
    fp = xp * 2
    fps = np.zeros((1, 4))
    lf = np.full((1, 1, 1), 0.95)  # needs column 9, the table holds 0..3
    with pytest.raises(ValueError, match="column"):
        windows._interp_two(lf, xp, fp, np.diff(fp) / np.diff(xp), fps, np.zeros((1, 3)), 0,
                             np.empty(lf.shape), np.empty(lf.shape))


@pytest.mark.parametrize("seed", range(20))
def test_slope_moments_are_numpy_means(seed):
    rng = np.random.default_rng(seed)
    ss = rng.normal(1500.0, 300.0, int(rng.integers(1, 5000)))
    i0 = rng.integers(0, ss.size + 1, 30)
    i1 = np.clip(i0 + rng.integers(-5, 1200, 30), 0, ss.size)
    m1, m2 = np.full(30, 7.0), np.full(30, 9.0)
    windows._slope_moments(ss, i0, i1, m1, m2)
    for i in range(30):
        sel = ss[i0[i]:i1[i]]
        if sel.size:
            assert m1[i] == sel.mean() and m2[i] == np.mean(sel**2)
        else:  # untouched
            assert m1[i] == 7.0 and m2[i] == 9.0


def _whittle_row_reference(n, row, n0, w_lo, w_hi, w_fixed):
    """_whittle_fits on one row in plain Python: the kernel's arithmetic in its order."""
    keep = [(p, nk / n0) for p, nk in zip(row.tolist(), n.tolist(), strict=False) if p == p]
    p, nr = [k[0] for k in keep], [k[1] for k in keep]
    cnt = len(p)
    if cnt < 3:
        return [float(cnt), math.nan, math.nan, math.nan, 1.0]
    x = [math.log(r) for r in nr]
    g0 = xm = 0.0
    for i in range(cnt):
        g0 += p[i] * nr[i] ** w_fixed
        xm += x[i]
    xm /= cnt
    xc = [xi - xm for xi in x]

    def score(w):
        se = sx = sxx = 0.0
        for pi, xi in zip(p, xc, strict=False):
            e = pi * math.exp(w * xi)
            se += e
            sx += e * xi
            sxx += e * xi * xi
        s = sx / se
        return s, sxx / se - s * s

    s_lo, s_hi = score(w_lo)[0], score(w_hi)[0]
    if not (s_lo < 0.0 < s_hi):
        return [float(cnt), math.nan, math.nan, math.nan, 1.0]
    a, b = w_lo, w_hi
    w = min(max(2.0, a), b)
    for _ in range(200):
        s, ds = score(w)
        if s == 0.0:
            break
        if s < 0.0:
            a = w
        else:
            b = w
        wn = w - s / ds if ds > 0.0 else 0.5 * (a + b)
        if not (a < wn < b):
            wn = 0.5 * (a + b)
        if abs(wn - w) <= 1e-13 or b - a <= 1e-13:
            w = wn
            break
        w = wn
    gf = 0.0
    for i in range(cnt):
        gf += p[i] * nr[i] ** w
    return [float(cnt), g0 / cnt, w, gf / cnt, 0.0]


@pytest.mark.parametrize("seed", range(12))
def test_whittle_fits(seed):
    rng = np.random.default_rng(seed)
    m, rows = int(rng.integers(1, 120)), 12
    n = np.arange(1, m + 1) / 50.0
    w_true = rng.uniform(-1.0, 7.0, (rows, 1))  # some outside (0, 6): no root
    gd = 1e-6 * (n / 0.1) ** -w_true * rng.lognormal(0.0, 1.0, (rows, m))
    gd[rng.random((rows, m)) < rng.uniform(0.0, 0.9)] = np.nan
    gd[0, 2:] = np.nan  # too few bins
    out = np.empty((rows, 5))
    n0, w_fixed = iso8608.N0_CYCLES_PER_M, iso8608.ISO8608_WAVINESS
    windows._whittle_fits(n, gd, n0, 0.0, 6.0, w_fixed, out)
    for r in range(rows):
        ref = _whittle_row_reference(n, gd[r], n0, 0.0, 6.0, w_fixed)
        assert _same(out[r], np.array(ref)), r
        if out[r, 4] == 0.0:  # iso8608's fits on the same bins
            ok = np.isfinite(gd[r])
            band = (n[ok][0] * 0.999, n[ok][-1] * 1.001)
            fixed = iso8608.fit_gd_n0(n[ok], gd[r, ok], band=band)
            free = iso8608.fit_free_waviness(n[ok], gd[r, ok], band=band)
            assert out[r, 1] == pytest.approx(fixed.gd_n0_m3, rel=1e-12)
            assert out[r, 2] == pytest.approx(free.waviness, abs=1e-9)
            assert out[r, 3] == pytest.approx(free.gd_n0_m3, rel=1e-8)


def test_short_buffers_raise_value_error():
    f8 = np.zeros(10)
    i8 = np.zeros(10, dtype=np.int64)
    calls = [
        lambda: _c_windows.resample_distance(f8, 11, 0, 0.0, 0.0, 0, 1.0, 0.0, np.zeros(11)),
        lambda: _c_windows.resample_distance(f8, 10, 1, 0.0, 0.0, 0, 1.0, 0.0, np.zeros(10)),  # x needs 11
        lambda: _c_windows.resample_distance(f8, 0, 0, 0.0, 0.0, 0, 1.0, 0.0, np.zeros(1)),
        lambda: _c_windows.resample_grid(f8, np.zeros(9), 10, 0, 0.0, 0.0, 0.0, 0, 1.0, f8, 0, 1, 0.05, 1.0,
                                         f8, f8, f8),
        lambda: _c_windows.resample_grid(f8, f8, 10, 0, 0.0, 0.0, 0.0, 0, 1.0, f8, 0, 11, 0.05, 1.0, np.zeros(11),
                                         np.zeros(11), f8),
        lambda: _c_windows.resample_grid(f8, f8, 10, 0, 0.0, 0.0, 0.0, 0, 1.0, f8, 0, -1, 0.05, 1.0, f8, f8, f8),
        lambda: _c_windows.chord_removed(f8, 3, 4, np.zeros(12)),
        lambda: _c_windows.chord_removed(np.zeros(12), 3, 4, f8),
        lambda: _c_windows.chord_removed(f8, -1, 4, f8),
        lambda: _c_windows.interp_two(f8, 2, 2, 3, f8, 10, f8, f8[:9], f8, 5, f8, 4, 0, np.zeros(12), np.zeros(12)),
        lambda: _c_windows.interp_two(np.zeros(12), 2, 2, 3, f8, 10, f8, f8[:8], np.zeros(12), 5, f8, 4, 0,
                                      np.zeros(12), np.zeros(12)),
        lambda: _c_windows.interp_two(np.zeros(12), 2, 2, 3, f8, 0, f8, f8, f8, 5, f8, 4, 0, np.zeros(12),
                                      np.zeros(12)),
        lambda: _c_windows.slope_moments(f8, 11, i8, i8, 10, f8, f8),
        lambda: _c_windows.slope_moments(f8, 10, i8, i8, 10, f8, f8[:9]),
        lambda: _c_windows.slope_moments(f8, 10, i8, i8 + 11, 10, f8, f8),  # a run past the end
        lambda: _c_windows.slope_moments(f8, 10, i8 - 1, i8 + 1, 10, f8, f8),  # a run before the start
        lambda: _c_windows.whittle_fits(f8, 11, np.zeros(22), 2, 0.1, 0.0, 6.0, 2.0, f8),
        lambda: _c_windows.whittle_fits(f8, 5, f8, 3, 0.1, 0.0, 6.0, 2.0, np.zeros(15)),
        lambda: _c_windows.whittle_fits(f8, 5, f8, 2, 0.1, 0.0, 6.0, 2.0, np.zeros(9)),
    ]
    for i, call in enumerate(calls):
        with pytest.raises(ValueError):
            call()
            pytest.fail(f"call {i} did not raise")


def test_wrappers_refuse_outputs_they_cannot_write():
    z = np.zeros((3, 4))
    with pytest.raises(TypeError):
        windows._chord_removed(z, np.zeros((3, 4), dtype=np.float32))
    with pytest.raises(TypeError):
        windows._chord_removed(z, np.zeros((4, 3)).T)
    with pytest.raises(ValueError):
        windows._chord_removed(z, np.zeros((3, 5)))
    with pytest.raises(TypeError):
        windows._whittle_fits(np.ones(4), np.ones((2, 4)), 0.1, 0.0, 6.0, 2.0, np.zeros((2, 5), dtype=np.float32))
