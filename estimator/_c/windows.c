/* estimator._c_windows: RoadAhead's compiled windows kernels (see common.h for the conventions).
 *
 * The kernels of estimator.trip and estimator.windows: the spatial resampling (two passes: the
 * distances, then the grid points, so that the caller allocates the outputs once their number is
 * known), the chord removal,
 * the two interpolations of the batched windows, the slope moments, the Whittle fits and the road-event
 * statistics (estimator.events), each with the arithmetic, in the same order, that its wrapper in
 * estimator.trip, estimator.windows or estimator.events documents.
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

/* The statistics at one point, from the running sum b = cs + p (b[k] = sum of z below p + k): the pulse
 * residual (centre mean minus the mean of the two side windows) and the step residual (right minus left
 * less the outer windows' slope); event_stats and event_shape both read them here. */
static inline double pulse_stat(const double *b, long long c, long long g, long long s)
{
    long long a = -(c / 2);
    double side = (b[a - g] - b[a - g - s]) + (b[a + c + g + s] - b[a + c + g]);
    return (b[a + c] - b[a]) * (1.0 / (double)c) + side * (-0.5 / (double)s);
}

static inline double step_stat(const double *b, long long sg, long long ss)
{
    double k = (double)(2 * sg + ss) / (2.0 * (double)ss);
    double near = (b[sg + ss] - b[sg]) - (b[-sg] - b[-sg - ss]);
    double far = (b[sg + 2 * ss] - b[sg + ss]) - (b[-sg - ss] - b[-sg - 2 * ss]);
    return near * ((1.0 + k) / (double)ss) - far * (k / (double)ss);
}

/* event_stats(z, nz, first, count, step, geo, ngeo, cs, out)
 * estimator.events._stats for a profile without NaN, |r| stored: cs = the running sum of z (as
 * np.cumsum adds, cs[0] = 0), then at p = first, first + step, ... below first + count, per pulse
 * scale (c, g, s) of geo (a = -(c / 2)):
 *     |(cs[p+a+c] - cs[p+a]) * (1 / c) + ((cs[p+a-g] - cs[p+a-g-s]) + (cs[p+a+c+g+s] - cs[p+a+c+g])) * (-0.5 / s)|
 * and for the step (g, s, the last two of geo), with k = (2 g + s) / (2 s):
 *     |((cs[p+g+s] - cs[p+g]) - (cs[p-g] - cs[p-g-s])) * ((1 + k) / s) - ((cs[p+g+2s] - cs[p+g+s])
 *       - (cs[p-g-s] - cs[p-g-2s])) * (k / s)|
 * the numpy path's operations in its order. out: (npulse + 1) rows of n_out = ceil(count / step). */
