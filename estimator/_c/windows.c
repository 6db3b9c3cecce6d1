/* estimator._c_windows: RoadAhead's compiled windows kernels (see common.h for the conventions).
 *
 * The kernels of estimator.trip and estimator.windows: the spatial resampling (two passes: the
 * distances, then the grid points, so that the caller allocates the outputs once their number is
 * known), the chord removal,
 * the two interpolations of the batched windows, the slope moments and the Whittle fits, each with
 * the arithmetic, in the same order, that its wrapper in estimator.trip or estimator.windows documents.
 */
#include "common.h"

#include <stdlib.h>

/* np.maximum(v, 0.0) as the resampler clips: reversing travels no road (NaN and -0.0 kept). */
static inline double clip_speed(double v)
{
    return (v >= 0.0 || v != v) ? v : 0.0;
}

/* The resampler's inputs: the last sample of the previous call (when has_last) then this call's. */
typedef struct {
    const double *v, *y;
    Py_ssize_t m, off;
    double last_t, last_v, last_y;
    long long s0;
    double fs;
} feed_t;

static inline double feed_t_at(const feed_t *f, Py_ssize_t i)
{
    return i < f->off ? f->last_t : (double)(f->s0 + (long long)(i - f->off)) / f->fs;
}

static inline double feed_v_at(const feed_t *f, Py_ssize_t i)
{
    return i < f->off ? f->last_v : clip_speed(f->v[i - f->off]);
}

static inline double feed_y_at(const feed_t *f, Py_ssize_t i)
{
    return i < f->off ? f->last_y : f->y[i - f->off];
}

/* resample_distance(v, m, has_last, last_t, last_v, s0, fs, x0, x) -> x[n - 1]
 * The distance at each of the n = m + has_last samples into x, by the running sum of
 * 0.5 (v_i + v_{i+1}) (t_{i+1} - t_i) as cumsum adds, from x0. */
static PyObject *resample_distance(PyObject *self, PyObject *args)
{
    Py_buffer bv = {0}, bx = {0};
    Py_ssize_t m;
    int has_last;
    double last_t, last_v, x0;
    long long s0;
    double fs;
    if (!PyArg_ParseTuple(args, "y*npddLddw*", &bv, &m, &has_last, &last_t, &last_v, &s0, &fs, &x0, &bx))
        return NULL;
    PyObject *ret = NULL;
    feed_t f = {(const double *)bv.buf, NULL, m, has_last ? 1 : 0, last_t, last_v, 0.0, s0, fs};
    Py_ssize_t n = m + f.off;
    if (m < 1) {
        PyErr_SetString(PyExc_ValueError, "resample_distance: at least one sample expected");
        goto done;
    }
    if (ra_check_len(&bv, m, 8, "resample_distance: v") || ra_check_len(&bx, n, 8, "resample_distance: x"))
        goto done;
    double *x = (double *)bx.buf;
    Py_BEGIN_ALLOW_THREADS
    double t_prev = feed_t_at(&f, 0), v_prev = feed_v_at(&f, 0), c = 0.0;
    x[0] = x0 + 0.0;
    for (Py_ssize_t i = 0; i < n - 1; i++) {
        double t_next = feed_t_at(&f, i + 1), v_next = feed_v_at(&f, i + 1);
        double d = 0.5 * (v_next + v_prev) * (t_next - t_prev);
        c = i == 0 ? d : c + d;
        x[i + 1] = x0 + c;
        t_prev = t_next;
        v_prev = v_next;
    }
    Py_END_ALLOW_THREADS
    ret = PyFloat_FromDouble(x[n - 1]);
done:
    PyBuffer_Release(&bv);
    PyBuffer_Release(&bx);
    return ret;
}

/* resample_grid(v, y, m, has_last, last_t, last_v, last_y, s0, fs, x, k_first, cnt, spacing, min_speed,
 *               z, tg, vg)
 * The grid points k_first .. k_first + cnt - 1 (times spacing) on the distances x of resample_distance:
 * brackets as searchsorted 'left' clipped to [1, n - 1] (a negative index wraps as numpy's does), the
 * linear weights, NaN where a bracket's sample is slower than min_speed; the speed at the grid times
 * as np.interp(tg, t, v). */
