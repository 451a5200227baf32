/*
 * rcmarm._core: the model (the Model type).
 *
 * The kinematic model in C (KinematicTree arrays and the joint coupling: model/tree.py,
 * model/coupling.py): its set-up, the plans (which frames to evaluate), the input checks the
 * other units share, and the single calls pose, fk_all, poses, jacobian (GIL held, per-object
 * scratch). The batches are in batch.c, the workspace fold in fold.c; the kernels in
 * kinematics.h.
 */
#include "kinematics.h"

void plan_free(Plan *p)
{
    if (p) {
        free(p->fr);
        p->fr = NULL;
    }
}

/* Build the plan of the frames `sel` (and all their ancestors). One block holds the arrays. */
int plan_build(const ModelObject *m, const int *sel, int nsel, Plan *pl)
{
    int nf = m->nf, n = m->n;
    int *mark = (int *)calloc((size_t)(nf + n + 1), sizeof(int));
    int *block = (int *)malloc(sizeof(int) * (size_t)(3 * nf + n + 1));
    if (!mark || !block) {
        free(mark);
        free(block);
        PyErr_NoMemory();
        return -1;
    }
    for (int k = 0; k < nsel; ++k)
        for (int f = sel[k]; f >= 0 && !mark[f]; f = m->fr[f].parent)
            mark[f] = 1;
    int *slot = block + 2 * nf, *trig = block + 3 * nf;
    int *tmark = mark + nf;
    int cnt = 0, nt = 0;
    for (int i = 0; i < nf; ++i) {
        slot[i] = -1;
        if (!mark[i])
            continue;
        const Frame *F = &m->fr[i];
        slot[i] = cnt;
        block[cnt] = i;
        block[nf + cnt] = F->parent >= 0 ? slot[F->parent] : -1;
        ++cnt;
        if (F->kind >= J_REV_X && F->kind <= J_REV && F->reuse && !tmark[F->src]) {
            tmark[F->src] = 1;
            trig[nt++] = F->src;
        }
    }
    free(mark);
    pl->nfr = cnt;
    pl->fr = block;
    pl->ps = block + nf;
    pl->ntrig = nt;
    pl->trig = trig;
    return 0;
}

const Plan *chain_plan(ModelObject *m, int f)
{
    if (!m->chain[f]) {
        Plan *p = (Plan *)calloc(1, sizeof(Plan));
        if (!p) {
            PyErr_NoMemory();
            return NULL;
        }
        if (plan_build(m, &f, 1, p) < 0) {
            free(p);
            return NULL;
        }
        m->chain[f] = p;
    }
    return m->chain[f];
}
/* ---------------------------------------------------------------- input validation */

/* Read q (any sequence of n numbers) into dst, as Robot.check_q: 0, or -1 with the error. */
int read_q(const ModelObject *m, PyObject *obj, double *dst)
{
    PyArrayObject *a;
    int owned = 0;
    if (PyArray_Check(obj) && PyArray_TYPE((PyArrayObject *)obj) == NPY_DOUBLE &&
        PyArray_ISNOTSWAPPED((PyArrayObject *)obj) && PyArray_ISALIGNED((PyArrayObject *)obj)) {
        a = (PyArrayObject *)obj;
    } else {
        a = (PyArrayObject *)PyArray_FROMANY(obj, NPY_DOUBLE, 0, 0,
                                             NPY_ARRAY_ALIGNED | NPY_ARRAY_FORCECAST);
        if (!a) {
            if (PyErr_ExceptionMatches(PyExc_TypeError) ||
                PyErr_ExceptionMatches(PyExc_ValueError)) {
                PyErr_Clear();
                PyErr_Format(ConfigurationError, "q must be %d numbers, got %R", m->n, obj);
            }
            return -1;
        }
        owned = 1;
    }
    if (PyArray_NDIM(a) != 1 || PyArray_DIM(a, 0) != m->n) {
        int nd = PyArray_NDIM(a);
        PyObject *shape = PyTuple_New(nd);
        if (shape) {
            for (int i = 0; i < nd; ++i)
                PyTuple_SET_ITEM(shape, i, PyLong_FromSsize_t(PyArray_DIM(a, i)));
            PyErr_Format(ConfigurationError, "%U%R", m->shape_msg, shape);
            Py_DECREF(shape);
        }
        if (owned)
            Py_DECREF(a);
        return -1;
    }
    const char *data = PyArray_BYTES(a);
    const npy_intp st = PyArray_STRIDE(a, 0);
    int bad = 0;
    for (int i = 0; i < m->n; ++i) {
        const double v = *(const double *)(data + i * st);
        dst[i] = v;
        bad |= !isfinite(v);
    }
    if (owned)
        Py_DECREF(a);
    if (bad) {
        PyObject *names = PyList_New(0);
        if (!names)
            return -1;
        for (int i = 0; i < m->n; ++i)
            if (!isfinite(dst[i]))
                PyList_Append(names, PyTuple_GET_ITEM(m->joint_names, i));
        PyObject *sep = PyUnicode_FromString(", ");
        PyObject *joined = sep ? PyUnicode_Join(sep, names) : NULL;
        if (joined)
            PyErr_Format(ConfigurationError, "q holds NaN or inf for joint(s) %U", joined);
        Py_XDECREF(joined);
        Py_XDECREF(sep);
        Py_DECREF(names);
        return -1;
    }
    return 0;
}

