"""estimator/dsp.py and the other stand-ins for scipy on the processing path, against scipy itself.

``roadahead process`` imports no scipy (issue 9: the offline tool as fast as the library); what it used
from scipy.signal, scipy.fft, scipy.linalg and scipy.optimize is replaced by numpy (and numba) code that
must give the same numbers. Where the arithmetic is the same the check is bit for bit, on random inputs;
``expm`` is another implementation of the same method, checked to 1e-13 (and for accuracy against an
extended-precision reference where scipy itself is off by more). The compiled modal recursion of the IRI
(``estimator.iri._modal_chunk``, for ``scipy.signal.lfilter`` with ``zi``) is checked with its state
carried across chunks.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.fft
from scipy import linalg, optimize, signal

from estimator import dsp, iri
from estimator.chain import chain_for, chain_from_design
from estimator.vehicle import THESIS_QUARTER_CAR, QuarterCar

RNG_SEED = 20260917


def _rng(k: int = 0) -> np.random.Generator:
    return np.random.default_rng(RNG_SEED + k)


def _conjugate_set(rng, n: int, radius: float = 1.2) -> np.ndarray:
    """``n`` values closed under conjugation: real ones and pairs, some on the real axis or at the origin."""
    out: list = []
    while len(out) < n:
        u = rng.random()
        if len(out) == n - 1 or u < 0.3:
            out.append(rng.uniform(-radius, radius))
        elif u < 0.35:
            out.append(0.0)
        else:
            r = rng.uniform(0.0, radius) * np.exp(1j * rng.uniform(0.0, np.pi))
            out += [r, np.conj(r)]
    return np.array(out)


# --------------------------------------------------------------------------- windows, responses
def test_hamming_is_get_window_bit_for_bit():
    for n in [*range(1, 70), 127, 128, 999, 1000, 1001, 2000, 4096]:
        assert np.array_equal(dsp.hamming(n), signal.get_window("hamming", n)), n
    assert dsp.hamming(0).size == 0


def test_sosfreqz_is_scipys_bit_for_bit():
    rng = _rng(1)
    for trial in range(60):
        z, p = _conjugate_set(rng, rng.integers(0, 9)), _conjugate_set(rng, rng.integers(1, 9), 0.99)
        sos = signal.zpk2sos(z, p, rng.normal())
        w = np.concatenate((rng.uniform(0.0, np.pi, 300), [0.0, np.pi, 1e-9]))
        assert np.array_equal(dsp.sosfreqz(sos, w), signal.sosfreqz(sos, worN=w)[1]), trial
    sos = signal.butter(4, 40.0, fs=1000.0, output="sos")
    w = 2 * np.pi * np.geomspace(0.01, 500.0, 1200) / 1000.0
    assert np.array_equal(dsp.sosfreqz(sos, w), signal.sosfreqz(sos, worN=w)[1])
    with pytest.raises(ValueError, match="all ones"):
        dsp.sosfreqz(np.array([[1.0, 0, 0, 2.0, 0, 0]]), w)


def test_numpy_rfft_is_scipy_fft_bit_for_bit_on_the_welch_shapes():
    """The batch Welch estimate runs ``np.fft.rfft`` where it ran ``scipy.fft.rfft``."""
    rng = _rng(2)
    for shape in [(1, 3, 1000), (24, 3, 1000), (64, 1, 2000), (5, 1, 2000), (3, 7, 512), (2, 2, 999), (4, 2000)]:
        x = rng.normal(size=shape)
        assert np.array_equal(np.fft.rfft(x, axis=-1), scipy.fft.rfft(x, axis=-1)), shape


# --------------------------------------------------------------------------- state space
def test_tf2ss_is_scipys_bit_for_bit():
    rng = _rng(3)
    wc = 2 * np.pi * 60.0
    cases = [([wc**2, 0.0], [1.0, np.sqrt(2.0) * wc, wc**2]), ([3.0], [2.0]), ([1.0, 2.0], [1.0, 2.0])]
    for _ in range(60):
        order = int(rng.integers(1, 6))
        den = rng.normal(size=order + 1)
        num = rng.normal(size=int(rng.integers(1, order + 2)))
        cases.append((num, den))
    cases.append(([0.0, 0.0, 1.0], [1.0, 3.0, 2.0]))  # leading zeros in the numerator
    for num, den in cases:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", signal.BadCoefficients)  # the leading zeros: scipy warns
            mine, ref = dsp.tf2ss(num, den), signal.tf2ss(num, den)
        for x, y in zip(mine, ref, strict=False):
            assert x.shape == y.shape and np.array_equal(x, y), (num, den)


def test_tustin_is_cont2discrete_bilinear_bit_for_bit():
    rng = _rng(4)
    for n, m in [(1, 1), (2, 1), (9, 4), (13, 4), (4, 2)]:
        a, b = rng.normal(size=(n, n)) * 50.0, rng.normal(size=(n, m))
        c, d = rng.normal(size=(1, n)), rng.normal(size=(1, m))
        for fs in (50.0, 500.0, 5000.0):
            mine = dsp.tustin((a, b, c, d), 1.0 / fs)
            ref = signal.cont2discrete((a, b, c, d), 1.0 / fs, method="bilinear")[:4]
            assert all(np.array_equal(x, y) for x, y in zip(mine, ref, strict=False)), (n, m, fs)


# --------------------------------------------------------------------------- second-order sections
def test_zpk2sos_is_scipys_bit_for_bit():
    rng = _rng(5)
    for trial in range(800):
        z = _conjugate_set(rng, rng.integers(0, 10))
        p = _conjugate_set(rng, rng.integers(0, 10), radius=rng.choice([0.5, 1.0, 1.5]))
        if z.size and rng.random() < 0.3:
            z = z.astype(complex)  # real values in a complex array, as the chain's zeros come
        k = float(rng.normal())
        assert np.array_equal(dsp.zpk2sos(z, p, k), signal.zpk2sos(z, p, k)), (trial, z, p)
    # ties of equal real part (a run of pairs on one vertical line), zeros at -1, a pole at 1
    z = np.array([-1.0, -1.0, 0.3 + 0.2j, 0.3 - 0.2j, 0.3 + 0.5j, 0.3 - 0.5j])
    p = np.array([1.0, 0.5 + 0.1j, 0.5 - 0.1j, 0.5 + 0.4j, 0.5 - 0.4j, 0.2])
    assert np.array_equal(dsp.zpk2sos(z, p, 2.0), signal.zpk2sos(z, p, 2.0))
    with pytest.raises(ValueError, match="conjugate"):
        dsp.zpk2sos([0.5 + 0.5j], [0.1], 1.0)


def test_butter_lowpass_is_scipys_bit_for_bit():
    for fs in (50.0, 200.0, 333.0, 500.0, 1000.0, 2000.0, 5000.0):
        for order in range(1, 9):
            for fc in (0.01 * fs, 0.1 * fs, min(40.0, 0.4 * fs), 0.4 * fs, 0.49 * fs):
                assert np.array_equal(dsp.butter_lowpass(order, fc, fs),
                                      signal.butter(order, fc, fs=fs, output="sos")), (fs, order, fc)
    with pytest.raises(ValueError, match="cutoff_hz"):
        dsp.butter_lowpass(4, 600.0, 1000.0)


def test_chain_sections_are_the_scipy_built_ones(monkeypatch):
    """The whole discretisation through estimator.dsp against the same steps through scipy.signal."""
    cars = [THESIS_QUARTER_CAR, QuarterCar(850.0, 75.0, 70_000.0, 380_000.0, THESIS_QUARTER_CAR.damper.scaled(1.5))]
    designs = [chain_for(car, 500.0).design for car in cars]
    mine = [chain_from_design(car, fs, d) for car, d in zip(cars, designs, strict=False)
            for fs in (50.0, 200.0, 1000.0, 5000.0)]
    monkeypatch.setattr(dsp, "tf2ss", signal.tf2ss)
    monkeypatch.setattr(dsp, "tustin", lambda abcd, dt: signal.cont2discrete(abcd, dt, method="bilinear")[:4])
    monkeypatch.setattr(dsp, "zpk2sos", signal.zpk2sos)
    monkeypatch.setattr(dsp, "butter_lowpass", lambda n, fc, fs: signal.butter(n, fc, fs=fs, output="sos"))
    ref = [chain_from_design(car, fs, d) for car, d in zip(cars, designs, strict=False)
           for fs in (50.0, 200.0, 1000.0, 5000.0)]
    f = np.geomspace(0.01, 25.0, 200)
    for a, b in zip(mine, ref, strict=False):
        for x, y in zip((a.velocity_sos, a.output_sos, *a.input_sos), (b.velocity_sos, b.output_sos, *b.input_sos),
                        strict=False):
            assert np.array_equal(x, y)
        assert np.array_equal(a.road_gain(f), b.road_gain(f))


# --------------------------------------------------------------------------- a root, an exponential
def test_brentq_is_scipys_bit_for_bit():
    rng = _rng(6)
    checked = 0
    for _ in range(600):
        c = rng.normal(size=int(rng.integers(2, 7)))
        lo, hi = sorted(rng.uniform(-4.0, 4.0, 2))

        def f(x, c=c):
            return float(np.polyval(c, x))
        if not f(lo) * f(hi) < 0:
            continue
        for xtol in (1e-10, 2e-12, 1e-3):
            assert dsp.brentq(f, lo, hi, xtol=xtol) == optimize.brentq(f, lo, hi, xtol=xtol)
        checked += 1
    assert checked > 100
    # the free-waviness score of estimator.iso8608 (a smooth, monotone function)
    x = np.linspace(-2.0, 2.0, 50)
    p = np.exp(-2.3 * x) * rng.chisquare(6, x.size)

    def score(w):
        e = p * np.exp(w * x)
        return float(np.sum(e * x) / np.sum(e))
    assert dsp.brentq(score, 0.0, 6.0, xtol=1e-10) == optimize.brentq(score, 0.0, 6.0, xtol=1e-10)
    assert dsp.brentq(lambda x: x - 1.0, 1.0, 3.0) == 1.0  # a root at an end
    with pytest.raises(ValueError, match="different signs"):
        dsp.brentq(lambda x: x * x + 1.0, -1.0, 1.0)
    with pytest.raises(RuntimeError, match="converge"):
        dsp.brentq(lambda x: float(np.cos(x) - x), 0.0, 1.0, maxiter=5)  # scipy raises here too


def _expm_reference(m: np.ndarray) -> np.ndarray:
    """exp(M) in extended precision: Taylor series on M / 2^s (norm < 0.1), squared s times."""
    a = m.astype(np.longdouble)
    norm = float(np.abs(m).sum(axis=0).max())
    s = max(0, int(np.ceil(np.log2(norm / 0.1)))) if norm > 0 else 0
    a = a / np.longdouble(2) ** s
    e = term = np.eye(m.shape[0], dtype=np.longdouble)
    for k in range(1, 30):
        term = term @ a / k
        e = e + term
    for _ in range(s):
        e = e @ e
    return e


def _rel(x, ref) -> float:
    return float(np.sqrt(np.sum((np.asarray(x, dtype=np.longdouble) - ref) ** 2) / np.sum(ref ** 2)))


def test_expm_matches_scipy_for_the_golden_car():
    a, _, _ = iri.GOLDEN_CAR.state_matrices()
    for spacing_m in (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0):
        m = a * spacing_m / iri.GOLDEN_CAR.speed_mps
        ref = linalg.expm(m)
        assert np.linalg.norm(dsp.expm(m) - ref) <= 1e-13 * np.linalg.norm(ref), spacing_m
        assert _rel(dsp.expm(m), _expm_reference(m)) < 2e-15, spacing_m


def test_expm_matches_scipy_on_random_matrices():
    rng = _rng(7)
    for trial in range(300):
        n = int(rng.integers(1, 9))
        m = rng.normal(size=(n, n)) * rng.uniform(1e-4, 1.0) / np.sqrt(n)
        ref = linalg.expm(m)
        assert np.linalg.norm(dsp.expm(m) - ref) <= 1e-13 * np.linalg.norm(ref), trial
    # larger norms: scipy's own error reaches ~1e-12 here; this one stays at the reference's 1e-14
    for trial in range(100):
        m = rng.normal(size=(6, 6)) * rng.uniform(1.0, 20.0)
        assert _rel(dsp.expm(m), _expm_reference(m)) < 1e-13, trial
    assert np.array_equal(dsp.expm(np.zeros((3, 3))), np.eye(3))
    np.testing.assert_allclose(dsp.expm(np.diag([1.0, 2.0])), linalg.expm(np.diag([1.0, 2.0])), rtol=1e-14)


# --------------------------------------------------------------------------- the IRI's modal recursion
def test_modal_chunk_is_lfilter_with_zi_across_chunks():
    """``_modal_chunk`` against ``scipy.signal.lfilter([g], [1, -lam], u, zi=[lam * s])`` per mode,
    the state carried from chunk to chunk as ``_rectified_slope`` carries it."""
    rng = _rng(8)
    for _trial in range(20):
        modes = int(rng.integers(1, 4))
        lam = rng.uniform(0.5, 0.999, modes) * np.exp(1j * rng.uniform(0.0, np.pi, modes))
        g = rng.normal(size=modes) + 1j * rng.normal(size=modes)
        w = rng.normal(size=modes) + 1j * rng.normal(size=modes)
        u = rng.normal(size=int(rng.integers(1, 3000)))
        state = rng.normal(size=modes) + 1j * rng.normal(size=modes)
        ref_state = state.copy()
        cuts = np.unique(np.concatenate(([0, u.size], rng.integers(0, u.size, 3))))
        for lo, hi in zip(cuts[:-1], cuts[1:], strict=False):
            uc = u[lo:hi]
            out = np.zeros(uc.size)
            iri._modal_chunk(np.ascontiguousarray(uc), lam, g, w, state, out)
            ref = np.zeros(uc.size)
            for j in range(modes):
                m, zf = signal.lfilter([g[j]], [1.0, -lam[j]], uc, zi=[lam[j] * ref_state[j]])
                ref += 2.0 * (w[j] * m).real
                ref_state[j] = m[-1]
            np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
            np.testing.assert_allclose(state, ref_state, rtol=1e-12)
