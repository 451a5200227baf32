"""Signed distances of segments from triangle meshes: closed meshes (a region) and open
surfaces (a wall with an allowed side), in the compiled core, with coal's BVH (the ``mesh``
extra) as their reference.

:class:`TriangleMesh` holds the indexed triangles, checks them (finite, bounded coordinates,
no degenerate triangle, every edge shared by at most two triangles with opposite directions;
a closed mesh: exactly two, so it bounds a volume) and orients them: a closed mesh's normals
point out of it (its signed volume > 0), an open surface's toward its allowed side (the order
of the vertices as given, counter-clockwise seen from the allowed side).

The reference distance is coal's (:meth:`TriangleMesh.distance`: ``coal.distance`` of a
zero-radius capsule, the segment, against the mesh's ``BVHModelOBBRSS``): the exact closest
points of the segment and the nearest triangle (checked against every triangle in
tests/geometry/test_mesh_distance.py). The tasks' rows and :meth:`TriangleMesh.segment_distance`
come from the compiled core's own query (:meth:`TriangleMesh.segment_rows`,
``_core.MeshTree``, which the compiled step also queries itself): the same closest points,
sign and rows, tens of times faster, and without coal.
The *sign* is the angle-weighted pseudo-normal test of Bærentzen & Aanæs (IEEE TVCG 11(3),
2005): for ``x`` off a closed, oriented, manifold mesh with closest point ``p``, ``x`` is
outside iff
``(x − p) · N ≥ 0`` where ``N`` is the pseudo-normal of the feature ``p`` lies on (the face
normal inside a triangle; the sum of the two face normals on an edge; the angle-weighted sum
of the incident face normals at a vertex). It costs O(1) after the BVH query (a generalized
winding number is O(T) per query: the tests use it as the independent reference). Which
feature ``p`` lies on is read from its barycentric coordinates (a coordinate below
:data:`FEATURE_TOL` is zero): when ``p`` is in fact inside a face but taken as on an edge or a
vertex, ``x − p`` is along that face's normal, whose dot product with the edge's or vertex's
pseudo-normal has the same sign for any mesh without a knife edge, so the tolerance never
flips the sign.

The signed distance of a segment ``s`` is ``+dist(s, surface)`` outside (the allowed side),
``−dist(s, surface)`` inside (a body wholly inside: how far its least deep point is from the
surface, a lower bound of how far it must move out), and 0 where it crosses the surface; it is
continuous (the sign changes only through 0). The direction ``g`` of the row is the unit
vector along which moving the segment's witness point increases the signed distance: from the
surface toward the witness outside, from the witness toward the surface inside, the witness
triangle's outward pseudo-normal on the surface.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._optional import require
from ..exceptions import MeshError
from .distance import closest_point_triangle, closest_segment_segment

__all__ = ["TriangleMesh", "rotation_to", "FEATURE_TOL", "MAX_COORD", "MAX_TRIANGLES"]

F = NDArray[np.float64]

#: A barycentric coordinate of the closest point below this is 0 (the point is on an edge or
#: a vertex): far above coal's rounding of the closest point (~1e-16 relative).
FEATURE_TOL = 1e-9
#: Coordinates of a mesh are within ±this [m] (an anatomy in a robot's base frame).
MAX_COORD = 1e3
#: The most triangles a mesh region may have.
MAX_TRIANGLES = 5_000_000
#: Rows of one segment whose directions are this close (cosine) at nearby witnesses are one.
SAME_DIRECTION = 0.995
#: coal's GJK tolerance for the segment–triangle closest points.
GJK_TOL = 1e-12
#: A segment's distance below this [m] touches the surface (its sign is the triangle's).
TOUCH = 1e-12


def _weld(tris: F) -> tuple[F, NDArray[np.int64]]:
    """Indexed triangles from a triangle soup (F, 3, 3): equal corners are one vertex (STL
    files repeat every vertex; the float32 values of one corner are bit-identical)."""
    flat = tris.reshape(-1, 3)
    V, inv = np.unique(flat, axis=0, return_inverse=True)
    return V, inv.reshape(-1, 3).astype(np.int64)


class TriangleMesh:
    """A checked, oriented triangle mesh with its BVH, for signed segment distances.

    Args:
        vertices: (V, 3) [m], finite, within ±:data:`MAX_COORD`.
        triangles: (T, 3) vertex indices (or, with ``vertices=None``, a triangle soup
            (T, 3, 3) [m] whose equal corners are welded).
        closed: a closed mesh (the region it bounds; normals oriented outward whatever the
            order given) or an open surface (normals as given: toward the allowed side).
        what: the name in error messages.

    Raises:
        MeshError: bad shapes, NaN/inf, coordinates out of bounds, a degenerate triangle, an
            edge shared by more than two triangles or by two with the same direction (an
            inconsistent orientation), a closed mesh with a boundary edge or no volume.

    Attributes:
        triangle_tree: the compiled core's tree over the triangles (``_core.MeshTree``),
            which :meth:`segment_rows` and the compiled step's mesh tasks query.

    The reference queries (:meth:`distance`, :meth:`rows`) need coal (``pip install
    'rcmarm[mesh]'``; else :class:`~rcmarm.exceptions.MissingDependencyError`); the compiled
    ones, and so the mesh tasks, do not.
    """

    def __init__(self, vertices: ArrayLike | None, triangles: ArrayLike, *, closed: bool,
                 what: str = "mesh"):
        self.what = what
        try:
            if vertices is None:
                soup = np.array(triangles, dtype=float)
                if soup.ndim != 3 or soup.shape[1:] != (3, 3):
                    raise MeshError(f"{what}: a triangle soup must be (T, 3, 3), got shape "
                                    f"{soup.shape}")
                self._check_coords(soup.reshape(-1, 3))
                V, T = _weld(soup)
            else:
                V = np.array(vertices, dtype=float)
                T0 = np.array(triangles)
                if T0.dtype.kind == "f" and T0.size and not np.all(T0 == np.round(T0)):
                    raise MeshError(f"{what}: triangles must be vertex indices (integers)")
                T = T0.astype(np.int64)
        except (TypeError, ValueError) as e:
            if isinstance(e, MeshError):
                raise
            raise MeshError(f"{what}: vertices and triangles must be numbers ({e})") from None
        if V.ndim != 2 or V.shape[1] != 3 or len(V) < 3:
            raise MeshError(f"{what}: vertices must be (V >= 3, 3), got shape {V.shape}")
        self._check_coords(V)
        if T.ndim != 2 or T.shape[1] != 3 or len(T) < 1:
            raise MeshError(f"{what}: triangles must be (T >= 1, 3) indices, got shape {T.shape}")
        if len(T) > MAX_TRIANGLES:
            raise MeshError(f"{what}: {len(T)} triangles, more than {MAX_TRIANGLES}")
        if T.min() < 0 or T.max() >= len(V):
            raise MeshError(f"{what}: a triangle index is outside 0..{len(V) - 1}")
        scale = float(np.ptp(V, axis=0).max())
        if not scale > 0:
            raise MeshError(f"{what}: the vertices are all one point")
        P = V[T]
        cr = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
        area2 = np.linalg.norm(cr, axis=1)
        bad = np.flatnonzero(~(area2 > 1e-12 * scale * scale))
        if bad.size:
            raise MeshError(f"{what}: triangle {int(bad[0])} is degenerate (no area; "
                            f"{bad.size} such)")
        self._check_edges(T, closed)
        if closed:
            vol = float(np.einsum("ij,ij->i", P[:, 0], np.cross(P[:, 1], P[:, 2])).sum()) / 6
            if not abs(vol) > 1e-9 * scale ** 3:
                raise MeshError(f"{what}: the closed mesh bounds no volume")
            if vol < 0:  # inward normals as given: the outward order
                T = T[:, ::-1].copy()
                P, cr = V[T], -cr
            self.volume = abs(vol)
        self.closed = closed
        V.setflags(write=False)
        T.setflags(write=False)
        self.vertices, self.triangles = V, T
        self.scale = scale
        self._pseudo_normals(P, cr / area2[:, None])
        # coal's BVH and the reference queries' tables, built at the first one (:meth:`distance`)
        self._bvh: Any = None
        # the compiled queries' tree over the triangles with their normals (:meth:`segment_rows`)
        from .. import _core

        self.triangle_tree = _core.MeshTree(P, np.concatenate(
            [self._Nf, self._Ne.reshape(-1, 9), self._Nv[T].reshape(-1, 9)], axis=1),
            closed=closed)

    def _coal_bvh(self) -> Any:
        """coal's BVH of the mesh (the reference queries' library, the ``mesh`` extra), with
        the tables :meth:`rows` reads."""
        if self._bvh is None:
            with require("mesh", "the reference mesh queries (TriangleMesh.distance, .rows)",
                         needs="coal"):
                import coal
            V, T, P = self.vertices, self.triangles, self._P
            self._centroids = P.mean(axis=1)
            self._radii = np.linalg.norm(P - self._centroids[:, None], axis=2).max(axis=1)
            self._lo, self._hi = V.min(axis=0), V.max(axis=0)
            self._segments: dict[float, Any] = {}
            bvh = coal.BVHModelOBBRSS()
            bvh.beginModel(len(T), len(V))
            bvh.addVertices(np.ascontiguousarray(V))
            bvh.addTriangles(np.ascontiguousarray(T))
            bvh.endModel()
            self._coal: Any = coal
            self._I = coal.Transform3s()
            self._req = coal.DistanceRequest()
            # GJK's default tolerance (1e-6, relative) leaves ~1e-11 m on a segment nearly
            # parallel to a face; 1e-12 gives the closest points to rounding
            self._req.gjk_tolerance = GJK_TOL
            self._res = coal.DistanceResult()
            self._tf = coal.Transform3s()
            self._distance = coal.distance
            self._bvh = bvh
        return self._bvh

    def __reduce__(self) -> tuple[Any, ...]:
        # coal's objects do not pickle: a copy is built again from the checked triangles
        return (_rebuild, (self.vertices, self.triangles, self.closed, self.what))

    def _check_coords(self, X: F) -> None:
        if not np.all(np.isfinite(X)):
            raise MeshError(f"{self.what}: the vertices hold NaN or inf")
        if np.abs(X).max(initial=0.0) > MAX_COORD:
            raise MeshError(f"{self.what}: a vertex is farther than {MAX_COORD:g} m from the "
                            "origin (a unit error? meshes are in metres)")

    def _check_edges(self, T: NDArray[np.int64], closed: bool) -> None:
        """Each undirected edge in at most two triangles (exactly two if closed), with
        opposite directions (one orientation)."""
        E = np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]])
        key = np.sort(E, axis=1)
        _, inv, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        inv = inv.ravel()
        if count.max() > 2:
            raise MeshError(f"{self.what}: an edge is shared by {int(count.max())} triangles "
                            "(not a manifold surface)")
        if closed and count.min() < 2:
            raise MeshError(f"{self.what}: the mesh is not closed ({int((count == 1).sum())} "
                            "boundary edges): a forbidden mesh must bound a volume (a "
                            "guidance_mesh takes an open surface)")
        fwd = E[:, 0] < E[:, 1]  # an edge's two uses must run in opposite directions
        s = np.zeros(len(count), dtype=np.int64)
        np.add.at(s, inv, np.where(fwd, 1, -1))
        if np.any((count == 2) & (s != 0)):
            raise MeshError(f"{self.what}: the triangles are not consistently oriented (an edge "
                            "runs the same way in both its triangles)")

    def _pseudo_normals(self, P: F, Nf: F) -> None:
        """Face normals, per face its three edges' pseudo-normals (edge k: opposite corner
        k) and the vertices' angle-weighted pseudo-normals."""
        T, V = self.triangles, self.vertices
        self._Nf = Nf
        Nv = np.zeros_like(V)
        for k in range(3):
            u = P[:, (k + 1) % 3] - P[:, k]
            w = P[:, (k + 2) % 3] - P[:, k]
            cosang = np.einsum("ij,ij->i", u, w) / (np.linalg.norm(u, axis=1)
                                                   * np.linalg.norm(w, axis=1))
            np.add.at(Nv, T[:, k], np.arccos(np.clip(cosang, -1.0, 1.0))[:, None] * Nf)
        self._Nv = Nv
        # edge k of face f: corners (k+1, k+2); its pseudo-normal: the sum of both faces'
        key = np.sort(np.stack([T[:, [1, 2]], T[:, [2, 0]], T[:, [0, 1]]], axis=1), axis=2)
        _, inv = np.unique(key.reshape(-1, 2), axis=0, return_inverse=True)
        inv = inv.ravel()
        acc = np.zeros((inv.max() + 1, 3))
        np.add.at(acc, inv, np.repeat(Nf, 3, axis=0))
        self._Ne = acc[inv].reshape(-1, 3, 3)
        self._P = P

    # ------------------------------------------------------------------ queries
    def segment_shape(self, length: float) -> Any:
        """The coal shape of a segment of ``length`` [m] along z, centred (cached)."""
        self._coal_bvh()
        s = self._segments.get(length)
        if s is None:
            s = self._segments[length] = self._coal.Capsule(0.0, float(length))
        return s

    def pseudo_normal(self, t: int, p: Sequence[float]) -> F:
        """The pseudo-normal (3,) (not unit) at ``p`` on triangle ``t``: of its face, the edge
        or the vertex ``p`` lies on (:data:`FEATURE_TOL`)."""
        # plain floats: a few 3-vectors, where numpy's per-call cost would dominate
        (ax, ay, az), (bx, by, bz), (cx, cy, cz) = self._P[t].tolist()
        v0 = (bx - ax, by - ay, bz - az)
        v1 = (cx - ax, cy - ay, cz - az)
        v2 = (p[0] - ax, p[1] - ay, p[2] - az)
        d00 = v0[0] * v0[0] + v0[1] * v0[1] + v0[2] * v0[2]
        d01 = v0[0] * v1[0] + v0[1] * v1[1] + v0[2] * v1[2]
        d11 = v1[0] * v1[0] + v1[1] * v1[1] + v1[2] * v1[2]
        d20 = v2[0] * v0[0] + v2[1] * v0[1] + v2[2] * v0[2]
        d21 = v2[0] * v1[0] + v2[1] * v1[1] + v2[2] * v1[2]
        den = d00 * d11 - d01 * d01
        lb = (d11 * d20 - d01 * d21) / den
        lc = (d00 * d21 - d01 * d20) / den
        lam = (1.0 - lb - lc, lb, lc)
        zero = [x < FEATURE_TOL for x in lam]
        nz = zero.count(True)
        if nz == 0:
            return self._Nf[t]
        if nz == 1:
            return self._Ne[t, zero.index(True)]
        k = max(range(3), key=lambda i: lam[i])
        return self._Nv[self.triangles[t, k]]

    def distance(self, shape: Any, R: F, center: F) -> tuple[float, F, F]:
        """Signed distance of the segment ``shape`` (:meth:`segment_shape`) with rotation
        ``R`` (3, 3) and centre (3,) [mesh frame]: ``(d [m], witness on the segment (3,),
        unit direction g (3,))`` (module docstring)."""
        bvh = self._coal_bvh()
        tf = self._tf
        tf.setRotation(R)
        tf.setTranslation(center)
        res = self._res
        res.clear()
        ds = self._distance(bvh, self._I, shape, tf, self._req, res)
        p, x, t = res.getNearestPoint1(), res.getNearestPoint2(), res.b1
        N = self.pseudo_normal(t, p.tolist())
        v = x - p
        if not ds > TOUCH:  # on the surface (or crossing it): the outward pseudo-normal,
            # at coal's penetration witness brought onto the segment
            h = shape.halfLength
            z = R[:, 2]
            s = min(max(float((x - center) @ z), -h), h)
            return 0.0, center + s * z, N / math.sqrt(N @ N)
        g = v / ds
        return (ds, x, g) if v @ N >= 0.0 else (-ds, x, -g)

    def rows(self, shape: Any, R: F, center: F, band: float, max_rows: int
             ) -> list[tuple[float, F, F]]:
        """The rows of one segment (:meth:`distance`'s arguments): ``[(d, w, g), ...]``, the
        nearest first. Outside the mesh, also the closest points of every other triangle
        within ``band`` [m] of the nearest distance (at most ``max_rows`` in all; one per
        direction at one place, :data:`SAME_DIRECTION`): where two parts of the surface are
        about as near (a concave corner, the two prongs of a U under a shaft), a motion that
        approaches both is bounded by both rows, not only by the nearer one's (with one row,
        the nearest part changes from step to step and the other part approaches unbounded).
        Each row is the true distance of the segment from that triangle, so every row is a
        condition the region's distance itself implies."""
        d0, w0, g0 = self.distance(shape, R, center)
        out = [(d0, w0, g0)]
        if not d0 > TOUCH or max_rows <= 1:
            return out
        h = shape.halfLength
        z = R[:, 2]
        a, b = center - h * z, center + h * z
        reach = d0 + band
        # the part of the segment within reach of the mesh's box (slab clipping)
        lo, hi = self._lo - reach, self._hi + reach
        u = b - a
        t0, t1 = 0.0, 1.0
        for k in range(3):
            if abs(u[k]) < 1e-300:
                if not lo[k] <= a[k] <= hi[k]:
                    return out
                continue
            ta, tb = (lo[k] - a[k]) / u[k], (hi[k] - a[k]) / u[k]
            t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
        if t0 > t1:
            return out
        ca, cb = a + t0 * u, a + t1 * u
        # a lower bound of every triangle's distance from the clipped segment: its centroid's
        # minus its circumradius (one vectorized pass; the exact distances for the few left)
        v = cb - ca
        vv = float(v @ v)
        C = self._centroids
        s_ = np.clip((C - ca) @ v / vv, 0.0, 1.0) if vv > 0 else np.zeros(len(C))
        D = C - ca - s_[:, None] * v
        lb = np.sqrt(np.einsum("ij,ij->i", D, D)) - self._radii
        cand = np.flatnonzero(lb <= reach)
        if cand.size <= 1:
            return out
        P = self._P[cand]
        Q = np.roll(P, -1, axis=1)
        c1, c2, _, _ = closest_segment_segment(np.broadcast_to(a, P.shape),
                                               np.broadcast_to(b, P.shape), P, Q)
        ya, yb = closest_point_triangle(a, P), closest_point_triangle(b, P)
        W = np.concatenate([c1, np.broadcast_to(a, (len(P), 1, 3)),
                            np.broadcast_to(b, (len(P), 1, 3))], axis=1)
        Y = np.concatenate([c2, ya[:, None], yb[:, None]], axis=1)
        dd = ((W - Y) ** 2).sum(axis=-1)
        j = dd.argmin(axis=1)
        r = np.arange(len(P))
        dist = np.sqrt(dd[r, j])
        Wk, Yk = W[r, j], Y[r, j]
        near = np.flatnonzero((dist <= reach) & (dist > TOUCH))
        near = near[np.argsort(dist[near], kind="stable")]
        G = (Wk[near] - Yk[near]) / dist[near, None]
        Wn = Wk[near]
        w, g = w0, g0
        while True:  # greedy, nearest first: drop the rows like the last kept one
            keep = ~((G @ g > SAME_DIRECTION) & (np.linalg.norm(Wn - w, axis=1) <= band))
            near, G, Wn = near[keep], G[keep], Wn[keep]
            if not near.size or len(out) >= max_rows:
                return out
            w, g = Wn[0].copy(), G[0].copy()
            out.append((float(dist[near[0]]), w, g))

    def segment_rows(self, a: F, b: F, cutoff: float, band: float, max_rows: int,
                     far: float = math.inf) -> F:
        """The rows of segment [``a``, ``b``] (3,) [mesh frame] in the compiled core: (m, 7),
        each (d [m], witness w (3,), direction g (3,)). The first is :meth:`distance`'s (the
        signed nearest); when it is outside and below ``cutoff`` [m], those of :meth:`rows`
        within ``band`` follow (at most ``max_rows`` in all). A closed mesh whose bounding box
        or sphere is farther than ``far`` [m] from the segment gives one row, that bound
        (outside: a lower bound of the distance, for a row that only matters nearer). The
        same closest points, sign and choice of rows as those two (coal's; checked against
        them and against every triangle in tests/geometry/test_mesh_rows_compiled.py), with
        a tree of bounding spheres, boxes and slabs over the triangles (``_core.MeshTree``,
        which the compiled step's mesh tasks query themselves): microseconds where the coal
        and numpy path takes milliseconds near a 10k-triangle mesh."""
        return self.triangle_tree.rows(a, b, cutoff, band, max_rows, -1, far)

    def segment_distance(self, a: ArrayLike, b: ArrayLike) -> tuple[float, F, F]:
        """Signed distance of the segment ``[a, b]`` ((3,) each, mesh frame) [m]:
        ``(d, witness (3,), g (3,))`` (the compiled query; :meth:`distance` is coal's)."""
        r = self.triangle_tree.rows(a, b, 0.0, 0.0, 1)[0]
        return float(r[0]), r[1:4], r[4:7]

    def signed_point(self, x: ArrayLike) -> float:
        """Signed distance of a point (3,) [m] (> 0 outside / on the allowed side)."""
        return self.segment_distance(x, x)[0]


def _rebuild(V: F, T: NDArray[np.int64], closed: bool, what: str) -> TriangleMesh:
    return TriangleMesh(V, T, closed=closed, what=what)


def rotation_to(u: F | None) -> F:
    """A rotation (3, 3) whose z axis is the unit vector ``u`` (identity for None)."""
    if u is None:
        return np.eye(3)
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, u)
    s2 = float(v @ v)
    if s2 < 1e-24:
        return np.eye(3) if u[2] > 0 else np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + vx + vx @ vx * ((1.0 - float(u[2])) / s2)

