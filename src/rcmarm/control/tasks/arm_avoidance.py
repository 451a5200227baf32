"""``arm_avoidance``: the arm's capsules keep ``d_safe`` from other arms' capsules."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray

from ...exceptions import ControlError
from ...geometry.capsules import Capsule, arm_capsules
from ...geometry.distance import closest_segment_segment, unit_normal
from .fixture import DEFAULT_DAMPER_GAIN, DistanceTask, F, compiled_capsules, point_jacobian
from .task import _number

if TYPE_CHECKING:
    from ...robot import Robot
    from .context import TaskContext

__all__ = ["ArmAvoidance", "Obstacles"]


class Obstacles(Protocol):
    """What an :class:`ArmAvoidance` avoids: the other arms' capsules *now*, in this arm's
    base frame. A :class:`rcmarm.Scene` keeps one per arm up to date at every step."""

    def segments(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``(A (k, 3), B (k, 3), radii (k,))`` [m]."""
        ...


class ArmAvoidance(DistanceTask):
    """Arm–arm collision avoidance: for every pair (own capsule i, other arm's capsule j) the
    distance ``d_ij = |c_i − c_j| − r_i − r_j`` (closest points of the two segments) keeps
    ``≥ d_safe`` with a velocity damper. The other arm moves too and runs the same task, so
    each arm takes ``share`` of the budget: ``ḋ_ij|_own ≥ −share · k (d_ij − d_safe)``, the
    own witness point's velocity along the separating normal (two arms with share ½ together
    shrink the distance at most at ``k (d − d_safe)``). One row per pair (rows farther than the
    influence distance are not bounded and their Jacobians not computed).

    Args:
        obstacles: an :class:`Obstacles` (the scene's view of the other arms); None: none.
        body: the own capsules (names; None for all of :func:`rcmarm.geometry.arm_capsules`).
        gain, d_safe, influence: the damper (see :class:`DistanceTask`); d_safe >= 0.
        share: the own part of the damper budget, in (0, 1] (½ for two arms).
        name: report label.
    """

    type_name = "arm_avoidance"

    def __init__(self, obstacles: Obstacles | None = None, body: Sequence[str] | None = None,
                 gain: float = DEFAULT_DAMPER_GAIN, d_safe: float = 0.01,
                 influence: float = 0.05, share: float = 0.5, name: str | None = None):
        super().__init__(gain, d_safe, influence, name)
        if self.d_safe < 0:  # a negative clearance between two arms would let them collide
            raise ControlError(f"{self.type_name}: d_safe must be >= 0 m, got {self.d_safe}")
        self.obstacles = obstacles
        self.body = None if body is None else tuple(body)
        self.share = _number(f"{self.type_name}: share", share)
        if not 0.0 < self.share <= 1.0:
            raise ControlError(f"{self.type_name}: share must be in (0, 1], got {self.share}")

    def prepare(self, robot: Robot, q: NDArray[np.float64]) -> tuple[Capsule, ...]:
        caps = arm_capsules(robot)
        if self.body is None:
            return caps
        by = {c.name: c for c in caps}
        missing = [b for b in self.body if b not in by]
        if missing:
            raise ControlError(f"{self.name}: the arm has no capsule {missing} (it has "
                               f"{', '.join(by)})")
        return tuple(by[b] for b in self.body)

    def pair_distances(self, ctx: TaskContext) -> tuple[F, F, F, F]:
        """All pairs (own i, other j), flattened i-major: ``(d (p·k,), own witness (p·k, 3),
        normal (p·k, 3), own capsule index (p·k,))``."""
        caps: tuple[Capsule, ...] = ctx.state(self)
        if self.obstacles is None or not caps:
            z = np.zeros((0, 3))
            return np.zeros(0), z, z.copy(), np.zeros(0, dtype=int)
        OA, OB, OR = self.obstacles.segments()
        if len(OR) == 0:
            z = np.zeros((0, 3))
            return np.zeros(0), z, z.copy(), np.zeros(0, dtype=int)
        A = np.array([c.segment(ctx.X)[0] for c in caps])
        B = np.array([c.segment(ctx.X)[1] for c in caps])
        R = np.array([c.radius for c in caps])
        p, k = len(caps), len(OR)
        c1, c2, _, _ = closest_segment_segment(
            np.repeat(A, k, axis=0), np.repeat(B, k, axis=0), np.tile(OA, (p, 1)),
            np.tile(OB, (p, 1)))
        dist, n = unit_normal(c1, c2)
        d = dist - np.repeat(R, k) - np.tile(OR, p)
        return d, c1, n, np.repeat(np.arange(p), k)

    def distances(self, ctx: TaskContext) -> tuple[F, F]:
        d, w, n, idx = self.pair_distances(ctx)
        caps: tuple[Capsule, ...] = ctx.state(self)
        J = np.zeros((d.size, ctx.n))
        near = np.flatnonzero(d - self.d_safe < self.influence)
        for r in near:
            J[r] = n[r] @ point_jacobian(ctx, caps[idx[r]].frame, w[r])
        return d, J

    def bounds(self, ctx: TaskContext) -> tuple[F, F]:
        """``(−share · k (d − d_safe), +inf)`` per pair [m/s]; ``−inf`` beyond the influence."""
        lower, upper = super().bounds(ctx)
        return self.share * lower, upper

    def compile(self, robot: Robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form (:mod:`rcmarm.control.compiled`): the damper with the
        share, then the own capsules (a, b, radius each) and their frames; the obstacles are
        handed to the compiled step at every step (``set_obstacles``)."""
        return compiled_capsules(self, self.prepare(robot, robot.home), (), self.share)

    def _repr_args(self) -> dict[str, object]:
        out = super()._repr_args()
        if self.body is not None:
            out["body"] = list(self.body)
        if self.share != 0.5:
            out["share"] = self.share
        return out
