/*
 * rcmarm._core: resolved rates as a one-level stack (ResolvedRates, control/resolved_rates.py).
 *
 * The task type "rates": the rows of one of the document's control modes, the mode's Jacobian
 * columns (eqs. 7-14) and its twist (eqs. 16-20): kind 0 (spherical, full, cartesian6) the 6-D
 * pose of the mode's frame, kind 1 (cartesian5) the RCM point and the direction of the roll
 * axis (modes/cartesian5.py). Its J keeps all n columns (the other joints' are read out by the
 * solve); floats (the roll axis in the Cartesian frame, 3), ints (kind, the mode's frame, the
 * Cartesian frame, then the mode's joints).
 *
 * rates_solve is the DLS solver row of the table (solver {"algorithm": "dls"}, stack.c): the
 * step of ResolvedRates._step_reference with the DLS solver on that one level: damped least
 * squares (eq. 21, linalg.c), blocked joints removed and the task re-solved, velocity then
 * position scaling, q_des (eq. 23).
 */
#include "stack.h"

enum { RATES_POSE6 = 0, RATES_CART5 = 1 };

int setup_rates(StackObject *s, TsTask *k)
{
    if (ts_counts(k, "rates", 3, 3, -1) < 0)
        return -1;
    if (k->ni < 3 || (k->ip[0] != RATES_POSE6 && k->ip[0] != RATES_CART5)) {
        PyErr_SetString(PyExc_ValueError, "StackStep: rates: ints (kind 0 or 1, frame, "
                                          "Cartesian frame, joints...) expected");
        return -1;
    }
    for (int i = 3; i < k->ni; ++i)
        if (k->ip[i] < 0 || k->ip[i] >= s->n) {
            PyErr_Format(PyExc_ValueError, "StackStep: rates: joint index %d out of range",
                         k->ip[i]);
            return -1;
        }
    if ((k->jac = ts_jac(s, k->ip[1], NULL)) < 0 || ts_check_frame(s, k->ip[2]) < 0 ||
        (k->ip[0] == RATES_CART5 && ts_frame(s, k->ip[2]) < 0))
        return -1;
    k->m = k->ip[0] == RATES_POSE6 ? 6 : 5;
    return 0;
}

/* The mode's twist t (m) and J (m x n): pose6 reads the frame's Jacobian in place, cartesian5
 * writes [J_v; E J_w] into its own rows (k->Jc). k->err: the position and orientation errors. */