/* A frame index (Python int) in range, or -1 with FrameNotFoundError. */
int read_frame(const ModelObject *m, PyObject *obj)
{
    long f = PyLong_AsLong(obj);
    if (f == -1 && PyErr_Occurred()) {
        PyErr_Clear();
        f = -1;
    }
    if (f < 0 || f >= m->nf) {
        PyObject *name = PyObject_Str(obj);
        if (!name)
            return -1;
        PyObject *e = PyObject_CallFunctionObjArgs(FrameNotFoundError, name, m->frame_names,
                                                   NULL);
        Py_DECREF(name);
        if (e) {
            PyErr_SetObject((PyObject *)Py_TYPE(e), e);
            Py_DECREF(e);
        }
        return -1;
    }
    return (int)f;
}

/* A point (3 finite numbers) for jacobian, or -1 with ConfigurationError. */
int read_point(PyObject *obj, double *pt)
{
    PyArrayObject *a = (PyArrayObject *)PyArray_FROMANY(obj, NPY_DOUBLE, 0, 0,
                                                        NPY_ARRAY_ALIGNED | NPY_ARRAY_FORCECAST);
    int ok = 0;
    if (!a) {
        if (!(PyErr_ExceptionMatches(PyExc_TypeError) ||
              PyErr_ExceptionMatches(PyExc_ValueError)))
            return -1;
        PyErr_Clear();
    } else {
        if (PyArray_NDIM(a) == 1 && PyArray_DIM(a, 0) == 3) {
            ok = 1;
            for (int i = 0; i < 3; ++i) {
                pt[i] = *(double *)PyArray_GETPTR1(a, i);
                ok &= isfinite(pt[i]) != 0;
            }
        }
        Py_DECREF(a);
    }
    if (!ok) {
        PyErr_Format(ConfigurationError, "point must be 3 finite numbers, got %R", obj);
        return -1;
    }
    return 0;
}

/* ---------------------------------------------------------------- the Model type */

/* A contiguous array of the given type and shape (d < 0: any), new reference, or NULL. */
PyArrayObject *as_array(PyObject *obj, int type, int nd, const npy_intp *dims,
                               const char *what)
{
    PyArrayObject *a = (PyArrayObject *)PyArray_FROMANY(obj, type, nd, nd,
                                                        NPY_ARRAY_CARRAY_RO | NPY_ARRAY_FORCECAST);
    if (!a)
        return NULL;
    for (int i = 0; i < nd; ++i)
        if (dims[i] >= 0 && PyArray_DIM(a, i) != dims[i]) {
            PyErr_Format(PyExc_ValueError, "_core.Model: %s has the wrong shape", what);
            Py_DECREF(a);
            return NULL;
        }
    return a;
}

static void Model_clear_data(ModelObject *self)
{
    if (self->chain) {
        for (int i = 0; i < self->nf; ++i)
            if (self->chain[i]) {
                plan_free(self->chain[i]);
                free(self->chain[i]);
            }
        free(self->chain);
        self->chain = NULL;
    }
    plan_free(&self->all);
    free(self->fr);
    self->fr = NULL;
    free(self->tsrc);
    self->tsrc = NULL;
    free(self->tmul);
    self->tmul = NULL;
    free(self->scr);
    self->scr = NULL;
    Py_CLEAR(self->joint_names);
    Py_CLEAR(self->frame_names);
    Py_CLEAR(self->shape_msg);
}

