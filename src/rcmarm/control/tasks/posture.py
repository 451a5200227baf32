"""``posture``: joints toward a reference configuration (an objective)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...exceptions import ControlError
from .task import Task, _vector

if TYPE_CHECKING:
    from ...robot import Robot
    from .context import TaskContext

__all__ = ["Posture"]


class Posture(Task):
    """``q̇ = gain (q_ref − q)`` on all joints (or a subset): the gradient of
    ``w(q) = −½ gain |q − q_ref|²``.

    ``J`` is the identity (n, n), or its rows for ``joints``; ``e = q − q_ref`` [rad, m].

    Args:
        q_ref: reference configuration (n,); None for the robot's home.
        gain: [1/s].
        joints: actuated joint names (or indices) the task acts on; None for all.
        name: report label.
    """

    type_name = "posture"
    is_objective = True

    def __init__(self, q_ref: ArrayLike | None = None, gain: float = 1.0,
                 joints: Sequence[str | int] | None = None, name: str | None = None):
        super().__init__(gain, name)
        self.q_ref = None if q_ref is None else _vector("posture: q_ref", q_ref)
        if joints is not None and (isinstance(joints, (str, bytes)) or len(joints) == 0):
            raise ControlError("posture: joints must be a non-empty list of joint names")
        self.joints = None if joints is None else tuple(joints)

    def reference(self, robot: Robot) -> tuple[NDArray[np.float64], NDArray[np.intp] | None]:
        """``(q_ref (n,), rows)``: the reference configuration (q_ref, or the robot's home)
        and the actuated joint indices the task acts on (None: all). Raises
        :class:`ControlError` for a q_ref of the wrong size or an unknown joint."""
        if self.q_ref is not None and self.q_ref.size != robot.n:
            raise ControlError(f"posture: q_ref has {self.q_ref.size} values, the robot has "
                               f"{robot.n} joints")
        ref = robot.home if self.q_ref is None else self.q_ref
        if self.joints is None:
            return ref, None
        rows = [j if isinstance(j, int) else robot.joint_id(j) for j in self.joints]
        if any(not 0 <= r < robot.n for r in rows):
            raise ControlError(f"posture: joint index out of range in {self.joints}")
        return ref, np.array(rows, dtype=np.intp)

    def named_joints(self, robot: Robot) -> tuple[int, ...]:
        rows = self.reference(robot)[1]
        return () if rows is None else tuple(int(r) for r in rows)

    def prepare(self, robot: Robot, q: NDArray[np.float64]) -> None:
        self.reference(robot)  # checks q_ref and the joint names

    def error(self, ctx: TaskContext) -> NDArray[np.float64]:
        """``q − q_ref`` (n,) or its selected entries [rad, m]."""
        ref, rows = self.reference(ctx.robot)
        e = ctx.q - ref
        return e if rows is None else e[rows]

    def jacobian(self, ctx: TaskContext) -> NDArray[np.float64]:
        rows = self.reference(ctx.robot)[1]
        eye = np.eye(ctx.n)
        return eye if rows is None else eye[rows]

    def _repr_args(self) -> dict[str, object]:
        out = super()._repr_args()
        if self.q_ref is not None:
            out["q_ref"] = self.q_ref.tolist()
        if self.joints is not None:
            out["joints"] = list(self.joints)
        return out

    def compile(self, robot: Robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form (:mod:`rcmarm.control.compiled`): the gain and the
        reference configuration (:meth:`reference`), and the joint rows it acts on."""
        ref, rows = self.reference(robot)
        rows_ = tuple(range(robot.n)) if rows is None else tuple(int(r) for r in rows)
        return "posture", (self.gain, *np.asarray(ref, dtype=float).tolist()), rows_
