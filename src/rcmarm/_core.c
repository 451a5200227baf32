/*
 * rcmarm._core: the compiled fast path of rcmarm's kinematics and resolved-rates control.
 *
 * The readable reference is the Python code (kinematics/fk.py, kinematics/jacobian.py,
 * control/twist.py, control/solvers/dls.py, control/resolved_rates.py, control/task_priority.py,
 * control/priority/sns.py, the task files in control/tasks/). This file computes the same
 * quantities from the same flat model arrays (model/tree.py, model/coupling.py); the tests
 * (tests/kinematics/test_fast.py, tests/control/test_fast_step.py,
 * tests/control/test_fast_task_priority.py, tests/control/test_compiled_stack.py) hold the two
 * to 1e-12 (1e-9 for the task-priority step).
 * docs/performance.md explains the design and the measurements behind it. Equation numbers are
 * those of the design document (Arm Kinematics and Control Algorithm, Arm Version 1.0).
 *
 * Layout in this file:
 *   1. portability macros, error types
 *   2. sin/cos of many angles at once (a polynomial kernel the compiler can vectorize)
 *   3. the model: frames, plans (which frames to evaluate), FK and Jacobian kernels written
 *      over "lanes" (NL configurations side by side; NL = 1 for a single call)
 *   4. the Model type: pose, fk_all, poses, jacobian, fk_rows, jacobian_rows, fold_rows (the
 *      workspace study's fused FK + voxel fold)
 *   5. the resolved-rates step: twist (eqs. 16-20), damped least squares (eq. 21), limits,
 *      integration (eq. 23), as the Stepper type
 *   6. the task-priority step: (a) saturation in the null space over a null-space basis, (b) the
 *      stack, a table of levels with one C function per task type, as the StackStep type
 *   7. module set-up
 *
 * Single calls hold the GIL and use per-object scratch memory; the batch calls release the GIL
 * and use their own buffers, so a Python thread pool can run them side by side on one model.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_22_API_VERSION
#include <numpy/arrayobject.h>

#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#ifndef M_PI /* MSVC defines it only with _USE_MATH_DEFINES */
#define M_PI 3.14159265358979323846
#endif

/* ------------------------------------------------------------------------------------------ */
/* 1. Portability, errors                                                                       */
/* ------------------------------------------------------------------------------------------ */

#if defined(__GNUC__) || defined(__clang__)
#define RCM_INLINE static inline __attribute__((always_inline))
#define RCM_NOINLINE static __attribute__((noinline, cold))
#define RCM_RESTRICT __restrict__
#define RCM_UNLIKELY(x) __builtin_expect(!!(x), 0)
#elif defined(_MSC_VER)
#define RCM_INLINE static __forceinline
#define RCM_NOINLINE static __declspec(noinline)
#define RCM_RESTRICT __restrict
#define RCM_UNLIKELY(x) (x)
#else
#define RCM_INLINE static inline
#define RCM_NOINLINE static
#define RCM_RESTRICT
#define RCM_UNLIKELY(x) (x)
#endif

/* The batch kernels are compiled twice on x86 with GCC/clang: for the baseline ISA (SSE2, what a
 * portable wheel may assume) and for AVX2+FMA, chosen once at import from the running CPU. This
 * is not -march=native: both versions are in the binary. */
#if (defined(__GNUC__) || defined(__clang__)) && (defined(__x86_64__) || defined(__i386__))
#define RCM_AVX2_CLONE 1
#define RCM_TARGET_AVX2 __attribute__((target("avx2,fma")))
#include <immintrin.h>
#else
#define RCM_AVX2_CLONE 0
#endif

/* Exception classes handed over by rcmarm.kinematics.fast (set_errors): rcmarm's own tree. */
static PyObject *ConfigurationError = NULL;
static PyObject *FrameNotFoundError = NULL;
static PyObject *ControlError = NULL;

/* ------------------------------------------------------------------------------------------ */
/* 2. sin and cos                                                                               */
/* ------------------------------------------------------------------------------------------ */
/*
 * FK needs one sin/cos pair per revolute joint (eq. 3, Rot(eta, q)). libm's sin and cos are
 * scalar calls (~15-35 ns a pair here) that the compiler cannot vectorize, and in a batch they
 * would cost more than the matrix products. Instead: Cody-Waite reduction by pi/2 with pi/2 split
 * in three parts (exact products for |k| < 2^20), then the minimax polynomials of fdlibm's
 * __kernel_sin / __kernel_cos (Sun Microsystems, k_sin.c / k_cos.c; coefficients only) on
 * [-pi/4, pi/4]. Measured against libm: |error| <= 1.2e-16 absolute, sin(-x) == -sin(x) and
 * cos(-x) == cos(x) exactly. Angles beyond 1e5 rad go to libm.
 */
#define SC_SHIFT 6755399441055744.0 /* 1.5 * 2^52: (x + S) - S rounds x to an integer */
#define SC_BIG 1e5
static const double SC_INVPIO2 = 6.36619772367581382433e-01;
static const double SC_PIO2_1 = 1.57079632673412561417e+00;  /* first 33 bits of pi/2 */
static const double SC_PIO2_2 = 6.07710050630396597660e-11;  /* next 33 bits */
static const double SC_PIO2_3 = 2.02226624879595063154e-21;  /* pi/2 - the two above */
static const double S1 = -1.66666666666666324348e-01, S2 = 8.33333333332248946124e-03,
                    S3 = -1.98412698298579493134e-04, S4 = 2.75573137070700676789e-06,
                    S5 = -2.50507602534068634195e-08, S6 = 1.58969099521155010221e-10;
static const double C1 = 4.16666666666666019037e-02, C2 = -1.38888888888741095749e-03,
                    C3 = 2.48015872894767294178e-05, C4 = -2.75573143513906633035e-07,
                    C5 = 2.08757232129817482790e-09, C6 = -1.13596475577881948265e-11;

/* s[l] = sin(x[l]), c[l] = cos(x[l]) for l < NL; branch-free so that the loop vectorizes. */
RCM_INLINE void sincos_lanes(const double *RCM_RESTRICT x, double *RCM_RESTRICT s,
                             double *RCM_RESTRICT c, const int NL)
{
    int big = 0;
    for (int l = 0; l < NL; ++l) {
        const double xl = x[l];
        const double k = (xl * SC_INVPIO2 + SC_SHIFT) - SC_SHIFT; /* nearest multiple of pi/2 */
        const double r = ((xl - k * SC_PIO2_1) - k * SC_PIO2_2) - k * SC_PIO2_3;
        const double kq = k - 4.0 * ((k * 0.25 + SC_SHIFT) - SC_SHIFT); /* k mod 4, in -2..2 */
        const double z = r * r, w = z * z;
        const double sr = r + (z * r) * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)))));
        const double cp = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
        const double hz = 0.5 * z, one_hz = 1.0 - hz;
        const double cr = one_hz + (((1.0 - one_hz) - hz) + z * cp);
        const int odd = (kq == 1.0) | (kq == -1.0);
        const double so = odd ? cr : sr, co = odd ? sr : cr;
        s[l] = (kq >= 0.0 && kq < 2.0) ? so : -so;  /* quadrants 0, 1: +; 2, -1, -2: - */
        c[l] = (kq == 0.0 || kq == -1.0) ? co : -co; /* quadrants 0, -1: +; 1, 2, -2: - */
        big |= !(fabs(xl) <= SC_BIG);
    }
    if (big) {
        for (int l = 0; l < NL; ++l)
            if (!(fabs(x[l]) <= SC_BIG)) {
                s[l] = sin(x[l]);
                c[l] = cos(x[l]);
            }
    }
}

/* ------------------------------------------------------------------------------------------ */
/* 3. Model data and kernels                                                                    */
/* ------------------------------------------------------------------------------------------ */

/* How the joint into a frame moves it. Revolute joints about a coordinate axis (the common
 * case: URDF exports) rotate two columns; others use Rodrigues with precomputed products. */
enum { J_FIXED = 0, J_REV_X, J_REV_Y, J_REV_Z, J_REV, J_PRISM };

#define RCM_LANES 8      /* configurations per batch block: 2 AVX2 registers a quantity */
/* The tolerances of every decision at a bound, shared by both backends (exported as
 * _core.LIMIT_TOL and RATE_TOL; the numpy steps read them, priority/base.py's BOUND_TOL is
 * RATE_TOL). A joint within LIMIT_TOL [rad, m] of a position limit is at it. A rate within
 * RATE_TOL [rad/s, m/s] of a bound (or of 0) is at it: it blocks a joint, violates a bound or
 * activates a row only beyond it. RATE_TOL sits far above the rounding noise of the rates
 * (observed up to 4.4e-11 between backends and CPUs with plain pseudo-inverses near a
 * singularity: a rate that is exactly 0 or at a bound in exact arithmetic) and far below any
 * motion that matters (1e-12 rad in a 1 ms period), so no decision hinges on the last bits of a
 * float, whichever CPU, libm or SIMD build computed it. */
#define LIMIT_TOL 1e-12
#define RATE_TOL 1e-9
/* The thresholds that the numpy reference shares (exported in _core.CONSTANTS, read there):
 * log(R) by its series below SO3_SMALL, by its axis within SO3_NEAR_PI of pi; a denominator
 * that is no more than TINY is zero; cartesian5's axes are parallel when |z x z_ref| < PARALLEL. */
#define SO3_SMALL 1e-6
#define SO3_NEAR_PI 1e-3
#define TINY 1e-300
#define PARALLEL 1e-12
#define AXIS_SNAP 1e-15  /* |off-axis component| below which a unit axis counts as x, y or z */

typedef struct {
    int parent;       /* parent frame, -1 for the root */
    int kind;         /* J_* */
    int qu;           /* index into q_urdf, -1 for a fixed joint */
    int src;          /* actuated joint the URDF joint follows (eq. 2: q_urdf = A q + b) */
    int nterm, t0;    /* a multi-source joint (nterm > 1; src = -1): q_urdf[qu] = off +
                       * sum_t tmul[t0 + t] q[tsrc[t0 + t]], a row of A with several entries */
    int reuse;        /* multiplier +-1 and offset 0: reuse sin/cos of q[src] */
    int r0_identity;  /* the placement's rotation is exactly I */
    double mult, off; /* q_urdf[qu] = mult * q[src] + off */
    double axsgn;     /* axis-aligned revolute: the sign of the axis */
    double ssgn;      /* sign applied to sin when reused: axsgn * mult */
    double R0[9];     /* X0 = X_parent_joint at q = 0: rotation (rpy, eq. 3), row-major */
    double p0[3];     /* and translation d_i (eq. 4) */
    double u[3];      /* the joint axis eta_i in the joint frame (as the reference reads it) */
    double a0[3];     /* R0 u: the prismatic axis in the parent frame */
    double A[9], B[9];/* R0 [u x] and R0 [u x]^2 for Rodrigues: R0 Rot(u, q) = R0 + s A + (1-c) B */
} Frame;

/* A plan: which frames to evaluate (tree order: every parent before its children) and which
 * actuated joints' sin/cos the coupled joints reuse. Pose buffers are indexed by slot. */
typedef struct {
    int nfr;
    int *fr;   /* slot -> frame */
    int *ps;   /* slot -> slot of the parent, -1 for the root */
    int ntrig;
    int *trig; /* actuated joints whose sin/cos are computed once per configuration */
} Plan;

typedef struct {
    PyObject_HEAD
    int nf, nu, n;          /* frames, moving URDF joints, actuated joints */
    Frame *fr;
    int *tsrc;              /* the terms of the multi-source joints (Frame.nterm, t0) */
    double *tmul;
    Plan all;               /* every frame (slot == frame index) */
    Plan **chain;           /* per frame: root .. frame (its slot is the last), built on use */
    PyObject *joint_names;  /* tuple of the actuated joint names (error messages) */
    PyObject *frame_names;  /* tuple of the frame names (FrameNotFoundError) */
    PyObject *shape_msg;    /* "expected q of shape (n,) for the joints ...; got shape " */
    double *scr;            /* scratch of the single calls (GIL held) */
    double *scr_T, *scr_q, *scr_ts, *scr_tc, *scr_J;
} ModelObject;

static void plan_free(Plan *p)
{
    if (p) {
        free(p->fr);
        p->fr = NULL;
    }
}

/* Build the plan of the frames `sel` (and all their ancestors). One block holds the arrays. */
static int plan_build(const ModelObject *m, const int *sel, int nsel, Plan *pl)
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

static const Plan *chain_plan(ModelObject *m, int f)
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

/* W = Rp M for NL lanes: Rp (9 x NL, row-major entries), M a constant 3x3. */
RCM_INLINE void rot_mul_const(const double *RCM_RESTRICT Rp, const double *RCM_RESTRICT M,
                              double *RCM_RESTRICT W, const int NL)
{
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) {
            const double m0 = M[c], m1 = M[3 + c], m2 = M[6 + c];
            const double *a0 = Rp + 3 * r * NL, *a1 = a0 + NL, *a2 = a1 + NL;
            double *w = W + (3 * r + c) * NL;
            for (int l = 0; l < NL; ++l)
                w[l] = a0[l] * m0 + a1[l] * m1 + a2[l] * m2;
        }
}

/* The value of a multi-source joint for NL lanes: th = off + sum_t tmul_t q[tsrc_t] (its row of
 * A); and its Jacobian column (revolute [z x d; z], prismatic [z; 0], z and d = p_t - p_k for
 * NL lanes) times tmul_t added to each column tsrc_t of JL (6 x n x NL).
 * Out of line and cold (small code that clobbers few registers), on copies of the kernels'
 * arrays: the one-source path of the kernels below keeps its registers and its speed (a hot or
 * an AVX2 body here costs the bundled arm's batch FK 7-25 %). */
RCM_NOINLINE void multi_value(const ModelObject *m, const Frame *F, const double *qL, double *th,
                              const int NL)
{
    for (int l = 0; l < NL; ++l)
        th[l] = F->off;
    for (int t = F->t0; t < F->t0 + F->nterm; ++t) {
        const double mu = m->tmul[t], *qa = qL + m->tsrc[t] * NL;
        for (int l = 0; l < NL; ++l)
            th[l] += mu * qa[l];
    }
}

RCM_NOINLINE void multi_column(const ModelObject *m, const Frame *F, const double *z,
                               const double *pt0, const double *pk, double *JL, const int NL)
{
    const size_t rs = (size_t)m->n * NL;
    double cu[6 * RCM_LANES];
    if (F->kind == J_PRISM) {
        for (int k = 0; k < 3 * NL; ++k)
            cu[k] = z[k];
        for (int k = 3 * NL; k < 6 * NL; ++k)
            cu[k] = 0.0;
    } else {
        for (int l = 0; l < NL; ++l) {
            const double z0 = z[l], z1 = z[NL + l], z2 = z[2 * NL + l];
            const double d0 = pt0[l] - pk[l], d1 = pt0[NL + l] - pk[NL + l],
                         d2 = pt0[2 * NL + l] - pk[2 * NL + l];
            cu[l] = z1 * d2 - z2 * d1;
            cu[NL + l] = z2 * d0 - z0 * d2;
            cu[2 * NL + l] = z0 * d1 - z1 * d0;
            cu[3 * NL + l] = z0;
            cu[4 * NL + l] = z1;
            cu[5 * NL + l] = z2;
        }
    }
    for (int t = F->t0; t < F->t0 + F->nterm; ++t) {
        const double mu = m->tmul[t];
        double *Jc = JL + (size_t)m->tsrc[t] * NL;
        for (int r = 0; r < 6; ++r)
            for (int l = 0; l < NL; ++l)
                Jc[r * rs + l] += mu * cu[r * NL + l];
    }
}

/*
 * Forward kinematics of the frames of a plan (eqs. 3-6) for NL configurations.
 *
 * qL: actuated q, qL[a * NL + l]. T: pose buffer, slot j holds 12 * NL values: R (9, row-major)
 * then p (3), each entry NL lanes. ts, tc: n * NL scratch for the reused sin/cos.
 * For the joint into frame i:  X_parent_i = X0_i M_i(q_i),  X_0_i = X_0_parent X_parent_i,
 * with M_i a rotation Rot(eta_i, q_i) (revolute) or a translation q_i eta_i (prismatic), and the
 * URDF value q_i = mult q[src] + off (eq. 2), or off + sum_t tmul_t q[tsrc_t] for a joint driven
 * by several actuated joints (a row of A with several entries).
 */
