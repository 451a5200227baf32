"""``orientation``: the orientation of the end effector (3 rows, eqs. 18–19)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...exceptions import ControlError
from ...kinematics.so3 import is_rotation, log_so3
from ..twist import angular_velocity, with_feedforward
from .end_effector_pose import _frame
from .task import Task, _arm, _norm

if TYPE_CHECKING:
    from ...robot import Robot
    from .context import TaskContext

__all__ = ["EndEffectorOrientation"]


class EndEffectorOrientation(Task):
    """Drive a frame's orientation (the end effector's by default) to a target rotation.

    ``J`` (3, n) is the angular part of the frame's geometric Jacobian (base frame); the
    desired velocity is eq. 19's saturated ``ω`` on ``θ u = log(R_ref Rᵀ)`` (θ_eps, n_r,
    ω_max).

    Args:
        frame: frame name; None for the arm's ``eef_frame``.
        target: fixed target rotation (3, 3) or pose (4, 4) in the base frame; None follows
            the controller's target ``X_ref``.
        name: report label.
    """

    type_name = "orientation"
    tracks_target = True
    tracked = (False, True)

    def __init__(self, frame: str | None = None, target: ArrayLike | None = None,
                 name: str | None = None):
        super().__init__(1.0, name)
        self.frame = frame
        if target is not None:
            R = np.array(target, dtype=float)
            if R.shape == (4, 4):
                R = R[:3, :3]
            if R.shape != (3, 3) or not np.all(np.isfinite(R)) or not is_rotation(R):
                raise ControlError("orientation: target must be a rotation matrix (3x3) or a "
                                   "pose (4x4)")
            target = R
        self.target = target

    def prepare(self, robot: Robot, q: NDArray[np.float64]) -> None:
        if self.frame is not None:
            robot.frame_id(self.frame)

    def _R_ref(self, ctx: TaskContext) -> NDArray[np.float64]:
        return ctx.target()[:3, :3] if self.target is None else self.target

    def error(self, ctx: TaskContext) -> NDArray[np.float64]:
        """``log(R R_refᵀ)`` (3,) [rad], base frame."""
        return -log_so3(self._R_ref(ctx) @ ctx.X[_frame(ctx, self.frame), :3, :3].T)

    def jacobian(self, ctx: TaskContext) -> NDArray[np.float64]:
        return ctx.jacobian(_frame(ctx, self.frame))[3:]

    def velocity(self, ctx: TaskContext) -> NDArray[np.float64]:
        """Eq. 19's angular velocity (3,) [rad/s] (following the controller's target: with the
        angular part of the step's feedforward, saturated at ω_max)."""
        w = angular_velocity(-self.error(ctx), ctx.params)
        if self.target is None and ctx.feedforward is not None:
            w = with_feedforward(w, ctx.feedforward[3:], ctx.params.w_max)
        return w

    def reached(self, ctx: TaskContext) -> bool:
        """Within θ_eps of the target rotation (eq. 19)."""
        return bool(_norm(self.error(ctx)) < ctx.params.theta_eps)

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
        """The compiled core's form (:mod:`rcmarm.control.compiled`): the fixed target rotation
        (9 numbers, row-major; none to follow the controller's target) and the frame."""
        f = _arm(robot).eef_frame if self.frame is None else robot.frame_id(self.frame)
        target = () if self.target is None else tuple(np.asarray(self.target).ravel().tolist())
        return "orientation", target, (f,)
