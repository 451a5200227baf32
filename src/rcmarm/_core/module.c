/*
 * rcmarm._core: the Python module (PyInit__core) and its functions.
 *
 * Fills the NumPy C API table (RCM_IMPORT_ARRAY), adds the types of model.c and
 * stack.c, the task types (TASK_TABLE), the kernels' constants; _set_simd chooses the batch
 * kernels (batch.c, fold.c).
 */
#define RCM_IMPORT_ARRAY
#include "kinematics.h"
#include "linalg.h"
#include "sns.h"
#include "stack.h"

PyObject *ConfigurationError = NULL;
PyObject *FrameNotFoundError = NULL;
PyObject *ControlError = NULL;

static int simd_avx2 = 0; /* the batch kernels in use: the AVX2+FMA clones */

static PyObject *set_errors(PyObject *mod, PyObject *args)
{
    PyObject *a, *b, *c;
    if (!PyArg_ParseTuple(args, "OOO:set_errors", &a, &b, &c))
        return NULL;
    Py_INCREF(a);
    Py_INCREF(b);
    Py_INCREF(c);
    Py_XSETREF(ConfigurationError, a);
    Py_XSETREF(FrameNotFoundError, b);
    Py_XSETREF(ControlError, c);
    Py_RETURN_NONE;
}

/* The environment variable RCMARM_SIMD caps the batch kernels at import: "baseline" forces the
 * portable build (as on a CPU without AVX2+FMA: tests/test_simd_builds.py runs the suite's
 * compiled paths so), "avx2" or unset allows the AVX2+FMA clone where the CPU has it. */
static int simd_allowed = 1;

static int read_simd_env(void)
{
    const char *e = getenv("RCMARM_SIMD");
    if (!e || !*e || !strcmp(e, "avx2"))
        simd_allowed = 1;
    else if (!strcmp(e, "baseline"))
        simd_allowed = 0;
    else {
        PyErr_Format(PyExc_ImportError,
                     "RCMARM_SIMD must be 'baseline' or 'avx2' (or unset), got '%s'", e);
        return -1;
    }
    return 0;
}

/* _set_simd(use_avx2) -> bool: choose the batch kernels (tests compare both); returns the
 * resulting choice (AVX2 only where the CPU has it and RCMARM_SIMD allows it). */
static PyObject *set_simd(PyObject *mod, PyObject *arg)
{
    int want = PyObject_IsTrue(arg);
    if (want < 0)
        return NULL;
    want = want && simd_allowed;
    int avx2 = 0;
#if RCM_AVX2_CLONE
    __builtin_cpu_init();
    avx2 = want && __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
#endif
    simd_avx2 = batch_select(avx2) & fold_select(avx2);
    return PyBool_FromLong(simd_avx2);
}

static PyObject *get_simd(PyObject *mod, PyObject *unused)
{
    return PyUnicode_FromString(simd_avx2 ? "avx2+fma" : "baseline");
}

/* sincos(x) -> (sin, cos) arrays of the kernel above (tests compare it with numpy). */
static PyObject *py_sincos(PyObject *mod, PyObject *arg)
{
    PyArrayObject *a = (PyArrayObject *)PyArray_FROMANY(arg, NPY_DOUBLE, 1, 1, NPY_ARRAY_CARRAY_RO);
    if (!a)
        return NULL;
    npy_intp n = PyArray_DIM(a, 0);
    PyObject *s = PyArray_SimpleNew(1, &n, NPY_DOUBLE), *c = PyArray_SimpleNew(1, &n, NPY_DOUBLE);
    if (!s || !c) {
        Py_XDECREF(s);
        Py_XDECREF(c);
        Py_DECREF(a);
        return NULL;
    }
    const double *x = (const double *)PyArray_DATA(a);
    double *ps = (double *)PyArray_DATA((PyArrayObject *)s),
           *pc = (double *)PyArray_DATA((PyArrayObject *)c);
    for (npy_intp i = 0; i < n; ++i)
        sincos_lanes(x + i, ps + i, pc + i, 1);
    Py_DECREF(a);
    return Py_BuildValue("(NN)", s, c);
}

