/* Segment queries on triangle meshes (the mesh regions, control/tasks/forbidden_mesh.py): a
 * tree of bounding spheres, boxes and slabs over the triangles (MeshTree) and, for one segment,
 * the signed nearest row and the rows of the other parts of the mesh within a band
 * (mesh_query: MeshTree.rows, and the compiled step's mesh_rows task calls it for each body
 * capsule), as geometry/mesh_distance.py TriangleMesh.distance and .rows compute them with
 * coal (their reference: the same closest points, the same pseudo-normal sign, the same greedy
 * choice of the band's rows). Written here because the step needs it at 1 kHz: the Python path with
 * coal and numpy costs milliseconds a step near a 10k-triangle mesh (docs/safety.md). */

#include "core.h"
#include "stack.h"

#include <stdlib.h>
#include <string.h>

#define MESH_LEAF 4
#define MESH_FEATURE_TOL 1e-9 /* mesh_distance.py FEATURE_TOL */
#define MESH_TOUCH 1e-12      /* mesh_distance.py TOUCH */
#define MESH_SAME 0.995       /* mesh_distance.py SAME_DIRECTION */
#define TD 34 /* floats per triangle: corners 9, face normal 3, edges' 9, corners' 9, sphere 4 */
#define TN 21 /* of them given (MeshTree's normals): face 3, edges' 9, corners' 9 */
#define MESH_DEPTH 64 /* the deepest tree (a median split: ~log2(T) + 1; 50M triangles: 25) */
/* A node or triangle is skipped when its lower bound exceeds the best distance by more than
 * this [m]: far above the bounds' rounding, so the nearest found never depends on the order
 * of the search (a hint) beyond an exact tie, which goes to the lower index. */
#define MESH_SLACK 1e-12
/* A closed mesh is not searched when its box or sphere is this much farther than far [m]: the
 * bound's row is then beyond the influence by far more than rounding (no decision hinges on
 * whether the bound or the search answered). */
#define MESH_FAR_MARGIN 1e-9
#define NODE 15 /* floats per node: its sphere (centre 3, radius), its box (lo, hi), its slab (unit
                     normal 3, half thickness, radius about the centre: slab_bound) */

/* ---------------------------------------------------------------- the tree */

/* A bound's radius or thickness made safe against rounding: every corner inside. */
static inline double inflate(double x)
{
    return x * (1.0 + 1e-12) + 1e-15;
}

typedef struct {
    const double *C; /* centroids (T, 3) */
    int axis;
} SortCtx;

static SortCtx sort_ctx; /* qsort has no context argument; the interpreter lock serializes */

static int by_axis(const void *x, const void *y)
{
    const int i = *(const int *)x, j = *(const int *)y;
    const double a = sort_ctx.C[3 * i + sort_ctx.axis], b = sort_ctx.C[3 * j + sort_ctx.axis];
    return a < b ? -1 : a > b ? 1 : (i > j) - (i < j);
}

/* Node k over order[s, s + n): its box, bounding sphere (about the box's centre, to its
 * farthest corner) and slab, then children by a median split along the box's longest axis;
 * returns the next free node. */