static PyObject *resample_grid(PyObject *self, PyObject *args)
{
    Py_buffer bv = {0}, by = {0}, bx = {0}, bz = {0}, btg = {0}, bvg = {0};
    Py_ssize_t m, cnt;
    int has_last;
    double last_t, last_v, last_y, fs, spacing, min_speed;
    long long s0, k_first;
    if (!PyArg_ParseTuple(args, "y*y*npdddLdy*Lnddw*w*w*", &bv, &by, &m, &has_last, &last_t, &last_v,
                          &last_y, &s0, &fs, &bx, &k_first, &cnt, &spacing, &min_speed, &bz, &btg, &bvg))
        return NULL;
    PyObject *ret = NULL;
    feed_t f = {(const double *)bv.buf, (const double *)by.buf, m, has_last ? 1 : 0, last_t, last_v, last_y,
                s0, fs};
    Py_ssize_t n = m + f.off;
    if (m < 1) {
        PyErr_SetString(PyExc_ValueError, "resample_grid: at least one sample expected");
        goto done;
    }
    if (ra_check_len(&bv, m, 8, "resample_grid: v") || ra_check_len(&by, m, 8, "resample_grid: y")
        || ra_check_len(&bx, n, 8, "resample_grid: x") || ra_check_len(&bz, cnt, 8, "resample_grid: z")
        || ra_check_len(&btg, cnt, 8, "resample_grid: tg") || ra_check_len(&bvg, cnt, 8, "resample_grid: vg"))
        goto done;
    double *t = malloc((size_t)m * sizeof(double));
    if (t == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    const double *v = f.v, *x = (const double *)bx.buf;
    double *z = (double *)bz.buf, *tg = (double *)btg.buf, *vg = (double *)bvg.buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < m; i++)
        t[i] = (double)(s0 + (long long)i) / fs;
    Py_ssize_t j = 0, ti = 0;
    for (Py_ssize_t q = 0; q < cnt; q++) {
        double g = (double)(k_first + (long long)q) * spacing;
        while (j < n && x[j] < g)
            j++;
        Py_ssize_t hi = j < 1 ? 1 : j;
        if (hi > n - 1)
            hi = n - 1;
        Py_ssize_t lo = hi - 1 < 0 ? hi - 1 + n : hi - 1;
        double x_lo = x[lo], x_hi = x[hi];
        double w = x_hi > x_lo ? (g - x_lo) / (x_hi - x_lo) : 1.0;
        double y_lo = feed_y_at(&f, lo), t_lo = feed_t_at(&f, lo);
        double zq = y_lo + w * (feed_y_at(&f, hi) - y_lo);
        double tq = t_lo + w * (feed_t_at(&f, hi) - t_lo);
        if (!(feed_v_at(&f, lo) >= min_speed && feed_v_at(&f, hi) >= min_speed))
            zq = NAN;
        z[q] = zq;
        tg[q] = tq;
        if (tq != tq)
            vg[q] = NAN;
        else if (tq < t[0])
            vg[q] = v[0];
        else if (tq >= t[m - 1])
            vg[q] = v[m - 1];
        else {
            while (ti > 0 && t[ti] > tq)
                ti--;
            while (t[ti + 1] <= tq)
                ti++;
            if (t[ti] == tq)
                vg[q] = v[ti];
            else
                vg[q] = (v[ti + 1] - v[ti]) / (t[ti + 1] - t[ti]) * (tq - t[ti]) + v[ti];
        }
    }
    Py_END_ALLOW_THREADS
    free(t);
    ret = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&bv);
    PyBuffer_Release(&by);
    PyBuffer_Release(&bx);
    PyBuffer_Release(&bz);
    PyBuffer_Release(&btg);
    PyBuffer_Release(&bvg);
    return ret;
}