/* _dls(J, t, sigma0, lambda_max) -> (qd, sigma_min, lambda): the step's DLS solve (tests). */
static PyObject *py_dls(PyObject *mod, PyObject *args)
{
    PyObject *oJ, *ot;
    double sigma0, lambda_max;
    if (!PyArg_ParseTuple(args, "OOdd:_dls", &oJ, &ot, &sigma0, &lambda_max))
        return NULL;
    npy_intp dJ[2] = {-1, -1}, dt[1] = {-1};
    PyArrayObject *J = as_array(oJ, NPY_DOUBLE, 2, dJ, "J");
    if (!J)
        return NULL;
    const int m = (int)PyArray_DIM(J, 0), k = (int)PyArray_DIM(J, 1);
    dt[0] = m;
    PyArrayObject *t = as_array(ot, NPY_DOUBLE, 1, dt, "t");
    if (!t || m > GRAM_MAX) {
        if (t)
            PyErr_SetString(PyExc_ValueError, "_dls: at most 6 rows");
        Py_DECREF(J);
        Py_XDECREF(t);
        return NULL;
    }
    npy_intp dq[1] = {k};
    PyObject *qd = PyArray_SimpleNew(1, dq, NPY_DOUBLE);
    double *work = (double *)malloc(sizeof(double) * (size_t)(GRAM_MAX * (k + GRAM_MAX)));
    double smin = 0.0, lam = 0.0;
    if (qd && work)
        dls_solve(sigma0, lambda_max, (const double *)PyArray_DATA(J), m, k, k,
                  (const double *)PyArray_DATA(t), (double *)PyArray_DATA((PyArrayObject *)qd),
                  &smin, &lam, work);
    free(work);
    Py_DECREF(J);
    Py_DECREF(t);
    if (!qd)
        return NULL;
    if (!work) {
        Py_DECREF(qd);
        return PyErr_NoMemory();
    }
    return Py_BuildValue("(Ndd)", qd, smin, lam);
}

/* _svd_full(B) -> (sig, U, W): the task-priority step's SVD with the complete right factor
 * (tests): B (m x c) = U[:, :p] diag(sig) W[:, :p]^T, W (c x c) orthogonal. */
static PyObject *py_svd_full(PyObject *mod, PyObject *arg)
{
    npy_intp dB[2] = {-1, -1};
    PyArrayObject *B = as_array(arg, NPY_DOUBLE, 2, dB, "B");
    if (!B)
        return NULL;
    const int m = (int)PyArray_DIM(B, 0), c = (int)PyArray_DIM(B, 1), p = m < c ? m : c;
    if (m > 64 || c > 64) {
        Py_DECREF(B);
        PyErr_SetString(PyExc_ValueError, "_svd_full: at most 64 x 64");
        return NULL;
    }
    const int nmax = m > c ? m : c;
    npy_intp ds[1] = {p}, dU[2] = {p, m}, dW[2] = {c, c};
    PyObject *sig = PyArray_SimpleNew(1, ds, NPY_DOUBLE), *U = PyArray_SimpleNew(2, dU, NPY_DOUBLE),
             *W = PyArray_SimpleNew(2, dW, NPY_DOUBLE);
    double *work = (double *)malloc(sizeof(double) * tp_work_size(nmax, nmax));
    if (sig && U && W && work)
        svd_full((const double *)PyArray_DATA(B), m, c, c,
                 (double *)PyArray_DATA((PyArrayObject *)sig),
                 (double *)PyArray_DATA((PyArrayObject *)U),
                 (double *)PyArray_DATA((PyArrayObject *)W), c, work);
    free(work);
    Py_DECREF(B);
    if (!sig || !U || !W || !work) {
        Py_XDECREF(sig);
        Py_XDECREF(U);
        Py_XDECREF(W);
        return work ? NULL : PyErr_NoMemory();
    }
    return Py_BuildValue("(NNN)", sig, U, W); /* U returned as (p, m): its columns as rows */
}

