/*
 * rcmarm._core: the workspace study's fold (Model.fold_rows).
 *
 * The batch FK of the tip fused with the study's per-sample fold into the voxel grids
 * (rcmarm/study/workspace.py: its numpy fold is the reference, bit for bit).
 */
#include "kinematics.h"

/* ---------------------------------------------------------------- the workspace fold
 * fold_rows: the per-sample work of a workspace study (rcmarm/study/workspace.py, whose numpy
 * _fold is the readable reference the tests hold this to, bit for bit) fused with the batch
 * FK of the tip, so that the poses never leave the lane buffers: per sample the voxel of the
 * tip, its count, the approach-direction cell (a bit of a uint64 mask), the joint-limit margin
 * (from the unit sample U) and, when given, a per-sample sigma_min, folded into dense grids
 * with exact reductions (count +1, cells |, margin and sigma max). Hand-written because it is
 * the study's hot loop: the numpy fold (floor, masks, ufunc.at) cost twice the FK. */
/* ---- sigma_min per sample, in lanes (issue 22.7): the smallest singular value of the frame's
 * Jacobian J (6 x n, rows [v; w]) restricted to the columns cols[0..nc) and weighted to be
 * dimensionless (sigma_load: [v / L; w], a prismatic column times L; issue 23.8), for RCM_LANES
 * configurations at once, by one-sided (Hestenes) Jacobi: the c = min(nc, 6) columns of J[:,
 * cols] (or, for nc > 6, the 6 rows, so that c <= 6) are rotated pairwise until each pair is
 * orthogonal to 1e-15 relative ((w_p . w_q)^2 <= 1e-30 |w_p|^2 |w_q|^2, as the DLS solver's
 * stage);
 * the singular values are then the columns' norms. One-sided Jacobi has high relative accuracy
 * (Demmel & Veselic 1992): sigma_min to ~1e-15 sigma_max of LAPACK's, 0 where J loses rank.
 * Every lane takes every rotation, a converged lane with (c, s) = (1, 0), so the inner loops
 * run over the lanes and vectorize; the sweeps stop when no lane rotated. Hand-written because
 * it is the study's hot loop: numpy's batched SVD cost ~2 us a sample, 4x the FK and Jacobian.
 * W: scratch of 6 * max(nc, 6) * RCM_LANES doubles. */
#define SIGMA_MAX_SWEEPS 60
#if defined(__GNUC__) && !defined(__clang__)
#define RCM_NO_UNROLL _Pragma("GCC unroll 1")
#else
#define RCM_NO_UNROLL
#endif
/* (w_p, w_q) <- (c w_p - s w_q, s w_p + c w_q), lane by lane; two distinct columns */
RCM_INLINE void rotate_lanes(double *RCM_RESTRICT wp, double *RCM_RESTRICT wq,
                             const double *RCM_RESTRICT cs, const double *RCM_RESTRICT sn,
                             int len)
{
    for (int i = 0; i < len; ++i)
        for (int l = 0; l < RCM_LANES; ++l) {
            const double x = wp[i * RCM_LANES + l], y = wq[i * RCM_LANES + l];
            wp[i * RCM_LANES + l] = cs[l] * x - sn[l] * y;
            wq[i * RCM_LANES + l] = sn[l] * x + cs[l] * y;
        }
}

/* The c columns of length len that sigma_lanes rotates, from the lane Jacobian JL (6 x n):
 * W[(k * len + i) * LANES + l], column k, entry i. Returns c; *len_out = len. The entries are
 * weighted (the normalized Jacobian, issue 23.8): column j of J[:, cols] times wl[j] in its
 * linear rows and wa[j] in its angular rows, one product an entry (numpy's J *= w). */
RCM_INLINE int sigma_load(const double *RCM_RESTRICT JL, int n, const int *cols, int nc,
                          const double *wl, const double *wa, double *RCM_RESTRICT W,
                          int *len_out)
{
    const int rows_as_cols = nc > 6;
    const int c = rows_as_cols ? 6 : nc, len = rows_as_cols ? nc : 6;
    for (int k = 0; k < c; ++k)
        for (int i = 0; i < len; ++i) {
            const int r = rows_as_cols ? k : i, j = rows_as_cols ? i : k, col = cols[j];
            const double w = r < 3 ? wl[j] : wa[j];
            const double *src = JL + (size_t)(r * n + col) * RCM_LANES;
            double *dst = W + (size_t)(k * len + i) * RCM_LANES;
            for (int l = 0; l < RCM_LANES; ++l)
                dst[l] = src[l] * w;
        }
    *len_out = len;
    return c;
}