void run_rates(const StackObject *s, TsTask *k, const StepCtx *c)
{
    const JacReq *r = &s->jr[k->jac];
    const int n = s->n;
    const double *Tf = c->T + 12 * r->slot, *Xr = c->Xr, *Jf = r->J;
    double pe[3], rv[3], v[3], w[3];
    if (k->ip[0] == RATES_POSE6) {
        pose_twist(s, Tf, Xr, k->t, pe, rv); /* eqs. 16-20 */
        if (c->ff) { /* the reference's velocity, then the saturation along the sum */
            add_feedforward(k->t, c->ff, s->v_max);
            add_feedforward(k->t + 3, c->ff + 3, s->w_max);
        }
        k->J = Jf;
        k->err[0] = norm3(pe), k->err[1] = norm3(rv);
        k->met = k->err[0] < s->p_eps && k->err[1] < s->theta_eps;
        return;
    }
    /* cartesian5: z_ref is the roll axis as the target carries it; the rows [J_v; E J_w],
     * E = two unit vectors orthogonal to z. */
    const double Rr[9] = {Xr[0], Xr[1], Xr[2], Xr[4], Xr[5], Xr[6], Xr[8], Xr[9], Xr[10]};
    const double *Tc = c->T + 12 * k->slot, *ax = k->f;
    double z[3], zl[3], zr[3], cr[3], E[6];
    for (int i = 0; i < 3; ++i) {
        pe[i] = Xr[4 * i + 3] - Tf[9 + i];
        z[i] = Tc[3 * i] * ax[0] + Tc[3 * i + 1] * ax[1] + Tc[3 * i + 2] * ax[2];
    }
    for (int i = 0; i < 3; ++i) /* R_rcm^T z */
        zl[i] = Tf[i] * z[0] + Tf[3 + i] * z[1] + Tf[6 + i] * z[2];
    for (int i = 0; i < 3; ++i)
        zr[i] = Rr[3 * i] * zl[0] + Rr[3 * i + 1] * zl[1] + Rr[3 * i + 2] * zl[2];
    cross3(z, zr, cr);
    const double nc = sqrt(dot3(cr, cr));
    const double theta = atan2(nc, dot3(z, zr));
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
            rv[i] = theta * cr[i] / nc;
    } else if (theta > 1.0) {
        for (int i = 0; i < 3; ++i)
            rv[i] = theta * E[i];
    } else {
        rv[0] = rv[1] = rv[2] = 0.0;
    }
    const int pm = sat_zone(pe, s->p_eps, s->n_t, s->v_max, s->dt, v);
    const int om = sat_zone(rv, s->theta_eps, s->n_r, s->w_max, s->dt, w);
    (void)pm, (void)om; /* met: the errors below, as ResolvedRates */
    if (c->ff) {
        add_feedforward(v, c->ff, s->v_max);
        add_feedforward(w, c->ff + 3, s->w_max);
    }
    for (int i = 0; i < 3; ++i)
        k->t[i] = v[i];
    k->t[3] = dot3(E, w);
    k->t[4] = dot3(E + 3, w);
    double *J = k->Jc; /* the mode's columns (the others stay 0: the solve reads these) */
    for (int j = 3; j < k->ni; ++j) {
        const int a = k->ip[j];
        for (int r0 = 0; r0 < 3; ++r0)
            J[r0 * n + a] = Jf[r0 * n + a];
        const double jw[3] = {Jf[3 * n + a], Jf[4 * n + a], Jf[5 * n + a]};
        J[3 * n + a] = dot3(E, jw);
        J[4 * n + a] = dot3(E + 3, jw);
    }
    k->J = J;
    k->err[0] = norm3(pe), k->err[1] = theta;
    k->met = k->err[0] < s->p_eps && k->err[1] < s->theta_eps;
}

size_t rates_work_size(int n)
{
    return (size_t)(28 * n + 48);
}

/*
 * The step of ResolvedRates._step_reference with the DLS solver for the rates task k (its J and
 * t this step), at q with the effective position limits c->lower, c->upper: q_next, qd (n), the
 * status (STEP_STATUSES order), out = (sigma_min, lambda, scale), blocked the mode's joints held
 * at a limit, in the mode's order (their count in *nblocked). work: rates_work_size(n) doubles.
 */
