/*
 * rcmarm._core: the model and its kernels, shared by the units that evaluate it (model.c,
 * batch.c, fold.c, the stack): sin/cos of many angles, the model's frames and plans,
 * the FK and Jacobian kernels written over "lanes" (NL configurations side by side; NL = 1 for a
 * single call), and the model's input checks (model.c).
 *
 * The kernels are static inline (always_inline) here so that each caller gets its own copy,
 * specialized for its NL and, in the batch units, compiled again in the AVX2+FMA clones
 * (RCM_TARGET_AVX2): a call across units would lose both. The reference is the Python code
 * (kinematics/fk.py, kinematics/jacobian.py) on the same flat arrays (model/tree.py,
 * model/coupling.py).
 */
#ifndef RCM_KINEMATICS_H
#define RCM_KINEMATICS_H

#include "core.h"

/* ---------------------------------------------------------------- sin and cos */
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

/* ---------------------------------------------------------------- model data */

/* How the joint into a frame moves it. Revolute joints about a coordinate axis (the common
 * case: URDF exports) rotate two columns; others use Rodrigues with precomputed products. */
enum { J_FIXED = 0, J_REV_X, J_REV_Y, J_REV_Z, J_REV, J_PRISM };

#define RCM_LANES 8      /* configurations per batch block: 2 AVX2 registers a quantity */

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

/* ---------------------------------------------------------------- batches */

/* The rows of a batch Q (N, n) as read in place (batch.c read_Q). */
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

/* ---------------------------------------------------------------- model.c */

RCM_API void plan_free(Plan *p);
RCM_API int plan_build(const ModelObject *m, const int *sel, int nsel, Plan *pl);
RCM_API const Plan *chain_plan(ModelObject *m, int f);
RCM_API int check_ready(const ModelObject *self);
/* Input checks: 0 (or the frame index), or -1 with the error set. */
RCM_API int read_q(const ModelObject *m, PyObject *obj, double *dst);
RCM_API int read_frame(const ModelObject *m, PyObject *obj);
RCM_API int read_point(PyObject *obj, double *pt);
RCM_API int read_doubles(PyObject *obj, int n, double *dst, const char *what);
RCM_API int read_target(PyObject *obj, double *X);
RCM_API PyArrayObject *as_array(PyObject *obj, int type, int nd, const npy_intp *dims,
                                const char *what);

/* ---------------------------------------------------------------- batch.c, fold.c */

RCM_API int read_Q(const ModelObject *m, PyObject *obj, Rows *in);
RCM_API double *read_out(PyObject *obj, npy_intp size);
/* The Model methods of batch.c and fold.c (model.c's method table). */
RCM_API PyObject *Model_fk_rows(ModelObject *self, PyObject *const *args, Py_ssize_t nargs);
RCM_API PyObject *Model_jacobian_rows(ModelObject *self, PyObject *const *args,
                                      Py_ssize_t nargs);
RCM_API PyObject *Model_fold_rows(ModelObject *self, PyObject *args);
/* The batch kernels in use (module.c _set_simd): the AVX2+FMA clones when want_avx2 (the
 * caller checked the CPU) and they are compiled; returns 1 for the clones. */
RCM_API int batch_select(int want_avx2);
RCM_API int fold_select(int want_avx2);

#endif /* RCM_KINEMATICS_H */