/* chord_removed(z, nr, m, out): out = z - np.linspace(z[:, 0], z[:, -1], m, axis=1) for z (nr, m). */
static PyObject *chord_removed(PyObject *self, PyObject *args)
{
    Py_buffer bz = {0}, bo = {0};
    Py_ssize_t nr, m;
    if (!PyArg_ParseTuple(args, "y*nnw*", &bz, &nr, &m, &bo))
        return NULL;
    PyObject *ret = NULL;
    if (nr < 0 || m < 0 || (m > 0 && nr > PY_SSIZE_T_MAX / 8 / m)) {
        PyErr_SetString(PyExc_ValueError, "chord_removed: bad shape");
        goto done;
    }
    if (ra_check_len(&bz, nr * m, 8, "chord_removed: z") || ra_check_len(&bo, nr * m, 8, "chord_removed: out"))
        goto done;
    const double *z = (const double *)bz.buf;
    double *out = (double *)bo.buf;
    if (m > 0 && nr > 0) {
        /* the indices as doubles, once: the rows' loops then have no conversion and vectorise */
        double *idx = malloc((size_t)m * sizeof(double));
        if (idx == NULL) {
            PyErr_NoMemory();
            goto done;
        }
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < m; i++)
            idx[i] = (double)i;
        double div = (double)(m - 1);
        int any_zero = 0;
        for (Py_ssize_t r = 0; r < nr; r++)
            if ((z[r * m + m - 1] - z[r * m]) / div == 0.0)
                any_zero = 1;
        for (Py_ssize_t r = 0; r < nr; r++) {
            const double *zr = z + r * m;
            double *o = out + r * m;
            double start = zr[0], delta = zr[m - 1] - start, step = delta / div;
            if (any_zero)
                for (Py_ssize_t i = 0; i < m - 1; i++)
                    o[i] = zr[i] - ((idx[i] / div) * delta + start);
            else
                for (Py_ssize_t i = 0; i < m - 1; i++)
                    o[i] = zr[i] - (idx[i] * step + start);
            o[m - 1] = zr[m - 1] - zr[m - 1];
        }
        Py_END_ALLOW_THREADS
        free(idx);
    }
    ret = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&bz);
    PyBuffer_Release(&bo);
    return ret;
}

/* interp_two's rows, with each table column checked (checked: 1) or not (the caller has shown that all
 * are inside); returns 1 when a column falls outside fps or sps (column 0 is read instead). */
typedef struct {
    const double *lf, *xp, *fp, *sp, *fps, *sps;
    double *out, *outs;
    Py_ssize_t nw, nq, nc, nx, nj, njs, j_off;
} interp_t;

static inline int interp_rows(const interp_t *a, const int checked)
{
    static const double zero[1] = {0.0};
    const double *xp = a->xp, *fp = a->fp, *sp = a->sp;
    Py_ssize_t nx = a->nx, nc = a->nc, nq = a->nq, j_off = a->j_off;
    double x0 = xp[0], xl = xp[nx - 1];
    double inv = (double)(nx - 1) / (xl - x0);
    /* in range when (size_t)col < the width: a negative column wraps to a huge one */
    size_t wj = (size_t)a->nj, wjs = (size_t)(a->njs < a->nj ? a->njs : a->nj);
    size_t c_first = (size_t)(0 - j_off), c_last = (size_t)(nx - 1 - j_off);
    int bad = 0;
    for (Py_ssize_t w = 0; w < a->nw; w++) {
        const double *fw = a->nj ? a->fps + w * a->nj : zero, *sw = a->njs ? a->sps + w * a->njs : zero;
        for (Py_ssize_t q = 0; q < nq; q++) {
            const double *lq = a->lf + (w * nq + q) * nc;
            double *oq = a->out + (w * nq + q) * nc, *osq = a->outs + (w * nq + q) * nc;
            Py_ssize_t j = 0;
            for (Py_ssize_t c = 0; c < nc; c++) {
                double x = lq[c];
                size_t col;
                if (x != x) {
                    oq[c] = NAN;
                    osq[c] = NAN;
                } else if (x <= x0) {
                    col = c_first;
                    if (checked) {
                        bad |= col >= wj;
                        col = col < wj ? col : 0;
                    }
                    oq[c] = fp[0];
                    osq[c] = fw[col];
                } else if (x >= xl) {
                    col = c_last;
                    if (checked) {
                        bad |= col >= wj;
                        col = col < wj ? col : 0;
                    }
                    oq[c] = fp[nx - 1];
                    osq[c] = fw[col];
                } else {
                    if (c == 0 || xp[j] > x) {
                        /* int((x - x0) * inv) clipped to [0, nx - 2]: clipping first gives the same
                         * index and keeps the conversion defined */
                        double gj = (x - x0) * inv;
                        if (!(gj >= 0.0))
                            gj = 0.0;
                        if (gj > (double)(nx - 2))
                            gj = (double)(nx - 2);
                        j = (Py_ssize_t)gj;
                        while (j > 0 && xp[j] > x)
                            j--;
                    }
                    while (j < nx - 2 && xp[j + 1] <= x)
                        j++;
                    col = (size_t)(j - j_off);
                    if (xp[j] == x) {
                        if (checked) {
                            bad |= col >= wj;
                            col = col < wj ? col : 0;
                        }
                        oq[c] = fp[j];
                        osq[c] = fw[col];
                    } else {
                        if (checked) {
                            bad |= col >= wjs;
                            col = col < wjs ? col : 0;
                        }
                        double d = x - xp[j];
                        oq[c] = sp[j] * d + fp[j];
                        osq[c] = sw[col] * d + fw[col];
                    }
                }
            }
        }
    }
    return bad;
}