static void Model_dealloc(ModelObject *self)
{
    Model_clear_data(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* Model(parent, jtype, X0, axis, qidx, source, multiplier, offset, joint_names, frame_names,
 * A=None): the KinematicTree arrays and the Coupling (source, multiplier, b), copied into C
 * structs. A URDF joint with source -1 is driven by several actuated joints: its row of A
 * (n_urdf x n, then required) gives the terms (its non-zero entries). */
static int Model_init(ModelObject *self, PyObject *args, PyObject *kwds)
{
    PyObject *o_parent, *o_jtype, *o_X0, *o_axis, *o_qidx, *o_src, *o_mult, *o_off, *jn, *fn;
    PyObject *o_A = Py_None;
    static char *kwlist[] = {"parent", "jtype", "X0", "axis", "qidx", "source", "multiplier",
                             "offset", "joint_names", "frame_names", "A", NULL};
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OOOOOOOOO!O!|O:Model", kwlist, &o_parent,
                                     &o_jtype, &o_X0, &o_axis, &o_qidx, &o_src, &o_mult, &o_off,
                                     &PyTuple_Type, &jn, &PyTuple_Type, &fn, &o_A))
        return -1;
    Model_clear_data(self);
    const npy_intp nf = PyTuple_GET_SIZE(fn), n = PyTuple_GET_SIZE(jn);
    PyArrayObject *parent = NULL, *jtype = NULL, *X0 = NULL, *axis = NULL, *qidx = NULL,
                  *src = NULL, *mult = NULL, *off = NULL, *Am = NULL;
    int rc = -1;
    npy_intp d1[1] = {nf}, d3[3] = {nf, 4, 4}, d2[2] = {nf, 3}, du[1] = {-1};
    if (nf < 1) {
        PyErr_SetString(PyExc_ValueError, "_core.Model: a model needs a root frame");
        return -1;
    }
    if (!(parent = as_array(o_parent, NPY_INT64, 1, d1, "parent")) ||
        !(jtype = as_array(o_jtype, NPY_INT64, 1, d1, "jtype")) ||
        !(X0 = as_array(o_X0, NPY_DOUBLE, 3, d3, "X0")) ||
        !(axis = as_array(o_axis, NPY_DOUBLE, 2, d2, "axis")) ||
        !(qidx = as_array(o_qidx, NPY_INT64, 1, d1, "qidx")) ||
        !(src = as_array(o_src, NPY_INT64, 1, du, "source")))
        goto done;
    const npy_intp nu = PyArray_DIM(src, 0);
    du[0] = nu;
    if (!(mult = as_array(o_mult, NPY_DOUBLE, 1, du, "multiplier")) ||
        !(off = as_array(o_off, NPY_DOUBLE, 1, du, "offset")))
        goto done;
    if (o_A != Py_None) {
        const npy_intp dA[2] = {nu, n};
        if (!(Am = as_array(o_A, NPY_DOUBLE, 2, dA, "A")))
            goto done;
    }
    self->nf = (int)nf;
    self->nu = (int)nu;
    self->n = (int)n;
    self->fr = (Frame *)calloc((size_t)nf, sizeof(Frame));
    self->chain = (Plan **)calloc((size_t)nf, sizeof(Plan *));
    if (!self->fr || !self->chain) {
        PyErr_NoMemory();
        goto done;
    }
    const int64_t *P = (const int64_t *)PyArray_DATA(parent),
                  *JT = (const int64_t *)PyArray_DATA(jtype),
                  *QI = (const int64_t *)PyArray_DATA(qidx),
                  *SR = (const int64_t *)PyArray_DATA(src);
    const double *X = (const double *)PyArray_DATA(X0), *U = (const double *)PyArray_DATA(axis),
                 *MU = (const double *)PyArray_DATA(mult), *OF = (const double *)PyArray_DATA(off);
    const double *AM = Am ? (const double *)PyArray_DATA(Am) : NULL;
    npy_intp nterms = 0; /* the non-zero entries of the multi-source rows of A */
    for (npy_intp i = 0; i < nu; ++i) {
        if (SR[i] == -1 && AM) {
            for (npy_intp a = 0; a < n; ++a)
                nterms += AM[i * n + a] != 0.0;
            continue;
        }
        if (SR[i] < 0 || SR[i] >= n) {
            PyErr_SetString(PyExc_ValueError, SR[i] == -1
                                ? "_core.Model: a multi-source joint (source -1) needs A"
                                : "_core.Model: coupling source out of range");
            goto done;
        }
    }
    if (nterms) {
        self->tsrc = (int *)malloc(sizeof(int) * (size_t)nterms);
        self->tmul = (double *)malloc(sizeof(double) * (size_t)nterms);
        if (!self->tsrc || !self->tmul) {
            PyErr_NoMemory();
            goto done;
        }
    }
    int nt_used = 0;
    for (npy_intp i = 0; i < nf; ++i) {
        Frame *F = &self->fr[i];
        F->parent = (int)P[i];
        if ((i == 0) != (P[i] < 0) || P[i] >= i) {
            PyErr_SetString(PyExc_ValueError, "_core.Model: frames must be in tree order "
                                              "(root first, every parent before its children)");
            goto done;
        }
        const double *Xi = X + 16 * i;
        for (int r = 0; r < 3; ++r) {
            for (int c = 0; c < 3; ++c)
                F->R0[3 * r + c] = Xi[4 * r + c];
            F->p0[r] = Xi[4 * r + 3];
            F->u[r] = U[3 * i + r];
        }
        F->r0_identity = 1;
        for (int k = 0; k < 9; ++k)
            F->r0_identity &= F->R0[k] == ((k % 4 == 0) ? 1.0 : 0.0);
        F->qu = (int)QI[i];
        F->src = -1;
        F->mult = 1.0;
        F->kind = J_FIXED;
        if (JT[i] == 0 || QI[i] < 0)
            continue;
        if (QI[i] >= nu || (JT[i] != 1 && JT[i] != 2)) {
            PyErr_SetString(PyExc_ValueError, "_core.Model: bad joint type or index");
            goto done;
        }
        F->src = (int)SR[QI[i]];
        F->mult = MU[QI[i]];
        F->off = OF[QI[i]];
        if (F->src < 0) { /* several sources: the terms of its row of A */
            F->t0 = nt_used;
            F->mult = 0.0;
            for (npy_intp a = 0; a < n; ++a) {
                const double v = AM[QI[i] * n + a];
                if (v != 0.0) {
                    self->tsrc[nt_used] = (int)a;
                    self->tmul[nt_used++] = v;
                }
            }
            F->nterm = nt_used - F->t0;
            if (!F->nterm) { /* every multiplier 0: a constant joint, as source 0 times 0 */
                F->src = 0;
            }
        }
        for (int r = 0; r < 3; ++r)
            F->a0[r] = F->R0[3 * r] * F->u[0] + F->R0[3 * r + 1] * F->u[1] +
                       F->R0[3 * r + 2] * F->u[2];
        if (JT[i] == 2) {
            F->kind = J_PRISM;
            continue;
        }
        /* Revolute: an axis +-e_a (CAD noise below AXIS_SNAP ignored) takes the 2-column
         * update; any other axis Rodrigues with K = [u x] and K^2 premultiplied by R0. */
        F->kind = J_REV;
        for (int a = 0; a < 3; ++a) {
            const int b = (a + 1) % 3, c = (a + 2) % 3;
            if (fabs(F->u[a]) == 1.0 && fabs(F->u[b]) <= AXIS_SNAP && fabs(F->u[c]) <= AXIS_SNAP) {
                F->kind = J_REV_X + a;
                F->axsgn = F->u[a] > 0 ? 1.0 : -1.0;
            }
        }
        F->reuse = !F->nterm && (F->mult == 1.0 || F->mult == -1.0) && F->off == 0.0;
        F->ssgn = (F->kind == J_REV ? 1.0 : F->axsgn) * F->mult;
        if (F->kind == J_REV) {
            const double *u = F->u;
            const double K[9] = {0.0, -u[2], u[1], u[2], 0.0, -u[0], -u[1], u[0], 0.0};
            double K2[9];
            for (int r = 0; r < 3; ++r)
                for (int c = 0; c < 3; ++c)
                    K2[3 * r + c] = K[3 * r] * K[c] + K[3 * r + 1] * K[3 + c] +
                                    K[3 * r + 2] * K[6 + c];
            for (int r = 0; r < 3; ++r)
                for (int c = 0; c < 3; ++c) {
                    F->A[3 * r + c] = F->R0[3 * r] * K[c] + F->R0[3 * r + 1] * K[3 + c] +
                                      F->R0[3 * r + 2] * K[6 + c];
                    F->B[3 * r + c] = F->R0[3 * r] * K2[c] + F->R0[3 * r + 1] * K2[3 + c] +
                                      F->R0[3 * r + 2] * K2[6 + c];
                }
        }
    }
    {
        int *sel = (int *)malloc(sizeof(int) * (size_t)nf);
        if (!sel) {
            PyErr_NoMemory();
            goto done;
        }
        for (int i = 0; i < nf; ++i)
            sel[i] = i;
        int r = plan_build(self, sel, (int)nf, &self->all);
        free(sel);
        if (r < 0)
            goto done;
    }
    /* Scratch of the single calls: poses of every frame, q, sin/cos, a 6 x n Jacobian. */
    self->scr = (double *)malloc(sizeof(double) * (size_t)(12 * nf + 3 * n + 6 * n + 1));
    if (!self->scr) {
        PyErr_NoMemory();
        goto done;
    }
    self->scr_T = self->scr;
    self->scr_q = self->scr_T + 12 * nf;
    self->scr_ts = self->scr_q + n;
    self->scr_tc = self->scr_ts + n;
    self->scr_J = self->scr_tc + n;
    Py_INCREF(jn);
    self->joint_names = jn;
    Py_INCREF(fn);
    self->frame_names = fn;
    {
        PyObject *sep = PyUnicode_FromString(", ");
        PyObject *joined = sep ? PyUnicode_Join(sep, jn) : NULL;
        if (joined)
            self->shape_msg = PyUnicode_FromFormat(
                "expected q of shape (%d,) for the joints %U; got shape ", (int)n, joined);
        Py_XDECREF(sep);
        Py_XDECREF(joined);
        if (!self->shape_msg)
            goto done;
    }
    rc = 0;
done:
    Py_XDECREF(parent);
    Py_XDECREF(jtype);
    Py_XDECREF(X0);
    Py_XDECREF(axis);
    Py_XDECREF(qidx);
    Py_XDECREF(src);
    Py_XDECREF(mult);
    Py_XDECREF(off);
    Py_XDECREF(Am);
    if (rc < 0)
        Model_clear_data(self);
    return rc;
}

