/* estimator._c_spectrum: RoadAhead's compiled spectrum kernels (see common.h for the conventions).
 *
 * The Welch batch of estimator.spectrum (slopes, detrended windowed segments, segment power), the
 * log-grid sums of to_log_grid_batch, and the pooled ISO 8608 fit of estimator.pooled_fit. Each one
 * does the arithmetic of the numpy or Python code its docstring names, in the same order.
 */
#include "common.h"

#include <stdlib.h>

/* slopes(z, rows, cols, dx, out): out = np.diff(z, axis=1, prepend=2 z[:, :1] - z[:, 1:2]) / dx
 * for a C-contiguous (rows, cols) float64 z, cols >= 2. */
static PyObject *slopes(PyObject *self, PyObject *args)
{
    Py_buffer b[2] = {{0}};
    Py_ssize_t rows, cols;
    double dx;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*nndw*", &b[0], &rows, &cols, &dx, &b[1]))
        return NULL;
    if (rows < 0 || cols < 2) {
        PyErr_Format(PyExc_ValueError, "slopes: rows >= 0 and cols >= 2 expected, %zd and %zd were given", rows,
                     cols);
        goto fail;
    }
    if (ra_check_len(&b[0], ra_size_mul(rows, cols), 8, "slopes z") ||
        ra_check_len(&b[1], ra_size_mul(rows, cols), 8, "slopes out"))
        goto fail;
    const double *z = (const double *)b[0].buf;
    double *out = (double *)b[1].buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = 0; r < rows; r++) {
        const double *zr = z + r * cols;
        double *o = out + r * cols;
        o[0] = (zr[0] - (2.0 * zr[0] - zr[1])) / dx;
        for (Py_ssize_t i = 1; i < cols; i++)
            o[i] = (zr[i] - zr[i - 1]) / dx;
    }
    Py_END_ALLOW_THREADS
    ra_release(b, 2);
    Py_RETURN_NONE;
fail:
    ra_release(b, 2);
    return NULL;
}

/* detrended_segments(y, rows, cols, win, nperseg, step, k, out): out[r, j] = (seg - seg.mean()) * win for
 * segment j = y[r, j step : j step + nperseg] of each row (numpy's mean: pairwise sum / nperseg);
 * out is C-contiguous (rows, k, nperseg). */
static PyObject *detrended_segments(PyObject *self, PyObject *args)
{
    Py_buffer b[3] = {{0}};
    Py_ssize_t rows, cols, nps, step, k;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*nny*nnnw*", &b[0], &rows, &cols, &b[1], &nps, &step, &k, &b[2]))
        return NULL;
    /* every segment inside its row: the last one starts at (k - 1) step */
    if (rows < 0 || nps < 1 || step < 1 || k < 0 || nps > cols || (k > 0 && (k - 1) > (cols - nps) / step)) {
        PyErr_Format(PyExc_ValueError,
                     "detrended_segments: %zd segments of %zd samples %zd apart do not fit rows of %zd samples", k,
                     nps, step, cols);
        goto fail;
    }
    if (ra_check_len(&b[0], ra_size_mul(rows, cols), 8, "detrended_segments y") ||
        ra_check_len(&b[1], nps, 8, "detrended_segments win") ||
        ra_check_len(&b[2], ra_size_mul(ra_size_mul(rows, k), nps), 8, "detrended_segments out"))
        goto fail;
    const double *y = (const double *)b[0].buf;
    const double *win = (const double *)b[1].buf;
    double *out = (double *)b[2].buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = 0; r < rows; r++) {
        const double *row = y + r * cols;
        for (Py_ssize_t j = 0; j < k; j++) {
            const double *seg = row + j * step;
            double *o = out + (r * k + j) * nps;
            double mean = ra_pairwise_sum(seg, nps) / (double)nps;
            for (Py_ssize_t i = 0; i < nps; i++)
                o[i] = (seg[i] - mean) * win[i];
        }
    }
    Py_END_ALLOW_THREADS
    ra_release(b, 3);
    Py_RETURN_NONE;
fail:
    ra_release(b, 3);
    return NULL;
}