RCM_INLINE void sigma_lanes(const double *RCM_RESTRICT JL, int n, const int *cols, int nc,
                            const double *wl, const double *wa, double *RCM_RESTRICT W,
                            double *RCM_RESTRICT sig)
{
    int len;
    const int c = sigma_load(JL, n, cols, nc, wl, wa, W, &len);
    double nrm[6 * RCM_LANES]; /* |w_k|^2: recomputed each sweep, updated by each rotation */
    for (int sweep = 0; sweep < SIGMA_MAX_SWEEPS; ++sweep) {
        int rotated = 0;
        for (int k = 0; k < c; ++k) {
            double *nk = nrm + k * RCM_LANES;
            const double *wk = W + (size_t)k * len * RCM_LANES;
            for (int l = 0; l < RCM_LANES; ++l)
                nk[l] = 0.0;
            for (int i = 0; i < len; ++i)
                for (int l = 0; l < RCM_LANES; ++l)
                    nk[l] += wk[i * RCM_LANES + l] * wk[i * RCM_LANES + l];
        }
        for (int p = 0; p < c - 1; ++p)
            for (int q = p + 1; q < c; ++q) {
                double *wp = W + (size_t)p * len * RCM_LANES, *wq = W + (size_t)q * len * RCM_LANES;
                double *al = nrm + p * RCM_LANES, *be = nrm + q * RCM_LANES;
                double ga[RCM_LANES], cs[RCM_LANES], sn[RCM_LANES], tg[RCM_LANES];
                for (int l = 0; l < RCM_LANES; ++l)
                    ga[l] = 0.0;
                for (int i = 0; i < len; ++i)
                    for (int l = 0; l < RCM_LANES; ++l)
                        ga[l] += wp[i * RCM_LANES + l] * wq[i * RCM_LANES + l];
                /* t = sign(z) / (|z| + sqrt(1 + z^2)) with z = (b - a) / 2g, the smaller root
                 * of t^2 + 2 z t - 1 = 0 (the rotation that makes w_p . w_q 0), multiplied
                 * through by 2|g|: no division by g, and no branch (so that the lanes
                 * vectorize; a conditional division does not). A lane that needs no rotation
                 * ((w_p . w_q)^2 <= 1e-30 a b) has rot = 0, so t = 0 and (c, s) = (1, 0).
                 * The rotation changes the squared norms by -t g and +t g (Rutishauser). */
                double any = 0.0;
                RCM_NO_UNROLL /* complete unrolling first would leave it scalar */
                for (int l = 0; l < RCM_LANES; ++l) {
                    const double rot = ga[l] * ga[l] > 1e-30 * (al[l] * be[l]);
                    const double d = be[l] - al[l];
                    const double den = fabs(d) + sqrt(d * d + 4.0 * ga[l] * ga[l]) + 1e-300;
                    const double t = rot * (copysign(1.0, d) * 2.0 * ga[l]) / den;
                    const double cc = 1.0 / sqrt(1.0 + t * t);
                    cs[l] = cc;
                    sn[l] = cc * t;
                    tg[l] = t * ga[l];
                    any += rot;
                }
                if (any == 0.0)
                    continue;
                rotated = 1;
                for (int l = 0; l < RCM_LANES; ++l) {
                    al[l] -= tg[l];
                    be[l] += tg[l];
                }
                rotate_lanes(wp, wq, cs, sn, len);
            }
        if (!rotated)
            break;
    }
    for (int l = 0; l < RCM_LANES; ++l)
        sig[l] = c > 0 ? INFINITY : 0.0;
    for (int k = 0; k < c; ++k) {
        double nr[RCM_LANES];
        for (int l = 0; l < RCM_LANES; ++l)
            nr[l] = 0.0;
        for (int i = 0; i < len; ++i)
            for (int l = 0; l < RCM_LANES; ++l) {
                const double x = W[(size_t)(k * len + i) * RCM_LANES + l];
                nr[l] += x * x;
            }
        for (int l = 0; l < RCM_LANES; ++l)
            sig[l] = nr[l] < sig[l] ? nr[l] : sig[l];
    }
    for (int l = 0; l < RCM_LANES; ++l)
        sig[l] = sqrt(sig[l]);
}

