"""``joint_limits``: hard joint position and velocity limits (an inequality task)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ...exceptions import ControlError
from .task import INEQUALITY, Task, _number

if TYPE_CHECKING:
    from ...robot import Robot
    from .context import TaskContext

__all__ = ["JointLimits"]


class JointLimits(Task):
    """``lower ≤ q + q̇Δt ≤ upper`` and ``|q̇| ≤ q̇_max``, as bounds on q̇ (n,).

    ``J = I`` (n, n). The bounds on the rates at configuration q are

        ``max(−s_v q̇_max, g (lower + margin − q)/Δt) ≤ q̇ ≤ min(s_v q̇_max,
        g (upper − margin − q)/Δt)``

    with ``g`` the gain (the share of the distance to a limit that one step may cover: 1
    lets a joint reach its limit in one step, smaller values slow it down as it comes
    near) and ``s_v`` the share of the velocity limit allowed. ``lower``/``upper`` are the
    step's effective limits (URDF limits and the minimum insertion depth). A joint outside
    its range may move back in but not further out (the bounds always contain q̇ = 0).

    Args:
        gain: g in (0, 1].
        margin: keep-out distance from each limit [rad or m] (≥ 0).
        velocity_scale: s_v in (0, 1].
        name: report label.
    """

    type_name = "joint_limits"
    kind = INEQUALITY

    def __init__(self, gain: float = 1.0, margin: float = 0.0, velocity_scale: float = 1.0,
                 name: str | None = None):
        super().__init__(gain, name)
        self.margin = _number("joint_limits: margin", margin)
        self.velocity_scale = _number("joint_limits: velocity_scale", velocity_scale)
        if not 0.0 < self.gain <= 1.0:
            raise ControlError(f"joint_limits: gain must be in (0, 1], got {self.gain}")
        if self.margin < 0:
            raise ControlError(f"joint_limits: margin must be >= 0, got {self.margin}")
        if not 0.0 < self.velocity_scale <= 1.0:
            raise ControlError("joint_limits: velocity_scale must be in (0, 1], got "
                               f"{self.velocity_scale}")

    def error(self, ctx: TaskContext) -> NDArray[np.float64]:
        """Violation of the position limits (n,): ``q − upper`` above, ``q − lower`` below,
        0 inside [rad, m]."""
        q = ctx.q
        return np.where(q > ctx.upper, q - ctx.upper, np.where(q < ctx.lower, q - ctx.lower,
                                                                0.0))

    def jacobian(self, ctx: TaskContext) -> NDArray[np.float64]:
        return np.eye(ctx.n)

    def bounds(self, ctx: TaskContext) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Rate bounds ``(lb, ub)`` (n,) [rad/s, m/s], ``lb ≤ 0 ≤ ub``."""
        lo, hi = ctx.lower, ctx.upper
        if self.margin:
            both = np.isfinite(lo) & np.isfinite(hi)
            mid = np.where(both, 0.5 * (np.where(both, lo, 0.0) + np.where(both, hi, 0.0)), 0.0)
            lo2, hi2 = lo + self.margin, hi - self.margin
            # a margin wider than the range stops at the middle
            lo = np.where(both, np.minimum(lo2, mid), lo2)
            hi = np.where(both, np.maximum(hi2, mid), hi2)
        g_dt = self.gain / ctx.params.dt
        v = self.velocity_scale * np.asarray(ctx.robot.velocity_limit)
        lb = np.maximum(-v, g_dt * (lo - ctx.q))  # -inf for an unbounded joint
        ub = np.minimum(v, g_dt * (hi - ctx.q))
        return np.minimum(lb, 0.0), np.maximum(ub, 0.0)

    def _repr_args(self) -> dict[str, object]:
        out = super()._repr_args()
        if self.margin:
            out["margin"] = self.margin
        if self.velocity_scale != 1.0:
            out["velocity_scale"] = self.velocity_scale
        return out

    def compile(self, robot: Robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form (:mod:`rcmarm.control.compiled`): gain, margin and velocity
        scale."""
        return "joint_limits", (self.gain, self.margin, self.velocity_scale), ()
