"""``forbidden_mesh``: the body stays outside a closed triangle mesh (a vessel, an organ from a
segmentation; velocity damper), with exact distances from coal's BVH."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...exceptions import ControlError, MeshError
from ...geometry.capsules import Capsule
from ...geometry.mesh_distance import TriangleMesh
from ...geometry.meshes import load_mesh
from .fixture import (
    DEFAULT_D_SAFE,
    DEFAULT_DAMPER_GAIN,
    DEFAULT_INFLUENCE,
    CapsuleBodyTask,
    F,
    compiled_capsules,
    point_jacobian,
)
from .task import _length

if TYPE_CHECKING:
    from ...robot import Robot
    from .context import TaskContext

__all__ = ["ForbiddenMesh", "MeshBodyTask", "MeshBody"]

#: Rows of the other parts of the mesh within this of the nearest distance [m] (1 mm: 20
#: control periods at 5 cm/s, so no part comes from beyond it to below d_safe unbounded).
DEFAULT_BAND = 0.001
#: Those rows are added when the nearest is within this of d_safe [m]: a damper row limits a
#: motion only where k (d − d_safe) is below its speed (1 cm at k = 10/s: 10 cm/s).
DEFAULT_NEAR = 0.01
#: The most rows per body capsule (the nearest and up to 3 other parts).
DEFAULT_MAX_ROWS = 4
MAX_ROWS_LIMIT = 32
#: One body capsule of a mesh task: the capsule and its segment's end points a, b (3,) [m, its
#: frame] as arrays.
MeshBody = tuple[Capsule, F, F]


class MeshBodyTask(CapsuleBodyTask):
    """A capsule-body task on a triangle mesh (:class:`~rcmarm.geometry.mesh_distance.
    TriangleMesh`): one row per body capsule, its signed distance from the mesh minus its
    radius, the witness point's velocity along the direction that increases it.

    The rows come from the compiled core's segment queries (:meth:`TriangleMesh.segment_rows
    <rcmarm.geometry.mesh_distance.TriangleMesh.segment_rows>`, ``_core.MeshTree``) for both
    backends: the numpy step calls them from :meth:`mesh_rows`, the compiled step itself for
    each body capsule (``set_mesh``), so both make the same decisions.

    Args:
        vertices: (V, 3) [m], base frame; with ``triangles`` (T, 3) vertex indices. Or
            ``mesh``: a mesh file (STL, or what :func:`rcmarm.geometry.meshes.load_mesh`
            reads), its coordinates in metres in the base frame.
        body, gain, d_safe, influence, name: see :class:`CapsuleBodyTask`.
        band, near, max_rows: a capsule within ``near`` [m] of d_safe also gets the rows of
            the other parts of the mesh within ``band`` [m] of its nearest distance, at most
            ``max_rows`` rows in all (:meth:`mesh_rows`).
    """

    closed: ClassVar[bool] = True

    def __init__(self, vertices: ArrayLike | None = None, triangles: ArrayLike | None = None,
                 mesh: str | os.PathLike | None = None, body: Sequence[str] | str | None = None,
                 gain: float = DEFAULT_DAMPER_GAIN, d_safe: float = DEFAULT_D_SAFE,
                 influence: float = DEFAULT_INFLUENCE, band: float = DEFAULT_BAND,
                 near: float = DEFAULT_NEAR, max_rows: int = DEFAULT_MAX_ROWS,
                 name: str | None = None):
        super().__init__(body, gain, d_safe, influence, name)
        what = self.type_name
        self.band = _length(f"{what}: band", band)
        self.near = _length(f"{what}: near", near)
        if not (0 < self.band <= 0.1 and 0 <= self.near <= 1.0):
            raise ControlError(f"{what}: band must be in (0, 0.1] m and near in [0, 1] m, got "
                               f"{self.band}, {self.near}")
        if isinstance(max_rows, bool) or not isinstance(max_rows, (int, np.integer)) \
                or not 1 <= max_rows <= MAX_ROWS_LIMIT:
            raise ControlError(f"{what}: max_rows must be an integer in 1..{MAX_ROWS_LIMIT}, "
                               f"got {max_rows!r}")
        self.max_rows = int(max_rows)
        try:
            if mesh is not None:
                if vertices is not None or triangles is not None:
                    raise ControlError(f"{what}: give a mesh file or vertices and triangles, "
                                       "not both")
                self.mesh = TriangleMesh(None, load_mesh(mesh), closed=self.closed, what=what)
            elif vertices is None or triangles is None:
                raise ControlError(f"{what}: needs vertices and triangles, or a mesh file")
            else:
                self.mesh = TriangleMesh(vertices, triangles, closed=self.closed, what=what)
        except MeshError as e:
            raise ControlError(str(e)) from None
        self.source = None if mesh is None else os.fspath(mesh)

    @property
    def vertices(self) -> F:
        """The mesh's vertices (V, 3) [m, base frame]."""
        return self.mesh.vertices

    @property
    def triangles(self) -> NDArray[np.int64]:
        """Its triangles (T, 3) (vertex indices; a closed mesh's turned outward)."""
        return self.mesh.triangles

    # the run's state: per capsule also its end points as arrays (not Capsules alone)
    def prepare(self, robot: Robot, q: F) -> tuple[MeshBody, ...]:  # type: ignore[override]
        """The body's capsules, each with its segment's end points (3,) in its frame."""
        return tuple((c, np.asarray(c.a, dtype=float), np.asarray(c.b, dtype=float))
                     for c in super().prepare(robot, q))

    def mesh_rows(self, body: Sequence[MeshBody], poses: F) -> tuple[F, F, F, NDArray[np.intp]]:
        """The rows at the body frames' poses ``poses`` (k, 4, 4) (one per body capsule,
        base frame): ``(d (m,) [m] minus the radii, witness points W (m, 3), directions G
        (m, 3), the capsule of each row (m,))``; the row is ``G_i · J_v(W_i)``. Each capsule
        has its nearest row and, within ``near`` of d_safe, the rows of the other parts of
        the mesh within ``band`` of it (:meth:`TriangleMesh.rows`)."""
        # (the compiled core's segment queries, as the compiled step calls them; their coal
        # path, TriangleMesh.distance and .rows, is their reference in the tests)
        out = []
        for i, (c, a, b) in enumerate(body):
            X = poses[i]
            R, o = X[:3, :3], X[:3, 3]
            # (a row farther than the damper's influence has no bound: its mesh is not
            # searched when its bounding box or sphere is that far, as in the compiled step)
            rows = self.mesh.segment_rows(R @ a + o, R @ b + o,
                                          c.radius + self.d_safe + self.near, self.band,
                                          self.max_rows, c.radius + self.d_safe + self.influence)
            rows[:, 0] -= c.radius
            out.append((rows, i))
        R7 = np.concatenate([r for r, _ in out])
        idx = np.concatenate([np.full(len(r), i, dtype=np.intp) for r, i in out])
        return R7[:, 0].copy(), R7[:, 1:4].copy(), R7[:, 4:7].copy(), idx

    def distances(self, ctx: TaskContext) -> tuple[F, F]:
        body: tuple[MeshBody, ...] = ctx.state(self)
        d, W, G, idx = self.mesh_rows(body, ctx.X[[c.frame for c, _, _ in body]])
        J = np.array([G[r] @ point_jacobian(ctx, body[i][0].frame, W[r])
                      for r, i in enumerate(idx)])
        return d, J

    def segment_distance(self, a: F, b: F) -> tuple[F, F, F]:
        out = [self.mesh.segment_distance(a[i], b[i]) for i in range(len(a))]
        return (np.array([o[0] for o in out]), np.array([o[1] for o in out]),
                np.array([o[2] for o in out]))

    def compile(self, robot: Robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form: the most rows per capsule, the band and ``near``, then
        the body (``mesh_rows``: :func:`~rcmarm.control.compiled.compile_stack` hands the
        step the mesh's tree, ``set_mesh``, and the step computes the rows as
        :meth:`mesh_rows` does)."""
        caps = tuple(c for c, _, _ in self.prepare(robot, robot.home))
        _, floats, ints = compiled_capsules(self, caps, (self.max_rows, self.band, self.near))
        return "mesh_rows", floats, ints

    def _repr_args(self) -> dict[str, object]:
        head: dict[str, object] = ({"mesh": self.source} if self.source is not None else
                                   {"vertices": self.mesh.vertices.tolist(),
                                    "triangles": self.mesh.triangles.tolist()})
        out = {**head, **super()._repr_args()}
        for k, default in (("band", DEFAULT_BAND), ("near", DEFAULT_NEAR),
                           ("max_rows", DEFAULT_MAX_ROWS)):
            if getattr(self, k) != default:
                out[k] = getattr(self, k)
        return out


class ForbiddenMesh(MeshBodyTask):
    """A forbidden region bounded by a closed triangle mesh (concave allowed): each body
    capsule keeps its exact distance from the mesh minus its radius ``≥ d_safe`` (one row per
    capsule); a capsule inside has a negative distance and is pushed out.

    The mesh must be closed and manifold (every edge in two triangles, one orientation); the
    orientation of its triangles does not matter (its normals are turned outward).
    """

    type_name = "forbidden_mesh"
