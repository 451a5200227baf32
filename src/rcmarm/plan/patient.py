"""The patient: a closed body-surface mesh in the patient frame, candidate ports on it and the
targets inside it (docs/planning.md, "The patient").

A :class:`Body` is a triangle mesh (STL/OBJ/PLY read by trimesh, e.g. segmented from CT) in
the *patient frame* [m], with ``frame`` = world_T_patient (4×4) placing it in the world of a
scene. It must be closed (watertight, consistently wound) and wound outward (positive
volume): an open or inverted mesh is refused with a :class:`~rcmarm.PlanError` that says which.

Exact geometry (few points: ports, targets) uses every triangle: the distance to the surface
is the closest point over all faces (:func:`rcmarm.geometry.distance.closest_point_triangle`)
and inside/outside is the generalized winding number (the solid angles of the faces, /4π:
1 inside a closed outward mesh, 0 outside; Jacobson et al. 2013), robust to the seams of a
mesh. Many points (the arms' capsules at every step of every motion) use
:meth:`Body.clearance`: the signed distance to a dense even sample of the surface with its
outward normals (a k-d tree), accurate to about the sample spacing ``resolution``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import PlanError
from ..geometry.distance import closest_point_triangle
from ..study.ports import Box, Ellipsoid, region_points

__all__ = ["Body", "Ports", "load_body", "body_from_mesh", "sample_ports", "check_ports",
           "targets_in", "PORT_TOLERANCE", "MAX_TILT"]

F = NDArray[np.float64]

#: The largest distance of a given port from the body surface [m].
PORT_TOLERANCE = 1e-3
#: The largest angle between a given port's inward normal and the surface's [rad] (a larger
#: one is a port normal that does not belong to that point of the surface).
MAX_TILT = math.radians(30.0)
#: The largest body mesh read [faces] (exact queries are points x faces).
MAX_FACES = 200_000


def _pose(frame: ArrayLike | None, what: str = "frame") -> F:
    if frame is None:
        return np.eye(4)
    T = np.asarray(frame, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)) or not np.allclose(T[3], [0, 0, 0, 1]) \
            or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6) \
            or np.linalg.det(T[:3, :3]) < 0:
        raise PlanError(f"{what} must be a 4x4 rigid transform (a rotation and a translation)")
    return T


@dataclass
class Body:
    """A closed outward body-surface mesh: ``vertices`` (V, 3) [m] and ``faces`` (F, 3) in the
    patient frame; ``frame`` (4, 4) world_T_patient; ``source`` where it came from;
    ``resolution`` [m] the spacing of the surface sample :meth:`clearance` uses."""

    vertices: F
    faces: NDArray[np.int64]
    frame: F = field(default_factory=lambda: np.eye(4))
    source: str = ""
    resolution: float = 0.005
    _cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def triangles(self) -> F:
        """(F, 3, 3) [m], patient frame."""
        return self.vertices[self.faces]

    @property
    def face_normals(self) -> F:
        """Outward unit normals (F, 3)."""
        t = self.triangles
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    @property
    def volume(self) -> float:
        """[m³] (> 0: wound outward)."""
        t = self.triangles
        return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)

    def closest(self, points: ArrayLike) -> tuple[F, F, NDArray[np.int64]]:
        """For points (M, 3): the closest surface points (M, 3), distances (M,) [m] and the
        faces (M,) they lie on (every face tried)."""
        P = np.asarray(points, dtype=float).reshape(-1, 3)
        tri = self.triangles
        out_p, out_d, out_f = np.empty((len(P), 3)), np.empty(len(P)), np.empty(len(P), int)
        step = max(1, 2_000_000 // max(1, len(tri)))
        for a in range(0, len(P), step):
            q = P[a:a + step, None, :]
            c = closest_point_triangle(q, np.broadcast_to(tri[None], (len(q), *tri.shape)))
            d = np.linalg.norm(c - P[a:a + step, None, :], axis=2)
            k = np.argmin(d, axis=1)
            r = np.arange(len(k))
            out_p[a:a + step], out_d[a:a + step], out_f[a:a + step] = c[r, k], d[r, k], k
        return out_p, out_d, out_f

    def winding(self, points: ArrayLike) -> F:
        """The generalized winding number of points (M, 3): ~1 inside, ~0 outside."""
        P = np.asarray(points, dtype=float).reshape(-1, 3)
        tri = self.triangles
        out = np.empty(len(P))
        step = max(1, 2_000_000 // max(1, len(tri)))
        for s in range(0, len(P), step):
            a = tri[None, :, 0] - P[s:s + step, None]
            b = tri[None, :, 1] - P[s:s + step, None]
            c = tri[None, :, 2] - P[s:s + step, None]
            la, lb, lc = (np.linalg.norm(v, axis=2) for v in (a, b, c))
            det = np.einsum("...i,...i->...", a, np.cross(b, c))
            den = (la * lb * lc + np.einsum("...i,...i->...", a, b) * lc
                   + np.einsum("...i,...i->...", b, c) * la
                   + np.einsum("...i,...i->...", c, a) * lb)
            out[s:s + step] = np.arctan2(det, den).sum(axis=1) / (2.0 * math.pi)
        return out

    def inside(self, points: ArrayLike) -> NDArray[np.bool_]:
        """Points (M, 3) strictly inside the body (winding number > 1/2)."""
        return self.winding(points) > 0.5

    def _sample(self) -> tuple[Any, F, F]:
        hit = self._cache.get("sample")
        if hit is None:
            from scipy.spatial import cKDTree

            pts, nrm = _even_surface(self, self.resolution)
            hit = (cKDTree(pts), pts, nrm)
            self._cache["sample"] = hit
        return hit

    def clearance(self, points: ArrayLike) -> F:
        """The signed distance of points (..., 3) from the surface [m]: > 0 outside, < 0
        inside; from the nearest point of an even surface sample of spacing
        :attr:`resolution` and its outward normal (accurate to about that spacing)."""
        P = np.asarray(points, dtype=float)
        tree, pts, nrm = self._sample()
        flat = P.reshape(-1, 3)
        d, k = tree.query(flat)
        dot = np.einsum("ij,ij->i", flat - pts[k], nrm[k])
        s = np.where(dot < 0, -1.0, 1.0)
        # near an edge the nearest sample's normal may be the other face's: the exact
        # winding number decides where the normal does not clearly
        amb = np.flatnonzero(np.abs(dot) < 0.5 * d)
        if len(amb):
            s[amb] = np.where(self.inside(flat[amb]), -1.0, 1.0)
        return (s * d).reshape(P.shape[:-1])

    def to_world(self, points: ArrayLike) -> F:
        P = np.asarray(points, dtype=float)
        return P @ self.frame[:3, :3].T + self.frame[:3, 3]

    def save(self, path: str | os.PathLike) -> Path:
        """Write the mesh (STL, OBJ or PLY by the suffix; trimesh)."""
        tm = _trimesh()
        m = tm.Trimesh(self.vertices, self.faces, process=False)
        m.export(str(path))
        return Path(path)


def _trimesh() -> Any:
    from .._optional import require

    with require("viz", "reading a body mesh", needs="trimesh"):
        import trimesh
    return trimesh


def _even_surface(body: Body, spacing: float) -> tuple[F, F]:
    """Points on every face, about ``spacing`` apart (each triangle subdivided by barycentric
    grids of step fitted to its longest edge), with the face's outward normal: deterministic."""
    tri = body.triangles
    nrm = body.face_normals
    pts, nn = [], []
    edge = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
    for k in np.unique(np.maximum(1, np.ceil(edge / spacing)).astype(int)):
        sel = np.flatnonzero(np.maximum(1, np.ceil(edge / spacing)).astype(int) == k)
        i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
        keep = i + j <= k
        u, v = (i[keep] / k), (j[keep] / k)
        t = tri[sel]
        p = (t[:, None, 0] + u[None, :, None] * (t[:, None, 1] - t[:, None, 0])
             + v[None, :, None] * (t[:, None, 2] - t[:, None, 0]))
        pts.append(p.reshape(-1, 3))
        nn.append(np.repeat(nrm[sel], len(u), axis=0))
    return np.concatenate(pts), np.concatenate(nn)


