"""``guidance_cone``: the tip stays inside a cone about an approach axis (velocity damper)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ...exceptions import ControlError
from .fixture import DEFAULT_DAMPER_GAIN, DEFAULT_INFLUENCE, F, PointBodyTask, unit
from .task import _number, _vector

if TYPE_CHECKING:
    from ...robot import Robot
    from .context import TaskContext

__all__ = ["GuidanceCone"]


class GuidanceCone(PointBodyTask):
    """The tip stays inside the cone of apex ``apex``, unit ``axis`` (pointing into the cone)
    and half-angle α: a prioritized inequality of 1 row on the signed distance from the
    cone's lateral surface, positive inside,

        ``d = z sin α − ρ cos α``,  ``z = aᵀ w``, ``ρ = |w − z a|``, ``w = p − apex``

    (exact where the closest surface point is on the lateral surface, i.e. inside the cone
    and outside near it), with ``∂d/∂p = sin α a − cos α (w − z a)/ρ`` (``sin α a`` on the
    axis, where d is largest). ``d ≥ d_safe`` with the velocity damper.

    Args:
        apex: (3,) [m], base frame. axis: (3,), normalized here. half_angle: α in (0, π/2) [rad].
        d_safe: [m] (default 0). frame, offset, gain, influence, name: see
            :class:`GuidanceLine`.
    """

    type_name = "guidance_cone"

    def __init__(self, apex: ArrayLike, axis: ArrayLike, half_angle: float,
                 frame: str | None = None, offset: ArrayLike | None = None,
                 gain: float = DEFAULT_DAMPER_GAIN, d_safe: float = 0.0,
                 influence: float = DEFAULT_INFLUENCE, name: str | None = None):
        super().__init__(frame, offset, gain, d_safe, influence, name)
        self.apex = _vector(f"{self.type_name}: apex", apex, 3)
        self.axis = unit(f"{self.type_name}: axis", axis)
        self.half_angle = _number(f"{self.type_name}: half_angle", half_angle)
        if not 0.0 < self.half_angle < math.pi / 2:
            raise ControlError(f"{self.type_name}: half_angle must be in (0, pi/2) rad, got "
                               f"{self.half_angle}")

    def cone_distance(self, p: F) -> tuple[float, F]:
        """``(d [m], ∂d/∂p (3,))`` at the point ``p`` (3,) [m]."""
        w = p - self.apex
        z = float(self.axis @ w)
        r = w - z * self.axis
        rho = float(np.linalg.norm(r))
        s, c = math.sin(self.half_angle), math.cos(self.half_angle)
        g = s * self.axis - (c * r / rho if rho > 1e-12 else 0.0)
        return z * s - rho * c, g

    def distances(self, ctx: TaskContext) -> tuple[F, F]:
        _, p, Jp = self.body_point(ctx)
        d, g = self.cone_distance(p)
        return np.array([d]), (g @ Jp)[None, :]

    def compile(self, robot: Robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form: the apex, the axis, sin α and cos α."""
        return self.compiled_form(robot, (*self.apex, *self.axis, math.sin(self.half_angle),
                                          math.cos(self.half_angle)))

    def _repr_args(self) -> dict[str, object]:
        return {"apex": self.apex.tolist(), "axis": self.axis.tolist(),
                "half_angle": self.half_angle, **super()._repr_args()}