/* segment_power(x, rows, k, nf, factor, out): out[r, f] = sum_j |x[r, j, f]|^2 * factor[f], the segments
 * summed in order, for a C-contiguous (rows, k, nf) complex128 x (pairs of float64), k >= 1. */
static PyObject *segment_power(PyObject *self, PyObject *args)
{
    Py_buffer b[3] = {{0}};
    Py_ssize_t rows, k, nf;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*nnny*w*", &b[0], &rows, &k, &nf, &b[1], &b[2]))
        return NULL;
    if (rows < 0 || k < 1 || nf < 0) {
        PyErr_Format(PyExc_ValueError, "segment_power: rows >= 0, k >= 1, nf >= 0 expected, %zd, %zd, %zd were given",
                     rows, k, nf);
        goto fail;
    }
    if (ra_check_len(&b[0], ra_size_mul(ra_size_mul(rows, k), nf), 16, "segment_power x") ||
        ra_check_len(&b[1], nf, 8, "segment_power factor") || ra_check_len(&b[2], ra_size_mul(rows, nf), 8, "segment_power out"))
        goto fail;
    const double *x = (const double *)b[0].buf;
    const double *factor = (const double *)b[1].buf;
    double *out = (double *)b[2].buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = 0; r < rows; r++) {
        const double *xr = x + 2 * r * k * nf;
        for (Py_ssize_t f = 0; f < nf; f++) {
            const double *v = xr + 2 * f;
            double acc = v[0] * v[0] + v[1] * v[1];
            for (Py_ssize_t j = 1; j < k; j++) {
                v = xr + 2 * (j * nf + f);
                acc += v[0] * v[0] + v[1] * v[1];
            }
            out[r * nf + f] = acc * factor[f];
        }
    }
    Py_END_ALLOW_THREADS
    ra_release(b, 3);
    Py_RETURN_NONE;
fail:
    ra_release(b, 3);
    return NULL;
}

/* binned_sums(use, gd, rows, nf, cols, ncols, bin_of, m, sums, counts): per row r, for each c in order,
 * where use[r, cols[c]]: sums[r, bin_of[c]] += gd[r, cols[c]] and counts[r, bin_of[c]] += 1.
 * use: (rows, nf) bool (1 byte each), gd: (rows, nf) float64, cols, bin_of: (ncols,) int64,
 * sums: (rows, m) float64 and counts: (rows, m) int64, added to. */
static PyObject *binned_sums(PyObject *self, PyObject *args)
{
    Py_buffer b[6] = {{0}};
    Py_ssize_t rows, nf, ncols, m;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*nny*ny*nw*w*", &b[0], &b[1], &rows, &nf, &b[2], &ncols, &b[3], &m, &b[4],
                          &b[5]))
        return NULL;
    if (rows < 0 || nf < 0 || ncols < 0 || m < 0) {
        PyErr_SetString(PyExc_ValueError, "binned_sums: negative sizes");
        goto fail;
    }
    if (ra_check_len(&b[0], ra_size_mul(rows, nf), 1, "binned_sums use") ||
        ra_check_len(&b[1], ra_size_mul(rows, nf), 8, "binned_sums gd") || ra_check_len(&b[2], ncols, 8, "binned_sums cols") ||
        ra_check_len(&b[3], ncols, 8, "binned_sums bin_of") ||
        ra_check_len(&b[4], ra_size_mul(rows, m), 8, "binned_sums sums") ||
        ra_check_len(&b[5], ra_size_mul(rows, m), 8, "binned_sums counts"))
        goto fail;
    const unsigned char *use = (const unsigned char *)b[0].buf;
    const double *gd = (const double *)b[1].buf;
    const int64_t *cols = (const int64_t *)b[2].buf;
    const int64_t *bin_of = (const int64_t *)b[3].buf;
    double *sums = (double *)b[4].buf;
    int64_t *counts = (int64_t *)b[5].buf;
    for (Py_ssize_t c = 0; c < ncols; c++) {
        if (cols[c] < 0 || cols[c] >= nf || bin_of[c] < 0 || bin_of[c] >= m) {
            PyErr_Format(PyExc_ValueError, "binned_sums: column %zd (%lld, bin %lld) outside %zd columns and %zd bins",
                         c, (long long)cols[c], (long long)bin_of[c], nf, m);
            goto fail;
        }
    }
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = 0; r < rows; r++) {
        const unsigned char *ur = use + r * nf;
        const double *gr = gd + r * nf;
        double *sr = sums + r * m;
        int64_t *cr = counts + r * m;
        for (Py_ssize_t c = 0; c < ncols; c++) {
            int64_t j = cols[c];
            if (ur[j]) {
                sr[bin_of[c]] += gr[j];
                cr[bin_of[c]] += 1;
            }
        }
    }
    Py_END_ALLOW_THREADS
    ra_release(b, 6);
    Py_RETURN_NONE;