#if RCM_AVX2_CLONE
/* sigma_lanes for the AVX2+FMA build, written with intrinsics: the same algorithm, operation
 * for operation (two 4-wide registers a quantity), because GCC leaves the generic version's
 * rotation and update loops scalar (they are fully unrolled before the vectorizer sees them):
 * 2.4x faster here. Results differ from the generic build's in the last bits (FMA). Not
 * inlined: it is called from the AVX2 clone only. */
RCM_TARGET_AVX2 static void sigma_lanes_avx2(const double *RCM_RESTRICT JL, int n,
                                             const int *cols, int nc, const double *wl,
                                             const double *wa, double *RCM_RESTRICT W,
                                             double *RCM_RESTRICT sig)
{
    int len;
    const int c = sigma_load(JL, n, cols, nc, wl, wa, W, &len);
    const __m256d tol = _mm256_set1_pd(1e-30), four = _mm256_set1_pd(4.0),
                  one = _mm256_set1_pd(1.0), two = _mm256_set1_pd(2.0),
                  tiny = _mm256_set1_pd(1e-300), signbit = _mm256_set1_pd(-0.0);
    __m256d nrm[6][RCM_LANES / 4];
    for (int sweep = 0; sweep < SIGMA_MAX_SWEEPS; ++sweep) {
        int rotated = 0;
        for (int k = 0; k < c; ++k)
            for (int h = 0; h < RCM_LANES / 4; ++h) {
                __m256d acc = _mm256_setzero_pd();
                for (int i = 0; i < len; ++i) {
                    const __m256d x = _mm256_loadu_pd(W + (size_t)(k * len + i) * RCM_LANES + 4 * h);
                    acc = _mm256_fmadd_pd(x, x, acc);
                }
                nrm[k][h] = acc;
            }
        for (int p = 0; p < c - 1; ++p)
            for (int q = p + 1; q < c; ++q) {
                double *wp = W + (size_t)p * len * RCM_LANES, *wq = W + (size_t)q * len * RCM_LANES;
                __m256d cs[RCM_LANES / 4], sn[RCM_LANES / 4];
                int any = 0;
                for (int h = 0; h < RCM_LANES / 4; ++h) {
                    __m256d g = _mm256_setzero_pd();
                    for (int i = 0; i < len; ++i)
                        g = _mm256_fmadd_pd(_mm256_loadu_pd(wp + i * RCM_LANES + 4 * h),
                                            _mm256_loadu_pd(wq + i * RCM_LANES + 4 * h), g);
                    const __m256d a = nrm[p][h], b = nrm[q][h];
                    const __m256d rot = _mm256_cmp_pd(_mm256_mul_pd(g, g),
                                                      _mm256_mul_pd(tol, _mm256_mul_pd(a, b)),
                                                      _CMP_GT_OQ);
                    const __m256d d = _mm256_sub_pd(b, a);
                    const __m256d den = _mm256_add_pd(
                        _mm256_add_pd(_mm256_andnot_pd(signbit, d),
                                      _mm256_sqrt_pd(_mm256_fmadd_pd(
                                          d, d, _mm256_mul_pd(four, _mm256_mul_pd(g, g))))),
                        tiny);
                    const __m256d sgn = _mm256_or_pd(_mm256_and_pd(signbit, d), one);
                    const __m256d t = _mm256_and_pd(
                        _mm256_div_pd(_mm256_mul_pd(_mm256_mul_pd(sgn, two), g), den), rot);
                    const __m256d cc = _mm256_div_pd(one, _mm256_sqrt_pd(_mm256_fmadd_pd(t, t, one)));
                    cs[h] = cc;
                    sn[h] = _mm256_mul_pd(cc, t);
                    const __m256d tg = _mm256_mul_pd(t, g);
                    nrm[p][h] = _mm256_sub_pd(a, tg);
                    nrm[q][h] = _mm256_add_pd(b, tg);
                    any |= _mm256_movemask_pd(rot);
                }
                if (!any)
                    continue;
                rotated = 1;
                for (int i = 0; i < len; ++i)
                    for (int h = 0; h < RCM_LANES / 4; ++h) {
                        double *xp = wp + i * RCM_LANES + 4 * h, *yp = wq + i * RCM_LANES + 4 * h;
                        const __m256d x = _mm256_loadu_pd(xp), y = _mm256_loadu_pd(yp);
                        _mm256_storeu_pd(xp, _mm256_fmsub_pd(cs[h], x, _mm256_mul_pd(sn[h], y)));
                        _mm256_storeu_pd(yp, _mm256_fmadd_pd(sn[h], x, _mm256_mul_pd(cs[h], y)));
                    }
            }
        if (!rotated)
            break;
    }
    for (int h = 0; h < RCM_LANES / 4; ++h) {
        __m256d m = _mm256_set1_pd(c > 0 ? INFINITY : 0.0);
        for (int k = 0; k < c; ++k) {
            __m256d acc = _mm256_setzero_pd();
            for (int i = 0; i < len; ++i) {
                const __m256d x = _mm256_loadu_pd(W + (size_t)(k * len + i) * RCM_LANES + 4 * h);
                acc = _mm256_fmadd_pd(x, x, acc);
            }
            m = _mm256_min_pd(acc, m);
        }
        _mm256_storeu_pd(sig + 4 * h, _mm256_sqrt_pd(m));
    }
}
#endif

