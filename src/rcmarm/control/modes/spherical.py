"""``spherical``: the spherical arm and wrist (joints 6–11) drive the end effector (eqs. 21–22)."""

from __future__ import annotations

from ...kinematics.arm_jacobians import arm_jacobian
from ..twist import twist_from_poses
from .base import ControlMode, ModeTask


class Spherical(ControlMode):
    name = "spherical"
    description = "J_rcm, joints 6-11 move, the Cartesian arm is held (eqs. 21-22)"

    def joints(self, robot):
        return self._arm(robot).spherical

    def frame(self, robot):
        return self._arm(robot).eef_frame

    def task(self, robot, X, X_ref, prm):
        t, p_e, rv = twist_from_poses(X_ref, X[self.frame(robot)], prm)
        J = arm_jacobian(robot, X, "rcm", "geometric")
        return ModeTask(J, t, float(p_e @ p_e) ** 0.5, float(rv @ rv) ** 0.5)
