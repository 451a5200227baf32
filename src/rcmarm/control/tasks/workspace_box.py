"""``workspace_box``: the tip stays inside a box in the patient frame (velocity damper)."""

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

__all__ = ["WorkspaceBox"]


class WorkspaceBox(PointBodyTask):
    """A workspace box: ``|R_cᵀ(p − c)|_i ≤ h_i`` for the three axes of the patient frame
    ``center`` (a pose (4, 4) or a point (3,) with the base axes). A prioritized inequality of
    6 rows, the distances to the faces ``h_i ∓ (R_cᵀ(p − c))_i ≥ d_safe`` with the velocity
    damper.

    Args:
        center: the box's pose (4, 4) or center (3,) [m], base frame.
        half_extents: h (3,) [m] (> 0).
        d_safe: [m] (default 0). frame, offset, gain, influence, name: see
            :class:`GuidanceLine`.
    """

    type_name = "workspace_box"

    def __init__(self, center: ArrayLike, half_extents: ArrayLike, frame: str | None = None,
                 offset: ArrayLike | None = None, gain: float = DEFAULT_DAMPER_GAIN,
                 d_safe: float = 0.0, influence: float = DEFAULT_INFLUENCE,
                 name: str | None = None):
        super().__init__(frame, offset, gain, d_safe, influence, name)
        self.center = pose_or_point(f"{self.type_name}: center", center)
        self.half_extents = _vector(f"{self.type_name}: half_extents", half_extents, 3)
        if not np.all(self.half_extents > 0):
            raise ControlError(f"{self.type_name}: half_extents must be > 0")

    def distances(self, ctx: TaskContext) -> tuple[F, F]:
        _, p, Jp = self.body_point(ctx)
        R, c = self.center[:3, :3], self.center[:3, 3]
        x = R.T @ (p - c)
        Jx = R.T @ Jp
        d = np.concatenate([self.half_extents - x, self.half_extents + x])
        return d, np.vstack([-Jx, Jx])

    def compile(self, robot: Robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form: the box's rotation (row-major), center and half
        extents."""
        return self.compiled_form(robot, (*self.center[:3, :3].ravel(), *self.center[:3, 3],
                                          *self.half_extents))

    def _repr_args(self) -> dict[str, object]:
        return {"center": self.center.tolist(), "half_extents": self.half_extents.tolist(),
                **super()._repr_args()}