int check_ready(const ModelObject *self)
{
    if (!self->fr) {
        PyErr_SetString(PyExc_RuntimeError, "_core.Model is not initialized");
        return -1;
    }
    return 0;
}

/* pose(q, frame) -> (4, 4): X_base_frame (eqs. 3-6), evaluating the frame's chain only. */
static PyObject *Model_pose(ModelObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "pose(q, frame) takes 2 arguments");
        return NULL;
    }
    if (check_ready(self) < 0 || read_q(self, args[0], self->scr_q) < 0)
        return NULL;
    const int f = read_frame(self, args[1]);
    if (f < 0)
        return NULL;
    const Plan *pl = chain_plan(self, f);
    if (!pl)
        return NULL;
    fk_lanes(self, pl, self->scr_q, self->scr_T, self->scr_ts, self->scr_tc, 1);
    npy_intp dims[2] = {4, 4};
    PyObject *out = PyArray_SimpleNew(2, dims, NPY_DOUBLE);
    if (out)
        write_pose(self->scr_T + 12 * (pl->nfr - 1), (double *)PyArray_DATA((PyArrayObject *)out));
    return out;
}

/* fk_all(q) -> (n_frames, 4, 4). */
static PyObject *Model_fk_all(ModelObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 1) {
        PyErr_SetString(PyExc_TypeError, "fk_all(q) takes 1 argument");
        return NULL;
    }
    if (check_ready(self) < 0 || read_q(self, args[0], self->scr_q) < 0)
        return NULL;
    fk_lanes(self, &self->all, self->scr_q, self->scr_T, self->scr_ts, self->scr_tc, 1);
    npy_intp dims[3] = {self->nf, 4, 4};
    PyObject *out = PyArray_SimpleNew(3, dims, NPY_DOUBLE);
    if (out) {
        double *X = (double *)PyArray_DATA((PyArrayObject *)out);
        for (int i = 0; i < self->nf; ++i)
            write_pose(self->scr_T + 12 * i, X + 16 * i);
    }
    return out;
}

