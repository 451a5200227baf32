/*
 * rcmarm._core: the task-priority step (the StackStep type).
 *
 * TaskPriority.step (control/task_priority.py _step_reference) for any stack of built-in tasks:
 * FK of the frames the tasks read, their Jacobians, each task's rows (J_k, t_k) from its run
 * function, the bounds intersected, the sns levels (sns.c), q_des (eq. 23), the status and the
 * per-task reports.
 */
#include "stack.h"

/* set_state(k, state): the run's state of task k (stack order): the rcm task's incision point
 * (3 numbers; None: the RCM point at the next step); None for the others. */
static PyObject *SS_set_state(StackObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "set_state(k, state) takes 2 arguments");
        return NULL;
    }
    const long k = PyLong_AsLong(args[0]);
    if (k == -1 && PyErr_Occurred())
        return NULL;
    if (!self->tasks || k < 0 || k >= self->ntask) {
        PyErr_Format(PyExc_IndexError, "set_state: no task %ld in the stack", k);
        return NULL;
    }
    TsTask *t = &self->tasks[k];
    if (args[1] == Py_None) {
        t->has_state = 0;
        Py_RETURN_NONE;
    }
    if (t->type != TT_RCM) {
        PyErr_Format(PyExc_ValueError, "set_state: task %U (%s) has no state", t->name,
                     TASK_TABLE[t->type].name);
        return NULL;
    }
    npy_intp d[1] = {3};
    PyArrayObject *a = as_array(args[1], NPY_DOUBLE, 1, d, "incision point");
    if (!a)
        return NULL;
    const double *v = (const double *)PyArray_DATA(a);
    const int ok = isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]);
    if (ok)
        memcpy(t->state, v, 3 * sizeof(double));
    Py_DECREF(a);
    if (!ok) {
        PyErr_SetString(PyExc_ValueError, "set_state: the incision point holds NaN or inf");
        return NULL;
    }
    t->has_state = 1;
    Py_RETURN_NONE;
}

/* A tuple of the n new references v (stolen): all released, and NULL, when one is NULL. */
static PyObject *tuple_steal(PyObject **v, int n)
{
    PyObject *r = PyTuple_New(n);
    int ok = r != NULL;
    for (int i = 0; i < n; ++i)
        ok &= v[i] != NULL;
    if (!ok) {
        for (int i = 0; i < n; ++i)
            Py_XDECREF(v[i]);
        Py_XDECREF(r);
        return NULL;
    }
    for (int i = 0; i < n; ++i)
        PyTuple_SET_ITEM(r, i, v[i]);
    return r;
}

/* A task's report, as plain data: (name, type, residual, scale, rank, sigma_min, damping),
 * TaskReport's fields in order (control/compiled.py wraps it). */
static PyObject *ss_report(const TsTask *k, double res, double scale, int rank, double smin,
                           double lam)
{
    Py_INCREF(k->name);
    Py_INCREF(k->type_name);
    PyObject *v[7] = {k->name, k->type_name, PyFloat_FromDouble(res), PyFloat_FromDouble(scale),
                      PyLong_FromLong(rank), PyFloat_FromDouble(smin), PyFloat_FromDouble(lam)};
    return tuple_steal(v, 7);
}

/* The names of the count joints listed in idx. */
static PyObject *joint_names(const ModelObject *m, const int *idx, int count)
{
    PyObject *b = PyTuple_New(count);
    if (b)
        for (int k = 0; k < count; ++k) {
            PyObject *name = PyTuple_GET_ITEM(m->joint_names, idx[k]);
            Py_INCREF(name);
            PyTuple_SET_ITEM(b, k, name);
        }
    return b;
}

static inline double norm_n(const double *x, int n)
{
    double a = 0.0;
    for (int i = 0; i < n; ++i)
        a += x[i] * x[i];
    return sqrt(a);
}

/* |J qd - t| of an equality task (J NULL: the identity). */
static double task_residual(const TsTask *k, int n, const double *qd)
{
    double a = 0.0;
    for (int r = 0; r < k->m; ++r) {
        double v;
        if (k->J) {
            v = 0.0;
            for (int i = 0; i < n; ++i)
                v += k->J[r * n + i] * qd[i];
        } else {
            v = qd[r];
        }
        v -= k->t[r];
        a += v * v;
    }
    return sqrt(a);
}

static inline double dot_qd(const double *a, const double *b, int n)
{
    double v = 0.0;
    for (int i = 0; i < n; ++i)
        v += a[i] * b[i];
    return v;
}

/* The decomposition of a prioritized inequality's kept rows (x->Ja, x->nact) in the null space
 * N (n x c; NULL: the identity): tp_dec's, or with more rows than the level buffers hold, that
 * of R from a Householder QR of Ja N (the same singular values and right vectors): tp_dec of
 * R N^T, whose product with N is R. */
