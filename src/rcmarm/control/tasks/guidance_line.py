"""``guidance_line``: the tip stays on a line (equality) or within a tube about it (inequality)."""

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

__all__ = ["GuidanceLine"]


def _basis(u: F) -> F:
    """(2, 3): two unit vectors orthogonal to ``u`` and to each other."""
    a = np.eye(3)[int(np.argmin(np.abs(u)))]
    e1 = np.cross(u, a)
    e1 /= np.linalg.norm(e1)
    return np.array([e1, np.cross(u, e1)])


class GuidanceLine(PointBodyTask):
    """A guidance line through ``origin`` along ``direction`` (a drilling or insertion axis).

    With ``tolerance = 0`` (default) an **equality** of 2 rows: the point's offset from the
    line, ``e = E (p − origin)`` with E (2, 3) an orthonormal basis normal to the line, driven
    to 0 at ``ė = −gain e``; the motion along the line is left to the tasks below. With
    ``tolerance > 0`` a prioritized **inequality** of 1 row: ``d = tolerance − |offset| ≥ 0``
    with the velocity damper (the tip stays inside a tube of that radius).

    Args:
        origin: a point of the line (3,) [m], base frame. direction: (3,), normalized here.
        tolerance: the tube's radius [m] (0: on the line).
        frame, offset: the guided point (default the tip; :class:`PointBodyTask`).
        gain: [1/s], the equality's convergence or the damper's k.
        influence, name: see :class:`DistanceTask`.
    """

    type_name = "guidance_line"

    def __init__(self, origin: ArrayLike, direction: ArrayLike, tolerance: float = 0.0,
                 frame: str | None = None, offset: ArrayLike | None = None,
                 gain: float = DEFAULT_DAMPER_GAIN, influence: float = DEFAULT_INFLUENCE,
                 name: str | None = None):
        super().__init__(frame, offset, gain, 0.0, influence, name)
        self.origin = _vector(f"{self.type_name}: origin", origin, 3)
        self.direction = unit(f"{self.type_name}: direction", direction)
        self.tolerance = _length(f"{self.type_name}: tolerance", tolerance)
        if self.tolerance < 0:
            raise ControlError(f"{self.type_name}: tolerance must be >= 0")
        self.kind = LEVEL_INEQUALITY if self.tolerance > 0 else EQUALITY
        self._E = _basis(self.direction)

    def offset_of(self, p: F) -> F:
        """The point's offset from the line, ``E (p − origin)`` (2,) [m]."""
        return self._E @ (p - self.origin)

    def distances(self, ctx: TaskContext) -> tuple[F, F]:
        _, p, Jp = self.body_point(ctx)
        if self.kind == EQUALITY:
            return self.offset_of(p), self._E @ Jp
        r = self.offset_of(p)
        rho = float(np.linalg.norm(r))
        g = self._E.T @ (r / rho) if rho > 1e-12 else np.zeros(3)
        return np.array([self.tolerance - rho]), (-g @ Jp)[None, :]

    def error(self, ctx: TaskContext) -> F:
        """Equality: the offset (2,) [m]; inequality: ``tolerance − |offset|`` (1,) [m]."""
        return self._cached(ctx)[0] - (0.0 if self.kind == EQUALITY else self.d_safe)

    def compile(self, robot: Robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form: the origin, the basis E (2, 3) normal to the line and the
        tolerance (0: the equality)."""
        return self.compiled_form(robot, (*self.origin, *self._E.ravel(), self.tolerance))

    def _repr_args(self) -> dict[str, object]:
        out: dict[str, object] = {"origin": self.origin.tolist(),
                                  "direction": self.direction.tolist()}
        if self.tolerance:
            out["tolerance"] = self.tolerance
        return {**out, **super()._repr_args()}
