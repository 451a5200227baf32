"""Bounding capsules of point sets: the capsule fit of a link's geometry (issue #12).

A capsule ``(a, b, r)`` is the set of points within ``r`` of the segment ``[a, b]``; it is
convex, so it holds a mesh (a solid, its convex hull) exactly when it holds every vertex.

:func:`fit_capsule_about` fits a capsule about a given axis direction ``u``: the smallest radius
first, then the shortest segment.

- Radius: every point's distance from the capsule's line is at most ``r``, so ``r`` is at least
  the radius of the smallest circle holding the points projected on the plane normal to ``u``;
  the fit takes that circle (Welzl's algorithm on the 2-D convex hull of the projections). Its
  centre gives the line ``c + s u``.
- Segment: a point at axial coordinate ``t_i`` and distance ``ρ_i ≤ r`` from the line is within
  ``r`` of the segment ``s ∈ [lo, hi]`` exactly when ``t_i − h_i ≤ hi`` and ``lo ≤ t_i + h_i``,
  ``h_i = √(r² − ρ_i²)``. The shortest segment is ``hi = max(t_i − h_i)``,
  ``lo = min(t_i + h_i)``; when ``lo > hi`` a single point (a sphere) suffices: the middle of
  ``[hi, lo]``.

:func:`fit_capsule` tries the three principal axes of the points (PCA of the convex-hull
vertices) and the three coordinate axes, keeps the capsule of least volume, and refines its
axis locally (Nelder–Mead on the volume over the axis direction; every trial is a bounding
capsule, so the refinement can only shrink it). The radius is finally set to the largest
distance of a point from the segment, so every point is inside to rounding.

Pure numpy/scipy: not a hot path (fitted once per robot and cached,
:func:`rcmarm.geometry.link_capsules`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize
from scipy.spatial import ConvexHull, QhullError

from ..exceptions import ConfigurationError

__all__ = ["fit_capsule", "fit_capsule_about", "capsule_volume", "segment_distances",
           "hull_points"]

F = NDArray[np.float64]


def capsule_volume(a: ArrayLike, b: ArrayLike, radius: float) -> float:
    """Volume [m³] of the capsule of segment ``[a, b]`` ((3,) each) and ``radius``: the
    cylinder ``π r² L`` and the two half-spheres ``4/3 π r³``."""
    L = float(np.linalg.norm(np.subtract(b, a)))
    return math.pi * radius ** 2 * L + 4.0 / 3.0 * math.pi * radius ** 3


def segment_distances(points: ArrayLike, a: ArrayLike, b: ArrayLike) -> F:
    """Distances [m] of ``points`` (N, 3) from the segment ``[a, b]`` ((3,) each): (N,)."""
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    d = b - a
    dd = float(d @ d)
    s = np.zeros(len(P)) if dd == 0.0 else np.clip((P - a) @ d / dd, 0.0, 1.0)
    return np.linalg.norm(P - (a + s[:, None] * d), axis=1)


def _points(vertices: ArrayLike) -> F:
    """The vertices as an (N, 3) float array, checked: (N, 3) points or (F, 3, 3) triangles."""
    try:
        P = np.asarray(vertices, dtype=float)
    except (TypeError, ValueError):
        raise ConfigurationError("capsule fit: vertices must be an array of numbers") from None
    if P.ndim < 1 or P.shape[-1] != 3 or P.size == 0:
        raise ConfigurationError(f"capsule fit: vertices must be (N, 3) points (or (F, 3, 3) "
                                 f"triangles), N >= 1; got shape {P.shape}")
    P = P.reshape(-1, 3)
    if not np.all(np.isfinite(P)):
        raise ConfigurationError("capsule fit: vertices hold NaN or inf")
    return P


def hull_points(vertices: ArrayLike) -> F:
    """The vertices of the convex hull of ``vertices`` (N, 3) (all the distinct points when
    they are flat, on a line or one point: Qhull needs a volume). A convex body holds the
    points exactly when it holds these."""
    P = np.unique(_points(vertices), axis=0)
    if len(P) < 5:
        return P
    try:
        return P[ConvexHull(P).vertices]
    except (QhullError, ValueError):  # flat, collinear: no 3-D hull
        return P


def _circle2(p: F, q: F) -> tuple[F, float]:
    c = 0.5 * (p + q)
    return c, float(np.linalg.norm(p - c))


def _circle3(p: F, q: F, s: F) -> tuple[F, float]:
    """The circle through three points; the widest of the three two-point circles when they are
    (nearly) collinear."""
    b, c = q - p, s - p
    d = 2.0 * (b[0] * c[1] - b[1] * c[0])
    scale = max(float(b @ b), float(c @ c))
    if abs(d) <= 1e-14 * scale:
        return max((_circle2(p, q), _circle2(p, s), _circle2(q, s)), key=lambda cr: cr[1])
    bb, cc = float(b @ b), float(c @ c)
    u = np.array([(c[1] * bb - b[1] * cc) / d, (b[0] * cc - c[0] * bb) / d])
    return p + u, float(np.linalg.norm(u))


def _enclosing_circle(W: F) -> tuple[F, float]:
    """The smallest circle holding the 2-D points ``W`` (N, 2): centre (2,), radius. Welzl's
    algorithm (iterative, points in a fixed pseudo-random order), on the points' convex hull."""
    W = np.unique(W, axis=0)
    if len(W) > 3:
        try:
            W = W[ConvexHull(W).vertices]
        except (QhullError, ValueError):  # collinear: the two extremes hold the circle
            u = W[-1] - W[0]
            t = W @ u
            W = W[[int(np.argmin(t)), int(np.argmax(t))]]
    W = W[np.random.default_rng(0).permutation(len(W))]
    scale = float(np.max(np.abs(W))) if len(W) else 0.0
    tol = 1e-12 * max(scale, 1e-300)
    c, r = W[0].copy(), 0.0
    for i in range(1, len(W)):
        if np.linalg.norm(W[i] - c) <= r + tol:
            continue
        c, r = W[i].copy(), 0.0
        for j in range(i):
            if np.linalg.norm(W[j] - c) <= r + tol:
                continue
            c, r = _circle2(W[i], W[j])
            for k in range(j):
                if np.linalg.norm(W[k] - c) > r + tol:
                    c, r = _circle3(W[i], W[j], W[k])
    return c, float(np.max(np.linalg.norm(W - c, axis=1)))


