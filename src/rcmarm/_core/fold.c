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
typedef struct {
    double o[3], inv, a[3], edge;
    npy_intp sx, sy, sz;
    const int *bcol; /* the bounded columns of U (the margin's joints) */
    int nb;
    const char *U;
    npy_intp urs, ucs;
    const double *sv; /* per-sample sigma_min (contiguous) or NULL */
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
                             int cnt)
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
        if (f->sv && f->sv[row] > gm[1])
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
                              double *work)
{
    const int n = m->n;
    double *T = work, *qL = T + (size_t)pl->nfr * 12 * RCM_LANES, *ts = qL + n * RCM_LANES,
           *tc = ts + n * RCM_LANES;
    const double *S = T + (size_t)(pl->nfr - 1) * 12 * RCM_LANES; /* the frame: last slot */
    int bad = 0;
    for (npy_intp r = 0; r < in->N; r += RCM_LANES) {
        const int cnt = (int)((in->N - r) < RCM_LANES ? (in->N - r) : RCM_LANES);
        bad |= in->base ? gather(in, r, cnt, n, qL) : gather_unit(f, r, cnt, n, qL);
        fk_lanes(m, pl, qL, T, ts, tc, RCM_LANES);
        fold_lanes(f, S, r, cnt);
    }
    return bad;
}

static int fold_rows_base(const ModelObject *m, const Plan *pl, const Rows *in, Fold *f,
                          double *work)
{
    return fold_rows_body(m, pl, in, f, work);
}
#if RCM_AVX2_CLONE
RCM_TARGET_AVX2 static int fold_rows_avx2(const ModelObject *m, const Plan *pl, const Rows *in,
                                          Fold *f, double *work)
{
    return fold_rows_body(m, pl, in, f, work);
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
 * -> outside. grid: int64 (nvox, 4) records [count, cells, margin, sigma_min] (the last two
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
    if (osv != Py_None) {
        if (!PyArray_Check(osv) || PyArray_TYPE((PyArrayObject *)osv) != NPY_DOUBLE ||
            !PyArray_IS_C_CONTIGUOUS((PyArrayObject *)osv) ||
            !PyArray_ISNOTSWAPPED((PyArrayObject *)osv) ||
            PyArray_SIZE((PyArrayObject *)osv) != in.N) {
            PyErr_SetString(PyExc_ValueError, "sigma must be None or a C-contiguous float64 "
                                              "array of N values");
            return NULL;
        }
        f.sv = (const double *)PyArray_DATA((PyArrayObject *)osv);
    }
    PyObject *seq = PySequence_Fast(obounded, "bounded must be a sequence of column indices");
    if (!seq)
        return NULL;
    f.nb = (int)PySequence_Fast_GET_SIZE(seq);
    int *bcol = (int *)malloc(sizeof(int) * (size_t)(f.nb + 1));
    if (!bcol) {
        Py_DECREF(seq);
        return PyErr_NoMemory();
    }
    for (int b = 0; b < f.nb; ++b) {
        const long c = PyLong_AsLong(PySequence_Fast_GET_ITEM(seq, b));
        if (c < 0 || c >= d) {
            if (!PyErr_Occurred())
                PyErr_Format(PyExc_ValueError, "bounded: column %ld is not in 0..%zd", c,
                             (Py_ssize_t)d - 1);
            free(bcol);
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
        return NULL;
    }
    double *work = (double *)malloc(sizeof(double) * (size_t)(pl->nfr * 12 + 3 * self->n) *
                                    RCM_LANES);
    if (!work) {
        free(samp);
        free(bcol);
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
