"""``forbidden_convex``: the body stays outside a convex mesh (an organ's hull; velocity damper)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..._optional import require
from ...exceptions import ControlError
from ...geometry.distance import convex_halfspaces, segment_convex
from .fixture import DEFAULT_D_SAFE, DEFAULT_DAMPER_GAIN, DEFAULT_INFLUENCE, CapsuleBodyTask, F

__all__ = ["ForbiddenConvex"]


class ForbiddenConvex(CapsuleBodyTask):
    """A forbidden convex polytope, the convex hull of ``vertices`` (e.g. a mesh's vertices):
    each body capsule keeps its exact distance from it minus its radius ``≥ d_safe`` (one row
    per capsule; :func:`rcmarm.geometry.distance.segment_convex`, a small QP per capsule with
    quadprog, the ``qp`` extra).

    Args:
        vertices: (k, 3) [m], base frame, k ≥ 4 not coplanar.
        body, gain, d_safe, influence, name: see :class:`CapsuleBodyTask`.
    """

    type_name = "forbidden_convex"

    def __init__(self, vertices: ArrayLike, body: Sequence[str] | str = ("tip",),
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
            A, c = convex_halfspaces(V)
        except Exception as e:  # scipy's QhullError: flat or degenerate points
            raise ControlError(f"{self.type_name}: the vertices span no volume ({e})") from None
        with require("qp", f"the {self.type_name} task", needs="quadprog"):
            import quadprog  # noqa: F401
        V.setflags(write=False)
        self.vertices = V
        self._A, self._c = A, c

    def segment_distance(self, a: F, b: F) -> tuple[F, F, F]:
        out = [segment_convex(a[i], b[i], self._A, self._c) for i in range(len(a))]
        return (np.array([o[0] for o in out]), np.array([o[1] for o in out]),
                np.array([o[2] for o in out]))

    def _repr_args(self) -> dict[str, object]:
        return {"vertices": self.vertices.tolist(), **super()._repr_args()}