typedef struct {
    double o[3], inv, a[3], edge;
    npy_intp sx, sy, sz;
    const int *bcol; /* the bounded columns of U (the margin's joints) */
    int nb;
    const char *U;
    npy_intp urs, ucs;
    const double *sv; /* per-sample sigma_min (contiguous) or NULL */
    const int *scol_sigma; /* sigma_min computed here over these Jacobian columns (nsig > 0) */
    const double *sw_lin, *sw_ang; /* their weights: linear rows, angular rows (nsig each) */
    int nsig;
    /* Q from U (no Q given): q = qfix, then q[scol[k]] = lo[k] + U[:, k] span[k] */
    const double *qfix, *lo, *span;
    const int *scol;
    npy_intp d;
    /* the grid: one record of 4 x 8 bytes per voxel (one cache line holds two voxels whole,
     * where four separate arrays would cost four misses a sample): count (int64), cells
     * (uint64), margin and sigma_min (float64) */
    char *grid;
    npy_intp outside;
} Fold;

/* Fold the cnt samples r .. r+cnt-1 whose tip poses are the lane block S (12 x RCM_LANES:
 * R row-major, then p). Not inlined and compiled for the baseline ISA in both clones: no FMA
 * contraction on x86, so the arithmetic is numpy's, operation for operation. */
#if defined(__GNUC__) || defined(__clang__)
__attribute__((noinline))
#endif
static void fold_lanes(Fold *RCM_RESTRICT f, const double *RCM_RESTRICT S, npy_intp r,
                             int cnt, const double *RCM_RESTRICT sl)
{
    for (int l = 0; l < cnt; ++l) {
        const double *s = S + l;
        const npy_intp row = r + l;
        const double fx = floor((s[9 * RCM_LANES] - f->o[0]) * f->inv);
        const double fy = floor((s[10 * RCM_LANES] - f->o[1]) * f->inv);
        const double fz = floor((s[11 * RCM_LANES] - f->o[2]) * f->inv);
        if (!(fx >= 0.0 && fx < (double)f->sx && fy >= 0.0 && fy < (double)f->sy && fz >= 0.0 &&
              fz < (double)f->sz)) {
            ++f->outside;
            continue;
        }
        const npy_intp flat = ((npy_intp)fx * f->sy + (npy_intp)fy) * f->sz + (npy_intp)fz;
        /* the approach axis R a as numpy sums it: 0 + a_k R[:, k] over the nonzero a_k */
        double d[3] = {0.0, 0.0, 0.0};
        for (int k = 0; k < 3; ++k)
            if (f->a[k] != 0.0)
                for (int i = 0; i < 3; ++i)
                    d[i] += f->a[k] * s[(3 * i + k) * RCM_LANES];
        /* its cell: sampling.direction_cell */
        const double x = d[0], y = d[1], z = d[2];
        const double ax = fabs(x), ay = fabs(y), az = fabs(z);
        const int is_x = ax >= ay && ax >= az;
        const int is_y = !is_x && ay >= az;
        const int is_z = !is_x && !is_y;
        const double major = is_x ? ax : (is_y ? ay : az);
        const int neg = (is_x ? x : (is_y ? y : z)) < 0.0;
        const int face = (is_x ? 0 : (is_y ? 2 : 4)) + neg;
        const double u = is_x ? y : x, v = is_z ? y : z;
        const double t = f->edge * major;
        const int iu = (u > -t) + (u > t), iv = (v > -t) + (v > t);
        const int cell = (face * 3 + iu) * 3 + iv;
        /* the margin: sampling.margin_from_unit */
        double mg = 0.5;
        if (f->nb > 0) {
            const char *urow = f->U + row * f->urs;
            const double u0 = *(const double *)(urow + f->bcol[0] * f->ucs);
            mg = u0 < 1.0 - u0 ? u0 : 1.0 - u0;
            for (int b = 1; b < f->nb; ++b) {
                const double ub = *(const double *)(urow + f->bcol[b] * f->ucs);
                mg = ub < mg ? ub : mg;
                mg = 1.0 - ub < mg ? 1.0 - ub : mg;
            }
        }
        char *rec = f->grid + flat * 32;
        *(npy_int64 *)rec += 1;
        *(npy_uint64 *)(rec + 8) |= (npy_uint64)1 << cell;
        double *gm = (double *)(rec + 16);
        if (mg > gm[0])
            gm[0] = mg;
        if (sl && sl[l] > gm[1])
            gm[1] = sl[l];
        else if (f->sv && f->sv[row] > gm[1])
            gm[1] = f->sv[row];
    }
}