static int build(const double *P, const double *C, int *order, int s, int n, double *nodes,
                 int *kids, int k, int depth, int *height)
{
    if (depth > *height)
        *height = depth;
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (int i = s; i < s + n; ++i)
        for (int v = 0; v < 3; ++v)
            for (int a = 0; a < 3; ++a) {
                const double x = P[9 * order[i] + 3 * v + a];
                lo[a] = x < lo[a] ? x : lo[a], hi[a] = x > hi[a] ? x : hi[a];
            }
    double *nd = nodes + NODE * k;
    for (int a = 0; a < 3; ++a) {
        nd[a] = 0.5 * (lo[a] + hi[a]);
        nd[4 + a] = lo[a], nd[7 + a] = hi[a];
    }
    /* the slab: along the area-weighted mean of the face normals (or the box's thinnest axis
     * where they cancel), about the box's centre, to the farthest corner each way */
    double *nn = nd + 10, an = 0.0;
    nn[0] = nn[1] = nn[2] = 0.0;
    for (int i = s; i < s + n; ++i) {
        const double *p = P + 9 * order[i];
        const double e1[3] = {p[3] - p[0], p[4] - p[1], p[5] - p[2]},
                     e2[3] = {p[6] - p[0], p[7] - p[1], p[8] - p[2]};
        double cr[3];
        cross3(e1, e2, cr);
        for (int a = 0; a < 3; ++a)
            nn[a] += cr[a];
        an += sqrt(dot3(cr, cr));
    }
    const double nl = sqrt(dot3(nn, nn));
    if (nl > 1e-3 * an) {
        for (int a = 0; a < 3; ++a)
            nn[a] /= nl;
    } else {
        int th = 0;
        for (int a = 1; a < 3; ++a)
            if (hi[a] - lo[a] < hi[th] - lo[th])
                th = a;
        nn[0] = nn[1] = nn[2] = 0.0;
        nn[th] = 1.0;
    }
    /* the farthest corner from the box's centre (the sphere), along the normal and across it
     * (the slab) */
    double r2 = 0.0, t = 0.0, R2 = 0.0;
    for (int i = s; i < s + n; ++i)
        for (int v = 0; v < 3; ++v) {
            const double *p = P + 9 * order[i] + 3 * v;
            const double e[3] = {p[0] - nd[0], p[1] - nd[1], p[2] - nd[2]};
            const double h = dot3(nn, e);
            const double q[3] = {e[0] - h * nn[0], e[1] - h * nn[1], e[2] - h * nn[2]};
            r2 = dot3(e, e) > r2 ? dot3(e, e) : r2;
            t = fabs(h) > t ? fabs(h) : t;
            R2 = dot3(q, q) > R2 ? dot3(q, q) : R2;
        }
    nd[3] = inflate(sqrt(r2)), nd[13] = inflate(t), nd[14] = inflate(sqrt(R2));
    int *kd = kids + 4 * k;
    if (n <= MESH_LEAF) {
        kd[0] = kd[1] = -1, kd[2] = s, kd[3] = n;
        return k + 1;
    }
    int axis = 0;
    for (int a = 1; a < 3; ++a)
        if (hi[a] - lo[a] > hi[axis] - lo[axis])
            axis = a;
    sort_ctx.C = C, sort_ctx.axis = axis;
    qsort(order + s, (size_t)n, sizeof(int), by_axis);
    const int h = n / 2;
    kd[2] = s, kd[3] = 0;
    kd[0] = k + 1;
    const int next = build(P, C, order, s, h, nodes, kids, k + 1, depth + 1, height);
    kd[1] = next;
    return build(P, C, order, s + h, n - h, nodes, kids, next, depth + 1, height);
}

/* ---------------------------------------------------------------- the queries */

/* The parameter in [0, 1] of the point of segment [a, a + u] (uu = u . u) nearest p. */
static inline double seg_param(const double *p, const double *a, const double *u, double uu)
{
    return uu > 0.0 ? clip(((p[0] - a[0]) * u[0] + (p[1] - a[1]) * u[1] + (p[2] - a[2]) * u[2]) /
                               uu, 0.0, 1.0)
                    : 0.0;
}

static double point_segment(const double *p, const double *a, const double *u, double uu)
{
    const double s = seg_param(p, a, u, uu);
    double d[3];
    for (int i = 0; i < 3; ++i)
        d[i] = p[i] - (a[i] + s * u[i]);
    return sqrt(dot3(d, d));
}

/* A lower bound of the distance of the segment [a, a + u] from any set that lies in the slab
 * |n . (x - c)| <= t (n a unit vector) and within R of the line through c along n: for s on
 * the segment and x in the set, |s - x|^2 = (h(s) - h(x))^2 + |P(s) - P(x)|^2 (h along n, P
 * onto the plane) >= dh^2 + (rho - R)+^2, dh the distance of the segment's range of h from
 * [-t, t] (0 where it meets the slab), rho the distance of c from the projected segment. For a
 * triangle (t = 0, R its sphere's radius about its centroid) or a nearly flat patch, it is
 * far tighter than the sphere's |s - c| - R when the segment is farther than the set is wide. */
static inline double slab_bound(const double *c, const double *n, double t, double R,
                                const double *a, const double *u)
{
    const double ac[3] = {a[0] - c[0], a[1] - c[1], a[2] - c[2]};
    const double ha = dot3(n, ac), nu = dot3(n, u), hb = ha + nu;
    const double lo = ha < hb ? ha : hb, hi = ha < hb ? hb : ha;
    const double dh = lo > t ? lo - t : hi < -t ? -t - hi : 0.0;
    const double pa[3] = {ac[0] - ha * n[0], ac[1] - ha * n[1], ac[2] - ha * n[2]},
                 pu[3] = {u[0] - nu * n[0], u[1] - nu * n[1], u[2] - nu * n[2]};
    const double pp = dot3(pu, pu);
    double s = 0.0;
    if (pp > 0.0)
        s = clip(-dot3(pa, pu) / pp, 0.0, 1.0);
    const double e[3] = {pa[0] + s * pu[0], pa[1] + s * pu[1], pa[2] + s * pu[2]};
    const double lat = sqrt(dot3(e, e)) - R;
    return sqrt(dh * dh + (lat > 0.0 ? lat * lat : 0.0));
}

