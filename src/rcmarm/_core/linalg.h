/*
 * rcmarm._core: dense linear algebra of the steps (linalg.c): the Jacobi SVDs (the DLS solve of
 * the resolved-rates step, the task-priority step's SVD with the complete right factor), the
 * damping law, the smallest eigenvalue of a symmetric matrix; and the small matrix product the
 * sns solver runs in its loops (inline here).
 */
#ifndef RCM_LINALG_H
#define RCM_LINALG_H

#include "core.h"

#define GRAM_MAX 6 /* the DLS solve's task dimension at most (the inlined Jacobi stages) */

/* control/solvers/dls.py: lambda = lambda_max sqrt(1 - (sigma_min / sigma0)^2) below sigma0. */
RCM_API double damping_of(double sigma0, double lambda_max, double smin);
/* Damped least squares for J (m x k, row stride ld, m <= GRAM_MAX) and t (m): qd (k), sigma_min
 * and lambda; work: max(m, k) * m doubles. */
RCM_API void dls_solve(double sigma0, double lambda_max, const double *J, int m, int k, int ld,
                       const double *t, double *qd, double *smin_out, double *lam_out,
                       double *work);
/* The SVD with the complete right factor: B (m x c, ldb) = U[:, :p] diag(sig) W[:, :p]^T,
 * W (c x c, ldw) orthogonal; work: sns.h tp_work_size(max(m, c), max(m, c)) doubles. */
RCM_API void svd_full(const double *B, int m, int c, int ldb, double *sig, double *U, double *W,
                      int ldw, double *work);
/* The smallest eigenvalue of a symmetric d x d matrix (leading dimension ld; destroyed). */
RCM_API double sym_min_eig(double *A, int d, int ld);

/* C (r x k, ldc) = A (r x l, lda) B (l x k, ldb), row by row in axpy form (contiguous rows). */
static inline void mat_mul(const double *RCM_RESTRICT A, int lda, const double *RCM_RESTRICT B, int ldb,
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


#endif /* RCM_LINALG_H */