/* poses(q, frames) -> (k, 4, 4) for a sequence of frame indices (one FK of their chains). */
static PyObject *Model_poses(ModelObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "poses(q, frames) takes 2 arguments");
        return NULL;
    }
    if (check_ready(self) < 0 || read_q(self, args[0], self->scr_q) < 0)
        return NULL;
    PyObject *seq = PySequence_Fast(args[1], "frames must be a sequence of frame indices");
    if (!seq)
        return NULL;
    const Py_ssize_t k = PySequence_Fast_GET_SIZE(seq);
    npy_intp dims[3] = {k, 4, 4};
    PyObject *out = NULL;
    int *sel = (int *)malloc(sizeof(int) * (size_t)(k + 1));
    if (!sel) {
        PyErr_NoMemory();
        goto done;
    }
    for (Py_ssize_t i = 0; i < k; ++i)
        if ((sel[i] = read_frame(self, PySequence_Fast_GET_ITEM(seq, i))) < 0)
            goto done;
    /* The frames' chains overlap (the simulation asks for the end effector, the driven frame and
     * the RCM): FK of every frame is as cheap as planning their union. */
    fk_lanes(self, &self->all, self->scr_q, self->scr_T, self->scr_ts, self->scr_tc, 1);
    out = PyArray_SimpleNew(3, dims, NPY_DOUBLE);
    if (out) {
        double *X = (double *)PyArray_DATA((PyArrayObject *)out);
        for (Py_ssize_t i = 0; i < k; ++i)
            write_pose(self->scr_T + 12 * sel[i], X + 16 * i);
    }
