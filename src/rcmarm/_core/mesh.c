/* Segment queries on triangle meshes (the mesh regions, control/tasks/forbidden_mesh.py): a
 * bounding-sphere tree over the triangles (mesh_tree) and, for one segment, the signed
 * nearest row and the rows of the other parts of the mesh within a band (mesh_rows), as
 * geometry/mesh_distance.py TriangleMesh.distance and .rows compute them with coal (their
 * reference: the same closest points, the same pseudo-normal sign, the same greedy choice of
 * the band's rows). Written here because the step needs it at 1 kHz: the Python path with
 * coal and numpy costs milliseconds a step near a 10k-triangle mesh (docs/safety.md). */

#include "core.h"
#include "stack.h"

#include <stdlib.h>
#include <string.h>

#define MESH_LEAF 4
#define MESH_FEATURE_TOL 1e-9 /* mesh_distance.py FEATURE_TOL */
#define MESH_TOUCH 1e-12      /* mesh_distance.py TOUCH */
#define MESH_SAME 0.995       /* mesh_distance.py SAME_DIRECTION */
#define TD 30                 /* floats per triangle: corners 9, face normal 3, edges 9, corners' 9 */
#define NODE 10               /* floats per node: its sphere (centre 3, radius), its box (lo, hi) */

/* ---------------------------------------------------------------- the tree */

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

/* Node k over order[s, s + n): its box and bounding sphere (the box's centre, half its
 * diagonal), then children by a median split along the box's longest axis; returns the next
 * free node. */
static int build(const double *P, const double *C, int *order, int s, int n, double *nodes,
                 int *kids, int k)
{
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (int i = s; i < s + n; ++i)
        for (int v = 0; v < 3; ++v)
            for (int a = 0; a < 3; ++a) {
                const double x = P[9 * order[i] + 3 * v + a];
                lo[a] = x < lo[a] ? x : lo[a], hi[a] = x > hi[a] ? x : hi[a];
            }
    double r2 = 0.0, *nd = nodes + NODE * k;
    for (int a = 0; a < 3; ++a) {
        nd[a] = 0.5 * (lo[a] + hi[a]);
        r2 += 0.25 * (hi[a] - lo[a]) * (hi[a] - lo[a]);
        nd[4 + a] = lo[a], nd[7 + a] = hi[a];
    }
    nd[3] = sqrt(r2) * (1.0 + 1e-12) + 1e-15; /* rounding: every corner inside */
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
    const int next = build(P, C, order, s, h, nodes, kids, k + 1);
    kd[1] = next;
    return build(P, C, order, s + h, n - h, nodes, kids, next);
}

/* mesh_tree(P) -> (nodes (N, 10), kids (N, 4), order (T,)): P (T, 3, 3) the triangles; a node
 * is its sphere (centre, radius), its box (lo, hi) and (left, right, start, count): a leaf has
 * count > 0, its triangles order[start:start + count]. */
static PyObject *py_mesh_tree(PyObject *mod, PyObject *arg)
{
    (void)mod;
    PyArrayObject *p = (PyArrayObject *)PyArray_FROMANY(arg, NPY_DOUBLE, 3, 3,
                                                         NPY_ARRAY_IN_ARRAY);
    if (!p)
        return NULL;
    const npy_intp T = PyArray_DIM(p, 0);
    if (T < 1 || T > 50000000 || PyArray_DIM(p, 1) != 3 || PyArray_DIM(p, 2) != 3) {
        Py_DECREF(p);
        PyErr_SetString(PyExc_ValueError, "mesh_tree: P must be (T >= 1, 3, 3)");
        return NULL;
    }
    const double *P = (const double *)PyArray_DATA(p);
    /* a split leaves at least 2 triangles a side: at most ceil(T / 2) leaves, 2 leaves - 1
     * nodes */
    const npy_intp N = T + 2;
    npy_intp dn[2] = {N, NODE}, dk[2] = {N, 4}, dt[1] = {T};
    PyArrayObject *nodes = (PyArrayObject *)PyArray_ZEROS(2, dn, NPY_DOUBLE, 0);
    PyArrayObject *kids = (PyArrayObject *)PyArray_ZEROS(2, dk, NPY_INT32, 0);
    PyArrayObject *order = (PyArrayObject *)PyArray_SimpleNew(1, dt, NPY_INT32);
    double *C = (double *)malloc(sizeof(double) * 3 * (size_t)T);
    if (!nodes || !kids || !order || !C) {
        Py_XDECREF(nodes), Py_XDECREF(kids), Py_XDECREF(order), Py_DECREF(p), free(C);
        return PyErr_NoMemory();
    }
    int *o = (int *)PyArray_DATA(order);
    for (npy_intp t = 0; t < T; ++t) {
        o[t] = (int)t;
        for (int a = 0; a < 3; ++a)
            C[3 * t + a] = (P[9 * t + a] + P[9 * t + 3 + a] + P[9 * t + 6 + a]) / 3.0;
    }
    const int used = build(P, C, o, 0, (int)T, (double *)PyArray_DATA(nodes),
                           (int *)PyArray_DATA(kids), 0);
    free(C);
    Py_DECREF(p);
    PyObject *nd = PySequence_GetSlice((PyObject *)nodes, 0, used);
    PyObject *kd = PySequence_GetSlice((PyObject *)kids, 0, used);
    Py_DECREF(nodes), Py_DECREF(kids);
    if (!nd || !kd) {
        Py_XDECREF(nd), Py_XDECREF(kd), Py_DECREF(order);
        return NULL;
    }
    return Py_BuildValue("(NNN)", nd, kd, order);
}