static void keep_dec(const StackObject *s, TpWork *w, Fx *x, const double *N, int c, double *V,
                     TpDec *d)
{
    const int n = s->n, m = x->nact;
    if (m <= s->M) {
        tp_dec(&s->sol, w, x->Ja, m, N, c, s->sol.rcond, w->sigl, w->Ul, V, d);
        return;
    }
    double *B = x->qpw, *Jr = B + (size_t)m * c; /* m x c, then c x n */
    for (int i = 0; i < m; ++i)
        for (int j = 0; j < c; ++j) {
            double v = 0.0;
            for (int y = 0; y < n; ++y)
                v += x->Ja[(size_t)i * n + y] * (N ? N[y * n + j] : (y == j ? 1.0 : 0.0));
            B[(size_t)i * c + j] = v;
        }
    for (int j = 0; j < c; ++j) { /* Householder: column j below the diagonal to 0 */
        double nrm = 0.0;
        for (int i = j; i < m; ++i)
            nrm += B[(size_t)i * c + j] * B[(size_t)i * c + j];
        nrm = sqrt(nrm);
        if (nrm == 0.0)
            continue;
        const double a = B[(size_t)j * c + j], alpha = a > 0.0 ? -nrm : nrm;
        B[(size_t)j * c + j] = a - alpha; /* v = x - alpha e_1, in place */
        const double vv = nrm * nrm - a * a + (a - alpha) * (a - alpha);
        for (int k = j + 1; k < c; ++k) {
            double dv = 0.0;
            for (int i = j; i < m; ++i)
                dv += B[(size_t)i * c + j] * B[(size_t)i * c + k];
            const double f = 2.0 * dv / vv;
            for (int i = j; i < m; ++i)
                B[(size_t)i * c + k] -= f * B[(size_t)i * c + j];
        }
        B[(size_t)j * c + j] = alpha;
    }
    for (int i = 0; i < c; ++i) /* J' = R N^T (c x n) */
        for (int y = 0; y < n; ++y) {
            double v = 0.0;
            for (int k = i; k < c; ++k)
                v += B[(size_t)i * c + k] * (N ? N[y * n + k] : (y == k ? 1.0 : 0.0));
            Jr[(size_t)i * n + y] = v;
        }
    tp_dec(&s->sol, w, Jr, c, N, c, s->sol.rcond, w->sigl, w->Ul, V, d);
}

/*
 * step(q, X_ref[, feedforward]) -> (q_next, qd, twist, status, position_error,
 * orientation_error, sigma_min, damping, scale, blocked, reports): plain values (control/
 * compiled.py wraps them into a StepResult): status indexes STEP_STATUSES, blocked the joint
 * names, reports ss_report's tuples. With the sns row: TaskPriority._step_reference in one
 * call; with the dls row: ResolvedRates._step_reference on its one rates task (twist and errors
 * are then the mode's, no reports).
 */
