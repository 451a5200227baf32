"""``rcm_pose``: move the RCM frame to a pose (6 rows), for Cartesian set-up moves."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...kinematics.se3 import pose_error
from .task import Task, _arm, _norm, _pose_or_none

if TYPE_CHECKING:
    from ...robot import Robot
    from .context import TaskContext

__all__ = ["RcmPose"]


class RcmPose(Task):
    """Drive the arm's ``rcm`` frame to a target pose: 6 rows ``[v; ω]``.

    ``J`` (6, n) is the ``rcm`` frame's geometric Jacobian (base frame; on a true RCM arm
    only the Cartesian joints and the roll joint move it, as J_car6 shifted to the RCM,
    eq. 8); the desired velocity is the saturated twist of eqs. 16–20.

    Args:
        target: target pose (4, 4) of the RCM frame in the base frame; None follows the
            controller's target ``X_ref``.
        name: report label.
    """

    type_name = "rcm_pose"
    tracks_target = True
    tracked = (True, True)

    def __init__(self, target: ArrayLike | None = None, name: str | None = None):
        super().__init__(1.0, name)
        self.target = _pose_or_none("rcm_pose: target", target)

    def _X_ref(self, ctx: TaskContext) -> NDArray[np.float64]:
        return ctx.target() if self.target is None else self.target

    def error(self, ctx: TaskContext) -> NDArray[np.float64]:
        """``[p − p_ref; log(R R_refᵀ)]`` (6,) [m, rad] of the RCM frame."""
        return -pose_error(self._X_ref(ctx), ctx.X[ctx.arm.rcm_frame])

    def jacobian(self, ctx: TaskContext) -> NDArray[np.float64]:
        return ctx.jacobian(ctx.arm.rcm_frame)

    def velocity(self, ctx: TaskContext) -> NDArray[np.float64]:
        """The saturated twist (6,) [m/s, rad/s] of eqs. 17–20 (following the controller's
        target: with the step's feedforward)."""
        t = ctx.twist(ctx.arm.rcm_frame, self._X_ref(ctx))[0]
        return ctx.feedforward_twist(t) if self.target is None else t

    def reached(self, ctx: TaskContext) -> bool:
        """Within p_eps and θ_eps of the target (eqs. 17, 19)."""
        _, p_e, rv = ctx.twist(ctx.arm.rcm_frame, self._X_ref(ctx))
        prm = ctx.params
        return bool(_norm(p_e) < prm.p_eps and _norm(rv) < prm.theta_eps)

    def _repr_args(self) -> dict[str, object]:
        out: dict[str, object] = {}
        if self.target is not None:
            out["target"] = "fixed"
        if self.name != self.type_name:
            out["name"] = self.name
        return out

    def compile(self, robot: Robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form (:mod:`rcmarm.control.compiled`): the pose task's C
        function on the RCM frame, with the fixed target (16 numbers, row-major) or none."""
        target = () if self.target is None else tuple(self.target.ravel().tolist())
        return "pose", target, (_arm(robot).rcm_frame,)