/* Lanes of configurations from the unit samples U (rows r .. r+cnt-1; missing lanes repeat
 * the last row): q = qfix, the sampled joints lo + u span, as sampling.sample_block_u computes
 * them (baseline ISA, not inlined: no FMA contraction, the same Q bit for bit). Returns 1 when
 * a value is NaN or inf. */
#if defined(__GNUC__) || defined(__clang__)
__attribute__((noinline))
#endif
static int gather_unit(const Fold *RCM_RESTRICT f, npy_intp r, int cnt, int n,
                       double *RCM_RESTRICT qL)
{
    int bad = 0;
    for (int a = 0; a < n; ++a)
        for (int l = 0; l < RCM_LANES; ++l)
            qL[a * RCM_LANES + l] = f->qfix[a];
    for (int l = 0; l < RCM_LANES; ++l) {
        const char *row = f->U + (r + (l < cnt ? l : cnt - 1)) * f->urs;
        for (npy_intp k = 0; k < f->d; ++k) {
            const double u = *(const double *)(row + k * f->ucs);
            const double v = f->lo[k] + u * f->span[k];
            qL[f->scol[k] * RCM_LANES + l] = v;
            bad |= !(fabs(v) <= DBL_MAX);
        }
    }
    return bad;
}

RCM_INLINE int fold_rows_body(const ModelObject *m, const Plan *pl, const Rows *in, Fold *f,
                              double *work, const int avx2)
{
    const int n = m->n;
    double *T = work, *qL = T + (size_t)pl->nfr * 12 * RCM_LANES, *ts = qL + n * RCM_LANES,
           *tc = ts + n * RCM_LANES;
    const double *S = T + (size_t)(pl->nfr - 1) * 12 * RCM_LANES; /* the frame: last slot */
    double *JL = tc + n * RCM_LANES, *W = JL + 6 * n * RCM_LANES; /* used with nsig > 0 */
    double sl[RCM_LANES];
    int bad = 0;
    for (npy_intp r = 0; r < in->N; r += RCM_LANES) {
        const int cnt = (int)((in->N - r) < RCM_LANES ? (in->N - r) : RCM_LANES);
        bad |= in->base ? gather(in, r, cnt, n, qL) : gather_unit(f, r, cnt, n, qL);
        fk_lanes(m, pl, qL, T, ts, tc, RCM_LANES);
        if (f->nsig > 0) {
            jac_lanes(m, pl, T, NULL, pl->nfr, pl->nfr - 1, NULL, JL, RCM_LANES);
#if RCM_AVX2_CLONE
            if (avx2)
                sigma_lanes_avx2(JL, n, f->scol_sigma, f->nsig, f->sw_lin, f->sw_ang, W, sl);
            else
#endif
                sigma_lanes(JL, n, f->scol_sigma, f->nsig, f->sw_lin, f->sw_ang, W, sl);
        }
        fold_lanes(f, S, r, cnt, f->nsig > 0 ? sl : NULL);
    }
    return bad;
}