RCM_INLINE void fk_lanes(const ModelObject *m, const Plan *pl, const double *RCM_RESTRICT qL,
                         double *RCM_RESTRICT T, double *RCM_RESTRICT ts,
                         double *RCM_RESTRICT tc, const int NL)
{
    double th[RCM_LANES], sn[RCM_LANES] = {0.0}, cs[RCM_LANES] = {0.0}, L[9 * RCM_LANES];
    /* Coupled joints with multiplier +-1 and no offset (the parallelogram, eq. 2) share the
     * source's sin/cos: cos(-q) = cos q, sin(-q) = -sin q. */
    for (int t = 0; t < pl->ntrig; ++t) {
        const int a = pl->trig[t];
        sincos_lanes(qL + a * NL, ts + a * NL, tc + a * NL, NL);
    }
    for (int j = 0; j < pl->nfr; ++j) {
        const Frame *F = &m->fr[pl->fr[j]];
        double *RCM_RESTRICT Tj = T + (size_t)j * 12 * NL;
        double *RCM_RESTRICT R = Tj, *RCM_RESTRICT p = Tj + 9 * NL;
        if (pl->ps[j] < 0) { /* the root link: its placement */
            for (int k = 0; k < 9; ++k)
                for (int l = 0; l < NL; ++l)
                    R[k * NL + l] = F->R0[k];
            for (int k = 0; k < 3; ++k)
                for (int l = 0; l < NL; ++l)
                    p[k * NL + l] = F->p0[k];
            continue;
        }
        const double *RCM_RESTRICT Rp = T + (size_t)pl->ps[j] * 12 * NL;
        const double *RCM_RESTRICT pp = Rp + 9 * NL;
        const int kind = F->kind;
        const double *qs = F->src >= 0 ? qL + F->src * NL : NULL;

        /* The joint's sin/cos (revolute) or displacement (prismatic). */
        if (RCM_UNLIKELY(F->nterm)) { /* several sources: the row of A, out of line (into a
                                       * copy: th itself stays in registers) */
            double tv[RCM_LANES];
            multi_value(m, F, qL, tv, NL);
            for (int l = 0; l < NL; ++l)
                th[l] = tv[l];
        } else if (kind == J_PRISM || ((kind >= J_REV_X && kind <= J_REV) && !F->reuse))
            for (int l = 0; l < NL; ++l)
                th[l] = F->mult * qs[l] + F->off;
        if (kind >= J_REV_X && kind <= J_REV) {
            if (F->reuse) {
                const double *s0 = ts + F->src * NL, *c0 = tc + F->src * NL;
                for (int l = 0; l < NL; ++l) {
                    sn[l] = F->ssgn * s0[l];
                    cs[l] = c0[l];
                }
            } else {
                sincos_lanes(th, sn, cs, NL);
                if (kind != J_REV)
                    for (int l = 0; l < NL; ++l)
                        sn[l] *= F->axsgn;
            }
        }

        /* Translation (eqs. 4, 6): p = p_parent + R_parent (d_i [+ q_i R0 eta_i]). */
        if (kind == J_PRISM) {
            for (int r = 0; r < 3; ++r) {
                const double *a0 = Rp + 3 * r * NL, *a1 = a0 + NL, *a2 = a1 + NL;
                for (int l = 0; l < NL; ++l) {
                    const double d0 = F->p0[0] + th[l] * F->a0[0];
                    const double d1 = F->p0[1] + th[l] * F->a0[1];
                    const double d2 = F->p0[2] + th[l] * F->a0[2];
                    p[r * NL + l] = pp[r * NL + l] + a0[l] * d0 + a1[l] * d1 + a2[l] * d2;
                }
            }
        } else {
            for (int r = 0; r < 3; ++r) {
                const double *a0 = Rp + 3 * r * NL, *a1 = a0 + NL, *a2 = a1 + NL;
                for (int l = 0; l < NL; ++l)
                    p[r * NL + l] = pp[r * NL + l] + a0[l] * F->p0[0] + a1[l] * F->p0[1] +
                                    a2[l] * F->p0[2];
            }
        }

        /* Rotation (eqs. 3, 6): R = R_parent R0 Rot(eta, q). */
        if (kind == J_REV) {
            /* Rodrigues: R0 Rot(u, q) = R0 + sin q R0[u x] + (1 - cos q) R0[u x]^2 */
            for (int k = 0; k < 9; ++k)
                for (int l = 0; l < NL; ++l)
                    L[k * NL + l] = F->R0[k] + sn[l] * F->A[k] + (1.0 - cs[l]) * F->B[k];
            for (int r = 0; r < 3; ++r)
                for (int c = 0; c < 3; ++c) {
                    const double *a0 = Rp + 3 * r * NL, *a1 = a0 + NL, *a2 = a1 + NL;
                    const double *l0 = L + c * NL, *l1 = L + (3 + c) * NL, *l2 = L + (6 + c) * NL;
                    double *w = R + (3 * r + c) * NL;
                    for (int l = 0; l < NL; ++l)
                        w[l] = a0[l] * l0[l] + a1[l] * l1[l] + a2[l] * l2[l];
                }
            continue;
        }
        if (F->r0_identity) {
            for (int k = 0; k < 9 * NL; ++k)
                R[k] = Rp[k];
        } else {
            rot_mul_const(Rp, F->R0, R, NL);
        }
        if (kind >= J_REV_X && kind <= J_REV_Z) {
            /* W Rot(e_a, q) changes the two columns b, c orthogonal to the axis a:
             * col_b' = cos q col_b + sin q col_c, col_c' = cos q col_c - sin q col_b. */
            const int b = kind == J_REV_X ? 1 : kind == J_REV_Y ? 2 : 0;
            const int c = kind == J_REV_X ? 2 : kind == J_REV_Y ? 0 : 1;
            for (int r = 0; r < 3; ++r) {
                double *wb = R + (3 * r + b) * NL, *wc = R + (3 * r + c) * NL;
                for (int l = 0; l < NL; ++l) {
                    const double vb = wb[l], vc = wc[l];
                    wb[l] = cs[l] * vb + sn[l] * vc;
                    wc[l] = cs[l] * vc - sn[l] * vb;
                }
            }
        }
    }
}

/*
 * The geometric Jacobian (eqs. 7-8, 14, generalized: kinematics/jacobian.py) of the point
 * p_t = p_f + R_f pt fixed to the frame in slot `ts_`, over the moving joints of its chain, with
 * the coupling applied (J = J_urdf A): column src += mult [z x (p_t - p_k); z] (revolute) or
 * [z; 0] (prismatic), z = R_k eta_k; a multi-source joint adds tmul_t times its column to each
 * column tsrc_t. chain: the slots of the chain (NULL: every slot of pl).
 * JL: 6 x n x NL, zeroed here; entry (r, a) at (r * n + a) * NL.
 */
RCM_INLINE void jac_lanes(const ModelObject *m, const Plan *pl, const double *RCM_RESTRICT T,
                          const int *chain, int nchain, int tslot, const double *pt,
                          double *RCM_RESTRICT JL, const int NL)
{
    const int n = m->n;
    double pt0[3 * RCM_LANES];
    const double *Rt = T + (size_t)tslot * 12 * NL, *ptp = Rt + 9 * NL;
    for (int r = 0; r < 3; ++r)
        for (int l = 0; l < NL; ++l) {
            double v = ptp[r * NL + l];
            if (pt)
                v += Rt[(3 * r) * NL + l] * pt[0] + Rt[(3 * r + 1) * NL + l] * pt[1] +
                     Rt[(3 * r + 2) * NL + l] * pt[2];
            pt0[r * NL + l] = v;
        }
    memset(JL, 0, sizeof(double) * (size_t)(6 * n * NL));
    for (int jj = 0; jj < nchain; ++jj) {
        const int j = chain ? chain[jj] : jj;
        const Frame *F = &m->fr[pl->fr[j]];
        if (F->kind == J_FIXED)
            continue;
        const double *R = T + (size_t)j * 12 * NL, *pk = R + 9 * NL;
        double z[3 * RCM_LANES];
        if (F->kind >= J_REV_X && F->kind <= J_REV_Z) {
            const int a = F->kind - J_REV_X;
            for (int r = 0; r < 3; ++r)
                for (int l = 0; l < NL; ++l)
                    z[r * NL + l] = F->axsgn * R[(3 * r + a) * NL + l];
        } else {
            for (int r = 0; r < 3; ++r)
                for (int l = 0; l < NL; ++l)
                    z[r * NL + l] = R[(3 * r) * NL + l] * F->u[0] +
                                    R[(3 * r + 1) * NL + l] * F->u[1] +
                                    R[(3 * r + 2) * NL + l] * F->u[2];
        }
        if (RCM_UNLIKELY(F->nterm)) { /* several sources: out of line, on copies (z and pt0
                                       * themselves stay in registers) */
            double zc[3 * RCM_LANES], pc[3 * RCM_LANES];
            for (int k = 0; k < 3 * NL; ++k) {
                zc[k] = z[k];
                pc[k] = pt0[k];
            }
            multi_column(m, F, zc, pc, pk, JL, NL);
            continue;
        }
        const double mu = F->mult;
        double *Jc = JL + (size_t)F->src * NL; /* column src, row r at + r * n * NL */
        const size_t rs = (size_t)n * NL;
        if (F->kind == J_PRISM) {
            for (int r = 0; r < 3; ++r)
                for (int l = 0; l < NL; ++l)
                    Jc[r * rs + l] += mu * z[r * NL + l];
        } else {
            for (int l = 0; l < NL; ++l) {
                const double z0 = z[l], z1 = z[NL + l], z2 = z[2 * NL + l];
                const double d0 = pt0[l] - pk[l], d1 = pt0[NL + l] - pk[NL + l],
                             d2 = pt0[2 * NL + l] - pk[2 * NL + l];
                Jc[l] += mu * (z1 * d2 - z2 * d1);
                Jc[rs + l] += mu * (z2 * d0 - z0 * d2);
                Jc[2 * rs + l] += mu * (z0 * d1 - z1 * d0);
                Jc[3 * rs + l] += mu * z0;
                Jc[4 * rs + l] += mu * z1;
                Jc[5 * rs + l] += mu * z2;
            }
        }
    }
}

/* Slot (12 values, NL = 1) to a 4x4 homogeneous matrix. */
static inline void write_pose(const double *T, double *X)
{
    X[0] = T[0], X[1] = T[1], X[2] = T[2], X[3] = T[9];
    X[4] = T[3], X[5] = T[4], X[6] = T[5], X[7] = T[10];
    X[8] = T[6], X[9] = T[7], X[10] = T[8], X[11] = T[11];
    X[12] = 0.0, X[13] = 0.0, X[14] = 0.0, X[15] = 1.0;
}

/* ---------------------------------------------------------------- input validation */

/* Read q (any sequence of n numbers) into dst, as Robot.check_q: 0, or -1 with the error. */
static int read_q(const ModelObject *m, PyObject *obj, double *dst)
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
static int read_frame(const ModelObject *m, PyObject *obj)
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
static int read_point(PyObject *obj, double *pt)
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

/* ------------------------------------------------------------------------------------------ */
/* 4. The Model type                                                                            */
/* ------------------------------------------------------------------------------------------ */

