/*
 * rcmarm._core: the batches (Model.fk_rows, Model.jacobian_rows).
 *
 * FK and Jacobians of the rows of Q, RCM_LANES configurations at a time, one thread, the GIL
 * released (a Python thread pool runs them side by side on one model: kinematics/fast.py). Each
 * kernel is compiled twice on x86 (the baseline ISA and the AVX2+FMA clone, RCM_TARGET_AVX2),
 * chosen at import (batch_select, from module.c's _set_simd).
 */
#include "kinematics.h"

/* FK of rows [r0, r1) for the frames in slots sel[0..nsel): out row-major (rows, nsel, 4, 4). */
RCM_INLINE int fk_rows_body(const ModelObject *m, const Plan *pl, const int *sel, int nsel,
                            const Rows *in, npy_intp r0, npy_intp r1, double *out, double *work)
{
    const int n = m->n;
    double *T = work, *qL = T + (size_t)pl->nfr * 12 * RCM_LANES, *ts = qL + n * RCM_LANES,
           *tc = ts + n * RCM_LANES;
    int bad = 0;
    for (npy_intp r = r0; r < r1; r += RCM_LANES) {
        const int cnt = (int)((r1 - r) < RCM_LANES ? (r1 - r) : RCM_LANES);
        bad |= gather(in, r, cnt, n, qL);
        fk_lanes(m, pl, qL, T, ts, tc, RCM_LANES);
        for (int l = 0; l < cnt; ++l)
            for (int k = 0; k < nsel; ++k) {
                const double *S = T + (size_t)sel[k] * 12 * RCM_LANES + l;
                double *X = out + ((size_t)(r + l) * nsel + k) * 16;
                X[0] = S[0], X[1] = S[RCM_LANES], X[2] = S[2 * RCM_LANES];
                X[3] = S[9 * RCM_LANES];
                X[4] = S[3 * RCM_LANES], X[5] = S[4 * RCM_LANES], X[6] = S[5 * RCM_LANES];
                X[7] = S[10 * RCM_LANES];
                X[8] = S[6 * RCM_LANES], X[9] = S[7 * RCM_LANES], X[10] = S[8 * RCM_LANES];
                X[11] = S[11 * RCM_LANES];
                X[12] = 0.0, X[13] = 0.0, X[14] = 0.0, X[15] = 1.0;
            }
    }
    return bad;
}

/* Jacobians of rows [r0, r1) of the last slot of a chain plan: out (rows, 6, n). */
RCM_INLINE int jac_rows_body(const ModelObject *m, const Plan *pl, const Rows *in, npy_intp r0,
                             npy_intp r1, double *out, double *work)
{
    const int n = m->n;
    double *T = work, *qL = T + (size_t)pl->nfr * 12 * RCM_LANES, *ts = qL + n * RCM_LANES,
           *tc = ts + n * RCM_LANES, *JL = tc + n * RCM_LANES;
    int bad = 0;
    for (npy_intp r = r0; r < r1; r += RCM_LANES) {
        const int cnt = (int)((r1 - r) < RCM_LANES ? (r1 - r) : RCM_LANES);
        bad |= gather(in, r, cnt, n, qL);
        fk_lanes(m, pl, qL, T, ts, tc, RCM_LANES);
        jac_lanes(m, pl, T, NULL, pl->nfr, pl->nfr - 1, NULL, JL, RCM_LANES);
        for (int l = 0; l < cnt; ++l) {
            double *J = out + (size_t)(r + l) * 6 * n;
            for (int k = 0; k < 6 * n; ++k)
                J[k] = JL[k * RCM_LANES + l];
        }
    }
    return bad;
}

static int fk_rows_base(const ModelObject *m, const Plan *pl, const int *sel, int nsel,
                        const Rows *in, npy_intp r0, npy_intp r1, double *out, double *work)
{
    return fk_rows_body(m, pl, sel, nsel, in, r0, r1, out, work);
}
static int jac_rows_base(const ModelObject *m, const Plan *pl, const Rows *in, npy_intp r0,
                         npy_intp r1, double *out, double *work)
{
    return jac_rows_body(m, pl, in, r0, r1, out, work);
}
#if RCM_AVX2_CLONE
RCM_TARGET_AVX2 static int fk_rows_avx2(const ModelObject *m, const Plan *pl, const int *sel,
                                        int nsel, const Rows *in, npy_intp r0, npy_intp r1,
                                        double *out, double *work)
{
    return fk_rows_body(m, pl, sel, nsel, in, r0, r1, out, work);
}
RCM_TARGET_AVX2 static int jac_rows_avx2(const ModelObject *m, const Plan *pl, const Rows *in,
                                         npy_intp r0, npy_intp r1, double *out, double *work)
{
    return jac_rows_body(m, pl, in, r0, r1, out, work);
}
#endif

typedef int (*fk_rows_fn)(const ModelObject *, const Plan *, const int *, int, const Rows *,
                          npy_intp, npy_intp, double *, double *);
typedef int (*jac_rows_fn)(const ModelObject *, const Plan *, const Rows *, npy_intp, npy_intp,
                           double *, double *);
static fk_rows_fn fk_rows = fk_rows_base;
static jac_rows_fn jac_rows = jac_rows_base;

