/*
 * rcmarm._core: the resolved-rates step (the Stepper type).
 *
 * ResolvedRates._step_reference with the DLS solver, fused: twist (eqs. 16-20, twist.c),
 * damped least squares (eq. 21, linalg.c), limits, integration (eq. 23).
 */
#include "kinematics.h"
#include "linalg.h"
#include "twist.h"

enum { MODE_POSE6 = 0, MODE_CART5 = 1 }; /* spherical / full / cartesian6, and cartesian5 */
enum { ST_CONVERGED = 0, ST_MOVING, ST_LIMITED, ST_STALLED }; /* _core.STEP_STATUSES order */

typedef struct {
    PyObject_HEAD
    ModelObject *model;
    int kind, frame, k;
    int *joints;                  /* (k,) actuated joints the mode moves */
    double *lower, *upper, *vlim; /* (n,) */
    double dt, v_max, w_max, p_eps, theta_eps, n_t, n_r, sigma0, lambda_max, min_depth;
    int ins;                      /* insertion joint, -1: no depth bound */
    double ins_axis[3], car_axis[3];
    Plan plan;
    int s_frame, s_rcm, s_car, s_ins, s_wr; /* slots in the plan */
    int *jchain, njchain;         /* slots of the driven frame's chain */
    double *scr;
} StepperObject;

static int linear_velocity(const StepperObject *s, const double *pe, double *v)
{
    return sat_zone(pe, s->p_eps, s->n_t, s->v_max, s->dt, v);
}

static int angular_velocity(const StepperObject *s, const double *rv, double *w)
{
    return sat_zone(rv, s->theta_eps, s->n_r, s->w_max, s->dt, w);
}

/* ---------------------------------------------------------------- the step */

