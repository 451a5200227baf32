/*
 * rcmarm._core: the stack's set-up (StackStep.__init__) and its task table.
 *
 * TASK_TABLE (one row per compiled task type: name, kind, set-up, run), reading the levels and
 * their tasks, the buffers of a step.
 */
#include "stack.h"

const TaskType TASK_TABLE[N_TASK_TYPES] = {
    [TT_RCM] = {"rcm", TK_EQUALITY, setup_rcm, run_rcm},
    [TT_POSE] = {"pose", TK_EQUALITY, setup_pose, run_pose},
    [TT_POSITION] = {"position", TK_EQUALITY, setup_position, run_position},
    [TT_ORIENTATION] = {"orientation", TK_EQUALITY, setup_orientation, run_orientation},
    [TT_POSTURE] = {"posture", TK_EQUALITY, setup_posture, run_posture},
    [TT_LIMIT_AVOIDANCE] = {"limit_avoidance", TK_EQUALITY, setup_limit_avoidance,
                            run_limit_avoidance},
    [TT_MANIPULABILITY] = {"manipulability", TK_EQUALITY, setup_manipulability,
                           run_manipulability},
    [TT_JOINT_LIMITS] = {"joint_limits", TK_BOUNDS, setup_joint_limits, run_joint_limits},
    [TT_FX_HALFSPACE] = {"forbidden_halfspace", TK_LEVEL, setup_fixture, run_fixture},
    [TT_FX_SPHERE] = {"forbidden_sphere", TK_LEVEL, setup_fixture, run_fixture},
    [TT_FX_CAPSULE] = {"forbidden_capsule", TK_LEVEL, setup_fixture, run_fixture},
    [TT_FX_AVOID] = {"arm_avoidance", TK_LEVEL, setup_fixture, run_fixture},
    [TT_FX_LINE] = {"guidance_line", TK_LEVEL, setup_fixture, run_fixture},
    [TT_FX_PLANE] = {"guidance_plane", TK_LEVEL, setup_fixture, run_fixture},
    [TT_FX_CONE] = {"guidance_cone", TK_LEVEL, setup_fixture, run_fixture},
    [TT_FX_BOX] = {"workspace_box", TK_LEVEL, setup_fixture, run_fixture},
    [TT_FX_ELLIPSOID] = {"workspace_ellipsoid", TK_LEVEL, setup_fixture, run_fixture},
    [TT_FX_CONVEX] = {"forbidden_convex", TK_LEVEL, setup_fixture, run_fixture},
};

/* ---------------------------------------------------------------- the StackStep type */

static void task_clear(TsTask *k)
{
    free(k->f);
    free(k->ip);
    fx_free(k->fx);
    k->f = NULL, k->ip = NULL, k->fx = NULL;
    Py_CLEAR(k->name);
    Py_CLEAR(k->type_name);
}

void SS_clear_data(StackObject *self)
{
    if (self->tasks)
        for (int i = 0; i < self->ntask; ++i)
            task_clear(&self->tasks[i]);
    task_clear(&self->hard);
    free(self->tasks);
    self->tasks = NULL;
    self->ntask = 0;
    free(self->lev);
    self->lev = NULL;
    free(self->lres);
    self->lres = NULL;
    if (self->jr)
        for (int i = 0; i < self->njr; ++i)
            free(self->jr[i].chain);
    free(self->jr);
    self->jr = NULL;
    self->njr = 0;
    free(self->fr_req);
    self->fr_req = NULL;
    free(self->lower);
    self->lower = NULL;
    free(self->scr);
    self->scr = NULL;
    free(self->blk);
    self->blk = NULL;
    free(self->watch_q);
    self->watch_q = self->watch_qd = NULL;
    free(self->watch_tasks);
    self->watch_tasks = NULL;
    free(self->idle);
    self->idle = NULL;
    self->nidle = 0;
    self->watch_on = self->watch_have = self->nwatch = 0;
    plan_free(&self->plan);
    Py_CLEAR(self->model);
    Py_CLEAR(self->result_cls);
    Py_CLEAR(self->result_keys);
    Py_CLEAR(self->report_cls);
    Py_CLEAR(self->report_keys);
    Py_CLEAR(self->statuses);
    Py_CLEAR(self->empty);
}