static PyObject *event_stats(PyObject *self, PyObject *args)
{
    Py_buffer bz = {0}, bg = {0}, bc = {0}, bo = {0};
    Py_ssize_t nz, first, count, step, ngeo;
    if (!PyArg_ParseTuple(args, "y*nnnny*nw*w*", &bz, &nz, &first, &count, &step, &bg, &ngeo, &bc, &bo))
        return NULL;
    PyObject *ret = NULL;
    Py_ssize_t npulse = (ngeo - 2) / 3, n_out = step > 0 ? (count + step - 1) / step : 0;
    if (step < 1 || count < 0 || first < 0 || ngeo < 2 || (ngeo - 2) % 3 != 0) {
        PyErr_SetString(PyExc_ValueError, "event_stats: step >= 1, count >= 0, first >= 0, geo of 3 n + 2");
        goto done;
    }
    if (ra_check_len(&bz, nz, 8, "event_stats: z") || ra_check_len(&bg, ngeo, 8, "event_stats: geo") ||
        ra_check_len(&bc, nz + 1, 8, "event_stats: cs") ||
        ra_check_len(&bo, ra_size_mul(npulse + 1, n_out), 8, "event_stats: out"))
        goto done;
    const int64_t *geo = (const int64_t *)bg.buf;
    long long lo = 0, hi = 0; /* the offsets read, from p */
    for (Py_ssize_t j = 0; j < npulse; j++) {
        long long c = geo[3 * j], g = geo[3 * j + 1], s = geo[3 * j + 2], a = -(c / 2);
        if (c < 1 || g < 0 || s < 1) {
            PyErr_SetString(PyExc_ValueError, "event_stats: pulse windows must be c >= 1, g >= 0, s >= 1");
            goto done;
        }
        if (a - g - s < lo)
            lo = a - g - s;
        if (a + c + g + s > hi)
            hi = a + c + g + s;
    }
    long long sg = geo[ngeo - 2], ss = geo[ngeo - 1];
    if (sg < 0 || ss < 1) {
        PyErr_SetString(PyExc_ValueError, "event_stats: step windows must be g >= 0, s >= 1");
        goto done;
    }
    if (-sg - 2 * ss < lo)
        lo = -sg - 2 * ss;
    if (sg + 2 * ss > hi)
        hi = sg + 2 * ss;
    if (n_out > 0 && (first + lo < 0 || first + (n_out - 1) * step + hi > nz)) {
        PyErr_SetString(PyExc_ValueError, "event_stats: the windows reach beyond the profile");
        goto done;
    }
    const double *z = (const double *)bz.buf;
    double *cs = (double *)bc.buf, *out = (double *)bo.buf;
    Py_BEGIN_ALLOW_THREADS
    cs[0] = 0.0;
    double acc = 0.0;
    for (Py_ssize_t i = 0; i < nz; i++) {
        acc = i == 0 ? z[0] : acc + z[i];
        cs[i + 1] = acc;
    }
    for (Py_ssize_t j = 0; j < npulse; j++) {
        long long c = geo[3 * j], g = geo[3 * j + 1], s = geo[3 * j + 2];
        double *row = out + j * n_out;
        for (Py_ssize_t q = 0; q < n_out; q++)
            row[q] = fabs(pulse_stat(cs + first + q * step, c, g, s));
    }
    {
        double *row = out + npulse * n_out;
        for (Py_ssize_t q = 0; q < n_out; q++)
            row[q] = fabs(step_stat(cs + first + q * step, sg, ss));
    }
    Py_END_ALLOW_THREADS
    ret = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&bz);
    PyBuffer_Release(&bg);
    PyBuffer_Release(&bc);
    PyBuffer_Release(&bo);
    return ret;
}

/* event_best(r, ns, rstride, col0, ncol, bc, med, nmed, row0, kb, factor, floor, inv, best)
 * estimator.events' scores on columns col0 .. col0 + ncol of r (ns rows of rstride |residuals|, read in
 * place: the caller's columns need no copy): for block i (columns i bc .. (i + 1) bc of those) the
 * scale of statistic j is factor x the median of the finite med[m][j], m = row0 + i - kb ..
 * row0 + i + kb within [0, nmed) (med: nmed rows of ns block means); inv[i][j] = 1 / max(scale, floor),
 * 1 / floor without a finite value; best[q] = the largest r[j][q] inv[i][j] over j, NaN ignored (NaN
 * when all are). The numpy path's values: a median of an even count is the mean of the middle two. */
