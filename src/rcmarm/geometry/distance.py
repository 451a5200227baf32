"""Closest points and distances between points, segments and the fixture primitives (numpy).

Every function is vectorized over leading axes ``(...)`` and works in one frame (the base
frame of the arm in the controllers). Distances are in metres; a *signed* distance is
negative inside a primitive. The witness points and the unit normal ``n`` (pointing from
the obstacle toward the moving body) give the distance's rate: for a body point ``w`` with
velocity ``v_w`` and a static obstacle, ``ḋ = nᵀ v_w``; for two moving bodies with witness
points ``w_a``, ``w_b``, ``ḋ = nᵀ (v_a − v_b)`` (the envelope theorem: the witness points'
own sliding along the bodies does not change ``d`` to first order, wherever the closest
points are unique). :mod:`rcmarm.geometry.jacobians` turns this into rows over the joints.

The segment–segment routine is Ericson's (Real-Time Collision Detection, 2005, §5.1.9), in
numpy because it runs on arrays of capsule pairs.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["closest_point_segment", "closest_segment_segment", "closest_point_triangle",
           "unit_normal", "segment_halfspace", "segment_sphere", "segment_capsule",
           "segment_convex", "convex_hull", "EPS", "TIE"]

#: Squared lengths below this are degenerate (a segment that is a point) [m²].
EPS = 1e-18
#: Facet values of a polytope this close are a tie (segment_convex) [m].
TIE = 1e-12

F = NDArray[np.float64]


def _dot(a: F, b: F) -> F:
    return np.einsum("...i,...i->...", a, b)


def closest_point_segment(p: F, a: F, b: F) -> tuple[F, F]:
    """The point of segment ``[a, b]`` closest to ``p`` (all (..., 3)): ``(w (..., 3),
    s (...,))`` with ``w = a + s (b − a)``, ``s ∈ [0, 1]``."""
    d = b - a
    dd = _dot(d, d)
    s = np.where(dd > EPS, np.clip(_dot(p - a, d) / np.where(dd > EPS, dd, 1.0), 0.0, 1.0),
                 0.0)
    return a + s[..., None] * d, s


def closest_segment_segment(p1: F, q1: F, p2: F, q2: F) -> tuple[F, F, F, F]:
    """Closest points of segments ``[p1, q1]`` and ``[p2, q2]`` (all (..., 3)).

    Returns ``(c1, c2, s, t)``: ``c1 = p1 + s (q1 − p1)`` and ``c2 = p2 + t (q2 − p2)``, with
    ``s, t ∈ [0, 1]``; ``|c1 − c2|`` is the distance between the segments. Degenerate segments
    (points) and parallel ones are handled (for parallel segments one of the closest pairs).
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e = _dot(d1, d1), _dot(d2, d2)
    f, c, b = _dot(d2, r), _dot(d1, r), _dot(d1, d2)
    a_ok, e_ok = a > EPS, e > EPS
    sa, se = np.where(a_ok, a, 1.0), np.where(e_ok, e, 1.0)
    denom = a * e - b * b
    # general case: s on the infinite lines' closest pair, clamped (0 for parallel lines)
    par = denom <= 1e-12 * np.maximum(a * e, EPS)
    s = np.where(par, 0.0, np.clip((b * f - c * e) / np.where(par, 1.0, denom), 0.0, 1.0))
    t = (b * s + f) / se
    # t outside [0, 1]: clamp it and recompute s for that t
    s = np.where(t < 0.0, np.clip(-c / sa, 0.0, 1.0),
                 np.where(t > 1.0, np.clip((b - c) / sa, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    # degenerate segments
    s_first_point, t_first_point = 0.0, np.clip(f / se, 0.0, 1.0)  # [p1, q1] is a point
    s_second_point = np.clip(-c / sa, 0.0, 1.0)  # [p2, q2] is a point
    s = np.where(~a_ok, s_first_point, np.where(~e_ok, s_second_point, s))
    t = np.where(~a_ok, np.where(e_ok, t_first_point, 0.0), np.where(~e_ok, 0.0, t))
    s, t = np.asarray(s, dtype=float), np.asarray(t, dtype=float)
    return p1 + s[..., None] * d1, p2 + t[..., None] * d2, s, t


def unit_normal(w: F, o: F, fallback: F | None = None) -> tuple[F, F]:
    """``(|w − o| (...,), (w − o)/|w − o| (..., 3))``; where the points coincide, the
    ``fallback`` direction (default +z): the distance is 0 there and any unit normal is a
    subgradient."""
    d = w - o
    n = np.linalg.norm(d, axis=-1)
    fb = np.broadcast_to(np.array([0.0, 0.0, 1.0]) if fallback is None else fallback, d.shape)
    ok = n > 1e-15
    u = np.where(ok[..., None], d / np.where(ok, n, 1.0)[..., None], fb)
    return n, u


def segment_halfspace(a: F, b: F, point: F, normal: F) -> tuple[F, F, F]:
    """Signed distance of segment ``[a, b]`` from the plane through ``point`` with unit
    ``normal`` (the free side is ``normal``'s): ``(d (...,), witness (..., 3), n (..., 3))``,
    ``d = min over the segment of nᵀ(x − point)`` (at an endpoint)."""
    da, db = _dot(a - point, normal), _dot(b - point, normal)
    use_a = da <= db
    w = np.where(use_a[..., None], a, b)
    return np.minimum(da, db), w, np.broadcast_to(normal, w.shape).copy()


def segment_sphere(a: F, b: F, center: F, radius: F | float) -> tuple[F, F, F]:
    """Signed distance of segment ``[a, b]`` from a sphere's surface (negative inside):
    ``(d, witness on the segment, n)`` with ``n`` from the center toward the witness."""
    w, _ = closest_point_segment(np.broadcast_to(center, a.shape), a, b)
    dist, n = unit_normal(w, np.broadcast_to(center, w.shape))
    return dist - radius, w, n


def segment_capsule(a: F, b: F, c0: F, c1: F, radius: F | float) -> tuple[F, F, F, F]:
    """Signed distance of segment ``[a, b]`` from a capsule (segment ``[c0, c1]``, radius):
    ``(d, witness on [a, b], witness on [c0, c1], n)`` with ``n`` from the capsule's axis
    toward the segment."""
    w, o, _, _ = closest_segment_segment(a, b, np.broadcast_to(c0, a.shape),
                                         np.broadcast_to(c1, a.shape))
    dist, n = unit_normal(w, o)
    return dist - radius, w, o, n


def convex_hull(vertices: F) -> tuple[F, F, F]:
    """The convex hull of ``vertices`` (k, 3) [m] (scipy's Qhull): ``(A (m, 3) unit normals,
    c (m,), triangles (T, 3, 3))`` with the hull ``{x : A x ≤ c}`` and its boundary the
    triangles."""
    from scipy.spatial import ConvexHull

    h = ConvexHull(vertices)
    eq = h.equations  # (m, 4): n·x + off ≤ 0 inside, |n| = 1
    return (np.ascontiguousarray(eq[:, :3]), -eq[:, 3],
            np.ascontiguousarray(np.asarray(vertices, dtype=float)[h.simplices]))


def closest_point_triangle(p: F, tri: F) -> F:
    """The points of triangles ``tri`` (..., 3, 3) closest to ``p`` (3,) or (..., 3):
    Ericson, Real-Time Collision Detection (2005) §5.1.5, the Voronoi regions of the vertices,
    edges and face in turn (the first that holds)."""
    a, b, c = tri[..., 0, :], tri[..., 1, :], tri[..., 2, :]
    p = np.broadcast_to(p, a.shape)
    ab, ac, ap, bp, cp = b - a, c - a, p - a, p - b, p - c
    d1, d2, d3, d4 = _dot(ab, ap), _dot(ac, ap), _dot(ab, bp), _dot(ac, bp)
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    vc, vb, va = d1 * d4 - d3 * d2, d5 * d2 - d1 * d6, d3 * d6 - d5 * d4
    with np.errstate(divide="ignore", invalid="ignore"):
        on_ab = a + (d1 / (d1 - d3))[..., None] * ab
        on_ac = a + (d2 / (d2 - d6))[..., None] * ac
        w_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        on_bc = b + w_bc[..., None] * (c - b)
        den = 1.0 / (va + vb + vc)
        face = a + ab * (vb * den)[..., None] + ac * (vc * den)[..., None]
    regions = [(d1 <= 0.0) & (d2 <= 0.0), (d3 >= 0.0) & (d4 <= d3),
               (vc <= 0.0) & (d1 >= 0.0) & (d3 <= 0.0), (d6 >= 0.0) & (d5 <= d6),
               (vb <= 0.0) & (d2 >= 0.0) & (d6 <= 0.0),
               (va <= 0.0) & ((d4 - d3) >= 0.0) & ((d5 - d6) >= 0.0)]
    out = face
    for cond, pt in reversed(list(zip(regions, (a, b, on_ab, c, on_ac, on_bc), strict=True))):
        out = np.where(cond[..., None], pt, out)
    return out


def segment_convex(a: F, b: F, A: F, c: F, triangles: F) -> tuple[float, F, F]:
    """Signed distance of segment ``[a, b]`` ((3,) each) from the polytope ``{y : A y ≤ c}``
    (unit rows of A) whose boundary is ``triangles`` (T, 3, 3) (:func:`convex_hull`):
    ``(d, witness on the segment (3,), unit normal (3,))``.

    Outside, ``d`` is the exact Euclidean distance: the closest points of the segment and the
    boundary triangles (the segment against each triangle's edges, its end points against each
    triangle; the normal from the polytope's closest point to the segment's). Where they
    overlap, ``d = min over the segment of max_i (A_i x − c_i) ≤ 0`` (minus the depth of the
    segment's deepest point below the nearest facet plane; exact for a point), with that
    facet's normal.
    """
    d = b - a
    alpha, beta = A @ d, A @ a - c  # facet i at a + s d: beta_i + s alpha_i
    cand = [0.0, 1.0]
    m = len(c)
    for i in range(m):
        for j in range(i + 1, m):
            den = alpha[i] - alpha[j]
            if abs(den) > 1e-15:
                s = (beta[j] - beta[i]) / den
                if 0.0 < s < 1.0:
                    cand.append(float(s))
    sv = np.array(cand)
    vals = (beta[None, :] + sv[:, None] * alpha[None, :]).max(axis=1)
    k = int(np.argmin(vals))
    depth = float(vals[k])
    if depth <= 0.0:  # the segment touches or enters the polytope
        s = sv[k]
        # the facet of the largest value at s; s is often where two facet planes cross, a tie:
        # the first within TIE of the largest, so that rounding does not choose
        v = beta + s * alpha
        i = int(np.argmax(v >= v.max() - TIE))
        return depth, a + s * d, A[i].copy()
    T = len(triangles)
    P = triangles
    Q = np.roll(triangles, -1, axis=1)  # the edges (v0 v1), (v1 v2), (v2 v0)
    c1, c2, _, _ = closest_segment_segment(np.broadcast_to(a, (T, 3, 3)),
                                           np.broadcast_to(b, (T, 3, 3)), P, Q)
    ya, yb = closest_point_triangle(a, triangles), closest_point_triangle(b, triangles)
    W = np.concatenate([c1, np.broadcast_to(a, (T, 1, 3)), np.broadcast_to(b, (T, 1, 3))],
                       axis=1)  # (T, 5, 3): per triangle its 3 edges, then the two end points
    Y = np.concatenate([c2, ya[:, None], yb[:, None]], axis=1)
    dd = ((W - Y) ** 2).sum(axis=-1).ravel()
    j = int(np.argmin(dd))
    w, y = W.reshape(-1, 3)[j], Y.reshape(-1, 3)[j]
    dist, n = unit_normal(w, y)
    return float(dist), w.copy(), n
