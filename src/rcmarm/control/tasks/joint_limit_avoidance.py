"""``limit_avoidance``: keep joints away from their limits (an objective, gradient form)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from .task import Task

if TYPE_CHECKING:
    from ...robot import Robot
    from .context import TaskContext

__all__ = ["JointLimitAvoidance", "limit_distance"]


def limit_distance(q: NDArray[np.float64], lower: NDArray[np.float64],
                   upper: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
    """The joint-limit distance criterion and its gradient (Liégeois 1977).

    ``w(q) = −1/(2n) Σ_i ((q_i − q̄_i)/(q_max,i − q_min,i))²`` with q̄ the middle of the
    range; unbounded joints do not count. Returns ``(w, ∇w)`` with ``∇w`` (n,)."""
    span = upper - lower
    finite = np.isfinite(span) & (span > 0)
    mid = np.where(finite, 0.5 * (lower + upper), 0.0)
    inv = np.where(finite, 1.0 / np.where(finite, span, 1.0), 0.0)
    r = (q - mid) * inv
    n = q.size
    return float(-0.5 / n * (r @ r)), -(r * inv) / n


class JointLimitAvoidance(Task):
    """``q̇₀ = gain · ∇w(q)`` with ``w`` the joint-limit distance (:func:`limit_distance`).

    ``J = I`` (n, n); the error is ``−∇w`` (so that ``t = −gain · e = gain ∇w``). The URDF
    limits are used (not the step's insertion-depth bound), so the centre does not move.

    Args:
        gain: [1/s · rad² or m²] (w is dimensionless; its gradient has units 1/rad or 1/m).
        name: report label.
    """

    type_name = "limit_avoidance"
    is_objective = True

    def __init__(self, gain: float = 10.0, name: str | None = None):
        super().__init__(gain, name)

    def error(self, ctx: TaskContext) -> NDArray[np.float64]:
        """``−∇w(q)`` (n,)."""
        r = ctx.robot
        return -limit_distance(ctx.q, np.asarray(r.lower), np.asarray(r.upper))[1]

    def jacobian(self, ctx: TaskContext) -> NDArray[np.float64]:
        return np.eye(ctx.n)

    def compile(self, robot: Robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form (:mod:`rcmarm.control.compiled`): the gain (the compiled
        core takes the centres and spans from the robot's URDF limits)."""
        return "limit_avoidance", (self.gain,), ()