static PyObject *SS_step(StackObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 2 && nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "step(q, X_ref[, feedforward]) takes 2 or 3 arguments");
        return NULL;
    }
    ModelObject *m = self->model;
    if (!m) {
        PyErr_SetString(PyExc_RuntimeError, "_core.StackStep is not initialized");
        return NULL;
    }
    const int n = self->n;
    TpWork w;
    double *T = self->scr + tp_work_size(n, self->M), *q = T + 12 * self->plan.nfr, *ts = q + n,
           *tc = ts + n, *lower = tc + n, *lb = lower + n, *ub = lb + n;
    const double *upper = self->upper;
    double Xr[16], ff[6];
    if (read_q(m, args[0], q) < 0 || read_target(args[1], Xr) < 0)
        return NULL;
    const int has_ff = nargs > 2 ? read_feedforward(args[2], ff) : 0;
    if (has_ff < 0)
        return NULL;
    const int ff_on = has_ff && ff_moves(ff);
    for (int i = 0; i < self->ntask; ++i) { /* a mesh task steps with its mesh */
        const Fx *x = self->tasks[i].fx;
        if (x && x->prim == FX_MESH && !x->mesh) {
            PyErr_Format(PyExc_ValueError, "step: task %U: set_mesh was not given its mesh",
                         self->tasks[i].name);
            return NULL;
        }
    }
    npy_intp dn[1] = {n}, d6[1] = {self->rates ? self->tasks[0].m : 6};
    PyArrayObject *o_qn = (PyArrayObject *)PyArray_SimpleNew(1, dn, NPY_DOUBLE);
    PyArrayObject *o_qd = o_qn ? (PyArrayObject *)PyArray_SimpleNew(1, dn, NPY_DOUBLE) : NULL;
    PyArrayObject *o_tw = o_qd ? (PyArrayObject *)PyArray_SimpleNew(1, d6, NPY_DOUBLE) : NULL;
    if (!o_tw) {
        Py_XDECREF(o_qn);
        Py_XDECREF(o_qd);
        return NULL;
    }
    double *q_next = (double *)PyArray_DATA(o_qn), *qd = (double *)PyArray_DATA(o_qd),
           *tw = (double *)PyArray_DATA(o_tw);

    /* An external change of q since the last step: a new run, its state taken at this q. */
    if (self->watch_on && self->watch_have) {
        const double kdt = self->watch_periods * self->dt;
        int jump = 0;
        for (int i = 0; i < n; ++i) {
            const double v = self->vlim[i], r = 2.0 * fabs(self->watch_qd[i]);
            const double cap = isfinite(v) ? v : (r > 1.0 ? r : 1.0);
            jump |= fabs(q[i] - self->watch_q[i]) > kdt * cap + self->watch_slack;
        }
        if (jump) {
            for (int j = 0; j < self->nwatch; ++j)
                self->tasks[self->watch_tasks[j]].has_state = 0;
            self->restarts++;
        }
    }

    /* FK of the frames the step reads; their Jacobians. */
    fk_lanes(m, &self->plan, q, T, ts, tc, 1);
    for (int i = 0; i < self->njr; ++i) {
        JacReq *r = &self->jr[i];
        jac_lanes(m, &self->plan, T, r->chain, r->nchain, r->slot, r->has_pt ? r->pt : NULL,
                  r->J, 1);
    }
    /* Position bounds (controller.joint_bounds: URDF limits, minimum insertion depth). */
    memcpy(lower, self->lower, sizeof(double) * (size_t)n);
    if (self->ins >= 0) {
        const double *Ti = T + 12 * self->s_ins, *Tw = T + 12 * self->s_dep,
                     *Tr = T + 12 * self->s_rcm;
        double z[3], dd[3];
        for (int i = 0; i < 3; ++i) {
            z[i] = Ti[3 * i] * self->ins_axis[0] + Ti[3 * i + 1] * self->ins_axis[1] +
                   Ti[3 * i + 2] * self->ins_axis[2];
            dd[i] = Tw[9 + i] - Tr[9 + i];
        }
        const double bnd = q[self->ins] + self->min_depth - dot3(dd, z);
        if (bnd > lower[self->ins])
            lower[self->ins] = bnd;
    }
    const StepCtx ctx = {q, Xr, T, lower, upper, has_ff ? ff : NULL};

    /* The end effector's twist and errors (the StepResult's). */
    double perr = 0.0, oerr = 0.0;
    if (!self->rates) { /* (the rates task's are the mode's, below) */
        double pe[3], rv[3];
        pose_twist(self, T + 12 * self->s_eef, Xr, tw, pe, rv);
        if (has_ff) {
            add_feedforward(tw, ff, self->v_max);
            add_feedforward(tw + 3, ff + 3, self->w_max);
        }
        perr = norm3(pe), oerr = norm3(rv);
    }

    /* The tasks: each level's J and t; the bounds, intersected (and JointLimits()). */
    int ntrack = 0, nmet = 0, moving_wanted = 0;
    int status;
    double sigma_min = 0.0, damping = 0.0, scale = 1.0;
    PyObject *reps = NULL, *blocked = NULL;
    for (int l = 0; l < self->nlev; ++l) {
        TsTask *k = &self->tasks[self->lev[l]];
        k->met = 0;
        TASK_TABLE[k->type].run(self, k, &ctx);
        ntrack += k->tracks;
        nmet += k->tracks && k->met;
        for (int r = 0; r < k->m; ++r)
            moving_wanted |= k->t[r] != 0.0;
        if (k->fx && k->fx->fail) { /* a mesh task's query */
            if (k->fx->fail == -1)
                PyErr_NoMemory();
            else
                PyErr_Format(ControlError, "step: task %U: a body capsule is not finite",
                             k->name);
            Py_DECREF(o_qn);
            Py_DECREF(o_qd);
            Py_DECREF(o_tw);
            return NULL;
        }
    }
    if (self->rates) { /* the dls row: resolved rates on the one rates task */
        const TsTask *k = &self->tasks[0];
        double out[3];
        int nb = 0;
        int *held = (int *)(ub + n); /* n ints, then the solve's work */
        status = rates_solve(self, k, &ctx, ff_on, q_next, qd, out, held, &nb, ub + 2 * n);
        sigma_min = out[0], damping = out[1], scale = out[2];
        memcpy(tw, k->t, sizeof(double) * (size_t)k->m);
        perr = k->err[0], oerr = k->err[1];
        blocked = joint_names(m, held, nb);
        reps = PyTuple_New(0);
        goto done;
    }
    tp_carve(self->scr, n, self->M, &w); /* the sns row's scratch */
    /* The idle joints (hold()): out of every Jacobian the levels read, and out of the rates an
     * objective over all joints asks for (TaskPriority._hold). */
    if (self->nidle) {
        for (int i = 0; i < self->njr; ++i)
            for (int r = 0; r < 6; ++r)
                for (int j = 0; j < self->nidle; ++j)
                    self->jr[i].J[r * n + self->idle[j]] = 0.0;
        for (int l = 0; l < self->nlev; ++l) {
            TsTask *k = &self->tasks[self->lev[l]];
            if (k->identity)
                for (int j = 0; j < self->nidle; ++j)
                    k->t[self->idle[j]] = 0.0;
            if (k->fx) /* a safety task's rows were built from the frames' Jacobians */
                for (int r = 0; r < k->fx->m; ++r)
                    for (int j = 0; j < self->nidle; ++j)
                        k->fx->J[(size_t)r * n + self->idle[j]] = 0.0;
        }
    }
    for (int i = 0; i < n; ++i)
        lb[i] = -INFINITY, ub[i] = INFINITY;
    for (int l = 0; l < self->ncon + self->has_hard; ++l) {
        TsTask *k = l < self->ncon ? &self->tasks[self->con[l]] : &self->hard;
        TASK_TABLE[k->type].run(self, k, &ctx);
        for (int i = 0; i < n; ++i) {
            lb[i] = lb[i] >= k->lo[i] ? lb[i] : k->lo[i]; /* np.maximum */
            ub[i] = ub[i] <= k->hi[i] ? ub[i] : k->hi[i];
        }
    }
    for (int j = 0; j < self->nidle; ++j) /* a joint with no arm role is never driven */
        lb[self->idle[j]] = ub[self->idle[j]] = 0.0;


    /* sigma_min: the 6th singular value of J_eef projected into the null space of the RCM task's
     * rows (TaskPriority._sigma_min). With the rcm task first at the same rcond, its
     * decomposition is level 1's, and when the next level is the end-effector pose (or the first
     * is, without an rcm task), that level's singular values are these: sigma_level. Otherwise
     * (and in a converged step) from the eigenvalues of the Gram matrix J P J^T =
     * J J^T - (J V_r)(J V_r)^T, as the reference. */
    TpDec dr;
    dr.rank = 0;
    if (self->has_rcm) {
        const double *Jr = self->jr[self->jr_rcm].J;
        if (self->rcm_level0)
            tp_dec(&self->sol, &w, Jr, 3, NULL, n, self->sigma_rcond, w.sigl, w.Ul, w.Vl[0], &dr);
        else
            tp_dec(&self->sol, &w, Jr, 3, NULL, n, self->sigma_rcond, w.sigr, w.Ur, w.Vr, &dr);
    }
    /* A reference that moves (a nonzero feedforward) is followed, never "converged". */
    const int converged = ntrack > 0 && nmet == ntrack && !ff_on;
    if (converged || self->sigma_level < 0) {
        const double *Je = self->jr[self->jr_eef].J;
        double G[36];
        for (int i = 0; i < 6; ++i)
            for (int j = i; j < 6; ++j) {
                double acc = 0.0;
                for (int x = 0; x < n; ++x)
                    acc += Je[i * n + x] * Je[j * n + x];
                G[i * 6 + j] = G[j * 6 + i] = acc;
            }
        if (self->has_rcm) {
            double JV[6 * 3];
            for (int i = 0; i < 6; ++i)
                for (int k = 0; k < dr.rank; ++k) {
                    double acc = 0.0;
                    for (int x = 0; x < n; ++x)
                        acc += Je[i * n + x] * dr.V[x * n + k];
                    JV[i * 3 + k] = acc;
                }
            for (int i = 0; i < 6; ++i)
                for (int j = i; j < 6; ++j) {
                    double acc = 0.0;
                    for (int k = 0; k < dr.rank; ++k)
                        acc += JV[i * 3 + k] * JV[j * 3 + k];
                    G[i * 6 + j] -= acc;
                    G[j * 6 + i] = G[i * 6 + j];
                }
        }
        const double ev = sym_min_eig(G, 6, 6);
        sigma_min = sqrt(ev > 0.0 ? ev : 0.0);
    }

    const int nrep = self->nlev + self->ncon;
    reps = PyTuple_New(nrep);
    if (!reps) {
        Py_DECREF(o_qn);
        Py_DECREF(o_qd);
        Py_DECREF(o_tw);
        return NULL;
    }
    if (converged) { /* no motion; residuals |t_k| */
        memcpy(q_next, q, sizeof(double) * (size_t)n);
        memset(qd, 0, sizeof(double) * (size_t)n);
        status = 0;
        blocked = PyTuple_New(0);
        for (int l = 0; l < self->nlev; ++l) {
            const TsTask *k = &self->tasks[self->lev[l]];
            const double res = k->kind == TK_LEVEL ? fx_violation(k->fx, n, qd)
                                                   : norm_n(k->t, k->m);
            PyTuple_SET_ITEM(reps, l, ss_report(k, res, 1.0, 0, 0.0, 0.0));
        }
    } else {
        /* The prioritized inequalities (TaskPriority._solve_active): the levels are solved
         * without them; if that leaves a bound, again with each such level's rows solved
         * together (tp_ineq: the rates closest to the first solution, qd_des, that meet every
         * row, the rate bounds and the levels above) and the rows that bind there, and those
         * held, kept by the levels below; a row the levels below still move past its bound is
         * held, and the levels solved again (at most one pass per row). */
        int rows = 0;
        for (int l = 0; l < self->nlev; ++l) {
            const TsTask *k = &self->tasks[self->lev[l]];
            rows += k->kind == TK_LEVEL ? k->fx->m : 0;
        }
        double *qd_des = ub + n; /* the sns row's: the rates row's buffers are not used */
        for (int pass = 0; pass <= rows + 1; ++pass) {
            /* The levels, each in the null space N of those above (N = I, then V[:, rank:]). */
            const double *N = NULL;
            int c = n, vb = 0;
            memset(qd, 0, sizeof(double) * (size_t)n);
            scale = 1.0, damping = 0.0;
            for (int l = 0; l < self->nlev; ++l) {
                TsTask *k = &self->tasks[self->lev[l]];
                const double *J = k->J, *t = k->t;
                int mk = k->m;
                TpDec d;
                if (k->kind == TK_LEVEL) { /* its rows together, after the first pass */
                    Fx *x = k->fx;
                    x->used = 0;
                    if (pass == 0)
                        continue;
                    tp_ineq(n, x->J, x->lo, x->m, N, c, qd_des, lb, ub, qd, x->bind, x->qpw,
                            x->qpi);
                    x->nact = 0; /* the rows kept below, in row order, at their rates */
                    for (int i = 0; i < x->m; ++i)
                        if (x->bind[i] || x->act[i]) {
                            double *row = x->Ja + (size_t)x->nact * n;
                            memcpy(row, x->J + (size_t)i * n, sizeof(double) * (size_t)n);
                            x->ta[x->nact++] = dot_qd(row, qd, n);
                        }
                    self->lres[l] = (TpLevel){1.0, 0.0, 0.0, 0};
                    x->used = 1;
                    if (!x->nact)
                        continue;
                    keep_dec(self, &w, x, N, c, w.Vl[vb], &d);
                    self->lres[l].rank = d.rank;
                    self->lres[l].smin = d.rank ? d.sig[d.rank - 1] : 0.0;
                    N = d.V + d.rank;
                    c -= d.rank;
                    vb ^= 1;
                    continue;
                }
                if (l == 0 && self->rcm_level0 && pass == 0)
                    d = dr; /* computed above, in the level buffers */
                else
                    tp_dec(&self->sol, &w, J, mk, N, c, self->sol.rcond, w.sigl, w.Ul,
                           w.Vl[vb], &d);
                if (l == self->sigma_level)
                    sigma_min = d.p == 6 ? d.sig[5] : 0.0;
                tp_level(&self->sol, &w, J, mk, t, N, c, &d, qd, lb, ub, &self->lres[l]);
                if (self->lres[l].scale < scale)
                    scale = self->lres[l].scale;
                if (self->lres[l].lam > damping)
                    damping = self->lres[l].lam;
                N = d.V + d.rank; /* the next null space: the rest of V */
                c -= d.rank;
                vb ^= 1;
            }
            /* Rates within bound_tol of 0 are the rounding of an exact 0 (sns.py solve). */
            for (int i = 0; i < n; ++i)
                if (fabs(qd[i]) <= self->sol.bound_tol)
                    qd[i] = 0.0;
            int more = 0;
            for (int l = 0; l < self->nlev; ++l) {
                TsTask *k = &self->tasks[self->lev[l]];
                if (k->kind != TK_LEVEL)
                    continue;
                if (pass == 0)
                    more |= fx_violation(k->fx, n, qd) > ACTIVE_TOL;
                else
                    more |= fx_hold(k->fx, n, qd, ACTIVE_TOL) > 0;
            }
            if (!more)
                break;
            if (pass == 0)
                memcpy(qd_des, qd, sizeof(double) * (size_t)n);
        }
        for (int l = 0; l < self->nlev; ++l) { /* the reports, with the final q̇ */
            const TsTask *k = &self->tasks[self->lev[l]];
            const TpLevel *r = &self->lres[l];
            if (k->kind == TK_LEVEL && !k->fx->used)
                PyTuple_SET_ITEM(reps, l, ss_report(k, fx_violation(k->fx, n, qd), 1.0,
                                                    0, 0.0, 0.0));
            else
                PyTuple_SET_ITEM(reps, l, ss_report(
                    k, k->kind == TK_LEVEL ? fx_violation(k->fx, n, qd)
                                                 : task_residual(k, n, qd),
                    r->scale, r->rank, r->smin, r->lam));
        }
        /* q_des = q + q̇ dt, clipped to the bounds (or to q where q is already outside). The
         * levels keep q̇ within [lb, ub], so the controller's overall scaling is 1. */
        double amax = 0.0;
        int nb = 0;
        for (int i = 0; i < n; ++i) {
            const double lo_c = lower[i] < q[i] ? lower[i] : q[i];
            const double hi_c = upper[i] > q[i] ? upper[i] : q[i];
            q_next[i] = clip(q[i] + qd[i] * self->dt, lo_c, hi_c);
            if (fabs(qd[i]) > amax)
                amax = fabs(qd[i]);
            /* joints that end the step at a position limit (they hold the motion there) */
            w.free_[i] = ((q_next[i] >= upper[i] - LIMIT_TOL) && (qd[i] >= -RATE_TOL)) ||
                         ((q_next[i] <= lower[i] + LIMIT_TOL) && (qd[i] <= RATE_TOL));
            nb += w.free_[i];
        }
        for (int i = 0, k = 0; i < n; ++i) /* the flags to their joints, in order */
            if (w.free_[i])
                w.free_[k++] = i;
        blocked = joint_names(m, w.free_, nb);
        if (amax == 0.0 && moving_wanted)
            status = 3;
        else if (scale < 1.0 - self->scale_tol)
            status = 2;
        else
            status = 1;
    }
    for (int l = 0; l < self->ncon; ++l) { /* the largest bound violation of each bound task */
        const TsTask *k = &self->tasks[self->con[l]];
        double viol = 0.0;
        for (int i = 0; i < n; ++i) {
            if (k->lo[i] - qd[i] > viol)
                viol = k->lo[i] - qd[i];
            if (qd[i] - k->hi[i] > viol)
                viol = qd[i] - k->hi[i];
        }
        PyTuple_SET_ITEM(reps, self->nlev + l, ss_report(k, viol, 1.0, 0, 0.0, 0.0));
    }