fail:
    ra_release(b, 6);
    return NULL;
}

/* waviness_root(nu_p, xc, m, w_lo, w_hi, w_start) -> float: common.h's ra_waviness_root. */
static PyObject *waviness_root(PyObject *self, PyObject *args)
{
    Py_buffer b[2] = {{0}};
    Py_ssize_t m;
    double w_lo, w_hi, w_start, w;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*nddd", &b[0], &b[1], &m, &w_lo, &w_hi, &w_start))
        return NULL;
    if (ra_check_len(&b[0], m, 8, "waviness_root nu_p") || ra_check_len(&b[1], m, 8, "waviness_root xc")) {
        ra_release(b, 2);
        return NULL;
    }
    Py_BEGIN_ALLOW_THREADS
    w = ra_waviness_root((const double *)b[0].buf, (const double *)b[1].buf, m, w_lo, w_hi, w_start);
    Py_END_ALLOW_THREADS
    ra_release(b, 2);
    return PyFloat_FromDouble(w);
}

/* Python's min(a, b) and max(a, b) on floats (the first unless the second compares below / above it). */
static inline double py_min(double a, double b) { return b < a ? b : a; }
static inline double py_max(double a, double b) { return b > a ? b : a; }

/* estimator.pooled_fit._fit_pooled on m bins; tmp holds 6 m doubles. */
static void fit_pooled_core(const double *n, const double *w, const double *ws, Py_ssize_t m, double n0,
                            double w_fixed, double w_lo, double w_hi, double *out, double *tmp)
{
    double *nn = tmp, *g = tmp + m, *nu = tmp + 2 * m, *x = tmp + 3 * m, *nu_p = tmp + 4 * m, *xc = tmp + 5 * m;
    Py_ssize_t cnt = 0;
    double w_max = 0.0;
    for (Py_ssize_t i = 0; i < m; i++) {
        if (w[i] > 0.0) {
            nn[cnt] = n[i];
            g[cnt] = ws[i] / w[i];
            nu[cnt] = w[i];
            if (w[i] > w_max)
                w_max = w[i];
            cnt++;
        }
    }
    out[0] = 2.0; /* FIT_TOO_FEW_BINS */
    out[1] = out[2] = out[3] = out[4] = NAN;
    if (cnt < 3)
        return;
    double lo = nn[0], hi = nn[0];
    for (Py_ssize_t i = 0; i < cnt; i++) {
        lo = py_min(lo, nn[i]);
        hi = py_max(hi, nn[i]);
    }
    out[3] = lo;
    out[4] = hi;
    out[0] = 1.0; /* FIT_FAILED */
    int any_positive = 0;
    for (Py_ssize_t i = 0; i < cnt; i++) {
        if (!(isfinite(g[i]) && g[i] >= 0.0))
            return; /* fit_gd_n0: gd_m3 must be finite and non-negative */
        if (g[i] > 0.0)
            any_positive = 1;
    }
    if (!any_positive)
        return; /* fit_gd_n0: zero over the whole band */
    if (!isfinite(w_max))
        return; /* fit_gd_n0: the dof (weight / largest weight) must be positive and finite */
    double s_nu = 0.0, s_g0 = 0.0, s_x = 0.0;
    for (Py_ssize_t i = 0; i < cnt; i++) {
        nu[i] = nu[i] / w_max;
        if (!(nu[i] > 0.0))
            return; /* a weight that underflows against the largest: the same refusal */
        double r = nn[i] / n0;
        x[i] = log(r);
        s_nu += nu[i];
        s_g0 += nu[i] * g[i] * pow(r, w_fixed);
        s_x += nu[i] * x[i];
    }
    double g0 = s_g0 / s_nu;
    if (!(isfinite(g0) && g0 > 0.0))
        return; /* iso_class of the fit refuses it (an underflow or overflow): fit_gd_n0 raises */
    out[0] = 0.0; /* FIT_OK */
    out[1] = g0;
    double xm = s_x / s_nu;
    for (Py_ssize_t i = 0; i < cnt; i++) {
        nu_p[i] = nu[i] * g[i];
        xc[i] = x[i] - xm;
    }
    double wv = ra_waviness_root(nu_p, xc, cnt, w_lo, w_hi, w_fixed);
    if (!isfinite(wv))
        return; /* no root inside the bounds: fit_free_waviness raises, the waviness is None */
    double s_gf = 0.0;
    for (Py_ssize_t i = 0; i < cnt; i++)
        s_gf += nu[i] * g[i] * pow(nn[i] / n0, wv);
    double gf = s_gf / s_nu;
    if (isfinite(gf) && gf > 0.0) /* else fit_free_waviness's result (its class) raises: no waviness */
        out[2] = wv;
}