static void Stepper_dealloc(StepperObject *self)
{
    Py_CLEAR(self->model);
    free(self->joints);
    free(self->lower);
    free(self->jchain);
    free(self->scr);
    plan_free(&self->plan);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* Stepper(model, kind, frame, joints, lower, upper, velocity, params, ins, ins_frame,
 *         wrist_frame, rcm_frame, car_frame, ins_axis, car_axis)
 * params = (dt, v_max, w_max, p_eps, theta_eps, n_t, n_r, sigma0, lambda_max, min_depth). */
static int Stepper_init(StepperObject *self, PyObject *args, PyObject *kwds)
{
    ModelObject *model;
    int kind, frame, ins, ins_frame, wrist_frame, rcm_frame, car_frame;
    PyObject *o_joints, *o_lo, *o_hi, *o_vel, *o_ia, *o_ca;
    double *prm[10] = {&self->dt, &self->v_max, &self->w_max, &self->p_eps, &self->theta_eps,
                       &self->n_t, &self->n_r, &self->sigma0, &self->lambda_max,
                       &self->min_depth};
    if (!PyArg_ParseTuple(args, "O!iiOOOO(dddddddddd)iiiiiOO:Stepper", &ModelType, &model, &kind,
                          &frame, &o_joints, &o_lo, &o_hi, &o_vel, prm[0], prm[1], prm[2],
                          prm[3], prm[4], prm[5], prm[6], prm[7], prm[8], prm[9], &ins,
                          &ins_frame, &wrist_frame, &rcm_frame, &car_frame, &o_ia, &o_ca))
        return -1;
    if (check_ready(model) < 0)
        return -1;
    const int n = model->n, nf = model->nf;
    if (kind != MODE_POSE6 && kind != MODE_CART5) {
        PyErr_SetString(PyExc_ValueError, "Stepper: unknown mode kind");
        return -1;
    }
    const int frames[5] = {frame, rcm_frame, car_frame, ins_frame, wrist_frame};
    for (int i = 0; i < 5; ++i)
        if (frames[i] < 0 || frames[i] >= nf) {
            PyErr_SetString(PyExc_ValueError, "Stepper: frame index out of range");
            return -1;
        }
    if (ins >= n) {
        PyErr_SetString(PyExc_ValueError, "Stepper: insertion joint out of range");
        return -1;
    }
    npy_intp dk[1] = {-1};
    PyArrayObject *ja = as_array(o_joints, NPY_INT64, 1, dk, "joints");
    if (!ja)
        return -1;
    self->k = (int)PyArray_DIM(ja, 0);
    free(self->joints);
    self->joints = (int *)malloc(sizeof(int) * (size_t)(self->k + 1));
    free(self->lower);
    self->lower = (double *)malloc(sizeof(double) * (size_t)(3 * n + 1));
    if (!self->joints || !self->lower) {
        Py_DECREF(ja);
        PyErr_NoMemory();
        return -1;
    }
    for (int i = 0; i < self->k; ++i) {
        const int64_t j = ((const int64_t *)PyArray_DATA(ja))[i];
        if (j < 0 || j >= n) {
            Py_DECREF(ja);
            PyErr_SetString(PyExc_ValueError, "Stepper: joint index out of range");
            return -1;
        }
        self->joints[i] = (int)j;
    }
    Py_DECREF(ja);
    self->upper = self->lower + n;
    self->vlim = self->upper + n;
    if (read_doubles(o_lo, n, self->lower, "lower") < 0 ||
        read_doubles(o_hi, n, self->upper, "upper") < 0 ||
        read_doubles(o_vel, n, self->vlim, "velocity") < 0 ||
        read_doubles(o_ia, 3, self->ins_axis, "ins_axis") < 0 ||
        read_doubles(o_ca, 3, self->car_axis, "car_axis") < 0)
        return -1;
    const int rows = kind == MODE_POSE6 ? 6 : 5;
    if (self->k > 0 && rows > GRAM_MAX) {
        PyErr_SetString(PyExc_ValueError, "Stepper: task too large");
        return -1;
    }
    self->kind = kind;
    self->frame = frame;
    self->ins = ins;
    plan_free(&self->plan);
    if (plan_build(model, frames, 5, &self->plan) < 0)
        return -1;
    int *slots[5] = {&self->s_frame, &self->s_rcm, &self->s_car, &self->s_ins, &self->s_wr};
    for (int i = 0; i < 5; ++i)
        for (int j = 0; j < self->plan.nfr; ++j)
            if (self->plan.fr[j] == frames[i])
                *slots[i] = j;
    /* The driven frame's chain within the plan (for its Jacobian). */
    free(self->jchain);
    self->jchain = (int *)malloc(sizeof(int) * (size_t)(self->plan.nfr + 1));
    if (!self->jchain) {
        PyErr_NoMemory();
        return -1;
    }
    self->njchain = 0;
    for (int f = frame; f >= 0; f = model->fr[f].parent)
        for (int j = 0; j < self->plan.nfr; ++j)
            if (self->plan.fr[j] == f)
                self->jchain[self->njchain++] = j;
    /* Scratch: poses, q, sin/cos, J (6 x n), J_task (6 x k), J_active (6 x k), and the rest. */
    free(self->scr);
    self->scr = (double *)malloc(sizeof(double) *
                                 (size_t)(12 * self->plan.nfr + 3 * n + 6 * n + 12 * self->k +
                                          9 * self->k + 6 * (self->k + 6) + 64));
    if (!self->scr) {
        PyErr_NoMemory();
        return -1;
    }
    Py_INCREF(model);
    Py_XSETREF(self->model, model);
    return 0;
}

/* An optional output: a writable C-contiguous float64 array of `size` values, or a new one. */
static PyArrayObject *out_or_new(PyObject *const *args, Py_ssize_t nargs, int i, npy_intp size)
{
    if (i < nargs && args[i] != Py_None) {
        if (!read_out(args[i], size))
            return NULL;
        Py_INCREF(args[i]);
        return (PyArrayObject *)args[i];
    }
    npy_intp d[1] = {size};
    return (PyArrayObject *)PyArray_SimpleNew(1, d, NPY_DOUBLE);
}

/*
 * step(q, X_ref[, q_next, qd, twist]) -> (q_next, qd, twist, status, position_error,
 * orientation_error, sigma_min, damping, scale, blocked)
 *
 * ResolvedRates._step_reference with the DLS solver, fused: FK of the needed frames (eqs. 3-6),
 * the task (the mode's Jacobian columns, eqs. 7-14, and the twist of eqs. 16-20), DLS (eq. 21),
 * blocked joints removed and re-solved, velocity then position scaling, q_des (eq. 23).
 * status indexes STEP_STATUSES; blocked is a tuple of joint names.
 */
static PyObject *Stepper_step(StepperObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs < 2 || nargs > 6) {
        PyErr_SetString(PyExc_TypeError, "step(q, X_ref[, q_next, qd, twist, feedforward])");
        return NULL;
    }
    ModelObject *m = self->model;
    if (!m) {
        PyErr_SetString(PyExc_RuntimeError, "_core.Stepper is not initialized");
        return NULL;
    }
    const int n = m->n, k = self->k, rows = self->kind == MODE_POSE6 ? 6 : 5;
    double *T = self->scr, *q = T + 12 * self->plan.nfr, *ts = q + n, *tc = ts + n;
    double *Jf = tc + n;        /* 6 x n frame Jacobian */
    double *Jt = Jf + 6 * n;    /* rows x k task Jacobian */
    double *Ja = Jt + 6 * k;    /* rows x k active columns */
    double *qd = Ja + 6 * k, *qj = qd + k, *lo = qj + k, *hi = lo + k, *vl = hi + k;
    double *qa = vl + k, *tmp = qa + k;
    int *act = (int *)(tmp + k); /* k ints fit in k doubles */
    double *dwork = tmp + 2 * k;  /* max(6, k) * 6 for the SVD */
    double Xr[16], ff[6];
    if (read_q(m, args[0], q) < 0 || read_target(args[1], Xr) < 0)
        return NULL;
    const int has_ff = nargs > 5 ? read_feedforward(args[5], ff) : 0;
    if (has_ff < 0)
        return NULL;
    PyArrayObject *o_qn = out_or_new(args, nargs, 2, n);
    PyArrayObject *o_qd = o_qn ? out_or_new(args, nargs, 3, n) : NULL;
    PyArrayObject *o_tw = o_qd ? out_or_new(args, nargs, 4, rows) : NULL;
    if (!o_tw) {
        Py_XDECREF(o_qn);
        Py_XDECREF(o_qd);
        return NULL;
    }
    double *q_next = (double *)PyArray_DATA(o_qn), *qd_full = (double *)PyArray_DATA(o_qd),
           *tw = (double *)PyArray_DATA(o_tw);

    /* FK of the frames the step reads. */
    fk_lanes(m, &self->plan, q, T, ts, tc, 1);
    const double *Tf = T + 12 * self->s_frame;

    /* The task: J (rows x k) and t (rows). */
    jac_lanes(m, &self->plan, T, self->jchain, self->njchain, self->s_frame, NULL, Jf, 1);
    double perr, oerr;
    const double Rr[9] = {Xr[0], Xr[1], Xr[2], Xr[4], Xr[5], Xr[6], Xr[8], Xr[9], Xr[10]};
    const double pr[3] = {Xr[3], Xr[7], Xr[11]};
    const double pe[3] = {pr[0] - Tf[9], pr[1] - Tf[10], pr[2] - Tf[11]};
    double v[3], w[3], rv[3];
    if (self->kind == MODE_POSE6) {
        /* Eq. 16: R_e = R_ref R^T; its log is the rotation error theta u (eq. 18). */
        double Re[9];
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j)
                Re[3 * i + j] = Rr[3 * i] * Tf[3 * j] + Rr[3 * i + 1] * Tf[3 * j + 1] +
                                Rr[3 * i + 2] * Tf[3 * j + 2];
        log_so3(Re, rv);
        linear_velocity(self, pe, v);
        angular_velocity(self, rv, w);
        if (has_ff) { /* the reference's velocity, then the saturation along the sum */
            add_feedforward(v, ff, self->v_max);
            add_feedforward(w, ff + 3, self->w_max);
        }
        for (int i = 0; i < 3; ++i)
            tw[i] = v[i], tw[3 + i] = w[i];
        for (int r = 0; r < 6; ++r)
            for (int c = 0; c < k; ++c)
                Jt[r * k + c] = Jf[r * n + self->joints[c]];
        perr = norm3(pe);
        oerr = norm3(rv);
    } else {
        /* cartesian5: the RCM point and the direction of the roll axis z (modes/cartesian5.py):
         * z_ref is the axis as the target carries it; rows [J_v; E J_w], E = two unit vectors
         * orthogonal to z. */
        const double *Tc = T + 12 * self->s_car;
        double z[3], zl[3], zr[3], c[3];
        for (int i = 0; i < 3; ++i)
            z[i] = Tc[3 * i] * self->car_axis[0] + Tc[3 * i + 1] * self->car_axis[1] +
                   Tc[3 * i + 2] * self->car_axis[2];
        for (int i = 0; i < 3; ++i) /* R_rcm^T z */
            zl[i] = Tf[i] * z[0] + Tf[3 + i] * z[1] + Tf[6 + i] * z[2];
        for (int i = 0; i < 3; ++i)
            zr[i] = Rr[3 * i] * zl[0] + Rr[3 * i + 1] * zl[1] + Rr[3 * i + 2] * zl[2];
        cross3(z, zr, c);
        const double nc = sqrt(dot3(c, c));
        const double theta = atan2(nc, dot3(z, zr));
        double E[6];
        {
            const double a[3] = {fabs(z[0]) < 0.9 ? 1.0 : 0.0, fabs(z[0]) < 0.9 ? 0.0 : 1.0, 0.0};
            double e1[3];
            cross3(z, a, e1);
            const double ne = sqrt(dot3(e1, e1));
            for (int i = 0; i < 3; ++i)
                e1[i] /= ne;
            E[0] = e1[0], E[1] = e1[1], E[2] = e1[2];
            cross3(z, e1, E + 3);
        }
        if (nc > PARALLEL) {
            for (int i = 0; i < 3; ++i)
                rv[i] = theta * c[i] / nc;
        } else if (theta > 1.0) {
            for (int i = 0; i < 3; ++i)
                rv[i] = theta * E[i];
        } else {
            rv[0] = rv[1] = rv[2] = 0.0;
        }
        linear_velocity(self, pe, v);
        angular_velocity(self, rv, w);
        if (has_ff) {
            add_feedforward(v, ff, self->v_max);
            add_feedforward(w, ff + 3, self->w_max);
        }
        for (int i = 0; i < 3; ++i)
            tw[i] = v[i];
        tw[3] = dot3(E, w);
        tw[4] = dot3(E + 3, w);
        for (int c2 = 0; c2 < k; ++c2) {
            const int a = self->joints[c2];
            for (int r = 0; r < 3; ++r)
                Jt[r * k + c2] = Jf[r * n + a];
            const double jw[3] = {Jf[3 * n + a], Jf[4 * n + a], Jf[5 * n + a]};
            Jt[3 * k + c2] = dot3(E, jw);
            Jt[4 * k + c2] = dot3(E + 3, jw);
        }
        perr = norm3(pe);
        oerr = theta;
    }

    double smin, lam, scale = 1.0;
    int status;
    PyObject *blocked = NULL;
    if (perr < self->p_eps && oerr < self->theta_eps && !(has_ff && ff_moves(ff))) {
        /* Converged: inside p_eps and theta_eps, nothing else (a twist that underflowed to 0
         * is no convergence), and no feedforward that moves the reference: report sigma_min
         * and lambda, do not move. */
        dls_solve(self->sigma0, self->lambda_max, Jt, rows, k, k, tw, qd, &smin, &lam, dwork);
        memcpy(q_next, q, sizeof(double) * (size_t)n);
        memset(qd_full, 0, sizeof(double) * (size_t)n);
        status = ST_CONVERGED;
        blocked = PyTuple_New(0);
        goto build;
    }

    /* Bounds of the mode's joints: the URDF limits and the minimum insertion depth
     * (ResolvedRates.joint_bounds): depth = (p_wrist - p_rcm) . z_ins grows one-for-one with
     * the insertion joint, so q_ins >= q_ins + min_depth - depth. */
    double ins_lo = 0.0;
    if (self->ins >= 0) {
        const double *Ti = T + 12 * self->s_ins, *Tw = T + 12 * self->s_wr,
                     *Tr = T + 12 * self->s_rcm;
        double z[3], d[3];
        for (int i = 0; i < 3; ++i) {
            z[i] = Ti[3 * i] * self->ins_axis[0] + Ti[3 * i + 1] * self->ins_axis[1] +
                   Ti[3 * i + 2] * self->ins_axis[2];
            d[i] = Tw[9 + i] - Tr[9 + i];
        }
        const double depth = dot3(d, z);
        const double b = q[self->ins] + self->min_depth - depth;
        ins_lo = self->lower[self->ins] >= b ? self->lower[self->ins] : b;
    }
    for (int c = 0; c < k; ++c) {
        const int a = self->joints[c];
        qj[c] = q[a];
        lo[c] = (a == self->ins) ? ins_lo : self->lower[a];
        hi[c] = self->upper[a];
        vl[c] = self->vlim[a];
        act[c] = 1;
    }

    dls_solve(self->sigma0, self->lambda_max, Jt, rows, k, k, tw, qd, &smin, &lam, dwork);
    /* A joint at a limit that the solution pushes further out (faster than RATE_TOL: a rate at
     * rounding level is no push) is removed and the task re-solved with the others
     * (resolved_rates.py). */
    int nblocked = 0;
    for (;;) {
        int out = 0;
        for (int c = 0; c < k; ++c) {
            const int o = act[c] && (((qj[c] <= lo[c] + LIMIT_TOL) && (qd[c] < -RATE_TOL)) ||
                                     ((qj[c] >= hi[c] - LIMIT_TOL) && (qd[c] > RATE_TOL)));
            if (o) {
                act[c] = 0;
                out = 1;
                ++nblocked;
            }
        }
        if (!out)
            break;
        int ka = 0;
        for (int c = 0; c < k; ++c) {
            qd[c] = 0.0;
            if (act[c]) {
                for (int r = 0; r < rows; ++r)
                    Ja[r * k + ka] = Jt[r * k + c];
                ++ka;
            }
        }
        if (ka == 0)
            break;
        double s2, l2;
        dls_solve(self->sigma0, self->lambda_max, Ja, rows, ka, k, tw, qa, &s2, &l2, dwork);
        for (int c = 0, i = 0; c < k; ++c)
            if (act[c])
                qd[c] = qa[i++];
    }
    blocked = PyTuple_New(nblocked);
    if (blocked)
        for (int c = 0, i = 0; c < k; ++c)
            if (!act[c]) {
                PyObject *name = PyTuple_GET_ITEM(m->joint_names, self->joints[c]);
                Py_INCREF(name);
                PyTuple_SET_ITEM(blocked, i++, name);
            }

    /* Scale the whole step, direction kept: velocity limits, then position limits. */
    for (int c = 0; c < k; ++c) {
        const double a = fabs(qd[c]);
        const double rvl = a > vl[c] ? vl[c] / a : 1.0;
        if (rvl < scale)
            scale = rvl;
    }
    double s_pos = INFINITY;
    for (int c = 0; c < k; ++c) {
        /* a joint at a limit (within LIMIT_TOL, a hair outside included) scales nothing: the
         * blocking rule above governs it, the clip below holds it (resolved_rates.py) */
        const double dq = qd[c] * scale * self->dt;
        const double nxt = qj[c] + dq;
        const double ov = nxt > hi[c] && qj[c] < hi[c] - LIMIT_TOL ? (hi[c] - qj[c]) / dq : 1.0;
        const double un = nxt < lo[c] && qj[c] > lo[c] + LIMIT_TOL ? (lo[c] - qj[c]) / dq : 1.0;
        if (ov < s_pos)
            s_pos = ov;
        if (un < s_pos)
            s_pos = un;
    }
    if (k == 0)
        s_pos = 1.0;
    {
        const double sp = s_pos < 1.0 ? s_pos : 1.0;
        scale *= sp > 0.0 ? sp : 0.0;
    }
    /* q_des = q + qd dt (eq. 23) for the mode's joints, the others held (eq. 22); clipped to
     * the bounds (or to q where q is already outside them). */
    memcpy(q_next, q, sizeof(double) * (size_t)n);
    memset(qd_full, 0, sizeof(double) * (size_t)n);
    double amax = 0.0;
    for (int c = 0; c < k; ++c) {
        const int a = self->joints[c];
        const double qds = qd[c] * scale;
        qd_full[a] = qds;
        const double x = qj[c] + qds * self->dt;
        const double lo_c = lo[c] < qj[c] ? lo[c] : qj[c];
        const double hi_c = hi[c] > qj[c] ? hi[c] : qj[c];
        const double y = x > lo_c ? x : lo_c;
        q_next[a] = y < hi_c ? y : hi_c;
    }
    for (int a = 0; a < n; ++a)
        if (fabs(qd_full[a]) > amax)
            amax = fabs(qd_full[a]);
    if (!(amax > 0.0))
        status = ST_STALLED;
    else if (scale < 1.0 || nblocked)
        status = ST_LIMITED;
    else
        status = ST_MOVING;