done:;
    int ok = blocked != NULL && reps != NULL;
    for (Py_ssize_t i = 0; ok && i < PyTuple_GET_SIZE(reps); ++i)
        ok &= PyTuple_GET_ITEM(reps, i) != NULL;
    if (!ok) {
        Py_XDECREF(blocked);
        Py_XDECREF(reps);
        Py_DECREF(o_qn);
        Py_DECREF(o_qd);
        Py_DECREF(o_tw);
        return NULL;
    }
    if (self->watch_on) { /* what the next step is compared with */
        memcpy(self->watch_q, q, sizeof(double) * (size_t)n);
        memcpy(self->watch_qd, qd, sizeof(double) * (size_t)n);
        self->watch_have = 1;
    }
    PyObject *v[11] = {(PyObject *)o_qn, (PyObject *)o_qd, (PyObject *)o_tw,
                       PyLong_FromLong(status), PyFloat_FromDouble(perr),
                       PyFloat_FromDouble(oerr), PyFloat_FromDouble(sigma_min),
                       PyFloat_FromDouble(damping), PyFloat_FromDouble(scale), blocked, reps};
    return tuple_steal(v, 11);
}

/* set_mesh(k, tree): the mesh (a MeshTree, in the base frame) of mesh_rows task k; the step
 * computes its rows for each body capsule (mesh.c mesh_query, as MeshTree.rows in the numpy
 * task). */
