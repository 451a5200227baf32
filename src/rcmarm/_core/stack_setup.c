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
    [TT_FX_MESH] = {"mesh_rows", TK_LEVEL, setup_fixture, run_fixture},
    [TT_RATES] = {"rates", TK_EQUALITY, setup_rates, run_rates},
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
/* ---------------------------------------------------------------- the set-up's dicts
 * StackStep(model, spec) takes its set-up as plain data: dicts of named values (_core.pyi
 * documents the keys). A missing or an unknown key is a ValueError naming it. */

/* Every key of d is one of keys (NULL-terminated): a misspelt key is no silent default. */
static int spec_keys(PyObject *d, const char *what, const char *const *keys)
{
    if (!PyDict_Check(d)) {
        PyErr_Format(PyExc_TypeError, "StackStep: %s must be a dict, got %R", what, d);
        return -1;
    }
    Py_ssize_t pos = 0;
    PyObject *key, *val;
    while (PyDict_Next(d, &pos, &key, &val)) {
        const char *s = PyUnicode_Check(key) ? PyUnicode_AsUTF8(key) : NULL;
        int known = 0;
        for (int i = 0; s && keys[i] && !known; ++i)
            known = !strcmp(s, keys[i]);
        if (!known) {
            PyErr_Clear();
            PyErr_Format(PyExc_ValueError, "StackStep: %s: unknown key %R", what, key);
            return -1;
        }
    }
    return 0;
}

/* d[key] (borrowed), or NULL with ValueError. */
static PyObject *spec_get(PyObject *d, const char *what, const char *key)
{
    PyObject *v = PyDict_GetItemString(d, key);
    if (!v)
        PyErr_Format(PyExc_ValueError, "StackStep: %s: no '%s'", what, key);
    return v;
}

static int spec_double(PyObject *d, const char *what, const char *key, double *out)
{
    PyObject *v = spec_get(d, what, key);
    if (!v)
        return -1;
    *out = PyFloat_AsDouble(v);
    if (*out == -1.0 && PyErr_Occurred())
        return -1;
    return 0;
}

static int spec_int(PyObject *d, const char *what, const char *key, int *out)
{
    PyObject *v = spec_get(d, what, key);
    if (!v)
        return -1;
    const long x = PyLong_AsLong(v);
    if (x == -1 && PyErr_Occurred())
        return -1;
    if (x < INT_MIN || x > INT_MAX) {
        PyErr_Format(PyExc_ValueError, "StackStep: %s: '%s' out of range", what, key);
        return -1;
    }
    *out = (int)x;
    return 0;
}

static int spec_bool(PyObject *d, const char *what, const char *key, int *out)
{
    PyObject *v = spec_get(d, what, key);
    return v ? ((*out = PyObject_IsTrue(v)) < 0 ? -1 : 0) : -1;
}

static int task_from(StackObject *s, PyObject *entry, TsTask *k, int labelled)
{
    static const char *const keys[] = {"type", "floats", "ints", "name", "type_name", "tracks",
                                       "kind", NULL};
    static const char *const hard_keys[] = {"type", "floats", "ints", NULL};
    const char *what = labelled ? "task" : "hard";
    PyObject *fl, *in, *name = NULL, *tname = NULL;
    int c, tracks = 0, kind = 0;
    if (spec_keys(entry, what, labelled ? keys : hard_keys) < 0 ||
        spec_int(entry, what, "type", &c) < 0 || !(fl = spec_get(entry, what, "floats")) ||
        !(in = spec_get(entry, what, "ints")))
        return -1;
    if (labelled) {
        if (!(name = spec_get(entry, what, "name")) ||
            !(tname = spec_get(entry, what, "type_name")) ||
            spec_bool(entry, what, "tracks", &tracks) < 0 ||
            spec_int(entry, what, "kind", &kind) < 0)
            return -1;
        if (!PyUnicode_Check(name) || !PyUnicode_Check(tname)) {
            PyErr_SetString(PyExc_TypeError, "StackStep: a task's name and type_name are str");
            return -1;
        }
    }
    if (c < 0 || c >= N_TASK_TYPES) {
        PyErr_Format(PyExc_ValueError, "StackStep: unknown task type code %d", c);
        return -1;
    }
    k->type = c;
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
 * StackStep(model, spec): spec a dict (the keys in _core.pyi):
 *   lower, upper, velocity: the URDF limits (n each); dt, v_max, w_max, p_eps, theta_eps, n_t,
 *   n_r, scale_tol: the controller's parameters; min_depth, insertion (the joint, -1: no depth
 *   bound), insertion_frame, depth_frame, insertion_axis (3): the insertion-depth bound;
 *   eef, rcm: frames; has_rcm: the stack holds an rcm task; sigma_rcond: sigma_min's rank
 *   threshold;
 *   solver: {"algorithm": "sns", sigma0, lambda_max, rcond, rcond_sat, bound_tol, move_tol,
 *            s_gap} (SaturationInNullSpace.compile) or {"algorithm": "dls", sigma0, lambda_max}
 *            (resolved rates: one rates task);
 *   tasks: ({type (TASK_TYPES), floats, ints (Task.compile), name, type_name, tracks (the
 *           target), kind (TK_*)}, ...) in stack order;
 *   hard: None or {type, floats, ints} of JointLimits(), intersected with the stack's bounds.
 */
