/*
 * rcmarm._core: the sns solver (sns.c; control/priority/sns.py is the reference): saturation in
 * the null space over an orthonormal null-space basis, one level at a time.
 */
#ifndef RCM_SNS_H
#define RCM_SNS_H

#include "core.h"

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

typedef struct {
    double scale, smin, lam;
    int rank;
} TpLevel;


/* The scratch of one step in doubles (n joints, M = max(n, the largest task dimension)), and
 * its carving into a TpWork. */
RCM_API size_t tp_work_size(int n_, int M_);
RCM_API void tp_carve(double *p, int n_, int M_, TpWork *w);
/* One decomposition (priority/base.py Decomposition) of M P = (J N) N^T into d. */
RCM_API void tp_dec(const TpSolver *s, TpWork *w, const double *J, int m, const double *N,
                    int c, double rcond, double *sig, double *U, double *V, TpDec *d);
/* One level of SaturationInNullSpace (sns.py _level). */
RCM_API void tp_level(const TpSolver *s, TpWork *w, const double *J, int m, const double *t,
                      const double *N, int c, const TpDec *d0, double *qd, const double *lb,
                      const double *ub, TpLevel *res);

/* The rows of a prioritized inequality solved together (priority/inequality.py
 * inequality_level): A qd >= lo (m x n; -inf: a free row) below levels with rates qd (replaced
 * by the level's) and null-space basis N (n x c, leading dimension n; NULL: the identity), the
 * joint-rate bounds lb, ub; bind[i] = 1 for the rows that bind. Scratch: tp_ineq_size doubles,
 * tp_ineq_isize ints. */
RCM_API size_t tp_ineq_size(int n, int m);
RCM_API size_t tp_ineq_isize(int n, int m);
RCM_API void tp_ineq(int n, const double *A, const double *lo, int m, const double *N, int c,
                     const double *qd_des, const double *lb, const double *ub, double *qd,
                     int *bind, double *work, int *iwork);

#endif /* RCM_SNS_H */
