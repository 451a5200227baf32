/*
 * rcmarm._core: the task-priority stack, shared by its units: the task table (stack_setup.c),
 * the motion tasks (tasks_motion.c), the safety tasks (tasks_fixtures.c) and the step
 * (stack.c, the StackStep type).
 */
#ifndef RCM_STACK_H
#define RCM_STACK_H

#include "kinematics.h"
#include "linalg.h"
#include "sns.h"
#include "twist.h"

/*
 * A task of the stack is a row of TASK_TABLE (stack_setup.c): its registry name (the type_name of a task
 * file, exported as _core.TASK_TYPES), whether it is an equality task (rows J, t of a level) or a
 * bound (an inequality on the joint rates), a setup function that checks the parameters its
 * Task.compile() returned and declares the frames and Jacobians it reads, and a run function
 * that computes, at each step, its J and t (equality) or its rate bounds. To add a task: its
 * Python file with compile(robot) -> (type name, floats, ints), one run function (and setup)
 * in the unit of its family (tasks_motion.c, tasks_fixtures.c) declared below, and one row in
 * TASK_TABLE.
 */

enum { TK_EQUALITY = 0, TK_BOUNDS = 1, TK_LEVEL = 2 }; /* TK_LEVEL: a prioritized inequality */
/* A prioritized inequality's row is violated (and activated) beyond this (task_priority.py
 * ACTIVE_TOL) [m/s, rad/s]. */
#define ACTIVE_TOL RATE_TOL
/* The compiled task types: the rows of TASK_TABLE (their codes, exported as _core.TASK_TYPES). */
enum { TT_RCM = 0, TT_POSE, TT_POSITION, TT_ORIENTATION, TT_POSTURE, TT_LIMIT_AVOIDANCE,
       TT_MANIPULABILITY, TT_JOINT_LIMITS, TT_FX_HALFSPACE, TT_FX_SPHERE, TT_FX_CAPSULE,
       TT_FX_AVOID, TT_FX_LINE, TT_FX_PLANE, TT_FX_CONE, TT_FX_BOX, TT_FX_ELLIPSOID, TT_FX_CONVEX,
       TT_FX_MESH, TT_RATES, N_TASK_TYPES };
typedef struct Fx Fx; /* a safety task's rows (struct Fx below) */

typedef struct {
    int frame, slot;      /* the frame and its plan slot */
    int has_pt;
    double pt[3];         /* a point fixed to the frame, in its coordinates */
    int *chain, nchain;   /* the chain's slots in tree order (as robot.jacobian accumulates) */
    double *J;            /* this step's 6 x n Jacobian */
} JacReq;

typedef struct {
    int type, kind, m;    /* TASK_TABLE row, TK_*, rows (equality) */
    Fx *fx;               /* a safety task's geometry and rows, or NULL */
    int tracks;           /* follows the target: the step converges when every such task is met */
    int jac, slot;        /* its Jacobian request and frame slot (-1: none) */
    int identity;         /* J = I (an objective over all joints) */
    const double *J;      /* this step's J (m x n, row stride n), NULL for the identity */
    double *Jc;           /* a constant J (posture rows), owned */
    double *t;            /* this step's t (m) */
    double *lo, *hi;      /* a bound task's rate bounds (n) */
    double *f;            /* float parameters (Task.compile) */
    int *ip, nf, ni;      /* int parameters */
    double state[3];
    int has_state;        /* the run's state was given (set_state) or captured */
    int met;              /* this step: within p_eps / theta_eps (a task that tracks) */
    double err[2];        /* a rates task: this step's position and orientation errors */
    PyObject *name, *type_name;
} TsTask;

