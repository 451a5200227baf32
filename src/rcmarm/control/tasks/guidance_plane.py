"""``guidance_plane``: the tip stays on a plane (equality) or within a slab about it."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ...exceptions import ControlError
from .fixture import DEFAULT_DAMPER_GAIN, DEFAULT_INFLUENCE, F, PointBodyTask, unit
from .task import EQUALITY, LEVEL_INEQUALITY, _length, _vector

if TYPE_CHECKING:
    from ...robot import Robot
    from .context import TaskContext

__all__ = ["GuidancePlane"]


class GuidancePlane(PointBodyTask):
    """A guidance plane through ``origin`` with unit ``normal`` (a cutting plane).

    With ``tolerance = 0`` (default) an **equality** of 1 row, the signed height
    ``e = nᵀ(p − origin)`` driven to 0 at ``ė = −gain e``; with ``tolerance > 0`` a prioritized
    **inequality** of 2 rows, ``tolerance ∓ nᵀ(p − origin) ≥ 0`` with the velocity damper.

    Args:
        origin: (3,) [m], base frame. normal: (3,), normalized here.
        tolerance: half the slab's thickness [m] (0: on the plane).
        frame, offset, gain, influence, name: see :class:`GuidanceLine`.
    """

    type_name = "guidance_plane"

    def __init__(self, origin: ArrayLike, normal: ArrayLike, tolerance: float = 0.0,
                 frame: str | None = None, offset: ArrayLike | None = None,
                 gain: float = DEFAULT_DAMPER_GAIN, influence: float = DEFAULT_INFLUENCE,
                 name: str | None = None):
        super().__init__(frame, offset, gain, 0.0, influence, name)
        self.origin = _vector(f"{self.type_name}: origin", origin, 3)
        self.normal = unit(f"{self.type_name}: normal", normal)
        self.tolerance = _length(f"{self.type_name}: tolerance", tolerance)
        if self.tolerance < 0:
            raise ControlError(f"{self.type_name}: tolerance must be >= 0")
        self.kind = LEVEL_INEQUALITY if self.tolerance > 0 else EQUALITY

    def distances(self, ctx: TaskContext) -> tuple[F, F]:
        _, p, Jp = self.body_point(ctx)
        h, Jh = float(self.normal @ (p - self.origin)), self.normal @ Jp
        if self.kind == EQUALITY:
            return np.array([h]), Jh[None, :]
        return np.array([self.tolerance - h, self.tolerance + h]), np.array([-Jh, Jh])

    def compile(self, robot: Robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form: the origin, the normal and the tolerance (0: the
        equality)."""
        return self.compiled_form(robot, (*self.origin, *self.normal, self.tolerance))

    def _repr_args(self) -> dict[str, object]:
        out: dict[str, object] = {"origin": self.origin.tolist(), "normal": self.normal.tolist()}
        if self.tolerance:
            out["tolerance"] = self.tolerance
        return {**out, **super()._repr_args()}
