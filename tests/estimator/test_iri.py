"""IRI (ASTM E1926) against WTP-46, the michalsorel/iri output, a per-step
reference loop and the Golden Car's frequency response.

Data: ``tests/data`` (its PROVENANCE.md gives each file's source, licence
and what it reproduces).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from estimator.iri import (
    GOLDEN_CAR,
    ProfileError,
    cumulative_iri_m_per_km,
    golden_car_slope_gain,
    iri_from_psd_m_per_km,
    iri_intervals_m_per_km,
    iri_m_per_km,
)
from estimator.profile_io import load_profile, resample_uniform

DATA = Path(__file__).resolve().parents[1] / "data"
WTP46 = DATA / "sayers-wtp46-reference"
SOREL = DATA / "michalsorel-iri"


# --------------------------------------------------------------------------
# A slow, obviously correct Golden Car: one Python step per sample, written
# from the published equations without using estimator.iri's internals.
# --------------------------------------------------------------------------
def reference_rectified_slope(elevation_m, spacing_m, *, start=0, init_m=11.0):
    k1, k2, c, mu, v = 653.0, 63.3, 6.0, 0.15, 80.0 / 3.6  # WTP-46 eq. A-1, 80 km/h
    a = np.array([[0, 1, 0, 0], [-k2, -c, k2, c], [0, 0, 0, 1], [k2 / mu, c / mu, -(k1 + k2) / mu, -c / mu]])
    b = np.array([0, 0, 0, k1 / mu])
    s = scipy.linalg.expm(a * spacing_m / v)
    p = np.linalg.solve(a, (s - np.eye(4)) @ b)
    y = np.asarray(elevation_m, dtype=float)[start:]
    x = spacing_m * np.arange(y.size)
    slope0 = (np.interp(init_m, x, y) - y[0]) / init_m
    z = np.array([slope0, 0.0, slope0, 0.0])
    k = max(1, int(np.floor(0.25 / spacing_m + 0.5)))
    rs = []
    for i in range(y.size - k):
        z = s @ z + p * (y[i + k] - y[i]) / (k * spacing_m)
        rs.append(abs(z[0] - z[2]))
    return np.array(rs)


def wtp46_profile():
    _, elevation_m = load_profile(WTP46 / "wtp46_test_profile_0.25m.csv", elevation_unit="mm")
    return elevation_m


def sorel_profile(name):
    return load_profile(SOREL / name)


def random_phase_road(rng, n_points, spacing_m, gd_n0_m3, waviness=2.0, n0_cycles_per_m=0.1):
    """Gaussian-like road of PSD Gd(n0) (n/n0)^-w by random-phase inverse FFT.

    Each bin gets amplitude sqrt(2 Gd(n_k) dn), so ``int Gd dn`` is the
    variance (one-sided PSD, ISO 8608 convention).
    """
    n = np.fft.rfftfreq(n_points, spacing_m)
    gd = np.zeros_like(n)
    gd[1:] = gd_n0_m3 * (n[1:] / n0_cycles_per_m) ** -waviness
    spectrum = np.sqrt(2.0 * gd * n[1]) * np.exp(2j * np.pi * rng.random(n.size)) * n_points / 2.0
    spectrum[0] = 0.0
    return np.fft.irfft(spectrum, n_points)


# --------------------------------------------------------------------------
# Outside authorities
# --------------------------------------------------------------------------
def test_wtp46_cumulative_iri_all_120_values():
    """WTP-46 pp. 41-42 (Sayers, Gillespie & Paterson 1986): 120 cumulative IRI
    values of the 20 mm triangular bump, from 0.25 m to 30 m, as transcribed in
    gislas3/quartercar (``tests/data/sayers-wtp46-reference``).

    Tolerance 1e-4 m/km: the acceptance bound of method.md section 5 and
    PROVENANCE.md; the values are printed to 5 decimals, and the achieved
    error is 6.6e-6 m/km (the rounding plus the table's own computation).
    """
    table = np.loadtxt(WTP46 / "wtp46_test_profile_cumulative_iri.csv", delimiter=",", comments="#", skiprows=6)
    assert table.shape == (120, 2)
    length_m, expected = table[:, 0], table[:, 1]
    cumulative = cumulative_iri_m_per_km(wtp46_profile(), 0.25)
    steps = np.rint(length_m / 0.25).astype(int)
    got = cumulative[steps - 1]
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-4)
    assert np.max(np.abs(got - expected)) < 1e-5  # what is achieved: keep it
    # The whole-profile IRI of the first 30 m is the last tabulated value.
    assert iri_m_per_km(wtp46_profile()[:121], 0.25) == pytest.approx(2.04955, abs=1e-5)


def test_michalsorel_20m_intervals_reproduced():
    """``DERIVED_profile_1_iri20m_start478.5_sayers_method.csv``: IRI per 20 m
    from 478.5 m, computed by michalsorel/iri's own Sayers code (method 0 of
    ``iri.m``/``iri.py``; a regression reference, not a published truth).

    Their convention, read from that code: the car starts at 478.5 m (index
    2, the profile begins at 478.0 m), from the slope over 0.5 s at 80 km/h
    (11.11 m, linear interpolation) rather than ASTM's 11 m, and runs on
    across intervals; no 250 mm smoothing at 0.25 m spacing (as here, k = 1).
    With that convention all 27 values agree to 5e-5 m/km, the rounding of
    their 4 printed decimals (tolerance 6e-5 m/km). ASTM's 11 m misses the
    first interval by 5.8e-4 m/km (the start-up transient), hence the option.
    """
    table = np.loadtxt(SOREL / "DERIVED_profile_1_iri20m_start478.5_sayers_method.csv", delimiter=",", skiprows=1)
    _, elevation_m = sorel_profile("profile_1.txt")
    got = iri_intervals_m_per_km(elevation_m, 0.25, 20.0, start_index=2, initial_slope_length_m=80 / 3.6 * 0.5)
    assert got.shape == (27,)
    np.testing.assert_allclose(table[:, 0], 478.5 + 20.0 * np.arange(27))
    np.testing.assert_allclose(got, table[:, 2], rtol=0, atol=6e-5)

    astm = iri_intervals_m_per_km(elevation_m, 0.25, 20.0, start_index=2)
    error = np.abs(astm - table[:, 2])
    assert 3e-4 < error[0] < 1e-3  # the initial slope length shows in the first 20 m ...
    assert np.all(error[1:] < 2e-4)  # ... and fades after it


def test_profile_1_whole_iri_plausible():
    """544 m of a real road: the whole-profile IRI must be a finite value in
    the range of its own 20 m values (1.8-5.2 m/km) and near their mean: a
    run over the whole profile is the length-weighted mean of its pieces up to
    the start-up and the 9.5 m not covered by whole intervals."""
    table = np.loadtxt(SOREL / "DERIVED_profile_1_iri20m_start478.5_sayers_method.csv", delimiter=",", skiprows=1)
    _, elevation_m = sorel_profile("profile_1.txt")
    iri = iri_m_per_km(elevation_m, 0.25)
    assert np.isfinite(iri)
    assert table[:, 2].min() < iri < table[:, 2].max()
    assert iri == pytest.approx(table[:, 2].mean(), rel=0.03)


def test_profile_2_irregular_resampled_close_to_profile_1():
    """``profile_2.txt`` is ``profile_1`` linearly interpolated at irregular
    points (gaps 0.025-0.49 m) and rounded to 0.1 mm (checked: it matches
    ``np.interp`` of profile_1 to 5e-5 m). Resampled back on 0.25 m it loses
    the profile_1 vertices that fell inside the long gaps, which smooths the
    short waves: IRI 3.118 vs 3.335 m/km (-6.5 %), at the median spacing
    0.2395 m 3.114 m/km. Tolerance 8 %: that loss plus a margin; a wrong
    resampling (e.g. treating the points as uniform) is off by far more."""
    x1, y1 = sorel_profile("profile_1.txt")
    x2, y2 = sorel_profile("profile_2.txt")
    assert np.ptp(np.diff(x2)) > 0.4  # really irregular
    iri_1 = iri_m_per_km(y1, 0.25)
    for spacing_m in (0.25, None):
        xu, yu = resample_uniform(x2, y2, spacing_m)
        assert xu[0] == x2[0] and xu[-1] <= x2[-1]
        assert np.allclose(np.diff(xu), xu[1] - xu[0])
        iri_2 = iri_m_per_km(yu, xu[1] - xu[0])
        assert iri_2 == pytest.approx(iri_1, rel=0.08)


# --------------------------------------------------------------------------
# The fast filter against the per-step loop
# --------------------------------------------------------------------------
@pytest.mark.parametrize(
    "spacing_m, n_points, start, init_m",
    [
        (0.25, 3000, 0, 11.0),  # ASTM at the WTP-46 spacing, k = 1
        (0.05, 4000, 0, 11.0),  # k = 5 moving average
        (0.1, 3000, 7, 11.0),  # k = 3 (nint(2.5) = 3), a late start
        (0.3, 2000, 0, 80 / 3.6 * 0.5),  # off-grid initial slope length
    ],
)
def test_fast_matches_reference_loop(spacing_m, n_points, start, init_m):
    """Modal lfilter vs one Python step per sample, to 1e-9 relative, on random
    rough profiles with grade (so the initial slope is not zero)."""
    rng = np.random.default_rng(int(spacing_m * 1000) + n_points)
    elevation_m = 0.02 * np.arange(n_points) * spacing_m + np.cumsum(rng.normal(0.0, 2e-3, n_points))
    rs = reference_rectified_slope(elevation_m, spacing_m, start=start, init_m=init_m)
    expected_cumulative = 1000.0 * np.cumsum(rs) / np.arange(1, rs.size + 1)

    if start == 0:
        got = cumulative_iri_m_per_km(elevation_m, spacing_m, initial_slope_length_m=init_m)
        np.testing.assert_allclose(got, expected_cumulative, rtol=1e-9)
        whole = iri_m_per_km(elevation_m, spacing_m, initial_slope_length_m=init_m)
        assert whole == pytest.approx(expected_cumulative[-1], rel=1e-9)

    steps = int(round(20.0 / spacing_m))
    count = rs.size // steps
    expected_intervals = 1000.0 * rs[: count * steps].reshape(count, steps).mean(axis=1)
    got = iri_intervals_m_per_km(elevation_m, spacing_m, steps * spacing_m, start, initial_slope_length_m=init_m)
    np.testing.assert_allclose(got, expected_intervals, rtol=1e-9)


def test_chunked_run_carries_the_state(monkeypatch):
    """The filter runs in chunks; splitting must not change the result."""
    import estimator.iri as iri_module

    rng = np.random.default_rng(3)
    elevation_m = np.cumsum(rng.normal(0.0, 1e-3, 5000))
    whole = cumulative_iri_m_per_km(elevation_m, 0.1)
    monkeypatch.setattr(iri_module, "_CHUNK_STEPS", 777)
    np.testing.assert_allclose(cumulative_iri_m_per_km(elevation_m, 0.1), whole, rtol=1e-12)


def test_grade_does_not_change_iri():
    """The 11 m initial slope makes a constant grade invisible (WTP-46 p. 41)."""
    rng = np.random.default_rng(5)
    elevation_m = np.cumsum(rng.normal(0.0, 1e-3, 4000))
    graded_m = elevation_m + 0.05 * 0.25 * np.arange(4000)  # 5 % grade
    assert iri_m_per_km(graded_m, 0.25) == pytest.approx(iri_m_per_km(elevation_m, 0.25), rel=1e-9)


# --------------------------------------------------------------------------
# Frequency response and the PSD route
# --------------------------------------------------------------------------
def test_slope_gain_matches_state_space_and_the_time_run():
    """``golden_car_slope_gain`` against (i) ``C (sI - A)^-1 B`` from the
    published matrices and (ii) the IRI of a pure sinusoid: in steady state the
    output is ``a |H| sin``, whose mean absolute value is ``2/pi a |H|``. The
    time run (0.05 m, k = 5 moving average, zero-order hold of the slope)
    agrees with the continuous gain to 0.08 % up to 0.45 cycles/m and 0.25 %
    at 1 cycle/m (measured; the hold's error grows with n dx): tolerance 0.4 %."""
    k1, k2, c, mu, v = 653.0, 63.3, 6.0, 0.15, 80.0 / 3.6
    a = np.array([[0, 1, 0, 0], [-k2, -c, k2, c], [0, 0, 0, 1], [k2 / mu, c / mu, -(k1 + k2) / mu, -c / mu]])
    b = np.array([0, 0, 0, k1 / mu])
    n = np.geomspace(0.005, 5.0, 40)
    h_ss = np.array([np.array([1, 0, -1, 0]) @ np.linalg.solve(2j * np.pi * f * v * np.eye(4) - a, b) for f in n])
    expected = 2 * np.pi * n * np.abs(np.sinc(0.25 * n)) * np.abs(h_ss)
    np.testing.assert_allclose(golden_car_slope_gain(n), expected, rtol=1e-10)

    spacing_m, amplitude_m = 0.05, 1e-3
    x = np.arange(0.0, 2000.0, spacing_m)
    for f in (0.03, 0.054, 0.2, 0.45, 1.0):
        y = amplitude_m * np.sin(2 * np.pi * f * x)
        # Skip the first 500 m (the free response decays as exp(-0.117 x/m)).
        rs = cumulative_iri_m_per_km(y, spacing_m)
        cut = int(500.0 / spacing_m)
        steady = (rs[-1] * rs.size - rs[cut - 1] * cut) / (rs.size - cut)
        expected_iri = 1000.0 * 2 / np.pi * amplitude_m * golden_car_slope_gain(f)
        assert steady == pytest.approx(expected_iri, rel=4e-3), f


def test_w2_coefficient_from_the_psd_integral():
    """method.md section 5: IRI ~= 0.543 sqrt(Gd(n0) / 1e-6 m^3) for w = 2
    (computed there, not published). The integral over 1e-4-1e3 cycles/m on a
    fine log grid gives 0.54315; tolerance 5e-4, the half unit of the third
    decimal in which the number is stated."""
    n = np.geomspace(1e-4, 1e3, 20000)
    coefficient = iri_from_psd_m_per_km(n, 1e-6 * (n / 0.1) ** -2.0)
    assert coefficient == pytest.approx(0.543, abs=5e-4)
    # IRI scales with sqrt(Gd(n0)): class C (256e-6 m^3) is 16 times class A's 1e-6.
    assert iri_from_psd_m_per_km(n, 256e-6 * (n / 0.1) ** -2.0) == pytest.approx(16 * coefficient, rel=1e-12)


def test_w2_coefficient_on_synthetic_roads():
    """The same coefficient measured by driving the Golden Car over synthetic
    w = 2 roads (random-phase FFT, 0.05 m spacing, 2 km each, Gd(n0) from
    class A to E). Over 40 roads the per-road coefficient had a spread of
    0.0018 (0.34 %) and a mean of 0.5420-0.5427 depending on the length, i.e.
    0.1 % below the Gaussian integral (the time-domain run is not exactly the
    continuous model: zero-order hold, finite band, random-phase roads are only
    near Gaussian). Tolerances: each road within 2 % (> 5 spreads); the mean
    of 16 roads within 0.002 of 0.543 (> 4 standard errors of 0.00045)."""
    rng = np.random.default_rng(2024)
    spacing_m, n_points = 0.05, 40_000
    classes_gd_m3 = [16e-6, 64e-6, 256e-6, 1024e-6, 4096e-6]
    coefficients = []
    for i in range(16):
        gd_n0_m3 = classes_gd_m3[i % len(classes_gd_m3)]
        road_m = random_phase_road(rng, n_points, spacing_m, gd_n0_m3)
        coefficients.append(iri_m_per_km(road_m, spacing_m) / np.sqrt(gd_n0_m3 / 1e-6))
    coefficients = np.array(coefficients)
    np.testing.assert_allclose(coefficients, 0.543, rtol=0.02)
    assert np.mean(coefficients) == pytest.approx(0.543, abs=0.002)


def test_golden_car_table():
    """The published constants (WTP-46 eq. A-1; ASTM E1926)."""
    assert (GOLDEN_CAR.k1_per_s2, GOLDEN_CAR.k2_per_s2, GOLDEN_CAR.c_per_s, GOLDEN_CAR.mu) == (653.0, 63.3, 6.0, 0.15)
    assert GOLDEN_CAR.speed_kmh == 80.0 and GOLDEN_CAR.speed_mps == pytest.approx(22.2222222)
    assert (GOLDEN_CAR.base_length_m, GOLDEN_CAR.initial_slope_length_m) == (0.25, 11.0)
    with pytest.raises(AttributeError):
        GOLDEN_CAR.k1_per_s2 = 1.0  # frozen


# --------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------
@pytest.mark.parametrize("spacing_m", [0.0, -0.25, np.nan, np.inf, "a"])
def test_bad_spacing_is_named(spacing_m):
    with pytest.raises(ProfileError, match="spacing_m"):
        iri_m_per_km(np.zeros(100), spacing_m)


def test_bad_profiles_are_named():
    with pytest.raises(ProfileError, match=r"elevation_m\[3\]"):
        iri_m_per_km(np.r_[np.zeros(3), np.nan, np.zeros(96)], 0.25)
    with pytest.raises(ProfileError, match="at least 45 points"):
        iri_m_per_km(np.zeros(44), 0.25)  # 10.75 m < the 11 m initial slope
    assert iri_m_per_km(np.zeros(45), 0.25) == 0.0
    with pytest.raises(ProfileError, match="1-D"):
        iri_m_per_km(np.zeros((10, 10)), 0.25)
    with pytest.raises(ProfileError, match="interval_m"):
        iri_intervals_m_per_km(np.zeros(200), 0.25, 20.1)
    with pytest.raises(ProfileError, match="interval_m"):
        iri_intervals_m_per_km(np.zeros(200), 0.25, -20.0)
    with pytest.raises(ProfileError, match="longer than"):
        iri_intervals_m_per_km(np.zeros(200), 0.25, 100.0)
    with pytest.raises(ProfileError, match="start_index"):
        iri_intervals_m_per_km(np.zeros(200), 0.25, 20.0, start_index=200)
    with pytest.raises(ProfileError, match="initial_slope_length_m"):
        iri_m_per_km(np.zeros(200), 0.25, initial_slope_length_m=0.0)
    assert issubclass(ProfileError, ValueError)


def test_psd_inputs_are_checked():
    with pytest.raises(ValueError, match="n_cycles_per_m"):
        golden_car_slope_gain([-0.1, 0.2])
    with pytest.raises(ValueError, match="equal length"):
        iri_from_psd_m_per_km([0.1, 0.2, 0.3], [1e-6, 1e-6])
    with pytest.raises(ValueError, match="strictly increasing"):
        iri_from_psd_m_per_km([0.2, 0.1], [1e-6, 1e-6])
    with pytest.raises(ValueError, match="gd_m3"):
        iri_from_psd_m_per_km([0.1, 0.2], [1e-6, -1e-6])


# --------------------------------------------------------------------------
# profile_io
# --------------------------------------------------------------------------
def test_load_profile_formats(tmp_path):
    csv = tmp_path / "p.csv"
    csv.write_text("# a comment\nx_m, elevation_mm\n0.0, 1.0\n0.25,2.0\n\n# mid comment\n0.5 ,3.0\n")
    x, y = load_profile(csv, elevation_unit="mm")
    np.testing.assert_array_equal(x, [0.0, 0.25, 0.5])
    np.testing.assert_allclose(y, [1e-3, 2e-3, 3e-3])
    txt = tmp_path / "p.txt"
    txt.write_text("distance elevation\n0.0\t583.1\n0.25   583.2\n")
    x, y = load_profile(txt)
    np.testing.assert_array_equal(y, [583.1, 583.2])
    x, y = sorel_profile("profile_1.txt")
    assert x.size == 2177 and x[0] == 478.0 and y[0] == 583.137
    assert wtp46_profile().max() == pytest.approx(0.020)


def test_load_profile_errors(tmp_path):
    def write(text):
        path = tmp_path / "bad.txt"
        path.write_text(text)
        return path

    with pytest.raises(ProfileError, match="elevation_unit"):
        load_profile(write("0 0\n1 1\n"), elevation_unit="cm")
    with pytest.raises(ProfileError, match="line 3"):
        load_profile(write("0 0\n1 1\n2 oops\n3 3\n"))
    with pytest.raises(ProfileError, match="strictly increasing, distance_m\\[1\\]"):
        load_profile(write("0 0\n1 1\n1 2\n"))
    with pytest.raises(ProfileError, match="at least 2 points, 1 were given"):
        load_profile(write("header\n0 0\n"))
    with pytest.raises(ProfileError, match="at least 10 points"):
        load_profile(write("0 0\n1 1\n"), min_points=10)
    with pytest.raises(ProfileError, match=r"elevation_m\[1\] = nan"):
        load_profile(write("0 0\n1 nan\n2 2\n"))


def test_resample_uniform():
    x, y = resample_uniform([0.0, 0.3, 1.0], [0.0, 0.003, 0.010], spacing_m=0.5)
    np.testing.assert_allclose(x, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(y, [0.0, 0.005, 0.010])
    x, _ = resample_uniform([0.0, 0.1, 0.4, 0.6], [0.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(x, [0.0, 0.2, 0.4, 0.6])  # median spacing 0.2
    with pytest.raises(ProfileError, match="spacing_m"):
        resample_uniform([0.0, 1.0], [0.0, 0.0], spacing_m=0.0)
    with pytest.raises(ProfileError, match="strictly increasing"):
        resample_uniform([0.0, 1.0, 0.5], [0.0, 0.0, 0.0])
