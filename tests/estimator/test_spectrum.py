"""Tests of ``estimator.spectrum``: the Welch PSD recovers a known injected spectrum.

Every road here is a Gaussian random profile made by ``synthesize_profile``
(random complex Gaussian coefficients), so its true PSD is known exactly
and its periodogram statistics are those of a real Gaussian road. The
tolerances come from the measured spread over the realisations (a standard
error), plus, where stated, a small systematic allowance measured once with
many more roads.
"""

from __future__ import annotations

import numpy as np
import pytest

from estimator.iso8608 import ISO8608_BAND_CYCLES_PER_M, class_mean_gd_n0_m3, displacement_psd_m3
from estimator.spectrum import (
    SpatialPsd,
    SpectrumError,
    log_grid_edges,
    synthesize_profile,
    to_log_grid,
    welch_displacement_psd,
    welch_equivalent_dof,
)

DX_M = 0.05            # 5 cm grid, as method.md section 3 ("a few cm")
ROAD_M = 1000.0        # 1 km drives
SEGMENT_M = 100.0      # resolution 0.01 cycles/m, 19 segments -> nu = 34


def _welch_ratios(gd_n0_m3, waviness, n_roads, seed, *, prewhiten=True):
    """Welch estimate over true PSD, one row per road, and the PSD object of the last road."""
    truth = lambda n: displacement_psd_m3(n, gd_n0_m3, waviness)  # noqa: E731 - a PSD, one expression
    rows = []
    for i in range(n_roads):
        z = synthesize_profile(truth, ROAD_M, DX_M, rng=seed + i)
        psd = welch_displacement_psd(z, DX_M, segment_length_m=SEGMENT_M, prewhiten=prewhiten)
        rows.append(psd.gd_m3[1:] / truth(psd.n_cycles_per_m[1:]))
    return np.array(rows), psd


@pytest.mark.parametrize("waviness", [2.0, 3.0])
@pytest.mark.parametrize("letter", ["A", "C", "E"])
def test_welch_recovers_injected_iso_spectrum(letter, waviness):
    gd_n0 = class_mean_gd_n0_m3(letter)
    ratios, psd = _welch_ratios(gd_n0, waviness, 40, seed=100 * "ACE".index(letter) + int(10 * waviness))
    n = psd.n_cycles_per_m[1:]
    lo, hi = psd.n_min_resolved_cycles_per_m, ISO8608_BAND_CYCLES_PER_M[1]
    for centre in 2.0 ** np.arange(-5, 2):  # octaves 1/32 ... 2 cycles/m, inside the resolved band
        sel = (n >= max(centre / np.sqrt(2), lo)) & (n < min(centre * np.sqrt(2), hi))
        per_road = ratios[:, sel].mean(axis=1)
        mean, se = per_road.mean(), per_road.std(ddof=1) / np.sqrt(per_road.size)
        # 4 standard errors of the measured spread, plus 4 % for the systematic
        # excess of the 3rd-5th bins of a w = 3 road (+4 % at most, measured with 300 roads).
        assert abs(mean - 1.0) < 4 * se + 0.04, (letter, waviness, centre, mean, se)


def test_welch_bin_spread_matches_welch_dof():
    # Each bin is ~ S chi2_nu / nu: relative variance 2 / nu with Welch's nu
    # (Hamming, 50 % overlap, 19 segments: nu = 34.4). 100 roads x 250 bins
    # (neighbours correlated, ~14000 independent values): the pooled variance
    # is known to about 2 %. Ignoring the overlap correlation (nu = 2 K = 38)
    # would be 10 % off, outside the 5 % allowed.
    ratios, psd = _welch_ratios(256e-6, 2.0, 100, seed=7)
    band = slice(10, 260)
    measured = ratios[:, band].var()
    assert psd.n_segments == 19 and psd.dof[5] == pytest.approx(34.43, abs=0.01)
    assert measured == pytest.approx(2.0 / psd.dof[5], rel=0.05)
    assert measured != pytest.approx(2.0 / (2.0 * psd.n_segments), rel=0.05)


def test_plain_welch_overestimates_steep_road_prewhitened_does_not():
    # The reason for prewhitening (welch_displacement_psd docstring): Hamming
    # side-lobe leakage on a w = 3 road. 20 roads give the mean at the top of
    # the ISO band to about +-2 %.
    plain, psd = _welch_ratios(256e-6, 3.0, 20, seed=11, prewhiten=False)
    white, _ = _welch_ratios(256e-6, 3.0, 20, seed=11, prewhiten=True)
    top = (psd.n_cycles_per_m[1:] > 2.0) & (psd.n_cycles_per_m[1:] <= 2.83)
    assert plain[:, top].mean() > 1.5
    assert white[:, top].mean() == pytest.approx(1.0, abs=0.03)


