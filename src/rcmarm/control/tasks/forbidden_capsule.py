"""``forbidden_capsule``: the body stays outside a capsule (a vessel, a nerve; velocity damper)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from numpy.typing import ArrayLike

from ...exceptions import ControlError
from ...geometry.distance import segment_capsule
from .fixture import DEFAULT_D_SAFE, DEFAULT_DAMPER_GAIN, DEFAULT_INFLUENCE, CapsuleBodyTask, F
from .task import _length, _vector

if TYPE_CHECKING:
    from ...robot import Robot

__all__ = ["ForbiddenCapsule"]


class ForbiddenCapsule(CapsuleBodyTask):
    """A forbidden capsule (segment ``[a, b]``, radius R): each body capsule keeps the
    segment–segment distance minus both radii ``≥ d_safe`` (one row per capsule).

    Args:
        a, b: the capsule's segment (3,) each [m], base frame.
        radius: R [m] (≥ 0).
        body, gain, d_safe, influence, name: see :class:`CapsuleBodyTask`.
    """

    type_name = "forbidden_capsule"

    def __init__(self, a: ArrayLike, b: ArrayLike, radius: float,
                 body: Sequence[str] | str | None = None, gain: float = DEFAULT_DAMPER_GAIN,
                 d_safe: float = DEFAULT_D_SAFE, influence: float = DEFAULT_INFLUENCE,
                 name: str | None = None):
        super().__init__(body, gain, d_safe, influence, name)
        self.a = _vector(f"{self.type_name}: a", a, 3)
        self.b = _vector(f"{self.type_name}: b", b, 3)
        self.radius = _length(f"{self.type_name}: radius", radius)
        if self.radius < 0:
            raise ControlError(f"{self.type_name}: radius must be >= 0, got {self.radius}")

    def segment_distance(self, a: F, b: F) -> tuple[F, F, F]:
        d, w, _, n = segment_capsule(a, b, self.a, self.b, self.radius)
        return d, w, n

    def compile(self, robot: Robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form: the capsule's a, b and radius, then the body."""
        return self.compiled_form(robot, (*self.a, *self.b, self.radius))

    def _repr_args(self) -> dict[str, object]:
        return {"a": self.a.tolist(), "b": self.b.tolist(), "radius": self.radius,
                **super()._repr_args()}