int SS_init(StackObject *self, PyObject *args, PyObject *kwds)
{
    static const char *const keys[] = {
        "lower", "upper", "velocity", "dt", "v_max", "w_max", "p_eps", "theta_eps", "n_t", "n_r",
        "scale_tol", "min_depth", "insertion", "insertion_frame", "depth_frame", "insertion_axis",
        "eef", "rcm", "has_rcm", "sigma_rcond", "solver", "tasks", "hard", NULL};
    static const char *const sns_keys[] = {"algorithm", "sigma0", "lambda_max", "rcond",
                                           "rcond_sat", "bound_tol", "move_tol", "s_gap", NULL};
    static const char *const dls_keys[] = {"algorithm", "sigma0", "lambda_max", NULL};
    ModelObject *model;
    PyObject *spec, *solver, *tasks, *hard, *alg;
    if (!PyArg_ParseTuple(args, "O!O!:StackStep", &ModelType, &model, &PyDict_Type, &spec))
        return -1;
    SS_clear_data(self);
    if (check_ready(model) < 0 || spec_keys(spec, "spec", keys) < 0)
        return -1;
    const int n = model->n;
    int ins, ins_frame, depth_frame;
    if (spec_int(spec, "spec", "insertion", &ins) < 0 ||
        spec_int(spec, "spec", "insertion_frame", &ins_frame) < 0 ||
        spec_int(spec, "spec", "depth_frame", &depth_frame) < 0)
        return -1;
    if (n < 1 || n > 64 || ins >= n) {
        PyErr_SetString(PyExc_ValueError, "StackStep: 1 to 64 joints (and an insertion joint "
                                          "among them) expected");
        return -1;
    }
    Py_INCREF(model);
    self->model = model;
    self->n = n;
    self->sol.n = n;
    struct {
        const char *key;
        double *dst;
    } dbl[] = {{"dt", &self->dt}, {"v_max", &self->v_max}, {"w_max", &self->w_max},
               {"p_eps", &self->p_eps}, {"theta_eps", &self->theta_eps}, {"n_t", &self->n_t},
               {"n_r", &self->n_r}, {"scale_tol", &self->scale_tol},
               {"min_depth", &self->min_depth}, {"sigma_rcond", &self->sigma_rcond}};
    for (size_t i = 0; i < sizeof(dbl) / sizeof(dbl[0]); ++i)
        if (spec_double(spec, "spec", dbl[i].key, dbl[i].dst) < 0)
            return -1;
    self->ins = ins, self->ins_frame = ins_frame, self->depth_frame = depth_frame;
    if (spec_int(spec, "spec", "eef", &self->eef) < 0 ||
        spec_int(spec, "spec", "rcm", &self->rcm) < 0 ||
        spec_bool(spec, "spec", "has_rcm", &self->has_rcm) < 0 ||
        !(solver = spec_get(spec, "spec", "solver")) || !(tasks = spec_get(spec, "spec", "tasks")) ||
        !(hard = spec_get(spec, "spec", "hard")))
        return -1;
    /* The solver row: sns (saturation in the null space, sns.c) over the levels, or DLS over
     * one rates level (resolved rates, tasks_rates.c). */
    if (!PyDict_Check(solver)) {
        PyErr_Format(PyExc_TypeError, "StackStep: solver must be a dict, got %R", solver);
        return -1;
    }
    if (!(alg = spec_get(solver, "solver", "algorithm")))
        return -1;
    if (!PyUnicode_Check(alg)) {
        PyErr_Format(PyExc_TypeError, "StackStep: solver: algorithm must be a str, got %R", alg);
        return -1;
    }
    self->rates = PyUnicode_CompareWithASCIIString(alg, "dls") == 0;
    if (!self->rates && PyUnicode_CompareWithASCIIString(alg, "sns") != 0) {
        PyErr_Format(PyExc_ValueError, "StackStep: solver: unknown algorithm %R (sns, dls)", alg);
        return -1;
    }
    if (spec_keys(solver, "solver", self->rates ? dls_keys : sns_keys) < 0 ||
        spec_double(solver, "solver", "sigma0", &self->sol.sigma0) < 0 ||
        spec_double(solver, "solver", "lambda_max", &self->sol.lambda_max) < 0)
        return -1;
    if (!self->rates &&
        (spec_double(solver, "solver", "rcond", &self->sol.rcond) < 0 ||
         spec_double(solver, "solver", "rcond_sat", &self->sol.rcond_sat) < 0 ||
         spec_double(solver, "solver", "bound_tol", &self->sol.bound_tol) < 0 ||
         spec_double(solver, "solver", "move_tol", &self->sol.move_tol) < 0 ||
         spec_double(solver, "solver", "s_gap", &self->sol.s_gap) < 0))
        return -1;
    if (!PyTuple_Check(tasks)) {
        PyErr_SetString(PyExc_TypeError, "StackStep: tasks must be a tuple of dicts");
        return -1;
    }
    {
        PyObject *lo, *hi, *vel, *o_ia;
        if (!(lo = spec_get(spec, "spec", "lower")) || !(hi = spec_get(spec, "spec", "upper")) ||
            !(vel = spec_get(spec, "spec", "velocity")) ||
            !(o_ia = spec_get(spec, "spec", "insertion_axis")))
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
    if (self->rates && (nt != 1 || self->tasks[0].type != TT_RATES || hard != Py_None)) {
        PyErr_SetString(PyExc_ValueError, "StackStep: the dls solver row solves one rates task "
                                          "(resolved rates), without hard limits");
        return -1;
    }
    for (int i = 0; i < nt; ++i)
        if (self->tasks[i].type == TT_RATES && !self->rates) {
            PyErr_SetString(PyExc_ValueError, "StackStep: a rates task needs the dls solver row");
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
    self->jr_eef = -1; /* (the dls row reads the mode's frame only: its task's request) */
    if ((!self->rates && (self->jr_eef = ts_jac(self, self->eef, NULL)) < 0) ||
        ts_frame(self, self->rcm) < 0)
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
    for (int i = 0; i < nt; ++i) /* a rates task's second frame: cartesian5's Cartesian frame */
        if (self->tasks[i].type == TT_RATES)
            self->tasks[i].slot = slot_of[self->tasks[i].ip[2]];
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
              (k->type == TT_POSTURE && !k->identity ? (size_t)k->m * n : 0) +
              (k->type == TT_RATES ? 6 * (size_t)n : 0);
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
        if (k->type == TT_RATES) { /* cartesian5's rows [J_v; E J_w] */
            k->Jc = p, p += 6 * (size_t)n;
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
    self->scr = (double *)calloc(tp_work_size(n, maxm) + rates_work_size(n) +
                                     (size_t)(12 * self->plan.nfr + 16 * n + 64),
                                 sizeof(double));
    if (!self->scr)
        return (PyErr_NoMemory(), -1);
    return 0;
}