/* _ineq(A, lo, N, qd_prev, qd_des, lb, ub) -> (qd, bind): the rows of a prioritized inequality
 * solved together, tp_ineq (tests): A (m, n), lo (m,), N (n, c) orthonormal columns. */
static PyObject *py_ineq(PyObject *mod, PyObject *args)
{
    PyObject *o[7];
    if (!PyArg_ParseTuple(args, "OOOOOOO:_ineq", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6]))
        return NULL;
    npy_intp dA[2] = {-1, -1}, dl[1] = {-1}, dN[2] = {-1, -1}, dn[1] = {-1};
    PyArrayObject *a[7] = {NULL};
    int ok = (a[0] = as_array(o[0], NPY_DOUBLE, 2, dA, "A")) != NULL;
    if (ok) {
        dl[0] = PyArray_DIM(a[0], 0), dN[0] = dn[0] = PyArray_DIM(a[0], 1);
        ok = (a[1] = as_array(o[1], NPY_DOUBLE, 1, dl, "lo")) != NULL &&
             (a[2] = as_array(o[2], NPY_DOUBLE, 2, dN, "N")) != NULL;
    }
    for (int i = 3; ok && i < 7; ++i)
        ok = (a[i] = as_array(o[i], NPY_DOUBLE, 1, dn, "rates")) != NULL;
    const int m = ok ? (int)dl[0] : 0, n = ok ? (int)dn[0] : 0,
              c = ok ? (int)PyArray_DIM(a[2], 1) : 0;
    if (ok && (c > n || m > 4096 || n > 64)) {
        PyErr_SetString(PyExc_ValueError, "_ineq: N must be n x c with c <= n <= 64, m <= 4096");
        ok = 0;
    }
    PyObject *qd = NULL, *bind = NULL;
    double *w = NULL, *N = NULL;
    int *wi = NULL, *bi = NULL;
    if (ok) {
        npy_intp dq[1] = {n}, db[1] = {m};
        qd = PyArray_SimpleNew(1, dq, NPY_DOUBLE);
        bind = PyArray_SimpleNew(1, db, NPY_BOOL);
        w = (double *)malloc(sizeof(double) * tp_ineq_size(n, m));
        wi = (int *)malloc(sizeof(int) * tp_ineq_isize(n, m));
        bi = (int *)malloc(sizeof(int) * (size_t)(m + 1));
        N = (double *)malloc(sizeof(double) * (size_t)(n * n + 1));
        ok = qd && bind && w && wi && bi && N;
        if (!ok && !PyErr_Occurred())
            PyErr_NoMemory();
    }
    if (ok) {
        const double *Nc = (const double *)PyArray_DATA(a[2]);
        for (int x = 0; x < n; ++x) /* leading dimension n */
            for (int j = 0; j < c; ++j)
                N[x * n + j] = Nc[x * c + j];
        double *q = (double *)PyArray_DATA((PyArrayObject *)qd);
        memcpy(q, PyArray_DATA(a[3]), sizeof(double) * (size_t)n);
        tp_ineq(n, (const double *)PyArray_DATA(a[0]), (const double *)PyArray_DATA(a[1]), m, N,
                c, (const double *)PyArray_DATA(a[4]), (const double *)PyArray_DATA(a[5]),
                (const double *)PyArray_DATA(a[6]), q, bi, w, wi);
        npy_bool *b = (npy_bool *)PyArray_DATA((PyArrayObject *)bind);
        for (int i = 0; i < m; ++i)
            b[i] = (npy_bool)(bi[i] != 0);
    }
    free(w);
    free(wi);
    free(bi);
    free(N);
    for (int i = 0; i < 7; ++i)
        Py_XDECREF(a[i]);
    if (!ok) {
        Py_XDECREF(qd);
        Py_XDECREF(bind);
        return NULL;
    }
    return Py_BuildValue("(NN)", qd, bind);
}

