/* estimator._c_filters: RoadAhead's compiled filters kernels (see common.h for the conventions).
 *
 * - cascade8, pair8: second-order sections in direct form II transposed, scipy.signal's _sosfilt
 *   arithmetic in its order (estimator.chain._cascade8, _pair8).
 * - damper_force: the damper map's bilinear, clamped lookup (estimator.vehicle._force_compiled).
 * - modal_chunk, modal_rs: the Golden Car's modal recursions, scipy.signal.lfilter's arithmetic
 *   (estimator.iri._modal_chunk, _modal_rs).
 *
 * Complex arrays (complex128) come in as interleaved (real, imaginary) doubles.
 */
#include "common.h"

#if defined(__GNUC__)
#define RA_INLINE static inline __attribute__((always_inline))
#define RA_NOINLINE static __attribute__((noinline))
#else
#define RA_INLINE static inline
#define RA_NOINLINE static
#endif

/* --------------------------------------------------------------------------- sections
 *
 * One section as scipy's _sosfilt runs it (a0 = 1): y = b0 x + z0; z0 = b1 x - a1 y + z1;
 * z1 = b2 x - a2 y, with the coefficients [b0, b1, b2, a0, a1, a2] at c. unit: b0 == 1, so b0 x
 * is x exactly and the multiply is skipped.
 */
#define RA_DF2T_T(T, y, x, c, z0, z1, unit)                              \
    do {                                                                  \
        const T x_ = (x);                                                 \
        T y_;                                                             \
        if (unit)                                                         \
            y_ = x_ + (z0);                                               \
        else                                                              \
            y_ = (c)[0] * x_ + (z0);                                      \
        (z0) = (c)[1] * x_ - (c)[4] * y_ + (z1);                          \
        (z1) = (c)[2] * x_ - (c)[5] * y_;                                 \
        (y) = y_;                                                         \
    } while (0)
#define RA_DF2T(y, x, c, z0, z1, unit) RA_DF2T_T(double, y, x, c, z0, z1, unit)

/* The delays of up to 8 sections as locals p00, p01, ..., p70, p71 (kept out of memory, so that
 * the compiler can hold them in registers); unused ones are 0. */
#define RA_STATE_IN(p, z, ns)                                                              \
    double p##00 = (z)[0], p##01 = (z)[1];                                                 \
    double p##10 = (ns) > 1 ? (z)[2] : 0.0, p##11 = (ns) > 1 ? (z)[3] : 0.0;               \
    double p##20 = (ns) > 2 ? (z)[4] : 0.0, p##21 = (ns) > 2 ? (z)[5] : 0.0;               \
    double p##30 = (ns) > 3 ? (z)[6] : 0.0, p##31 = (ns) > 3 ? (z)[7] : 0.0;               \
    double p##40 = (ns) > 4 ? (z)[8] : 0.0, p##41 = (ns) > 4 ? (z)[9] : 0.0;               \
    double p##50 = (ns) > 5 ? (z)[10] : 0.0, p##51 = (ns) > 5 ? (z)[11] : 0.0;             \
    double p##60 = (ns) > 6 ? (z)[12] : 0.0, p##61 = (ns) > 6 ? (z)[13] : 0.0;             \
    double p##70 = (ns) > 7 ? (z)[14] : 0.0, p##71 = (ns) > 7 ? (z)[15] : 0.0

