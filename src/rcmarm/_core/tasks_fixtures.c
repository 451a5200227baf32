/*
 * rcmarm._core: the safety tasks of the stack (docs/safety.md).
 *
 * Forbidden regions, guidance, workspace bounds and arm avoidance: one set-up and run function
 * for all of them, the primitive chosen by the task type (TASK_TABLE, stack_setup.c).
 */
#include "stack.h"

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
/* primitive floats; the convex hull's: (m, T, m facets (normal, offset), T triangles (9)) */
static const int FX_NPRIM[] = {6, 4, 7, 0, 10, 7, 8, 15, 15, 2, 3};
/* the safety tasks' rows of TASK_TABLE are TT_FX_HALFSPACE + FX_* */
_Static_assert(TT_FX_CONVEX - TT_FX_HALFSPACE == FX_CONVEX && TT_FX_ELLIPSOID - TT_FX_HALFSPACE ==
               FX_ELLIPSOID && TT_FX_AVOID - TT_FX_HALFSPACE == FX_AVOID &&
               TT_FX_MESH - TT_FX_HALFSPACE == FX_MESH,
               "the FX_* primitives follow the TT_FX_* task types");
#define FX_EPS 1e-18 /* geometry/distance.py EPS: a segment shorter than this is a point [m^2] */
#define FX_HEAD 4
#define FX_TIE 1e-12 /* distance.py TIE: facet values this close are a tie [m] */


void fx_free(Fx *x)
{
    if (!x)
        return;
    free(x->bjac);
    free(x->d);
    free(x->act);
    free(x->qpw);
    free(x->qpi);
    free(x->obs);
    free(x->scr);
    free(x->hint);
    free(x->msc.c);
    free(x->msc.h);
    Py_XDECREF((PyObject *)x->mesh);
    free(x);
}

/* Room for m rows (n joints each); -1 with MemoryError. */
int fx_reserve(Fx *x, int m, int n)
{
    if (m <= x->cap)
        return 0;
    const size_t r = (size_t)m;
    double *b = (double *)calloc(r * (4 + 2 * (size_t)n) + 1, sizeof(double));
    int *a = (int *)calloc(2 * r + 1, sizeof(int));
    double *w = (double *)calloc(tp_ineq_size(n, m), sizeof(double));
    int *wi = (int *)calloc(tp_ineq_isize(n, m), sizeof(int));
    if (!b || !a || !w || !wi) {
        free(b);
        free(a);
        free(w);
        free(wi);
        PyErr_NoMemory();
        return -1;
    }
    free(x->d);
    free(x->act);
    free(x->qpw);
    free(x->qpi);
    x->d = b, x->lo = b + r, x->tg = x->lo + r, x->ta = x->tg + r, x->J = x->ta + r;
    x->Ja = x->J + r * (size_t)n;
    x->act = a, x->bind = a + r;
    x->qpw = w, x->qpi = wi;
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
void fx_segseg(const double *p1, const double *q1, const double *p2, const double *q2,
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
    for (int t = 0; t < T; ++t) { /* the first nearest, as distance.py (mesh.c's seg_tri) */
        double c1[3], c2[3];
        const double dd = seg_tri(A, B, tri + 9 * t, 0, c1, c2);
        if (dd < dmin) {
            dmin = dd;
            memcpy(w, c1, sizeof(c1));
            memcpy(y, c2, sizeof(c2));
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

int setup_fixture(StackObject *s, TsTask *k)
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
    if (prim == FX_CONVEX) {
        x->nfacet = (int)x->P[0], x->ntri = (int)x->P[1];
        x->facets = x->P + 2, x->tris = x->facets + 4 * x->nfacet;
        if (!(x->scr = (double *)malloc(sizeof(double) * (size_t)(2 * x->nfacet + 1))))
            return (PyErr_NoMemory(), -1);
    }
    const int capsules = prim <= FX_AVOID || prim >= FX_CONVEX;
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
        if (prim == FX_MESH) { /* (max rows, band, near): up to P[0] rows per capsule */
            const double mr = x->P[0];
            if (!(mr >= 1 && mr <= MESH_MAX_ROWS && mr == floor(mr)) || !(x->P[1] >= 0.0) ||
                !(x->P[2] >= 0.0)) {
                PyErr_SetString(PyExc_ValueError, "StackStep: mesh_rows: bad row count, band "
                                                  "or near");
                return -1;
            }
            x->mpt = (int)mr * nb;
            if (!(x->hint = (int *)malloc(sizeof(int) * (size_t)nb)))
                return (PyErr_NoMemory(), -1);
            for (int b = 0; b < nb; ++b)
                x->hint[b] = -1;
        }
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
        if (x->prim == FX_MESH) { /* the mesh's rows (MeshTree.rows, as the numpy task) */
            double ro[7 * MESH_MAX_ROWS];
            /* (a row farther than the influence has no bound: not searched for) */
            const int m = mesh_query(x->mesh, A, B, rad + x->d_safe + P[2], P[1], (int)P[0],
                                     rad + x->d_safe + x->infl, ro, &x->hint[b], &x->msc);
            if (m < 0) {
                x->fail = m;
                continue;
            }
            for (int j = 0; j < m; ++j) {
                const int i = x->m++;
                x->d[i] = ro[7 * j] - rad;
                fx_row(r->J, n, o, ro + 7 * j + 1, ro + 7 * j + 4, x->J + (size_t)i * n);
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

void run_fixture(const StackObject *s, TsTask *k, const StepCtx *c)
{
    Fx *x = k->fx;
    x->m = x->prim == FX_AVOID ? x->nbody * x->nobs : x->prim == FX_MESH ? 0 : x->mpt;
    x->fail = 0;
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
        x->act[i] = 0, x->bind[i] = 0;
    }
    x->nact = 0;
}

/* The largest violation of a prioritized inequality's bounds by qd (0 when met). */
double fx_violation(const Fx *x, int n, const double *qd)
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

/* Hold the rows qd leaves by more than tol that the level does not keep (bind, act): the
 * levels below moved them past their bound (TaskPriority._solve_active). Their count. */
int fx_hold(Fx *x, int n, const double *qd, double tol)
{
    int cnt = 0;
    for (int i = 0; i < x->m; ++i) {
        if (x->act[i] || x->bind[i] || !isfinite(x->lo[i]))
            continue;
        double v = 0.0;
        for (int j = 0; j < n; ++j)
            v += x->J[(size_t)i * n + j] * qd[j];
        if (x->lo[i] - v > tol)
            x->act[i] = 1, ++cnt;
    }
    return cnt;
}
