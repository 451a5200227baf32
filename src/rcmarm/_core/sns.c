/*
 * rcmarm._core: the task-priority step's solver (sns.h), saturation in the null space
 * (control/priority/sns.py); the step around it is stack.c.
 *
 * sns.py carries the null space of the levels above as an orthonormal basis N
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
#include "sns.h"
#include "linalg.h"

size_t tp_work_size(int n_, int M_)
{
    const size_t n = (size_t)n_, M = (size_t)M_, nn = n * n, MM = M * M;
    const size_t gs = M > GRAM_MAX ? M : GRAM_MAX;
    return 2 * MM + 7 * nn + 4 * M + 4 * MM + 10 * M + 2 * n +
           (5 * MM + 8 * M + 2 * gs * gs + 64); /* the SVD's work (svd_full, svd_tall) */
}

void tp_carve(double *p, int n_, int M_, TpWork *w)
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
void tp_dec(const TpSolver *s, TpWork *w, const double *J, int m, const double *N, int c,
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
void tp_level(const TpSolver *s, TpWork *w, const double *J, int m, const double *t,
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


/* ---------------------------------------------------------------- rows solved together */

static inline double dot_n(const double *a, const double *b, int n)
{
    double v = 0.0;
    for (int i = 0; i < n; ++i)
        v += a[i] * b[i];
    return v;
}

/* priority/inequality.py: DEP_TOL, DEP_R, SLACK_SIGMA, STEPS_PER_CONSTRAINT (ACTIVE_TOL: RATE_TOL). */
#define INEQ_DEP_TOL 1e-12
#define INEQ_DEP_R 1e-9
#define INEQ_SLACK_SIGMA 1e-2
#define INEQ_STEPS 4

size_t tp_ineq_size(int n, int m)
{
    const size_t M = (size_t)m + 2 * (size_t)n;
    return M * (size_t)n + 4 * M + M * M + 3 * M + 4 * (size_t)n + (size_t)m * (size_t)n + 8;
}

size_t tp_ineq_isize(int n, int m)
{
    return 3 * ((size_t)m + 2 * (size_t)n) + 4;
}

/* inequality.py reach2 */
static inline double reach2_of(double f)
{
    return f * (1.0 + 1e-6) + 1e-12;
}

/* K x = b by Cholesky in place (K: na x na, PD; a pivot that is not is taken as tiny). */
static void chol_solve(double *K, int na, const double *b, double *x)
{
    for (int j = 0; j < na; ++j) {
        double d = K[j * na + j];
        for (int k = 0; k < j; ++k)
            d -= K[j * na + k] * K[j * na + k];
        d = d > 1e-300 ? sqrt(d) : 1e-150;
        K[j * na + j] = d;
        for (int i = j + 1; i < na; ++i) {
            double v = K[i * na + j];
            for (int k = 0; k < j; ++k)
                v -= K[i * na + k] * K[j * na + k];
            K[i * na + j] = v / d;
        }
    }
    for (int i = 0; i < na; ++i) {
        double v = b[i];
        for (int k = 0; k < i; ++k)
            v -= K[i * na + k] * x[k];
        x[i] = v / K[i * na + i];
    }
    for (int i = na - 1; i >= 0; --i) {
        double v = x[i];
        for (int k = i + 1; k < na; ++k)
            v -= K[k * na + i] * x[k];
        x[i] = v / K[i * na + i];
    }
}

/* inequality.py project: min 1/2 |z - z0|^2 (+ the soft rows' slacks) s.t. G z >= h (M x c) by
 * Goldfarb-Idnani's dual method; 0 when the hard constraints have no common point. */
static int tp_project(int M, int c, const double *G, const double *h, const double *z0,
                      const double *sig2, double reach2, double *z, double *u, int *act, int *on,
                      double *K, double *r, double *kv, double *dz)
{
    int na = 0;
    for (int i = 0; i < M; ++i)
        u[i] = 0.0, on[i] = 0;
    memcpy(z, z0, sizeof(double) * (size_t)c);
    const int steps = INEQ_STEPS * (M + c) + 8;
    for (int it = 0; it < steps; ++it) {
        int p = -1;
        double best = INFINITY;
        for (int i = 0; i < M; ++i) {
            if (on[i])
                continue;
            const double si = dot_n(G + (size_t)i * c, z, c) + sig2[i] * u[i] - h[i];
            if (si < best)
                best = si, p = i;
        }
        if (p < 0 || best >= -RATE_TOL)
            return 1;
        const double *gp = G + (size_t)p * c;
        for (;;) { /* add p: partial steps drop constraints until it is active */
            for (int a = 0; a < na; ++a) {
                const double *ga = G + (size_t)act[a] * c;
                for (int b = 0; b <= a; ++b)
                    K[a * na + b] = dot_n(ga, G + (size_t)act[b] * c, c) +
                                    (a == b ? sig2[act[a]] : 0.0);
                kv[a] = dot_n(ga, gp, c);
            }
            for (int a = 0; a < na; ++a) /* the upper triangle, as numpy's K */
                for (int b = a + 1; b < na; ++b)
                    K[a * na + b] = K[b * na + a];
            if (na)
                chol_solve(K, na, kv, r);
            memcpy(dz, gp, sizeof(double) * (size_t)c);
            double q = sig2[p];
            for (int a = 0; a < na; ++a) {
                const double *ga = G + (size_t)act[a] * c;
                for (int j = 0; j < c; ++j)
                    dz[j] -= r[a] * ga[j];
                q += sig2[act[a]] * r[a] * r[a];
            }
            q += dot_n(dz, dz, c);
            const double sp = dot_n(gp, z, c) + sig2[p] * u[p] - h[p];
            const double t2 = q > INEQ_DEP_TOL * (dot_n(gp, gp, c) + sig2[p]) ? -sp / q : INFINITY;
            double t1 = INFINITY;
            int k = -1;
            const double gn = INEQ_DEP_R * sqrt(dot_n(gp, gp, c) + sig2[p]);
            for (int a = 0; a < na; ++a) { /* a coefficient of rounding noise does not block */
                const double *ga = G + (size_t)act[a] * c;
                if (r[a] * sqrt(dot_n(ga, ga, c) + sig2[act[a]]) > gn && u[act[a]] / r[a] < t1)
                    t1 = u[act[a]] / r[a], k = a;
            }
            if (isinf(t1) && isinf(t2))
                return 0; /* p cannot be met with the active ones */
            const double t = t1 < t2 ? t1 : t2;
            for (int a = 0; a < na; ++a)
                u[act[a]] -= t * r[a];
            u[p] += t;
            memcpy(z, z0, sizeof(double) * (size_t)c);
            for (int i = 0; i < M; ++i)
                if (u[i] != 0.0)
                    for (int j = 0; j < c; ++j)
                        z[j] += u[i] * G[(size_t)i * c + j];
            double f = 0.0; /* the objective only grows: beyond a feasible point's, none */
            for (int j = 0; j < c; ++j)
                f += (z[j] - z0[j]) * (z[j] - z0[j]);
            for (int i = 0; i < M; ++i)
                f += sig2[i] * (u[i] * u[i]);
            if (f > reach2)
                return 0;
            if (t2 <= t1) {
                act[na++] = p, on[p] = 1;
                break;
            }
            u[act[k]] = 0.0, on[act[k]] = 0;
            for (int a = k; a + 1 < na; ++a)
                act[a] = act[a + 1];
            --na;
        }
    }
    return 1;
}

/* inequality.py inequality_level: the rows A qd >= lo (m x n, row stride n; -inf: free) of one
 * level below levels with rates qd and null-space basis N (n x c, leading dimension n; NULL:
 * the identity, c = n), within lb <= qd <= ub: qd becomes the rates closest to qd_des that meet
 * them, bind[i] = 1 for the rows that bind there. work, iwork: tp_ineq_size, tp_ineq_isize. */
void tp_ineq(int n, const double *A, const double *lo, int m, const double *N, int c,
             const double *qd_des, const double *lb, const double *ub, double *qd, int *bind,
             double *work, int *iwork)
{
    const int Mx = m + 2 * n;
    double *G = work, *h = G + (size_t)Mx * n, *sig2 = h + Mx, *u = sig2 + Mx, *z0 = u + Mx,
           *z = z0 + n, *dz = z + n, *K = dz + n, *r = K + (size_t)Mx * Mx, *kv = r + Mx,
           *an = kv + Mx;
    int *row = iwork, *act = row + Mx, *on = act + Mx;
    int M = 0;
    for (int i = 0; i < m; ++i) { /* the rows' lower bounds, then the joint-rate bounds */
        if (!isfinite(lo[i]))
            continue;
        const double *ai = A + (size_t)i * n;
        for (int j = 0; j < c; ++j) {
            double v = 0.0;
            for (int x = 0; x < n; ++x)
                v += ai[x] * (N ? N[x * n + j] : (x == j ? 1.0 : 0.0));
            G[(size_t)M * c + j] = v;
        }
        h[M] = lo[i] - dot_n(ai, qd, n);
        row[M++] = i;
    }
    const int nr = M;
    for (int x = 0; x < n; ++x)
        for (int s = 0; s < 2; ++s) {
            const double b = s ? ub[x] : lb[x], sg = s ? -1.0 : 1.0;
            if (!isfinite(b))
                continue;
            for (int j = 0; j < c; ++j)
                G[(size_t)M * c + j] = sg * (N ? N[x * n + j] : (x == j ? 1.0 : 0.0));
            h[M] = s ? qd[x] - b : b - qd[x];
            row[M++] = -1;
        }
    for (int x = 0; x < n; ++x)
        an[x] = qd_des[x] - qd[x];
    for (int j = 0; j < c; ++j) {
        double v = 0.0;
        for (int x = 0; x < n; ++x)
            v += (N ? N[x * n + j] : (x == j ? 1.0 : 0.0)) * an[x];
        z0[j] = v;
    }
    for (int i = 0; i < M; ++i)
        sig2[i] = 0.0;
    /* a feasible point is within the rate bounds: its distance from qd_des bounds the optimum's */
    double far = 0.0;
    for (int x = 0; x < n; ++x) {
        const double a = ub[x] - qd_des[x], b = qd_des[x] - lb[x], e = a > b ? a : b;
        far += e * e;
    }
    if (!tp_project(M, c, G, h, z0, sig2, reach2_of(far), z, u, act, on, K, r, kv, dz)) {
        const double s2 = INEQ_SLACK_SIGMA * INEQ_SLACK_SIGMA;
        double f = 0.0; /* qd (z = 0) with each row's slack is a feasible point of this one */
        for (int j = 0; j < c; ++j)
            f += z0[j] * z0[j];
        for (int i = 0; i < nr; ++i) { /* the rows conflict: the least violation */
            sig2[i] = s2;
            f += h[i] > 0.0 ? h[i] * h[i] / s2 : 0.0;
        }
        if (!tp_project(M, c, G, h, z0, sig2, reach2_of(f), z, u, act, on, K, r, kv, dz))
            for (int j = 0; j < c; ++j) /* (rounding): stay with the levels above */
                z[j] = 0.0;
    }
    for (int x = 0; x < n; ++x) {
        double v = 0.0;
        for (int j = 0; j < c; ++j)
            v += (N ? N[x * n + j] : (x == j ? 1.0 : 0.0)) * z[j];
        qd[x] = clip(qd[x] + v, lb[x], ub[x]); /* on the bounds it reached, to rounding */
    }
    for (int i = 0; i < m; ++i)
        bind[i] = 0;
    for (int k = 0; k < nr; ++k) {
        const int i = row[k];
        bind[i] = dot_n(A + (size_t)i * n, qd, n) - lo[i] <= RATE_TOL;
    }
}