def test_absolute_units_integral_is_variance():
    # White profile: variance sigma^2 spread over 0 ... 1/(2 dx): integral Gd dn = sigma^2.
    # 20000 samples give the sample variance to 1 %, the trapezoid rule is exact for a flat PSD.
    rng = np.random.default_rng(3)
    z = rng.normal(0.0, 0.01, 20000)
    psd = welch_displacement_psd(z, DX_M, segment_length_m=50.0, prewhiten=False)
    assert np.trapezoid(psd.gd_m3, psd.n_cycles_per_m) == pytest.approx(z.var(), rel=0.02)
    assert np.median(psd.gd_m3[1:-1]) == pytest.approx(1e-4 * 2 * DX_M, rel=0.05)


def test_absolute_units_band_limited_road():
    # A road with Gd = 1e-5 (n / 0.1)^-2 m^3 between 0.1 and 2 cycles/m only:
    # integral = 1e-5 * 0.1^2 * (1/0.1 - 1/2) = 9.5e-7 m^2. Variance of the
    # synthesised profile and integral of its Welch PSD (prewhitened) agree
    # with it; 10 roads average the realisation spread (4 % each) to ~1.5 %.
    band = lambda n: np.where((n >= 0.1) & (n <= 2.0), 1e-5 * (n / 0.1) ** -2, 0.0)  # noqa: E731 - a PSD, one expression
    expected = 1e-5 * 0.1**2 * (1 / 0.1 - 1 / 2.0)
    var, integral = [], []
    for i in range(10):
        z = synthesize_profile(band, ROAD_M, DX_M, rng=40 + i)
        psd = welch_displacement_psd(z, DX_M, segment_length_m=SEGMENT_M)
        var.append(z.var())
        integral.append(np.sum(psd.gd_m3) * (psd.n_cycles_per_m[1] - psd.n_cycles_per_m[0]))
    assert np.mean(var) == pytest.approx(expected, rel=0.05)
    # the window smears the band edges but conserves the total to within the spread
    assert np.mean(integral) == pytest.approx(expected, rel=0.05)


def test_synthesis_has_random_amplitudes():
    # A raw periodogram of a Gaussian process is exponential: mean S, variance S^2.
    # Deterministic amplitudes (random phase only) would give variance 0.
    truth = lambda n: np.full_like(n, 2e-6)  # noqa: E731 - a PSD, one expression
    z = synthesize_profile(truth, 200.0, DX_M, rng=5)
    n_samples = z.size
    periodogram = np.abs(np.fft.rfft(z)[1:-1]) ** 2 * 2 * DX_M / n_samples
    ratio = periodogram / 2e-6
    assert ratio.mean() == pytest.approx(1.0, abs=0.05)      # 2000 bins: SE 2 %
    assert ratio.var() == pytest.approx(1.0, abs=0.15)       # SE of the variance ~ 5 %
    assert z.size == 4000 and z.var() == pytest.approx(2e-6 * 10.0, rel=0.1)


def test_equivalent_dof_limits():
    assert welch_equivalent_dof(1, 1000, 500) == pytest.approx(2.0)
    # Without overlap the segments are independent: nu = 2 K exactly.
    assert welch_equivalent_dof(10, 1000, 0) == pytest.approx(20.0)
    # Hamming at 50 % overlap: sum w[m] w[m + N/2] / sum w^2 = 0.2338 (computed from
    # the window's definition, 0.54 - 0.46 cos), Welch's rho(1) is its square; only
    # the next segment overlaps, so K -> inf gives nu / K = 2 / (1 + 2 rho(1)) = 1.803.
    assert welch_equivalent_dof(10000, 1000, 500) / 10000 == pytest.approx(2 / (1 + 2 * 0.2338**2), rel=1e-3)


def test_log_grid_mean_and_dof():
    # Band means are unbiased and their spread matches the reported dof, which
    # accounts for the 0.39 correlation of neighbouring Hamming bins (plain
    # summing of dof would claim 1.8 x too many). 150 roads: the variance is
    # known to ~12 % per bin, ~3 % pooled over the bins.
    truth = lambda n: displacement_psd_m3(n, 256e-6)  # noqa: E731 - a PSD, one expression
    edges = log_grid_edges(0.03, 2.83, 3)
    values = []
    for i in range(150):
        psd = welch_displacement_psd(synthesize_profile(truth, ROAD_M, DX_M, rng=900 + i), DX_M,
                                     segment_length_m=SEGMENT_M)
        grid = to_log_grid(psd, edges)
        values.append(grid.gd_m3)
    values = np.array(values)
    n = psd.n_cycles_per_m
    expected = np.array([truth(n[(n >= a) & (n < b)]).mean() for a, b in zip(edges[:-1], edges[1:], strict=False)])
    rel = values / expected
    assert np.all(np.abs(rel.mean(axis=0) - 1.0) < 0.06)
    assert np.mean(rel.var(axis=0, ddof=1) * grid.dof / 2.0) == pytest.approx(1.0, abs=0.08)
    assert grid.n_bins.sum() == np.count_nonzero((n >= edges[0]) & (n < edges[-1]))
    naive = np.array([psd.dof[(n >= a) & (n < b)].sum() for a, b in zip(edges[:-1], edges[1:], strict=False)])
    assert np.all(grid.dof[grid.n_bins >= 4] < 0.7 * naive[grid.n_bins >= 4])


