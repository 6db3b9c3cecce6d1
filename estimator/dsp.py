"""Small numpy stand-ins for the scipy functions the processing path calls.

Why: ``roadahead process`` is a fresh process per drive, and importing scipy is a large share of
the library's whole run (benchmarks/README.md, "No scipy on the processing path"): any ``scipy.signal``
submodule runs the package's ``__init__`` (most of it parsing docstrings in
``scipy.signal._support_alternative_backends`` and importing ``scipy.stats`` for the peak finders),
and ``scipy.fft``, ``scipy.linalg`` and ``scipy.optimize`` add more through scipy's array-API
layer. The processing path needs only a handful of small, well-defined functions; they are here,
on numpy alone, each equal to the scipy function it names:

=======================  ==========================================================  ===========
here                     stands for                                                  equal
=======================  ==========================================================  ===========
:func:`hamming`          ``scipy.signal.get_window("hamming", n)`` (periodic)        bit for bit
:func:`sosfreqz`         ``scipy.signal.sosfreqz(sos, worN=w)[1]``                   bit for bit
:func:`tf2ss`            ``scipy.signal.tf2ss(num, den)`` (one output)               bit for bit
:func:`tustin`           ``scipy.signal.cont2discrete(abcd, dt, "bilinear")[:4]``    bit for bit
:func:`zpk2sos`          ``scipy.signal.zpk2sos(z, p, k)`` (digital, "nearest")      bit for bit
:func:`butter_lowpass`   ``scipy.signal.butter(n, fc, fs=fs, output="sos")``         bit for bit
:func:`brentq`           ``scipy.optimize.brentq(f, a, b, xtol, rtol, maxiter)``     bit for bit
:func:`expm`             ``scipy.linalg.expm(a)`` (real, dense)                      ~1e-15
=======================  ==========================================================  ===========

"Bit for bit" means the same floating-point operations in the same order (they are the same
algorithms; numpy primitives where scipy uses them); ``expm`` is a different implementation of the
same method (Higham's scaling and squaring with Pade approximants [1]_; scipy runs the 2009
variant [2]_ in C), equal to rounding. ``tests/estimator/test_dsp.py`` checks every one against scipy on
random inputs. :func:`tustin` solves with ``scipy.linalg.solve``, imported when it is called: it is
used only to discretise a chain (``estimator.chain.chain_from_design``), which also needs scipy.linalg's
generalised eigenvalues; ``roadahead process`` reads discretised chains from its cache
(``estimator.design_cache``) and never calls it.

Only what the estimator uses is covered: no analog filters, no other pairings, windows or methods.

References
----------
.. [1] N. J. Higham, "The scaling and squaring method for the matrix exponential revisited",
   SIAM J. Matrix Anal. Appl. 26(4), 1179-1193, 2005.
.. [2] A. H. Al-Mohy and N. J. Higham, "A new scaling and squaring algorithm for the matrix
   exponential", SIAM J. Matrix Anal. Appl. 31(3), 970-989, 2009.
.. [3] R. P. Brent, "Algorithms for Minimization without Derivatives", Prentice-Hall, 1973, ch. 4.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

__all__ = ["hamming", "sosfreqz", "tf2ss", "tustin", "zpk2sos", "butter_lowpass", "brentq", "expm"]

_TWO_PI = 2 * math.pi


# --------------------------------------------------------------------------- windows, responses
def hamming(n: int) -> np.ndarray:
    """The periodic Hamming window of ``n`` points (for spectral analysis): ``get_window("hamming", n)``.

    ``0.54 - 0.46 cos(2 pi m / n)``, computed as scipy does: the symmetric window of ``n + 1`` points
    from the cosine terms ``a_k cos(k x)``, ``x`` from -pi to pi, ``a = (0.54, 1 - 0.54)``, its last
    point dropped.

    >>> hamming(4)
    array([0.08, 0.54, 1.  , 0.54])
    """
    n = int(n)
    if n < 0:
        raise ValueError(f"the window length must be >= 0, {n} was given")
    if n <= 1:
        return np.ones(n)
    x = np.linspace(-np.pi, np.pi, n + 1)
    w = np.zeros(n + 1)
    for k, a in enumerate((0.54, 1.0 - 0.54)):
        w += a * np.cos(k * x)
    return w[:-1]


def _polyval_ascending(x: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``c[0] + c[1] x + c[2] x^2 + ...`` by Horner's rule from the highest term (complex ``x``)."""
    acc = np.full(x.shape, c[-1], dtype=complex)
    for coef in c[-2::-1]:
        acc = coef + acc * x
    return acc


