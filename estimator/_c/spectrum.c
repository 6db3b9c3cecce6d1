/* estimator._c_spectrum: RoadAhead's compiled spectrum kernels (see common.h for the conventions).
 *
 * The Welch batch of estimator.spectrum (slopes, detrended windowed segments, segment power), the
 * log-grid sums of to_log_grid_batch. Each one does the arithmetic of the numpy or Python code its
 * docstring names, in the same order.
 */
#include "common.h"

/* a * b for sizes, or -1 when either is negative or the product would overflow (ra_check_len then refuses
 * it: a huge stated size must not wrap around to a small one). */
static Py_ssize_t size_mul(Py_ssize_t a, Py_ssize_t b)
{
    if (a < 0 || b < 0 || (b > 0 && a > PY_SSIZE_T_MAX / b))
        return -1;
    return a * b;
}

/* ra_check_len, also refusing a count whose size in bytes would overflow. */
static int check_len(const Py_buffer *buf, Py_ssize_t count, Py_ssize_t itemsize, const char *name)
{
    return ra_check_len(buf, size_mul(count, itemsize) < 0 ? -1 : count, itemsize, name);
}

/* Release every buffer of a call (those not filled yet have obj == NULL). */
static void release(Py_buffer *bufs, int count)
{
    for (int i = 0; i < count; i++)
        if (bufs[i].obj != NULL)
            PyBuffer_Release(&bufs[i]);
}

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
    if (check_len(&b[0], size_mul(rows, cols), 8, "slopes z") ||
        check_len(&b[1], size_mul(rows, cols), 8, "slopes out"))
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
    release(b, 2);
    Py_RETURN_NONE;
fail:
    release(b, 2);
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
    if (check_len(&b[0], size_mul(rows, cols), 8, "detrended_segments y") ||
        check_len(&b[1], nps, 8, "detrended_segments win") ||
        check_len(&b[2], size_mul(size_mul(rows, k), nps), 8, "detrended_segments out"))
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
    release(b, 3);
    Py_RETURN_NONE;
fail:
    release(b, 3);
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
    if (check_len(&b[0], size_mul(size_mul(rows, k), nf), 16, "segment_power x") ||
        check_len(&b[1], nf, 8, "segment_power factor") || check_len(&b[2], size_mul(rows, nf), 8, "segment_power out"))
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
    release(b, 3);
    Py_RETURN_NONE;
fail:
    release(b, 3);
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
    if (check_len(&b[0], size_mul(rows, nf), 1, "binned_sums use") ||
        check_len(&b[1], size_mul(rows, nf), 8, "binned_sums gd") || check_len(&b[2], ncols, 8, "binned_sums cols") ||
        check_len(&b[3], ncols, 8, "binned_sums bin_of") ||
        check_len(&b[4], size_mul(rows, m), 8, "binned_sums sums") ||
        check_len(&b[5], size_mul(rows, m), 8, "binned_sums counts"))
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
    release(b, 6);
    Py_RETURN_NONE;
fail:
    release(b, 6);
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
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_c_spectrum", "RoadAhead's compiled spectrum kernels.", -1, methods,
};

PyMODINIT_FUNC PyInit__c_spectrum(void)
{
    return PyModule_Create(&module);
}