static PyObject *SS_set_mesh(StackObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "set_mesh(k, tree) takes 2 arguments");
        return NULL;
    }
    const long k = PyLong_AsLong(args[0]);
    if (k == -1 && PyErr_Occurred())
        return NULL;
    if (!self->model || !self->tasks || k < 0 || k >= self->ntask) {
        PyErr_Format(PyExc_IndexError, "set_mesh: no task %ld in the stack", k);
        return NULL;
    }
    TsTask *t = &self->tasks[k];
    if (!t->fx || t->fx->prim != FX_MESH) {
        PyErr_Format(PyExc_ValueError, "set_mesh: task %U (%s) takes no mesh", t->name,
                     TASK_TABLE[t->type].name);
        return NULL;
    }
    if (!PyObject_TypeCheck(args[1], &MeshTreeType)) {
        PyErr_SetString(PyExc_TypeError, "set_mesh: the mesh must be a rcmarm._core.MeshTree");
        return NULL;
    }
    PyObject *probe = PyObject_GetAttrString(args[1], "height"); /* built */
    if (!probe)
        return NULL;
    Py_DECREF(probe);
    Fx *x = t->fx;
    Py_INCREF(args[1]);
    Py_XSETREF(x->mesh, (MeshTreeObject *)args[1]);
    for (int b = 0; b < x->nbody; ++b)
        x->hint[b] = -1;
    Py_RETURN_NONE;
}

