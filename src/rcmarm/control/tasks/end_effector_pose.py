"""``pose``: the end-effector pose, with the document's saturated twist (eqs. 16–20)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...kinematics.se3 import pose_error
from .task import Task, _arm, _norm, _pose_or_none

if TYPE_CHECKING:
    from ...robot import Robot
    from .context import TaskContext

__all__ = ["EndEffectorPose"]


def _frame(ctx: TaskContext, frame: str | None) -> int:
    """Index of ``frame`` (name) or of the arm's end-effector frame."""
    return ctx.arm.eef_frame if frame is None else ctx.robot.frame_id(frame)


class EndEffectorPose(Task):
    """Drive a frame (the end effector by default) to a target pose: 6 rows ``[v; ω]``.

    ``J`` is the frame's geometric Jacobian (6, n) at its origin, base frame; the desired
    velocity is the document's twist ``t = [v; ω]`` (eqs. 16–20): zero inside p_eps/θ_eps,
    proportional in the slow-down zones, saturated at v_max/ω_max (the controller's
    :class:`ResolvedRatesParams`). ``gain`` is unused (the zones set the convergence).

    Args:
        frame: frame name; None for the arm's ``eef_frame``.
        target: fixed target pose (4, 4) in the base frame; None follows the controller's
            target ``X_ref``.
        name: report label.
    """

    type_name = "pose"
    tracks_target = True
    tracked = (True, True)

    def __init__(self, frame: str | None = None, target: ArrayLike | None = None,
                 name: str | None = None):
        super().__init__(1.0, name)
        self.frame = frame
        self.target = _pose_or_none(f"{self.type_name}: target", target)

    def prepare(self, robot: Robot, q: NDArray[np.float64]) -> None:
        if self.frame is not None:
            robot.frame_id(self.frame)  # FrameNotFoundError listing the valid names

    def _X_ref(self, ctx: TaskContext) -> NDArray[np.float64]:
        return ctx.target() if self.target is None else self.target

    def error(self, ctx: TaskContext) -> NDArray[np.float64]:
        """``[p − p_ref; log(R R_refᵀ)]`` (6,) [m, rad], base frame."""
        return -pose_error(self._X_ref(ctx), ctx.X[_frame(ctx, self.frame)])

    def jacobian(self, ctx: TaskContext) -> NDArray[np.float64]:
        return ctx.jacobian(_frame(ctx, self.frame))

    def velocity(self, ctx: TaskContext) -> NDArray[np.float64]:
        """The saturated twist (6,) [m/s, rad/s] of eqs. 17–20 (following the controller's
        target: with the step's feedforward, :meth:`TaskContext.feedforward_twist`)."""
        t = ctx.twist(_frame(ctx, self.frame), self._X_ref(ctx))[0]
        return ctx.feedforward_twist(t) if self.target is None else t

    def reached(self, ctx: TaskContext) -> bool:
        """Within p_eps and θ_eps of the target (eqs. 17, 19)."""
        _, p_e, rv = ctx.twist(_frame(ctx, self.frame), self._X_ref(ctx))
        prm = ctx.params
        return bool(_norm(p_e) < prm.p_eps and _norm(rv) < prm.theta_eps)

    def _repr_args(self) -> dict[str, object]:
        out: dict[str, object] = {}
        if self.frame is not None:
            out["frame"] = self.frame
        if self.target is not None:
            out["target"] = "fixed"
        if self.name != self.type_name:
            out["name"] = self.name
        return out

    def compile(self, robot: Robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form (:mod:`rcmarm.control.compiled`): the fixed target (16
        numbers, row-major; none to follow the controller's target) and the frame."""
        f = _arm(robot).eef_frame if self.frame is None else robot.frame_id(self.frame)
        target = () if self.target is None else tuple(self.target.ravel().tolist())
        return "pose", target, (f,)