/* A lower bound of the distance of the segment [a, b] (u = b - a, uu = u . u; its box slo, shi)
 * from node nd's triangles: the largest of its box's (the gap between the two boxes), its
 * sphere's and its slab's, the cheaper first: one above thr is returned at once (the node is
 * skipped: which bound skips it does not matter). */
static double node_bound(const double *nd, const double *a, const double *u, double uu,
                         const double *slo, const double *shi, double thr)
{
    double g2 = 0.0;
    for (int i = 0; i < 3; ++i) {
        const double g = nd[4 + i] - shi[i] > slo[i] - nd[7 + i] ? nd[4 + i] - shi[i]
                                                                 : slo[i] - nd[7 + i];
        if (g > 0.0)
            g2 += g * g;
    }
    const double bb = sqrt(g2);
    if (bb > thr)
        return bb;
    const double sb = point_segment(nd, a, u, uu) - nd[3];
    if (sb > thr)
        return sb;
    const double pb = slab_bound(nd, nd + 10, nd[13], nd[14], a, u);
    const double m = sb > bb ? sb : bb;
    return m > pb ? m : pb;
}

/* The barycentric coordinates (of the second and third corners) of x, relative to a
 * triangle's corner v0 with edges e1, e2 from it (d00 = e1.e1, d01 = e1.e2, d11 = e2.e2,
 * den = d00 d11 - d01^2). */
static inline void barycentric(const double *x, const double *e1, const double *e2, double d00,
                               double d01, double d11, double den, double *lb, double *lc)
{
    const double d20 = dot3(x, e1), d21 = dot3(x, e2);
    *lb = (d11 * d20 - d01 * d21) / den, *lc = (d00 * d21 - d01 * d20) / den;
}

/* Is x (as barycentric's) inside the triangle? */
static inline int inside(const double *x, const double *e1, const double *e2, double d00,
                         double d01, double d11, double den)
{
    double lb, lc;
    barycentric(x, e1, e2, d00, d01, d11, den, &lb, &lc);
    return lb >= 0.0 && lc >= 0.0 && lb + lc <= 1.0;
}

/* Squared distance of segment [a, b] from triangle tri (9), its closest points w (segment)
 * and y (triangle); cross: also where the segment passes through the triangle (distance 0).
 * The closest points are the segment's against an edge, or an end point's against the
 * triangle's inside (its projection on the plane inside the triangle; one outside is nearest an
 * edge, which the edges' pairs hold); when both end points are on one side and the nearer one's
 * projection is inside, it is the pair (the plane distance is linear along the segment, and no
 * pair is nearer than it). */
double seg_tri(const double *a, const double *b, const double *tri, int cross, double *w,
               double *y)
{
    const double *v0 = tri, *v1 = tri + 3, *v2 = tri + 6;
    double e1[3], e2[3], n[3], pa[3], pb[3];
    for (int i = 0; i < 3; ++i)
        e1[i] = v1[i] - v0[i], e2[i] = v2[i] - v0[i], pa[i] = a[i] - v0[i], pb[i] = b[i] - v0[i];
    cross3(e1, e2, n);
    const double nn = dot3(n, n), da = dot3(n, pa), db = dot3(n, pb);
    const double d00 = dot3(e1, e1), d01 = dot3(e1, e2), d11 = dot3(e2, e2),
                 den = d00 * d11 - d01 * d01;
    if (cross && ((da <= 0.0 && db >= 0.0) || (da >= 0.0 && db <= 0.0)) && da != db) {
        const double s = da / (da - db);
        double x[3], px[3];
        for (int i = 0; i < 3; ++i)
            x[i] = a[i] + s * (b[i] - a[i]), px[i] = x[i] - v0[i];
        if (inside(px, e1, e2, d00, d01, d11, den)) {
            memcpy(w, x, sizeof(x));
            memcpy(y, x, sizeof(x));
            return 0.0;
        }
    }
    /* the end points whose projection is inside: at their plane distance */
    const double *ends[2] = {a, b}, *rel[2] = {pa, pb}, dd_[2] = {da, db};
    int in[2];
    double proj[2][3];
    for (int e = 0; e < 2; ++e) {
        const double f = nn > 0.0 ? dd_[e] / nn : 0.0;
        for (int i = 0; i < 3; ++i)
            proj[e][i] = rel[e][i] - f * n[i];
        in[e] = nn > 0.0 && inside(proj[e], e1, e2, d00, d01, d11, den);
    }
    const int side = (da > 0.0 && db > 0.0) || (da < 0.0 && db < 0.0);
    const int near = fabs(db) < fabs(da);
    if (side && in[near]) { /* the nearer end point over the inside: no pair is nearer */
        memcpy(w, ends[near], 3 * sizeof(double));
        for (int i = 0; i < 3; ++i)
            y[i] = proj[near][i] + v0[i];
        return dd_[near] * dd_[near] / nn;
    }
    const double *ea[3] = {v0, v1, v2}, *eb[3] = {v1, v2, v0};
    double best = INFINITY, c1[3], c2[3];
    for (int e = 0; e < 3; ++e) {
        fx_segseg(a, b, ea[e], eb[e], c1, c2);
        const double dd = (c1[0] - c2[0]) * (c1[0] - c2[0]) + (c1[1] - c2[1]) * (c1[1] - c2[1]) +
                          (c1[2] - c2[2]) * (c1[2] - c2[2]);
        if (dd < best) {
            best = dd;
            memcpy(w, c1, sizeof(c1));
            memcpy(y, c2, sizeof(c2));
        }
    }
    for (int e = 0; e < 2; ++e) {
        if (!in[e])
            continue;
        const double dd = dd_[e] * dd_[e] / nn;
        if (dd < best) {
            best = dd;
            memcpy(w, ends[e], 3 * sizeof(double));
            for (int i = 0; i < 3; ++i)
                y[i] = proj[e][i] + v0[i];
        }
    }
    return best;
}

