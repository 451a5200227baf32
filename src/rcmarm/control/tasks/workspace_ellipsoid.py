"""``workspace_ellipsoid``: the tip stays inside an ellipsoid in the patient frame."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ...exceptions import ControlError
from .fixture import DEFAULT_DAMPER_GAIN, DEFAULT_INFLUENCE, F, PointBodyTask, pose_or_point
from .task import _vector

if TYPE_CHECKING:
    from ...robot import Robot
    from .context import TaskContext

__all__ = ["WorkspaceEllipsoid"]


class WorkspaceEllipsoid(PointBodyTask):
    """A workspace ellipsoid of pose ``center`` and semi-axes ``s``: with ``x = R_cᵀ(p − c)``
    and ``f = |x / s|`` (1 on the surface), a prioritized inequality of 1 row on

        ``d = (1 − f) min(s)``  [m],

    a lower bound of the distance to the surface inside (the ellipsoid contains ``f E + (1 −
    f) min(s) B``, by convexity), exact on a sphere; ``d ≥ d_safe`` with the velocity damper.

    Args:
        center: the ellipsoid's pose (4, 4) or center (3,) [m], base frame.
        semi_axes: s (3,) [m] (> 0).
        d_safe, frame, offset, gain, influence, name: see :class:`WorkspaceBox`.
    """

    type_name = "workspace_ellipsoid"

    def __init__(self, center: ArrayLike, semi_axes: ArrayLike, frame: str | None = None,
                 offset: ArrayLike | None = None, gain: float = DEFAULT_DAMPER_GAIN,
                 d_safe: float = 0.0, influence: float = DEFAULT_INFLUENCE,
                 name: str | None = None):
        super().__init__(frame, offset, gain, d_safe, influence, name)
        self.center = pose_or_point(f"{self.type_name}: center", center)
        self.semi_axes = _vector(f"{self.type_name}: semi_axes", semi_axes, 3)
        if not np.all(self.semi_axes > 0):
            raise ControlError(f"{self.type_name}: semi_axes must be > 0")

    def distances(self, ctx: TaskContext) -> tuple[F, F]:
        _, p, Jp = self.body_point(ctx)
        R, c = self.center[:3, :3], self.center[:3, 3]
        y = (R.T @ (p - c)) / self.semi_axes
        f = float(np.linalg.norm(y))
        smin = float(self.semi_axes.min())
        g = (R @ (y / self.semi_axes)) / f if f > 1e-12 else np.zeros(3)  # ∂f/∂p
        return np.array([(1.0 - f) * smin]), (-smin * g @ Jp)[None, :]

    def compile(self, robot: Robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form: the ellipsoid's rotation (row-major), center and
        semi-axes."""
        return self.compiled_form(robot, (*self.center[:3, :3].ravel(), *self.center[:3, 3],
                                          *self.semi_axes))

    def _repr_args(self) -> dict[str, object]:
        return {"center": self.center.tolist(), "semi_axes": self.semi_axes.tolist(),
                **super()._repr_args()}
