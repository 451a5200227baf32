"""Control modes: which joints move, which frame is driven, and the task Jacobian."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ...exceptions import ArmDescriptionError
from ...kinematics.jacobian import frame_jacobian as _frame_jacobian
from ..controller import Controls
from ..params import ResolvedRatesParams
from ..twist import angular_velocity, feedforward_twist, twist_from_poses, with_feedforward

if TYPE_CHECKING:
    from ...robot import Robot

__all__ = ["ControlMode", "ModeTask"]


class ModeTask(NamedTuple):
    """One step's task: ``J q̇_joints = t``."""

    J: NDArray[np.float64]  # (m, k) over the mode's joints
    t: NDArray[np.float64]  # (m,) desired task velocity (the saturated twist, eqs. 17–20)
    position_error: float  # [m]
    orientation_error: float  # [rad]


class ControlMode(ABC):
    """A control mode of the document. Subclasses set ``name`` and implement three methods."""

    name: str = ""
    description: str = ""

    @staticmethod
    def _arm(robot: Robot):
        if robot.arm is None:
            raise ArmDescriptionError("control modes need an arm description (load the arm "
                                      "from its TOML)")
        return robot.arm

    @abstractmethod
    def joints(self, robot: Robot) -> tuple[int, ...]:
        """Actuated joint indices the mode moves; the others are held."""

    @abstractmethod
    def frame(self, robot: Robot) -> int:
        """Index of the frame whose pose the target gives."""

    @abstractmethod
    def task(self, robot: Robot, X: NDArray[np.float64], X_ref: NDArray[np.float64],
             prm: ResolvedRatesParams, feedforward: NDArray[np.float64] | None = None
             ) -> ModeTask:
        """The task at poses ``X`` (n_frames, 4, 4) for the target pose ``X_ref`` (4, 4);
        ``feedforward`` (6,) ``[v; ω]`` the target's velocity (base frame), added to the
        proportional twist then saturated (:func:`~rcmarm.control.twist.with_feedforward`).
        A mode whose ``task`` takes no ``feedforward`` still runs without one."""

    def controls(self, robot: Robot) -> Controls:
        """What the mode drives to the target (default: the frame's full pose)."""
        return Controls()

    def compiled(self, robot: Robot) -> bool:
        """Does the compiled resolved-rates step implement this mode on ``robot``?"""
        return False

    @staticmethod
    def pose_task(robot: Robot, X: NDArray[np.float64], X_ref: NDArray[np.float64],
                  prm: ResolvedRatesParams, frame: int, joints: tuple[int, ...],
                  feedforward: NDArray[np.float64] | None = None) -> ModeTask:
        """The end effector's task over ``joints``: its full pose (eqs. 16–20) with six joints
        or more; with four or five (an endoscope arm: yaw, pitch, insertion, roll), the
        position and the roll about the instrument axis z, rows ``[v; zᵀω]``, the other
        orientation components free; with three, the position only. The task's errors are
        those of the controlled components. ``feedforward`` (6,) is added to the twist of
        the controlled components (each part then saturated at v_max / ω_max)."""
        t, p_e, rv = twist_from_poses(X_ref, X[frame], prm)
        t = feedforward_twist(t, feedforward, prm)
        J = ControlMode.frame_jacobian(robot, X, frame, joints)  # J_rcm, J_all (eqs. 13-14)
        if len(joints) >= 6:
            return ModeTask(J, t, math.hypot(*p_e), math.hypot(*rv))  # no overflow (1e200 m)
        if len(joints) <= 3:
            return ModeTask(J[:3], t[:3], math.hypot(*p_e), 0.0)
        arm = ControlMode._arm(robot)
        z = arm.instrument_lines(X)[1]  # the instrument (scope) axis, base frame
        e_roll = float(rv @ z)  # the rotation error about it [rad]
        w = angular_velocity(e_roll * z, prm)  # eq. 19 on that component
        if feedforward is not None:  # the reference's roll rate about z
            w = with_feedforward(w, (feedforward[3:] @ z) * z, prm.w_max)
        return ModeTask(np.vstack([J[:3], z @ J[3:]]), np.concatenate([t[:3], [w @ z]]),
                        math.hypot(*p_e), abs(e_roll))

    @staticmethod
    def pose_controls(robot: Robot, joints: tuple[int, ...]) -> Controls:
        """What :meth:`pose_task` controls with ``joints``."""
        if len(joints) >= 6:
            return Controls()
        if len(joints) <= 3:
            return Controls(True, False, f"the tip position ({len(joints)} joints hold no "
                                         "orientation)")
        return Controls(True, True, f"the tip position and the roll about the instrument axis "
                                    f"(the other orientation components are free: "
                                    f"{len(joints)} joints)")

    @staticmethod
    def frame_jacobian(robot: Robot, X: NDArray[np.float64], frame: int,
                       joints: tuple[int, ...]) -> NDArray[np.float64]:
        """(6, k) geometric Jacobian of ``frame``'s origin over ``joints`` at poses X.

        The exact (FK) Jacobian ``J_urdf A``; for a true RCM arm it equals the document's
        geometric J_rcm / J_car (eqs. 7–14, tested to 1e-12) and it stays exact for arms whose
        RCM is only approximate.
        """
        return _frame_jacobian(robot.tree, robot.coupling, X, frame)[:, list(joints)]

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class EndEffectorMode(ControlMode):
    """A mode whose joints (:meth:`joints`) drive the end effector's pose (:meth:`pose_task`):
    ``spherical`` and ``full`` differ only in those joints."""

    def frame(self, robot: Robot) -> int:
        return self._arm(robot).eef_frame

    def task(self, robot: Robot, X: NDArray[np.float64], X_ref: NDArray[np.float64],
             prm: ResolvedRatesParams, feedforward: NDArray[np.float64] | None = None
             ) -> ModeTask:
        return self.pose_task(robot, X, X_ref, prm, self.frame(robot), self.joints(robot),
                              feedforward)

    def controls(self, robot: Robot) -> Controls:
        return self.pose_controls(robot, self.joints(robot))

    def compiled(self, robot: Robot) -> bool:
        return len(self.joints(robot)) >= 6  # the compiled step's 6-D pose task
