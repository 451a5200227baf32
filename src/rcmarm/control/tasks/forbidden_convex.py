"""``forbidden_convex``: the body stays outside a convex mesh (an organ's hull; velocity damper)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ...exceptions import ControlError
from ...geometry.distance import convex_hull, segment_convex
from .fixture import DEFAULT_D_SAFE, DEFAULT_DAMPER_GAIN, DEFAULT_INFLUENCE, CapsuleBodyTask, F

if TYPE_CHECKING:
    from ...robot import Robot

__all__ = ["ForbiddenConvex"]


class ForbiddenConvex(CapsuleBodyTask):
    """A forbidden convex polytope, the convex hull of ``vertices`` (e.g. a mesh's vertices):
    each body capsule keeps its exact distance from it minus its radius ``≥ d_safe`` (one row
    per capsule; :func:`rcmarm.geometry.distance.segment_convex`: the closest points of the
    capsule's segment and the hull's boundary triangles, in closed form).

    Args:
        vertices: (k, 3) [m], base frame, k ≥ 4 not coplanar.
        body, gain, d_safe, influence, name: see :class:`CapsuleBodyTask`.
    """

    type_name = "forbidden_convex"

    def __init__(self, vertices: ArrayLike, body: Sequence[str] | str | None = None,
                 gain: float = DEFAULT_DAMPER_GAIN, d_safe: float = DEFAULT_D_SAFE,
                 influence: float = DEFAULT_INFLUENCE, name: str | None = None):
        super().__init__(body, gain, d_safe, influence, name)
        try:
            V = np.array(vertices, dtype=float)
        except (TypeError, ValueError):
            raise ControlError(f"{self.type_name}: vertices must be numbers") from None
        if V.ndim != 2 or V.shape[1] != 3 or V.shape[0] < 4 or not np.all(np.isfinite(V)):
            raise ControlError(f"{self.type_name}: vertices must be (k >= 4, 3) finite numbers, "
                               f"got shape {V.shape}")
        try:
            A, c, tris = convex_hull(V)
        except Exception as e:  # scipy's QhullError: flat or degenerate points
            raise ControlError(f"{self.type_name}: the vertices span no volume ({e})") from None
        V.setflags(write=False)
        self.vertices = V
        self._A, self._c, self._tris = A, c, tris

    def segment_distance(self, a: F, b: F) -> tuple[F, F, F]:
        out = [segment_convex(a[i], b[i], self._A, self._c, self._tris) for i in range(len(a))]
        return (np.array([o[0] for o in out]), np.array([o[1] for o in out]),
                np.array([o[2] for o in out]))

    def compile(self, robot: Robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form: the hull's facets (unit normal, offset) and its boundary
        triangles, then the body."""
        facets = np.column_stack([self._A, self._c])
        return self.compiled_form(robot, (len(facets), len(self._tris), *facets.ravel(),
                                          *self._tris.ravel()))

    def _repr_args(self) -> dict[str, object]:
        return {"vertices": self.vertices.tolist(), **super()._repr_args()}