def body_from_mesh(vertices: ArrayLike, faces: ArrayLike, frame: ArrayLike | None = None, *,
                   source: str = "", resolution: float = 0.005) -> Body:
    """A :class:`Body` from vertices (V, 3) [m] and faces (F, 3), patient frame, checked:
    closed (every edge shared by exactly two faces), consistently wound, wound outward
    (volume > 0); PlanError naming the problem otherwise."""
    V = np.asarray(vertices, dtype=float)
    Fc = np.asarray(faces)
    what = f"body mesh {source}" if source else "body mesh"
    if V.ndim != 2 or V.shape[1] != 3 or not np.all(np.isfinite(V)):
        raise PlanError(f"{what}: vertices must be a finite (V, 3) array [m]")
    if Fc.ndim != 2 or Fc.shape[1] != 3 or len(Fc) < 4 or not np.issubdtype(Fc.dtype, np.integer) \
            or Fc.min() < 0 or Fc.max() >= len(V):
        raise PlanError(f"{what}: faces must be an (F >= 4, 3) array of vertex indices")
    if len(Fc) > MAX_FACES:
        raise PlanError(f"{what}: {len(Fc)} faces, above {MAX_FACES} (decimate it)")
    if not (isinstance(resolution, (int, float)) and 0 < resolution < math.inf):
        raise PlanError(f"resolution must be a length > 0 [m], got {resolution!r}")
    Fc = Fc.astype(np.int64)
    # every directed edge once and its reverse once: closed and consistently wound
    e = np.concatenate([Fc[:, [0, 1]], Fc[:, [1, 2]], Fc[:, [2, 0]]])
    key = e[:, 0] * len(V) + e[:, 1]
    rev = e[:, 1] * len(V) + e[:, 0]
    und = np.minimum(key, rev)
    _, counts = np.unique(und, return_counts=True)
    if np.any(counts != 2):
        raise PlanError(f"{what} is open: {int(np.sum(counts == 1))} boundary edge(s) "
                        f"({int(np.sum(counts > 2))} shared by more than two faces); a body "
                        "surface must be closed (watertight)")
    if len(np.unique(key)) != len(key) or not np.all(np.isin(rev, key)):
        raise PlanError(f"{what}: its faces are not consistently wound (some normals point in, "
                        "some out); fix the mesh's winding")
    body = Body(V, Fc, _pose(frame), source, float(resolution))
    area = np.linalg.norm(np.cross(V[Fc[:, 1]] - V[Fc[:, 0]], V[Fc[:, 2]] - V[Fc[:, 0]]), axis=1)
    if np.any(area <= 1e-18):
        raise PlanError(f"{what}: {int(np.sum(area <= 1e-18))} degenerate face(s) of zero area")
    if body.volume <= 0:
        raise PlanError(f"{what} is inverted: its faces are wound inward (volume "
                        f"{body.volume:.3g} m^3 < 0); flip the faces' winding")
    return body


