/* Shared by RoadAhead's compiled kernels (the C files of estimator/_c): argument checks and two numeric
 * routines used by more than one module, each with the arithmetic of its numpy or Python original.
 *
 * Every module is built with -ffp-contract=off (pyproject.toml): no fused multiply-add, so each
 * operation rounds as numpy's does and results are equal to the last bit on every machine.
 * Loops run with the GIL released (Py_BEGIN_ALLOW_THREADS); arrays come in through the buffer
 * protocol (C-contiguous float64 or int64, checked against the lengths the caller states).
 */
#ifndef ROADAHEAD_COMMON_H
#define ROADAHEAD_COMMON_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>

/* Fail with ValueError unless the buffer holds at least `count` items of `itemsize` bytes (a count
 * whose byte size overflows fails too). */
static inline int ra_check_len(const Py_buffer *buf, Py_ssize_t count, Py_ssize_t itemsize, const char *name)
{
    if (count < 0 || (itemsize > 0 && count > PY_SSIZE_T_MAX / itemsize) || buf->len < count * itemsize) {
        PyErr_Format(PyExc_ValueError, "%s: %zd items of %zd bytes expected, the buffer holds %zd bytes",
                     name, count, itemsize, buf->len);
        return -1;
    }
    return 0;
}

/* a * b for sizes, or -1 when either is negative or the product would overflow (ra_check_len then
 * refuses it: a huge stated size must not wrap around to a small one). */
static inline Py_ssize_t ra_size_mul(Py_ssize_t a, Py_ssize_t b)
{
    if (a < 0 || b < 0 || (b > 0 && a > PY_SSIZE_T_MAX / b))
        return -1;
    return a * b;
}

/* Release every buffer of a call (those not filled yet have obj == NULL). */
static inline void ra_release(Py_buffer *bufs, int count)
{
    for (int i = 0; i < count; i++)
        if (bufs[i].obj != NULL)
            PyBuffer_Release(&bufs[i]);
}

/* np.sum(a[0:n]) for contiguous float64: numpy's pairwise summation (blocks of 8 below 128
 * items, halves rounded down to a multiple of 8 above), bit for bit. */
static inline double ra_pairwise_sum(const double *a, Py_ssize_t n)
{
    if (n < 8) {
        double res = 0.0;
        for (Py_ssize_t i = 0; i < n; i++)
            res += a[i];
        return res;
    }
    if (n <= 128) {
        double r0 = a[0], r1 = a[1], r2 = a[2], r3 = a[3], r4 = a[4], r5 = a[5], r6 = a[6], r7 = a[7];
        Py_ssize_t i = 8;
        for (; i < n - (n % 8); i += 8) {
            r0 += a[i];
            r1 += a[i + 1];
            r2 += a[i + 2];
            r3 += a[i + 3];
            r4 += a[i + 4];
            r5 += a[i + 5];
            r6 += a[i + 6];
            r7 += a[i + 7];
        }
        double res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7));
        for (; i < n; i++)
            res += a[i];
        return res;
    }
    Py_ssize_t n2 = n / 2;
    n2 -= n2 % 8;
    return ra_pairwise_sum(a, n2) + ra_pairwise_sum(a + n2, n - n2);
}

/* fit_free_waviness's score at w and its derivative (nu_p: weight x PSD, xc: centred log n). */
static inline void ra_waviness_score(const double *nu_p, const double *xc, Py_ssize_t m, double w,
                              double *score, double *slope)
{
    double se = 0.0, sx = 0.0, sxx = 0.0;
    for (Py_ssize_t i = 0; i < m; i++) {
        double e = nu_p[i] * exp(w * xc[i]);
        se += e;
        sx += e * xc[i];
        sxx += e * xc[i] * xc[i];
    }
    double s = sx / se;
    *score = s;
    *slope = sxx / se - s * s;
}

/* fit_free_waviness's w: the score's root in [w_lo, w_hi], NaN when the score does not change
 * sign there. Newton steps from w_start kept inside the bracket (bisection otherwise), to 1e-13
 * (estimator.pooled_fit.waviness_root documents it). */
static inline double ra_waviness_root(const double *nu_p, const double *xc, Py_ssize_t m, double w_lo,
                               double w_hi, double w_start)
{
    double s_lo, s_hi, s, ds;
    ra_waviness_score(nu_p, xc, m, w_lo, &s_lo, &ds);
    ra_waviness_score(nu_p, xc, m, w_hi, &s_hi, &ds);
    if (!(s_lo < 0.0 && 0.0 < s_hi))
        return NAN;
    double a = w_lo, b = w_hi;
    double w = fmin(fmax(w_start, a), b);
    for (int it = 0; it < 200; it++) {
        ra_waviness_score(nu_p, xc, m, w, &s, &ds);
        if (s == 0.0)
            break;
        if (s < 0.0)
            a = w;
        else
            b = w;
        double wn = ds > 0.0 ? w - s / ds : 0.5 * (a + b);
        if (!(a < wn && wn < b))
            wn = 0.5 * (a + b);
        if (fabs(wn - w) <= 1e-13 || b - a <= 1e-13) {
            w = wn;
            break;
        }
        w = wn;
    }
    return w;
}

#endif