static PyMethodDef module_methods[] = {
    {"_svd_full", py_svd_full, METH_O,
     "_svd_full(B) -> (sig, Ut, W): the task-priority step's SVD, B = Ut.T diag(sig) "
     "W[:, :p].T (tests)."},
    {"_ineq", py_ineq, METH_VARARGS,
     "_ineq(A, lo, N, qd_prev, qd_des, lb, ub) -> (qd, bind): a level of prioritized "
     "inequalities solved together (tests)."},
    {"_dls", py_dls, METH_VARARGS,
     "_dls(J, t, sigma0, lambda_max) -> (qd, sigma_min, lambda): the step's DLS (tests)."},
    {"set_errors", set_errors, METH_VARARGS,
     "set_errors(ConfigurationError, FrameNotFoundError, ControlError): the exception classes."},
    {"_set_simd", set_simd, METH_O, "_set_simd(use_avx2) -> bool (tests and benchmarks)."},
    {"simd", get_simd, METH_NOARGS, "simd() -> 'avx2+fma' or 'baseline': the batch kernels."},
    {"_sincos", py_sincos, METH_O, "_sincos(x) -> (sin x, cos x) with the FK's kernel (tests)."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef core_module = {
    PyModuleDef_HEAD_INIT, "_core",
    "rcmarm's compiled kinematics and resolved-rates kernels (see docs/performance.md).", -1,
    module_methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__core(void)
{
    import_array();
    if (PyType_Ready(&ModelType) < 0 || PyType_Ready(&SSType) < 0 ||
        PyType_Ready(&MeshTreeType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&core_module);
    if (!m)
        return NULL;
    /* Until set_errors runs, errors are the builtins the rcmarm classes derive from. */
    if (!ConfigurationError) {
        Py_INCREF(PyExc_ValueError);
        ConfigurationError = PyExc_ValueError;
        Py_INCREF(PyExc_KeyError);
        FrameNotFoundError = PyExc_KeyError;
        Py_INCREF(PyExc_ValueError);
        ControlError = PyExc_ValueError;
    }
    Py_INCREF(&ModelType);
    Py_INCREF(&SSType);
    Py_INCREF(&MeshTreeType);
    if (PyModule_AddObject(m, "Model", (PyObject *)&ModelType) < 0 ||
        PyModule_AddObject(m, "StackStep", (PyObject *)&SSType) < 0 ||
        PyModule_AddObject(m, "MeshTree", (PyObject *)&MeshTreeType) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    { /* TASK_TYPES: {type_name: code} of the compiled task types (TASK_TABLE's rows) */
        PyObject *types = PyDict_New();
        int ok = types != NULL;
        for (int i = 0; ok && i < N_TASK_TYPES; ++i) {
            PyObject *code = PyLong_FromLong(i);
            ok = code && PyDict_SetItemString(types, TASK_TABLE[i].name, code) == 0;
            Py_XDECREF(code);
        }
        if (!ok || PyModule_AddObject(m, "TASK_TYPES", types) < 0) {
            Py_XDECREF(types);
            Py_DECREF(m);
            return NULL;
        }
    }
    /* The kernels' own tolerances and status order, read by the Python side (one source). */
    if (PyModule_AddObject(m, "CONSTANTS",
                           Py_BuildValue("{sdsdsdsd}", "so3_small_angle", SO3_SMALL,
                                         "so3_near_pi", SO3_NEAR_PI, "tiny", TINY, "parallel",
                                         PARALLEL)) < 0 ||
        PyModule_AddObject(m, "LIMIT_TOL", PyFloat_FromDouble(LIMIT_TOL)) < 0 ||
        PyModule_AddObject(m, "RATE_TOL", PyFloat_FromDouble(RATE_TOL)) < 0 ||
        PyModule_AddObject(m, "STEP_STATUSES", Py_BuildValue("(ssss)", "converged", "moving",
                                                             "limited", "stalled")) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    PyObject *r = read_simd_env() < 0 ? NULL : set_simd(m, Py_True);
    if (!r) {
        Py_DECREF(m);
        return NULL;
    }
    Py_DECREF(r);
    return m;
}