/* set_obstacles(k, A, B, radii): what arm_avoidance task k avoids from the next step on: the
 * other arms' capsules now, in this arm's base frame (A, B (p, 3) [m], radii (p,) [m]). */
static PyObject *SS_set_obstacles(StackObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "set_obstacles(k, A, B, radii) takes 4 arguments");
        return NULL;
    }
    const long k = PyLong_AsLong(args[0]);
    if (k == -1 && PyErr_Occurred())
        return NULL;
    if (!self->tasks || k < 0 || k >= self->ntask) {
        PyErr_Format(PyExc_IndexError, "set_obstacles: no task %ld in the stack", k);
        return NULL;
    }
    TsTask *t = &self->tasks[k];
    if (!t->fx || t->fx->prim != FX_AVOID) {
        PyErr_Format(PyExc_ValueError, "set_obstacles: task %U (%s) avoids no other arm",
                     t->name, TASK_TABLE[t->type].name);
        return NULL;
    }
    PyArrayObject *R = (PyArrayObject *)PyArray_FROMANY(args[3], NPY_DOUBLE, 1, 1,
                                                        NPY_ARRAY_IN_ARRAY);
    if (!R)
        return NULL;
    const npy_intp p = PyArray_DIM(R, 0), d[2] = {p, 3};
    PyArrayObject *A = as_array(args[1], NPY_DOUBLE, 2, d, "obstacle segment starts");
    PyArrayObject *B = A ? as_array(args[2], NPY_DOUBLE, 2, d, "obstacle segment ends") : NULL;
    Fx *x = t->fx;
    int ok = B != NULL;
    if (ok && p > (npy_intp)(INT_MAX / 8) / (x->nbody > 0 ? x->nbody : 1) / (self->n + 4)) {
        PyErr_SetString(PyExc_ValueError, "set_obstacles: too many obstacle capsules");
        ok = 0;
    }
    if (ok) {
        const double *a = (const double *)PyArray_DATA(A), *b = (const double *)PyArray_DATA(B),
                     *r = (const double *)PyArray_DATA(R);
        for (npy_intp j = 0; j < p && ok; ++j)
            ok = isfinite(a[3 * j]) && isfinite(a[3 * j + 1]) && isfinite(a[3 * j + 2]) &&
                 isfinite(b[3 * j]) && isfinite(b[3 * j + 1]) && isfinite(b[3 * j + 2]) &&
                 isfinite(r[j]) && r[j] >= 0.0;
        if (!ok)
            PyErr_SetString(PyExc_ValueError, "set_obstacles: the capsules hold NaN, inf or a "
                                              "negative radius");
        if (ok && (int)p > x->obscap) {
            double *o = (double *)malloc(sizeof(double) * (size_t)(7 * p + 1));
            if (!o) {
                PyErr_NoMemory();
                ok = 0;
            } else {
                free(x->obs);
                x->obs = o;
                x->obscap = (int)p;
            }
        }
        if (ok && fx_reserve(x, x->nbody * (int)p, self->n) < 0)
            ok = 0;
        if (ok) {
            for (npy_intp j = 0; j < p; ++j) {
                memcpy(x->obs + 7 * j, a + 3 * j, 3 * sizeof(double));
                memcpy(x->obs + 7 * j + 3, b + 3 * j, 3 * sizeof(double));
                x->obs[7 * j + 6] = r[j];
            }
            x->nobs = (int)p;
        }
    }
    Py_DECREF(R);
    Py_XDECREF(A);
    Py_XDECREF(B);
    if (!ok)
        return NULL;
    Py_RETURN_NONE;
}