/* Whether every column interp_rows needs is inside fps and sps, shown cheaply: with xp ascending the
 * bracket rises with x, so lf's least and greatest values bound the columns. 0 when not shown. */
static int interp_columns_inside(const interp_t *a)
{
    const double *xp = a->xp;
    Py_ssize_t nx = a->nx, total = a->nw * a->nq * a->nc;
    for (Py_ssize_t i = 0; i + 1 < nx; i++)
        if (!(xp[i] < xp[i + 1]))
            return 0;
    double lo = INFINITY, hi = -INFINITY;
    for (Py_ssize_t i = 0; i < total; i++) {
        double x = a->lf[i];
        lo = x < lo ? x : lo;
        hi = x > hi ? x : hi;
    }
    if (!(lo <= hi))
        return 1; /* all NaN: no column read */
    Py_ssize_t wjs = a->njs < a->nj ? a->njs : a->nj, j_lo, j_hi;
    if (lo <= xp[0]) {
        if (a->j_off != 0 || a->nj < 1)
            return 0;
        j_lo = 0;
    } else {
        j_lo = 0;
        while (j_lo < nx - 2 && xp[j_lo + 1] <= lo)
            j_lo++;
    }
    if (hi >= xp[nx - 1]) {
        if (nx - 1 - a->j_off < 0 || nx - 1 - a->j_off >= a->nj)
            return 0;
        j_hi = nx - 2;
    } else {
        j_hi = j_lo;
        while (j_hi < nx - 2 && xp[j_hi + 1] <= hi)
            j_hi++;
    }
    return nx >= 2 && j_lo - a->j_off >= 0 && j_hi - a->j_off < wjs;
}

/* interp_two(lf, nw, nq, nc, xp, nx, fp, sp, fps, nj, sps, njs, j_off, out, outs)
 * np.interp(lf[w], xp, fp) into out and np.interp(lf[w], xp, fps[w]) into outs with numpy's
 * precomputed slopes (sp, and sps per row); lf, out, outs (nw, nq, nc), fps (nw, nj), sps (nw, njs)
 * holding the table's columns j_off.. A column outside fps or sps raises ValueError. */
static PyObject *interp_two(PyObject *self, PyObject *args)
{
    Py_buffer blf = {0}, bxp = {0}, bfp = {0}, bsp = {0}, bfps = {0}, bsps = {0}, bo = {0}, bos = {0};
    Py_ssize_t nw, nq, nc, nx, nj, njs, j_off;
    if (!PyArg_ParseTuple(args, "y*nnny*ny*y*y*ny*nnw*w*", &blf, &nw, &nq, &nc, &bxp, &nx, &bfp, &bsp, &bfps,
                          &nj, &bsps, &njs, &j_off, &bo, &bos))
        return NULL;
    PyObject *ret = NULL;
    Py_ssize_t total = 0;
    if (nw < 0 || nq < 0 || nc < 0 || nj < 0 || njs < 0 || nx < 1
        || (nq > 0 && nw > PY_SSIZE_T_MAX / 8 / nq) || (nc > 0 && nw * nq > PY_SSIZE_T_MAX / 8 / nc)
        || (nj > 0 && nw > PY_SSIZE_T_MAX / 8 / nj) || (njs > 0 && nw > PY_SSIZE_T_MAX / 8 / njs)) {
        PyErr_SetString(PyExc_ValueError, "interp_two: bad shape (xp must not be empty)");
        goto done;
    }
    total = nw * nq * nc;
    if (ra_check_len(&blf, total, 8, "interp_two: lf") || ra_check_len(&bxp, nx, 8, "interp_two: xp")
        || ra_check_len(&bfp, nx, 8, "interp_two: fp") || ra_check_len(&bsp, nx - 1, 8, "interp_two: sp")
        || ra_check_len(&bfps, nw * nj, 8, "interp_two: fps") || ra_check_len(&bsps, nw * njs, 8, "interp_two: sps")
        || ra_check_len(&bo, total, 8, "interp_two: out") || ra_check_len(&bos, total, 8, "interp_two: outs"))
        goto done;
    interp_t a = {(const double *)blf.buf, (const double *)bxp.buf, (const double *)bfp.buf,
                  (const double *)bsp.buf, (const double *)bfps.buf, (const double *)bsps.buf,
                  (double *)bo.buf, (double *)bos.buf, nw, nq, nc, nx, nj, njs, j_off};
    int bad;
    Py_BEGIN_ALLOW_THREADS
    bad = interp_columns_inside(&a) ? interp_rows(&a, 0) : interp_rows(&a, 1);
    Py_END_ALLOW_THREADS
    if (bad) {
        PyErr_SetString(PyExc_ValueError, "interp_two: a frequency needs a table column outside fps/sps");
        goto done;
    }
    ret = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&blf);
    PyBuffer_Release(&bxp);
    PyBuffer_Release(&bfp);
    PyBuffer_Release(&bsp);
    PyBuffer_Release(&bfps);
    PyBuffer_Release(&bsps);
    PyBuffer_Release(&bo);
    PyBuffer_Release(&bos);
    return ret;
}

