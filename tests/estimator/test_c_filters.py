"""estimator._c_filters (estimator/_c/filters.c) against its references, and its argument checks.

- The sections (``chain._cascade8``, ``_pair8``, ``_sosfilt``, ``RoadChain.road``): scipy.signal's
  ``sosfilt`` and the chain's scipy path (``chain._COMPILED = False``), bit for bit (but for the sign
  of a NaN after an infinite input, which neither numba's loops nor these kept equal to scipy's).
- The damper map (``vehicle._force_compiled``): ``DamperMap._force_n_numpy``, bit for bit (NaN included).
- The Golden Car's modal recursions (``iri._modal_chunk``, ``_modal_rs``): the same recursion in Python
  floats, operation for operation, bit for bit (and lfilter to rounding, ``tests/estimator/test_dsp.py``).
- A buffer shorter than the sizes given, or a section count out of range, raises ValueError.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import signal

from estimator import _c_filters, chain, iri, vehicle
from estimator.vehicle import THESIS_QUARTER_CAR, DamperMap


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


def _same(a, b) -> bool:
    """Identical bytes (so NaN payloads and the sign of zero count too)."""
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _same_values(a, b) -> bool:
    """Identical bytes but for NaN, which must be NaN in both (after an inf, the sign of a NaN depends on
    the operand order the compiler chose for a commutative operation: scipy's may differ)."""
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or not np.array_equal(np.isnan(a), np.isnan(b)):
        return False
    return _same(np.where(np.isnan(a), 0.0, a), np.where(np.isnan(b), 0.0, b))


def _sections(rng, ns: int, unit: bool = True) -> np.ndarray:
    """Stable random sections; with ``unit`` every section after the first has b0 = 1 (as zpk2sos's)."""
    sos = np.empty((ns, 6))
    for s in range(ns):
        r, th = rng.uniform(0.1, 0.99), rng.uniform(0.0, np.pi)
        sos[s] = [rng.normal(), rng.normal(), rng.normal(), 1.0, -2.0 * r * np.cos(th), r * r]
        if unit and s > 0:
            sos[s, 0] = 1.0
    return sos


def _signal(rng, n: int) -> np.ndarray:
    x = rng.normal(size=n)
    if n > 20:
        x[rng.integers(0, n)] = 0.0
        x[rng.integers(0, n)] = -0.0
    return x


# --------------------------------------------------------------------------- sections
@pytest.mark.parametrize("ns", [1, 2, 3, 5, 7, 8, 9, 13, 17])
def test_sosfilt_is_scipys_bit_for_bit_across_chunks(ns):
    rng = _rng(ns)
    for unit in (True, False):
        sos = _sections(rng, ns, unit)
        x = _signal(rng, 2500)
        zi = rng.normal(size=(ns, 2))
        ref, ref_zf = signal.sosfilt(sos, x, zi=zi)
        z = zi.copy()
        parts = []
        for lo, hi in [(0, 0), (0, 1), (1, 2), (2, 700), (700, 2500)]:
            y, z = chain._sosfilt(sos, x[lo:hi], z)
            parts.append(y.copy())
        assert _same(np.concatenate(parts), ref), (ns, unit)
        assert _same(z, ref_zf)
        acc = rng.normal(size=x.size)
        out, zf = chain._sosfilt(sos, x, zi.copy(), out=acc.copy(), accumulate=True)
        assert _same(out, acc + ref) and _same(zf, ref_zf)


def test_cascade8_in_place_and_non_finite():
    rng = _rng(1)
    for ns in range(1, 9):
        sos = _sections(rng, ns)
        for bad in (None, np.nan, np.inf, -np.inf):
            x = _signal(rng, 300)
            if bad is not None:
                x[250] = bad  # the state is NaN from there on
            zi = rng.normal(size=(ns, 2))
            ref, ref_zf = signal.sosfilt(sos, x, zi=zi)
            y, z = x.copy(), zi.copy()
            chain._cascade8(y, sos, z, y, False, True)  # out is x
            assert _same_values(y, ref) and _same_values(z, ref_zf), (ns, bad)
            assert bad is not None or _same(y, ref)


def _pair_reference(xa, sa, za, xb, sb, zb, out, accumulate, so, zo, lowpass):
    if xa.size == 0:
        return out.copy(), za, zb, zo
    ya, za_f = signal.sosfilt(sa, xa, zi=za)
    yb, zb_f = signal.sosfilt(sb, xb, zi=zb)
    r = (out + ya) + yb if accumulate else ya + yb
    zo_f = zo
    if lowpass:
        r, zo_f = signal.sosfilt(so, r, zi=zo)
    return r, za_f, zb_f, zo_f


@pytest.mark.parametrize("na", range(1, 9))
def test_pair8_is_two_sosfilts_bit_for_bit(na):
    rng = _rng(10 + na)
    for nb in range(1, 9):
        for ua, ub, uo in [(True, True, True), (True, False, True), (False, False, False)]:
            for accumulate, lowpass, no in [(False, False, 2), (True, True, 2), (True, True, 1), (False, True, 1),
                                            (True, False, 2)]:
                sa, sb, so = _sections(rng, na, ua), _sections(rng, nb, ub), _sections(rng, no, uo)
                n = int(rng.choice([0, 1, 3, 200]))
                xa, xb = _signal(rng, n), _signal(rng, n)
                if n == 3:
                    xa[1], xb[2] = np.nan, np.inf
                za, zb, zo = (rng.normal(size=(k, 2)) for k in (na, nb, no))
                out = rng.normal(size=n)
                ref = _pair_reference(xa, sa, za, xb, sb, zb, out, accumulate, so, zo, lowpass)
                got = [out.copy(), za.copy(), zb.copy(), zo.copy()]
                chain._pair8(xa, sa, got[1], ua, xb, sb, got[2], ub, got[0], accumulate, so, got[3], uo, lowpass)
                case = (na, nb, ua, ub, uo, accumulate, lowpass, no, n)
                assert all(_same_values(g, r) for g, r in zip(got, ref, strict=False)), case


def test_road_is_the_scipy_path_bit_for_bit(monkeypatch):
    """``RoadChain.road`` compiled (two ``_pair8`` loops) against its scipy path, on the chain's own
    sections and on random ones of 1 to 8 sections per path, state carried over chunks."""
    rng = _rng(3)
    base = chain.chain_for(THESIS_QUARTER_CAR, 1000.0)
    chains = [base]
    for counts in [(7, 5, 7, 7), (8, 7, 7, 7), (1, 8, 3, 2), (4, 4, 6, 5)]:
        chains.append(dataclasses.replace(base, input_sos=tuple(_sections(rng, k) for k in counts)))
    for ch in chains:
        xs = [_signal(rng, 3000) for _ in range(4)]
        results = {}
        for compiled in (True, False):
            monkeypatch.setattr(chain, "_COMPILED", compiled)
            st = ch.initial_state()
            parts = [ch.road(*(x[lo:hi] for x in xs), st) for lo, hi in [(0, 1), (1, 1000), (1000, 3000)]]
            results[compiled] = (np.concatenate(parts), st)
        (y1, s1), (y0, s0) = results[True], results[False]
        assert _same_values(y1, y0), [s.shape[0] for s in ch.input_sos]
        assert all(_same_values(a, b) for a, b in zip(s1.input_zi, s0.input_zi, strict=False))
        assert _same_values(s1.output_zi, s0.output_zi)


def test_sections_wrong_sizes_raise_value_error():
    x, sos, zi, out = np.zeros(10), _sections(_rng(9), 3), np.zeros((3, 2)), np.zeros(10)
    cascade = _c_filters.cascade8
    cascade(x, sos, zi, out, 10, 3, False, True)  # the right sizes
    for args in [(x, sos, zi, out, 11, 3), (x, sos, zi, np.zeros(9), 10, 3), (x, sos[:2], zi, out, 10, 3),
                 (x, sos, zi[:2], out, 10, 3), (x, sos, zi, out, 10, 0), (x, sos, zi, out, 10, 9),
                 (x, sos, zi, out, -1, 3), (x, sos, zi, out, 2**61, 3)]:
        with pytest.raises(ValueError):
            cascade(*args, False, True)
    so, zo = sos[:2], zi[:2]
    pair = _c_filters.pair8
    good = dict(xa=x, sa=sos, za=zi, ua=True, xb=x, sb=sos, zb=zi, ub=True, out=out, acc=False, so=so, zo=zo,
                uo=True, lp=True, n=10, na=3, nb=3, no=2)
    pair(*good.values())
    for change in [{"n": 11}, {"xb": x[:9]}, {"out": out[:9]}, {"sb": sos[:2]}, {"zb": zi[:2]}, {"za": zi[:1]},
                   {"so": so[:1]}, {"zo": zo[:1]}, {"na": 0}, {"nb": 9}, {"no": 3}, {"no": 0}]:
        with pytest.raises(ValueError):
            pair(*(good | change).values())


def test_sections_written_arrays_must_be_writable_contiguous():
    x, sos = np.zeros(10), _sections(_rng(11), 2)
    zi = np.zeros((2, 2))
    zi.setflags(write=False)
    with pytest.raises((TypeError, BufferError)):
        chain._cascade8(x, sos, zi, np.zeros(10), False, True)
    with pytest.raises((TypeError, BufferError, ValueError)):
        chain._cascade8(x, sos, np.zeros((2, 4))[:, ::2], np.zeros(10), False, True)  # not contiguous


# --------------------------------------------------------------------------- damper map
def _maps(rng):
    yield THESIS_QUARTER_CAR.damper
    for ni in (2, 3, 5):
        for nj in (2, 3, 31):
            for uniform in (True, False):
                vg = np.linspace(-1.5, 1.5, nj) if uniform else np.unique(rng.uniform(-2.0, 2.0, nj))
                if vg.size < 2:
                    continue
                f = np.sign(vg)[None, :] * np.abs(rng.normal(size=(ni, vg.size))) * 1000.0
                yield DamperMap(vg, np.sort(rng.uniform(0.1, 2.0, ni)), f)


def test_damper_force_is_the_numpy_path_bit_for_bit():
    rng = _rng(4)
    for m in _maps(rng):
        n = 2000
        v, c = rng.normal(scale=1.0, size=n), rng.uniform(-0.5, 2.5, size=n)
        v[:m.velocity_mps.size] = m.velocity_mps  # on the grid
        c[:m.current_a.size] = m.current_a
        v[100:110] = [np.nan, np.inf, -np.inf, -0.0, 0.0, m.velocity_mps[-1], m.velocity_mps[0], 5.0, -5.0, 0.0]
        c[110:116] = [np.nan, np.inf, -np.inf, 0.0, m.current_a[-1], m.current_a[0]]
        got = m.force_n(v, c)
        assert _same(got, m._force_n_numpy(v, c)), m.force_table_n.shape
        assert np.isnan(got[100]) and np.isnan(got[110])
    m = THESIS_QUARTER_CAR.damper
    assert float(m.force_n(0.5, 1.0)) == float(m._force_n_numpy(0.5, 1.0))
    assert _same(m.force_n(np.zeros((3, 4)), 1.0), m._force_n_numpy(np.zeros((3, 4)), 1.0))  # broadcast, 2-D


def test_damper_force_is_the_numpy_path_when_not_compiled(monkeypatch):
    m = THESIS_QUARTER_CAR.damper
    v, c = _rng(5).normal(size=50), np.full(50, 0.9)
    monkeypatch.setattr(vehicle, "_COMPILED", False)
    assert _same(m.force_n(v, c), m._force_n_numpy(v, c))


def test_damper_force_wrong_sizes_raise_value_error():
    x, out = np.zeros(10), np.zeros(10)
    m = THESIS_QUARTER_CAR.damper
    vg, cg, table, slopes, scale, uniform = m._lookup_tables()
    force = _c_filters.damper_force
    good = dict(v=x, c=x, vg=vg, cg=cg, table=table, slopes=slopes, scale=scale, uniform=uniform, out=out, n=10,
                ni=cg.size, nj=vg.size)
    force(*good.values())
    for change in [{"n": 11}, {"c": x[:9]}, {"out": out[:9]}, {"vg": vg[:-1]}, {"cg": cg[:-1]},
                   {"table": table[:-1]}, {"slopes": slopes[:-1]}, {"ni": 1}, {"nj": 1}, {"ni": 2**62}]:
        with pytest.raises(ValueError):
            force(*(good | change).values())


# --------------------------------------------------------------------------- IRI modal recursions
def _modal_reference(u, lam, g, w, state):
    """``_modal_chunk``'s recursion in Python floats, the same operations in the same order."""
    out = [0.0] * len(u)
    state = list(state)
    for j in range(len(lam)):
        lr, li, gr, gi = lam[j].real, lam[j].imag, g[j].real, g[j].imag
        wr, wi = w[j].real, w[j].imag
        sr, si = state[j].real, state[j].imag
        zr, zi = lr * sr - li * si, lr * si + li * sr
        yr, yi = sr, si
        for i, x in enumerate(u):
            x = float(x)
            yr = zr + gr * x
            yi = zi + gi * x
            zr = lr * yr - li * yi
            zi = li * yr + lr * yi
            out[i] += 2.0 * (wr * yr - wi * yi)
        state[j] = complex(yr, yi)
    return np.array(out, dtype=float), np.array(state, dtype=complex)


def _modes(rng, k):
    lam = rng.uniform(0.5, 0.999, k) * np.exp(1j * rng.uniform(0.0, np.pi, k))
    return lam, rng.normal(size=k) + 1j * rng.normal(size=k), rng.normal(size=k) + 1j * rng.normal(size=k)


def test_modal_chunk_is_the_python_recursion_bit_for_bit():
    rng = _rng(6)
    for k in (1, 2, 3):
        for n in (0, 1, 2, 300):
            lam, g, w = _modes(rng, k)
            u = _signal(rng, n)
            state = rng.normal(size=k) + 1j * rng.normal(size=k)
            ref, ref_state = _modal_reference(u, lam, g, w, state)
            out = np.zeros(n)
            iri._modal_chunk(u, lam, g, w, state, out)
            assert _same(out, ref) and _same(state, ref_state), (k, n)


def test_modal_rs_is_modal_chunk_per_row_bit_for_bit():
    rng = _rng(7)
    for k in (1, 2, 3):
        for nr, ns in [(1, 1), (2, 5), (3, 200), (5, 37)]:  # odd row counts too
            lam, g, w = _modes(rng, k)
            u = rng.normal(size=(nr, ns))
            state = rng.normal(size=(nr, k)) + 1j * rng.normal(size=(nr, k))
            rs = np.empty((nr, ns))
            iri._modal_rs(u, lam, g, w, state, rs)
            for r in range(nr):
                out = np.zeros(ns)
                iri._modal_chunk(u[r], lam, g, w, state[r].copy(), out)
                assert _same(rs[r], np.abs(out)), (k, nr, ns, r)


def test_iri_batch_is_the_single_profile_iri():
    rng = _rng(8)
    y = np.cumsum(rng.normal(scale=1e-3, size=(5, 900)), axis=1)
    batch = iri.iri_m_per_km_batch(y, 0.1)
    single = np.array([iri.iri_m_per_km(row, 0.1) for row in y])
    np.testing.assert_allclose(batch, single, rtol=1e-13)


def test_modal_wrong_sizes_raise_value_error():
    x, out = np.zeros(10), np.zeros(10)
    lam, g, w = _modes(_rng(10), 2)
    state = np.zeros(2, dtype=complex)
    chunk = _c_filters.modal_chunk
    chunk(x, lam, g, w, state, out, 10, 2)
    for args in [(x, lam, g, w, state, out, 11, 2), (x, lam, g, w, state, out, 10, 3),
                 (x, lam, g, w, state.real.copy(), out, 10, 2), (x, lam, g[:1], w, state, out, 10, 2)]:
        with pytest.raises(ValueError):
            chunk(*args)
    u, rs, st = np.zeros((3, 4)), np.zeros((3, 4)), np.zeros((3, 2), dtype=complex)
    modal_rs = _c_filters.modal_rs
    modal_rs(u, lam, g, w, st, rs, 3, 4, 2)
    for args in [(u, lam, g, w, st, rs, 4, 4, 2), (u, lam, g, w, st, rs[:2], 3, 4, 2),
                 (u, lam, g, w, st[:2], rs, 3, 4, 2), (u, lam, g, w, st, rs, 3, 4, 3),
                 (u, lam, g, w, st, rs, -1, 4, 2), (u, lam, g, w, st, rs, 2**40, 2**40, 2)]:
        with pytest.raises(ValueError):
            modal_rs(*args)


def test_modal_written_arrays_must_be_complex_or_float64():
    x = np.zeros(10)
    lam, g, w = _modes(_rng(12), 2)
    with pytest.raises(TypeError):
        iri._modal_chunk(x, lam, g, w, np.zeros(4), np.zeros(10))  # float64 state: not complex
    with pytest.raises(TypeError):
        iri._modal_rs(np.zeros((2, 10)), lam, g, w, np.zeros((2, 2), complex), np.zeros((2, 10), np.float32))