void SS_dealloc(StackObject *self)
{
    SS_clear_data(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* A sequence of numbers into a new array (count in *cnt); ints when as_int. */
void *read_params(PyObject *obj, int as_int, int *cnt, const char *what)
{
    PyObject *seq = PySequence_Fast(obj, what);
    if (!seq)
        return NULL;
    const Py_ssize_t k = PySequence_Fast_GET_SIZE(seq);
    void *out = malloc((as_int ? sizeof(int) : sizeof(double)) * (size_t)(k + 1));
    if (!out) {
        Py_DECREF(seq);
        PyErr_NoMemory();
        return NULL;
    }
    for (Py_ssize_t i = 0; i < k; ++i) {
        PyObject *it = PySequence_Fast_GET_ITEM(seq, i);
        if (as_int) {
            const long v = PyLong_AsLong(it);
            if (v == -1 && PyErr_Occurred())
                goto fail;
            ((int *)out)[i] = (int)v;
        } else {
            const double v = PyFloat_AsDouble(it);
            if (v == -1.0 && PyErr_Occurred())
                goto fail;
            if (!isfinite(v)) {
                PyErr_Format(PyExc_ValueError, "StackStep: %s must be finite", what);
                goto fail;
            }
            ((double *)out)[i] = v;
        }
    }
    Py_DECREF(seq);
    *cnt = (int)k;
    return out;
fail:
    free(out);
    Py_DECREF(seq);
    return NULL;
}

/* One stack entry (code, floats, ints[, name, type_name, tracks, kind]) into k. */
static int task_from(StackObject *s, PyObject *entry, TsTask *k, int labelled)
{
    PyObject *code, *fl, *in, *name = NULL, *tname = NULL;
    int tracks = 0, kind = 0;
    if (labelled) {
        if (!PyArg_ParseTuple(entry, "OOOUUpi:stack entry", &code, &fl, &in, &name, &tname,
                              &tracks, &kind))
            return -1;
    } else if (!PyArg_ParseTuple(entry, "OOO:stack entry", &code, &fl, &in)) {
        return -1;
    }
    const long c = PyLong_AsLong(code);
    if (c == -1 && PyErr_Occurred())
        return -1;
    if (c < 0 || c >= N_TASK_TYPES) {
        PyErr_Format(PyExc_ValueError, "StackStep: unknown task type code %ld", c);
        return -1;
    }
    k->type = (int)c;
    k->kind = TASK_TABLE[c].kind; /* a safety task's setup may make it an equality */
    k->tracks = tracks;
    k->jac = -1, k->slot = -1;
    if (!(k->f = (double *)read_params(fl, 0, &k->nf, "task floats")) ||
        !(k->ip = (int *)read_params(in, 1, &k->ni, "task ints")))
        return -1;
    Py_XINCREF(name);
    Py_XINCREF(tname);
    k->name = name, k->type_name = tname;
    if (TASK_TABLE[c].setup(s, k) < 0)
        return -1;
    if (labelled && kind != k->kind) {
        static const char *kinds[] = {"an equality task", "a bound", "a prioritized inequality"};
        PyErr_Format(PyExc_ValueError, "StackStep: task %U: the compiled %s is %s", name,
                     TASK_TABLE[c].name, kinds[k->kind]);
        return -1;
    }
    return 0;
}

/*
 * StackStep(model, limits, params, depth, frames, solver, tasks, hard, records)
 *   limits  = (lower, upper, velocity): the URDF limits (n each)
 *   params  = (dt, v_max, w_max, p_eps, theta_eps, n_t, n_r, scale_tol)
 *   depth   = (min_depth, insertion joint (-1: no bound), insertion frame, depth frame,
 *              insertion axis (3))
 *   frames  = (eef frame, rcm frame, has an rcm task, sigma's rcond)
 *   solver  = SaturationInNullSpace.compile()[1]
 *   tasks   = ((code, floats, ints, name, type_name, tracks_target, kind), ...) in stack
 *             (kind: TK_*)
 *             order (Task.compile; code from TASK_TYPES)
 *   hard    = None or (code, floats, ints) of JointLimits(), intersected with the stack's bounds
 *   records = (StepResult, its field names, TaskReport, its field names, STEP_STATUSES): the
 *             results are built as those classes' instances with these fields, in the order of
 *             their positional constructors.
 */
int SS_init(StackObject *self, PyObject *args, PyObject *kwds)
{
    ModelObject *model;
    PyObject *limits, *o_ia, *frames, *solver, *tasks, *hard, *records;
    double prm[8], depth_d;
    int ins, ins_frame, depth_frame;
    if (!PyArg_ParseTuple(args, "O!O(dddddddd)(diiiO)OOO!OO!:StackStep", &ModelType, &model,
                          &limits, &prm[0], &prm[1], &prm[2], &prm[3], &prm[4], &prm[5],
                          &prm[6], &prm[7], &depth_d, &ins, &ins_frame, &depth_frame, &o_ia,
                          &frames, &solver, &PyTuple_Type, &tasks, &hard, &PyTuple_Type,
                          &records))
        return -1;
    SS_clear_data(self);
    if (check_ready(model) < 0)
        return -1;
    const int n = model->n;
    if (n < 1 || n > 64 || ins >= n) {
        PyErr_SetString(PyExc_ValueError, "StackStep: 1 to 64 joints (and an insertion joint "
                                          "among them) expected");
        return -1;
    }
    Py_INCREF(model);
    self->model = model;
    self->n = n;
    self->sol.n = n;
    self->dt = prm[0], self->v_max = prm[1], self->w_max = prm[2], self->p_eps = prm[3];
    self->theta_eps = prm[4], self->n_t = prm[5], self->n_r = prm[6], self->scale_tol = prm[7];
    self->min_depth = depth_d, self->ins = ins;
    self->ins_frame = ins_frame, self->depth_frame = depth_frame;
    if (!PyArg_ParseTuple(frames, "iipd:frames", &self->eef, &self->rcm, &self->has_rcm,
                          &self->sigma_rcond) ||
        !PyArg_ParseTuple(solver, "ddddddd:solver", &self->sol.sigma0, &self->sol.lambda_max,
                          &self->sol.rcond, &self->sol.rcond_sat, &self->sol.bound_tol,
                          &self->sol.move_tol, &self->sol.s_gap))
        return -1;
    {
        PyObject *lo, *hi, *vel;
        if (!PyArg_ParseTuple(limits, "OOO:limits", &lo, &hi, &vel))
            return -1;
        self->lower = (double *)malloc(sizeof(double) * (size_t)(5 * n + 1));
        if (!self->lower) {
            PyErr_NoMemory();
            return -1;
        }
        self->upper = self->lower + n, self->vlim = self->upper + n;
        self->mid = self->vlim + n, self->inv = self->mid + n;
        if (read_doubles(lo, n, self->lower, "lower") < 0 ||
            read_doubles(hi, n, self->upper, "upper") < 0 ||
            read_doubles(vel, n, self->vlim, "velocity") < 0 ||
            read_doubles(o_ia, 3, self->ins_axis, "insertion axis") < 0)
            return -1;
        for (int i = 0; i < n; ++i) { /* tasks/joint_limit_avoidance.py limit_distance */
            const double span = self->upper[i] - self->lower[i];
            const int fin = isfinite(span) && span > 0;
            self->mid[i] = fin ? 0.5 * (self->lower[i] + self->upper[i]) : 0.0;
            self->inv[i] = fin ? 1.0 / span : 0.0;
        }
    }
    {
        PyObject *rc, *rk, *pc, *pk, *st;
        if (!PyArg_ParseTuple(records, "OO!OO!O!:records", &rc, &PyTuple_Type, &rk, &pc,
                              &PyTuple_Type, &pk, &PyTuple_Type, &st))
            return -1;
        if (!PyType_Check(rc) || !PyType_Check(pc) || PyTuple_GET_SIZE(rk) != 11 ||
            PyTuple_GET_SIZE(pk) != 7 || PyTuple_GET_SIZE(st) != 4) {
            PyErr_SetString(PyExc_ValueError, "StackStep: records: (StepResult, 11 field "
                                              "names, TaskReport, 7 field names, 4 statuses)");
            return -1;
        }
        Py_INCREF(rc), Py_INCREF(rk), Py_INCREF(pc), Py_INCREF(pk), Py_INCREF(st);
        self->result_cls = rc, self->result_keys = rk, self->report_cls = pc;
        self->report_keys = pk, self->statuses = st;
        if (!(self->empty = PyTuple_New(0)))
            return -1;
    }
    /* The tasks: parameters, frames, Jacobians. */
    const int nt = (int)PyTuple_GET_SIZE(tasks);
    self->tasks = (TsTask *)calloc((size_t)nt + 1, sizeof(TsTask));
    self->lev = (int *)malloc(sizeof(int) * (size_t)(2 * nt + 2));
    /* Jacobian requests: one per task (a point of its own) and one per frame (the safety
     * tasks' capsules); frames: each at most once */
    self->jr = (JacReq *)calloc((size_t)nt + 3 + (size_t)model->nf, sizeof(JacReq));
    self->fr_req = (int *)malloc(sizeof(int) * (size_t)(model->nf + 8));
    self->lres = (TpLevel *)calloc((size_t)nt + 1, sizeof(TpLevel));
    if (!self->tasks || !self->lev || !self->jr || !self->fr_req || !self->lres) {
        PyErr_NoMemory();
        return -1;
    }
    self->con = self->lev + nt + 1;
    self->ntask = nt;
    self->nlev = self->ncon = 0;
    int maxm = n;
    for (int i = 0; i < nt; ++i) {
        TsTask *k = &self->tasks[i];
        if (task_from(self, PyTuple_GET_ITEM(tasks, i), k, 1) < 0)
            return -1;
        if (k->kind == TK_BOUNDS) {
            self->con[self->ncon++] = i;
        } else {
            self->lev[self->nlev++] = i;
            if (k->m > maxm)
                maxm = k->m;
        }
    }
    if (self->nlev == 0) {
        PyErr_SetString(PyExc_ValueError, "StackStep: the stack needs an equality task");
        return -1;
    }
    if (maxm > 64) {
        PyErr_SetString(PyExc_ValueError, "StackStep: at most 64 rows a task");
        return -1;
    }
    self->M = maxm;
    self->has_hard = hard != Py_None;
    if (self->has_hard) {
        if (task_from(self, hard, &self->hard, 0) < 0)
            return -1;
        if (self->hard.kind != TK_BOUNDS) {
            PyErr_SetString(PyExc_ValueError, "StackStep: the hard limits must be bounds");
            return -1;
        }
    }
    /* sigma_min (and the twist of the StepResult) read the end effector; the depth bound the
     * insertion and depth frames and the RCM. */
    if ((self->jr_eef = ts_jac(self, self->eef, NULL)) < 0 || ts_frame(self, self->rcm) < 0)
        return -1;
    self->jr_rcm = -1;
    if (self->has_rcm && (self->jr_rcm = ts_jac(self, self->rcm, NULL)) < 0)
        return -1;
    if (ins >= 0 && (ts_frame(self, ins_frame) < 0 || ts_frame(self, depth_frame) < 0))
        return -1;
    {
        const TsTask *k0 = &self->tasks[self->lev[0]];
        self->rcm_level0 = self->has_rcm && k0->type == TT_RCM && k0->jac == self->jr_rcm &&
                           self->sol.rcond == self->sigma_rcond;
        /* the end-effector pose in the null space of the RCM rows (or alone): J_eef N */
        const int l = self->has_rcm ? 1 : 0;
        const TsTask *kl = l < self->nlev ? &self->tasks[self->lev[l]] : NULL;
        self->sigma_level = (kl && kl->type == TT_POSE && kl->jac == self->jr_eef &&
                             (!self->has_rcm || self->rcm_level0)) ? l : -1;
    }
    /* The plan, and the slots of the frames read. */
    if (plan_build(model, self->fr_req, self->nfr_req, &self->plan) < 0)
        return -1;
    int *slot_of = (int *)malloc(sizeof(int) * (size_t)model->nf);
    if (!slot_of) {
        PyErr_NoMemory();
        return -1;
    }
    for (int f = 0; f < model->nf; ++f)
        slot_of[f] = -1;
    for (int j = 0; j < self->plan.nfr; ++j)
        slot_of[self->plan.fr[j]] = j;
    self->s_eef = slot_of[self->eef], self->s_rcm = slot_of[self->rcm];
    self->s_ins = ins >= 0 ? slot_of[ins_frame] : -1;
    self->s_dep = ins >= 0 ? slot_of[depth_frame] : -1;
    int rc = 0;
    for (int i = 0; i < self->njr && rc == 0; ++i) {
        JacReq *r = &self->jr[i];
        r->slot = slot_of[r->frame];
        r->chain = (int *)malloc(sizeof(int) * (size_t)(self->plan.nfr + 1));
        if (!r->chain) {
            PyErr_NoMemory();
            rc = -1;
            break;
        }
        r->nchain = 0; /* the chain in tree order (the plan's slot order), as robot.jacobian */
        for (int j = 0; j < self->plan.nfr; ++j) {
            int on = 0;
            for (int f = r->frame; f >= 0 && !on; f = model->fr[f].parent)
                on = self->plan.fr[j] == f;
            if (on)
                r->chain[r->nchain++] = j;
        }
    }
    free(slot_of);
    if (rc < 0)
        return -1;
    /* Per-task buffers (t, bounds, constant J) and the Jacobians, in one block. */
    size_t nb = (size_t)self->njr * 6 * (size_t)n;
    for (int i = 0; i < nt + self->has_hard; ++i) {
        const TsTask *k = i < nt ? &self->tasks[i] : &self->hard;
        nb += (size_t)k->m + 1 + (k->kind == TK_BOUNDS ? 2 * (size_t)n : 0) +
              (k->type == TT_POSTURE && !k->identity ? (size_t)k->m * n : 0);
    }
    if (!(self->blk = (double *)calloc(nb + 1, sizeof(double))))
        return (PyErr_NoMemory(), -1);
    double *p = self->blk;
    for (int i = 0; i < self->njr; ++i)
        self->jr[i].J = p, p += 6 * n;
    for (int i = 0; i < nt + self->has_hard; ++i) {
        TsTask *k = i < nt ? &self->tasks[i] : &self->hard;
        k->t = p, p += k->m + 1;
        if (k->kind == TK_BOUNDS) {
            k->lo = p, p += n;
            k->hi = p, p += n;
        }
        if (k->type == TT_POSTURE && !k->identity) { /* posture rows: J constant */
            k->Jc = p, p += (size_t)k->m * n;
            for (int r = 0; r < k->m; ++r)
                k->Jc[r * n + k->ip[r]] = 1.0;
        }
    }
    /* manipulability's gradient keeps per-joint data of its chain on the stack */
    for (int i = 0; i < nt; ++i) {
        const TsTask *k = &self->tasks[i];
        if (k->type != TT_MANIPULABILITY)
            continue;
        const JacReq *r = &self->jr[k->jac];
        int L = 0;
        for (int j = 0; j < r->nchain; ++j)
            L += model->fr[self->plan.fr[r->chain[j]]].kind != J_FIXED;
        if (L > 64) {
            PyErr_SetString(PyExc_ValueError, "StackStep: manipulability: at most 64 moving "
                                              "joints on the frame's chain");
            return -1;
        }
    }
    self->scr = (double *)calloc(tp_work_size(n, maxm) + (size_t)(12 * self->plan.nfr + 16 * n + 64),
                                 sizeof(double));
    if (!self->scr)
        return (PyErr_NoMemory(), -1);
    return 0;
}