static PyObject *event_best(PyObject *self, PyObject *args)
{
    Py_buffer br = {0}, bm = {0}, bi = {0}, bb = {0};
    Py_ssize_t ns, rstride, col0, ncol, bc, nmed, row0, kb;
    double factor, floor_;
    if (!PyArg_ParseTuple(args, "y*nnnnny*nnnddw*w*", &br, &ns, &rstride, &col0, &ncol, &bc, &bm, &nmed, &row0, &kb,
                          &factor, &floor_, &bi, &bb))
        return NULL;
    PyObject *ret = NULL;
    Py_ssize_t nb = bc > 0 ? ncol / bc : 0;
    if (ns < 1 || ns > 16 || bc < 1 || ncol < 0 || ncol % bc != 0 || kb < 0 || kb > 32 || col0 < 0 ||
        rstride < 0 || col0 > rstride - ncol) {
        PyErr_SetString(PyExc_ValueError, "event_best: 1 <= ns <= 16, bc >= 1 dividing ncol, 0 <= kb <= 32, "
                                          "0 <= col0 <= rstride - ncol");
        goto done;
    }
    if (ra_check_len(&br, ra_size_mul(ns, rstride), 8, "event_best: r") ||
        ra_check_len(&bm, ra_size_mul(nmed, ns), 8, "event_best: med") ||
        ra_check_len(&bi, ra_size_mul(nb, ns), 8, "event_best: inv") || ra_check_len(&bb, ncol, 8, "event_best: best"))
        goto done;
    const double *r = (const double *)br.buf, *med = (const double *)bm.buf;
    double *inv = (double *)bi.buf, *best = (double *)bb.buf;
    Py_BEGIN_ALLOW_THREADS
    double win[65];
    for (Py_ssize_t i = 0; i < nb; i++) {
        for (Py_ssize_t j = 0; j < ns; j++) {
            int n = 0;
            for (Py_ssize_t m = row0 + i - kb; m <= row0 + i + kb; m++) {
                if (m < 0 || m >= nmed)
                    continue;
                double x = med[m * ns + j];
                if (x == x) { /* insertion sort of the finite values */
                    int k = n++;
                    while (k > 0 && win[k - 1] > x) {
                        win[k] = win[k - 1];
                        k--;
                    }
                    win[k] = x;
                }
            }
            double sc = n == 0 ? floor_ : factor * (n % 2 ? win[n / 2] : 0.5 * (win[n / 2 - 1] + win[n / 2]));
            inv[i * ns + j] = 1.0 / (sc >= floor_ ? sc : floor_);
        }
        /* np.fmax over the statistics: the scores are >= 0 or NaN, so a running maximum from -1 that a NaN
         * never wins (a compare and a select, which the compiler vectorises along q) is the same, with -1 left
         * where every statistic is NaN */
        double *bq = best + i * bc;
        for (Py_ssize_t q = 0; q < bc; q++)
            bq[q] = -1.0;
        for (Py_ssize_t j = 0; j < ns; j++) {
            const double *rj = r + j * rstride + col0 + i * bc;
            double w = inv[i * ns + j];
            for (Py_ssize_t q = 0; q < bc; q++) {
                double x = rj[q] * w;
                bq[q] = x > bq[q] ? x : bq[q];
            }
        }
        for (Py_ssize_t q = 0; q < bc; q++)
            if (bq[q] < 0.0)
                bq[q] = NAN;
    }
    Py_END_ALLOW_THREADS
    ret = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&br);
    PyBuffer_Release(&bm);
    PyBuffer_Release(&bi);
    PyBuffer_Release(&bb);
    return ret;
}

/* A raw profile point for the candidate kernel: NaN outside the buffer (before the trip, beyond its end). */
static inline double zat(const double *z, Py_ssize_t nz, Py_ssize_t i)
{
    return (i >= 0 && i < nz) ? z[i] : NAN;
}

/* event_shape(z, nz, origin, reach, geo, ngeo, stat, pulse, peak_half, fit_w, fit_extra, pad, rss_ratio,
 *             extent_level, edge, out)
 * estimator.events' measurement of one candidate on the local profile zl[i] = z[origin + i],
 * i = 0 .. 2 reach (NaN outside z), the candidate at i = reach:
 * out[0] 1 when measured, 0 when too little profile is held (fewer than 4 finite side points of
 *        the pulse statistic, or a NaN within +-peak_half);
 * out[1] the signed statistic `stat` at reach (estimator.events._stats' values: NaN when its windows
 *        hold a NaN);
 * out[2..4] (extreme, first, last) of the pulse (_measure_pulse: its extent down to extent_level x the
 *        extreme) in the deviation from the line fit through the side windows of pulse statistic `pulse`,
 *        smoothed by a 3-point mean (np.convolve "same"), the extreme sought over the centre window and
 *        gaps, its sign that of out[1];
 * out[5..7] 1, the step's index, its height when a line plus a step at some point of [first - pad,
 *        last + pad] fits zl over reach +- w better than rss_ratio x a line plus the pulse's box
 *        (w = min(max(fit_w, (last - first) / 2 + fit_extra), reach - 1)), else 0, 0, 0;
 * out[8..9] the pulse's edge balance and its stronger edge's index (estimator.events._edge_balance:
 *        the short differences of `edge` points rising at first and falling at last, the pulse's sign
 *        that of its extreme), or NaN, -1 when the pulse is shorter than two edges or zl there holds a NaN.
 * The step fit is _step_fit's least squares in closed form: the line basis [1, x] is orthogonal over
 * a centred x, so a column's projection off it needs only its sum and its x-weighted sum, and a step's
 * are suffix sums (O(w) for every step at once instead of a (steps x 2w) product). */
