"""``position``: the position of a point of the end effector (3 rows, eq. 17)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...exceptions import ControlError
from ..twist import linear_velocity, with_feedforward
from .end_effector_pose import _frame
from .task import Task, _arm, _norm, _vector

if TYPE_CHECKING:
    from ...robot import Robot
    from .context import TaskContext

__all__ = ["EndEffectorPosition"]


class EndEffectorPosition(Task):
    """Drive a point fixed to a frame (the end-effector origin by default) to a position.

    ``J`` (3, n) is the linear part of the point's geometric Jacobian (base frame); the
    desired velocity is eq. 17's saturated ``v`` (p_eps, n_t, v_max).

    Args:
        frame: frame name; None for the arm's ``eef_frame``.
        point: the point in the frame's coordinates (3,) [m]; None for the frame origin.
        target: fixed target position (3,) [m] or pose (4, 4) (its translation) in the base
            frame; None follows the translation of the controller's target ``X_ref``.
        name: report label.
    """

    type_name = "position"
    tracks_target = True
    tracked = (True, False)

    def __init__(self, frame: str | None = None, point: ArrayLike | None = None,
                 target: ArrayLike | None = None, name: str | None = None):
        super().__init__(1.0, name)
        self.frame = frame
        self.point = None if point is None else _vector(f"{self.type_name}: point", point, 3)
        if target is not None:
            a = np.asarray(target, dtype=float)
            if a.shape == (4, 4):
                a = a[:3, 3]
            target = _vector(f"{self.type_name}: target", a, 3)
        self.target = target

    def prepare(self, robot: Robot, q: NDArray[np.float64]) -> None:
        if self.frame is not None:
            robot.frame_id(self.frame)

    def _p(self, ctx: TaskContext) -> NDArray[np.float64]:
        """The point in the base frame (3,) [m]."""
        X = ctx.X[_frame(ctx, self.frame)]
        return X[:3, 3] if self.point is None else X[:3, :3] @ self.point + X[:3, 3]

    def _p_ref(self, ctx: TaskContext) -> NDArray[np.float64]:
        if self.target is not None:
            return self.target
        X_ref = ctx.target()
        if X_ref.shape != (4, 4):
            raise ControlError("position: the controller's target must be a 4x4 pose")
        return X_ref[:3, 3]

    def error(self, ctx: TaskContext) -> NDArray[np.float64]:
        """``p − p_ref`` (3,) [m], base frame."""
        return self._p(ctx) - self._p_ref(ctx)

    def jacobian(self, ctx: TaskContext) -> NDArray[np.float64]:
        f = _frame(ctx, self.frame)
        p = None if self.point is None else self._p(ctx)
        return ctx.jacobian(f, p)[:3]

    def velocity(self, ctx: TaskContext) -> NDArray[np.float64]:
        """Eq. 17's linear velocity (3,) [m/s] (following the controller's target: with the
        linear part of the step's feedforward, saturated at v_max)."""
        v = linear_velocity(-self.error(ctx), ctx.params)
        if self.target is None and ctx.feedforward is not None:
            v = with_feedforward(v, ctx.feedforward[:3], ctx.params.v_max)
        return v

    def reached(self, ctx: TaskContext) -> bool:
        """Within p_eps of the target position (eq. 17)."""
        return bool(_norm(self.error(ctx)) < ctx.params.p_eps)

    def _repr_args(self) -> dict[str, object]:
        out: dict[str, object] = {}
        if self.frame is not None:
            out["frame"] = self.frame
        if self.point is not None:
            out["point"] = self.point.tolist()
        if self.target is not None:
            out["target"] = self.target.tolist()
        if self.name != self.type_name:
            out["name"] = self.name
        return out

    def compile(self, robot: Robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form (:mod:`rcmarm.control.compiled`): the point and the fixed
        target (3 numbers each, zeros when absent); the frame and whether each is given."""
        f = _arm(robot).eef_frame if self.frame is None else robot.frame_id(self.frame)
        point = (0.0,) * 3 if self.point is None else tuple(self.point.tolist())
        target = (0.0,) * 3 if self.target is None else tuple(self.target.tolist())
        return ("position", (*point, *target),
                (f, int(self.point is not None), int(self.target is not None)))