def sosfreqz(sos: np.ndarray, w_rad_per_sample) -> np.ndarray:
    """Complex response of second-order sections at the normalised angular frequencies ``w`` [rad/sample].

    ``prod_j B_j(e^{-jw}) / A_j(e^{-jw})`` with each section's polynomials in ``e^{-jw}``; equal to
    ``scipy.signal.sosfreqz(sos, worN=w)[1]`` (which also first maps ``w`` through ``2 pi w / (2 pi)``).
    """
    sos = np.atleast_2d(np.asarray(sos, dtype=float))
    if sos.ndim != 2 or sos.shape[1] != 6 or sos.shape[0] == 0:
        raise ValueError(f"sos must have shape (n_sections >= 1, 6), {sos.shape} was given")
    if not np.all(sos[:, 3] == 1):
        raise ValueError("sos[:, 3] must be all ones")
    w = np.atleast_1d(np.asarray(w_rad_per_sample, dtype=float))
    w = _TWO_PI * w / _TWO_PI  # as scipy's freqz with its default fs = 2 pi (not always w itself)
    zm1 = np.exp(-1j * w)
    h: complex | np.ndarray = 1.0
    for row in sos:
        h = h * (_polyval_ascending(zm1, row[:3]) / _polyval_ascending(zm1, row[3:]))
    return np.asarray(h)  # (already an array: sos has a section at least)