static int fold_rows_base(const ModelObject *m, const Plan *pl, const Rows *in, Fold *f,
                          double *work)
{
    return fold_rows_body(m, pl, in, f, work, 0);
}
#if RCM_AVX2_CLONE
RCM_TARGET_AVX2 static int fold_rows_avx2(const ModelObject *m, const Plan *pl, const Rows *in,
                                          Fold *f, double *work)
{
    return fold_rows_body(m, pl, in, f, work, 1);
}
#endif
typedef int (*fold_rows_fn)(const ModelObject *, const Plan *, const Rows *, Fold *, double *);
static fold_rows_fn fold_rows = fold_rows_base;

/* A writable C-contiguous array of `type` with exactly `size` elements, or NULL + ValueError. */
static void *read_grid(PyObject *obj, int type, npy_intp size, const char *name)
{
    if (!PyArray_Check(obj) || PyArray_TYPE((PyArrayObject *)obj) != type ||
        !PyArray_IS_C_CONTIGUOUS((PyArrayObject *)obj) ||
        !PyArray_ISWRITEABLE((PyArrayObject *)obj) ||
        !PyArray_ISNOTSWAPPED((PyArrayObject *)obj) || PyArray_SIZE((PyArrayObject *)obj) != size) {
        PyErr_Format(PyExc_ValueError, "%s must be a writable C-contiguous %s array of %zd values",
                     name, type == NPY_DOUBLE ? "float64" : "int64", (Py_ssize_t)size);
        return NULL;
    }
    return PyArray_DATA((PyArrayObject *)obj);
}

/* fold_rows(Q, U, frame, origin, inv_res, shape, approach, edge, bounded, grid, sigma[, sampled])
 * -> outside. sigma: None, the per-sample sigma_min (N,), or (cols, w_lin, w_ang): computed
 * here, the Jacobian's columns cols weighted (sigma_load). grid: int64 (nvox, 4) records [count, cells, margin, sigma_min] (the last two
 * float64 bit patterns; numpy views of its columns). Q None: the configurations are made from U in the kernel,
 * sampled = (cols, lo, span, q_fixed). Releases the GIL. */