int rates_solve(const StackObject *s, const TsTask *k, const StepCtx *c, int ff_on,
                double *q_next, double *qd_full, double *out, int *blocked, int *nblocked,
                double *work)
{
    const int n = s->n, rows = k->m, kc = k->ni - 3, *joints = k->ip + 3;
    const double *q = c->q, *tw = k->t;
    double *Jt = work;      /* rows x kc task Jacobian */
    double *Ja = Jt + 6 * kc; /* rows x kc active columns */
    double *qd = Ja + 6 * kc, *qj = qd + kc, *lo = qj + kc, *hi = lo + kc, *vl = hi + kc;
    double *qa = vl + kc, *tmp = qa + kc;
    int *act = (int *)(tmp + kc); /* kc ints fit in kc doubles */
    double *dwork = tmp + 2 * kc; /* max(6, kc) * 6 for the SVD */
    const double sigma0 = s->sol.sigma0, lambda_max = s->sol.lambda_max;
    for (int r = 0; r < rows; ++r)
        for (int j = 0; j < kc; ++j)
            Jt[r * kc + j] = k->J[r * n + joints[j]];
    double smin, lam, scale = 1.0;
    *nblocked = 0;
    memcpy(q_next, q, sizeof(double) * (size_t)n);
    memset(qd_full, 0, sizeof(double) * (size_t)n);
    if (k->met && !ff_on) {
        /* Converged: inside p_eps and theta_eps, nothing else (a twist that underflowed to 0
         * is no convergence), and no feedforward that moves the reference: report sigma_min
         * and lambda, do not move. */
        dls_solve(sigma0, lambda_max, Jt, rows, kc, kc, tw, qd, &smin, &lam, dwork);
        out[0] = smin, out[1] = lam, out[2] = 1.0;
        return 0;
    }
    for (int j = 0; j < kc; ++j) {
        const int a = joints[j];
        qj[j] = q[a];
        lo[j] = c->lower[a]; /* the URDF limit, and the insertion depth's bound */
        hi[j] = c->upper[a];
        vl[j] = s->vlim[a];
        act[j] = 1;
    }
    dls_solve(sigma0, lambda_max, Jt, rows, kc, kc, tw, qd, &smin, &lam, dwork);
    /* A joint at a limit that the solution pushes further out (faster than RATE_TOL: a rate at
     * rounding level is no push) is removed and the task re-solved with the others. */
    for (;;) {
        int moved_out = 0;
        for (int j = 0; j < kc; ++j) {
            const int o = act[j] && (((qj[j] <= lo[j] + LIMIT_TOL) && (qd[j] < -RATE_TOL)) ||
                                     ((qj[j] >= hi[j] - LIMIT_TOL) && (qd[j] > RATE_TOL)));
            if (o) {
                act[j] = 0;
                moved_out = 1;
            }
        }
        if (!moved_out)
            break;
        int ka = 0;
        for (int j = 0; j < kc; ++j) {
            qd[j] = 0.0;
            if (act[j]) {
                for (int r = 0; r < rows; ++r)
                    Ja[r * kc + ka] = Jt[r * kc + j];
                ++ka;
            }
        }
        if (ka == 0)
            break;
        double s2, l2;
        dls_solve(sigma0, lambda_max, Ja, rows, ka, kc, tw, qa, &s2, &l2, dwork);
        for (int j = 0, i = 0; j < kc; ++j)
            if (act[j])
                qd[j] = qa[i++];
    }
    /* Scale the whole step, direction kept: velocity limits, then position limits. */
    for (int j = 0; j < kc; ++j) {
        const double a = fabs(qd[j]);
        const double rvl = a > vl[j] ? vl[j] / a : 1.0;
        if (rvl < scale)
            scale = rvl;
    }
    double s_pos = INFINITY;
    for (int j = 0; j < kc; ++j) {
        /* a joint at a limit (within LIMIT_TOL, a hair outside included) scales nothing: the
         * blocking rule above governs it, the clip below holds it (resolved_rates.py) */
        const double dq = qd[j] * scale * s->dt;
        const double nxt = qj[j] + dq;
        const double ov = nxt > hi[j] && qj[j] < hi[j] - LIMIT_TOL ? (hi[j] - qj[j]) / dq : 1.0;
        const double un = nxt < lo[j] && qj[j] > lo[j] + LIMIT_TOL ? (lo[j] - qj[j]) / dq : 1.0;
        if (ov < s_pos)
            s_pos = ov;
        if (un < s_pos)
            s_pos = un;
    }
    if (kc == 0)
        s_pos = 1.0;
    {
        const double sp = s_pos < 1.0 ? s_pos : 1.0;
        scale *= sp > 0.0 ? sp : 0.0;
    }
    /* q_des = q + qd dt (eq. 23) for the mode's joints, the others held (eq. 22); clipped to
     * the bounds (or to q where q is already outside them). */
    double amax = 0.0;
    for (int j = 0; j < kc; ++j) {
        const int a = joints[j];
        const double qds = qd[j] * scale;
        qd_full[a] = qds;
        const double lo_c = lo[j] < qj[j] ? lo[j] : qj[j];
        const double hi_c = hi[j] > qj[j] ? hi[j] : qj[j];
        q_next[a] = clip(qj[j] + qds * s->dt, lo_c, hi_c);
    }
    for (int a = 0; a < n; ++a)
        if (fabs(qd_full[a]) > amax)
            amax = fabs(qd_full[a]);
    for (int j = 0; j < kc; ++j)
        if (!act[j])
            blocked[(*nblocked)++] = joints[j];
    out[0] = smin, out[1] = lam, out[2] = scale;
    if (!(amax > 0.0))
        return 3; /* stalled */
    if (scale < 1.0 || *nblocked)
        return 2; /* limited */
    return 1;     /* moving */
}