done:
    free(sel);
    Py_DECREF(seq);
    return out;
}

/* jacobian(q, frame, point) -> (6, n): rows [v; w], base frame, coupling applied. */
static PyObject *Model_jacobian(ModelObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "jacobian(q, frame, point) takes 3 arguments");
        return NULL;
    }
    if (check_ready(self) < 0 || read_q(self, args[0], self->scr_q) < 0)
        return NULL;
    const int f = read_frame(self, args[1]);
    if (f < 0)
        return NULL;
    double pt[3];
    const int has_pt = args[2] != Py_None;
    if (has_pt && read_point(args[2], pt) < 0)
        return NULL;
    const Plan *pl = chain_plan(self, f);
    if (!pl)
        return NULL;
    npy_intp dims[2] = {6, self->n};
    PyObject *out = PyArray_SimpleNew(2, dims, NPY_DOUBLE);
    if (!out)
        return NULL;
    fk_lanes(self, pl, self->scr_q, self->scr_T, self->scr_ts, self->scr_tc, 1);
    jac_lanes(self, pl, self->scr_T, NULL, pl->nfr, pl->nfr - 1, has_pt ? pt : NULL,
              (double *)PyArray_DATA((PyArrayObject *)out), 1);
    return out;
}

int read_doubles(PyObject *obj, int n, double *dst, const char *what)
{
    npy_intp d[1] = {n};
    PyArrayObject *a = as_array(obj, NPY_DOUBLE, 1, d, what);
    if (!a)
        return -1;
    memcpy(dst, PyArray_DATA(a), sizeof(double) * (size_t)n);
    Py_DECREF(a);
    return 0;
}