/* The pseudo-normal at p on triangle td (mesh_distance.py pseudo_normal): its face's, the
 * edge's (a barycentric coordinate below the tolerance) or the corner's (two of them). */
static const double *pseudo_normal(const double *td, const double *p)
{
    const double *a = td, *b = td + 3, *c = td + 6;
    const double v0[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]},
                 v1[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]},
                 v2[3] = {p[0] - a[0], p[1] - a[1], p[2] - a[2]};
    const double d00 = dot3(v0, v0), d01 = dot3(v0, v1), d11 = dot3(v1, v1);
    double lb, lc;
    barycentric(v2, v0, v1, d00, d01, d11, d00 * d11 - d01 * d01, &lb, &lc);
    const double lam[3] = {1.0 - lb - lc, lb, lc};
    int nz = 0, zi = 0;
    for (int i = 0; i < 3; ++i)
        if (lam[i] < MESH_FEATURE_TOL) {
            if (!nz)
                zi = i;
            ++nz;
        }
    if (nz == 0)
        return td + 9;
    if (nz == 1)
        return td + 12 + 3 * zi;
    int k = 0;
    for (int i = 1; i < 3; ++i)
        if (lam[i] > lam[k])
            k = i;
    return td + 21 + 3 * k;
}


/* ---------------------------------------------------------------- the segment query */

struct MeshTreeObject {
    PyObject_HEAD
    int N, T, height, closed;
    double *nodes; /* N x NODE */
    int *kids;     /* N x 4: left, right, start, count (a leaf: count > 0) */
    int *ids;      /* T: the triangles' indices in the mesh, in the tree's order */
    double *tri;   /* T x TD, in the tree's order */
};

/* A lower bound of the distance of the segment [a, a + u] from triangle td: its plane's and
 * its sphere's together (slab_bound, t = 0: the triangle's face normal, its centroid). */
static inline double tri_bound(const double *td, const double *a, const double *u)
{
    return slab_bound(td + 30, td + 9, 0.0, td[33], a, u);
}

enum { HV_NODE = 0, HV_TRI = 1, HV_CAND = 2 };

/* The band search's queue order: by key; at one key a bound (node, triangle) before a row,
 * rows by triangle index (the order of (distance, index) the rows come out in). */
static inline int hv_less(const MeshScratch *sc, const MeshVisit *x, const MeshVisit *y)
{
    if (x->key != y->key)
        return x->key < y->key;
    if ((x->kind == HV_CAND) != (y->kind == HV_CAND))
        return y->kind == HV_CAND;
    return x->kind == HV_CAND && sc->c[x->id].t < sc->c[y->id].t;
}

/* Room for one more element in the growing array *p of *cap elements of size bytes (n in
 * use): doubled when full; -1 without memory. */
static int grow(void **p, int *cap, int n, size_t size, int first)
{
    if (n < *cap)
        return 0;
    const int c = *cap ? 2 * *cap : first;
    void *q = realloc(*p, size * (size_t)c);
    if (!q)
        return -1;
    *p = q, *cap = c;
    return 0;
}

static int heap_push(MeshScratch *sc, double key, int id, int kind)
{
    if (grow((void **)&sc->h, &sc->hcap, sc->nh, sizeof(MeshVisit), 256) < 0)
        return -1;
    MeshVisit *h = sc->h;
    int i = sc->nh++;
    const MeshVisit e = {key, id, kind};
    while (i > 0) {
        const int p = (i - 1) / 2;
        if (!hv_less(sc, &e, &h[p]))
            break;
        h[i] = h[p];
        i = p;
    }
    h[i] = e;
    return 0;
}