/* A contiguous array of the given type and shape (d < 0: any), new reference, or NULL. */
static PyArrayObject *as_array(PyObject *obj, int type, int nd, const npy_intp *dims,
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

static int check_ready(const ModelObject *self)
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

/* ---------------------------------------------------------------- batches */

typedef struct {
    const char *base;
    npy_intp N, rs, cs; /* rows, row stride and column stride in bytes */
} Rows;

/* Gather rows r0 .. r0+cnt-1 into lanes (missing lanes repeat the last row). Returns 1 when a
 * value is NaN or inf. */
RCM_INLINE int gather(const Rows *in, npy_intp r0, int cnt, int n, double *RCM_RESTRICT qL)
{
    int bad = 0;
    for (int l = 0; l < RCM_LANES; ++l) {
        const char *row = in->base + (r0 + (l < cnt ? l : cnt - 1)) * in->rs;
        for (int a = 0; a < n; ++a) {
            const double v = *(const double *)(row + a * in->cs);
            qL[a * RCM_LANES + l] = v;
            bad |= !(fabs(v) <= DBL_MAX);
        }
    }
    return bad;
}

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
static int simd_avx2 = 0;

/* Q: a 2-D float64 array (N, n), any strides (a memory map or a slice is read in place). */
static int read_Q(const ModelObject *m, PyObject *obj, Rows *in)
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
static double *read_out(PyObject *obj, npy_intp size)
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
static PyObject *Model_fk_rows(ModelObject *self, PyObject *const *args, Py_ssize_t nargs)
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
static PyObject *Model_jacobian_rows(ModelObject *self, PyObject *const *args,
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

/* ---------------------------------------------------------------- the workspace fold
 * fold_rows: the per-sample work of a workspace study (rcmarm/study/workspace.py, whose numpy
 * _fold is the readable reference the tests hold this to, bit for bit) fused with the batch
 * FK of the tip, so that the poses never leave the lane buffers: per sample the voxel of the
 * tip, its count, the approach-direction cell (a bit of a uint64 mask), the joint-limit margin
 * (from the unit sample U) and, when given, a per-sample sigma_min, folded into dense grids
 * with exact reductions (count +1, cells |, margin and sigma max). Hand-written because it is
 * the study's hot loop: the numpy fold (floor, masks, ufunc.at) cost twice the FK. */
/* ---- sigma_min per sample, in lanes (issue 22.7): the smallest singular value of the frame's
 * Jacobian J (6 x n, rows [v; w]) restricted to the columns cols[0..nc), for RCM_LANES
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
 * W[(k * len + i) * LANES + l], column k, entry i. Returns c; *len_out = len. */
RCM_INLINE int sigma_load(const double *RCM_RESTRICT JL, int n, const int *cols, int nc,
                          double *RCM_RESTRICT W, int *len_out)
{
    const int rows_as_cols = nc > 6;
    const int c = rows_as_cols ? 6 : nc, len = rows_as_cols ? nc : 6;
    for (int k = 0; k < c; ++k)
        for (int i = 0; i < len; ++i) {
            const int r = rows_as_cols ? k : i, col = rows_as_cols ? cols[i] : cols[k];
            const double *src = JL + (size_t)(r * n + col) * RCM_LANES;
            double *dst = W + (size_t)(k * len + i) * RCM_LANES;
            for (int l = 0; l < RCM_LANES; ++l)
                dst[l] = src[l];
        }
    *len_out = len;
    return c;
}

RCM_INLINE void sigma_lanes(const double *RCM_RESTRICT JL, int n, const int *cols, int nc,
                            double *RCM_RESTRICT W, double *RCM_RESTRICT sig)
{
    int len;
    const int c = sigma_load(JL, n, cols, nc, W, &len);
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
                                             const int *cols, int nc, double *RCM_RESTRICT W,
                                             double *RCM_RESTRICT sig)
{
    int len;
    const int c = sigma_load(JL, n, cols, nc, W, &len);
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
                sigma_lanes_avx2(JL, n, f->scol_sigma, f->nsig, W, sl);
            else
#endif
                sigma_lanes(JL, n, f->scol_sigma, f->nsig, W, sl);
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
 * -> outside. grid: int64 (nvox, 4) records [count, cells, margin, sigma_min] (the last two
 * float64 bit patterns; numpy views of its columns). Q None: the configurations are made from U in the kernel,
 * sampled = (cols, lo, span, q_fixed). Releases the GIL. */
static PyObject *Model_fold_rows(ModelObject *self, PyObject *args)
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
    int *sigcols = NULL;
    if (osv != Py_None && !PyArray_Check(osv)) { /* column indices: sigma_min computed here */
        PyObject *sq = PySequence_Fast(osv, "sigma must be None, an array or column indices");
        if (!sq)
            return NULL;
        const Py_ssize_t nsc = PySequence_Fast_GET_SIZE(sq);
        sigcols = (int *)malloc(sizeof(int) * (size_t)(nsc + 1));
        int ok = sigcols != NULL && nsc > 0;
        for (Py_ssize_t k = 0; ok && k < nsc; ++k) {
            const long c = PyLong_AsLong(PySequence_Fast_GET_ITEM(sq, k));
            ok = !PyErr_Occurred() && c >= 0 && c < self->n;
            if (ok)
                sigcols[k] = (int)c;
        }
        Py_DECREF(sq);
        if (!ok) {
            PyErr_Clear();
            free(sigcols);
            PyErr_Format(PyExc_ValueError, "sigma: the Jacobian columns must be 1 or more joint "
                         "indices in 0..%d", self->n - 1);
            return NULL;
        }
        f.scol_sigma = sigcols;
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

static PyTypeObject ModelType = {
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

/* ------------------------------------------------------------------------------------------ */
/* 5. The resolved-rates step                                                                   */
/* ------------------------------------------------------------------------------------------ */

enum { MODE_POSE6 = 0, MODE_CART5 = 1 }; /* spherical / full / cartesian6, and cartesian5 */
enum { ST_CONVERGED = 0, ST_MOVING, ST_LIMITED, ST_STALLED }; /* _core.STEP_STATUSES order */
#define GRAM_MAX 6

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

/* ---------------------------------------------------------------- twist (eqs. 16-20) */

static inline double dot3(const double *a, const double *b)
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
static inline void cross3(const double *a, const double *b, double *c)
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}

/* kinematics/so3.log_so3: rotation vector theta u, theta from atan2, a series near 0 and the
 * axis from the symmetric part near pi (eq. 18 made robust). R row-major 3x3. */
static void log_so3(const double *R, double *w)
{
    const double v[3] = {0.5 * (R[7] - R[5]), 0.5 * (R[2] - R[6]), 0.5 * (R[3] - R[1])};
    const double s = sqrt(dot3(v, v));
    const double c = 0.5 * (R[0] + R[4] + R[8] - 1.0);
    const double theta = atan2(s, c);
    if (theta < SO3_SMALL) {
        const double f = 1.0 + theta * theta / 6.0;
        for (int i = 0; i < 3; ++i)
            w[i] = v[i] * f;
        return;
    }
    if (theta < M_PI - SO3_NEAR_PI) {
        const double f = theta / s;
        for (int i = 0; i < 3; ++i)
            w[i] = v[i] * f;
        return;
    }
    /* Near pi: (R + R^T)/2 - cos(theta) I = (1 - cos theta) u u^T; the largest diagonal entry's
     * column is the best-conditioned multiple of u; the sign comes from v. */
    double B[9];
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
            B[3 * i + j] = 0.5 * (R[3 * i + j] + R[3 * j + i]) - (i == j ? c : 0.0);
    int k = 0;
    if (B[4] > B[0])
        k = 1;
    if (B[8] > B[4 * k])
        k = 2;
    const double d = sqrt(B[4 * k] > TINY ? B[4 * k] : TINY);
    double u[3] = {B[k] / d, B[3 + k] / d, B[6 + k] / d};
    const double nu = sqrt(dot3(u, u));
    for (int i = 0; i < 3; ++i)
        u[i] /= nu;
    const double sg = dot3(u, v) < 0.0 ? -1.0 : 1.0;
    for (int i = 0; i < 3; ++i)
        w[i] = sg * u[i] * theta;
}

/* |x| of a 3-vector without overflow or underflow in the squares (as math.hypot). */
static double norm3(const double *x)
{
    const double s = x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
    if (s > DBL_MIN && s < DBL_MAX)
        return sqrt(s);
    if (isnan(s))
        return s;
    double m = fabs(x[0]);
    if (fabs(x[1]) > m)
        m = fabs(x[1]);
    if (fabs(x[2]) > m)
        m = fabs(x[2]);
    if (m == 0.0 || isinf(m))
        return m;
    const double a = x[0] / m, b = x[1] / m, c = x[2] / m;
    return m * sqrt(a * a + b * b + c * c);
}

/* control/twist.py _saturated, the zones of eqs. 17 and 19 for an error e (3): zero inside eps,
 * e / cycles / dt while that is slower than limit, else limit along e; no intermediate overflows.
 * Returns 1 inside eps (the task is met there), else 0. */
static int sat_zone(const double *e, double eps, double cycles, double limit, double dt,
                    double *v)
{
    const double d = norm3(e);
    if (d < eps) {
        v[0] = v[1] = v[2] = 0.0;
        return 1;
    }
    if (isnan(d)) {
        v[0] = v[1] = v[2] = NAN;
        return 0;
    }
    if (isinf(d)) { /* |e| beyond the float range: its infinite components set the way */
        double u[3];
        for (int i = 0; i < 3; ++i)
            u[i] = isinf(e[i]) ? copysign(1.0, e[i]) : 0.0;
        const double f = limit / norm3(u);
        for (int i = 0; i < 3; ++i)
            v[i] = u[i] * f;
        return 0;
    }
    if (d / cycles / dt < limit) {
        for (int i = 0; i < 3; ++i)
            v[i] = e[i] / cycles / dt;
        return 0;
    }
    for (int i = 0; i < 3; ++i)
        v[i] = (e[i] / d) * limit;
    return 0;
}

static int linear_velocity(const StepperObject *s, const double *pe, double *v)
{
    return sat_zone(pe, s->p_eps, s->n_t, s->v_max, s->dt, v);
}

static int angular_velocity(const StepperObject *s, const double *rv, double *w)
{
    return sat_zone(rv, s->theta_eps, s->n_r, s->w_max, s->dt, w);
}

/* control/twist.py with_feedforward: the reference's velocity ff (3) added to the proportional
 * term t (3), then saturated at limit along the sum (v_max or w_max): t <- ff + t, scaled to
 * |t| <= limit with its direction kept. */
static void add_feedforward(double *t, const double *ff, double limit)
{
    for (int i = 0; i < 3; ++i)
        t[i] = t[i] + ff[i];
    const double d = norm3(t);
    if (d > limit) {
        const double f = limit / d;
        for (int i = 0; i < 3; ++i)
            t[i] = t[i] * f;
    }
}

/* Does a feedforward twist move the reference (a nonzero component)? */
static int ff_moves(const double *ff)
{
    for (int i = 0; i < 6; ++i)
        if (ff[i] != 0.0)
            return 1;
    return 0;
}

/* An optional feedforward twist (6: [v; w], base frame): 0 for None (ff untouched), 1 when read
 * (any value, zeros included), -1 with ControlError (not 6 finite numbers). */
static int read_feedforward(PyObject *obj, double *ff)
{
    if (obj == Py_None)
        return 0;
    PyArrayObject *a = (PyArrayObject *)PyArray_FROMANY(obj, NPY_DOUBLE, 0, 0,
                                                        NPY_ARRAY_ALIGNED | NPY_ARRAY_FORCECAST);
    if (!a) {
        if (PyErr_ExceptionMatches(PyExc_TypeError) ||
            PyErr_ExceptionMatches(PyExc_ValueError)) {
            PyErr_Clear();
            PyErr_Format(ControlError, "feedforward must be a twist of 6 numbers [v; w], got %R",
                         obj);
        }
        return -1;
    }
    if (PyArray_NDIM(a) != 1 || PyArray_DIM(a, 0) != 6) {
        Py_DECREF(a);
        PyErr_SetString(ControlError, "feedforward must be a twist of 6 numbers [v; w]");
        return -1;
    }
    int bad = 0;
    for (int i = 0; i < 6; ++i) {
        ff[i] = *(double *)PyArray_GETPTR1(a, i);
        bad |= !isfinite(ff[i]);
    }
    Py_DECREF(a);
    if (bad) {
        PyErr_SetString(ControlError, "feedforward twist holds NaN or inf");
        return -1;
    }
    return 1;
}

/* ---------------------------------------------------------------- damped least squares */

/*
 * The DLS solve needs an SVD of the task Jacobian J (m x k, m <= 6) that is backward stable in J,
 * like the reference's LAPACK SVD: damping makes q_dot sensitive to sigma_min, and solving with
 * the Gram matrix alone (J J^T, or Cholesky of J J^T + l^2 I) squares the condition number
 * (measured: up to ~1.7e-12 off the reference where its own rounding noise is ~3e-14).
 * Two stages, both cheap for m <= 6:
 *   1. cyclic Jacobi on the smaller Gram matrix G (d x d, d = min(m, k)): its eigenvectors P
 *      nearly diagonalize J^T J or J J^T;
 *   2. one-sided (Hestenes) Jacobi on W = J^T P (k >= m) or W = J P (k < m): W's columns start
 *      almost orthogonal, so one or two sweeps of plane rotations, applied to W and P alike,
 *      make them orthogonal to working precision. Then W = V S (resp. U S) and P = U (resp. V):
 *      an SVD of J with sigma_i = |w_i|, accurate to ~eps |J| like LAPACK's.
 * Both stages order the 15 index pairs of a sweep round-robin (three disjoint pairs a round), so
 * the three rotation angles of a round (each a chain of sqrt and divisions) overlap in the CPU.
 */
static const int RR6[5][3][2] = {{{0, 1}, {2, 5}, {3, 4}},
                                 {{0, 2}, {1, 3}, {4, 5}},
                                 {{0, 3}, {2, 4}, {1, 5}},
                                 {{0, 4}, {3, 5}, {1, 2}},
                                 {{0, 5}, {1, 4}, {2, 3}}};

/* The rotation (c, s, t = s/c) that diagonalizes [[app, apq], [apq, aqq]]: the smaller angle,
 * as Golub & Van Loan's sym.schur2, written with one division on the critical path (the loop is
 * bound by this chain of sqrt and divisions): with h = aqq - app, g = 2 apq, r = |(h, g)| and
 * D = |h| + r, tan = sgn(h) g / D and 1 + tan^2 = 2 r / D, so c = D / sqrt(2 r D),
 * s = sgn(h) g / sqrt(2 r D). Tiny entries (r near underflow) take the scaled textbook form. */
static inline void schur2(double app, double aqq, double apq, double *c, double *s, double *t)
{
    const double h = aqq - app, g = 2.0 * apq;
    const double r = sqrt(h * h + g * g);
    if (r > 1e-150 && r < 1e150) {
        const double D = fabs(h) + r, sg = h < 0.0 ? -g : g;
        const double w = 1.0 / sqrt(2.0 * r * D);
        *c = D * w;
        *s = sg * w;
        *t = sg / D;
        return;
    }
    const double th = h / g;
    double tt = 1.0 / (fabs(th) + sqrt(1.0 + th * th));
    if (th < 0.0)
        tt = -tt;
    if (!(fabs(th) < 1e150))
        tt = 0.5 / th;
    *c = 1.0 / sqrt(1.0 + tt * tt);
    *s = tt * *c;
    *t = tt;
}

/* Stage 1: A (d x d symmetric, stride GRAM_MAX) -> near-diagonal; P: eigenvectors (columns).
 * Rotations skip pairs with |a_pq| <= 1e-8 sqrt(a_pp a_qq). Jacobi converges quadratically, so
 * after a sweep whose largest relative |a_pq| was below 1e-4 the rest is ~1e-8: the loop stops
 * there, without a verification sweep, and stage 2 finishes the job. Inlined with a constant d
 * for the common d = 6 (fully unrolled loops). */
RCM_INLINE void jacobi_gram_d(double *A, double *P, const int d)
{
#define AA(i, j) A[(i) * GRAM_MAX + (j)]
#define PP(i, j) P[(i) * GRAM_MAX + (j)]
    for (int i = 0; i < d; ++i)
        for (int j = 0; j < d; ++j)
            PP(i, j) = i == j ? 1.0 : 0.0;
    for (int sweep = 0; sweep < 40; ++sweep) {
        int rotated = 0;
        double worst = 0.0; /* the largest |a_pq| / sqrt(a_pp a_qq) met in this sweep */
        for (int r = 0; r < 5; ++r) {
            double c[3], s[3], t[3];
            int on[3];
            for (int k = 0; k < 3; ++k) {
                const int p = RR6[r][k][0], q = RR6[r][k][1];
                on[k] = 0;
                if (q >= d)
                    continue;
                const double apq = AA(p, q), scale = sqrt(fabs(AA(p, p) * AA(q, q)));
                if (!(fabs(apq) > 1e-8 * scale) || apq == 0.0)
                    continue;
                worst = fabs(apq) > worst * scale ? fabs(apq) / scale : worst;
                schur2(AA(p, p), AA(q, q), apq, &c[k], &s[k], &t[k]);
                on[k] = 1;
            }
            for (int k = 0; k < 3; ++k) {
                if (!on[k])
                    continue;
                rotated = 1;
                const int p = RR6[r][k][0], q = RR6[r][k][1];
                const double cc = c[k], ss = s[k], apq = AA(p, q);
                AA(p, p) -= t[k] * apq;
                AA(q, q) += t[k] * apq;
                AA(p, q) = AA(q, p) = 0.0;
                for (int i = 0; i < d; ++i) {
                    if (i != p && i != q) {
                        const double aip = AA(i, p), aiq = AA(i, q);
                        AA(i, p) = AA(p, i) = cc * aip - ss * aiq;
                        AA(i, q) = AA(q, i) = ss * aip + cc * aiq;
                    }
                    const double pip = PP(i, p), piq = PP(i, q);
                    PP(i, p) = cc * pip - ss * piq;
                    PP(i, q) = ss * pip + cc * piq;
                }
            }
        }
        if (!rotated || worst < 1e-4)
            break;
    }
#undef AA
#undef PP
}

static void jacobi_gram(double *A, double *P, int d)
{
    if (d == 6)
        jacobi_gram_d(A, P, 6);
    else
        jacobi_gram_d(A, P, d);
}

/* Stage 2: orthogonalize the d columns of W (each L long, column i at W + i * L), rotating the
 * columns of P (d x d, stride GRAM_MAX) alike, until every pair has
 * |w_p . w_q| <= 1e-15 |w_p| |w_q|. The norms are recomputed after each rotation (an updated
 * norm would lose the relative accuracy of a tiny singular value). */
RCM_INLINE void jacobi_onesided_d(double *W, const int L, double *P, const int d)
{
    double nrm[GRAM_MAX];
    for (int i = 0; i < d; ++i) {
        double a = 0.0;
        for (int r = 0; r < L; ++r)
            a += W[i * L + r] * W[i * L + r];
        nrm[i] = a;
    }
    for (int sweep = 0; sweep < 30; ++sweep) {
        int rotated = 0;
        for (int r = 0; r < 5; ++r) {
            double c[3], s[3], t[3];
            int on[3];
            for (int k = 0; k < 3; ++k) { /* the three angles of a round, side by side */
                const int p = RR6[r][k][0], q = RR6[r][k][1];
                on[k] = 0;
                if (q >= d)
                    continue;
                const double *wp = W + p * L, *wq = W + q * L;
                double g = 0.0;
                for (int i = 0; i < L; ++i)
                    g += wp[i] * wq[i];
                if (!(fabs(g) > 1e-15 * sqrt(nrm[p] * nrm[q])) || g == 0.0)
                    continue;
                schur2(nrm[p], nrm[q], g, &c[k], &s[k], &t[k]);
                on[k] = 1;
            }
            for (int k = 0; k < 3; ++k) {
                if (!on[k])
                    continue;
                const int p = RR6[r][k][0], q = RR6[r][k][1];
                double *wp = W + p * L, *wq = W + q * L;
                const double cc = c[k], ss = s[k];
                rotated = 1;
                double a = 0.0, b = 0.0;
                for (int i = 0; i < L; ++i) {
                    const double x = wp[i], y = wq[i];
                    wp[i] = cc * x - ss * y;
                    wq[i] = ss * x + cc * y;
                    a += wp[i] * wp[i];
                    b += wq[i] * wq[i];
                }
                nrm[p] = a, nrm[q] = b;
                for (int i = 0; i < d; ++i) {
                    const double x = P[i * GRAM_MAX + p], y = P[i * GRAM_MAX + q];
                    P[i * GRAM_MAX + p] = cc * x - ss * y;
                    P[i * GRAM_MAX + q] = ss * x + cc * y;
                }
            }
        }
        if (!rotated)
            break;
    }
}

static void jacobi_onesided(double *W, int L, double *P, int d)
{
    if (d == 6 && L == 6)
        jacobi_onesided_d(W, 6, P, 6); /* spherical, cartesian6 */
    else if (d == 6 && L == 11)
        jacobi_onesided_d(W, 11, P, 6); /* full on an 11-joint arm */
    else
        jacobi_onesided_d(W, L, P, d);
}

/* control/solvers/dls.py: lambda = lambda_max sqrt(1 - (sigma_min / sigma0)^2) below sigma0. */
static double damping_of(double sigma0, double lambda_max, double smin)
{
    if (smin >= sigma0)
        return 0.0;
    const double r = smin / sigma0;
    return lambda_max * sqrt(1.0 - r * r);
}

/*
 * Damped least squares (eq. 21 with the damping of control/solvers/dls.py) for J (m x k,
 * row-major, row stride ld, m <= GRAM_MAX) and t (m): qd (k), sigma_min and lambda.
 * With the SVD above, exactly the reference's formula q = V diag(s / (s^2 + l^2)) U^T t:
 *   k >= m (W = J^T U = V S):  qd = sum_i w_i (u_i . t) / (|w_i|^2 + l^2)
 *   k <  m (W = J V = U S):    qd = sum_i v_i (w_i . t) / (|w_i|^2 + l^2)
 * terms with a zero denominator dropped, as the reference does. work: max(m, k) * m doubles.
 */
static void dls_solve(double sigma0, double lambda_max, const double *J, int m, int k, int ld,
                      const double *t, double *qd, double *smin_out, double *lam_out,
                      double *work)
{
    double G[GRAM_MAX * GRAM_MAX], P[GRAM_MAX * GRAM_MAX], sig2[GRAM_MAX], proj[GRAM_MAX];
    if (k == 0) {
        *smin_out = 0.0;
        *lam_out = damping_of(sigma0, lambda_max, 0.0);
        return;
    }
    const int wide = k >= m, d = wide ? m : k, L = wide ? k : m;
    for (int i = 0; i < d; ++i)
        for (int j = i; j < d; ++j) {
            double acc = 0.0;
            if (wide)
                for (int c = 0; c < k; ++c)
                    acc += J[i * ld + c] * J[j * ld + c];
            else
                for (int r = 0; r < m; ++r)
                    acc += J[r * ld + i] * J[r * ld + j];
            G[i * GRAM_MAX + j] = G[j * GRAM_MAX + i] = acc;
        }
    jacobi_gram(G, P, d);
    double *W = work; /* d columns of length L */
    for (int i = 0; i < d; ++i)
        for (int x = 0; x < L; ++x) {
            double acc = 0.0;
            if (wide) /* (J^T P)[x, i] */
                for (int r = 0; r < m; ++r)
                    acc += J[r * ld + x] * P[r * GRAM_MAX + i];
            else /* (J P)[x, i] */
                for (int c = 0; c < k; ++c)
                    acc += J[x * ld + c] * P[c * GRAM_MAX + i];
            W[i * L + x] = acc;
        }
    jacobi_onesided(W, L, P, d);
    double smin2 = INFINITY;
    for (int i = 0; i < d; ++i) {
        double a = 0.0, pt = 0.0;
        for (int x = 0; x < L; ++x)
            a += W[i * L + x] * W[i * L + x];
        if (wide)
            for (int r = 0; r < m; ++r)
                pt += P[r * GRAM_MAX + i] * t[r];
        else
            for (int r = 0; r < m; ++r)
                pt += W[i * L + r] * t[r];
        sig2[i] = a;
        proj[i] = pt;
        if (a < smin2)
            smin2 = a;
    }
    const double smin = sqrt(smin2), lam = damping_of(sigma0, lambda_max, smin), lam2 = lam * lam;
    for (int c = 0; c < k; ++c)
        qd[c] = 0.0;
    for (int i = 0; i < d; ++i) {
        const double den = sig2[i] + lam2;
        if (!(den > TINY))
            continue;
        const double f = proj[i] / den;
        if (wide)
            for (int c = 0; c < k; ++c)
                qd[c] += W[i * L + c] * f;
        else
            for (int c = 0; c < k; ++c)
                qd[c] += P[c * GRAM_MAX + i] * f;
    }
    *smin_out = smin;
    *lam_out = lam;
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

static int read_doubles(PyObject *obj, int n, double *dst, const char *what)
{
    npy_intp d[1] = {n};
    PyArrayObject *a = as_array(obj, NPY_DOUBLE, 1, d, what);
    if (!a)
        return -1;
    memcpy(dst, PyArray_DATA(a), sizeof(double) * (size_t)n);
    Py_DECREF(a);
    return 0;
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

/* Read X_ref as a 4x4 of finite numbers, or ControlError. */
static int read_target(PyObject *obj, double *X)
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

static PyTypeObject StepperType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "rcmarm._core.Stepper",
    .tp_basicsize = sizeof(StepperObject),
    .tp_dealloc = (destructor)Stepper_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "A resolved-rates step with the DLS solver, for one robot, mode and parameters.",
    .tp_methods = Stepper_methods,
    .tp_init = (initproc)Stepper_init,
    .tp_new = PyType_GenericNew,
};

/* ------------------------------------------------------------------------------------------ */
/* 6. The task-priority step                                                                    */
/* ------------------------------------------------------------------------------------------ */
/*
 * TaskPriority.step (control/task_priority.py _step_reference) for any stack of built-in tasks
 * solved by saturation in the null space (control/priority/sns.py), in one call: FK of the frames
 * the tasks read, their Jacobians, each task's rows (J_k, t_k) from one C function per task type
 * (6b, TASK_TABLE), the rate bounds of the bound tasks intersected, the SNS levels with their
 * saturation loops, q_des (eq. 23), the blocked joints, the status and the per-task reports.
 *
 * 6a is the solver. sns.py carries the null space of the levels above as an orthonormal basis N
 * (n x c, P = N N^T), and so does this code: every matrix the solver decomposes is M P =
 * (M N) N^T, whose SVD is that of the small M N = U S W^T with right vectors N W. So each
 * decomposition is of an m x c matrix (on the arm: 3 x 11, 6 x 8, then 11 x 2 for the default
 * stack's objective J = I; S N for the saturated rows S), and the next null space is
 * N W[:, rank:]. The SVD needs the complete right factor W (its null space too): a wide M N
 * (m <= c) is first reduced by Householder QR of (M N)^T with column pivoting, B^T Pi = Q [R; 0],
 * then one-sided Jacobi on R^T, and W = Q diag(Z, I); a tall one takes the two Jacobi stages of
 * the DLS solver. The pseudo-inverses, projectors and singular values are unique (given the rank),
 * so they agree with the reference's LAPACK SVD to rounding, and the decisions of the saturation
 * loop are made with the tolerances sns.py uses to make them independent of rounding
 * (SaturationInNullSpace.compile hands them over): the two make the same decisions.
 *
 * sns keeps every level's q_dot within the bounds (it clips), so TaskPriority's overall scaling
 * of the solution is always 1 here and is not computed.
 */

/* Jacobi stages for d > GRAM_MAX (cyclic-by-row order; the stopping rules of jacobi_gram_d and
 * jacobi_onesided_d). Reached only by unusual stacks or arms (large null spaces). */
static void jacobi_gram_g(double *A, double *P, const int d, const int ld)
{
    for (int i = 0; i < d; ++i)
        for (int j = 0; j < d; ++j)
            P[i * ld + j] = i == j ? 1.0 : 0.0;
    for (int sweep = 0; sweep < 40; ++sweep) {
        int rotated = 0;
        double worst = 0.0;
        for (int p = 0; p < d - 1; ++p)
            for (int q = p + 1; q < d; ++q) {
                const double apq = A[p * ld + q], scale = sqrt(fabs(A[p * ld + p] * A[q * ld + q]));
                if (!(fabs(apq) > 1e-8 * scale) || apq == 0.0)
                    continue;
                worst = fabs(apq) > worst * scale ? fabs(apq) / scale : worst;
                double c, s, t;
                schur2(A[p * ld + p], A[q * ld + q], apq, &c, &s, &t);
                rotated = 1;
                A[p * ld + p] -= t * apq;
                A[q * ld + q] += t * apq;
                A[p * ld + q] = A[q * ld + p] = 0.0;
                for (int i = 0; i < d; ++i) {
                    if (i != p && i != q) {
                        const double aip = A[i * ld + p], aiq = A[i * ld + q];
                        A[i * ld + p] = A[p * ld + i] = c * aip - s * aiq;
                        A[i * ld + q] = A[q * ld + i] = s * aip + c * aiq;
                    }
                    const double pip = P[i * ld + p], piq = P[i * ld + q];
                    P[i * ld + p] = c * pip - s * piq;
                    P[i * ld + q] = s * pip + c * piq;
                }
            }
        if (!rotated || worst < 1e-4)
            break;
    }
}

static void jacobi_onesided_g(double *W, const int L, double *P, const int d, const int ld)
{
    double *nrm = W + (size_t)d * L; /* d more doubles after the columns */
    for (int i = 0; i < d; ++i) {
        double a = 0.0;
        for (int r = 0; r < L; ++r)
            a += W[i * L + r] * W[i * L + r];
        nrm[i] = a;
    }
    for (int sweep = 0; sweep < 30; ++sweep) {
        int rotated = 0;
        for (int p = 0; p < d - 1; ++p)
            for (int q = p + 1; q < d; ++q) {
                double *wp = W + p * L, *wq = W + q * L;
                double g = 0.0;
                for (int i = 0; i < L; ++i)
                    g += wp[i] * wq[i];
                if (!(fabs(g) > 1e-15 * sqrt(nrm[p] * nrm[q])) || g == 0.0)
                    continue;
                double c, s, t;
                schur2(nrm[p], nrm[q], g, &c, &s, &t);
                rotated = 1;
                double a = 0.0, b = 0.0;
                for (int i = 0; i < L; ++i) {
                    const double x = wp[i], y = wq[i];
                    wp[i] = c * x - s * y;
                    wq[i] = s * x + c * y;
                    a += wp[i] * wp[i];
                    b += wq[i] * wq[i];
                }
                nrm[p] = a, nrm[q] = b;
                for (int i = 0; i < d; ++i) {
                    const double x = P[i * ld + p], y = P[i * ld + q];
                    P[i * ld + p] = c * x - s * y;
                    P[i * ld + q] = s * x + c * y;
                }
            }
        if (!rotated)
            break;
    }
}

/*
 * SVD of a tall A (m x d, m >= d, row-major, leading dimension lda): A Z = [s_0 u_0, ...],
 * s descending. sig (d), U (column i at U + i * m), Z (d x d, row-major, ldz), orthogonal.
 * With stage1, the two stages of dls_solve: eigenvectors Z0 of A^T A, then one-sided Jacobi on
 * A Z0; without, one-sided Jacobi on A itself (for an A preconditioned by pivoted QR).
 * work: 2 gs^2 + d (m + 1) + d doubles, gs = max(d, GRAM_MAX).
 */
static void svd_tall(const double *A, int m, int d, int lda, double *sig, double *U, double *Z,
                     int ldz, double *work, int stage1)
{
    if (d <= 0)
        return;
    const int gs = d <= GRAM_MAX ? GRAM_MAX : d;
    double *G = work, *P = G + gs * gs, *C = P + gs * gs, *s2 = C + d * (m + 1);
    int idx[64];
    int *ord = d <= 64 ? idx : (int *)(s2 + d); /* d <= 64 always for the arms we know */
    if (stage1) {
        for (int i = 0; i < d; ++i)
            for (int j = i; j < d; ++j) {
                double acc = 0.0;
                for (int r = 0; r < m; ++r)
                    acc += A[r * lda + i] * A[r * lda + j];
                G[i * gs + j] = G[j * gs + i] = acc;
            }
        if (d <= GRAM_MAX)
            jacobi_gram(G, P, d);
        else
            jacobi_gram_g(G, P, d, gs);
    } else {
        for (int i = 0; i < d; ++i)
            for (int j = 0; j < d; ++j)
                P[i * gs + j] = i == j ? 1.0 : 0.0;
    }
    for (int x = 0; x < m; ++x) {
        double row[64];
        for (int i = 0; i < d; ++i)
            row[i] = 0.0;
        for (int c = 0; c < d; ++c) {
            const double a = A[x * lda + c];
            const double *pc = P + c * gs;
            for (int i = 0; i < d; ++i)
                row[i] += a * pc[i];
        }
        for (int i = 0; i < d; ++i)
            C[i * m + x] = row[i];
    }
    if (d <= GRAM_MAX)
        jacobi_onesided(C, m, P, d);
    else
        jacobi_onesided_g(C, m, P, d, gs);
    for (int i = 0; i < d; ++i) {
        double a = 0.0;
        for (int x = 0; x < m; ++x)
            a += C[i * m + x] * C[i * m + x];
        s2[i] = a;
        ord[i] = i;
    }
    for (int i = 1; i < d; ++i) { /* descending, as LAPACK */
        const int o = ord[i];
        int k = i;
        while (k > 0 && s2[ord[k - 1]] < s2[o]) {
            ord[k] = ord[k - 1];
            --k;
        }
        ord[k] = o;
    }
    for (int k = 0; k < d; ++k) {
        const int i = ord[k];
        const double s = sqrt(s2[i]);
        sig[k] = s;
        for (int r = 0; r < d; ++r)
            Z[r * ldz + k] = P[r * gs + i];
        const double f = s > 0.0 ? 1.0 / s : 0.0;
        for (int x = 0; x < m; ++x)
            U[k * m + x] = C[i * m + x] * f;
    }
}

/*
 * SVD of B (m x c, row-major, ldb) with the complete right factor: B = U diag(sig) W[:, :p]^T,
 * p = min(m, c), sig descending; W (c x c, row-major, ldw) orthogonal, its columns after the
 * nonzero singular values spanning the null space of B. U: column i at U + i * m.
 * m > c: the two Jacobi stages on B. m <= c: Householder QR of B^T with column pivoting,
 * B^T Pi = Q [R; 0], then one-sided Jacobi on R^T = U' S Z^T (the pivoting grades R, which
 * leaves R^T's columns nearly orthogonal: ~4 sweeps on the arm's 6 x 8 instead of the 5 + 2 of
 * the two stages), U = Pi U', W = Q diag(Z, I).
 */
static void svd_full(const double *B, int m, int c, int ldb, double *sig, double *U, double *W,
                     int ldw, double *work)
{
    if (m > c) {
        svd_tall(B, m, c, ldb, sig, U, W, ldw, work, 1);
        return;
    }
    double *X = work;       /* column j (row j of B): X + j * c; it then holds the reflector */
    double *tau = X + m * c; /* m */
    double *A = tau + m;     /* m x m: R^T */
    double *Z = A + m * m;   /* m x m */
    double *w2 = Z + m * m;
    int perm[64];
    for (int j = 0; j < m; ++j) {
        perm[j] = j;
        for (int i = 0; i < c; ++i)
            X[j * c + i] = B[j * ldb + i];
    }
    for (int j = 0; j < m; ++j) {
        { /* column pivoting: the remaining row of B with the largest norm */
            int best = j;
            double bn = -1.0;
            for (int k = j; k < m; ++k) {
                double a = 0.0;
                for (int i = j; i < c; ++i)
                    a += X[k * c + i] * X[k * c + i];
                if (a > bn)
                    bn = a, best = k;
            }
            if (best != j) {
                for (int i = 0; i < c; ++i) {
                    const double t = X[j * c + i];
                    X[j * c + i] = X[best * c + i];
                    X[best * c + i] = t;
                }
                for (int i = 0; i < j; ++i) { /* R's rows above j are stored in A */
                    const double t = A[j * m + i];
                    A[j * m + i] = A[best * m + i];
                    A[best * m + i] = t;
                }
                const int t = perm[j];
                perm[j] = perm[best];
                perm[best] = t;
            }
        }
        double *x = X + j * c + j;
        const int L = c - j;
        double xn2 = 0.0;
        for (int i = 1; i < L; ++i)
            xn2 += x[i] * x[i];
        const double alpha = x[0];
        double beta;
        if (xn2 == 0.0) { /* already e_0 times alpha: no reflection */
            tau[j] = 0.0;
            beta = alpha;
        } else {
            beta = -copysign(sqrt(alpha * alpha + xn2), alpha);
            tau[j] = (beta - alpha) / beta;
            const double sc = 1.0 / (alpha - beta);
            for (int i = 1; i < L; ++i)
                x[i] *= sc;
        }
        x[0] = 1.0;
        A[j * m + j] = beta; /* R_jj */
        for (int k = j + 1; k < m; ++k) {
            double *y = X + k * c + j;
            if (tau[j] != 0.0) {
                double s = 0.0;
                for (int i = 0; i < L; ++i)
                    s += x[i] * y[i];
                s *= tau[j];
                for (int i = 0; i < L; ++i)
                    y[i] -= s * x[i];
            }
            A[k * m + j] = y[0]; /* R_jk, i.e. (R^T)_kj */
            A[j * m + k] = 0.0;
        }
    }
    svd_tall(A, m, m, m, sig, U, Z, m, w2, 0);
    { /* Pi^T B = R^T Q1^T: U's rows back in B's order */
        double tmpu[64];
        for (int k = 0; k < m; ++k) {
            for (int x = 0; x < m; ++x)
                tmpu[perm[x]] = U[k * m + x];
            for (int x = 0; x < m; ++x)
                U[k * m + x] = tmpu[x];
        }
    }
    for (int r = 0; r < c; ++r)
        for (int k = 0; k < c; ++k)
            W[r * ldw + k] = (r < m && k < m) ? Z[r * m + k] : (r == k ? 1.0 : 0.0);
    double *sv = w2; /* c: v^T W, row by row (contiguous) */
    for (int j = m - 1; j >= 0; --j) { /* W = H_0 ... H_{m-1} diag(Z, I) */
        if (tau[j] == 0.0)
            continue;
        const double *v = X + j * c + j;
        for (int k = 0; k < c; ++k)
            sv[k] = 0.0;
        for (int i = j; i < c; ++i) {
            const double vi = v[i - j];
            const double *RCM_RESTRICT wr = W + i * ldw;
            for (int k = 0; k < c; ++k)
                sv[k] += vi * wr[k];
        }
        for (int i = j; i < c; ++i) {
            const double ti = tau[j] * v[i - j];
            double *RCM_RESTRICT wr = W + i * ldw;
            for (int k = 0; k < c; ++k)
                wr[k] -= ti * sv[k];
        }
    }
}

/* C (r x k, ldc) = A (r x l, lda) B (l x k, ldb), row by row in axpy form (contiguous rows). */
static void mat_mul(const double *RCM_RESTRICT A, int lda, const double *RCM_RESTRICT B, int ldb,
                    double *RCM_RESTRICT C, int ldc, int r, int l, int k)
{
    for (int i = 0; i < r; ++i) {
        double *ci = C + i * ldc;
        for (int x = 0; x < k; ++x)
            ci[x] = 0.0;
        for (int j = 0; j < l; ++j) {
            const double a = A[i * lda + j];
            const double *bj = B + j * ldb;
            for (int x = 0; x < k; ++x)
                ci[x] += a * bj[x];
        }
    }
}

/* ---------------------------------------------------------------- the sns solver (sns.py) */

/* SaturationInNullSpace.compile(): the damping law, the rank thresholds and the tolerances of
 * its decisions (priority/sns.py task_scale), handed over from Python, never copied here. */
typedef struct {
    int n;
    double sigma0, lambda_max, rcond; /* the solver's parameters (lambda_max 0: no damping) */
    double rcond_sat;                 /* _saturate's rank threshold (priority/base.py RCOND) */
    double bound_tol;                 /* priority/base.py BOUND_TOL */
    double move_tol;                  /* sns.py MOVE_TOL: |a_j| relative to max |a| */
    double s_gap;                     /* sns.py task_scale: an empty [s_lo, s_hi] by less */
} TpSolver;

/* One decomposition of the solver (priority/base.py Decomposition) of M P = (M N) N^T: the
 * singular values, U, and V = N W (n x c, leading dimension n): its first `rank` columns span the
 * row space, the others the rest of range(N). */
typedef struct {
    int p, rank, c;
    double *sig, *U, *V;
} TpDec;

/* Scratch of one step, carved from one block. M = max(n, the largest task dimension). */
typedef struct {
    double *B, *W, *svdw;                 /* the SVD: input, right factor, work */
    double *Vl[2], *Vc, *Vs, *Nb, *Vr;    /* n x n: the levels' V (alternating), the saturation
                                             loop's, N-bar, the RCM rows' (sigma_min) */
    double *sigl, *sigc, *sigs, *sigr;    /* M each */
    double *Ul, *Uc, *Us, *Ur;            /* M x M each */
    double *a, *b, *base, *qtry, *qprev, *besta, *bestb, *vsat, *tmp, *Jb; /* M each */
    int *free_, *sat;                     /* n each */
} TpWork;

static size_t tp_work_size(int n_, int M_)
{
    const size_t n = (size_t)n_, M = (size_t)M_, nn = n * n, MM = M * M;
    const size_t gs = M > GRAM_MAX ? M : GRAM_MAX;
    return 2 * MM + 7 * nn + 4 * M + 4 * MM + 10 * M + 2 * n +
           (5 * MM + 8 * M + 2 * gs * gs + 64); /* the SVD's work (svd_full, svd_tall) */
}

static void tp_carve(double *p, int n_, int M_, TpWork *w)
{
    const size_t n = (size_t)n_, M = (size_t)M_, nn = n * n, MM = M * M;
    w->B = p, p += MM;
    w->W = p, p += MM;
    w->Vl[0] = p, p += nn;
    w->Vl[1] = p, p += nn;
    w->Vc = p, p += nn;
    w->Vs = p, p += nn;
    w->Nb = p, p += nn;
    w->Vr = p, p += nn;
    p += nn; /* spare */
    w->sigl = p, p += M;
    w->sigc = p, p += M;
    w->sigs = p, p += M;
    w->sigr = p, p += M;
    w->Ul = p, p += MM;
    w->Uc = p, p += MM;
    w->Us = p, p += MM;
    w->Ur = p, p += MM;
    w->a = p, p += M;
    w->b = p, p += M;
    w->base = p, p += M;
    w->qtry = p, p += M;
    w->qprev = p, p += M;
    w->besta = p, p += M;
    w->bestb = p, p += M;
    w->vsat = p, p += M;
    w->tmp = p, p += M;
    w->Jb = p, p += M;
    w->free_ = (int *)p, p += n;
    w->sat = (int *)p, p += n;
    w->svdw = p; /* the rest: the SVD's work */
}

/* The decomposition of J N (J: m x n row-major with row stride n, NULL for the identity, m = n;
 * N: n x c with leading dimension n, NULL for the identity, c = n) with rank decided at rcond. */
static void tp_dec(const TpSolver *s, TpWork *w, const double *J, int m, const double *N, int c,
                   double rcond, double *sig, double *U, double *V, TpDec *d)
{
    const int n = s->n;
    const double *B;
    int ldb;
    if (!J && !N) {
        for (int i = 0; i < n; ++i)
            for (int j = 0; j < n; ++j)
                w->B[i * n + j] = i == j ? 1.0 : 0.0;
        B = w->B, ldb = n;
    } else if (!J) {
        /* I N = N: N's columns are orthonormal (a basis of the levels' null space, V's last
         * columns), so its SVD is N = N I I: the singular values 1, U = N, W = I, V = N. (A
         * Jacobi SVD of it would find that to rounding, at the cost of its sweeps.) */
        const int p = c < m ? c : m;
        d->p = p, d->c = c, d->sig = sig, d->U = U, d->V = V;
        d->rank = 0;
        if (c == 0 || m == 0)
            return;
        for (int i = 0; i < p; ++i) {
            sig[i] = 1.0;
            for (int r = 0; r < m; ++r)
                U[i * m + r] = N[r * n + i];
        }
        for (int i = 0; i < c; ++i)
            for (int k = 0; k < c; ++k)
                w->W[i * c + k] = i == k ? 1.0 : 0.0;
        for (int x = 0; x < n; ++x)
            for (int k = 0; k < c; ++k)
                V[x * n + k] = N[x * n + k];
        d->rank = p;
        return;
    } else if (!N) {
        B = J, ldb = n; /* J I = J */
    } else {
        mat_mul(J, n, N, n, w->B, c, m, n, c);
        B = w->B, ldb = c;
    }
    const int p = m < c ? m : c;
    d->p = p, d->c = c, d->sig = sig, d->U = U, d->V = V;
    d->rank = 0;
    if (c == 0 || m == 0)
        return;
    svd_full(B, m, c, ldb, sig, U, w->W, c, w->svdw);
    const double tol = rcond * (p > 0 && sig[0] > 1.0 ? sig[0] : 1.0);
    for (int i = 0; i < p; ++i)
        d->rank += sig[i] > tol;
    if (!N) {
        for (int i = 0; i < n; ++i)
            for (int k = 0; k < c; ++k)
                V[i * n + k] = w->W[i * c + k];
    } else {
        mat_mul(N, n, w->W, c, V, n, n, c, c);
    }
}

/* sns.py task_scale: the largest s in [0, 1] with lb <= s a + b <= ub on the free joints and the
 * joint that limits it (*jout, -1 if none); -1 if no s is feasible. Margins within bound_tol of 0
 * are 0 (a joint at its bound); a joint moves with the level when |a_j| > move_tol max |a_free|. */
static double tp_scale(const TpSolver *s, const double *a, const double *b, const double *lb,
                       const double *ub, const int *free_, int n, int *jout)
{
    double amax = 0.0;
    for (int i = 0; i < n; ++i)
        if (free_[i] && fabs(a[i]) > amax)
            amax = fabs(a[i]);
    const double atol = s->move_tol * amax;
    double s_lo = 0.0, s_hi = INFINITY;
    int j = -1;
    for (int i = 0; i < n; ++i) {
        if (!free_[i])
            continue;
        double lo = lb[i] - b[i], hi = ub[i] - b[i];
        if (fabs(lo) <= s->bound_tol)
            lo = 0.0;
        if (fabs(hi) <= s->bound_tol)
            hi = 0.0;
        if (fabs(a[i]) > atol) {
            const double s1 = lo / a[i], s2 = hi / a[i];
            const double smin = a[i] < 0 ? s2 : s1, smax = a[i] < 0 ? s1 : s2;
            if (smin > s_lo)
                s_lo = smin;
            if (smax < s_hi) { /* np.argmin: the first smallest */
                s_hi = smax;
                j = i;
            }
        } else if (lo > 0.0 || hi < 0.0) {
            *jout = -1; /* a joint the task cannot move is out of its bounds */
            return -1.0;
        }
    }
    if (s_hi >= 1.0) {
        s_hi = 1.0;
        j = -1;
    }
    *jout = j;
    if (s_hi < s_lo - s->s_gap || s_hi < 0.0)
        return -1.0;
    return s_hi;
}

typedef struct {
    double scale, smin, lam;
    int rank;
} TpLevel;

static inline double clip(double x, double lo, double hi)
{
    const double y = x > lo ? x : lo; /* np.clip = minimum(maximum(x, lo), hi) */
    return y < hi ? y : hi;
}

/* y = base - V_r diag(f) U_r^T v, or V_r diag(f) U_r^T v when base is NULL (the damped inverse
 * of a decomposition applied to v). */
static void tp_apply_inv(const TpDec *d, int n, int m, const double *f, const double *v,
                         const double *base, double *y)
{
    double proj[64];
    for (int i = 0; i < d->rank; ++i) {
        double acc = 0.0;
        for (int r = 0; r < m; ++r)
            acc += d->U[i * m + r] * v[r];
        proj[i] = f[i] * acc;
    }
    for (int x = 0; x < n; ++x) {
        double acc = 0.0;
        for (int i = 0; i < d->rank; ++i)
            acc += d->V[x * n + i] * proj[i];
        y[x] = base ? base[x] - acc : acc;
    }
}

/*
 * One level of SaturationInNullSpace (sns.py _level). J (m x n, row stride n; NULL: the
 * identity, an objective over all joints), t (m), N (n x c, leading dimension n; NULL: the
 * identity), d0 = tp_dec(J, N). qd: in the rates of the levels above, out this level's.
 */
static void tp_level(const TpSolver *s, TpWork *w, const double *J, int m, const double *t,
                     const double *N, int c, const TpDec *d0, double *qd, const double *lb,
                     const double *ub, TpLevel *res)
{
    const int n = s->n;
    if (d0->rank == 0) {
        res->scale = 1.0, res->smin = 0.0, res->lam = 0.0, res->rank = 0;
        return;
    }
    double *a = w->a, *b = w->b, *base = w->base, *qt = w->qtry, *qp = w->qprev;
    double f[64];
    int *free_ = w->free_, *sat = w->sat, nsat = 0, have_best = 0;
    double best_s = 0.0, best_smin = 0.0, best_lam = 0.0;
    int best_rank = 0;
    memcpy(qp, qd, sizeof(double) * (size_t)n);
    memcpy(base, qd, sizeof(double) * (size_t)n);
    for (int i = 0; i < n; ++i)
        free_[i] = 1, w->vsat[i] = 0.0;
    TpDec cur = *d0;
    for (int it = 0; it < n + 1; ++it) {
        const double smin = cur.sig[cur.rank - 1];
        const double lam = damping_of(s->sigma0, s->lambda_max, smin), lam2 = lam * lam;
        for (int i = 0; i < cur.rank; ++i)
            f[i] = cur.sig[i] / (cur.sig[i] * cur.sig[i] + lam2);
        tp_apply_inv(&cur, n, m, f, t, NULL, a); /* a = inv t */
        const double *Jb = base;                 /* J base */
        if (J) {
            for (int r = 0; r < m; ++r) {
                double acc = 0.0;
                for (int i = 0; i < n; ++i)
                    acc += J[r * n + i] * base[i];
                w->Jb[r] = acc;
            }
            Jb = w->Jb;
        }
        tp_apply_inv(&cur, n, m, f, Jb, base, b); /* b = base - inv J base */
        int viol = 0;
        for (int i = 0; i < n; ++i) {
            qt[i] = a[i] + b[i];
            viol |= free_[i] && (qt[i] < lb[i] - s->bound_tol || qt[i] > ub[i] + s->bound_tol);
        }
        if (!viol) {
            for (int i = 0; i < n; ++i)
                qd[i] = clip(qt[i], lb[i], ub[i]);
            res->scale = 1.0, res->smin = smin, res->lam = lam, res->rank = cur.rank;
            return;
        }
        int j;
        const double sc = tp_scale(s, a, b, lb, ub, free_, n, &j);
        if (sc >= 0.0 && (!have_best || sc > best_s)) {
            have_best = 1;
            best_s = sc, best_smin = smin, best_lam = lam, best_rank = cur.rank;
            memcpy(w->besta, a, sizeof(double) * (size_t)n);
            memcpy(w->bestb, b, sizeof(double) * (size_t)n);
        }
        if (j < 0) { /* no joint limits s: take the worst violation */
            double worst = -INFINITY;
            j = 0;
            for (int i = 0; i < n; ++i) {
                double o = -INFINITY;
                if (free_[i]) {
                    const double o1 = lb[i] - qt[i], o2 = qt[i] - ub[i];
                    o = o1 >= o2 ? o1 : o2;
                }
                if (o > worst) {
                    worst = o;
                    j = i;
                }
            }
        }
        w->vsat[j] = qt[j] > ub[j] ? ub[j] : lb[j];
        sat[nsat++] = j;
        free_[j] = 0;
        /* _saturate: S P = (S N) N^T; base = qd_prev + (S P)^+ (v_S - S qd_prev), Pbar = P -
         * (S P)^+ (S P), i.e. Nbar = N W_s[:, rank_s:]. */
        TpDec ds;
        {
            double *Bs = w->Nb; /* rows sat of N, nsat x c (Nb is free until Nbar is built) */
            for (int k = 0; k < nsat; ++k)
                for (int i = 0; i < c; ++i)
                    Bs[k * c + i] = N ? N[sat[k] * n + i] : (sat[k] == i ? 1.0 : 0.0);
            const int p = nsat < c ? nsat : c;
            ds.p = p, ds.c = c, ds.sig = w->sigs, ds.U = w->Us, ds.V = w->Vs, ds.rank = 0;
            svd_full(Bs, nsat, c, c, ds.sig, ds.U, w->W, c, w->svdw);
            const double tol = s->rcond_sat * (p > 0 && ds.sig[0] > 1.0 ? ds.sig[0] : 1.0);
            for (int i = 0; i < p; ++i)
                ds.rank += ds.sig[i] > tol;
        }
        /* The saturated rows lost rank: the last joint's rate is fixed by the others (and by the
         * levels above) out of its bounds; stop, with the best scaled configuration. */
        if (ds.rank < nsat)
            break;
        if (N) /* V_s = N W_s */
            mat_mul(N, n, w->W, c, ds.V, n, n, c, c);
        else
            for (int i = 0; i < n; ++i)
                for (int k = 0; k < c; ++k)
                    ds.V[i * n + k] = w->W[i * c + k];
        {
            double fs[64], rhs[64];
            for (int i = 0; i < ds.rank; ++i)
                fs[i] = ds.sig[i] / (ds.sig[i] * ds.sig[i]); /* Decomposition.inverse(0) */
            for (int k = 0; k < nsat; ++k)
                rhs[k] = w->vsat[sat[k]] - qp[sat[k]];
            tp_apply_inv(&ds, n, nsat, fs, rhs, NULL, w->tmp);
            for (int i = 0; i < n; ++i)
                base[i] = qp[i] + w->tmp[i];
        }
        const int cb = c - ds.rank;
        for (int i = 0; i < n; ++i) /* Nbar = V_s[:, rank_s:] */
            for (int k = 0; k < cb; ++k)
                w->Nb[i * n + k] = ds.V[i * n + ds.rank + k];
        tp_dec(s, w, J, m, w->Nb, cb, s->rcond, w->sigc, w->Uc, w->Vc, &cur);
        if (cur.rank < d0->rank || nsat == n)
            break;
    }
    if (!have_best) { /* no feasible scaling at all: the level does nothing */
        res->scale = 0.0, res->smin = d0->sig[d0->rank - 1], res->lam = 0.0, res->rank = d0->rank;
        memcpy(qd, qp, sizeof(double) * (size_t)n);
        return;
    }
    for (int i = 0; i < n; ++i)
        qd[i] = clip(best_s * w->besta[i] + w->bestb[i], lb[i], ub[i]);
    res->scale = best_s, res->smin = best_smin, res->lam = best_lam, res->rank = best_rank;
}

/* The smallest eigenvalue of a symmetric d x d matrix (row-major, leading dimension ld, d <= 64;
 * destroyed): cyclic Jacobi to convergence (numpy's eigvalsh is the reference). */
static double sym_min_eig(double *A, int d, int ld)
{
    if (d <= 0)
        return 0.0;
    for (int sweep = 0; sweep < 50; ++sweep) {
        int rotated = 0;
        for (int p = 0; p < d - 1; ++p)
            for (int q = p + 1; q < d; ++q) {
                const double apq = A[p * ld + q];
                if (!(fabs(apq) > 1e-18 * sqrt(fabs(A[p * ld + p] * A[q * ld + q]))) ||
                    apq == 0.0)
                    continue;
                double c, s, t;
                schur2(A[p * ld + p], A[q * ld + q], apq, &c, &s, &t);
                rotated = 1;
                A[p * ld + p] -= t * apq;
                A[q * ld + q] += t * apq;
                A[p * ld + q] = A[q * ld + p] = 0.0;
                for (int i = 0; i < d; ++i) {
                    if (i == p || i == q)
                        continue;
                    const double aip = A[i * ld + p], aiq = A[i * ld + q];
                    A[i * ld + p] = A[p * ld + i] = c * aip - s * aiq;
                    A[i * ld + q] = A[q * ld + i] = s * aip + c * aiq;
                }
            }
        if (!rotated)
            break;
    }
    double e = A[0];
    for (int i = 1; i < d; ++i)
        if (A[i * ld + i] < e)
            e = A[i * ld + i];
    return e;
}

/* ------------------------------------------------------------------------------------------ */
/* 6b. The stack: a table of levels, one C function per task type                              */
/* ------------------------------------------------------------------------------------------ */
/*
 * A task of the stack is a row of the table below: its registry name (the type_name of a task
 * file, exported as _core.TASK_TYPES), whether it is an equality task (rows J, t of a level) or a
 * bound (an inequality on the joint rates), a setup function that checks the parameters its
 * Task.compile() returned and declares the frames and Jacobians it reads, and a run function
 * that computes, at each step, its J and t (equality) or its rate bounds. To add a task: its
 * Python file with compile(robot) -> (type name, floats, ints), one run function (and setup)
 * here, and one row in TASK_TABLE.
 */

enum { TK_EQUALITY = 0, TK_BOUNDS = 1, TK_LEVEL = 2 }; /* TK_LEVEL: a prioritized inequality */
/* A prioritized inequality's row is violated (and activated) beyond this (task_priority.py
 * ACTIVE_TOL) [m/s, rad/s]. */
#define ACTIVE_TOL RATE_TOL
/* The compiled task types: the rows of TASK_TABLE (their codes, exported as _core.TASK_TYPES). */
enum { TT_RCM = 0, TT_POSE, TT_POSITION, TT_ORIENTATION, TT_POSTURE, TT_LIMIT_AVOIDANCE,
       TT_MANIPULABILITY, TT_JOINT_LIMITS, TT_FX_HALFSPACE, TT_FX_SPHERE, TT_FX_CAPSULE,
       TT_FX_AVOID, TT_FX_LINE, TT_FX_PLANE, TT_FX_CONE, TT_FX_BOX, TT_FX_ELLIPSOID, TT_FX_CONVEX,
       N_TASK_TYPES };
typedef struct Fx Fx; /* a safety task's rows (its block below) */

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
    TpLevel *lres;            /* this step's level results (nlev) */
    double dt, v_max, w_max, p_eps, theta_eps, n_t, n_r, scale_tol, min_depth;
    int eef, rcm, ins, ins_frame, depth_frame;
    int s_eef, s_rcm, s_ins, s_dep;
    double ins_axis[3];
    double *lower, *upper, *vlim, *mid, *inv; /* (n): URDF limits; limit_avoidance's centre, 1/span */
    Plan plan;
    double *scr, *blk;        /* per-step scratch; per-task buffers */
    PyObject *result_cls, *result_keys, *report_cls, *report_keys, *statuses, *empty;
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

/* The saturated twist t (6) of eqs. 16-20 of the pose T (a slot: R row-major, then p) toward the
 * 4 x 4 target X; the errors pe = p_ref - p and rv = log(R_ref R^T); 1 when inside both eps. */
static int pose_twist(const StackObject *s, const double *T, const double *X, double *t,
                      double *pe, double *rv)
{
    double Re[9];
    for (int i = 0; i < 3; ++i) {
        pe[i] = X[4 * i + 3] - T[9 + i];
        for (int j = 0; j < 3; ++j)
            Re[3 * i + j] = X[4 * i] * T[3 * j] + X[4 * i + 1] * T[3 * j + 1] +
                            X[4 * i + 2] * T[3 * j + 2];
    }
    log_so3(Re, rv);
    const int a = sat_zone(pe, s->p_eps, s->n_t, s->v_max, s->dt, t);
    const int b = sat_zone(rv, s->theta_eps, s->n_r, s->w_max, s->dt, t + 3);
    return a && b;
}

static int ts_check_frame(const StackObject *s, int f)
{
    if (f < 0 || f >= s->model->nf) {
        PyErr_Format(PyExc_ValueError, "StackStep: frame index %d out of range", f);
        return -1;
    }
    return 0;
}

/* Register a frame the plan must evaluate. */
static int ts_frame(StackObject *s, int f)
{
    if (ts_check_frame(s, f) < 0)
        return -1;
    for (int i = 0; i < s->nfr_req; ++i)
        if (s->fr_req[i] == f)
            return 0;
    s->fr_req[s->nfr_req++] = f;
    return 0;
}

/* The index of the Jacobian of (frame, point in its coordinates or NULL), registered once. */
static int ts_jac(StackObject *s, int f, const double *pt)
{
    if (ts_frame(s, f) < 0)
        return -1;
    for (int i = 0; i < s->njr; ++i) {
        const JacReq *r = &s->jr[i];
        if (r->frame == f && r->has_pt == (pt != NULL) &&
            (!pt || (r->pt[0] == pt[0] && r->pt[1] == pt[1] && r->pt[2] == pt[2])))
            return i;
    }
    JacReq *r = &s->jr[s->njr];
    memset(r, 0, sizeof(*r));
    r->frame = f;
    r->has_pt = pt != NULL;
    if (pt)
        memcpy(r->pt, pt, 3 * sizeof(double));
    return s->njr++;
}

static int ts_counts(const TsTask *k, const char *what, int nf_ok, int nf_ok2, int ni_ok)
{
    if ((k->nf != nf_ok && k->nf != nf_ok2) || (ni_ok >= 0 && k->ni != ni_ok)) {
        PyErr_Format(PyExc_ValueError, "StackStep: %s: unexpected parameters (%d floats, %d "
                     "ints)", what, k->nf, k->ni);
        return -1;
    }
    return 0;
}

/* ---- rcm (tasks/rcm_stationary.py): f = (gain), i = (rcm frame); state p0. 3 rows: J the
 * linear rows of the frame's Jacobian, t = -gain (p - p0). */
static int setup_rcm(StackObject *s, TsTask *k)
{
    if (ts_counts(k, "rcm", 1, 1, 1) < 0 || (k->jac = ts_jac(s, k->ip[0], NULL)) < 0)
        return -1;
    k->m = 3;
    return 0;
}

static void run_rcm(const StackObject *s, TsTask *k, const StepCtx *c)
{
    const double *p = c->T + 12 * s->jr[k->jac].slot + 9;
    if (!k->has_state) { /* no incision point given: the RCM point where the run starts */
        memcpy(k->state, p, 3 * sizeof(double));
        k->has_state = 1;
    }
    for (int i = 0; i < 3; ++i)
        k->t[i] = (-k->f[0]) * (p[i] - k->state[i]);
    k->J = s->jr[k->jac].J;
}

/* ---- pose (tasks/end_effector_pose.py, rcm_pose.py): f = () (the controller's target) or the
 * fixed target (16, row-major), i = (frame). 6 rows: the frame's Jacobian, the twist. */
static int setup_pose(StackObject *s, TsTask *k)
{
    if (ts_counts(k, "pose", 0, 16, 1) < 0 || (k->jac = ts_jac(s, k->ip[0], NULL)) < 0)
        return -1;
    k->m = 6;
    return 0;
}

static void run_pose(const StackObject *s, TsTask *k, const StepCtx *c)
{
    double pe[3], rv[3];
    const double *X = k->nf ? k->f : c->Xr;
    k->met = pose_twist(s, c->T + 12 * s->jr[k->jac].slot, X, k->t, pe, rv);
    if (!k->nf && c->ff) { /* follows the controller's target: its velocity is added */
        add_feedforward(k->t, c->ff, s->v_max);
        add_feedforward(k->t + 3, c->ff + 3, s->w_max);
    }
    k->J = s->jr[k->jac].J;
}

/* ---- position (tasks/end_effector_position.py): f = (point (3), target (3)), i = (frame,
 * has_point, has_target). 3 rows: the linear Jacobian of the point, eq. 17's v. */
static int setup_position(StackObject *s, TsTask *k)
{
    if (ts_counts(k, "position", 6, 6, 3) < 0 ||
        (k->jac = ts_jac(s, k->ip[0], k->ip[1] ? k->f : NULL)) < 0)
        return -1;
    k->m = 3;
    return 0;
}

static void run_position(const StackObject *s, TsTask *k, const StepCtx *c)
{
    const double *T = c->T + 12 * s->jr[k->jac].slot;
    double p[3], pe[3];
    for (int i = 0; i < 3; ++i) {
        p[i] = T[9 + i];
        if (k->ip[1]) /* X[:3, :3] @ point + X[:3, 3] */
            p[i] = (T[3 * i] * k->f[0] + T[3 * i + 1] * k->f[1] + T[3 * i + 2] * k->f[2]) +
                   T[9 + i];
        const double ref = k->ip[2] ? k->f[3 + i] : c->Xr[4 * i + 3];
        pe[i] = ref - p[i];
    }
    k->met = sat_zone(pe, s->p_eps, s->n_t, s->v_max, s->dt, k->t);
    if (!k->ip[2] && c->ff)
        add_feedforward(k->t, c->ff, s->v_max);
    k->J = s->jr[k->jac].J;
}

/* ---- orientation (tasks/end_effector_orientation.py): f = () or the fixed rotation (9,
 * row-major), i = (frame). 3 rows: the angular Jacobian, eq. 19's omega. */
static int setup_orientation(StackObject *s, TsTask *k)
{
    if (ts_counts(k, "orientation", 0, 9, 1) < 0 || (k->jac = ts_jac(s, k->ip[0], NULL)) < 0)
        return -1;
    k->m = 3;
    return 0;
}

static void run_orientation(const StackObject *s, TsTask *k, const StepCtx *c)
{
    const double *T = c->T + 12 * s->jr[k->jac].slot;
    double Re[9], rv[3];
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) {
            const double *r = k->nf ? k->f + 3 * i : c->Xr + 4 * i;
            Re[3 * i + j] = r[0] * T[3 * j] + r[1] * T[3 * j + 1] + r[2] * T[3 * j + 2];
        }
    log_so3(Re, rv);
    k->met = sat_zone(rv, s->theta_eps, s->n_r, s->w_max, s->dt, k->t);
    if (!k->nf && c->ff)
        add_feedforward(k->t, c->ff + 3, s->w_max);
    k->J = s->jr[k->jac].J + 3 * s->n;
}

/* ---- posture (tasks/posture.py): f = (gain, q_ref (n)), i = the joint rows (m). J = I or its
 * rows, t = -gain (q - q_ref)[rows]. */
static int setup_posture(StackObject *s, TsTask *k)
{
    const int n = s->n;
    if (ts_counts(k, "posture", 1 + n, 1 + n, -1) < 0)
        return -1;
    if (k->ni < 1 || k->ni > 64) {
        PyErr_SetString(PyExc_ValueError, "StackStep: posture: 1 to 64 joint rows expected");
        return -1;
    }
    k->m = k->ni;
    k->identity = k->ni == n;
    for (int r = 0; r < k->ni; ++r) {
        if (k->ip[r] < 0 || k->ip[r] >= n) {
            PyErr_SetString(PyExc_ValueError, "StackStep: posture: joint row out of range");
            return -1;
        }
        k->identity &= k->ip[r] == r;
    }
    return 0;
}

static void run_posture(const StackObject *s, TsTask *k, const StepCtx *c)
{
    for (int r = 0; r < k->m; ++r) {
        const int j = k->ip[r];
        k->t[r] = (-k->f[0]) * (c->q[j] - k->f[1 + j]);
    }
    k->J = k->identity ? NULL : k->Jc;
}

/* ---- limit_avoidance (tasks/joint_limit_avoidance.py): f = (gain). J = I, t = gain grad w,
 * w = -1/(2n) sum ((q - mid) / span)^2 over the bounded joints (URDF limits). */
static int setup_limit_avoidance(StackObject *s, TsTask *k)
{
    if (ts_counts(k, "limit_avoidance", 1, 1, 0) < 0)
        return -1;
    k->m = s->n, k->identity = 1;
    return 0;
}

static void run_limit_avoidance(const StackObject *s, TsTask *k, const StepCtx *c)
{
    const int n = s->n;
    for (int i = 0; i < n; ++i) {
        const double r = (c->q[i] - s->mid[i]) * s->inv[i];
        k->t[i] = (-k->f[0]) * ((r * s->inv[i]) / (double)n);
    }
    k->J = NULL;
}

/* ---- manipulability (tasks/manipulability.py): f = (gain, det_tol), i = (frame). J = I,
 * t = gain grad w, w = sqrt(det(J J^T)) of the frame's 6 x n Jacobian:
 *   dw/dq_a = w tr((J J^T)^-1 dJ/dq_a J^T) = w <dJ/dq_a, G>,  G = (J J^T)^-1 J  (6 x n),
 * with dJ/dq_a = sum_i A_ia (dJ_urdf/dq_i) A (jacobian_derivative). For URDF joints i, j of the
 * chain, column j = [c_v; c_w] = [z_j x d_j; z_j] (revolute, d_j = p - o_j) or [z_j; 0]:
 *   i before j, revolute: d col_j/dq_i = z_i x col_j (both halves; the Jacobi identity)
 *   i at or after j:      d col_j/dq_i = [z_j x Jv_i; 0] (revolute j), 0 (prismatic j)
 * so <d col_j/dq_i, g_j> (g_j = G's column of j's actuated joint) is z_i . (c_v x g_v + c_w x g_w)
 * or Jv_i . (g_v x z_j): with suffix and prefix sums over the chain, O(chain) in all. */
static int setup_manipulability(StackObject *s, TsTask *k)
{
    if (ts_counts(k, "manipulability", 2, 2, 1) < 0 || (k->jac = ts_jac(s, k->ip[0], NULL)) < 0)
        return -1;
    k->m = s->n, k->identity = 1;
    return 0;
}

/* LU with partial pivoting of A (d x d, row-major, in place; LAPACK getrf's choices): the
 * determinant; piv the row order. */
static double lu_det(double *A, int d, int *piv)
{
    double det = 1.0;
    for (int i = 0; i < d; ++i)
        piv[i] = i;
    for (int k = 0; k < d; ++k) {
        int p = k;
        for (int i = k + 1; i < d; ++i)
            if (fabs(A[i * d + k]) > fabs(A[p * d + k]))
                p = i;
        if (p != k) {
            for (int j = 0; j < d; ++j) {
                const double t = A[k * d + j];
                A[k * d + j] = A[p * d + j];
                A[p * d + j] = t;
            }
            const int t = piv[k];
            piv[k] = piv[p];
            piv[p] = t;
            det = -det;
        }
        const double akk = A[k * d + k];
        det *= akk;
        if (akk == 0.0)
            continue;
        for (int i = k + 1; i < d; ++i) {
            const double l = A[i * d + k] / akk;
            A[i * d + k] = l;
            for (int j = k + 1; j < d; ++j)
                A[i * d + j] -= l * A[k * d + j];
        }
    }
    return det;
}

static void run_manipulability(const StackObject *s, TsTask *k, const StepCtx *c)
{
    const int n = s->n;
    const JacReq *r = &s->jr[k->jac];
    const double *J = r->J;
    double M[36], G[6 * 64];
    int piv[6];
    k->J = NULL;
    for (int i = 0; i < 6; ++i)
        for (int j = i; j < 6; ++j) {
            double acc = 0.0;
            for (int x = 0; x < n; ++x)
                acc += J[i * n + x] * J[j * n + x];
            M[i * 6 + j] = M[j * 6 + i] = acc;
        }
    const double det = lu_det(M, 6, piv);
    if (det <= k->f[1]) { /* a singularity: the gradient is returned as zeros */
        for (int x = 0; x < n; ++x)
            k->t[x] = (-k->f[0]) * (-0.0);
        return;
    }
    const double w = sqrt(det);
    for (int x = 0; x < n; ++x) { /* G = M^-1 J, column by column */
        double y[6];
        for (int i = 0; i < 6; ++i) {
            double acc = J[piv[i] * n + x];
            for (int j = 0; j < i; ++j)
                acc -= M[i * 6 + j] * y[j];
            y[i] = acc;
        }
        for (int i = 5; i >= 0; --i) {
            double acc = y[i];
            for (int j = i + 1; j < 6; ++j)
                acc -= M[i * 6 + j] * y[j];
            y[i] = acc / M[i * 6 + i];
        }
        for (int i = 0; i < 6; ++i)
            G[i * n + x] = y[i];
    }
    /* The chain's moving joints: z, the linear column Jv, c = c_v x g_v + c_w x g_w, e. */
    const ModelObject *m = s->model;
    const double *p = c->T + 12 * r->slot + 9;
    double z[64][3], jv[64][3], cc[64][3], ee[64][3], mu[64];
    int src[64], rev[64], L = 0;
    const Frame *ms[64]; /* a multi-source joint (src -1): its terms */
    for (int jj = 0; jj < r->nchain; ++jj) { /* at most 64 moving joints (SS_init) */
        const int sl = r->chain[jj];
        const Frame *F = &m->fr[s->plan.fr[sl]];
        if (F->kind == J_FIXED)
            continue;
        const double *R = c->T + 12 * sl, *o = R + 9;
        double *zz = z[L];
        if (F->kind >= J_REV_X && F->kind <= J_REV_Z) {
            const int a = F->kind - J_REV_X;
            for (int i = 0; i < 3; ++i)
                zz[i] = F->axsgn * R[3 * i + a];
        } else {
            for (int i = 0; i < 3; ++i)
                zz[i] = R[3 * i] * F->u[0] + R[3 * i + 1] * F->u[1] + R[3 * i + 2] * F->u[2];
        }
        rev[L] = F->kind != J_PRISM;
        src[L] = F->src;
        mu[L] = F->mult;
        ms[L] = F;
        double gv[3], gw[3];
        if (F->nterm) { /* g = G A^T for this joint: sum_t tmul_t G[:, tsrc_t], weight 1 */
            src[L] = -1;
            mu[L] = 1.0;
            for (int i = 0; i < 3; ++i) {
                gv[i] = gw[i] = 0.0;
                for (int t = F->t0; t < F->t0 + F->nterm; ++t) {
                    gv[i] += m->tmul[t] * G[i * n + m->tsrc[t]];
                    gw[i] += m->tmul[t] * G[(3 + i) * n + m->tsrc[t]];
                }
            }
        } else {
            for (int i = 0; i < 3; ++i) {
                gv[i] = G[i * n + F->src];
                gw[i] = G[(3 + i) * n + F->src];
            }
        }
        if (rev[L]) {
            const double d[3] = {p[0] - o[0], p[1] - o[1], p[2] - o[2]};
            double t1[3], t2[3];
            cross3(zz, d, jv[L]);
            cross3(jv[L], gv, t1);
            cross3(zz, gw, t2);
            for (int i = 0; i < 3; ++i)
                cc[L][i] = t1[i] + t2[i];
            cross3(gv, zz, ee[L]);
        } else {
            for (int i = 0; i < 3; ++i)
                jv[L][i] = zz[i];
            cross3(zz, gv, cc[L]);
            ee[L][0] = ee[L][1] = ee[L][2] = 0.0;
        }
        ++L;
    }
    double grad[64];
    for (int x = 0; x < n; ++x)
        grad[x] = 0.0;
    double S[3] = {0.0, 0.0, 0.0}, E[3] = {0.0, 0.0, 0.0};
    double dS[64]; /* z_i . sum_{j after i} mult_j c_j */
    for (int i = L - 1; i >= 0; --i) {
        dS[i] = rev[i] ? dot3(z[i], S) : 0.0;
        for (int a = 0; a < 3; ++a)
            S[a] += mu[i] * cc[i][a];
    }
    for (int i = 0; i < L; ++i) {
        for (int a = 0; a < 3; ++a)
            E[a] += mu[i] * ee[i][a];
        const double gi = dS[i] + dot3(jv[i], E);
        if (src[i] >= 0) {
            grad[src[i]] += mu[i] * gi;
        } else { /* d/dq_a = sum_k A[k, a] d/dq_urdf,k */
            for (int t = ms[i]->t0; t < ms[i]->t0 + ms[i]->nterm; ++t)
                grad[m->tsrc[t]] += m->tmul[t] * gi;
        }
    }
    for (int x = 0; x < n; ++x)
        k->t[x] = (-k->f[0]) * (-(w * grad[x]));
}

/* ---- joint_limits (tasks/joint_limits.py, bounds): f = (gain, margin, velocity_scale).
 * max(-s_v qd_max, g (lower + margin - q)/dt) <= qd <= min(s_v qd_max, g (upper - margin - q)/dt),
 * then 0 included. */
static int setup_joint_limits(StackObject *s, TsTask *k)
{
    if (ts_counts(k, "joint_limits", 3, 3, 0) < 0)
        return -1;
    k->m = s->n;
    return 0;
}

static void run_joint_limits(const StackObject *s, TsTask *k, const StepCtx *c)
{
    const double gain = k->f[0], margin = k->f[1], vs = k->f[2], g_dt = gain / s->dt;
    for (int i = 0; i < s->n; ++i) {
        double lo = c->lower[i], hi = c->upper[i];
        if (margin != 0.0) {
            const int both = isfinite(lo) && isfinite(hi);
            const double mid = both ? 0.5 * (lo + hi) : 0.0;
            const double lo2 = lo + margin, hi2 = hi - margin;
            lo = both ? (lo2 < mid ? lo2 : mid) : lo2; /* a margin wider than the range: the middle */
            hi = both ? (hi2 > mid ? hi2 : mid) : hi2;
        }
        const double v = vs * s->vlim[i];
        double l = g_dt * (lo - c->q[i]), u = g_dt * (hi - c->q[i]);
        l = -v >= l ? -v : l; /* np.maximum(-v, ...) */
        u = v <= u ? v : u;
        k->lo[i] = l <= 0.0 ? l : 0.0;
        k->hi[i] = u >= 0.0 ? u : 0.0;
    }
}

typedef struct {
    const char *name;
    int kind;
    int (*setup)(StackObject *, TsTask *);
    void (*run)(const StackObject *, TsTask *, const StepCtx *);
} TaskType;
/* The compiled task types, defined below; the name is the Python task's type_name
 * (Task.compile returns it). */
static const TaskType TASK_TABLE[N_TASK_TYPES];

/* ---- the safety tasks (tasks/fixture.py and one file each; docs/safety.md) ----------------
 * A safety task measures m rows d_i [m], each with a witness point w_i (base frame) fixed to a
 * frame (a Jacobian request of its origin o) and a direction g_i (3): the row of J is
 *   J_i = g_i . J_v(w_i) = g_i . Jv + (r_i x g_i) . Jw,   r_i = w_i - o,
 * the witness point's velocity along g_i (tasks/fixture.py point_jacobian). As a prioritized
 * inequality (TK_LEVEL) each row is bounded below by the velocity damper -share k (d_i - d_safe)
 * where d_i - d_safe < influence (-inf farther); its level holds the rows activated by the
 * step (SS_step). As an equality (a guidance line or plane without tolerance), t = -k d.
 * Floats: (k, d_safe, influence, share, the primitive's parameters, then 7 per body capsule
 * (a, b in its frame, radius) or the point body's offset (3)); ints: (number of capsules,
 * their frames) or (frame, has an offset). Reference: the numpy tasks, geometry/distance.py. */
enum { FX_HALFSPACE = 0, FX_SPHERE, FX_CAPSULE, FX_AVOID, FX_LINE, FX_PLANE, FX_CONE, FX_BOX,
       FX_ELLIPSOID, FX_CONVEX };
/* primitive floats; the convex hull's: (m, T, m facets (normal, offset), T triangles (9)) */
static const int FX_NPRIM[] = {6, 4, 7, 0, 10, 7, 8, 15, 15, 2};
/* the safety tasks' rows of TASK_TABLE are TT_FX_HALFSPACE + FX_* */
_Static_assert(TT_FX_CONVEX - TT_FX_HALFSPACE == FX_CONVEX && TT_FX_ELLIPSOID - TT_FX_HALFSPACE ==
               FX_ELLIPSOID && TT_FX_AVOID - TT_FX_HALFSPACE == FX_AVOID,
               "the FX_* primitives follow the TT_FX_* task types");
#define FX_EPS 1e-18 /* geometry/distance.py EPS: a segment shorter than this is a point [m^2] */
#define FX_HEAD 4
#define FX_TIE 1e-12 /* distance.py TIE: facet values this close are a tie [m] */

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
    double *d, *lo, *J, *tg, *ta, *Ja; /* d, lower bounds, J (m x n); targets, active J and t */
    int *act, nact, actcap, used;
    double *obs;         /* arm avoidance: the other arms' capsules, 7 each (A, B, radius) */
    int nobs, obscap;
    int nfacet, ntri;    /* forbidden_convex: the hull's facets and boundary triangles */
    const double *facets, *tris;
    double *scr;         /* its scratch (2 per facet) */
};

static void fx_free(Fx *x)
{
    if (!x)
        return;
    free(x->bjac);
    free(x->d);
    free(x->act);
    free(x->obs);
    free(x->scr);
    free(x);
}

/* Room for m rows (n joints each); -1 with MemoryError. */
static int fx_reserve(Fx *x, int m, int n)
{
    if (m <= x->cap)
        return 0;
    const size_t r = (size_t)m;
    double *b = (double *)calloc(r * (4 + 2 * (size_t)n) + 1, sizeof(double));
    int *a = (int *)calloc(r + 1, sizeof(int));
    if (!b || !a) {
        free(b);
        free(a);
        PyErr_NoMemory();
        return -1;
    }
    free(x->d);
    free(x->act);
    x->d = b, x->lo = b + r, x->tg = x->lo + r, x->ta = x->tg + r, x->J = x->ta + r;
    x->Ja = x->J + r * (size_t)n;
    x->act = a;
    x->cap = m;
    return 0;
}

static inline void fx_xform(const double *T, const double *a, double *out)
{
    for (int i = 0; i < 3; ++i)
        out[i] = (T[3 * i] * a[0] + T[3 * i + 1] * a[1] + T[3 * i + 2] * a[2]) + T[9 + i];
}

/* |w - o| and the unit normal (w - o)/|w - o| (+z where they coincide): distance.py unit_normal */
static double fx_normal(const double *w, const double *o, double *u)
{
    const double d[3] = {w[0] - o[0], w[1] - o[1], w[2] - o[2]};
    const double nn = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    if (nn > 1e-15) {
        u[0] = d[0] / nn, u[1] = d[1] / nn, u[2] = d[2] / nn;
    } else {
        u[0] = 0.0, u[1] = 0.0, u[2] = 1.0;
    }
    return nn;
}

/* The closest points of segments [p1, q1] and [p2, q2]: Ericson, Real-Time Collision Detection
 * (2005) 5.1.9, as distance.py closest_segment_segment (degenerate and parallel segments). */
static void fx_segseg(const double *p1, const double *q1, const double *p2, const double *q2,
                      double *c1, double *c2)
{
    double d1[3], d2[3], r[3];
    for (int i = 0; i < 3; ++i)
        d1[i] = q1[i] - p1[i], d2[i] = q2[i] - p2[i], r[i] = p1[i] - p2[i];
    const double a = dot3(d1, d1), e = dot3(d2, d2), f = dot3(d2, r), c = dot3(d1, r),
                 b = dot3(d1, d2);
    const int a_ok = a > FX_EPS, e_ok = e > FX_EPS;
    const double sa = a_ok ? a : 1.0, se = e_ok ? e : 1.0;
    const double denom = a * e - b * b, ae = a * e;
    const int par = denom <= 1e-12 * (ae > FX_EPS ? ae : FX_EPS);
    double s = par ? 0.0 : clip((b * f - c * e) / denom, 0.0, 1.0);
    double t = (b * s + f) / se;
    if (t < 0.0)
        s = clip(-c / sa, 0.0, 1.0);
    else if (t > 1.0)
        s = clip((b - c) / sa, 0.0, 1.0);
    t = clip(t, 0.0, 1.0);
    if (!a_ok) {
        s = 0.0;
        t = e_ok ? clip(f / se, 0.0, 1.0) : 0.0;
    } else if (!e_ok) {
        s = clip(-c / sa, 0.0, 1.0);
        t = 0.0;
    }
    for (int i = 0; i < 3; ++i)
        c1[i] = p1[i] + s * d1[i], c2[i] = p2[i] + t * d2[i];
}

/* The row g . J_v(w) of a point w fixed to the frame of Jacobian Jf (6 x n) and origin o. */
static void fx_row(const double *Jf, int n, const double *o, const double *w, const double *g,
                   double *row)
{
    const double r[3] = {w[0] - o[0], w[1] - o[1], w[2] - o[2]};
    double h[3];
    cross3(r, g, h);
    for (int j = 0; j < n; ++j)
        row[j] = (g[0] * Jf[j] + g[1] * Jf[n + j] + g[2] * Jf[2 * n + j]) +
                 (h[0] * Jf[3 * n + j] + h[1] * Jf[4 * n + j] + h[2] * Jf[5 * n + j]);
}


/* The point of triangle (a, b, c) closest to p: Ericson, Real-Time Collision Detection (2005)
 * 5.1.5 (Voronoi regions of the vertices, edges and face). */
static void fx_point_triangle(const double *p, const double *a, const double *b,
                              const double *c, double *out)
{
    double ab[3], ac[3], ap[3], bp[3], cp[3];
    for (int i = 0; i < 3; ++i)
        ab[i] = b[i] - a[i], ac[i] = c[i] - a[i], ap[i] = p[i] - a[i];
    const double d1 = dot3(ab, ap), d2 = dot3(ac, ap);
    if (d1 <= 0.0 && d2 <= 0.0) {
        memcpy(out, a, 3 * sizeof(double));
        return;
    }
    for (int i = 0; i < 3; ++i)
        bp[i] = p[i] - b[i];
    const double d3 = dot3(ab, bp), d4 = dot3(ac, bp);
    if (d3 >= 0.0 && d4 <= d3) {
        memcpy(out, b, 3 * sizeof(double));
        return;
    }
    const double vc = d1 * d4 - d3 * d2;
    if (vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0) {
        const double v = d1 / (d1 - d3);
        for (int i = 0; i < 3; ++i)
            out[i] = a[i] + v * ab[i];
        return;
    }
    for (int i = 0; i < 3; ++i)
        cp[i] = p[i] - c[i];
    const double d5 = dot3(ab, cp), d6 = dot3(ac, cp);
    if (d6 >= 0.0 && d5 <= d6) {
        memcpy(out, c, 3 * sizeof(double));
        return;
    }
    const double vb = d5 * d2 - d1 * d6;
    if (vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0) {
        const double w = d2 / (d2 - d6);
        for (int i = 0; i < 3; ++i)
            out[i] = a[i] + w * ac[i];
        return;
    }
    const double va = d3 * d6 - d5 * d4;
    if (va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0) {
        const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        for (int i = 0; i < 3; ++i)
            out[i] = b[i] + w * (c[i] - b[i]);
        return;
    }
    const double den = 1.0 / (va + vb + vc), v = vb * den, w = vc * den;
    for (int i = 0; i < 3; ++i)
        out[i] = a[i] + ab[i] * v + ac[i] * w;
}

/* Signed distance of segment [A, B] from the polytope {y : F_i . y <= c_i} (m facets, unit
 * normals; 4 floats each) whose boundary is the T triangles tri (9 floats each), as
 * distance.py segment_convex: where the segment touches or enters it, min over the segment of
 * max_i (F_i x - c_i) (<= 0) with that facet's normal; outside, the exact distance: the
 * closest points of the segment and the hull's boundary triangles (the segment against each
 * triangle's edges, its end points against each triangle), in closed form. */
static double fx_convex(const double *A, const double *B, const double *F, int m,
                        const double *tri, int T, double *scr, double *w, double *g)
{
    double dv[3], *alpha = scr, *beta = scr + m;
    for (int i = 0; i < 3; ++i)
        dv[i] = B[i] - A[i];
    for (int i = 0; i < m; ++i) {
        const double *f = F + 4 * i;
        alpha[i] = f[0] * dv[0] + f[1] * dv[1] + f[2] * dv[2];
        beta[i] = (f[0] * A[0] + f[1] * A[1] + f[2] * A[2]) - f[3];
    }
    /* the deepest point of the segment: s in {0, 1} and where two facet planes cross */
    double best_s = 0.0, depth = INFINITY;
    for (int pass = 0; pass < 2; ++pass) {
        const double sv = (double)pass;
        double v = -INFINITY;
        for (int i = 0; i < m; ++i) {
            const double x = beta[i] + sv * alpha[i];
            v = x > v ? x : v;
        }
        if (v < depth)
            depth = v, best_s = sv;
    }
    for (int i = 0; i < m; ++i)
        for (int j = i + 1; j < m; ++j) {
            const double den = alpha[i] - alpha[j];
            if (!(fabs(den) > 1e-15))
                continue;
            const double sv = (beta[j] - beta[i]) / den;
            if (!(sv > 0.0 && sv < 1.0))
                continue;
            double v = -INFINITY;
            for (int k = 0; k < m; ++k) {
                const double x = beta[k] + sv * alpha[k];
                v = x > v ? x : v;
            }
            if (v < depth)
                depth = v, best_s = sv;
        }
    if (depth <= 0.0) { /* touches or enters: the facet of the largest value at best_s */
        /* (best_s is often where two facet planes cross, a tie: the first facet within
         * FX_TIE of the largest, as distance.py, so that rounding does not choose) */
        int fi = 0;
        double v = -INFINITY;
        for (int k = 0; k < m; ++k) {
            const double x = beta[k] + best_s * alpha[k];
            v = x > v ? x : v;
        }
        for (int k = m - 1; k >= 0; --k)
            if (beta[k] + best_s * alpha[k] >= v - FX_TIE)
                fi = k;
        for (int i = 0; i < 3; ++i)
            w[i] = A[i] + best_s * dv[i], g[i] = F[4 * fi + i];
        return depth;
    }
    double dmin = INFINITY, y[3] = {0.0, 0.0, 0.0};
    for (int t = 0; t < T; ++t) {
        const double *v0 = tri + 9 * t, *v1 = v0 + 3, *v2 = v0 + 6;
        const double *ea[3] = {v0, v1, v2}, *eb[3] = {v1, v2, v0}, *ends[2] = {A, B};
        double c1[3], c2[3];
        for (int e = 0; e < 3; ++e) {
            fx_segseg(A, B, ea[e], eb[e], c1, c2);
            const double dd = (c1[0] - c2[0]) * (c1[0] - c2[0]) + (c1[1] - c2[1]) * (c1[1] - c2[1]) +
                              (c1[2] - c2[2]) * (c1[2] - c2[2]);
            if (dd < dmin) {
                dmin = dd;
                memcpy(w, c1, sizeof(c1));
                memcpy(y, c2, sizeof(c2));
            }
        }
        for (int e = 0; e < 2; ++e) {
            fx_point_triangle(ends[e], v0, v1, v2, c2);
            const double *p = ends[e];
            const double dd = (p[0] - c2[0]) * (p[0] - c2[0]) + (p[1] - c2[1]) * (p[1] - c2[1]) +
                              (p[2] - c2[2]) * (p[2] - c2[2]);
            if (dd < dmin) {
                dmin = dd;
                memcpy(w, p, 3 * sizeof(double));
                memcpy(y, c2, sizeof(c2));
            }
        }
    }
    return fx_normal(w, y, g);
}

/* A guidance line or plane is an equality without tolerance (its last primitive float). */
static int fx_kind(int prim, const double *P)
{
    if (prim == FX_LINE)
        return P[9] > 0.0 ? TK_LEVEL : TK_EQUALITY;
    if (prim == FX_PLANE)
        return P[6] > 0.0 ? TK_LEVEL : TK_EQUALITY;
    return TK_LEVEL;
}

static int setup_fixture(StackObject *s, TsTask *k)
{
    const int prim = k->type - TT_FX_HALFSPACE;
    const char *what = TASK_TABLE[k->type].name;
    int np = FX_NPRIM[prim];
    if (prim == FX_CONVEX && k->nf >= FX_HEAD + 2) { /* its hull's size comes first */
        const double m = k->f[FX_HEAD], T = k->f[FX_HEAD + 1];
        if (!(m >= 4 && m <= 100000 && T >= 4 && T <= 200000 && m == floor(m) && T == floor(T))) {
            PyErr_SetString(PyExc_ValueError, "StackStep: forbidden_convex: bad hull sizes");
            return -1;
        }
        np = 2 + 4 * (int)m + 9 * (int)T;
    }
    if (k->nf < FX_HEAD + np || k->ni < 1) {
        PyErr_Format(PyExc_ValueError, "StackStep: %s: unexpected parameters (%d floats, %d "
                     "ints)", what, k->nf, k->ni);
        return -1;
    }
    Fx *x = (Fx *)calloc(1, sizeof(Fx));
    if (!x)
        return (PyErr_NoMemory(), -1);
    k->fx = x;
    x->prim = prim;
    x->gain = k->f[0], x->d_safe = k->f[1], x->infl = k->f[2], x->share = k->f[3];
    x->P = k->f + FX_HEAD;
    x->actcap = s->n; /* at most n rows active at once (rank n) */
    if (prim == FX_CONVEX) {
        x->nfacet = (int)x->P[0], x->ntri = (int)x->P[1];
        x->facets = x->P + 2, x->tris = x->facets + 4 * x->nfacet;
        if (!(x->scr = (double *)malloc(sizeof(double) * (size_t)(2 * x->nfacet + 1))))
            return (PyErr_NoMemory(), -1);
    }
    const int capsules = prim <= FX_AVOID || prim == FX_CONVEX;
    if (capsules) {
        const int nb = k->ip[0];
        if (nb < 0 || k->ni != 1 + nb || k->nf != FX_HEAD + np + 7 * nb || (nb == 0 && prim != FX_AVOID)) {
            PyErr_Format(PyExc_ValueError, "StackStep: %s: unexpected body capsules", what);
            return -1;
        }
        x->nbody = nb;
        x->bgeo = x->P + np;
        if (!(x->bjac = (int *)malloc(sizeof(int) * (size_t)(nb + 1))))
            return (PyErr_NoMemory(), -1);
        for (int b = 0; b < nb; ++b)
            if ((x->bjac[b] = ts_jac(s, k->ip[1 + b], NULL)) < 0)
                return -1;
        x->mpt = prim == FX_AVOID ? 0 : nb;
    } else {
        if (k->ni != 2 || k->nf != FX_HEAD + np + 3) {
            PyErr_Format(PyExc_ValueError, "StackStep: %s: unexpected parameters (%d floats, "
                         "%d ints)", what, k->nf, k->ni);
            return -1;
        }
        if ((x->pjac = ts_jac(s, k->ip[0], NULL)) < 0)
            return -1;
        x->has_off = k->ip[1] != 0;
        x->off = x->P + np;
        const int eq = fx_kind(prim, x->P) == TK_EQUALITY;
        x->mpt = prim == FX_LINE ? (eq ? 2 : 1) : prim == FX_PLANE ? (eq ? 1 : 2) :
                 prim == FX_BOX ? 6 : 1;
    }
    k->kind = fx_kind(prim, x->P);
    k->m = k->kind == TK_EQUALITY ? x->mpt : 0; /* a level's rows are its active ones */
    return fx_reserve(x, x->mpt > 0 ? x->mpt : 1, s->n);
}


/* The rows of a capsule body: d (before d_safe), J. */
static void fx_capsule_rows(const StackObject *s, Fx *x, const StepCtx *c)
{
    const int n = s->n;
    const double *P = x->P;
    for (int b = 0; b < x->nbody; ++b) {
        const JacReq *r = &s->jr[x->bjac[b]];
        const double *T = c->T + 12 * r->slot, *o = T + 9, *geo = x->bgeo + 7 * b;
        double A[3], B[3], w[3], g[3], d;
        fx_xform(T, geo, A);
        fx_xform(T, geo + 3, B);
        const double rad = geo[6];
        if (x->prim == FX_AVOID) { /* one row per (own capsule, other capsule), i-major */
            for (int j = 0; j < x->nobs; ++j) {
                const double *ob = x->obs + 7 * j;
                double c2[3];
                const int i = b * x->nobs + j;
                fx_segseg(A, B, ob, ob + 3, w, c2);
                x->d[i] = (fx_normal(w, c2, g) - rad) - ob[6];
                if (x->d[i] - x->d_safe < x->infl) /* farther rows are not bounded */
                    fx_row(r->J, n, o, w, g, x->J + (size_t)i * n);
                else
                    memset(x->J + (size_t)i * n, 0, sizeof(double) * (size_t)n);
            }
            continue;
        }
        if (x->prim == FX_HALFSPACE) { /* the lower end point along the normal */
            const double *pt = P, *nn = P + 3;
            const double da = (A[0] - pt[0]) * nn[0] + (A[1] - pt[1]) * nn[1] + (A[2] - pt[2]) * nn[2];
            const double db = (B[0] - pt[0]) * nn[0] + (B[1] - pt[1]) * nn[1] + (B[2] - pt[2]) * nn[2];
            memcpy(w, da <= db ? A : B, sizeof(w));
            memcpy(g, nn, sizeof(g));
            d = da <= db ? da : db;
        } else if (x->prim == FX_SPHERE) { /* the segment's point closest to the center */
            const double *ce = P;
            double dv[3], pa[3];
            for (int i = 0; i < 3; ++i)
                dv[i] = B[i] - A[i], pa[i] = ce[i] - A[i];
            const double dd = dot3(dv, dv);
            const double sp = dd > FX_EPS ? clip(dot3(pa, dv) / dd, 0.0, 1.0) : 0.0;
            for (int i = 0; i < 3; ++i)
                w[i] = A[i] + sp * dv[i];
            d = fx_normal(w, ce, g) - P[3];
        } else if (x->prim == FX_CAPSULE) {
            double c2[3];
            fx_segseg(A, B, P, P + 3, w, c2);
            d = fx_normal(w, c2, g) - P[6];
        } else { /* FX_CONVEX */
            d = fx_convex(A, B, x->facets, x->nfacet, x->tris, x->ntri, x->scr, w, g);
        }
        x->d[b] = d - rad;
        fx_row(r->J, n, o, w, g, x->J + (size_t)b * n);
    }
}

/* The rows of a point body (guidance and workspace tasks). */
static void fx_point_rows(const StackObject *s, Fx *x, const StepCtx *c)
{
    const int n = s->n;
    const JacReq *r = &s->jr[x->pjac];
    const double *T = c->T + 12 * r->slot, *o = T + 9, *P = x->P;
    double p[3], g[6][3];
    if (x->has_off)
        fx_xform(T, x->off, p);
    else
        memcpy(p, o, sizeof(p));
    const int eq = fx_kind(x->prim, P) == TK_EQUALITY;
    switch (x->prim) {
    case FX_LINE: { /* E (p - origin); tolerance - |E (p - origin)| */
        const double *E = P + 3;
        const double v[3] = {p[0] - P[0], p[1] - P[1], p[2] - P[2]};
        const double e0 = dot3(E, v), e1 = dot3(E + 3, v);
        if (eq) {
            x->d[0] = e0, x->d[1] = e1;
            memcpy(g[0], E, 3 * sizeof(double));
            memcpy(g[1], E + 3, 3 * sizeof(double));
        } else {
            const double rho = sqrt(e0 * e0 + e1 * e1);
            for (int i = 0; i < 3; ++i)
                g[0][i] = rho > 1e-12 ? -(E[i] * (e0 / rho) + E[3 + i] * (e1 / rho)) : -0.0;
            x->d[0] = P[9] - rho;
        }
        break;
    }
    case FX_PLANE: { /* n . (p - origin); tolerance -+ it */
        const double *nn = P + 3;
        const double h = (p[0] - P[0]) * nn[0] + (p[1] - P[1]) * nn[1] + (p[2] - P[2]) * nn[2];
        if (eq) {
            x->d[0] = h;
            memcpy(g[0], nn, 3 * sizeof(double));
        } else {
            x->d[0] = P[6] - h, x->d[1] = P[6] + h;
            for (int i = 0; i < 3; ++i)
                g[0][i] = -nn[i], g[1][i] = nn[i];
        }
        break;
    }
    case FX_CONE: { /* z sin a - rho cos a */
        const double *ax = P + 3, sa = P[6], ca = P[7];
        const double wv[3] = {p[0] - P[0], p[1] - P[1], p[2] - P[2]};
        const double z = dot3(ax, wv);
        const double rr[3] = {wv[0] - z * ax[0], wv[1] - z * ax[1], wv[2] - z * ax[2]};
        const double rho = sqrt(rr[0] * rr[0] + rr[1] * rr[1] + rr[2] * rr[2]);
        for (int i = 0; i < 3; ++i)
            g[0][i] = sa * ax[i] - (rho > 1e-12 ? ca * rr[i] / rho : 0.0);
        x->d[0] = z * sa - rho * ca;
        break;
    }
    case FX_BOX: { /* h -+ R^T (p - c) */
        const double *R = P, *ce = P + 9, *hh = P + 12;
        const double v[3] = {p[0] - ce[0], p[1] - ce[1], p[2] - ce[2]};
        for (int i = 0; i < 3; ++i) {
            const double xi = R[i] * v[0] + R[3 + i] * v[1] + R[6 + i] * v[2];
            x->d[i] = hh[i] - xi, x->d[3 + i] = hh[i] + xi;
            for (int j = 0; j < 3; ++j)
                g[i][j] = -R[3 * j + i], g[3 + i][j] = R[3 * j + i];
        }
        break;
    }
    default: { /* FX_ELLIPSOID: (1 - |y|) min(s), y = R^T (p - c) / s */
        const double *R = P, *ce = P + 9, *sx = P + 12;
        const double v[3] = {p[0] - ce[0], p[1] - ce[1], p[2] - ce[2]};
        double y[3], ys[3];
        for (int i = 0; i < 3; ++i)
            y[i] = (R[i] * v[0] + R[3 + i] * v[1] + R[6 + i] * v[2]) / sx[i];
        const double f = sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2]);
        double smin = sx[0];
        for (int i = 1; i < 3; ++i)
            smin = sx[i] < smin ? sx[i] : smin;
        for (int i = 0; i < 3; ++i)
            ys[i] = y[i] / sx[i];
        for (int i = 0; i < 3; ++i) {
            const double gi = f > 1e-12 ? (R[3 * i] * ys[0] + R[3 * i + 1] * ys[1] +
                                           R[3 * i + 2] * ys[2]) / f : 0.0;
            g[0][i] = -smin * gi;
        }
        x->d[0] = (1.0 - f) * smin;
        break;
    }
    }
    for (int i = 0; i < x->mpt; ++i)
        fx_row(r->J, n, o, p, g[i], x->J + (size_t)i * n);
}

static void run_fixture(const StackObject *s, TsTask *k, const StepCtx *c)
{
    Fx *x = k->fx;
    x->m = x->prim == FX_AVOID ? x->nbody * x->nobs : x->mpt;
    if (x->nbody)
        fx_capsule_rows(s, x, c);
    else
        fx_point_rows(s, x, c);
    if (k->kind == TK_EQUALITY) { /* t = -k e */
        for (int i = 0; i < x->m; ++i)
            k->t[i] = (-x->gain) * x->d[i];
        k->J = x->J;
        return;
    }
    for (int i = 0; i < x->m; ++i) { /* the velocity damper (DistanceTask.bounds) */
        const double e = x->d[i] - x->d_safe;
        x->lo[i] = e < x->infl ? x->share * ((-x->gain) * e) : -INFINITY;
        x->act[i] = 0;
    }
    x->nact = 0;
}

/* The largest violation of a prioritized inequality's bounds by qd (0 when met). */
static double fx_violation(const Fx *x, int n, const double *qd)
{
    double viol = 0.0;
    for (int i = 0; i < x->m; ++i) {
        if (!isfinite(x->lo[i]))
            continue;
        double v = 0.0;
        for (int j = 0; j < n; ++j)
            v += x->J[(size_t)i * n + j] * qd[j];
        if (x->lo[i] - v > viol)
            viol = x->lo[i] - v;
    }
    return viol;
}

/* Activate the most violated inactive row (TaskPriority._solve_active): 1 if one was. */
static int fx_activate(Fx *x, int n, const double *qd, double tol)
{
    int best = -1;
    double worst = -INFINITY;
    if (x->nact >= x->actcap)
        return 0;
    for (int i = 0; i < x->m; ++i) {
        if (x->act[i] || !isfinite(x->lo[i]))
            continue;
        double v = 0.0;
        for (int j = 0; j < n; ++j)
            v += x->J[(size_t)i * n + j] * qd[j];
        const double viol = x->lo[i] - v;
        if (viol > worst) {
            worst = viol;
            best = i;
        }
    }
    if (best < 0 || !(worst > tol))
        return 0;
    x->act[best] = 1;
    x->tg[best] = x->lo[best];
    x->nact = 0; /* the level: the active rows in row order */
    for (int i = 0; i < x->m; ++i)
        if (x->act[i]) {
            memcpy(x->Ja + (size_t)x->nact * n, x->J + (size_t)i * n, sizeof(double) * (size_t)n);
            x->ta[x->nact++] = x->tg[i];
        }
    return 1;
}


static const TaskType TASK_TABLE[N_TASK_TYPES] = {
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

static void SS_clear_data(StackObject *self)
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

static void SS_dealloc(StackObject *self)
{
    SS_clear_data(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* A sequence of numbers into a new array (count in *cnt); ints when as_int. */
static void *read_params(PyObject *obj, int as_int, int *cnt, const char *what)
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
static int SS_init(StackObject *self, PyObject *args, PyObject *kwds)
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

/* An instance of the record class cls with the fields keys[i] = vals[i] (references stolen),
 * built as object.__new__(cls) and its __dict__ filled (the dataclass's __init__ is not run). */
static PyObject *new_record(const StackObject *s, PyObject *cls, PyObject *keys, PyObject **vals,
                            int nv)
{
    PyObject *obj = NULL, *dict = NULL;
    int ok = 1;
    for (int i = 0; i < nv; ++i)
        ok &= vals[i] != NULL;
    if (ok)
        obj = ((PyTypeObject *)cls)->tp_new((PyTypeObject *)cls, s->empty, NULL);
    if (obj)
        dict = PyObject_GenericGetDict(obj, NULL);
    ok = dict != NULL;
    for (int i = 0; i < nv; ++i) {
        if (ok && PyDict_SetItem(dict, PyTuple_GET_ITEM(keys, i), vals[i]) < 0)
            ok = 0;
        Py_XDECREF(vals[i]);
    }
    Py_XDECREF(dict);
    if (!ok)
        Py_CLEAR(obj);
    return obj;
}

static PyObject *ss_report(const StackObject *s, const TsTask *k, double res, double scale,
                           int rank, double smin, double lam)
{
    Py_INCREF(k->name);
    Py_INCREF(k->type_name);
    PyObject *v[7] = {k->name, k->type_name, PyFloat_FromDouble(res), PyFloat_FromDouble(scale),
                      PyLong_FromLong(rank), PyFloat_FromDouble(smin), PyFloat_FromDouble(lam)};
    return new_record(s, s->report_cls, s->report_keys, v, 7);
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

/*
 * step(q, X_ref) -> StepResult: TaskPriority._step_reference with the sns solver, in one call.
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
    tp_carve(self->scr, n, self->M, &w);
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
    npy_intp dn[1] = {n}, d6[1] = {6};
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
    double pe[3], rv[3];
    pose_twist(self, T + 12 * self->s_eef, Xr, tw, pe, rv);
    if (has_ff) {
        add_feedforward(tw, ff, self->v_max);
        add_feedforward(tw + 3, ff + 3, self->w_max);
    }
    const double perr = norm3(pe), oerr = norm3(rv);

    /* The tasks: each level's J and t; the bounds, intersected (and JointLimits()). */
    int ntrack = 0, nmet = 0, moving_wanted = 0;
    for (int l = 0; l < self->nlev; ++l) {
        TsTask *k = &self->tasks[self->lev[l]];
        k->met = 0;
        TASK_TABLE[k->type].run(self, k, &ctx);
        ntrack += k->tracks;
        nmet += k->tracks && k->met;
        for (int r = 0; r < k->m; ++r)
            moving_wanted |= k->t[r] != 0.0;
    }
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
    double sigma_min = 0.0;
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
    PyObject *reps = PyTuple_New(nrep), *blocked = NULL;
    if (!reps) {
        Py_DECREF(o_qn);
        Py_DECREF(o_qd);
        Py_DECREF(o_tw);
        return NULL;
    }
    int status;
    double damping = 0.0, scale = 1.0;
    if (converged) { /* no motion; residuals |t_k| */
        memcpy(q_next, q, sizeof(double) * (size_t)n);
        memset(qd, 0, sizeof(double) * (size_t)n);
        status = 0;
        blocked = PyTuple_New(0);
        for (int l = 0; l < self->nlev; ++l) {
            const TsTask *k = &self->tasks[self->lev[l]];
            const double res = k->kind == TK_LEVEL ? fx_violation(k->fx, n, qd)
                                                   : norm_n(k->t, k->m);
            PyTuple_SET_ITEM(reps, l, ss_report(self, k, res, 1.0, 0, 0.0, 0.0));
        }
    } else {
        /* The prioritized inequalities (TaskPriority._solve_active): the levels are solved,
         * then the most violated inactive row of each such task enters its level as the
         * equality J_i qd = its bound, and the levels are solved again, until no row is
         * violated (at most one pass per row). */
        int rows = 0;
        for (int l = 0; l < self->nlev; ++l) {
            const TsTask *k = &self->tasks[self->lev[l]];
            rows += k->kind == TK_LEVEL ? k->fx->m : 0;
        }
        for (int pass = 0; pass <= rows; ++pass) {
            /* The levels, each in the null space N of those above (N = I, then V[:, rank:]). */
            const double *N = NULL;
            int c = n, vb = 0;
            memset(qd, 0, sizeof(double) * (size_t)n);
            scale = 1.0, damping = 0.0;
            for (int l = 0; l < self->nlev; ++l) {
                TsTask *k = &self->tasks[self->lev[l]];
                const double *J = k->J, *t = k->t;
                int mk = k->m;
                if (k->kind == TK_LEVEL) { /* its active rows, if any */
                    k->fx->used = k->fx->nact > 0;
                    if (!k->fx->used)
                        continue;
                    J = k->fx->Ja, t = k->fx->ta, mk = k->fx->nact;
                }
                TpDec d;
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
                if (k->kind == TK_LEVEL)
                    more |= fx_activate(k->fx, n, qd, ACTIVE_TOL);
            }
            if (!more)
                break;
        }
        for (int l = 0; l < self->nlev; ++l) { /* the reports, with the final q̇ */
            const TsTask *k = &self->tasks[self->lev[l]];
            const TpLevel *r = &self->lres[l];
            if (k->kind == TK_LEVEL && !k->fx->used)
                PyTuple_SET_ITEM(reps, l, ss_report(self, k, fx_violation(k->fx, n, qd), 1.0,
                                                    0, 0.0, 0.0));
            else
                PyTuple_SET_ITEM(reps, l, ss_report(
                    self, k, k->kind == TK_LEVEL ? fx_violation(k->fx, n, qd)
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
        blocked = PyTuple_New(nb);
        if (blocked)
            for (int i = 0, k = 0; i < n; ++i)
                if (w.free_[i]) {
                    PyObject *name = PyTuple_GET_ITEM(m->joint_names, i);
                    Py_INCREF(name);
                    PyTuple_SET_ITEM(blocked, k++, name);
                }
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
        PyTuple_SET_ITEM(reps, self->nlev + l, ss_report(self, k, viol, 1.0, 0, 0.0, 0.0));
    }
    int ok = blocked != NULL;
    for (int i = 0; i < nrep; ++i)
        ok &= PyTuple_GET_ITEM(reps, i) != NULL;
    if (!ok) {
        Py_XDECREF(blocked);
        Py_DECREF(reps);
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
    PyObject *st = PyTuple_GET_ITEM(self->statuses, status);
    Py_INCREF(st);
    PyObject *v[11] = {(PyObject *)o_qn, (PyObject *)o_qd, (PyObject *)o_tw, st,
                       PyFloat_FromDouble(perr), PyFloat_FromDouble(oerr),
                       PyFloat_FromDouble(sigma_min), PyFloat_FromDouble(damping),
                       PyFloat_FromDouble(scale), blocked, reps};
    return new_record(self, self->result_cls, self->result_keys, v, 11);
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
    {"set_obstacles", (PyCFunction)(void (*)(void))SS_set_obstacles, METH_FASTCALL,
     "set_obstacles(k, A, B, radii): the other arms' capsules arm_avoidance task k avoids "
     "from the next step on ((p, 3), (p, 3), (p,) [m], this arm's base frame)."},
    {"set_state", (PyCFunction)(void (*)(void))SS_set_state, METH_FASTCALL,
     "set_state(k, state): the run's state of task k (the rcm task's incision point (3,); "
     "None: the RCM point at the next step)."},
    {NULL, NULL, 0, NULL}};

static PyTypeObject SSType = {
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

/* ------------------------------------------------------------------------------------------ */
/* 7. Module                                                                                    */
/* ------------------------------------------------------------------------------------------ */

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
    fk_rows = fk_rows_base;
    jac_rows = jac_rows_base;
    fold_rows = fold_rows_base;
    simd_avx2 = 0;
#if RCM_AVX2_CLONE
    __builtin_cpu_init();
    if (want && __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) {
        fk_rows = fk_rows_avx2;
        jac_rows = jac_rows_avx2;
        fold_rows = fold_rows_avx2;
        simd_avx2 = 1;
    }
#endif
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

static PyMethodDef module_methods[] = {
    {"_svd_full", py_svd_full, METH_O,
     "_svd_full(B) -> (sig, Ut, W): the task-priority step's SVD, B = Ut.T diag(sig) "
     "W[:, :p].T (tests)."},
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
    if (PyType_Ready(&ModelType) < 0 || PyType_Ready(&StepperType) < 0 ||
        PyType_Ready(&SSType) < 0)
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
    Py_INCREF(&StepperType);
    Py_INCREF(&SSType);
    if (PyModule_AddObject(m, "Model", (PyObject *)&ModelType) < 0 ||
        PyModule_AddObject(m, "Stepper", (PyObject *)&StepperType) < 0 ||
        PyModule_AddObject(m, "StackStep", (PyObject *)&SSType) < 0) {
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
