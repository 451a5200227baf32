"""``forbidden_sphere``: the body stays outside a sphere (velocity damper)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from numpy.typing import ArrayLike

from ...exceptions import ControlError
from ...geometry.distance import segment_sphere
from .fixture import DEFAULT_D_SAFE, DEFAULT_DAMPER_GAIN, DEFAULT_INFLUENCE, CapsuleBodyTask, F
from .task import _length, _vector

if TYPE_CHECKING:
    from ...robot import Robot

__all__ = ["ForbiddenSphere"]


class ForbiddenSphere(CapsuleBodyTask):
    """A forbidden ball: each body capsule keeps ``|w − center| − R − radius ≥ d_safe``, with
    ``w`` the capsule segment's point closest to the center (one row per capsule).

    Args:
        center: (3,) [m], base frame.
        radius: R [m] (> 0).
        body, gain, d_safe, influence, name: see :class:`CapsuleBodyTask`.
    """

    type_name = "forbidden_sphere"

    def __init__(self, center: ArrayLike, radius: float, body: Sequence[str] | str | None = None,
                 gain: float = DEFAULT_DAMPER_GAIN, d_safe: float = DEFAULT_D_SAFE,
                 influence: float = DEFAULT_INFLUENCE, name: str | None = None):
        super().__init__(body, gain, d_safe, influence, name)
        self.center = _vector(f"{self.type_name}: center", center, 3)
        self.radius = _length(f"{self.type_name}: radius", radius)
        if self.radius <= 0:
            raise ControlError(f"{self.type_name}: radius must be > 0, got {self.radius}")

    def segment_distance(self, a: F, b: F) -> tuple[F, F, F]:
        return segment_sphere(a, b, self.center, self.radius)

    def compile(self, robot: Robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form: the center and radius, then the body."""
        return self.compiled_form(robot, (*self.center, self.radius))

    def _repr_args(self) -> dict[str, object]:
        return {"center": self.center.tolist(), "radius": self.radius, **super()._repr_args()}