static PyObject *event_shape(PyObject *self, PyObject *args)
{
    Py_buffer bz = {0}, bg = {0}, bo = {0};
    Py_ssize_t nz, origin, reach, ngeo, stat, pulse, peak_half, fit_w, fit_extra, pad, edge;
    double rss_ratio, extent_level;
    if (!PyArg_ParseTuple(args, "y*nnny*nnnnnnnddnw*", &bz, &nz, &origin, &reach, &bg, &ngeo, &stat, &pulse,
                          &peak_half, &fit_w, &fit_extra, &pad, &rss_ratio, &extent_level, &edge, &bo))
        return NULL;
    PyObject *ret = NULL;
    double *zl = NULL, *cs = NULL, *sm = NULL;
    Py_ssize_t npulse = (ngeo - 2) / 3, n = 2 * reach + 1;
    if (ngeo < 5 || (ngeo - 2) % 3 != 0 || stat < 0 || stat > npulse || pulse < 0 || pulse >= npulse ||
        reach < 2 || reach > 1000000 || peak_half < 0 || peak_half > reach || fit_w < 1 || fit_extra < 0 ||
        pad < 0 || edge < 1) {
        PyErr_SetString(PyExc_ValueError, "event_shape: bad geometry (stat, pulse, reach, widths)");
        goto done;
    }
    if (ra_check_len(&bz, nz, 8, "event_shape: z") || ra_check_len(&bg, ngeo, 8, "event_shape: geo") ||
        ra_check_len(&bo, 10, 8, "event_shape: out"))
        goto done;
    const int64_t *geo = (const int64_t *)bg.buf;
    long long lo_off = 0, hi_off = 0, sa = 0, ss = 1, sg = 0;
    if (stat < npulse) {
        long long c = geo[3 * stat], g = geo[3 * stat + 1];
        sa = -(c / 2);
        ss = geo[3 * stat + 2];
        lo_off = sa - g - ss;
        hi_off = sa + c + g + ss;
    } else {
        sg = geo[ngeo - 2];
        ss = geo[ngeo - 1];
        lo_off = -sg - 2 * ss;
        hi_off = sg + 2 * ss;
    }
    long long pc = geo[3 * pulse], pg = geo[3 * pulse + 1], ps = geo[3 * pulse + 2], pa = -(pc / 2);
    if (pc < 1 || pg < 0 || ps < 1 || reach + lo_off < 0 || reach + hi_off > n || reach + pa - pg - ps < 0 ||
        reach + pa + pc + pg + ps > n) {
        PyErr_SetString(PyExc_ValueError, "event_shape: the windows reach beyond the profile");
        goto done;
    }
    zl = malloc(sizeof(double) * (size_t)n);
    cs = malloc(sizeof(double) * (size_t)(n + 1));
    sm = malloc(sizeof(double) * (size_t)n);
    if (zl == NULL || cs == NULL || sm == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    const double *z = (const double *)bz.buf;
    double *out = (double *)bo.buf;
    Py_BEGIN_ALLOW_THREADS
    for (int k = 0; k < 8; k++)
        out[k] = 0.0;
    out[8] = NAN;
    out[9] = -1.0;
    /* the signed statistic: the running sum with NaN as 0 (as _stats), NaN when its windows hold one */
    int nan_in_stat = 0;
    double acc = 0.0;
    cs[0] = 0.0;
    for (Py_ssize_t i = 0; i < n; i++) {
        double v = zat(z, nz, origin + i);
        zl[i] = v;
        if (!isfinite(v)) {
            if (i >= reach + lo_off && i < reach + hi_off)
                nan_in_stat = 1;
            v = 0.0;
        }
        acc = i == 0 ? v : acc + v;
        cs[i + 1] = acc;
    }
    double r = nan_in_stat ? NAN
               : stat < npulse ? pulse_stat(cs + reach, geo[3 * stat], geo[3 * stat + 1], geo[3 * stat + 2])
                               : step_stat(cs + reach, sg, ss);
    out[1] = r;
    /* the line through the finite side points of the pulse statistic */
    Py_ssize_t l0 = reach + pa - pg - ps, r0 = reach + pa + pc + pg;
    double sx = 0.0, sy = 0.0;
    int cnt = 0;
    for (Py_ssize_t k = 0; k < 2 * ps; k++) {
        Py_ssize_t i = k < ps ? l0 + k : r0 + (k - ps);
        if (isfinite(zl[i])) {
            sx += (double)i;
            sy += zl[i];
            cnt++;
        }
    }
    int held = cnt >= 4;
    for (Py_ssize_t i = reach - peak_half; held && i < reach + peak_half; i++)
        if (!isfinite(zl[i]))
            held = 0;
    if (held) {
        double xm = sx / cnt, ym = sy / cnt, sxy = 0.0, sxx = 0.0;
        for (Py_ssize_t k = 0; k < 2 * ps; k++) {
            Py_ssize_t i = k < ps ? l0 + k : r0 + (k - ps);
            if (isfinite(zl[i])) {
                double xd = (double)i - xm;
                sxy += xd * (zl[i] - ym);
                sxx += xd * xd;
            }
        }
        double slope = sxy / sxx, intercept = ym - slope * xm, third = 1.0 / 3.0;
        /* the deviation (NaN as 0), its 3-point mean with zeros beyond the ends */
        double prev = 0.0, cur = zl[0] - (slope * 0.0 + intercept);
        if (!isfinite(cur))
            cur = 0.0;
        for (Py_ssize_t i = 0; i < n; i++) {
            double next = 0.0;
            if (i + 1 < n) {
                next = zl[i + 1] - (slope * (double)(i + 1) + intercept);
                if (!isfinite(next))
                    next = 0.0;
            }
            sm[i] = prev * third + cur * third + next * third;
            prev = cur;
            cur = next;
        }
        Py_ssize_t s0 = reach + pa - pg, s1 = reach + pa + pc + pg, m = s0;
        for (Py_ssize_t i = s0 + 1; i < s1; i++)
            if (r < 0 ? sm[i] < sm[m] : sm[i] > sm[m])
                m = i;
        double peak = sm[m], level = extent_level * fabs(peak), sgn = peak >= 0 ? 1.0 : -1.0;
        Py_ssize_t lo = m, hi = m;
        while (lo > 0 && sgn * sm[lo - 1] >= level)
            lo--;
        while (hi < n - 1 && sgn * sm[hi + 1] >= level)
            hi++;
        out[0] = 1.0;
        out[2] = peak;
        out[3] = (double)lo;
        out[4] = (double)hi;
        /* the edges: D(p) = mean(zl[p, p + e)) - mean(zl[p - e, p)), rising (the pulse's sign) within e of lo,
         * falling within e of hi; the first largest of each */
        if (hi - lo >= 2 * edge && lo - 2 * edge >= 0 && hi + 2 * edge + 1 <= n) {
            int edge_finite = 1;
            for (Py_ssize_t i = lo - 2 * edge; i < hi + 2 * edge + 1; i++)
                if (!isfinite(zl[i]))
                    edge_finite = 0;
            if (edge_finite) {
                double es = peak > 0 ? 1.0 : -1.0, e = (double)edge, ea = -INFINITY, eb = -INFINITY;
                Py_ssize_t pa_ = -1, pb_ = -1;
                for (Py_ssize_t q = lo - edge; q <= lo + edge; q++) {
                    double v = es * ((cs[q + edge] - cs[q]) - (cs[q] - cs[q - edge])) / e;
                    if (v > ea) {
                        ea = v;
                        pa_ = q;
                    }
                }
                for (Py_ssize_t q = hi - edge; q <= hi + edge; q++) {
                    double v = -es * ((cs[q + edge] - cs[q]) - (cs[q] - cs[q - edge])) / e;
                    if (v > eb) {
                        eb = v;
                        pb_ = q;
                    }
                }
                if (ea < 0.0)
                    ea = 0.0;
                if (eb < 0.0)
                    eb = 0.0;
                double strong = ea >= eb ? ea : eb;
                if (strong > 0.0) {
                    out[8] = (ea >= eb ? eb : ea) / strong;
                    out[9] = (double)(ea >= eb ? pa_ : pb_);
                }
            }
        }
        /* the step fit over reach +- w */
        Py_ssize_t w = (hi - lo) / 2 + fit_extra;
        if (w < fit_w)
            w = fit_w;
        if (w > reach - 1)
            w = reach - 1;
        Py_ssize_t x0 = reach - w, nn = 2 * w + 1;
        int finite = 1;
        for (Py_ssize_t i = x0; i < x0 + nn; i++)
            if (!isfinite(zl[i]))
                finite = 0;
        Py_ssize_t a0 = lo - pad > x0 + 2 ? lo - pad : x0 + 2, a1 = hi + pad < x0 + nn - 3 ? hi + pad : x0 + nn - 3;
        if (finite && a1 >= a0) {
            /* y off the line: y - mean - beta xc with xc = (x - reach) / w (centred, so orthogonal to 1) */
            double ysum = 0.0, xcy = 0.0, xcc = 0.0;
            for (Py_ssize_t i = 0; i < nn; i++) {
                double xc = (double)(i - w) / (double)w;
                ysum += zl[x0 + i];
                xcy += xc * zl[x0 + i];
                xcc += xc * xc;
            }
            double ymean = ysum / (double)nn, beta = xcy / xcc, syy = 0.0;
            for (Py_ssize_t i = 0; i < nn; i++) {
                double xc = (double)(i - w) / (double)w;
                sm[i] = zl[x0 + i] - ymean - beta * xc; /* sm reused: y_off */
                syy += sm[i] * sm[i];
            }
            /* the box [lo, hi] */
            double b1 = 0.0, bx = 0.0, by = 0.0;
            for (Py_ssize_t i = 0; i < nn; i++) {
                if (x0 + i >= lo && x0 + i <= hi) {
                    b1 += 1.0;
                    bx += (double)(i - w) / (double)w;
                    by += sm[i];
                }
            }
            double bcc = b1 - b1 * b1 / (double)nn - bx * bx / xcc;
            if (bcc > 1e-12) {
                double rss_box = syy - (by / bcc) * by;
                /* every step at a in [a0, a1]: the suffix sums from a */
                double t1 = 0.0, tx = 0.0, ty = 0.0, best = INFINITY, best_h = 0.0;
                Py_ssize_t best_at = -1;
                for (Py_ssize_t i = nn - 1; i >= a0 - x0; i--) {
                    t1 += 1.0;
                    tx += (double)(i - w) / (double)w;
                    ty += sm[i];
                    if (i > a1 - x0)
                        continue;
                    double cc = t1 - t1 * t1 / (double)nn - tx * tx / xcc;
                    double h = cc > 1e-12 ? ty / cc : 0.0, rss = syy - h * ty;
                    if (rss <= best) { /* walking down: "<=" keeps the first (lowest) index of a tie */
                        best = rss;
                        best_h = h;
                        best_at = x0 + i;
                    }
                }
                if (best_at >= 0 && best < rss_ratio * rss_box) {
                    out[5] = 1.0;
                    out[6] = (double)best_at;
                    out[7] = best_h;
                }
            }
        }
    }
    Py_END_ALLOW_THREADS
    ret = Py_NewRef(Py_None);
done:
    free(zl);
    free(cs);
    free(sm);
    PyBuffer_Release(&bz);
    PyBuffer_Release(&bg);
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
    {"event_stats", event_stats, METH_VARARGS, "event_stats(z, nz, first, count, step, geo, ngeo, cs, out)"},
    {"event_best", event_best, METH_VARARGS,
     "event_best(r, ns, rstride, col0, ncol, bc, med, nmed, row0, kb, factor, floor, inv, best)"},
    {"event_shape", event_shape, METH_VARARGS,
     "event_shape(z, nz, origin, reach, geo, ngeo, stat, pulse, peak_half, fit_w, fit_extra, pad, rss_ratio, "
     "extent_level, out)"},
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