static MeshVisit heap_pop(MeshScratch *sc)
{
    MeshVisit *h = sc->h;
    const MeshVisit top = h[0], e = h[--sc->nh];
    int i = 0;
    for (;;) {
        int c = 2 * i + 1;
        if (c >= sc->nh)
            break;
        if (c + 1 < sc->nh && hv_less(sc, &h[c + 1], &h[c]))
            ++c;
        if (!hv_less(sc, &h[c], &e))
            break;
        h[i] = h[c];
        i = c;
    }
    if (sc->nh)
        h[i] = e;
    return top;
}

typedef struct {
    int k;
    double lb; /* the node's lower bound, computed when it was pushed */
} Visit;

int mesh_query(const MeshTreeObject *M, const double *a, const double *b, double cutoff,
               double band, int max_rows, double far, double *r, int *hint, MeshScratch *sc)
{
    const double *nodes = M->nodes, *tri = M->tri;
    const int *kids = M->kids, *ids = M->ids;
    const double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
    const double uu = dot3(u, u);
    if (!isfinite(uu) || !isfinite(a[0] + a[1] + a[2]))
        return -2;
    double slo[3], shi[3];
    for (int i = 0; i < 3; ++i)
        slo[i] = a[i] < b[i] ? a[i] : b[i], shi[i] = a[i] < b[i] ? b[i] : a[i];
    const double root = node_bound(nodes, a, u, uu, slo, shi, INFINITY);
    if (M->closed && root > far + MESH_FAR_MARGIN) {
        /* outside the box or the sphere that holds a closed mesh, farther than far: outside,
         * and the row is that bound, from the segment's point nearest the sphere's centre */
        const double s0 = seg_param(nodes, a, u, uu);
        double g[3];
        for (int i = 0; i < 3; ++i)
            r[1 + i] = a[i] + s0 * u[i], g[i] = r[1 + i] - nodes[i];
        const double gn = sqrt(dot3(g, g));
        r[0] = root;
        for (int i = 0; i < 3; ++i)
            r[4 + i] = gn > 0.0 ? g[i] / gn : (i == 2);
        return 1;
    }
    Visit stack[MESH_DEPTH + 2];
    /* the nearest triangle: branch and bound, the nearer child first; ties to the lower index.
     * The hint (the last query's nearest, e.g. the previous control period's) only starts the
     * bound: the same triangle is found without it. */
    double best = INFINITY, bw[3] = {0}, by[3] = {0};
    int bt = -1, top = 0;
    if (hint && *hint >= 0 && *hint < M->T) {
        bt = *hint;
        best = sqrt(seg_tri(a, b, tri + TD * bt, 1, bw, by));
    }
    stack[top++] = (Visit){0, root};
    while (top) {
        const Visit v = stack[--top];
        if (v.lb > best + MESH_SLACK)
            continue;
        const int *kd = kids + 4 * v.k;
        if (kd[3] > 0) {
            for (int i = kd[2]; i < kd[2] + kd[3]; ++i) {
                const double *td = tri + TD * i;
                if (i == bt || tri_bound(td, a, u) > best + MESH_SLACK)
                    continue;
                double w[3], y[3];
                const double d = sqrt(seg_tri(a, b, td, 1, w, y));
                if (d < best || (d == best && ids[i] < ids[bt])) {
                    best = d, bt = i;
                    memcpy(bw, w, sizeof(w));
                    memcpy(by, y, sizeof(y));
                }
            }
            continue;
        }
        const double thr = best + MESH_SLACK,
                     l0 = node_bound(nodes + NODE * kd[0], a, u, uu, slo, shi, thr),
                     l1 = node_bound(nodes + NODE * kd[1], a, u, uu, slo, shi, thr);
        if (l0 <= l1) { /* the nearer child on top; one beyond the best is not pushed */
            if (l1 <= thr)
                stack[top++] = (Visit){kd[1], l1};
            if (l0 <= thr)
                stack[top++] = (Visit){kd[0], l0};
        } else {
            if (l0 <= thr)
                stack[top++] = (Visit){kd[0], l0};
            if (l1 <= thr)
                stack[top++] = (Visit){kd[1], l1};
        }
    }
    if (bt < 0 || !isfinite(best))
        return -2;
    if (hint)
        *hint = bt;
    const double *Nn = pseudo_normal(tri + TD * bt, by);
    double d0, g0[3];
    const double v[3] = {bw[0] - by[0], bw[1] - by[1], bw[2] - by[2]};
    if (!(best > MESH_TOUCH)) { /* on the surface or crossing it: the outward pseudo-normal */
        const double nn = sqrt(dot3(Nn, Nn));
        d0 = 0.0;
        for (int i = 0; i < 3; ++i)
            g0[i] = Nn[i] / nn;
    } else {
        const double sgn = dot3(v, Nn) >= 0.0 ? 1.0 : -1.0;
        d0 = sgn * best;
        for (int i = 0; i < 3; ++i)
            g0[i] = sgn * v[i] / best;
    }
    r[0] = d0;
    for (int i = 0; i < 3; ++i)
        r[1 + i] = bw[i], r[4 + i] = g0[i];
    int m = 1;
    if (!(d0 > MESH_TOUCH && d0 < cutoff && max_rows > 1))
        return m;
    /* the band's other triangles, nearest first (best-first over the tree: the rows come out
     * in the order of (distance, triangle index); a triangle's exact distance is computed only
     * when its bound comes up), kept unless like a row kept before (its direction at its
     * place); done at max_rows rows */
    const double reach = d0 + band;
    sc->nh = 0, sc->nc = 0;
    if (heap_push(sc, root - MESH_SLACK, 0, HV_NODE) < 0)
        return -1;
    while (sc->nh && m < max_rows) {
        const MeshVisit e = heap_pop(sc);
        if (e.kind == HV_CAND) {
            const MeshCand *c = sc->c + e.id;
            int like = 0;
            for (int k = 0; k < m && !like; ++k) {
                const double *ro = r + 7 * k;
                const double dw[3] = {c->w[0] - ro[1], c->w[1] - ro[2], c->w[2] - ro[3]};
                like = dot3(c->g, ro + 4) > MESH_SAME && sqrt(dot3(dw, dw)) <= band;
            }
            if (!like) {
                double *ro = r + 7 * m++;
                ro[0] = c->d;
                for (int i = 0; i < 3; ++i)
                    ro[1 + i] = c->w[i], ro[4 + i] = c->g[i];
            }
            continue;
        }
        if (e.key > reach) /* every bound left is beyond the band */
            break;
        if (e.kind == HV_TRI) {
            double w[3], y[3];
            const double d = sqrt(seg_tri(a, b, tri + TD * e.id, 0, w, y));
            if (!(d <= reach && d > MESH_TOUCH))
                continue;
            if (grow((void **)&sc->c, &sc->cap, sc->nc, sizeof(MeshCand), 64) < 0)
                return -1;
            MeshCand *c = sc->c + sc->nc;
            c->d = d, c->t = ids[e.id];
            for (int j = 0; j < 3; ++j)
                c->w[j] = w[j], c->g[j] = (w[j] - y[j]) / d;
            if (heap_push(sc, d, sc->nc++, HV_CAND) < 0)
                return -1;
            continue;
        }
        const int *kd = kids + 4 * e.id;
        if (kd[3] == 0) {
            for (int h = 0; h < 2; ++h) {
                const double lb = node_bound(nodes + NODE * kd[h], a, u, uu, slo, shi,
                                             reach + MESH_SLACK);
                if (lb <= reach + MESH_SLACK && heap_push(sc, lb - MESH_SLACK, kd[h], HV_NODE) < 0)
                    return -1;
            }
            continue;
        }
        for (int i = kd[2]; i < kd[2] + kd[3]; ++i) {
            const double lb = tri_bound(tri + TD * i, a, u);
            if (lb <= reach + MESH_SLACK && heap_push(sc, lb - MESH_SLACK, i, HV_TRI) < 0)
                return -1;
        }
    }
    return m;
}