/* slope_moments(ss, nss, i0, i1, k, m1, m2): m1[i] = mean(ss[i0:i1]), m2[i] = mean(ss[i0:i1]**2) by
 * numpy's pairwise sums where i1 > i0 (the others untouched); i0, i1 int64. */
static PyObject *slope_moments(PyObject *self, PyObject *args)
{
    Py_buffer bss = {0}, bi0 = {0}, bi1 = {0}, bm1 = {0}, bm2 = {0};
    Py_ssize_t nss, k;
    if (!PyArg_ParseTuple(args, "y*ny*y*nw*w*", &bss, &nss, &bi0, &bi1, &k, &bm1, &bm2))
        return NULL;
    PyObject *ret = NULL;
    if (ra_check_len(&bss, nss, 8, "slope_moments: ss") || ra_check_len(&bi0, k, 8, "slope_moments: i0")
        || ra_check_len(&bi1, k, 8, "slope_moments: i1") || ra_check_len(&bm1, k, 8, "slope_moments: m1")
        || ra_check_len(&bm2, k, 8, "slope_moments: m2"))
        goto done;
    const double *ss = (const double *)bss.buf;
    const int64_t *i0 = (const int64_t *)bi0.buf, *i1 = (const int64_t *)bi1.buf;
    double *m1 = (double *)bm1.buf, *m2 = (double *)bm2.buf;
    /* the squares only over the span the runs cover */
    int64_t lo = INT64_MAX, hi = INT64_MIN;
    for (Py_ssize_t i = 0; i < k; i++) {
        if (i1[i] > i0[i]) {
            if (i0[i] < 0 || i1[i] > (int64_t)nss) {
                PyErr_Format(PyExc_ValueError, "slope_moments: run %zd [%lld, %lld) outside ss[0:%zd]", i,
                             (long long)i0[i], (long long)i1[i], nss);
                goto done;
            }
            if (i0[i] < lo)
                lo = i0[i];
            if (i1[i] > hi)
                hi = i1[i];
        }
    }
    if (hi > lo) {
        double *sq = malloc((size_t)(hi - lo) * sizeof(double));
        if (sq == NULL) {
            PyErr_NoMemory();
            goto done;
        }
        Py_BEGIN_ALLOW_THREADS
        for (int64_t j = lo; j < hi; j++)
            sq[j - lo] = ss[j] * ss[j];
        for (Py_ssize_t i = 0; i < k; i++) {
            int64_t n = i1[i] - i0[i];
            if (n > 0) {
                m1[i] = ra_pairwise_sum(ss + i0[i], (Py_ssize_t)n) / (double)n;
                m2[i] = ra_pairwise_sum(sq + (i0[i] - lo), (Py_ssize_t)n) / (double)n;
            }
        }
        Py_END_ALLOW_THREADS
        free(sq);
    }
    ret = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&bss);
    PyBuffer_Release(&bi0);
    PyBuffer_Release(&bi1);
    PyBuffer_Release(&bm1);
    PyBuffer_Release(&bm2);
    return ret;
}

/* whittle_fits(n, m, gd, nr, n0, w_lo, w_hi, w_fixed, out): per row of gd (nr, m), on its finite bins,
 * out[r] = (bins, Gd(n0) at w_fixed, free w, free Gd(n0), status) as estimator.windows._whittle_fits. */