typedef struct {
    PyObject_HEAD
    ModelObject *model;
    int n, M, ntask, nlev, ncon;
    TsTask *tasks;            /* in stack order (set_state's index) */
    int *lev, *con;           /* the equality tasks (levels, in order) and the bound tasks */
    TsTask hard;              /* JointLimits() when the stack's own limits differ from it */
    int has_hard;
    JacReq *jr;
    int njr, nfr_req, *fr_req; /* Jacobian requests; frames the plan evaluates */
    int jr_eef, jr_rcm;       /* sigma_min: the end effector and (with an rcm task) the RCM frame */
    int has_rcm, rcm_level0;  /* level 0 is the rcm task at the solver's rcond == sigma's rcond */
    int sigma_level;          /* the level whose singular values give sigma_min, or -1 */
    double sigma_rcond;       /* _sigma_min's rank threshold (priority/base.py RCOND) */
    TpSolver sol;
    int rates;                /* the solver row: DLS on one rates level (tasks_rates.c), not sns */
    TpLevel *lres;            /* this step's level results (nlev) */
    double dt, v_max, w_max, p_eps, theta_eps, n_t, n_r, scale_tol, min_depth;
    int eef, rcm, ins, ins_frame, depth_frame;
    int s_eef, s_rcm, s_ins, s_dep;
    double ins_axis[3];
    double *lower, *upper, *vlim, *mid, *inv; /* (n): URDF limits; limit_avoidance's centre, 1/span */
    Plan plan;
    double *scr, *blk;        /* per-step scratch; per-task buffers */
    /* The external-change watch (TaskPriority's rule, set by watch()): a joint that moved more
     * than periods * dt * cap + slack since the last step (cap: its velocity limit, or
     * max(1, 2 |last rate|) where it has none) starts a new run: the tasks of watch_tasks take
     * their state again at this q. */
    double *watch_q, *watch_qd;      /* the last step's q and rates (n each) */
    double watch_periods, watch_slack;
    int watch_on, watch_have, *watch_tasks, nwatch;
    long restarts;                   /* new runs started by the watch */
    int *idle, nidle;                /* joints never driven (hold()): rate exactly 0 */
} StackObject;

/* This step's inputs, for the run functions. */
typedef struct {
    const double *q, *Xr, *T;    /* q (n), the target (4 x 4 row-major), poses by slot */
    const double *lower, *upper; /* the effective position limits (depth bound included) */
    const double *ff;            /* the target's feedforward twist (6), or NULL */
} StepCtx;

typedef struct {
    const char *name;
    int kind;
    int (*setup)(StackObject *, TsTask *);
    void (*run)(const StackObject *, TsTask *, const StepCtx *);
} TaskType;
/* The compiled task types (stack_setup.c); the name is the Python task's type_name
 * (Task.compile returns it). */
RCM_API extern const TaskType TASK_TABLE[N_TASK_TYPES];


/* ---------------------------------------------------------------- the safety tasks' rows */

/* A mesh region's triangles in a tree (the MeshTree type, mesh.c: geometry/mesh_distance.py
 * builds one per mesh). */
typedef struct MeshTreeObject MeshTreeObject;
RCM_API extern PyTypeObject MeshTreeType;
#define MESH_MAX_ROWS 32 /* forbidden_mesh.py MAX_ROWS_LIMIT */
typedef struct {
    double d;
    int t; /* the triangle's index in the mesh */
    double w[3], g[3];
} MeshCand;
typedef struct {
    double key;
    int id, kind; /* a node, a triangle (its bound) or a row candidate */
} MeshVisit;
typedef struct { /* a query's band search: its row candidates and its queue (they grow) */
    MeshCand *c;
    int cap, nc;
    MeshVisit *h;
    int hcap, nh;
} MeshScratch;

enum { FX_HALFSPACE = 0, FX_SPHERE, FX_CAPSULE, FX_AVOID, FX_LINE, FX_PLANE, FX_CONE, FX_BOX,
       FX_ELLIPSOID, FX_CONVEX, FX_MESH };

struct Fx {
    int prim;
    double gain, d_safe, infl, share;
    const double *P;     /* the primitive's parameters (into the task's floats) */
    int nbody;           /* capsules of the body (0: a point body) */
    int *bjac;           /* their frames' Jacobian requests */
    const double *bgeo;  /* 7 per capsule: a, b (its frame), radius */
    int pjac, has_off;   /* a point body: its frame's Jacobian request, the offset */
    const double *off;
    int m, mpt, cap;     /* rows this step; a point body's rows; the row capacity */
    double *d, *lo, *J, *tg, *ta, *Ja; /* d, lower bounds, J (m x n); the kept rows' J and t */
    int *act, nact, used; /* act: rows held (the levels below moved them past their bound) */
    int *bind;           /* rows that bind at the level's rates (tp_ineq) */
    double *qpw;         /* tp_ineq's scratch */
    int *qpi;
    double *obs;         /* arm avoidance: the other arms' capsules, 7 each (A, B, radius) */
    int nobs, obscap;
    MeshTreeObject *mesh; /* mesh_rows: the mesh (set_mesh; a reference held) */
    int *hint;           /* its nearest triangle per body capsule at the last step */
    MeshScratch msc;
    int fail;            /* the last step's rows failed: -1 no memory, -2 not finite */
    int nfacet, ntri;    /* forbidden_convex: the hull's facets and boundary triangles */
    const double *facets, *tris;
    double *scr;         /* its scratch (2 per facet) */
};

