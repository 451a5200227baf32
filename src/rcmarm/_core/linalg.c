/*
 * rcmarm._core: dense linear algebra (linalg.h).
 *
 * The Jacobi SVDs: the DLS solve of the resolved-rates step (eq. 21; control/solvers/dls.py),
 * the task-priority step's SVD with the complete right factor (Householder QR with column
 * pivoting, then one-sided Jacobi), and the smallest eigenvalue of a symmetric matrix.
 */
#include "linalg.h"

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

/* The pairs (p, q) of one sweep of the Jacobi stages below, in rounds of disjoint pairs whose
 * rotation angles are computed side by side: small (d <= GRAM_MAX), the 15 pairs of six indices
 * round-robin, three a round (RR6; pairs with q >= d skipped); else (unusual stacks or arms:
 * large null spaces), cyclic by row, one pair a round. The stages are inlined with small a
 * constant (and d, ld too for the common d = 6): the choice folds away and the loops unroll. */
RCM_INLINE int sweep_rounds(const int small, const int d)
{
    return small ? 5 : d * (d - 1) / 2;
}

RCM_INLINE int sweep_pairs(const int small, const int d, const int r, int *cp, int *cq,
                           int pq[3][2])
{
    if (small) {
        for (int k = 0; k < 3; ++k)
            pq[k][0] = RR6[r][k][0], pq[k][1] = RR6[r][k][1];
        return 3;
    }
    pq[0][0] = *cp, pq[0][1] = *cq;
    if (++*cq == d)
        ++*cp, *cq = *cp + 1;
    return 1;
}

/* Stage 1: A (d x d symmetric, leading dimension ld) -> near-diagonal; P (d x d, ld): its
 * eigenvectors (columns). Rotations skip pairs with |a_pq| <= 1e-8 sqrt(a_pp a_qq). Jacobi
 * converges quadratically, so after a sweep whose largest relative |a_pq| was below 1e-4 the
 * rest is ~1e-8: the loop stops there, without a verification sweep, and stage 2 finishes the
 * job. Inlined with constants for the common d = 6, ld = GRAM_MAX (fully unrolled loops). */
RCM_INLINE void jacobi_gram_d(double *A, double *P, const int d, const int ld, const int small)
{
#define AA(i, j) A[(i) * ld + (j)]
#define PP(i, j) P[(i) * ld + (j)]
    for (int i = 0; i < d; ++i)
        for (int j = 0; j < d; ++j)
            PP(i, j) = i == j ? 1.0 : 0.0;
    const int nr = sweep_rounds(small, d);
    for (int sweep = 0; sweep < 40; ++sweep) {
        int rotated = 0, cp = 0, cq = 1;
        double worst = 0.0; /* the largest |a_pq| / sqrt(a_pp a_qq) met in this sweep */
        for (int r = 0; r < nr; ++r) {
            double c[3], s[3], t[3];
            int on[3], pq[3][2];
            const int np = sweep_pairs(small, d, r, &cp, &cq, pq);
            for (int k = 0; k < np; ++k) {
                const int p = pq[k][0], q = pq[k][1];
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
            for (int k = 0; k < np; ++k) {
                if (!on[k])
                    continue;
                rotated = 1;
                const int p = pq[k][0], q = pq[k][1];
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

static void jacobi_gram(double *A, double *P, int d, int ld)
{
    if (d == 6 && ld == GRAM_MAX)
        jacobi_gram_d(A, P, 6, GRAM_MAX, 1);
    else if (d <= GRAM_MAX && ld == GRAM_MAX)
        jacobi_gram_d(A, P, d, GRAM_MAX, 1);
    else if (d <= GRAM_MAX)
        jacobi_gram_d(A, P, d, ld, 1);
    else
        jacobi_gram_d(A, P, d, ld, 0);
}

/* Stage 2: orthogonalize the d columns of W (each L long, column i at W + i * L), rotating the
 * columns of P (d x d, leading dimension ld) alike, until every pair has
 * |w_p . w_q| <= 1e-15 |w_p| |w_q|. The norms (nrm, d doubles) are recomputed after each
 * rotation (an updated norm would lose the relative accuracy of a tiny singular value). */
RCM_INLINE void jacobi_onesided_d(double *W, const int L, double *P, const int d, const int ld,
                                  const int small, double *nrm)
{
    for (int i = 0; i < d; ++i) {
        double a = 0.0;
        for (int r = 0; r < L; ++r)
            a += W[i * L + r] * W[i * L + r];
        nrm[i] = a;
    }
    const int nr = sweep_rounds(small, d);
    for (int sweep = 0; sweep < 30; ++sweep) {
        int rotated = 0, cp = 0, cq = 1;
        for (int r = 0; r < nr; ++r) {
            double c[3], s[3], t[3];
            int on[3], pq[3][2];
            const int np = sweep_pairs(small, d, r, &cp, &cq, pq);
            for (int k = 0; k < np; ++k) { /* the angles of a round, side by side */
                const int p = pq[k][0], q = pq[k][1];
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
            for (int k = 0; k < np; ++k) {
                if (!on[k])
                    continue;
                const int p = pq[k][0], q = pq[k][1];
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
                    const double x = P[i * ld + p], y = P[i * ld + q];
                    P[i * ld + p] = cc * x - ss * y;
                    P[i * ld + q] = ss * x + cc * y;
                }
            }
        }
        if (!rotated)
            break;
    }
}

/* nrm: d doubles of scratch (for d <= GRAM_MAX a local array serves). */
static void jacobi_onesided(double *W, int L, double *P, int d, int ld, double *nrm)
{
    double nl[GRAM_MAX];
    if (d <= GRAM_MAX)
        nrm = nl;
    if (d == 6 && L == 6 && ld == GRAM_MAX)
        jacobi_onesided_d(W, 6, P, 6, GRAM_MAX, 1, nrm); /* spherical, cartesian6 */
    else if (d == 6 && L == 11 && ld == GRAM_MAX)
        jacobi_onesided_d(W, 11, P, 6, GRAM_MAX, 1, nrm); /* full on an 11-joint arm */
    else if (d <= GRAM_MAX && ld == GRAM_MAX)
        jacobi_onesided_d(W, L, P, d, GRAM_MAX, 1, nrm);
    else if (d <= GRAM_MAX)
        jacobi_onesided_d(W, L, P, d, ld, 1, nrm);
    else
        jacobi_onesided_d(W, L, P, d, ld, 0, nrm);
}

/* control/solvers/dls.py: lambda = lambda_max sqrt(1 - (sigma_min / sigma0)^2) below sigma0. */
double damping_of(double sigma0, double lambda_max, double smin)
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
void dls_solve(double sigma0, double lambda_max, const double *J, int m, int k, int ld,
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
    jacobi_gram(G, P, d, GRAM_MAX);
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
    jacobi_onesided(W, L, P, d, GRAM_MAX, NULL);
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
        jacobi_gram(G, P, d, gs);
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
    jacobi_onesided(C, m, P, d, gs, C + (size_t)d * m); /* d more after the columns */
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
void svd_full(const double *B, int m, int c, int ldb, double *sig, double *U, double *W,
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
/* The smallest eigenvalue of a symmetric d x d matrix (row-major, leading dimension ld, d <= 64;
 * destroyed): cyclic Jacobi to convergence (numpy's eigvalsh is the reference). */
double sym_min_eig(double *A, int d, int ld)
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