/* watch(periods, slack, tasks): turn on the external-change watch (periods > 0; see
 * StackObject); tasks: the indices of the tasks whose state a new run takes at its q. */
static PyObject *SS_watch(StackObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "watch(periods, slack, tasks) takes 3 arguments");
        return NULL;
    }
    if (!self->model) {
        PyErr_SetString(PyExc_RuntimeError, "_core.StackStep is not initialized");
        return NULL;
    }
    const double periods = PyFloat_AsDouble(args[0]), slack = PyFloat_AsDouble(args[1]);
    if (PyErr_Occurred())
        return NULL;
    if (!(isfinite(periods) && isfinite(slack) && slack >= 0.0)) {
        PyErr_SetString(PyExc_ValueError, "watch: periods and slack must be finite, slack >= 0");
        return NULL;
    }
    int cnt = 0;
    int *idx = (int *)read_params(args[2], 1, &cnt, "watch: tasks must be a sequence of ints");
    if (!idx)
        return NULL;
    for (int j = 0; j < cnt; ++j)
        if (idx[j] < 0 || idx[j] >= self->ntask || self->tasks[idx[j]].type != TT_RCM) {
            free(idx);
            PyErr_Format(PyExc_ValueError, "watch: task %d has no state to take", idx[j]);
            return NULL;
        }
    const size_t n = (size_t)self->n;
    double *buf = self->watch_q ? self->watch_q : (double *)calloc(2 * n + 1, sizeof(double));
    if (!buf) {
        free(idx);
        return PyErr_NoMemory();
    }
    self->watch_q = buf;
    self->watch_qd = buf + n;
    free(self->watch_tasks);
    self->watch_tasks = idx;
    self->nwatch = cnt;
    self->watch_periods = periods;
    self->watch_slack = slack;
    self->watch_on = periods > 0.0;
    self->watch_have = 0;
    Py_RETURN_NONE;
}