/* Read X_ref as a 4x4 of finite numbers, or ControlError. */
int read_target(PyObject *obj, double *X)
{
    PyArrayObject *a;
    if (PyArray_Check(obj) && PyArray_TYPE((PyArrayObject *)obj) == NPY_DOUBLE &&
        PyArray_ISNOTSWAPPED((PyArrayObject *)obj) && PyArray_ISALIGNED((PyArrayObject *)obj)) {
        a = (PyArrayObject *)obj; /* the common case: read in place */
        Py_INCREF(a);
    } else {
        a = (PyArrayObject *)PyArray_FROMANY(obj, NPY_DOUBLE, 0, 0,
                                             NPY_ARRAY_ALIGNED | NPY_ARRAY_FORCECAST);
    }
    if (!a) {
        if (PyErr_ExceptionMatches(PyExc_TypeError) ||
            PyErr_ExceptionMatches(PyExc_ValueError)) {
            PyErr_Clear();
            PyErr_Format(ControlError, "target must be a 4x4 pose, got %R", obj);
        }
        return -1;
    }
    if (PyArray_NDIM(a) != 2 || PyArray_DIM(a, 0) != 4 || PyArray_DIM(a, 1) != 4) {
        PyObject *shape = PyObject_GetAttrString((PyObject *)a, "shape");
        if (shape) {
            PyErr_Format(ControlError, "target must be a 4x4 pose, got shape %R", shape);
            Py_DECREF(shape);
        }
        Py_DECREF(a);
        return -1;
    }
    int bad = 0;
    for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 4; ++j) {
            X[4 * i + j] = *(double *)PyArray_GETPTR2(a, i, j);
            bad |= !isfinite(X[4 * i + j]);
        }
    Py_DECREF(a);
    if (bad) {
        PyErr_SetString(ControlError, "target pose holds NaN or inf");
        return -1;
    }
    return 0;
}

static PyObject *Model_get_n(ModelObject *self, void *closure)
{
    return PyLong_FromLong(self->n);
}
static PyObject *Model_get_nf(ModelObject *self, void *closure)
{
    return PyLong_FromLong(self->nf);
}

static PyMethodDef Model_methods[] = {
    {"pose", (PyCFunction)(void (*)(void))Model_pose, METH_FASTCALL,
     "pose(q, frame) -> (4, 4) pose of frame (index) in the base frame."},
    {"fk_all", (PyCFunction)(void (*)(void))Model_fk_all, METH_FASTCALL,
     "fk_all(q) -> (n_frames, 4, 4) poses of every frame."},
    {"poses", (PyCFunction)(void (*)(void))Model_poses, METH_FASTCALL,
     "poses(q, frames) -> (len(frames), 4, 4)."},
    {"jacobian", (PyCFunction)(void (*)(void))Model_jacobian, METH_FASTCALL,
     "jacobian(q, frame, point) -> (6, n) coupled geometric Jacobian, rows [v; w]; point: None "
     "or 3 coordinates in the frame."},
    {"fk_rows", (PyCFunction)(void (*)(void))Model_fk_rows, METH_FASTCALL,
     "fk_rows(Q, frames, out): poses (N, len(frames), 4, 4) of the rows of Q (float64, any "
     "strides) into out (C-contiguous); one thread, releases the GIL."},
    {"jacobian_rows", (PyCFunction)(void (*)(void))Model_jacobian_rows, METH_FASTCALL,
     "jacobian_rows(Q, frame, out): Jacobians (N, 6, n) into out; one thread, releases the "
     "GIL."},
    {"fold_rows", (PyCFunction)Model_fold_rows, METH_VARARGS,
     "fold_rows(Q, U, frame, origin, inv_res, shape, approach, edge, bounded, grid, sigma"
     "[, sampled]) -> outside: the workspace study's per-sample fold of the frame's "
     "poses into the grids (rcmarm.study.workspace); one thread, releases the GIL."},
    {NULL, NULL, 0, NULL}};

static PyGetSetDef Model_getset[] = {
    {"n", (getter)Model_get_n, NULL, "number of actuated joints", NULL},
    {"n_frames", (getter)Model_get_nf, NULL, "number of frames", NULL},
    {NULL, NULL, NULL, NULL, NULL}};

PyTypeObject ModelType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "rcmarm._core.Model",
    .tp_basicsize = sizeof(ModelObject),
    .tp_dealloc = (destructor)Model_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_BASETYPE,
    .tp_doc = "The kinematic model in C: KinematicTree arrays and the joint coupling.",
    .tp_methods = Model_methods,
    .tp_getset = Model_getset,
    .tp_init = (initproc)Model_init,
    .tp_new = PyType_GenericNew,
};