/* fit_pooled(n, w, ws, m, n0, w_fixed, w_lo, w_hi, out): estimator.pooled_fit._fit_pooled, out 5 float64. */
static PyObject *fit_pooled(PyObject *self, PyObject *args)
{
    Py_buffer b[4] = {{0}};
    Py_ssize_t m;
    double n0, w_fixed, w_lo, w_hi;
    double *tmp = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*y*nddddw*", &b[0], &b[1], &b[2], &m, &n0, &w_fixed, &w_lo, &w_hi, &b[3]))
        return NULL;
    if (ra_check_len(&b[0], m, 8, "fit_pooled n") || ra_check_len(&b[1], m, 8, "fit_pooled w") ||
        ra_check_len(&b[2], m, 8, "fit_pooled ws") || ra_check_len(&b[3], 5, 8, "fit_pooled out"))
        goto fail;
    tmp = (double *)malloc((size_t)(6 * (m > 0 ? m : 1)) * sizeof(double));
    if (tmp == NULL) {
        PyErr_NoMemory();
        goto fail;
    }
    Py_BEGIN_ALLOW_THREADS
    fit_pooled_core((const double *)b[0].buf, (const double *)b[1].buf, (const double *)b[2].buf, m, n0, w_fixed,
                    w_lo, w_hi, (double *)b[3].buf, tmp);
    Py_END_ALLOW_THREADS
    free(tmp);
    ra_release(b, 4);
    Py_RETURN_NONE;
fail:
    ra_release(b, 4);
    return NULL;
}

static PyMethodDef methods[] = {
    {"slopes", slopes, METH_VARARGS, "slopes(z, rows, cols, dx, out): the prewhitening first difference."},
    {"detrended_segments", detrended_segments, METH_VARARGS,
     "detrended_segments(y, rows, cols, win, nperseg, step, k, out): mean-removed, windowed Welch segments."},
    {"segment_power", segment_power, METH_VARARGS,
     "segment_power(x, rows, k, nf, factor, out): the segments' |rfft|^2 summed, times factor."},
    {"binned_sums", binned_sums, METH_VARARGS,
     "binned_sums(use, gd, rows, nf, cols, ncols, bin_of, m, sums, counts): used values summed into bins."},
    {"waviness_root", waviness_root, METH_VARARGS,
     "waviness_root(nu_p, xc, m, w_lo, w_hi, w_start) -> float: fit_free_waviness's w (NaN: no root)."},
    {"fit_pooled", fit_pooled, METH_VARARGS,
     "fit_pooled(n, w, ws, m, n0, w_fixed, w_lo, w_hi, out): the ISO 8608 fits of pooled sums."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_c_spectrum", "RoadAhead's compiled spectrum kernels.", -1, methods,
};

PyMODINIT_FUNC PyInit__c_spectrum(void)
{
    return PyModule_Create(&module);
}
