"""The state every task reads during one control step: one FK, Jacobians on demand.

A :class:`TaskContext` is built once per control step by the controller. Tasks read the
configuration, the poses of all frames (one FK), the controller's target and parameters, and
ask for frame Jacobians (``Robot.jacobian``), cached for the step.
:func:`frame_jacobian` computes the same Jacobian from poses already computed, in numpy.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ...exceptions import ArmDescriptionError, ControlError
from ...kinematics import jacobian as _jac
from ..params import ResolvedRatesParams
from ..twist import feedforward_twist, twist_from_poses

if TYPE_CHECKING:
    from ...model.arm import RcmArm
    from ...robot import Robot
    from .task import Task

__all__ = ["TaskContext", "frame_jacobian"]


def frame_jacobian(robot: Robot, X: NDArray[np.float64], frame: int,
                   point: NDArray[np.float64] | None = None,
                   axes: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
                   ) -> NDArray[np.float64]:
    """Geometric Jacobian (6, n) over the actuated joints, base frame, rows ``[v; ω]``.

    The same quantity as :meth:`rcmarm.Robot.jacobian` (``J_urdf A``), computed from the
    poses ``X`` (n_frames, 4, 4) of an FK already done, in one vectorized pass: the robot's
    :func:`rcmarm.kinematics.jacobian.frame_jacobian`.

    Args:
        robot: the robot.
        X: poses of every frame in the base frame at the current configuration.
        frame: frame index; ``v`` is the velocity of a point fixed to this frame.
        point: that point in base-frame coordinates [m] (3,); None for the frame origin.
        axes: ``joint_axes(tree, X)`` if already computed (base-frame joint axes and origins).
    """
    return _jac.frame_jacobian(robot.tree, robot.coupling, X, frame, point, axes)


class TaskContext:
    """What the tasks of one control step read. Built by the controller, read-only for tasks.

    Attributes:
        robot: the robot (with an arm description for the RCM and end-effector tasks).
        q: configuration (n,) [rad, m].
        X: poses of every frame in the base frame (n_frames, 4, 4), ``X[i] = X_base_i``.
        X_ref: the controller's target pose (4, 4) of the end effector (base frame), or None.
        params: the controller's :class:`ResolvedRatesParams` (Δt, v_max, ω_max, ε's).
        lower, upper: effective position limits (n,) [rad, m] at this step (the URDF limits
            and the minimum insertion depth).
        states: the run's state of each task by name (:meth:`Task.prepare`), held by the
            controller; read with :meth:`state`.
        feedforward: the target's velocity (6,) ``[v; ω]`` [m/s, rad/s], base frame, or
            None: the tasks that follow the controller's target add it to their velocity
            (:meth:`feedforward_twist`).
    """

    def __init__(self, robot: Robot, q: NDArray[np.float64], X: NDArray[np.float64],
                 params: ResolvedRatesParams, X_ref: NDArray[np.float64] | None = None,
                 lower: NDArray[np.float64] | None = None,
                 upper: NDArray[np.float64] | None = None,
                 states: Mapping[str, Any] | None = None,
                 feedforward: NDArray[np.float64] | None = None):
        self.robot = robot
        self.feedforward = feedforward
        self.states = {} if states is None else states
        self.q = q
        self.X = X
        self.params = params
        self.X_ref = X_ref
        self.lower = np.asarray(robot.lower) if lower is None else lower
        self.upper = np.asarray(robot.upper) if upper is None else upper
        self._jac: dict[tuple, NDArray[np.float64]] = {}
        self._twist: dict[tuple[int, int], tuple] = {}
        #: per-step values a task computes once and reads several times (its distances)
        self.cache: dict[tuple, tuple] = {}

    @property
    def n(self) -> int:
        """Number of actuated joints (columns of every task Jacobian)."""
        return self.robot.n

    @property
    def arm(self) -> RcmArm:
        """The robot's RCM arm parts (raises if the robot has no arm description)."""
        if self.robot.arm is None:
            raise ArmDescriptionError("task-priority control needs an arm description (load "
                                      "the arm from its TOML)")
        return self.robot.arm

    def state(self, task: Task) -> Any:
        """The run's state of ``task`` (:meth:`Task.prepare`); a task the controller did not
        prepare (e.g. used on its own) is prepared at this step's configuration."""
        if task.name in self.states:
            return self.states[task.name]
        return task.prepare(self.robot, self.q)

    def target(self) -> NDArray[np.float64]:
        """The controller's target pose (4, 4); raises if the step was given none."""
        if self.X_ref is None:
            raise ControlError("this task follows the controller's target, but the step was "
                               "given none")
        return self.X_ref

    def twist(self, frame: int, X_ref: NDArray[np.float64]
              ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """The document's saturated twist toward ``X_ref`` (4, 4) of ``frame`` (eqs. 16–20):
        ``(t (6,), p_e (3,) [m], θu (3,) [rad])`` as :func:`twist_from_poses`, cached for
        the step (the pose task and the controller's report share it)."""
        key = (frame, id(X_ref))
        out = self._twist.get(key)
        if out is None or out[0] is not X_ref:
            out = (X_ref, *twist_from_poses(X_ref, self.X[frame], self.params))
            self._twist[key] = out
        return out[1], out[2], out[3]

    def feedforward_twist(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """A 6-row twist toward the controller's target with the step's feedforward added
        (each part saturated at v_max / ω_max; :func:`~rcmarm.control.twist.feedforward_twist`);
        ``t`` itself without one."""
        return feedforward_twist(t, self.feedforward, self.params)

    def jacobian(self, frame: int, point: NDArray[np.float64] | None = None
                 ) -> NDArray[np.float64]:
        """(6, n) geometric Jacobian, base frame, rows ``[v; ω]``; ``v`` of ``point``
        (base-frame coordinates [m], fixed to ``frame``) or of the frame origin. Cached for
        the step: do not modify the returned array."""
        key = (frame, None if point is None else point.tobytes())
        J = self._jac.get(key)
        if J is None:
            if point is None:
                J = self.robot.jacobian(self.q, frame)
            else:  # Robot.jacobian takes the point in the frame's own coordinates
                Xf = self.X[frame]
                J = self.robot.jacobian(self.q, frame, Xf[:3, :3].T @ (point - Xf[:3, 3]))
            J.setflags(write=False)
            self._jac[key] = J
        return J