/* ---------------------------------------------------------------- MeshTree */

static void MT_dealloc(MeshTreeObject *self)
{
    free(self->nodes);
    free(self->kids);
    free(self->ids);
    free(self->tri);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* MeshTree(P, normals, closed=False): P (T, 3, 3) the triangles [m], normals (T, 21) each
 * one's face normal, its edges' pseudo-normals (edge k opposite corner k) and its corners'
 * (mesh_distance.py); closed: they bound a region (checked by mesh_distance.py). */
static int MT_init(MeshTreeObject *self, PyObject *args, PyObject *kw)
{
    static char *kwlist[] = {"P", "normals", "closed", NULL};
    PyObject *op, *on;
    int closed = 0;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "OO|p:MeshTree", kwlist, &op, &on, &closed))
        return -1;
    if (self->tri) {
        PyErr_SetString(PyExc_TypeError, "MeshTree: already built");
        return -1;
    }
    PyArrayObject *p = (PyArrayObject *)PyArray_FROMANY(op, NPY_DOUBLE, 3, 3, NPY_ARRAY_IN_ARRAY);
    PyArrayObject *nm = p ? (PyArrayObject *)PyArray_FROMANY(on, NPY_DOUBLE, 2, 2,
                                                             NPY_ARRAY_IN_ARRAY) : NULL;
    if (!nm) {
        Py_XDECREF(p);
        return -1;
    }
    int rc = -1;
    double *C = NULL;
    const npy_intp T = PyArray_DIM(p, 0);
    if (T < 1 || T > 50000000 || PyArray_DIM(p, 1) != 3 || PyArray_DIM(p, 2) != 3 ||
        PyArray_DIM(nm, 0) != T || PyArray_DIM(nm, 1) != TN) {
        PyErr_SetString(PyExc_ValueError, "MeshTree: P must be (T >= 1, 3, 3) and normals "
                                          "(T, 21)");
        goto done;
    }
    const double *P = (const double *)PyArray_DATA(p), *Nm = (const double *)PyArray_DATA(nm);
    for (npy_intp i = 0; i < 9 * T; ++i)
        if (!isfinite(P[i])) {
            PyErr_SetString(PyExc_ValueError, "MeshTree: the triangles hold NaN or inf");
            goto done;
        }
    for (npy_intp i = 0; i < TN * T; ++i)
        if (!isfinite(Nm[i])) {
            PyErr_SetString(PyExc_ValueError, "MeshTree: the normals hold NaN or inf");
            goto done;
        }
    /* a split leaves at least 2 triangles a side: at most ceil(T / 2) leaves, 2 leaves - 1
     * nodes */
    const size_t N = (size_t)T + 2;
    self->nodes = (double *)calloc(N * NODE, sizeof(double));
    self->kids = (int *)calloc(N * 4, sizeof(int));
    self->ids = (int *)malloc(sizeof(int) * (size_t)T);
    self->tri = (double *)malloc(sizeof(double) * TD * (size_t)T);
    C = (double *)malloc(sizeof(double) * 3 * (size_t)T);
    if (!self->nodes || !self->kids || !self->ids || !self->tri || !C) {
        PyErr_NoMemory();
        goto done;
    }
    for (npy_intp t = 0; t < T; ++t) {
        self->ids[t] = (int)t;
        for (int a = 0; a < 3; ++a)
            C[3 * t + a] = (P[9 * t + a] + P[9 * t + 3 + a] + P[9 * t + 6 + a]) / 3.0;
    }
    self->height = 0;
    self->N = build(P, C, self->ids, 0, (int)T, self->nodes, self->kids, 0, 0, &self->height);
    self->T = (int)T;
    self->closed = closed;
    if (self->height > MESH_DEPTH) {
        PyErr_SetString(PyExc_ValueError, "MeshTree: the tree is too deep");
        goto done;
    }
    for (npy_intp i = 0; i < T; ++i) { /* the tree's order: corners, normals, sphere */
        const int t = self->ids[i];
        double *td = self->tri + TD * i;
        memcpy(td, P + 9 * t, 9 * sizeof(double));
        memcpy(td + 9, Nm + TN * t, TN * sizeof(double));
        double r2 = 0.0;
        for (int v = 0; v < 3; ++v) {
            double e2 = 0.0;
            for (int a = 0; a < 3; ++a) {
                const double e = td[3 * v + a] - C[3 * t + a];
                e2 += e * e;
            }
            r2 = e2 > r2 ? e2 : r2;
        }
        memcpy(td + 30, C + 3 * t, 3 * sizeof(double));
        td[33] = inflate(sqrt(r2));
    }
    rc = 0;