def load_body(path: str | os.PathLike, frame: ArrayLike | None = None, *, scale: float = 1.0,
              resolution: float = 0.005) -> Body:
    """A body-surface mesh from a file (STL, OBJ, PLY: trimesh), its vertices times ``scale``
    (e.g. 0.001 for a mesh in mm) in the patient frame; ``frame`` world_T_patient."""
    p = Path(path)
    if not p.is_file():
        raise PlanError(f"no body mesh file {p}")
    if p.suffix.lower() not in (".stl", ".obj", ".ply", ".off"):
        raise PlanError(f"{p}: a body mesh is STL, OBJ, PLY or OFF, not {p.suffix!r}")
    if p.stat().st_size > (512 << 20):
        raise PlanError(f"{p}: {p.stat().st_size} bytes, above 512 MiB")
    if not (isinstance(scale, (int, float)) and 0 < scale < math.inf):
        raise PlanError(f"scale must be > 0, got {scale!r}")
    tm = _trimesh()
    try:
        m = tm.load(str(p), force="mesh", process=True)
    except Exception as e:  # noqa: BLE001 - trimesh's readers fail in many ways
        raise PlanError(f"{p}: not a readable mesh ({type(e).__name__}: "
                        f"{' '.join(str(e).split())[:120]})") from None
    if not hasattr(m, "faces") or len(m.faces) == 0:
        raise PlanError(f"{p}: no triangles")
    return body_from_mesh(np.asarray(m.vertices) * float(scale), np.asarray(m.faces), frame,
                          source=str(p), resolution=resolution)