def test_log_grid_empty_bins_are_nan_with_zero_dof():
    psd = welch_displacement_psd(np.random.default_rng(0).normal(size=4000), DX_M, segment_length_m=20.0)
    grid = to_log_grid(psd, [0.001, 0.002, 0.1, 1.0])
    assert np.isnan(grid.gd_m3[0]) and grid.n_bins[0] == 0 and grid.dof[0] == 0.0
    assert np.all(grid.n_bins[1:] > 0)


def test_result_is_frozen_and_described():
    psd = welch_displacement_psd(np.random.default_rng(0).normal(size=4000), DX_M, segment_length_m=20.0)
    assert isinstance(psd, SpatialPsd)
    assert psd.n_segments == 19 and psd.nperseg == 400 and psd.overlap == 0.5
    assert psd.n_cycles_per_m[-1] == pytest.approx(1 / (2 * DX_M))
    assert psd.n_min_resolved_cycles_per_m == pytest.approx(3 / 20.0)
    with pytest.raises(AttributeError):
        psd.n_segments = 3


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(spacing_m=0.0), "spacing_m"),
        (dict(spacing_m=-0.05), "spacing_m"),
        (dict(spacing_m=float("nan")), "spacing_m"),
        (dict(segment_length_m=0.0), "segment_length_m"),
        (dict(segment_length_m=1000.0), "segment_length_m"),
        (dict(overlap=1.0), "overlap"),
        (dict(overlap=-0.1), "overlap"),
    ],
)
def test_welch_rejects_bad_arguments(kwargs, match):
    args = dict(elevation_m=np.zeros(1000), spacing_m=DX_M, segment_length_m=10.0) | kwargs
    with pytest.raises(SpectrumError, match=match):
        welch_displacement_psd(args.pop("elevation_m"), args.pop("spacing_m"), **args)


def test_welch_rejects_nan_and_names_it():
    z = np.zeros(1000)
    z[17] = np.nan
    with pytest.raises(ValueError, match=r"elevation_m must be finite, nan was given at index 17"):
        welch_displacement_psd(z, DX_M, segment_length_m=10.0)
    with pytest.raises(SpectrumError, match="one-dimensional"):
        welch_displacement_psd(np.zeros((10, 100)), DX_M, segment_length_m=1.0)


def test_grid_and_synthesis_reject_bad_arguments():
    psd = welch_displacement_psd(np.zeros(1000), DX_M, segment_length_m=10.0)
    with pytest.raises(SpectrumError, match="edges_cycles_per_m"):
        to_log_grid(psd, [1.0, 0.5])
    with pytest.raises(SpectrumError, match="edges_cycles_per_m"):
        to_log_grid(psd, [0.0, 0.5])
    with pytest.raises(SpectrumError, match="n_max_cycles_per_m"):
        log_grid_edges(1.0, 0.5)
    with pytest.raises(SpectrumError, match="spacing_m"):
        synthesize_profile(lambda n: n, 100.0, 0.0)
    with pytest.raises(SpectrumError, match="gd_func"):
        synthesize_profile(lambda n: -n, 100.0, DX_M)


def test_to_log_grid_batch_is_to_log_grid_row_by_row_bit_for_bit():
    """Each row of the batch equals to_log_grid of that row's used bins, and does not depend on its batch."""
    from estimator import spectrum
    from estimator.pool_grid import POOL_GRID_EDGES

    rng = np.random.default_rng(0)
    z = rng.normal(0, 0.01, (6, 2000))
    psd = spectrum.welch_displacement_psd_batch(z, 0.05, segment_length_m=50.0)
    use = rng.uniform(size=psd.gd_m3.shape) < 0.8
    mean, counts, dof = spectrum.to_log_grid_batch(psd, use, POOL_GRID_EDGES)
    nu = np.broadcast_to(psd.dof, psd.n_cycles_per_m.shape)
    for i in range(z.shape[0]):
        sel = use[i]
        one = spectrum.SpatialPsd(psd.n_cycles_per_m[sel], psd.gd_m3[i][sel], psd.n_segments, nu[sel], psd.spacing_m,
                                  psd.segment_length_m, psd.overlap, psd.n_min_resolved_cycles_per_m)
        ref = spectrum.to_log_grid(one, POOL_GRID_EDGES)
        assert np.array_equal(ref.gd_m3, mean[i], equal_nan=True)
        assert np.array_equal(ref.n_bins, counts[i]) and np.array_equal(ref.dof, dof[i])
        alone = spectrum.SpatialPsd(psd.n_cycles_per_m, psd.gd_m3[i:i + 1], psd.n_segments, psd.dof, psd.spacing_m,
                                    psd.segment_length_m, psd.overlap, psd.n_min_resolved_cycles_per_m)
        assert np.array_equal(spectrum.to_log_grid_batch(alone, use[i:i + 1], POOL_GRID_EDGES)[0][0], mean[i],
                              equal_nan=True)
