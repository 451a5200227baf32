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