@dataclass(frozen=True)
class Ports:
    """Candidate ports: ``points`` (K, 3) on the surface [m] and ``inward`` (K, 3) unit inward
    surface normals, patient frame."""

    points: F
    inward: F

    def __len__(self) -> int:
        return len(self.points)


def _box_mask(P: F, region: Box | None) -> NDArray[np.bool_]:
    if region is None:
        return np.ones(len(P), bool)
    lo, hi = np.asarray(region.lo, float), np.asarray(region.hi, float)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi >= lo)):
        raise PlanError("a port region needs finite lo <= hi")
    return np.all((P >= lo - 1e-12) & (P <= hi + 1e-12), axis=1)


def sample_ports(body: Body, spacing: float, region: Box | None = None, *,
                 up: ArrayLike | None = None, max_tilt: float = math.radians(60.0),
                 limit: int = 100_000) -> Ports:
    """Candidate ports on the body surface, about ``spacing`` [m] apart (no two closer): an
    even sample of the surface (:func:`_even_surface` at spacing/4), kept within ``region``
    (a :class:`~rcmarm.study.ports.Box` of the patient frame) and, with ``up`` (3,), where
    the outward normal is within ``max_tilt`` [rad] of it (the side the arms come from); then
    thinned greedily in a fixed order (by x, y, z) so that no two are closer than ``spacing``.
    Each port has the face's inward normal. Deterministic."""
    if not (isinstance(spacing, (int, float)) and 0 < spacing < math.inf):
        raise PlanError(f"port spacing must be a length > 0 [m], got {spacing!r}")
    from scipy.spatial import cKDTree

    P, N = _even_surface(body, spacing / 4.0)
    keep = _box_mask(P, region)
    if up is not None:
        u = np.asarray(up, dtype=float)
        if u.shape != (3,) or not np.all(np.isfinite(u)) or np.linalg.norm(u) < 1e-12:
            raise PlanError("up must be a finite non-zero 3-vector")
        keep &= N @ (u / np.linalg.norm(u)) >= math.cos(max_tilt) - 1e-12
    P, N = P[keep], N[keep]
    if not len(P):
        raise PlanError("no surface point in the port region (check the region and up)")
    P = np.round(P, 12)  # duplicates of shared edges compare equal
    order = np.lexsort((P[:, 2], P[:, 1], P[:, 0]))
    P, N = P[order], N[order]
    tree = cKDTree(P)
    taken = np.zeros(len(P), bool)
    blocked = np.zeros(len(P), bool)
    for i in range(len(P)):
        if blocked[i]:
            continue
        taken[i] = True
        blocked[tree.query_ball_point(P[i], spacing * (1 - 1e-9))] = True
        if taken.sum() >= limit:
            break
    return Ports(P[taken], -N[taken])