done:
    free(C);
    Py_DECREF(p);
    Py_DECREF(nm);
    if (rc < 0) { /* not built */
        free(self->nodes), free(self->kids), free(self->ids), free(self->tri);
        self->nodes = NULL, self->kids = NULL, self->ids = NULL, self->tri = NULL;
    }
    return rc;
}

static int mt_ready(const MeshTreeObject *self)
{
    if (self->tri)
        return 1;
    PyErr_SetString(PyExc_ValueError, "MeshTree: not built");
    return 0;
}

/* rows(a, b, cutoff, band, max_rows, hint=-1, far=inf) -> (m, 7) */
static PyObject *MT_rows(MeshTreeObject *self, PyObject *args)
{
    PyObject *oa, *ob;
    double cutoff, band, a[3], b[3], far = INFINITY;
    int max_rows, hint = -1;
    if (!mt_ready(self) ||
        !PyArg_ParseTuple(args, "OOddi|id:rows", &oa, &ob, &cutoff, &band, &max_rows, &hint,
                          &far) ||
        read_point(oa, a) < 0 || read_point(ob, b) < 0)
        return NULL;
    if (hint < -1 || hint >= self->T) {
        PyErr_Format(PyExc_ValueError, "MeshTree.rows: hint must be -1 or a position in "
                     "0..%d of the tree's order", self->T - 1);
        return NULL;
    }
    if (max_rows < 1 || max_rows > MESH_MAX_ROWS || !(band >= 0.0) || isnan(cutoff) ||
        isnan(far)) {
        PyErr_SetString(PyExc_ValueError, "MeshTree.rows: max_rows must be in 1..32, band >= 0 "
                                          "and cutoff and far numbers");
        return NULL;
    }
    double r[7 * MESH_MAX_ROWS];
    MeshScratch sc = {0};
    const int m = mesh_query(self, a, b, cutoff, band, max_rows, far, r,
                             hint >= 0 ? &hint : NULL, &sc);
    free(sc.c);
    free(sc.h);
    if (m < 0) {
        if (m == -1)
            return PyErr_NoMemory();
        PyErr_SetString(PyExc_ValueError, "MeshTree.rows: the segment is too far out");
        return NULL;
    }
    npy_intp dims[2] = {m, 7};
    PyObject *out = PyArray_SimpleNew(2, dims, NPY_DOUBLE);
    if (out)
        memcpy(PyArray_DATA((PyArrayObject *)out), r, sizeof(double) * 7 * (size_t)m);
    return out;
}