#define RA_STATE_OUT(p, z, ns)                        \
    do {                                              \
        (z)[0] = p##00;                               \
        (z)[1] = p##01;                               \
        if ((ns) > 1) { (z)[2] = p##10; (z)[3] = p##11; }   \
        if ((ns) > 2) { (z)[4] = p##20; (z)[5] = p##21; }   \
        if ((ns) > 3) { (z)[6] = p##30; (z)[7] = p##31; }   \
        if ((ns) > 4) { (z)[8] = p##40; (z)[9] = p##41; }   \
        if ((ns) > 5) { (z)[10] = p##50; (z)[11] = p##51; } \
        if ((ns) > 6) { (z)[12] = p##60; (z)[13] = p##61; } \
        if ((ns) > 7) { (z)[14] = p##70; (z)[15] = p##71; } \
    } while (0)

/* y = the cascade of ns sections (coefficients at c, delays p..) applied to x; sections 1.. unit. */
#define RA_CASCADE(y, x, c, ns, unit, p)                                   \
    do {                                                                   \
        RA_DF2T(y, x, (c), p##00, p##01, 0);                               \
        if ((ns) > 1) RA_DF2T(y, y, (c) + 6, p##10, p##11, unit);          \
        if ((ns) > 2) RA_DF2T(y, y, (c) + 12, p##20, p##21, unit);         \
        if ((ns) > 3) RA_DF2T(y, y, (c) + 18, p##30, p##31, unit);         \
        if ((ns) > 4) RA_DF2T(y, y, (c) + 24, p##40, p##41, unit);         \
        if ((ns) > 5) RA_DF2T(y, y, (c) + 30, p##50, p##51, unit);         \
        if ((ns) > 6) RA_DF2T(y, y, (c) + 36, p##60, p##61, unit);         \
        if ((ns) > 7) RA_DF2T(y, y, (c) + 42, p##70, p##71, unit);         \
    } while (0)

/* out = sosfilt(sos, x, zi) (or out += ...), zi updated. Inlined with constant ns, accumulate and
 * unit by the dispatch below, so each count gets its own loop without the section tests. The
 * coefficients are copied to a local array: the compiler then knows the stores to out leave them
 * alone and need not reload them every sample. x and out may be the same array. */
RA_INLINE void cascade_run(const double *x, const double *sos, double *zi, double *out, Py_ssize_t n,
                           const int ns, const int accumulate, const int unit)
{
    double c[48];
    for (int k = 0; k < 6 * ns; k++)
        c[k] = sos[k];
    RA_STATE_IN(s, zi, ns);
    for (Py_ssize_t i = 0; i < n; i++) {
        double y;
        RA_CASCADE(y, x[i], c, ns, unit, s);
        if (accumulate)
            out[i] = out[i] + y;
        else
            out[i] = y;
    }
    RA_STATE_OUT(s, zi, ns);
}

#define RA_CASCADE_CASE(N)                                                  \
    case N:                                                                 \
        if (unit) {                                                         \
            if (accumulate) cascade_run(x, sos, zi, out, n, N, 1, 1);       \
            else cascade_run(x, sos, zi, out, n, N, 0, 1);                  \
        } else {                                                            \
            if (accumulate) cascade_run(x, sos, zi, out, n, N, 1, 0);       \
            else cascade_run(x, sos, zi, out, n, N, 0, 0);                  \
        }                                                                   \
        break;

static void cascade_dispatch(const double *x, const double *sos, double *zi, double *out, Py_ssize_t n,
                             int ns, int accumulate, int unit)
{
    switch (ns) {
        RA_CASCADE_CASE(1)
        RA_CASCADE_CASE(2)
        RA_CASCADE_CASE(3)
        RA_CASCADE_CASE(4)
        RA_CASCADE_CASE(5)
        RA_CASCADE_CASE(6)
        RA_CASCADE_CASE(7)
        RA_CASCADE_CASE(8)
    }
}

/* Two paths in one loop: r = ya + yb, or (out + ya) + yb with accumulate; with lowpass r goes
 * through the output sections so (no of them, 1 or 2) before it is stored. */
RA_INLINE void pair_run(const double *xa, const double *sa, double *za, const int na, const int ua,
                        const double *xb, const double *sb, double *zb, const int nb, const int ub,
                        double *out, Py_ssize_t n, const int accumulate,
                        const double *so, double *zo, const int no, const int uo, const int lowpass)
{
    double ca[48], cb[48], co[12];
    for (int k = 0; k < 6 * na; k++)
        ca[k] = sa[k];
    for (int k = 0; k < 6 * nb; k++)
        cb[k] = sb[k];
    for (int k = 0; k < 6 * no; k++)
        co[k] = so[k];
    RA_STATE_IN(a, za, na);
    RA_STATE_IN(b, zb, nb);
    double o00 = zo[0], o01 = zo[1];
    double o10 = no > 1 ? zo[2] : 0.0, o11 = no > 1 ? zo[3] : 0.0;
    for (Py_ssize_t i = 0; i < n; i++) {
        double ya, yb, r;
        RA_CASCADE(ya, xa[i], ca, na, ua, a);
        RA_CASCADE(yb, xb[i], cb, nb, ub, b);
        r = accumulate ? (out[i] + ya) + yb : ya + yb;
        if (lowpass) {
            RA_DF2T(r, r, co, o00, o01, 0);
            if (no > 1)
                RA_DF2T(r, r, co + 6, o10, o11, uo);
        }
        out[i] = r;
    }
    RA_STATE_OUT(a, za, na);
    RA_STATE_OUT(b, zb, nb);
    if (lowpass) {
        zo[0] = o00;
        zo[1] = o01;
        if (no > 1) {
            zo[2] = o10;
            zo[3] = o11;
        }
    }
}

/* Two doubles, one lane per path: the ops of vector types are those of each lane (IEEE, no
 * contraction), so a lane's numbers are the scalar loop's bit for bit, in half the instructions
 * (SSE2 on x86-64, NEON on arm64). Only NaN can differ: when both operands of ya + yb are NaN
 * (an infinite input makes one negative), the sign kept depends on the operand order the compiler
 * chose, as between numba's loop and scipy's. -DRA_NO_VECTOR builds the scalar loops. */
#if defined(__GNUC__) && !defined(RA_NO_VECTOR)
typedef double ra_v2 __attribute__((vector_size(16)));

#define RA_V_IN(k)                                                                         \
    ra_v2 v##k##0 = {0.0, 0.0}, v##k##1 = {0.0, 0.0};                                      \
    if (K > k) {                                                                           \
        v##k##0 = (ra_v2){za[2 * k], zb[2 * k]};                                           \
        v##k##1 = (ra_v2){za[2 * k + 1], zb[2 * k + 1]};                                   \
    }
#define RA_V_OUT(k)                                                                        \
    if (K > k) {                                                                           \
        za[2 * k] = v##k##0[0]; zb[2 * k] = v##k##0[1];                                    \
        za[2 * k + 1] = v##k##1[0]; zb[2 * k + 1] = v##k##1[1];                            \
    }
/* Sections K.. of one path (scalar), after the K it shares with the other. */
#define RA_TAIL(y, c, ns, unit, p)                                                         \
    do {                                                                                   \
        if (K <= 1 && (ns) > 1) RA_DF2T(y, y, (c) + 6, p##10, p##11, unit);                \
        if (K <= 2 && (ns) > 2) RA_DF2T(y, y, (c) + 12, p##20, p##21, unit);               \
        if (K <= 3 && (ns) > 3) RA_DF2T(y, y, (c) + 18, p##30, p##31, unit);               \
        if (K <= 4 && (ns) > 4) RA_DF2T(y, y, (c) + 24, p##40, p##41, unit);               \
        if (K <= 5 && (ns) > 5) RA_DF2T(y, y, (c) + 30, p##50, p##51, unit);               \
        if (K <= 6 && (ns) > 6) RA_DF2T(y, y, (c) + 36, p##60, p##61, unit);               \
        if (K <= 7 && (ns) > 7) RA_DF2T(y, y, (c) + 42, p##70, p##71, unit);               \
    } while (0)

/* pair_run with every later section unit in both paths: their first min(na, nb) sections side by
 * side in the two lanes, the longer path's rest alone. */
RA_INLINE void pair_run_v(const double *xa, const double *sa, double *za, const int na,
                          const double *xb, const double *sb, double *zb, const int nb,
                          double *out, Py_ssize_t n, const int accumulate,
                          const double *so, double *zo, const int no, const int uo, const int lowpass)
{
    const int K = na < nb ? na : nb;
    ra_v2 cv[8][6];
    double ca[48], cb[48], co[12];
    for (int k = 0; k < K; k++)
        for (int m = 0; m < 6; m++)
            cv[k][m] = (ra_v2){sa[6 * k + m], sb[6 * k + m]};
    for (int k = 0; k < 6 * na; k++)
        ca[k] = sa[k];
    for (int k = 0; k < 6 * nb; k++)
        cb[k] = sb[k];
    for (int k = 0; k < 6 * no; k++)
        co[k] = so[k];
    RA_STATE_IN(a, za, na);
    RA_STATE_IN(b, zb, nb);
    RA_V_IN(0) RA_V_IN(1) RA_V_IN(2) RA_V_IN(3) RA_V_IN(4) RA_V_IN(5) RA_V_IN(6) RA_V_IN(7)
    double o00 = zo[0], o01 = zo[1];
    double o10 = no > 1 ? zo[2] : 0.0, o11 = no > 1 ? zo[3] : 0.0;
    for (Py_ssize_t i = 0; i < n; i++) {
        ra_v2 y = {xa[i], xb[i]};
        RA_DF2T_T(ra_v2, y, y, cv[0], v00, v01, 0);
        if (K > 1) RA_DF2T_T(ra_v2, y, y, cv[1], v10, v11, 1);
        if (K > 2) RA_DF2T_T(ra_v2, y, y, cv[2], v20, v21, 1);
        if (K > 3) RA_DF2T_T(ra_v2, y, y, cv[3], v30, v31, 1);
        if (K > 4) RA_DF2T_T(ra_v2, y, y, cv[4], v40, v41, 1);
        if (K > 5) RA_DF2T_T(ra_v2, y, y, cv[5], v50, v51, 1);
        if (K > 6) RA_DF2T_T(ra_v2, y, y, cv[6], v60, v61, 1);
        if (K > 7) RA_DF2T_T(ra_v2, y, y, cv[7], v70, v71, 1);
        double ya = y[0], yb = y[1], r;
        RA_TAIL(ya, ca, na, 1, a);
        RA_TAIL(yb, cb, nb, 1, b);
        r = accumulate ? (out[i] + ya) + yb : ya + yb;
        if (lowpass) {
            RA_DF2T(r, r, co, o00, o01, 0);
            if (no > 1)
                RA_DF2T(r, r, co + 6, o10, o11, uo);
        }
        out[i] = r;
    }
    RA_STATE_OUT(a, za, na); /* the tails' delays; the shared sections' are written next */
    RA_STATE_OUT(b, zb, nb);
    RA_V_OUT(0) RA_V_OUT(1) RA_V_OUT(2) RA_V_OUT(3) RA_V_OUT(4) RA_V_OUT(5) RA_V_OUT(6) RA_V_OUT(7)
    if (lowpass) {
        zo[0] = o00;
        zo[1] = o01;
        if (no > 1) {
            zo[2] = o10;
            zo[3] = o11;
        }
    }
}
#define RA_PAIR_SPECIAL pair_run_v
#define RA_PAIR_ARGS(NA, NB, ACC, NO, LP) xa, sa, za, NA, xb, sb, zb, NB, out, n, ACC, so, zo, NO, 1, LP
#else
#define RA_PAIR_SPECIAL pair_run
#define RA_PAIR_ARGS(NA, NB, ACC, NO, LP) xa, sa, za, NA, 1, xb, sb, zb, NB, 1, out, n, ACC, so, zo, NO, 1, LP
#endif

/* Any counts and flags, tested per sample (the same arithmetic; rare combinations only). */
RA_NOINLINE void pair_generic(const double *xa, const double *sa, double *za, int na, int ua,
                              const double *xb, const double *sb, double *zb, int nb, int ub,
                              double *out, Py_ssize_t n, int accumulate,
                              const double *so, double *zo, int no, int uo, int lowpass)
{
    pair_run(xa, sa, za, na, ua, xb, sb, zb, nb, ub, out, n, accumulate, so, zo, no, uo, lowpass);
}

/* The chain's two calls (RoadChain.road), every later section unit (zpk2sos's sections), by count:
 * the first (out = ya + yb) and the second (out += ..., then the 2-section output low-pass). */
#define RA_PAIR_NB(NA, NB)                                                                          \
    case NB:                                                                                        \
        if (first)                                                                                  \
            RA_PAIR_SPECIAL(RA_PAIR_ARGS(NA, NB, 0, no, 0));                                        \
        else                                                                                        \
            RA_PAIR_SPECIAL(RA_PAIR_ARGS(NA, NB, 1, 2, 1));                                         \
        return 1;

#define RA_PAIR_NA(NA)                                                                              \
    case NA:                                                                                        \
        switch (nb) {                                                                               \
            RA_PAIR_NB(NA, 1) RA_PAIR_NB(NA, 2) RA_PAIR_NB(NA, 3) RA_PAIR_NB(NA, 4)                 \
            RA_PAIR_NB(NA, 5) RA_PAIR_NB(NA, 6) RA_PAIR_NB(NA, 7) RA_PAIR_NB(NA, 8)                 \
        }                                                                                           \
        return 0;

static int pair_special(const double *xa, const double *sa, double *za, int na,
                        const double *xb, const double *sb, double *zb, int nb,
                        double *out, Py_ssize_t n, int first, const double *so, double *zo, int no)
{
    switch (na) {
        RA_PAIR_NA(1) RA_PAIR_NA(2) RA_PAIR_NA(3) RA_PAIR_NA(4)
        RA_PAIR_NA(5) RA_PAIR_NA(6) RA_PAIR_NA(7) RA_PAIR_NA(8)
    }
    return 0;
}

static int check_sections(Py_ssize_t ns, Py_ssize_t max, const char *name)
{
    if (ns < 1 || ns > max) {
        PyErr_Format(PyExc_ValueError, "%s: 1 to %zd sections expected, %zd were given", name, max, ns);
        return -1;
    }
    return 0;
}

PyDoc_STRVAR(cascade8_doc,
"cascade8(x, sos, zi, out, n, ns, accumulate, unit)\n--\n\n"
"out[:n] = sosfilt(sos, x[:n], zi) (or out[:n] += ... with accumulate) for ns <= 8 sections, zi\n"
"(ns x 2) updated in place; unit: sections 1.. have b0 == 1. float64, C-contiguous.");

static PyObject *cascade8(PyObject *self, PyObject *args)
{
    Py_buffer x, sos, zi, out;
    Py_ssize_t n, ns;
    int accumulate, unit;
    PyObject *res = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*w*w*nnpp", &x, &sos, &zi, &out, &n, &ns, &accumulate, &unit))
        return NULL;
    if (check_sections(ns, 8, "sos") < 0 || ra_check_len(&x, n, 8, "x") < 0 || ra_check_len(&sos, 6 * ns, 8, "sos") < 0
        || ra_check_len(&zi, 2 * ns, 8, "zi") < 0 || ra_check_len(&out, n, 8, "out") < 0)
        goto done;
    Py_BEGIN_ALLOW_THREADS
    cascade_dispatch((const double *)x.buf, (const double *)sos.buf, (double *)zi.buf, (double *)out.buf, n,
                     (int)ns, accumulate, unit);
    Py_END_ALLOW_THREADS
    res = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&x);
    PyBuffer_Release(&sos);
    PyBuffer_Release(&zi);
    PyBuffer_Release(&out);
    return res;
}

PyDoc_STRVAR(pair8_doc,
"pair8(xa, sa, za, ua, xb, sb, zb, ub, out, accumulate, so, zo, uo, lowpass, n, na, nb, no)\n--\n\n"
"Two paths of at most 8 sections (na, nb) in one loop over n samples: out = ya + yb, or\n"
"(out + ya) + yb with accumulate; then, with lowpass, through so (no <= 2 sections). za, zb\n"
"and (with lowpass) zo updated in place. float64, C-contiguous.");

static PyObject *pair8(PyObject *self, PyObject *args)
{
    Py_buffer xa, sa, za, xb, sb, zb, out, so, zo;
    Py_ssize_t n, na, nb, no;
    int ua, ub, accumulate, uo, lowpass;
    PyObject *res = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*w*py*y*w*pw*py*w*ppnnnn", &xa, &sa, &za, &ua, &xb, &sb, &zb, &ub, &out,
                          &accumulate, &so, &zo, &uo, &lowpass, &n, &na, &nb, &no))
        return NULL;
    if (check_sections(na, 8, "sa") < 0 || check_sections(nb, 8, "sb") < 0 || check_sections(no, 2, "so") < 0
        || ra_check_len(&xa, n, 8, "xa") < 0 || ra_check_len(&sa, 6 * na, 8, "sa") < 0
        || ra_check_len(&za, 2 * na, 8, "za") < 0 || ra_check_len(&xb, n, 8, "xb") < 0
        || ra_check_len(&sb, 6 * nb, 8, "sb") < 0 || ra_check_len(&zb, 2 * nb, 8, "zb") < 0
        || ra_check_len(&out, n, 8, "out") < 0 || ra_check_len(&so, 6 * no, 8, "so") < 0
        || ra_check_len(&zo, 2 * no, 8, "zo") < 0)
        goto done;
    Py_BEGIN_ALLOW_THREADS
    const double *pxa = xa.buf, *psa = sa.buf, *pxb = xb.buf, *psb = sb.buf, *pso = so.buf;
    double *pza = za.buf, *pzb = zb.buf, *pout = out.buf, *pzo = zo.buf;
    int done_ = 0;
    if (ua && ub) {
        if (!accumulate && !lowpass)
            done_ = pair_special(pxa, psa, pza, (int)na, pxb, psb, pzb, (int)nb, pout, n, 1, pso, pzo, (int)no);
        else if (accumulate && lowpass && no == 2 && uo)
            done_ = pair_special(pxa, psa, pza, (int)na, pxb, psb, pzb, (int)nb, pout, n, 0, pso, pzo, 2);
    }
    if (!done_)
        pair_generic(pxa, psa, pza, (int)na, ua, pxb, psb, pzb, (int)nb, ub, pout, n, accumulate, pso, pzo,
                     (int)no, uo, lowpass);
    Py_END_ALLOW_THREADS
    res = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&xa);
    PyBuffer_Release(&sa);
    PyBuffer_Release(&za);
    PyBuffer_Release(&xb);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&zb);
    PyBuffer_Release(&out);
    PyBuffer_Release(&so);
    PyBuffer_Release(&zo);
    return res;
}

/* --------------------------------------------------------------------------- damper map */

/* Python's max(a, b) and min(a, b) (numba's too): the first argument unless the second compares
 * greater (less), so a NaN first argument is kept and a NaN second one is not. */
static inline double py_max(double a, double b) { return b > a ? b : a; }
static inline double py_min(double a, double b) { return b < a ? b : a; }
static inline Py_ssize_t idx_max(Py_ssize_t a, Py_ssize_t b) { return b > a ? b : a; }
static inline Py_ssize_t idx_min(Py_ssize_t a, Py_ssize_t b) { return b < a ? b : a; }

/* DamperMap._force_n_numpy per element, the same operations in the same order
 * (estimator.vehicle._force_compiled documents the steps). */
static void damper_force_run(const double *v, const double *c, const double *vg, const double *cg,
                             const double *table, const double *slopes, double scale, int uniform, double *out,
                             Py_ssize_t n, Py_ssize_t ni, Py_ssize_t nj)
{
    const double v0 = vg[0], v_end = vg[nj - 1];
    const double c0 = cg[0], c_end = cg[ni - 1];
    for (Py_ssize_t i = 0; i < n; i++) {
        const double x = v[i], cn = c[i];
        const double cc = py_min(py_max(cn, c0), c_end);
        Py_ssize_t k = 0;
        for (Py_ssize_t m = 1; m < ni - 1; m++)
            k += cg[m] <= cc;
        double xx = py_min(py_max(x, v0), v_end);
        if (x != x)
            xx = v0; /* NaN: any in-range index; the result is NaN below */
        Py_ssize_t j = idx_min(idx_max((Py_ssize_t)((xx - v0) * scale), 0), nj - 2);
        if (uniform) {
            j -= vg[j] > xx;
            j += vg[j + 1] <= xx;
            j = idx_min(idx_max(j, 0), nj - 2);
        } else {
            while (j > 0 && vg[j] > xx)
                j--;
            while (j < nj - 2 && vg[j + 1] <= xx)
                j++;
        }
        const double dv = xx - vg[j];
        const double t = (cc - cg[k]) / (cg[k + 1] - cg[k]);
        double lo = slopes[k * (nj - 1) + j] * dv + table[k * nj + j];
        double hi = slopes[(k + 1) * (nj - 1) + j] * dv + table[(k + 1) * nj + j];
        if (xx >= v_end) {
            lo = table[k * nj + nj - 1];
            hi = table[(k + 1) * nj + nj - 1];
        }
        double f = lo + t * (hi - lo);
        if ((x != x) | (cn != cn))
            f = NAN;
        out[i] = f;
    }
}

PyDoc_STRVAR(damper_force_doc,
"damper_force(v, c, vg, cg, table, slopes, scale, uniform, out, n, ni, nj)\n--\n\n"
"out[:n] = the damper map's force at velocities v and currents c: velocity grid vg (nj >= 2),\n"
"current grid cg (ni >= 2), forces table (ni x nj), np.interp's slopes (ni x nj-1), the bracket\n"
"seed's scale and whether the velocity grid is uniform. float64, C-contiguous.");

static PyObject *damper_force(PyObject *self, PyObject *args)
{
    Py_buffer v, c, vg, cg, table, slopes, out;
    double scale;
    int uniform;
    Py_ssize_t n, ni, nj;
    PyObject *res = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*dpw*nnn", &v, &c, &vg, &cg, &table, &slopes, &scale, &uniform, &out,
                          &n, &ni, &nj))
        return NULL;
    if (ni < 2 || nj < 2 || ni > PY_SSIZE_T_MAX / 8 / nj) {
        PyErr_Format(PyExc_ValueError, "a damper map needs at least 2 currents and 2 velocities, %zd and %zd were given",
                     ni, nj);
        goto done;
    }
    if (ra_check_len(&v, n, 8, "v") < 0 || ra_check_len(&c, n, 8, "c") < 0 || ra_check_len(&vg, nj, 8, "vg") < 0
        || ra_check_len(&cg, ni, 8, "cg") < 0 || ra_check_len(&table, ni * nj, 8, "table") < 0
        || ra_check_len(&slopes, ni * (nj - 1), 8, "slopes") < 0 || ra_check_len(&out, n, 8, "out") < 0)
        goto done;
    Py_BEGIN_ALLOW_THREADS
    damper_force_run(v.buf, c.buf, vg.buf, cg.buf, table.buf, slopes.buf, scale, uniform, out.buf, n, ni, nj);
    Py_END_ALLOW_THREADS
    res = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&v);
    PyBuffer_Release(&c);
    PyBuffer_Release(&vg);
    PyBuffer_Release(&cg);
    PyBuffer_Release(&table);
    PyBuffer_Release(&slopes);
    PyBuffer_Release(&out);
    return res;
}

/* --------------------------------------------------------------------------- IRI modal recursions
 *
 * Per mode m[i] = lam m[i-1] + g u[i] from m[-1] = s, as scipy.signal.lfilter([g], [1, -lam], u,
 * zi=[lam s]) computes it on a real u: z = lam s, then per sample y = z + g u, z = lam y, written
 * out per component in lfilter's order.
 */

static void modal_chunk_run(const double *u, const double *lam, const double *g, const double *w, double *state,
                            double *out, Py_ssize_t n, Py_ssize_t nm)
{
    for (Py_ssize_t j = 0; j < nm; j++) {
        const double lr = lam[2 * j], li = lam[2 * j + 1], gr = g[2 * j], gi = g[2 * j + 1];
        const double wr = w[2 * j], wi = w[2 * j + 1];
        const double sr = state[2 * j], si = state[2 * j + 1];
        double zr = lr * sr - li * si, zi = lr * si + li * sr;
        double yr = sr, yi = si;
        for (Py_ssize_t i = 0; i < n; i++) {
            const double x = u[i];
            yr = zr + gr * x;
            yi = zi + gi * x;
            zr = lr * yr - li * yi;
            zi = li * yr + lr * yi;
            out[i] += 2.0 * (wr * yr - wi * yi);
        }
        state[2 * j] = yr;
        state[2 * j + 1] = yi;
    }
}

PyDoc_STRVAR(modal_chunk_doc,
"modal_chunk(u, lam, g, w, state, out, n, nm)\n--\n\n"
"out[:n] += 2 Re(w_j m_j) over nm modes, m_j[i] = lam_j m_j[i-1] + g_j u[i] from m_j[-1] = state[j];\n"
"state updated to each mode's last m_j. u, out float64; lam, g, w, state complex128.");

static PyObject *modal_chunk(PyObject *self, PyObject *args)
{
    Py_buffer u, lam, g, w, state, out;
    Py_ssize_t n, nm;
    PyObject *res = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*y*y*w*w*nn", &u, &lam, &g, &w, &state, &out, &n, &nm))
        return NULL;
    if (ra_check_len(&u, n, 8, "u") < 0 || ra_check_len(&lam, nm, 16, "lam") < 0 || ra_check_len(&g, nm, 16, "g") < 0
        || ra_check_len(&w, nm, 16, "w") < 0 || ra_check_len(&state, nm, 16, "state") < 0
        || ra_check_len(&out, n, 8, "out") < 0)
        goto done;
    Py_BEGIN_ALLOW_THREADS
    modal_chunk_run(u.buf, lam.buf, g.buf, w.buf, state.buf, out.buf, n, nm);
    Py_END_ALLOW_THREADS
    res = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&u);
    PyBuffer_Release(&lam);
    PyBuffer_Release(&g);
    PyBuffer_Release(&w);
    PyBuffer_Release(&state);
    PyBuffer_Release(&out);
    return res;
}

/* RS of each of nr rows of ns steps (u, rs: nr x ns; state: nr x nm). Two modes (the Golden Car):
 * two rows and both modes in one loop, four independent recursions, the output summed over the
 * modes as (0 + 2 Re(w0 y0)) + 2 Re(w1 y1); other mode counts row by row, mode by mode. */
static void modal_rs_run(const double *u, const double *lam, const double *g, const double *w, const double *state,
                         double *rs, Py_ssize_t nr, Py_ssize_t ns, Py_ssize_t nm)
{
    if (nm != 2) {
        for (Py_ssize_t r = 0; r < nr; r++) {
            const double *ur = u + r * ns;
            double *rr = rs + r * ns;
            for (Py_ssize_t i = 0; i < ns; i++)
                rr[i] = 0.0;
            for (Py_ssize_t j = 0; j < nm; j++) {
                const double lr = lam[2 * j], li = lam[2 * j + 1], gr = g[2 * j], gi = g[2 * j + 1];
                const double wr = w[2 * j], wi = w[2 * j + 1];
                const double sr = state[2 * (r * nm + j)], si = state[2 * (r * nm + j) + 1];
                double zr = lr * sr - li * si, zi = lr * si + li * sr;
                for (Py_ssize_t i = 0; i < ns; i++) {
                    const double x = ur[i];
                    const double yr = zr + gr * x;
                    const double yi = zi + gi * x;
                    zr = lr * yr - li * yi;
                    zi = li * yr + lr * yi;
                    rr[i] += 2.0 * (wr * yr - wi * yi);
                }
            }
            for (Py_ssize_t i = 0; i < ns; i++)
                rr[i] = fabs(rr[i]);
        }
        return;
    }
    const double ar = lam[0], ai = lam[1], br = lam[2], bi = lam[3];
    const double gar = g[0], gai = g[1], gbr = g[2], gbi = g[3];
    const double war = w[0], wai = w[1], wbr = w[2], wbi = w[3];
    for (Py_ssize_t r0 = 0; r0 < nr; r0 += 2) {
        const Py_ssize_t r1 = r0 + 1 < nr - 1 ? r0 + 1 : nr - 1; /* an odd last row runs twice (same result) */
        const double *s = state + 4 * r0, *t = state + 4 * r1; /* row's [mode 0 re, im, mode 1 re, im] */
        double p_r = ar * s[0] - ai * s[1], p_i = ar * s[1] + ai * s[0]; /* row r0, mode 0 */
        double q_r = br * s[2] - bi * s[3], q_i = br * s[3] + bi * s[2]; /* row r0, mode 1 */
        double m_r = ar * t[0] - ai * t[1], m_i = ar * t[1] + ai * t[0]; /* row r1, mode 0 */
        double n_r = br * t[2] - bi * t[3], n_i = br * t[3] + bi * t[2]; /* row r1, mode 1 */
        const double *u0 = u + r0 * ns, *u1 = u + r1 * ns;
        double *rs0 = rs + r0 * ns, *rs1 = rs + r1 * ns;
        for (Py_ssize_t i = 0; i < ns; i++) {
            double x = u0[i], yr, yi, out0, out1;
            yr = p_r + gar * x;
            yi = p_i + gai * x;
            p_r = ar * yr - ai * yi;
            p_i = ai * yr + ar * yi;
            out0 = 0.0 + 2.0 * (war * yr - wai * yi);
            yr = q_r + gbr * x;
            yi = q_i + gbi * x;
            q_r = br * yr - bi * yi;
            q_i = bi * yr + br * yi;
            rs0[i] = fabs(out0 + 2.0 * (wbr * yr - wbi * yi));
            x = u1[i];
            yr = m_r + gar * x;
            yi = m_i + gai * x;
            m_r = ar * yr - ai * yi;
            m_i = ai * yr + ar * yi;
            out1 = 0.0 + 2.0 * (war * yr - wai * yi);
            yr = n_r + gbr * x;
            yi = n_i + gbi * x;
            n_r = br * yr - bi * yi;
            n_i = bi * yr + br * yi;
            rs1[i] = fabs(out1 + 2.0 * (wbr * yr - wbi * yi));
        }
    }
}

PyDoc_STRVAR(modal_rs_doc,
"modal_rs(u, lam, g, w, state, rs, nr, ns, nm)\n--\n\n"
"rs (nr x ns) = |sum over nm modes of 2 Re(w_j m_j)| per row, m_j from the row's state (nr x nm)\n"
"as in modal_chunk. u, rs float64; lam, g, w, state complex128.");

static PyObject *modal_rs(PyObject *self, PyObject *args)
{
    Py_buffer u, lam, g, w, state, rs;
    Py_ssize_t nr, ns, nm;
    PyObject *res = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*w*nnn", &u, &lam, &g, &w, &state, &rs, &nr, &ns, &nm))
        return NULL;
    if (nr < 0 || ns < 0 || nm < 0 || (ns > 0 && nr > PY_SSIZE_T_MAX / 16 / ns)
        || (nm > 0 && nr > PY_SSIZE_T_MAX / 16 / nm)) {
        PyErr_SetString(PyExc_ValueError, "nr, ns and nm must be non-negative sizes");
        goto done;
    }
    if (ra_check_len(&u, nr * ns, 8, "u") < 0 || ra_check_len(&lam, nm, 16, "lam") < 0
        || ra_check_len(&g, nm, 16, "g") < 0 || ra_check_len(&w, nm, 16, "w") < 0
        || ra_check_len(&state, nr * nm, 16, "state") < 0 || ra_check_len(&rs, nr * ns, 8, "rs") < 0)
        goto done;
    Py_BEGIN_ALLOW_THREADS
    modal_rs_run(u.buf, lam.buf, g.buf, w.buf, state.buf, rs.buf, nr, ns, nm);
    Py_END_ALLOW_THREADS
    res = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&u);
    PyBuffer_Release(&lam);
    PyBuffer_Release(&g);
    PyBuffer_Release(&w);
    PyBuffer_Release(&state);
    PyBuffer_Release(&rs);
    return res;
}

static PyMethodDef methods[] = {
    {"cascade8", cascade8, METH_VARARGS, cascade8_doc},
    {"pair8", pair8, METH_VARARGS, pair8_doc},
    {"damper_force", damper_force, METH_VARARGS, damper_force_doc},
    {"modal_chunk", modal_chunk, METH_VARARGS, modal_chunk_doc},
    {"modal_rs", modal_rs, METH_VARARGS, modal_rs_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_c_filters", "RoadAhead's compiled filters kernels.", -1, methods,
};

PyMODINIT_FUNC PyInit__c_filters(void)
{
    return PyModule_Create(&module);
}