def check_ports(body: Body, points: ArrayLike, inward: ArrayLike, *,
                tol: float = PORT_TOLERANCE, max_tilt: float = MAX_TILT) -> Ports:
    """Given ports checked against the body: each within ``tol`` [m] of the surface, its
    normal (3,), unit or not, pointing *into* the body and within ``max_tilt`` [rad] of the
    surface's inward normal there. PlanError names the first port that is not (off the
    surface by how much; a flipped normal; a tilted one)."""
    P = np.asarray(points, dtype=float)
    N = np.asarray(inward, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 1 or not np.all(np.isfinite(P)):
        raise PlanError("ports must be a finite (K, 3) array [m]")
    if N.shape != P.shape or not np.all(np.isfinite(N)) or \
            np.any(np.linalg.norm(N, axis=1) < 1e-12):
        raise PlanError("port normals must be a finite (K, 3) array of non-zero vectors")
    N = N / np.linalg.norm(N, axis=1, keepdims=True)
    _, d, f = body.closest(P)
    off = np.flatnonzero(d > tol)
    if len(off):
        k = int(off[0])
        raise PlanError(f"port {k} at {np.round(P[k], 4).tolist()} is {d[k] * 1000:.1f} mm off "
                        f"the body surface (tolerance {tol * 1000:g} mm); {len(off)} port(s) off")
    # on an edge or a corner several faces are closest: the normal may be any one of theirs
    c = np.einsum("ij,ij->i", N, -body.face_normals[f])
    tri, fn = body.triangles, body.face_normals
    for k in range(len(P)):
        q = np.broadcast_to(P[k], (len(tri), 3))
        dk = np.linalg.norm(closest_point_triangle(q, tri) - P[k], axis=1)
        near = dk <= d[k] + 1e-9
        c[k] = float(np.max(-fn[near] @ N[k]))
    flipped = np.flatnonzero(c < 0)
    if len(flipped):
        k = int(flipped[0])
        raise PlanError(f"port {k}: its normal points out of the body (flipped: "
                        f"{math.degrees(math.acos(max(-1.0, c[k]))):.0f} deg from the inward "
                        f"surface normal); give the inward normal")
    tilted = np.flatnonzero(c < math.cos(max_tilt))
    if len(tilted):
        k = int(tilted[0])
        raise PlanError(f"port {k}: its normal is {math.degrees(math.acos(c[k])):.0f} deg from "
                        f"the surface's inward normal (at most {math.degrees(max_tilt):.0f})")
    return Ports(P, N)


def targets_in(body: Body, targets: Box | Ellipsoid | Body | ArrayLike, n: int = 50,
               seed: int = 0) -> F:
    """Target points (M, 3) [m], patient frame, every one inside the body: points, ``n`` of a
    :class:`~rcmarm.study.ports.Box` / :class:`~rcmarm.study.ports.Ellipsoid` region
    (:func:`rcmarm.study.ports.region_points`), or a target mesh (a :class:`Body`: an organ;
    its vertices and ``n`` points of its volume). PlanError names a point outside the body."""
    from ..exceptions import StudyError

    if isinstance(targets, Body):
        lo, hi = targets.vertices.min(axis=0), targets.vertices.max(axis=0)
        cand = region_points(Box(tuple(lo), tuple(hi)), max(4 * n, 64), seed)
        inner = cand[targets.inside(cand)][:n]
        T = np.concatenate([targets.vertices, inner])
    else:
        try:
            T = region_points(targets, n, seed)
        except StudyError as e:
            raise PlanError(str(e)) from None
    out = np.flatnonzero(~body.inside(T))
    if len(out):
        k = int(out[0])
        raise PlanError(f"target {k} at {np.round(T[k], 4).tolist()} is outside the body "
                        f"({len(out)} of {len(T)} target point(s) outside)")
    return T