static PyObject *mt_array(const void *data, int nd, npy_intp d0, npy_intp d1, int type)
{
    npy_intp dims[2] = {d0, d1};
    PyObject *o = PyArray_SimpleNew(nd, dims, type);
    if (o)
        memcpy(PyArray_DATA((PyArrayObject *)o), data, (size_t)PyArray_NBYTES((PyArrayObject *)o));
    return o;
}

static PyObject *MT_nodes(MeshTreeObject *self, void *c)
{
    (void)c;
    return mt_ready(self) ? mt_array(self->nodes, 2, self->N, NODE, NPY_DOUBLE) : NULL;
}

static PyObject *MT_kids(MeshTreeObject *self, void *c)
{
    (void)c;
    return mt_ready(self) ? mt_array(self->kids, 2, self->N, 4, NPY_INT32) : NULL;
}

static PyObject *MT_order(MeshTreeObject *self, void *c)
{
    (void)c;
    return mt_ready(self) ? mt_array(self->ids, 1, self->T, 0, NPY_INT32) : NULL;
}

static PyObject *MT_height(MeshTreeObject *self, void *c)
{
    (void)c;
    return mt_ready(self) ? PyLong_FromLong(self->height) : NULL;
}

static PyObject *MT_closed(MeshTreeObject *self, void *c)
{
    (void)c;
    return mt_ready(self) ? PyBool_FromLong(self->closed) : NULL;
}

static PyMethodDef MT_methods[] = {
    {"rows", (PyCFunction)MT_rows, METH_VARARGS,
     "rows(a, b, cutoff, band, max_rows) -> (m, 7): the rows (d [m], witness w (3), direction "
     "g (3)) of segment [a, b] (3,) [m, the mesh's frame]: the signed nearest first; when it "
     "is outside and below cutoff [m], the other parts of the mesh within band [m] of it, at "
     "most max_rows (1..32) in all. hint: a position in the tree's order to start the search "
     "at (the compiled step's: the last nearest); the rows do not depend on it. far [m]: a "
     "closed mesh whose bounding box or sphere is farther from the segment gives one row, "
     "that bound (outside), without a search."},
    {NULL, NULL, 0, NULL}};

static PyGetSetDef MT_getset[] = {
    {"nodes", (getter)MT_nodes, NULL, "(N, 15): each node's sphere (centre, radius), its box (lo, "
     "hi), its slab (unit normal, half thickness, radius across) (a copy)", NULL},
    {"kids", (getter)MT_kids, NULL, "(N, 4): each node's left, right, start, count (a leaf: "
     "count > 0, its triangles order[start:start + count]) (a copy)", NULL},
    {"order", (getter)MT_order, NULL, "(T,): the triangles' indices in the tree's order", NULL},
    {"height", (getter)MT_height, NULL, "the tree's height (the root: 0)", NULL},
    {"closed", (getter)MT_closed, NULL, "the triangles bound a region", NULL},
    {NULL, NULL, NULL, NULL, NULL}};

PyTypeObject MeshTreeType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "rcmarm._core.MeshTree",
    .tp_basicsize = sizeof(MeshTreeObject),
    .tp_dealloc = (destructor)MT_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "MeshTree(P, normals, closed=False): a tree of bounding spheres, boxes and slabs "
              "over triangles P (T, 3, 3) [m] with their pseudo-normals (T, 21), for the signed "
              "rows of segments (geometry/mesh_distance.py TriangleMesh.segment_rows).",
    .tp_methods = MT_methods,
    .tp_getset = MT_getset,
    .tp_init = (initproc)MT_init,
    .tp_new = PyType_GenericNew,
};