/* ---------------------------------------------------------------- the queries */

static double point_segment(const double *p, const double *a, const double *u, double uu)
{
    double s = 0.0, d[3];
    if (uu > 0.0)
        s = clip(((p[0] - a[0]) * u[0] + (p[1] - a[1]) * u[1] + (p[2] - a[2]) * u[2]) / uu,
                 0.0, 1.0);
    for (int i = 0; i < 3; ++i)
        d[i] = p[i] - (a[i] + s * u[i]);
    return sqrt(dot3(d, d));
}

/* A lower bound of the distance of the segment [a, b] (u = b - a, uu = u . u; its box slo, shi)
 * from node nd's triangles: the larger of its sphere's and its box's (the gap between the
 * two boxes). */
static double node_bound(const double *nd, const double *a, const double *u, double uu,
                         const double *slo, const double *shi)
{
    double g2 = 0.0;
    for (int i = 0; i < 3; ++i) {
        const double g = nd[4 + i] - shi[i] > slo[i] - nd[7 + i] ? nd[4 + i] - shi[i]
                                                                 : slo[i] - nd[7 + i];
        if (g > 0.0)
            g2 += g * g;
    }
    const double sb = point_segment(nd, a, u, uu) - nd[3], bb = sqrt(g2);
    return sb > bb ? sb : bb;
}

/* Squared distance of segment [a, b] from triangle tri (9), its closest points w (segment)
 * and y (triangle); cross: also where the segment passes through the triangle (distance 0). */