# --------------------------------------------------------------------------- state space
def tf2ss(num, den) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Controller canonical form ``(A, B, C, D)`` of a proper single-output transfer function.

    ``num``, ``den``: coefficients in descending powers of ``s``; the fraction is first scaled so
    that ``den[0] = 1``. ``A``'s first row is ``-den[1:]``, its subdiagonal ones, ``B = e_1``,
    ``C = num[1:] - num[0] den[1:]`` (``num`` padded to ``den``'s length), ``D = num[0]``: what
    ``scipy.signal.tf2ss`` returns for one output.
    """
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    num = np.atleast_1d(np.asarray(num, dtype=float))
    if den.size == 0 or num.ndim != 1:
        raise ValueError("den must have a non-zero coefficient and num must be one-dimensional")
    num, den = num / den[0], den / den[0]
    lead = 0
    while lead < num.size - 1 and abs(num[lead]) <= 1e-14:  # as scipy's normalize: leading ~zeros dropped
        lead += 1
    num = num[lead:]
    order = den.size - 1
    if num.size > den.size:
        raise ValueError("improper transfer function: num is longer than den")
    num = np.concatenate((np.zeros(den.size - num.size), num))
    d = np.array([[num[0]]])
    if order == 0:
        return np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), d
    a = np.vstack((-den[1:][None, :], np.eye(order - 1, order)))
    b = np.eye(order, 1)
    c = num[None, 1:] - np.outer(num[:1], den[1:])
    return a, b, c, d


def tustin(abcd, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Bilinear (Tustin) discretisation of ``(A, B, C, D)`` with step ``dt`` [s].

    With ``M = I - (dt / 2) A``: ``Ad = M^-1 (I + (dt / 2) A)``, ``Bd = M^-1 dt B``,
    ``Cd = C M^-1``, ``Dd = D + C Bd / 2`` (``scipy.signal.cont2discrete(..., method="bilinear")``,
    the generalised bilinear transform at alpha = 1/2, solved by ``scipy.linalg.solve`` as there).
    """
    from scipy import linalg  # not at import: see the module docstring

    a, b, c, d = (np.asarray(x) for x in abcd)
    alpha = 0.5
    eye = np.eye(a.shape[0])
    m = eye - alpha * dt * a
    ad = linalg.solve(m, eye + (1.0 - alpha) * dt * a)
    bd = linalg.solve(m, dt * b)
    cd = linalg.solve(m.transpose(), c.transpose()).transpose()
    dd = d + alpha * np.dot(c, bd)
    return ad, bd, cd, dd


# --------------------------------------------------------------------------- second-order sections
def _conjugate_halves(x: np.ndarray, tol: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Split ``x`` into one representative of each conjugate pair and the real values.

    The pairs: each value with a positive imaginary part is matched with the conjugate of one with a
    negative imaginary part (sorted by real part, ties of equal real part by the size of the imaginary
    part) and replaced by their mean, ``(z+ + conj(z-)) / 2``; "real" is ``|Im x| <= tol |x|``,
    ``tol = 100 eps``. Both arrays come back ordered by real part. Raises ``ValueError`` when a complex
    value has no conjugate.
    """
    x = np.atleast_1d(x)
    if x.size == 0:
        return x, x
    if tol is None:
        tol = 100 * np.finfo((1.0 * x).dtype).eps
    x = x[np.lexsort((abs(x.imag), x.real))]
    is_real = abs(x.imag) <= tol * abs(x)
    reals = x[is_real].real
    if reals.size == x.size:
        return np.array([]), reals
    x = x[~is_real]
    upper, lower = x[x.imag > 0], x[x.imag < 0]
    if upper.size != lower.size:
        raise ValueError("a complex value has no matching conjugate")
    # runs of (nearly) equal real part: order each run by |imag|, in both halves alike
    tied = np.diff(upper.real) <= tol * abs(upper[:-1])
    edges = np.diff(np.concatenate(([0], tied, [0])))
    for start, stop in zip(np.nonzero(edges > 0)[0], np.nonzero(edges < 0)[0] + 1, strict=False):
        for run in (upper[start:stop], lower[start:stop]):
            run[...] = run[np.lexsort([abs(run.imag)])]
    if any(abs(upper - lower.conj()) > tol * abs(lower)):
        raise ValueError("a complex value has no matching conjugate")
    return (upper + lower.conj()) / 2, reals


def _poly_from_roots(roots: list) -> np.ndarray:
    """Monic polynomial with the given roots (descending powers), real when they come in conjugate pairs."""
    r = np.atleast_1d(np.asarray(roots))
    if r.size == 0:
        return np.ones(1)
    c = np.ones((1,), dtype=r.dtype)
    one = np.ones_like(r[0])
    for root in r:
        c = np.convolve(c, np.stack((one, -root)), mode="full")
    if np.iscomplexobj(c):
        rc = np.asarray(r, dtype=np.complex128)
        if np.all(np.sort(rc.imag) == np.sort(rc.conj().imag)):
            c = np.real(c).copy()
    return c


def _section(zeros: list, poles: list) -> np.ndarray:
    """One section ``[b0, b1, b2, 1, a1, a2]`` from at most two zeros and two poles (unit gain),
    shorter polynomials right-aligned (a single zero gives ``b = [0, 1, -z]``)."""
    row = np.zeros(6)
    b, a = 1.0 * _poly_from_roots(zeros), _poly_from_roots(poles)
    row[3 - b.size:3] = b
    row[6 - a.size:6] = a
    return row


def _nearest(candidates: np.ndarray, target, kind: str) -> int:
    """Index of the candidate closest to ``target`` (``np.argsort`` order), restricted to real or complex ones."""
    order = np.argsort(np.abs(candidates - target))
    if kind == "any":
        return int(order[0])
    real = np.isreal(candidates[order])
    return int(order[np.nonzero(real if kind == "real" else ~real)[0][0]])


def zpk2sos(z, p, k) -> np.ndarray:
    """Second-order sections of a digital filter from its zeros, poles and (real) gain.

    The pairing of ``scipy.signal.zpk2sos`` with ``pairing="nearest"`` (its default for digital
    filters): poles and zeros padded with zeros at the origin to equal, even numbers; the sections
    filled from the last to the first, each taking the remaining pole closest to the unit circle
    (with its conjugate, or with the next-closest real pole) and the zero(s) nearest to it; the gain
    on the first section. So the poles nearest the unit circle end up in the last sections.
    """
    z, p = np.asarray(z), np.asarray(p)
    k = np.asarray(k)
    if z.size == 0 and p.size == 0:
        return np.array([[float(k), 0.0, 0.0, 1.0, 0.0, 0.0]])
    p = np.concatenate((p, np.zeros(max(z.size - p.size, 0))))
    z = np.concatenate((z, np.zeros(max(p.size - z.size, 0))))
    n_sections = (max(p.size, z.size) + 1) // 2
    if p.size % 2 == 1:
        p = np.concatenate((p, [0.0]))
        z = np.concatenate((z, [0.0]))
    z = np.concatenate(_conjugate_halves(z))  # complex values: the upper one of each pair only
    p = np.concatenate(_conjugate_halves(p))
    if not np.isreal(k):
        raise ValueError("k must be real")
    k = k.real

    def worst(x):  # closest to the unit circle
        return np.argmin(np.abs(1 - np.abs(x)))

    def take(x, i):
        return x[i], np.delete(x, i)

    sos = np.zeros((n_sections, 6))
    for si in range(n_sections - 1, -1, -1):
        p1, p = take(p, worst(p))
        if np.isreal(p1) and np.isreal(p).sum() == 0:  # the last real pole: with the nearest real zero
            z1, z = take(z, _nearest(z, p1, "real"))
            sos[si] = _section([z1, 0], [p1, 0])
        elif (p.size + 1 == z.size and not np.isreal(p1) and np.isreal(p).sum() == 1
              and np.isreal(z).sum() == 1):  # one real pole and one real zero left: this pair needs complex zeros
            z1, z = take(z, _nearest(z, p1, "complex"))
            sos[si] = _section([z1, z1.conj()], [p1, p1.conj()])
        else:
            if np.isreal(p1):
                reals = np.flatnonzero(np.isreal(p))
                p2, p = take(p, reals[worst(p[reals])])
            else:
                p2 = p1.conj()
            if z.size == 0:
                sos[si] = _section([], [p1, p2])
                continue
            z1, z = take(z, _nearest(z, p1, "any"))
            if not np.isreal(z1):
                sos[si] = _section([z1, z1.conj()], [p1, p2])
            elif z.size:
                z2, z = take(z, _nearest(z, p1, "real"))
                sos[si] = _section([z1, z2], [p1, p2])
            else:
                sos[si] = _section([z1], [p1, p2])
    if p.size or z.size:
        raise AssertionError("poles or zeros left unpaired")
    sos[0][:3] *= k
    return sos


def butter_lowpass(order: int, cutoff_hz: float, fs: float) -> np.ndarray:
    """Digital Butterworth low-pass of ``order`` with its -3 dB point at ``cutoff_hz``, as sections.

    The analog prototype's poles ``-exp(j pi m / (2 N))``, ``m = -N+1, -N+3, ..., N-1``, scaled to the
    prewarped cut-off ``4 tan(pi Wn / 2)`` (``Wn = cutoff / (fs / 2)``), mapped by the bilinear
    transform (zeros at -1), then :func:`zpk2sos`: ``scipy.signal.butter(order, cutoff_hz, fs=fs,
    output="sos")``.
    """
    n = int(order)
    if n < 1 or n != order:
        raise ValueError(f"order must be a positive integer, {order!r} was given")
    fs = float(fs)
    wn = np.asarray(cutoff_hz, dtype=np.float64) / (fs / 2)
    if not 0 < wn < 1:
        raise ValueError(f"cutoff_hz must be in (0, fs/2) = (0, {fs / 2:g}), {cutoff_hz!r} was given")
    m = np.arange(-n + 1, n, 2, dtype=np.float64)
    poles = -np.exp(1j * np.pi * m / (2 * n))  # prototype, cut-off 1 rad/s, no zeros, gain 1
    fs2 = 2.0 * 2.0  # the bilinear transform at the normalised rate 2 (half-cycles/sample), doubled
    warped = float(2 * 2.0 * np.tan(np.pi * wn / 2.0))
    poles, gain = warped * poles, 1.0 * warped ** n
    zeros_z = -np.ones(n)
    poles_z = (fs2 + poles) / (fs2 - poles)
    gain_z = gain * np.real(np.prod(fs2 - np.array([])) / np.prod(fs2 - poles))
    return zpk2sos(zeros_z, poles_z, gain_z)


# --------------------------------------------------------------------------- a root, an exponential
def brentq(f: Callable[[float], float], a: float, b: float, *, xtol: float = 2e-12,
           rtol: float = 4 * np.finfo(float).eps, maxiter: int = 100) -> float:
    """A root of ``f`` in ``[a, b]`` (``f(a)`` and ``f(b)`` of opposite signs) by Brent's method [3]_.

    Inverse quadratic interpolation or secant steps while they shrink the bracket fast enough, else
    bisection, until the bracket is below ``xtol + rtol |x|``: the iteration of
    ``scipy.optimize.brentq(f, a, b, xtol=xtol, rtol=rtol, maxiter=maxiter)`` step for step, so the
    same root to the last bit. Raises ``ValueError`` for a bracket without a sign change and
    ``RuntimeError`` when ``maxiter`` steps do not converge.
    """
    if not (xtol > 0):
        raise ValueError(f"xtol must be positive, {xtol!r} was given")
    if rtol < 4 * np.finfo(float).eps:
        raise ValueError(f"rtol must be at least 4 eps, {rtol!r} was given")
    x_prev, x_cur = float(a), float(b)
    f_prev, f_cur = float(f(x_prev)), float(f(x_cur))
    if f_prev * f_cur > 0:
        raise ValueError("f(a) and f(b) must have different signs")
    if f_prev == 0:
        return x_prev
    if f_cur == 0:
        return x_cur
    x_blk = f_blk = step_prev = step_cur = 0.0
    for _ in range(maxiter):
        if f_prev != 0 and f_cur != 0 and math.copysign(1.0, f_prev) != math.copysign(1.0, f_cur):
            x_blk, f_blk = x_prev, f_prev  # the root lies between x_cur and x_blk
            step_prev = step_cur = x_cur - x_prev
        if abs(f_blk) < abs(f_cur):  # keep the best estimate in x_cur
            x_prev, x_cur, x_blk = x_cur, x_blk, x_cur
            f_prev, f_cur, f_blk = f_cur, f_blk, f_cur
        delta = (xtol + rtol * abs(x_cur)) / 2
        half = (x_blk - x_cur) / 2
        if f_cur == 0 or abs(half) < delta:
            return x_cur
        bisect = True
        if abs(step_prev) > delta and abs(f_cur) < abs(f_prev):
            if x_prev == x_blk:  # secant
                trial = -f_cur * (x_cur - x_prev) / (f_cur - f_prev)
            else:  # inverse quadratic through the three points
                d_prev = (f_prev - f_cur) / (x_prev - x_cur)
                d_blk = (f_blk - f_cur) / (x_blk - x_cur)
                trial = -f_cur * (f_blk * d_blk - f_prev * d_prev) / (d_blk * d_prev * (f_blk - f_prev))
            if 2 * abs(trial) < min(abs(step_prev), 3 * abs(half) - delta):
                step_prev, step_cur = step_cur, trial
                bisect = False
        if bisect:
            step_prev = step_cur = half
        x_prev, f_prev = x_cur, f_cur
        x_cur += step_cur if abs(step_cur) > delta else (delta if half > 0 else -delta)
        f_cur = float(f(x_cur))
    raise RuntimeError(f"brentq did not converge in {maxiter} iterations")


#: Pade coefficients b_0..b_m of the degrees used (Higham 2005 [1]_, eq. 2.5 and table 2.3).
_PADE = {3: (120.0, 60.0, 12.0, 1.0),
         5: (30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0),
         7: (17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0),
         9: (17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0, 2162160.0, 110880.0,
             3960.0, 90.0, 1.0),
         13: (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
              129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
              40840800.0, 960960.0, 16380.0, 182.0, 1.0)}
#: Bounds on ``||A^k||^(1/k)`` below which degree m is accurate to unit roundoff ([2]_, table 3.1 and
#: algorithm 5.1: 4.25 for degree 13 with that algorithm's bound).
_THETA = {3: 1.495585217958292e-2, 5: 2.539398330063230e-1, 7: 9.504178996162932e-1,
          9: 2.097847961257068e0, 13: 4.25}


def _norm1(x: np.ndarray) -> float:
    return float(np.abs(x).sum(axis=0).max())


def _ell(a: np.ndarray, m: int) -> int:
    """Extra squarings that keep the degree-m approximant's relative backward error at unit roundoff
    ([2]_, eq. 5.1): ``ceil(log2(alpha / u) / (2 m))``, ``alpha = |c_{2m+1}| |||A|^{2m+1}||_1 / ||A||_1``."""
    p = 2 * m + 1
    n_abs = _norm1(np.linalg.matrix_power(np.abs(a), p))
    if not n_abs:
        return 0
    c_recip = float(math.comb(2 * m, m) * math.factorial(p))
    alpha = n_abs / (_norm1(a) * c_recip)
    return max(int(math.ceil(math.log2(alpha / 2.0 ** -53) / (2 * m))), 0)


def _pade(a: np.ndarray, powers: list[np.ndarray], m: int) -> np.ndarray:
    """``r_m(A) = (V - U)^-1 (V + U)``, ``U`` the odd and ``V`` the even terms; ``powers`` = I, A^2, A^4, ..."""
    c = _PADE[m]
    if m == 13:  # Higham's evaluation with three products
        eye, a2, a4, a6 = powers
        u = a @ (a6 @ (c[13] * a6 + c[11] * a4 + c[9] * a2) + c[7] * a6 + c[5] * a4 + c[3] * a2 + c[1] * eye)
        v = a6 @ (c[12] * a6 + c[10] * a4 + c[8] * a2) + c[6] * a6 + c[4] * a4 + c[2] * a2 + c[0] * eye
    else:
        half = m // 2 + 1
        u = a @ sum(c[2 * j + 1] * powers[j] for j in range(half))
        v = sum(c[2 * j] * powers[j] for j in range(half))
    return np.linalg.solve(v - u, v + u)


def expm(a) -> np.ndarray:
    """Matrix exponential of a real square matrix: scaling and squaring with a Pade approximant.

    Al-Mohy and Higham's algorithm 5.1 [2]_ (the method of [1]_ with the degree and the number of
    squarings chosen from ``||A^k||^(1/k)``, exact 1-norms here, which does not overscale non-normal
    matrices such as the Golden Car's): degree 3, 5, 7 or 9 when enough, else 13 on ``A / 2^s``
    squared ``s`` times. The method of ``scipy.linalg.expm``; equal to it to rounding (below 1e-15
    relative for the Golden Car at the pipeline's steps, ``tests/estimator/test_dsp.py``).
    """
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"a must be a square matrix, shape {a.shape} was given")
    if not np.all(np.isfinite(a)):
        raise ValueError("a must be finite")
    n = a.shape[0]
    eye = np.eye(n)
    if n == 0 or not a.any():
        return eye
    a2 = a @ a
    a4 = a2 @ a2
    a6 = a4 @ a2
    d4, d6 = _norm1(a4) ** 0.25, _norm1(a6) ** (1 / 6)
    eta = max(d4, d6)
    for m in (3, 5):
        if eta <= _THETA[m] and _ell(a, m) == 0:
            return _pade(a, [eye, a2, a4, a6], m)
    a8 = a4 @ a4
    d8 = _norm1(a8) ** 0.125
    eta3 = max(d6, d8)
    for m in (7, 9):
        if eta3 <= _THETA[m] and _ell(a, m) == 0:
            return _pade(a, [eye, a2, a4, a6, a8], m)
    eta5 = min(eta3, max(d8, _norm1(a4 @ a6) ** 0.1))
    s = max(int(math.ceil(math.log2(eta5 / _THETA[13]))), 0)
    s += _ell(a / 2.0 ** s, 13)
    if s:
        a, a2, a4, a6 = a / 2.0 ** s, a2 / 2.0 ** (2 * s), a4 / 2.0 ** (4 * s), a6 / 2.0 ** (6 * s)
    r = _pade(a, [eye, a2, a4, a6], 13)
    for _ in range(s):
        r = r @ r
    return r