PyObject *Model_fold_rows(ModelObject *self, PyObject *args)
{
    PyObject *oQ, *oU, *oframe, *obounded, *ogrid, *osv;
    PyObject *osampled = Py_None;
    Fold f;
    memset(&f, 0, sizeof f);
    if (!PyArg_ParseTuple(args, "OOO(ddd)d(nnn)(ddd)dOOO|O:fold_rows", &oQ, &oU, &oframe,
                          &f.o[0], &f.o[1], &f.o[2], &f.inv, &f.sx, &f.sy, &f.sz, &f.a[0],
                          &f.a[1], &f.a[2], &f.edge, &obounded, &ogrid, &osv, &osampled))
        return NULL;
    if (check_ready(self) < 0)
        return NULL;
    if (!PyArray_Check(oU) || PyArray_TYPE((PyArrayObject *)oU) != NPY_DOUBLE ||
        !PyArray_ISNOTSWAPPED((PyArrayObject *)oU) || !PyArray_ISALIGNED((PyArrayObject *)oU) ||
        PyArray_NDIM((PyArrayObject *)oU) != 2) {
        PyErr_SetString(PyExc_ValueError, "U must be an aligned float64 array (N, d)");
        return NULL;
    }
    Rows in;
    memset(&in, 0, sizeof in);
    if (oQ == Py_None) {
        in.N = PyArray_DIM((PyArrayObject *)oU, 0);
        if (osampled == Py_None) {
            PyErr_SetString(PyExc_TypeError, "fold_rows: without Q, sampled = (cols, lo, span, "
                                             "q_fixed) is required");
            return NULL;
        }
    } else if (read_Q(self, oQ, &in) < 0) {
        return NULL;
    }
    if (PyArray_DIM((PyArrayObject *)oU, 0) != in.N) {
        PyErr_SetString(PyExc_ValueError, "U must have as many rows as Q");
        return NULL;
    }
    const int fr = read_frame(self, oframe);
    if (fr < 0)
        return NULL;
    if (!(f.inv > 0.0 && f.inv <= DBL_MAX) || f.sx < 1 || f.sy < 1 || f.sz < 1 ||
        !(fabs(f.o[0]) <= DBL_MAX && fabs(f.o[1]) <= DBL_MAX && fabs(f.o[2]) <= DBL_MAX)) {
        PyErr_SetString(PyExc_ValueError, "fold_rows: the grid needs a finite origin, "
                                          "inv_res > 0 and a shape of at least 1 x 1 x 1");
        return NULL;
    }
    PyArrayObject *Ua = (PyArrayObject *)oU;
    f.U = PyArray_BYTES(Ua);
    f.urs = PyArray_STRIDE(Ua, 0);
    f.ucs = PyArray_STRIDE(Ua, 1);
    const npy_intp d = PyArray_DIM(Ua, 1);
    const npy_intp nvox = f.sx * f.sy * f.sz;
    if (!(f.grid = (char *)read_grid(ogrid, NPY_INT64, 4 * nvox, "grid")))
        return NULL;
    int *sigcols = NULL; /* nsig columns, then 2 * nsig weights (as doubles) */
    if (osv != Py_None && !PyArray_Check(osv)) { /* (cols, w_lin, w_ang): sigma_min here */
        PyObject *sq = NULL, *wl = NULL, *wa = NULL;
        Py_ssize_t nsc = 0;
        int ok = PyTuple_Check(osv) && PyTuple_GET_SIZE(osv) == 3;
        if (ok) {
            sq = PySequence_Fast(PyTuple_GET_ITEM(osv, 0), "cols");
            wl = PySequence_Fast(PyTuple_GET_ITEM(osv, 1), "w_lin");
            wa = PySequence_Fast(PyTuple_GET_ITEM(osv, 2), "w_ang");
            ok = sq && wl && wa;
        }
        if (ok) {
            nsc = PySequence_Fast_GET_SIZE(sq);
            ok = nsc > 0 && PySequence_Fast_GET_SIZE(wl) == nsc &&
                 PySequence_Fast_GET_SIZE(wa) == nsc;
        }
        /* the columns (ints), then the weights: room for nsc ints and 2 nsc doubles */
        if (ok)
            ok = (sigcols = (int *)malloc(sizeof(double) * (size_t)(3 * nsc + 1))) != NULL;
        double *wts = ok ? (double *)sigcols + nsc : NULL;
        for (Py_ssize_t k = 0; ok && k < nsc; ++k) {
            const long c = PyLong_AsLong(PySequence_Fast_GET_ITEM(sq, k));
            wts[k] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(wl, k));
            wts[nsc + k] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(wa, k));
            ok = !PyErr_Occurred() && c >= 0 && c < self->n && wts[k] > 0.0 &&
                 wts[k] <= DBL_MAX && wts[nsc + k] > 0.0 && wts[nsc + k] <= DBL_MAX;
            if (ok)
                sigcols[k] = (int)c;
        }
        Py_XDECREF(sq);
        Py_XDECREF(wl);
        Py_XDECREF(wa);
        if (!ok) {
            PyErr_Clear();
            free(sigcols);
            PyErr_Format(PyExc_ValueError, "sigma: give (cols, w_lin, w_ang): 1 or more "
                         "Jacobian columns (joint indices in 0..%d) and as many finite weights "
                         "> 0 of their linear and angular rows", self->n - 1);
            return NULL;
        }
        f.scol_sigma = sigcols;
        f.sw_lin = wts;
        f.sw_ang = wts + nsc;
        f.nsig = (int)nsc;
    } else if (osv != Py_None) {
        if (!PyArray_Check(osv) || PyArray_TYPE((PyArrayObject *)osv) != NPY_DOUBLE ||
            !PyArray_IS_C_CONTIGUOUS((PyArrayObject *)osv) ||
            !PyArray_ISNOTSWAPPED((PyArrayObject *)osv) ||
            PyArray_SIZE((PyArrayObject *)osv) != in.N) {
            PyErr_SetString(PyExc_ValueError, "sigma must be None, a C-contiguous float64 "
                                              "array of N values or Jacobian column indices");
            return NULL;
        }
        f.sv = (const double *)PyArray_DATA((PyArrayObject *)osv);
    }
    PyObject *seq = PySequence_Fast(obounded, "bounded must be a sequence of column indices");
    if (!seq) {
        free(sigcols);
        return NULL;
    }
    f.nb = (int)PySequence_Fast_GET_SIZE(seq);
    int *bcol = (int *)malloc(sizeof(int) * (size_t)(f.nb + 1));
    if (!bcol) {
        Py_DECREF(seq);
        free(sigcols);
        return PyErr_NoMemory();
    }
    for (int b = 0; b < f.nb; ++b) {
        const long c = PyLong_AsLong(PySequence_Fast_GET_ITEM(seq, b));
        if (c < 0 || c >= d) {
            if (!PyErr_Occurred())
                PyErr_Format(PyExc_ValueError, "bounded: column %ld is not in 0..%zd", c,
                             (Py_ssize_t)d - 1);
            free(bcol);
            free(sigcols);
            Py_DECREF(seq);
            return NULL;
        }
        bcol[b] = (int)c;
    }
    Py_DECREF(seq);
    f.bcol = bcol;
    double *samp = NULL; /* lo, span (d each), qfix (n), then the columns as ints */
    if (oQ == Py_None) {
        PyObject *cols = NULL, *lo = NULL, *span = NULL, *qf = NULL;
        const int n = self->n;
        int ok = PyTuple_Check(osampled) && PyTuple_GET_SIZE(osampled) == 4;
        if (ok) {
            cols = PySequence_Fast(PyTuple_GET_ITEM(osampled, 0), "cols");
            lo = PySequence_Fast(PyTuple_GET_ITEM(osampled, 1), "lo");
            span = PySequence_Fast(PyTuple_GET_ITEM(osampled, 2), "span");
            qf = PySequence_Fast(PyTuple_GET_ITEM(osampled, 3), "q_fixed");
            ok = cols && lo && span && qf && PySequence_Fast_GET_SIZE(cols) == d &&
                 PySequence_Fast_GET_SIZE(lo) == d && PySequence_Fast_GET_SIZE(span) == d &&
                 PySequence_Fast_GET_SIZE(qf) == n;
        }
        if (ok && !(samp = (double *)malloc(sizeof(double) * (size_t)(3 * d + n + 1))))
            ok = 0;
        for (npy_intp k = 0; ok && k < d; ++k) {
            samp[k] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(lo, k));
            samp[d + k] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(span, k));
            const long c = PyLong_AsLong(PySequence_Fast_GET_ITEM(cols, k));
            ((int *)(samp + 2 * d + n))[k] = (int)c;
            ok = !PyErr_Occurred() && c >= 0 && c < n;
        }
        for (int a = 0; ok && a < n; ++a) {
            samp[2 * d + a] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(qf, a));
            ok = !PyErr_Occurred();
        }
        Py_XDECREF(cols);
        Py_XDECREF(lo);
        Py_XDECREF(span);
        Py_XDECREF(qf);
        if (!ok) {
            PyErr_Clear();
            PyErr_Format(PyExc_ValueError, "sampled must be (cols, lo, span, q_fixed): %zd "
                         "joint indices in 0..%d, %zd and %zd numbers, and %d numbers",
                         (Py_ssize_t)d, n - 1, (Py_ssize_t)d, (Py_ssize_t)d, n);
            free(samp);
            free(bcol);
            free(sigcols);
            return NULL;
        }
        f.d = d;
        f.lo = samp;
        f.span = samp + d;
        f.qfix = samp + 2 * d;
        f.scol = (const int *)(samp + 2 * d + n);
    }
    const Plan *pl = chain_plan(self, fr);
    if (!pl) {
        free(samp);
        free(bcol);
        free(sigcols);
        return NULL;
    }
    const int wlen = f.nsig > 6 ? f.nsig : 6; /* sigma_lanes' scratch: J, then W */
    double *work = (double *)malloc(sizeof(double) * (size_t)(pl->nfr * 12 + 3 * self->n +
                                                              6 * self->n + 6 * wlen) *
                                    RCM_LANES);
    if (!work) {
        free(samp);
        free(bcol);
        free(sigcols);
        return PyErr_NoMemory();
    }
    int bad = 0;
    if (in.N > 0) {
        Py_BEGIN_ALLOW_THREADS
        bad = fold_rows(self, pl, &in, &f, work);
        Py_END_ALLOW_THREADS
    }
    free(work);
    free(samp);
    free(bcol);
    free(sigcols);
    if (bad) {
        PyErr_SetString(ConfigurationError, "Q holds NaN or inf (the grids are partly folded)");
        return NULL;
    }
    return PyLong_FromSsize_t((Py_ssize_t)f.outside);
}


int fold_select(int want_avx2)
{
    fold_rows = fold_rows_base;
#if RCM_AVX2_CLONE
    if (want_avx2) {
        fold_rows = fold_rows_avx2;
        return 1;
    }
#endif
    return 0;
}