static PyObject *whittle_fits(PyObject *self, PyObject *args)
{
    Py_buffer bn = {0}, bgd = {0}, bo = {0};
    Py_ssize_t m, nrow;
    double n0, w_lo, w_hi, w_fixed;
    if (!PyArg_ParseTuple(args, "y*ny*nddddw*", &bn, &m, &bgd, &nrow, &n0, &w_lo, &w_hi, &w_fixed, &bo))
        return NULL;
    PyObject *ret = NULL;
    if (m < 0 || nrow < 0 || (m > 0 && nrow > PY_SSIZE_T_MAX / 8 / m) || nrow > PY_SSIZE_T_MAX / 40) {
        PyErr_SetString(PyExc_ValueError, "whittle_fits: bad shape");
        goto done;
    }
    if (ra_check_len(&bn, m, 8, "whittle_fits: n") || ra_check_len(&bgd, nrow * m, 8, "whittle_fits: gd")
        || ra_check_len(&bo, nrow * 5, 8, "whittle_fits: out"))
        goto done;
    double *work = malloc((size_t)(4 * (m > 0 ? m : 1)) * sizeof(double));
    if (work == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    const double *n = (const double *)bn.buf, *gd = (const double *)bgd.buf;
    double *out = (double *)bo.buf;
    Py_BEGIN_ALLOW_THREADS
    double *p = work, *x = work + m, *nr = work + 2 * m, *xc = work + 3 * m;
    for (Py_ssize_t r = 0; r < nrow; r++) {
        const double *g = gd + r * m;
        double *o = out + r * 5;
        Py_ssize_t cnt = 0;
        for (Py_ssize_t c = 0; c < m; c++) {
            if (g[c] == g[c]) {
                p[cnt] = g[c];
                nr[cnt] = n[c] / n0;
                x[cnt] = log(nr[cnt]);
                cnt++;
            }
        }
        o[0] = (double)cnt;
        o[1] = o[2] = o[3] = NAN;
        o[4] = 1.0;
        if (cnt < 3)
            continue;
        double g0 = 0.0, xm = 0.0;
        for (Py_ssize_t i = 0; i < cnt; i++) {
            g0 += p[i] * pow(nr[i], w_fixed);
            xm += x[i];
        }
        xm /= (double)cnt;
        for (Py_ssize_t i = 0; i < cnt; i++)
            xc[i] = x[i] - xm;
        double w = ra_waviness_root(p, xc, cnt, w_lo, w_hi, 2.0);
        if (!isfinite(w))
            continue;
        double gf = 0.0;
        for (Py_ssize_t i = 0; i < cnt; i++)
            gf += p[i] * pow(nr[i], w);
        o[1] = g0 / (double)cnt;
        o[2] = w;
        o[3] = gf / (double)cnt;
        o[4] = 0.0;
    }
    Py_END_ALLOW_THREADS
    free(work);
    ret = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&bn);
    PyBuffer_Release(&bgd);
    PyBuffer_Release(&bo);
    return ret;
}

static PyMethodDef methods[] = {
    {"resample_distance", resample_distance, METH_VARARGS,
     "resample_distance(v, m, has_last, last_t, last_v, s0, fs, x0, x) -> the last distance"},
    {"resample_grid", resample_grid, METH_VARARGS,
     "resample_grid(v, y, m, has_last, last_t, last_v, last_y, s0, fs, x, k_first, cnt, spacing, min_speed, "
     "z, tg, vg)"},
    {"chord_removed", chord_removed, METH_VARARGS, "chord_removed(z, nr, m, out)"},
    {"interp_two", interp_two, METH_VARARGS,
     "interp_two(lf, nw, nq, nc, xp, nx, fp, sp, fps, nj, sps, njs, j_off, out, outs)"},
    {"slope_moments", slope_moments, METH_VARARGS, "slope_moments(ss, nss, i0, i1, k, m1, m2)"},
    {"whittle_fits", whittle_fits, METH_VARARGS, "whittle_fits(n, m, gd, nr, n0, w_lo, w_hi, w_fixed, out)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_c_windows", "RoadAhead's compiled windows kernels (estimator.pipeline's).", -1,
    methods,
};

PyMODINIT_FUNC PyInit__c_windows(void)
{
    return PyModule_Create(&module);
}
