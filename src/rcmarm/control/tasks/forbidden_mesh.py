"""``forbidden_mesh``: the body stays outside a closed triangle mesh (a vessel, an organ from a
segmentation; velocity damper), with exact distances from coal's BVH."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from ...exceptions import ControlError, MeshError
from ...geometry.capsules import Capsule
from ...geometry.mesh_distance import TriangleMesh, rotation_to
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

if TYPE_CHECKING:
    from ...robot import Robot
    from .context import TaskContext

__all__ = ["ForbiddenMesh", "MeshBodyTask", "MeshBody"]

#: One body capsule of a mesh task: the capsule, its segment's pose in its frame (4, 4: centred,
#: z along a → b), coal's segment shape.
MeshBody = tuple[Capsule, F, object]


class MeshBodyTask(CapsuleBodyTask):
    """A capsule-body task on a triangle mesh (:class:`~rcmarm.geometry.mesh_distance.
    TriangleMesh`): one row per body capsule, its signed distance from the mesh minus its
    radius, the witness point's velocity along the direction that increases it.

    The rows are computed in Python with coal at every step, for both backends: the compiled
    step takes them with ``set_rows`` (:meth:`mesh_rows`), so both make the same decisions.

    Args:
        vertices: (V, 3) [m], base frame; with ``triangles`` (T, 3) vertex indices. Or
            ``mesh``: a mesh file (STL, or what :func:`rcmarm.geometry.meshes.load_mesh`
            reads), its coordinates in metres in the base frame.
        body, gain, d_safe, influence, name: see :class:`CapsuleBodyTask`.
    """

    closed: ClassVar[bool] = True

    def __init__(self, vertices: ArrayLike | None = None, triangles: ArrayLike | None = None,
                 mesh: str | os.PathLike | None = None, body: Sequence[str] | str | None = None,
                 gain: float = DEFAULT_DAMPER_GAIN, d_safe: float = DEFAULT_D_SAFE,
                 influence: float = DEFAULT_INFLUENCE, name: str | None = None):
        super().__init__(body, gain, d_safe, influence, name)
        what = self.type_name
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

    def prepare(self, robot: Robot, q: F) -> tuple[MeshBody, ...]:
        out = []
        for c in super().prepare(robot, q):
            a, b = np.asarray(c.a, dtype=float), np.asarray(c.b, dtype=float)
            u = b - a
            L = float(np.linalg.norm(u))
            P = np.eye(4)
            P[:3, :3] = rotation_to(u / L if L > 0 else None)
            P[:3, 3] = (a + b) / 2
            out.append((c, P, self.mesh.segment_shape(L)))
        return tuple(out)

    def mesh_rows(self, body: Sequence[MeshBody], poses: F) -> tuple[F, F, F]:
        """The rows at the body frames' poses ``poses`` (k, 4, 4) (one per body capsule,
        base frame): ``(d (k,) [m] minus the radii, witness points W (k, 3), directions G
        (k, 3))``; the row of capsule i is ``G_i · J_v(W_i)``."""
        k = len(body)
        d, W, G = np.empty(k), np.empty((k, 3)), np.empty((k, 3))
        for i, (c, P, shape) in enumerate(body):
            S = poses[i] @ P
            d[i], W[i], G[i] = self.mesh.distance(shape, S[:3, :3], S[:3, 3])
            d[i] -= c.radius
        return d, W, G

    def distances(self, ctx: TaskContext) -> tuple[F, F]:
        body: tuple[MeshBody, ...] = ctx.state(self)
        d, W, G = self.mesh_rows(body, ctx.X[[c.frame for c, _, _ in body]])
        J = np.array([G[i] @ point_jacobian(ctx, c.frame, W[i]) for i, (c, _, _) in
                      enumerate(body)])
        return d, J

    def segment_distance(self, a: F, b: F) -> tuple[F, F, F]:
        out = [self.mesh.segment_distance(a[i], b[i]) for i in range(len(a))]
        return (np.array([o[0] for o in out]), np.array([o[1] for o in out]),
                np.array([o[2] for o in out]))

    def compile(self, robot: Robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form: the body only (``mesh_rows``: the rows, given by
        :meth:`mesh_rows` before every step)."""
        caps = tuple(c for c, _, _ in self.prepare(robot, robot.home))
        _, floats, ints = compiled_capsules(self, caps, ())
        return "mesh_rows", floats, ints

    def _repr_args(self) -> dict[str, object]:
        head: dict[str, object] = ({"mesh": self.source} if self.source is not None else
                                   {"vertices": self.mesh.vertices.tolist(),
                                    "triangles": self.mesh.triangles.tolist()})
        return {**head, **super()._repr_args()}


class ForbiddenMesh(MeshBodyTask):
    """A forbidden region bounded by a closed triangle mesh (concave allowed): each body
    capsule keeps its exact distance from the mesh minus its radius ``≥ d_safe`` (one row per
    capsule); a capsule inside has a negative distance and is pushed out.

    The mesh must be closed and manifold (every edge in two triangles, one orientation); the
    orientation of its triangles does not matter (its normals are turned outward).
    """

    type_name = "forbidden_mesh"