/* ---------------------------------------------------------------- tasks_motion.c */

/* The saturated twist t (6) of a pose slot T toward the 4 x 4 target X; 1 inside both eps. */
RCM_API int pose_twist(const StackObject *s, const double *T, const double *X, double *t,
                       double *pe, double *rv);
/* A task's set-up: frames the plan evaluates, Jacobian requests, parameter counts. */
RCM_API int ts_check_frame(const StackObject *s, int f);
RCM_API int ts_frame(StackObject *s, int f);
RCM_API int ts_jac(StackObject *s, int f, const double *pt);
RCM_API int ts_counts(const TsTask *k, const char *what, int nf_ok, int nf_ok2, int ni_ok);
#define RCM_TASK(name)                                                                         \
    RCM_API int setup_##name(StackObject *s, TsTask *k);                                       \
    RCM_API void run_##name(const StackObject *s, TsTask *k, const StepCtx *c);
RCM_TASK(rcm)
RCM_TASK(pose)
RCM_TASK(position)
RCM_TASK(orientation)
RCM_TASK(posture)
RCM_TASK(limit_avoidance)
RCM_TASK(manipulability)
RCM_TASK(joint_limits)

/* ---------------------------------------------------------------- tasks_fixtures.c */

RCM_TASK(fixture)
RCM_API void fx_free(Fx *x);
/* Room for m rows of n joints (0, or -1 with MemoryError). */
RCM_API int fx_reserve(Fx *x, int m, int n);
/* The closest points c1, c2 of segments [p1, q1] and [p2, q2] (Ericson); shared with mesh.c. */
RCM_API void fx_segseg(const double *p1, const double *q1, const double *p2, const double *q2,
                       double *c1, double *c2);

/* ---------------------------------------------------------------- mesh.c */

/* The squared distance of segment [a, b] from triangle tri (9 floats), its closest points w
 * (segment) and y (triangle); cross: a segment through the triangle is at 0. */
RCM_API double seg_tri(const double *a, const double *b, const double *tri, int cross, double *w,
                       double *y);
/* The rows of segment [a, b] (3) on mesh M: (d [m], witness w (3), direction g (3)) each, into
 * r (7 x max_rows, max_rows <= MESH_MAX_ROWS); the signed nearest first, then, when it is
 * outside and below cutoff [m], the other parts of the mesh within band [m] of it. A closed
 * mesh whose bounding box or sphere is farther than far [m] gives one row, that bound (a row
 * the step does not use: far is beyond the damper's influence). hint (or NULL): the last
 * nearest triangle, updated (it only starts the search: the rows do not depend on it). Returns
 * the number of rows; -1: no memory, -2: a segment not finite (no exception set). */
RCM_API int mesh_query(const MeshTreeObject *M, const double *a, const double *b, double cutoff,
                       double band, int max_rows, double far, double *r, int *hint,
                       MeshScratch *sc);
/* The largest violation of a safety task's rows by the rates qd; the rows the rates leave by
 * more than tol that the level does not keep are held (their count). */
RCM_API double fx_violation(const Fx *x, int n, const double *qd);
RCM_API int fx_hold(Fx *x, int n, const double *qd, double tol);

/* ---------------------------------------------------------------- tasks_rates.c */

RCM_TASK(rates)
#undef RCM_TASK
/* The DLS solver row on the one rates level k (ResolvedRates' step): q_next, qd (n), out =
 * (sigma_min, lambda, scale), blocked (the joints held at a limit, their count in *nblocked);
 * returns the status (STEP_STATUSES order). work: rates_work_size(n) doubles. */
RCM_API size_t rates_work_size(int n);
RCM_API int rates_solve(const StackObject *s, const TsTask *k, const StepCtx *c, int ff_on,
                        double *q_next, double *qd_full, double *out, int *blocked,
                        int *nblocked, double *work);

/* ---------------------------------------------------------------- stack_setup.c */

RCM_API void SS_clear_data(StackObject *self);
RCM_API void SS_dealloc(StackObject *self);
RCM_API int SS_init(StackObject *self, PyObject *args, PyObject *kwds);
RCM_API void *read_params(PyObject *obj, int as_int, int *cnt, const char *what);

#endif /* RCM_STACK_H */
