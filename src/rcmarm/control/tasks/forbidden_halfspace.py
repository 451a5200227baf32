"""``forbidden_halfspace``: the body stays on the free side of a plane (velocity damper)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from numpy.typing import ArrayLike

from ...geometry.distance import segment_halfspace
from .fixture import (
    DEFAULT_D_SAFE,
    DEFAULT_DAMPER_GAIN,
    DEFAULT_INFLUENCE,
    CapsuleBodyTask,
    F,
    unit,
)
from .task import _vector

if TYPE_CHECKING:
    from ...robot import Robot

__all__ = ["ForbiddenHalfspace"]


class ForbiddenHalfspace(CapsuleBodyTask):
    """The region ``nᵀ(x − point) < 0`` is forbidden: each body capsule keeps a signed
    distance ``min over its segment of nᵀ(x − point) − radius ≥ d_safe`` (one row per
    capsule, base frame).

    Args:
        point: a point of the plane (3,) [m], base frame.
        normal: the plane's normal (3,), toward the free side (normalized here).
        body, gain, d_safe, influence, name: see :class:`CapsuleBodyTask`.
    """

    type_name = "forbidden_halfspace"

    def __init__(self, point: ArrayLike, normal: ArrayLike, body: Sequence[str] | str | None = None,
                 gain: float = DEFAULT_DAMPER_GAIN, d_safe: float = DEFAULT_D_SAFE,
                 influence: float = DEFAULT_INFLUENCE, name: str | None = None):
        super().__init__(body, gain, d_safe, influence, name)
        self.point = _vector(f"{self.type_name}: point", point, 3)
        self.normal = unit(f"{self.type_name}: normal", normal)

    def segment_distance(self, a: F, b: F) -> tuple[F, F, F]:
        return segment_halfspace(a, b, self.point, self.normal)

    def compile(self, robot: Robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form: the plane's point and normal, then the body."""
        return self.compiled_form(robot, (*self.point, *self.normal))

    def _repr_args(self) -> dict[str, object]:
        return {"point": self.point.tolist(), "normal": self.normal.tolist(),
                **super()._repr_args()}