build:
    if (!blocked) {
        Py_DECREF(o_qn);
        Py_DECREF(o_qd);
        Py_DECREF(o_tw);
        return NULL;
    }
    PyObject *items[7] = {PyLong_FromLong(status), PyFloat_FromDouble(perr),
                          PyFloat_FromDouble(oerr), PyFloat_FromDouble(smin),
                          PyFloat_FromDouble(lam), PyFloat_FromDouble(scale), blocked};
    PyObject *ret = PyTuple_New(10);
    int ok = ret != NULL;
    for (int i = 0; i < 7; ++i)
        ok &= items[i] != NULL;
    if (!ok) {
        for (int i = 0; i < 7; ++i)
            Py_XDECREF(items[i]);
        Py_XDECREF(ret);
        Py_DECREF(o_qn);
        Py_DECREF(o_qd);
        Py_DECREF(o_tw);
        return NULL;
    }
    PyTuple_SET_ITEM(ret, 0, (PyObject *)o_qn);
    PyTuple_SET_ITEM(ret, 1, (PyObject *)o_qd);
    PyTuple_SET_ITEM(ret, 2, (PyObject *)o_tw);
    for (int i = 0; i < 7; ++i)
        PyTuple_SET_ITEM(ret, 3 + i, items[i]);
    return ret;
}

static PyMethodDef Stepper_methods[] = {
    {"step", (PyCFunction)(void (*)(void))Stepper_step, METH_FASTCALL,
     "step(q, X_ref[, q_next, qd, twist, feedforward]) -> (q_next, qd, twist, status, "
     "position_error, orientation_error, sigma_min, damping, scale, blocked)"},
    {NULL, NULL, 0, NULL}};

PyTypeObject StepperType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "rcmarm._core.Stepper",
    .tp_basicsize = sizeof(StepperObject),
    .tp_dealloc = (destructor)Stepper_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "A resolved-rates step with the DLS solver, for one robot, mode and parameters.",
    .tp_methods = Stepper_methods,
    .tp_init = (initproc)Stepper_init,
    .tp_new = PyType_GenericNew,
};

