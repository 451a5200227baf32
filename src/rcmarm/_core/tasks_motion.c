/*
 * rcmarm._core: the motion tasks of the stack (control/tasks/).
 *
 * The task helpers (frames, Jacobian requests, the pose twist) and one set-up and run function
 * per motion task type: rcm, pose, position, orientation, posture, limit_avoidance,
 * manipulability, joint_limits (TASK_TABLE, stack_setup.c).
 */
#include "stack.h"

/* The saturated twist t (6) of eqs. 16-20 of the pose T (a slot: R row-major, then p) toward the
 * 4 x 4 target X; the errors pe = p_ref - p and rv = log(R_ref R^T); 1 when inside both eps. */
int pose_twist(const StackObject *s, const double *T, const double *X, double *t,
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

int ts_check_frame(const StackObject *s, int f)
{
    if (f < 0 || f >= s->model->nf) {
        PyErr_Format(PyExc_ValueError, "StackStep: frame index %d out of range", f);
        return -1;
    }
    return 0;
}

/* Register a frame the plan must evaluate. */
int ts_frame(StackObject *s, int f)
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
int ts_jac(StackObject *s, int f, const double *pt)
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

int ts_counts(const TsTask *k, const char *what, int nf_ok, int nf_ok2, int ni_ok)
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
int setup_rcm(StackObject *s, TsTask *k)
{
    if (ts_counts(k, "rcm", 1, 1, 1) < 0 || (k->jac = ts_jac(s, k->ip[0], NULL)) < 0)
        return -1;
    k->m = 3;
    return 0;
}

void run_rcm(const StackObject *s, TsTask *k, const StepCtx *c)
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
int setup_pose(StackObject *s, TsTask *k)
{
    if (ts_counts(k, "pose", 0, 16, 1) < 0 || (k->jac = ts_jac(s, k->ip[0], NULL)) < 0)
        return -1;
    k->m = 6;
    return 0;
}

void run_pose(const StackObject *s, TsTask *k, const StepCtx *c)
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
int setup_position(StackObject *s, TsTask *k)
{
    if (ts_counts(k, "position", 6, 6, 3) < 0 ||
        (k->jac = ts_jac(s, k->ip[0], k->ip[1] ? k->f : NULL)) < 0)
        return -1;
    k->m = 3;
    return 0;
}

void run_position(const StackObject *s, TsTask *k, const StepCtx *c)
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
int setup_orientation(StackObject *s, TsTask *k)
{
    if (ts_counts(k, "orientation", 0, 9, 1) < 0 || (k->jac = ts_jac(s, k->ip[0], NULL)) < 0)
        return -1;
    k->m = 3;
    return 0;
}

void run_orientation(const StackObject *s, TsTask *k, const StepCtx *c)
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
int setup_posture(StackObject *s, TsTask *k)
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

void run_posture(const StackObject *s, TsTask *k, const StepCtx *c)
{
    for (int r = 0; r < k->m; ++r) {
        const int j = k->ip[r];
        k->t[r] = (-k->f[0]) * (c->q[j] - k->f[1 + j]);
    }
    k->J = k->identity ? NULL : k->Jc;
}

/* ---- limit_avoidance (tasks/joint_limit_avoidance.py): f = (gain). J = I, t = gain grad w,
 * w = -1/(2n) sum ((q - mid) / span)^2 over the bounded joints (URDF limits). */
int setup_limit_avoidance(StackObject *s, TsTask *k)
{
    if (ts_counts(k, "limit_avoidance", 1, 1, 0) < 0)
        return -1;
    k->m = s->n, k->identity = 1;
    return 0;
}

void run_limit_avoidance(const StackObject *s, TsTask *k, const StepCtx *c)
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
int setup_manipulability(StackObject *s, TsTask *k)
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

void run_manipulability(const StackObject *s, TsTask *k, const StepCtx *c)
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
int setup_joint_limits(StackObject *s, TsTask *k)
{
    if (ts_counts(k, "joint_limits", 3, 3, 0) < 0)
        return -1;
    k->m = s->n;
    return 0;
}

void run_joint_limits(const StackObject *s, TsTask *k, const StepCtx *c)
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