/* Q: a 2-D float64 array (N, n), any strides (a memory map or a slice is read in place). */
int read_Q(const ModelObject *m, PyObject *obj, Rows *in)
{
    if (!PyArray_Check(obj) || PyArray_TYPE((PyArrayObject *)obj) != NPY_DOUBLE ||
        !PyArray_ISNOTSWAPPED((PyArrayObject *)obj) || !PyArray_ISALIGNED((PyArrayObject *)obj)) {
        PyErr_SetString(PyExc_TypeError, "Q must be an aligned float64 ndarray");
        return -1;
    }
    PyArrayObject *a = (PyArrayObject *)obj;
    if (PyArray_NDIM(a) != 2 || PyArray_DIM(a, 1) != m->n) {
        PyObject *shape = PyObject_GetAttrString(obj, "shape");
        if (shape) {
            PyErr_Format(ConfigurationError, "expected Q of shape (N, %d); got %R", m->n, shape);
            Py_DECREF(shape);
        }
        return -1;
    }
    in->base = PyArray_BYTES(a);
    in->N = PyArray_DIM(a, 0);
    in->rs = PyArray_STRIDE(a, 0);
    in->cs = PyArray_STRIDE(a, 1);
    return 0;
}

/* A writable C-contiguous float64 array of exactly `size` elements, or -1 with TypeError. */
double *read_out(PyObject *obj, npy_intp size)
{
    if (!PyArray_Check(obj) || PyArray_TYPE((PyArrayObject *)obj) != NPY_DOUBLE ||
        !PyArray_IS_C_CONTIGUOUS((PyArrayObject *)obj) ||
        !PyArray_ISWRITEABLE((PyArrayObject *)obj) ||
        !PyArray_ISNOTSWAPPED((PyArrayObject *)obj) || PyArray_SIZE((PyArrayObject *)obj) != size) {
        PyErr_Format(PyExc_ValueError,
                     "out must be a writable C-contiguous float64 array of %zd values",
                     (Py_ssize_t)size);
        return NULL;
    }
    return (double *)PyArray_DATA((PyArrayObject *)obj);
}

/* fk_rows(Q, frames, out): poses of `frames` (sequence of indices) for the rows of Q written
 * into out (N, len(frames), 4, 4) (or (N, 4, 4) for one frame). Releases the GIL. */
PyObject *Model_fk_rows(ModelObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "fk_rows(Q, frames, out) takes 3 arguments");
        return NULL;
    }
    Rows in;
    if (check_ready(self) < 0 || read_Q(self, args[0], &in) < 0)
        return NULL;
    PyObject *seq = PySequence_Fast(args[1], "frames must be a sequence of frame indices");
    if (!seq)
        return NULL;
    const int nsel = (int)PySequence_Fast_GET_SIZE(seq);
    int *sel = (int *)malloc(sizeof(int) * (size_t)(nsel + 1));
    double *work = NULL, *out = NULL;
    PyObject *ret = NULL;
    Plan pl = {0};
    int bad = 0;
    if (!sel) {
        PyErr_NoMemory();
        goto done;
    }
    for (int k = 0; k < nsel; ++k)
        if ((sel[k] = read_frame(self, PySequence_Fast_GET_ITEM(seq, k))) < 0)
            goto done;
    if (!(out = read_out(args[2], in.N * nsel * 16)))
        goto done;
    if (plan_build(self, sel, nsel, &pl) < 0)
        goto done;
    /* Frames to slots (the plan keeps tree order). */
    for (int k = 0; k < nsel; ++k)
        for (int j = 0; j < pl.nfr; ++j)
            if (pl.fr[j] == sel[k]) {
                sel[k] = j;
                break;
            }
    work = (double *)malloc(sizeof(double) * (size_t)(pl.nfr * 12 + 3 * self->n) * RCM_LANES);
    if (!work) {
        PyErr_NoMemory();
        goto done;
    }
    if (in.N > 0) {
        Py_BEGIN_ALLOW_THREADS
        bad = fk_rows(self, &pl, sel, nsel, &in, 0, in.N, out, work);
        Py_END_ALLOW_THREADS
    }
    if (bad) {
        PyErr_SetString(ConfigurationError, "Q holds NaN or inf");
        goto done;
    }
    Py_INCREF(Py_None);
    ret = Py_None;
done:
    plan_free(&pl);
    free(work);
    free(sel);
    Py_DECREF(seq);
    return ret;
}

/* jacobian_rows(Q, frame, out): (N, 6, n) Jacobians of the frame's origin. Releases the GIL. */
PyObject *Model_jacobian_rows(ModelObject *self, PyObject *const *args,
                                      Py_ssize_t nargs)
{
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "jacobian_rows(Q, frame, out) takes 3 arguments");
        return NULL;
    }
    Rows in;
    if (check_ready(self) < 0 || read_Q(self, args[0], &in) < 0)
        return NULL;
    const int f = read_frame(self, args[1]);
    if (f < 0)
        return NULL;
    double *out = read_out(args[2], in.N * 6 * self->n);
    if (!out)
        return NULL;
    const Plan *pl = chain_plan(self, f);
    if (!pl)
        return NULL;
    double *work = (double *)malloc(
        sizeof(double) * (size_t)(pl->nfr * 12 + 3 * self->n + 6 * self->n) * RCM_LANES);
    if (!work)
        return PyErr_NoMemory();
    int bad = 0;
    if (in.N > 0) {
        Py_BEGIN_ALLOW_THREADS
        bad = jac_rows(self, pl, &in, 0, in.N, out, work);
        Py_END_ALLOW_THREADS
    }
    free(work);
    if (bad) {
        PyErr_SetString(ConfigurationError, "Q holds NaN or inf");
        return NULL;
    }
    Py_RETURN_NONE;
}


int batch_select(int want_avx2)
{
    fk_rows = fk_rows_base;
    jac_rows = jac_rows_base;
#if RCM_AVX2_CLONE
    if (want_avx2) {
        fk_rows = fk_rows_avx2;
        jac_rows = jac_rows_avx2;
        return 1;
    }
#endif
    return 0;
}
