"""The compiled pooled fit against estimator.iso8608's fits (the reference), failures included."""

from __future__ import annotations

import numpy as np
import pytest

from app.segments.service import POOL_N
from estimator import iso8608, pooled_fit


def reference(w, ws):
    """What a segment's refit computed with iso8608 (before it was compiled): status, Gd(n0), w, band."""
    w, ws = np.asarray(w, float), np.asarray(ws, float)
    ok = w > 0
    if np.count_nonzero(ok) < 3:
        return pooled_fit.FIT_TOO_FEW_BINS, None, None, None
    n, g = POOL_N[ok], ws[ok] / w[ok]
    band = (float(n.min()), float(n.max()))
    try:
        fit = iso8608.fit_gd_n0(n, g, dof=w[ok] / w[ok].max(), band=band)
    except iso8608.Iso8608Error:
        return pooled_fit.FIT_FAILED, None, None, band
    try:
        wav = iso8608.fit_free_waviness(n, g, dof=w[ok] / w[ok].max(), band=band).waviness
    except iso8608.Iso8608Error:
        wav = None
    return pooled_fit.FIT_OK, fit.gd_n0_m3, wav, band


def cases(rng, count):
    k = POOL_N.size
    for i in range(count):
        w = rng.uniform(0.5, 40.0, k) * (rng.uniform(size=k) < rng.uniform(0.2, 1.0))
        gd0 = 10 ** rng.uniform(-7, -3)
        wav = rng.uniform(1.0, 3.5)
        g = iso8608.displacement_psd_m3(POOL_N, gd0, wav) * rng.gamma(4.0, 0.25, k)
        kind = i % 10
        if kind == 1:
            g[rng.integers(k)] = -1e-9  # a negative bin with weight: fit_gd_n0 refuses
        elif kind == 2:
            g[:] = 0.0  # all zero
        elif kind == 3:
            g = POOL_N ** 8.0 * 1e-6  # rising steeply: the waviness has no root in [0, 6]
        elif kind == 4:
            w[:] = 0.0
            w[rng.choice(k, size=2, replace=False)] = 1.0  # two bins only
        elif kind == 5:
            g[rng.integers(k)] = np.inf
        elif kind == 6:
            w[rng.integers(k)] = np.inf  # an infinite weight: the dof are no longer all positive and finite
        elif kind == 7:
            g = np.where(POOL_N < 0.05, 5e-324, 0.0)  # positive, but Gd(n0) underflows to 0: iso_class refuses it
            w[POOL_N < 0.05] = rng.uniform(1.0, 2.0)
        with np.errstate(invalid="ignore"):  # inf * 0 where that bin has no weight
            yield w, w * g


def test_the_compiled_fit_equals_iso8608s():
    rng = np.random.default_rng(8608)
    seen = set()
    for w, ws in cases(rng, 400):
        status, g0, wav, lo, hi = pooled_fit.fit_pooled(POOL_N, w, ws)
        r_status, r_g0, r_wav, r_band = reference(w, ws)
        assert status == r_status
        seen.add((status, r_wav is None))
        if r_band is None:
            assert np.isnan(lo) and np.isnan(hi)
        else:
            assert (lo, hi) == r_band
        if status == pooled_fit.FIT_OK:
            assert g0 == pytest.approx(r_g0, rel=1e-12)
            assert iso8608.iso_class(g0) == iso8608.iso_class(r_g0)
            if r_wav is None:
                assert np.isnan(wav)
            else:
                assert wav == pytest.approx(r_wav, abs=2e-10)  # brentq's xtol is 1e-10
    # every outcome was met: fitted with and without a waviness, a failed fit, too few bins
    assert {(0, False), (0, True), (1, True), (2, True)} <= seen