/* hold(joints): the actuated joints never driven (rate exactly 0; TaskPriority.idle_joints). */
static PyObject *SS_hold(StackObject *self, PyObject *arg)
{
    if (!self->model) {
        PyErr_SetString(PyExc_RuntimeError, "_core.StackStep is not initialized");
        return NULL;
    }
    int cnt = 0;
    int *idx = (int *)read_params(arg, 1, &cnt, "hold: joints must be a sequence of ints");
    if (!idx)
        return NULL;
    for (int j = 0; j < cnt; ++j)
        if (idx[j] < 0 || idx[j] >= self->n) {
            free(idx);
            PyErr_Format(PyExc_ValueError, "hold: joint index %d out of range", idx[j]);
            return NULL;
        }
    free(self->idle);
    self->idle = idx;
    self->nidle = cnt;
    Py_RETURN_NONE;
}

/* begin(q0): a run starts at q0 (the first step is compared with it, with zero rates). */
static PyObject *SS_begin(StackObject *self, PyObject *arg)
{
    if (!self->model || !self->watch_q) {
        PyErr_SetString(PyExc_RuntimeError, "begin: call watch() first");
        return NULL;
    }
    if (read_q(self->model, arg, self->watch_q) < 0)
        return NULL;
    memset(self->watch_qd, 0, sizeof(double) * (size_t)self->n);
    self->watch_have = 1;
    Py_RETURN_NONE;
}

/* get_state(k): task k's state now (the rcm task's incision point (3,)), or None. */
static PyObject *SS_get_state(StackObject *self, PyObject *arg)
{
    const long k = PyLong_AsLong(arg);
    if (k == -1 && PyErr_Occurred())
        return NULL;
    if (!self->tasks || k < 0 || k >= self->ntask) {
        PyErr_Format(PyExc_IndexError, "get_state: no task %ld in the stack", k);
        return NULL;
    }
    const TsTask *t = &self->tasks[k];
    if (t->type != TT_RCM || !t->has_state)
        Py_RETURN_NONE;
    npy_intp d[1] = {3};
    PyObject *a = PyArray_SimpleNew(1, d, NPY_DOUBLE);
    if (a)
        memcpy(PyArray_DATA((PyArrayObject *)a), t->state, 3 * sizeof(double));
    return a;
}

static PyObject *SS_get_restarts(StackObject *self, void *closure)
{
    return PyLong_FromLong(self->restarts);
}

static PyGetSetDef SS_getset[] = {
    {"restarts", (getter)SS_get_restarts, NULL,
     "new runs started by the external-change watch (watch())", NULL},
    {NULL, NULL, NULL, NULL, NULL}};

static PyMethodDef SS_methods[] = {
    {"watch", (PyCFunction)(void (*)(void))SS_watch, METH_FASTCALL,
     "watch(periods, slack, tasks): a joint moved more than periods * dt * its velocity limit "
     "+ slack since the last step starts a new run; tasks take their state again."},
    {"begin", (PyCFunction)SS_begin, METH_O, "begin(q0): a run starts at q0."},
    {"hold", (PyCFunction)SS_hold, METH_O,
     "hold(joints): actuated joints never driven (rate exactly 0)."},
    {"get_state", (PyCFunction)SS_get_state, METH_O,
     "get_state(k): task k's state now (the rcm task's incision point), or None."},
    {"step", (PyCFunction)(void (*)(void))SS_step, METH_FASTCALL,
     "step(q, X_ref[, feedforward]) -> StepResult: one task-priority control step (sns), "
     "reports included."},
    {"set_mesh", (PyCFunction)(void (*)(void))SS_set_mesh, METH_FASTCALL,
     "set_mesh(k, tree): the mesh (a MeshTree, base frame) of mesh_rows task k; the step "
     "computes its rows."},
    {"set_obstacles", (PyCFunction)(void (*)(void))SS_set_obstacles, METH_FASTCALL,
     "set_obstacles(k, A, B, radii): the other arms' capsules arm_avoidance task k avoids "
     "from the next step on ((p, 3), (p, 3), (p,) [m], this arm's base frame)."},
    {"set_state", (PyCFunction)(void (*)(void))SS_set_state, METH_FASTCALL,
     "set_state(k, state): the run's state of task k (the rcm task's incision point (3,); "
     "None: the RCM point at the next step)."},
    {NULL, NULL, 0, NULL}};

PyTypeObject SSType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "rcmarm._core.StackStep",
    .tp_basicsize = sizeof(StackObject),
    .tp_dealloc = (destructor)SS_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_BASETYPE,
    .tp_doc = "A task-priority step (sns) over a table of levels of built-in task types, for one "
              "robot, stack and parameters (rcmarm.control.compiled.compile_stack builds it).",
    .tp_methods = SS_methods,
    .tp_getset = SS_getset,
    .tp_init = (initproc)SS_init,
    .tp_new = PyType_GenericNew,
};