def _basis(u: F) -> tuple[F, F]:
    """Two unit vectors completing the unit ``u`` to a right-handed orthonormal basis."""
    h = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(u, h)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(u, e1)


def _about(P: F, u: F) -> tuple[F, F, float]:
    """The fit about the unit axis ``u`` of the points ``P`` (N, 3), radius not yet
    re-measured."""
    e1, e2 = _basis(u)
    t = P @ u
    W = np.column_stack([P @ e1, P @ e2])
    c2, r = _enclosing_circle(W)
    rho = np.linalg.norm(W - c2, axis=1)
    h = np.sqrt(np.maximum(r * r - rho * rho, 0.0))
    hi, lo = float(np.max(t - h)), float(np.min(t + h))
    if lo > hi:  # one point holds them all: a sphere
        lo = hi = 0.5 * (lo + hi)
    c = c2[0] * e1 + c2[1] * e2
    return c + lo * u, c + hi * u, r


def _unit(axis: ArrayLike) -> F:
    u = np.asarray(axis, dtype=float).reshape(-1)
    n = float(np.linalg.norm(u)) if u.shape == (3,) and np.all(np.isfinite(u)) else 0.0
    if n == 0.0:
        raise ConfigurationError(f"capsule fit: the axis must be 3 finite numbers, not all "
                                 f"zero; got {axis!r}")
    return u / n


def _finish(P: F, a: F, b: F, r: float) -> tuple[F, F, float]:
    """The segment, and the radius re-measured: the largest distance of a point from it."""
    return a, b, max(r, float(np.max(segment_distances(P, a, b))))


def fit_capsule_about(vertices: ArrayLike, axis: ArrayLike) -> tuple[F, F, float]:
    """The bounding capsule of ``vertices`` ((N, 3) points or (F, 3, 3) triangles [m]) whose
    segment is parallel to ``axis`` (3,): the smallest radius about that direction, then the
    shortest segment (see the module's docstring). Returns ``(a (3,), b (3,), radius)`` in the
    vertices' coordinates; ``b − a`` points along ``axis`` (or ``a == b``).

    Raises:
        ConfigurationError: no vertices, a wrong shape, NaN/inf, a zero axis.
    """
    P = hull_points(vertices)
    return _finish(P, *_about(P, _unit(axis)))


def _candidates(P: F) -> list[F]:
    """Principal axes of the points (descending variance), then x, y, z."""
    X = P - P.mean(axis=0)
    _, vecs = np.linalg.eigh(X.T @ X)
    return [vecs[:, 2], vecs[:, 1], vecs[:, 0], *np.eye(3)]


def fit_capsule(vertices: ArrayLike, refine: bool = True) -> tuple[F, F, float]:
    """A bounding capsule of ``vertices`` ((N, 3) points or (F, 3, 3) triangles, in some frame
    [m]): every vertex is within ``radius`` of the segment ``[a, b]``.

    The axis is the best (least capsule volume) of the points' three principal axes and the
    frame's x, y, z, then, with ``refine``, a local minimum of the volume near it; about that
    axis, the smallest radius and then the shortest segment (:func:`fit_capsule_about`).
    Degenerate sets: one point (or all equal) gives ``a == b`` and radius 0; points on a line,
    the segment between the extremes with radius 0; points on a sphere, its centre
    (``a == b``) and radius.

    Returns ``(a (3,), b (3,), radius)`` in the vertices' coordinates [m].

    Raises:
        ConfigurationError: no vertices, a wrong shape, NaN/inf.
    """
    P = hull_points(vertices)
    if len(P) == 1:
        return P[0].copy(), P[0].copy(), 0.0
    fits = [(capsule_volume(*f), u, f) for u in _candidates(P) for f in [_about(P, u)]]
    vol, u0, best = min(fits, key=lambda x: x[0])
    if refine and vol > 0.0:
        e1, e2 = _basis(u0)

        def axis(x: F) -> F:
            v = u0 + x[0] * e1 + x[1] * e2
            return v / np.linalg.norm(v)

        def volume(x: F) -> float:
            return capsule_volume(*_about(P, axis(x)))

        res = minimize(volume, np.zeros(2), method="Nelder-Mead",
                       options={"initial_simplex": [[0.0, 0.0], [0.05, 0.0], [0.0, 0.05]],
                                "xatol": 1e-4, "fatol": 1e-9 * vol, "maxfev": 150})
        if res.fun < vol:
            best = _about(P, axis(res.x))
    return _finish(P, *best)
