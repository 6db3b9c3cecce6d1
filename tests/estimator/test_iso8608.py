"""Tests of ``estimator.iso8608``: class table, unbiased fits, octave bands.

Authorities: the class table of method.md section 4 (ISO 8608, 1e-6 m^3),
the printed columns of thesis figure 3.10 (whose row labels are shifted),
and, for the fits, synthetic Gaussian roads of known ``Gd(n0)`` and ``w``
(``estimator.spectrum.synthesize_profile``), estimated with the project's
Welch PSD. Tolerances on Monte Carlo means are a few standard errors of the
measured spread (the SE is printed in each assertion message).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import special

from estimator.iso8608 import (
    ISO8608_BAND_CYCLES_PER_M,
    ISO8608_CLASSES,
    N0_CYCLES_PER_M,
    OCTAVE_CENTRES_CYCLES_PER_M,
    GdFit,
    Iso8608Error,
    class_index,
    class_mean_gd_n0_m3,
    displacement_psd_m3,
    fit_free_waviness,
    fit_gd_n0,
    fit_log_least_squares,
    iso_class,
    octave_bands,
    octave_class_table,
    temporal_psd,
)
from estimator.spectrum import synthesize_profile, welch_displacement_psd

DX_M = 0.05
N_ROADS = 200

# ---------------------------------------------------------------- class table


def test_class_table_matches_method_md():
    # method.md section 4, in 1e-6 m^3 ("-" for A's lower and H's upper limit).
    lower = [None, 32, 128, 512, 2048, 8192, 32768, 131072]
    mean = [16, 64, 256, 1024, 4096, 16384, 65536, 262144]
    upper = [32, 128, 512, 2048, 8192, 32768, 131072, None]
    assert [c.letter for c in ISO8608_CLASSES] == list("ABCDEFGH")
    for c, lo, m, hi in zip(ISO8608_CLASSES, lower, mean, upper, strict=False):
        assert c.mean_gd_n0_m3 == pytest.approx(m * 1e-6, rel=1e-12)
        assert c.lower_gd_n0_m3 == (0.0 if lo is None else pytest.approx(lo * 1e-6, rel=1e-12))
        assert c.upper_gd_n0_m3 == (np.inf if hi is None else pytest.approx(hi * 1e-6, rel=1e-12))
    for a, b in zip(ISO8608_CLASSES[:-1], ISO8608_CLASSES[1:], strict=False):
        assert a.upper_gd_n0_m3 == b.lower_gd_n0_m3          # contiguous
        assert b.mean_gd_n0_m3 == pytest.approx(4 * a.mean_gd_n0_m3)
    assert N0_CYCLES_PER_M == 0.1 and ISO8608_BAND_CYCLES_PER_M == (0.011, 2.83)


def test_iso_class_boundaries_and_extremes():
    assert iso_class(16e-6) == "A"
    assert iso_class(np.nextafter(32e-6, 0)) == "A"
    assert iso_class(32e-6) == "B"                  # a boundary goes to the rougher class
    assert iso_class(511e-6) == "C" and iso_class(512e-6) == "D"
    assert iso_class(1e-15) == "A"                  # A has no lower limit
    assert iso_class(131072e-6) == "H" and iso_class(10.0) == "H"   # H has no upper limit
    for c in ISO8608_CLASSES:
        assert iso_class(c.mean_gd_n0_m3) == c.letter
    got = iso_class([[16e-6, 64e-6], [300e-6, 1.0]])
    assert got.shape == (2, 2) and got.tolist() == [["A", "B"], ["C", "H"]]


@pytest.mark.parametrize("bad", [0.0, -1e-6, np.nan, np.inf])
def test_iso_class_rejects_non_positive_and_nan(bad):
    with pytest.raises(Iso8608Error, match="gd_n0_m3 must be positive and finite"):
        iso_class(bad)
    with pytest.raises(ValueError, match="index 1"):
        iso_class([1e-4, bad])


def test_class_index_and_mean():
    assert [class_index(x) for x in "ABCDEFGH"] == list(range(8))
    assert class_index("d") == 3
    assert class_mean_gd_n0_m3("C") == pytest.approx(256e-6)
    assert class_mean_gd_n0_m3("H") == pytest.approx(262144e-6)
    for bad in ["I", "", "AB", 3, None]:
        with pytest.raises(Iso8608Error, match="letter must be one of A-H"):
            class_index(bad)


# ------------------------------------------------------- octave bands (fig 3.10)


def test_octave_table_reproduces_thesis_figure_3_10_columns():
    # Values printed in thesis figure 3.10 (1e-6 m^3, rounded as printed),
    # with the row label the thesis gives and the class it really is. The
    # definition: limit(n_c) = limit(n0) (n_c / 0.1)^-2, e.g. C upper at 0.25:
    # 512e-6 * 2.5^-2 = 81.92e-6 m^3.
    table = octave_class_table()
    col = {nc: j for j, nc in enumerate(OCTAVE_CENTRES_CYCLES_PER_M)}
    printed = [
        # (thesis row label, true class, key, n_c, printed value)
        ("D Upper", "C", "upper", 0.25, 81.92),
        ("D Upper", "C", "upper", 1 / 128, 83886),
        ("A Mean", "A", "mean", 1 / 128, 2621),
        ("C Upper", "B", "upper", 0.5, 5.12),
        ("E Mean", "E", "mean", 0.0625, 10485.8),
        ("D Upper", "C", "upper", 4.0, 0.320),
        ("F Upper", "D", "upper", 4.0, 1.280),
        ("F Upper", "F", "upper", 4.0, 20.480),
        ("F Upper", "F", "upper", 1 / 128, 5368709),
    ]
    for label, letter, key, nc, value in printed:
        got = table[letter][key][col[nc]] * 1e6
        # the thesis prints 3-7 significant digits: 0.05 % covers its rounding
        assert got == pytest.approx(value, rel=5e-4), (label, letter, key, nc)
    assert 512e-6 * (0.25 / 0.1) ** -2 == pytest.approx(81.92e-6)
    assert table["C"]["upper"][col[0.25]] == pytest.approx(81.92e-6, rel=1e-12)
    assert np.all(np.isinf(table["H"]["upper"])) and np.all(table["A"]["lower"] == 0.0)


def test_octave_band_of_exact_w2_road_is_its_centre_value():
    # For w = 2 the mean of evenly spaced bins over [n_c/sqrt2, n_c sqrt2) is
    # Gd(n_c) (1/(ab) = 1/n_c^2), up to the bin discretisation (0.001 cycles/m here).
    n = np.arange(1, 6000) * 0.001
    bands = octave_bands(n, displacement_psd_m3(n, 256e-6))
    by_centre = {b.n_c_cycles_per_m: b for b in bands}
    for nc in (1 / 32, 0.25, 2.0):
        b = by_centre[nc]
        assert b.complete and b.iso_class == "C"
        assert b.gd_m3 == pytest.approx(float(displacement_psd_m3(nc, 256e-6)), rel=0.03 if nc < 0.1 else 2e-3)


def test_octave_bands_limits_against_shifted_class_limits():
    # A flat PSD of 50e-6 m^3 is classed per band against limits scaled by
    # (n_c / 0.1)^-2: at 0.25 cycles/m (x 0.16) C spans 20.48-81.92e-6, at
    # 1 cycle/m (x 0.01) E spans 20.48-81.92e-6, at 4 cycles/m (x 6.25e-4) H
    # starts at 81.92e-6 and G spans 20.48-81.92e-6.
    n = np.arange(1, 2000) * 0.005
    bands = {b.n_c_cycles_per_m: b for b in octave_bands(n, np.full(n.size, 50e-6))}
    table = octave_class_table()
    for nc, letter in ((0.25, "C"), (1.0, "E"), (4.0, "G")):
        j = OCTAVE_CENTRES_CYCLES_PER_M.index(nc)
        assert table[letter]["lower"][j] == pytest.approx(20.48e-6)
        assert table[letter]["upper"][j] == pytest.approx(81.92e-6)
        assert bands[nc].iso_class == letter


def test_octave_bands_mark_uncovered_and_partial_bands():
    n = np.arange(1, 1000) * 0.01   # 0.01 ... 9.99 cycles/m
    bands = octave_bands(n, displacement_psd_m3(n, 256e-6), band=(0.03, 2.83))
    first = bands[0]   # 1/128: [0.0055, 0.011) holds no bin inside the band
    assert first.n_bins == 0 and first.iso_class is None and np.isnan(first.gd_m3) and not first.complete
    partial = bands[2]  # 1/32: [0.022, 0.044), band starts at 0.03
    assert partial.n_bins == 2 and not partial.complete and partial.iso_class is not None
    assert all(b.complete for b in bands[3:9])
    assert len(bands) == len(OCTAVE_CENTRES_CYCLES_PER_M)


def test_octave_bands_on_synthetic_class_c_road_are_mostly_c():
    # A class-C road (geometric mean, a factor 2 from either limit) through the
    # Welch estimate: 5 roads x 7 resolved octaves; a band mean of >= 2 Welch
    # bins is within +-40 % of the truth with overwhelming probability
    # (relative SD 24 % per bin), so nearly all must be C.
    truth = lambda n: displacement_psd_m3(n, 256e-6)  # noqa: E731 - a PSD, one expression
    classes = []
    for i in range(5):
        psd = welch_displacement_psd(synthesize_profile(truth, 2000.0, DX_M, rng=300 + i), DX_M,
                                     segment_length_m=200.0)
        band = (psd.n_min_resolved_cycles_per_m, ISO8608_BAND_CYCLES_PER_M[1])
        classes += [b.iso_class for b in octave_bands(psd.n_cycles_per_m, psd.gd_m3, band=band) if b.complete]
    assert len(classes) == 5 * 7  # 1/32 ... 2 cycles/m are complete for 200 m segments
    assert classes.count("C") >= 0.9 * len(classes), classes


# ------------------------------------------------------------------ the fits


def _welch_fits(gd_n0_m3, waviness, road_m, segment_m, seed):
    """Fit ratios (estimate / truth) and waviness over N_ROADS synthetic roads."""
    truth = lambda n: displacement_psd_m3(n, gd_n0_m3, waviness)  # noqa: E731 - a PSD, one expression
    out = {k: [] for k in ("log_ls", "log_ls_corrected", "whittle", "free", "free_w", "log_ls_free")}
    for i in range(N_ROADS):
        psd = welch_displacement_psd(synthesize_profile(truth, road_m, DX_M, rng=seed + i), DX_M,
                                     segment_length_m=segment_m)
        band = (max(ISO8608_BAND_CYCLES_PER_M[0], psd.n_min_resolved_cycles_per_m), ISO8608_BAND_CYCLES_PER_M[1])
        a = (psd.n_cycles_per_m, psd.gd_m3)
        out["log_ls"].append(fit_log_least_squares(*a, band=band, waviness=waviness).gd_n0_m3 / gd_n0_m3)
        out["log_ls_corrected"].append(
            fit_log_least_squares(*a, band=band, waviness=waviness, dof=psd.dof).gd_n0_m3 / gd_n0_m3)
        out["whittle"].append(fit_gd_n0(*a, band=band, waviness=waviness, dof=psd.dof).gd_n0_m3 / gd_n0_m3)
        free = fit_free_waviness(*a, band=band, dof=psd.dof)
        out["free"].append(free.gd_n0_m3 / gd_n0_m3)
        out["free_w"].append(free.waviness)
        out["log_ls_free"].append(fit_log_least_squares(*a, band=band).gd_n0_m3 / gd_n0_m3)
    return {k: np.array(v) for k, v in out.items()}, psd


def _mean_se(x):
    return x.mean(), x.std(ddof=1) / np.sqrt(x.size)


def test_log_fit_is_biased_low_and_whittle_fit_is_not():
    # 200 m of road in 50 m segments: 7 segments, nu = 12.8 per bin. The log
    # fit's expected ratio is exp(psi(nu/2)) / (nu/2) = 0.923 (7.7 % low, inside
    # the 6-16 % of method.md); measured SE of each mean ~0.35 %, so the
    # 2 % allowed for the unbiased fits is ~6 SE, and a bias the size of the
    # log fit's (7.7 %) would fail them by > 20 SE.
    r, psd = _welch_fits(256e-6, 2.0, 200.0, 50.0, seed=10_000)
    nu = psd.dof[5]
    assert psd.n_segments == 7 and nu == pytest.approx(12.8, abs=0.05)
    predicted = np.exp(special.digamma(nu / 2)) / (nu / 2)
    m, se = _mean_se(r["log_ls"])
    assert m < 0.94, (m, se)
    assert m == pytest.approx(predicted, abs=max(4 * se, 0.01)), (m, se, predicted)
    for key in ("whittle", "log_ls_corrected"):
        m, se = _mean_se(r[key])
        assert abs(m - 1.0) < 0.02, (key, m, se)


@pytest.mark.parametrize("waviness", [2.0, 2.5, 3.0])
def test_free_waviness_fit_is_unbiased_and_recovers_w(waviness):
    # 1 km of road in 100 m segments (nu = 34): free-fit Gd(n0) has a relative
    # SD of ~6 % per road (it is extrapolated from the bins' centre near 1
    # cycle/m down to n0 = 0.1), so the mean of 200 has an SE of ~0.4 %; 2.5 %
    # allowed is ~6 SE (measured means +0.6 to +1.0 %: the small-sample excess
    # of a log-scale extrapolation). w has an SD of 0.021 per road, SE 0.0015;
    # 0.01 allowed (measured mean excess +0.002-0.003 for every w).
    r, _ = _welch_fits(1024e-6, waviness, 1000.0, 100.0, seed=20_000 + int(100 * waviness))
    m, se = _mean_se(r["free"])
    assert abs(m - 1.0) < 0.025, (m, se)
    mw, sew = _mean_se(r["free_w"])
    assert mw == pytest.approx(waviness, abs=0.01), (mw, sew)
    m, se = _mean_se(r["whittle"])
    assert abs(m - 1.0) < 0.02, (m, se)
    m, se = _mean_se(r["log_ls"])   # still ~3 % low at nu = 34 (predicted 0.970)
    assert m < 0.985, (m, se)


def test_fits_exact_on_noise_free_power_law():
    n = np.linspace(0.01, 3.0, 300)
    for w in (1.5, 2.0, 3.2):
        gd = displacement_psd_m3(n, 700e-6, w)
        free = fit_free_waviness(n, gd)
        assert free.gd_n0_m3 == pytest.approx(700e-6, rel=1e-8) and free.waviness == pytest.approx(w, abs=1e-8)
        ls = fit_log_least_squares(n, gd)
        assert ls.gd_n0_m3 == pytest.approx(700e-6, rel=1e-8) and ls.waviness == pytest.approx(w, abs=1e-8)
    fixed = fit_gd_n0(n, displacement_psd_m3(n, 700e-6))
    assert isinstance(fixed, GdFit)
    assert fixed.gd_n0_m3 == pytest.approx(700e-6, rel=1e-12) and fixed.iso_class == "D"
    assert fixed.waviness == 2.0 and fixed.method == "whittle"
    assert fixed.n_min_cycles_per_m >= 0.011 and fixed.n_max_cycles_per_m <= 2.83
    assert fixed.n_bins == np.count_nonzero((n >= 0.011) & (n <= 2.83))
    with pytest.raises(AttributeError):
        fixed.gd_n0_m3 = 1.0


def test_fit_class_changes_with_waviness_but_fixed_fit_is_iso():
    # A w = 2.6 road: the w = 2 fit (ISO's) and the free fit give different
    # classes, as method.md warns for real roads. The free fit returns the true
    # 300e-6 (C); the w = 2 fit averages P (n/n0)^2 = 300e-6 (n/n0)^-0.6 over
    # bins that are mostly above n0, so it lands in B.
    n = np.linspace(0.02, 2.0, 200)
    gd = displacement_psd_m3(n, 300e-6, 2.6)
    assert fit_free_waviness(n, gd).iso_class == "C"
    expected = 300e-6 * np.mean((n / 0.1) ** -0.6)
    fixed = fit_gd_n0(n, gd)
    assert fixed.gd_n0_m3 == pytest.approx(expected, rel=1e-12) and fixed.iso_class == "B"


def test_dof_weights_the_whittle_fit():
    n = np.array([0.1, 0.2])
    gd = displacement_psd_m3(n, 100e-6) * np.array([1.0, 2.0])   # second bin 2x high
    assert fit_gd_n0(n, gd).gd_n0_m3 == pytest.approx(150e-6)
    assert fit_gd_n0(n, gd, dof=[3.0, 1.0]).gd_n0_m3 == pytest.approx(125e-6)


@pytest.mark.parametrize("fit", [fit_gd_n0, fit_free_waviness, fit_log_least_squares])
def test_fit_errors_name_the_argument(fit):
    n = np.linspace(0.0, 3.0, 301)
    gd = displacement_psd_m3(np.maximum(n, 1e-3), 256e-6)
    with pytest.raises(Iso8608Error, match=r"band=\(5, 8\) cycles/m holds no PSD bins"):
        fit(n, gd, band=(5.0, 8.0))
    with pytest.raises(Iso8608Error, match="band must satisfy"):
        fit(n, gd, band=(2.0, 1.0))
    bad = gd.copy()
    bad[40] = np.nan
    with pytest.raises(Iso8608Error, match="gd_m3 must be finite and non-negative.*index 40"):
        fit(n, bad)
    with pytest.raises(Iso8608Error, match="equal length"):
        fit(n, gd[:-1])
    with pytest.raises(Iso8608Error, match="dof must be positive"):
        fit(n, gd, dof=0.0)
    with pytest.raises(Iso8608Error, match="zero|positive"):
        fit(n, np.zeros_like(gd))


def test_free_fit_needs_two_frequencies_and_a_power_law():
    with pytest.raises(Iso8608Error, match="at least 2"):
        fit_free_waviness([0.1], [1e-4])
    n = np.linspace(0.02, 2.0, 100)
    with pytest.raises(Iso8608Error, match="waviness_bounds"):
        fit_free_waviness(n, 1e-6 * n**2)    # rising PSD: w = -2, not a road
    assert fit_gd_n0([0.1], [1e-4]).gd_n0_m3 == pytest.approx(1e-4)


# ------------------------------------------------------------ temporal view


def test_temporal_psd_thesis_eq_3_7():
    # eq. 3.7: G(f) = Gd(n)/v = Gd(n0) n0^2 v / f^2 for w = 2.
    n = np.linspace(0.05, 2.0, 400)
    gd = displacement_psd_m3(n, 256e-6)
    f, g = temporal_psd(n, gd, 25.0)
    assert np.allclose(f, 25.0 * n)
    assert np.allclose(g, 256e-6 * 0.1**2 * 25.0 / f**2, rtol=1e-12)
    assert np.trapezoid(g, f) == pytest.approx(np.trapezoid(gd, n), rel=1e-12)   # same variance
    for bad in (0.0, -3.0, np.nan):
        with pytest.raises(Iso8608Error, match="speed_mps must be positive"):
            temporal_psd(n, gd, bad)