double seg_tri(const double *a, const double *b, const double *tri, int cross, double *w,
               double *y)
{
    const double *v0 = tri, *v1 = tri + 3, *v2 = tri + 6;
    if (cross) {
        double e1[3], e2[3], n[3], pa[3], pb[3];
        for (int i = 0; i < 3; ++i)
            e1[i] = v1[i] - v0[i], e2[i] = v2[i] - v0[i], pa[i] = a[i] - v0[i],
            pb[i] = b[i] - v0[i];
        cross3(e1, e2, n);
        const double da = dot3(n, pa), db = dot3(n, pb);
        if (((da <= 0.0 && db >= 0.0) || (da >= 0.0 && db <= 0.0)) && da != db) {
            const double s = da / (da - db);
            double x[3], px[3];
            for (int i = 0; i < 3; ++i)
                x[i] = a[i] + s * (b[i] - a[i]), px[i] = x[i] - v0[i];
            const double d00 = dot3(e1, e1), d01 = dot3(e1, e2), d11 = dot3(e2, e2),
                         d20 = dot3(px, e1), d21 = dot3(px, e2), den = d00 * d11 - d01 * d01;
            const double lb = (d11 * d20 - d01 * d21) / den, lc = (d00 * d21 - d01 * d20) / den;
            if (lb >= 0.0 && lc >= 0.0 && lb + lc <= 1.0) {
                memcpy(w, x, sizeof(x));
                memcpy(y, x, sizeof(x));
                return 0.0;
            }
        }
    }
    const double *ea[3] = {v0, v1, v2}, *eb[3] = {v1, v2, v0}, *ends[2] = {a, b};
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
        const double *p = ends[e];
        fx_point_triangle(p, v0, v1, v2, c2);
        const double dd = (p[0] - c2[0]) * (p[0] - c2[0]) + (p[1] - c2[1]) * (p[1] - c2[1]) +
                          (p[2] - c2[2]) * (p[2] - c2[2]);
        if (dd < best) {
            best = dd;
            memcpy(w, p, 3 * sizeof(double));
            memcpy(y, c2, sizeof(c2));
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
    const double d00 = dot3(v0, v0), d01 = dot3(v0, v1), d11 = dot3(v1, v1), d20 = dot3(v2, v0),
                 d21 = dot3(v2, v1), den = d00 * d11 - d01 * d01;
    const double lb = (d11 * d20 - d01 * d21) / den, lc = (d00 * d21 - d01 * d20) / den;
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

typedef struct {
    double d;
    int t; /* the triangle's index in the mesh */
    double w[3], g[3];
} Cand;

static int by_distance(const void *x, const void *y)
{
    const Cand *a = (const Cand *)x, *b = (const Cand *)y;
    return a->d < b->d ? -1 : a->d > b->d ? 1 : (a->t > b->t) - (a->t < b->t);
}

/* mesh_rows(nodes, kids, tri, ids, a, b, cutoff, band, max_rows) -> rows (m, 7): of segment
 * [a, b] (3,) against the tree (mesh_tree) of the triangles tri (T, 30) in the tree's order
 * (corners 9, face normal 3, the edges' pseudo-normals 9 (edge k opposite corner k), the
 * corners' 9), ids (T,) their indices in the mesh: each row (d, w (3), g (3)). The first is
 * the signed nearest (TriangleMesh.distance); when it is outside, below cutoff [m] and
 * max_rows > 1, the rows of the other triangles within band of it follow (TriangleMesh.rows:
 * the nearest first, one per direction at one place). */
static PyObject *py_mesh_rows(PyObject *mod, PyObject *args)
{
    (void)mod;
    PyObject *o[6];
    double cutoff, band;
    int max_rows;
    if (!PyArg_ParseTuple(args, "OOOOOOddi:mesh_rows", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5],
                          &cutoff, &band, &max_rows))
        return NULL;
    const int types[6] = {NPY_DOUBLE, NPY_INT32, NPY_DOUBLE, NPY_INT32, NPY_DOUBLE, NPY_DOUBLE};
    PyArrayObject *x[6] = {NULL};
    PyObject *out = NULL;
    int *stack = NULL;
    Cand *cand = NULL;
    for (int i = 0; i < 6; ++i)
        if (!(x[i] = (PyArrayObject *)PyArray_FROMANY(o[i], types[i], 1, 2, NPY_ARRAY_IN_ARRAY)))
            goto done;
    const npy_intp N = PyArray_DIM(x[0], 0), T = PyArray_DIM(x[2], 0);
    if (PyArray_NDIM(x[0]) != 2 || PyArray_DIM(x[0], 1) != NODE || PyArray_NDIM(x[1]) != 2 ||
        PyArray_DIM(x[1], 0) != N || PyArray_DIM(x[1], 1) != 4 || N < 1 ||
        PyArray_NDIM(x[2]) != 2 || PyArray_DIM(x[2], 1) != TD || PyArray_SIZE(x[3]) != T ||
        PyArray_SIZE(x[4]) != 3 || PyArray_SIZE(x[5]) != 3 || max_rows < 1 || !(band >= 0.0)) {
        PyErr_SetString(PyExc_ValueError, "mesh_rows: bad tree, triangles, segment or counts");
        goto done;
    }
    const double *nodes = (const double *)PyArray_DATA(x[0]), *tri = PyArray_DATA(x[2]),
                 *a = PyArray_DATA(x[4]), *b = PyArray_DATA(x[5]);
    const int *kids = (const int *)PyArray_DATA(x[1]), *ids = PyArray_DATA(x[3]);
    for (npy_intp k = 0; k < N; ++k) { /* a tree from mesh_tree: indices in range */
        const int *kd = kids + 4 * k;
        if (kd[3] > 0 ? (kd[2] < 0 || kd[2] + kd[3] > T)
                      : (kd[0] <= k || kd[0] >= N || kd[1] <= k || kd[1] >= N)) {
            PyErr_SetString(PyExc_ValueError, "mesh_rows: the tree is not mesh_tree's");
            goto done;
        }
    }
    const double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
    const double uu = dot3(u, u);
    double slo[3], shi[3];
    for (int i = 0; i < 3; ++i)
        slo[i] = a[i] < b[i] ? a[i] : b[i], shi[i] = a[i] < b[i] ? b[i] : a[i];
    stack = (int *)malloc(sizeof(int) * (size_t)(N + 1));
    if (!stack) {
        PyErr_NoMemory();
        goto done;
    }
    /* the nearest triangle: branch and bound, the nearer child first; ties to the lower index */
    double best = INFINITY, bw[3] = {0}, by[3] = {0};
    int bt = -1, top = 0;
    stack[top++] = 0;
    while (top) {
        const int k = stack[--top];
        if (node_bound(nodes + NODE * k, a, u, uu, slo, shi) > best)
            continue;
        const int *kd = kids + 4 * k;
        if (kd[3] > 0) {
            for (int i = kd[2]; i < kd[2] + kd[3]; ++i) {
                double w[3], y[3];
                const double d = sqrt(seg_tri(a, b, tri + TD * i, 1, w, y));
                if (d < best || (d == best && ids[i] < ids[bt])) {
                    best = d, bt = i;
                    memcpy(bw, w, sizeof(w));
                    memcpy(by, y, sizeof(y));
                }
            }
            continue;
        }
        const double l0 = node_bound(nodes + NODE * kd[0], a, u, uu, slo, shi),
                     l1 = node_bound(nodes + NODE * kd[1], a, u, uu, slo, shi);
        stack[top++] = l0 <= l1 ? kd[1] : kd[0];
        stack[top++] = l0 <= l1 ? kd[0] : kd[1];
    }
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
    int m = 1, nc = 0, cap = 0;
    if (d0 > MESH_TOUCH && d0 < cutoff && max_rows > 1) { /* the band's other triangles */
        const double reach = d0 + band;
        top = 0;
        stack[top++] = 0;
        while (top) {
            const int k = stack[--top];
            if (node_bound(nodes + NODE * k, a, u, uu, slo, shi) > reach)
                continue;
            const int *kd = kids + 4 * k;
            if (kd[3] == 0) {
                stack[top++] = kd[1];
                stack[top++] = kd[0];
                continue;
            }
            for (int i = kd[2]; i < kd[2] + kd[3]; ++i) {
                double w[3], y[3];
                const double d = sqrt(seg_tri(a, b, tri + TD * i, 0, w, y));
                if (!(d <= reach && d > MESH_TOUCH))
                    continue;
                if (nc == cap) {
                    cap = cap ? 2 * cap : 64;
                    Cand *c2 = (Cand *)realloc(cand, sizeof(Cand) * (size_t)cap);
                    if (!c2) {
                        PyErr_NoMemory();
                        goto done;
                    }
                    cand = c2;
                }
                Cand *c = cand + nc++;
                c->d = d, c->t = ids[i];
                for (int j = 0; j < 3; ++j)
                    c->w[j] = w[j], c->g[j] = (w[j] - y[j]) / d;
            }
        }
        qsort(cand, (size_t)nc, sizeof(Cand), by_distance);
    }
    npy_intp dims[2] = {max_rows, 7};
    out = PyArray_ZEROS(2, dims, NPY_DOUBLE, 0);
    if (!out)
        goto done;
    double *r = (double *)PyArray_DATA((PyArrayObject *)out);
    r[0] = d0;
    for (int i = 0; i < 3; ++i)
        r[1 + i] = bw[i], r[4 + i] = g0[i];
    /* greedy, nearest first: drop the candidates like the last row kept (its direction at
     * its place), keep the nearest left */
    const double *w = r + 1, *g = r + 4;
    int first = 0;
    while (m < max_rows) {
        int next = -1;
        for (int i = first; i < nc; ++i) {
            Cand *c = cand + i;
            if (c->t < 0)
                continue;
            const double dw[3] = {c->w[0] - w[0], c->w[1] - w[1], c->w[2] - w[2]};
            if (dot3(c->g, g) > MESH_SAME && sqrt(dot3(dw, dw)) <= band)
                c->t = -1;
            else if (next < 0)
                next = i;
        }
        if (next < 0)
            break;
        first = next;
        double *ro = r + 7 * m++;
        ro[0] = cand[next].d;
        for (int i = 0; i < 3; ++i)
            ro[1 + i] = cand[next].w[i], ro[4 + i] = cand[next].g[i];
        w = ro + 1, g = ro + 4;
    }
    if (m < max_rows) {
        PyObject *cut = PySequence_GetSlice(out, 0, m);
        Py_SETREF(out, cut);
    }
done:
    for (int i = 0; i < 6; ++i)
        Py_XDECREF(x[i]);
    free(stack);
    free(cand);
    return out;
}

PyMethodDef mesh_methods[] = {
    {"mesh_tree", py_mesh_tree, METH_O,
     "mesh_tree(P) -> (nodes, kids, order): a bounding-sphere tree over triangles P (T, 3, 3)."},
    {"mesh_rows", py_mesh_rows, METH_VARARGS,
     "mesh_rows(nodes, kids, tri, ids, a, b, cutoff, band, max_rows) -> rows (m, 7): a "
     "segment's rows on a triangle mesh (d, witness, direction)."},
    {NULL, NULL, 0, NULL}};
