"""``full``: all arm joints drive the end effector with J_all, minimum-norm rates (eq. 14)."""

from __future__ import annotations

from ...kinematics.arm_jacobians import arm_jacobian
from ..twist import twist_from_poses
from .base import ControlMode, ModeTask


class Full(ControlMode):
    name = "full"
    description = "J_all, all 11 joints, minimum-norm solution (the RCM is not held)"

    def joints(self, robot):
        arm = self._arm(robot)
        return (*arm.cartesian, *arm.spherical)

    def frame(self, robot):
        return self._arm(robot).eef_frame

    def task(self, robot, X, X_ref, prm):
        t, p_e, rv = twist_from_poses(X_ref, X[self.frame(robot)], prm)
        J = arm_jacobian(robot, X, "all", "geometric")
        return ModeTask(J, t, float(p_e @ p_e) ** 0.5, float(rv @ rv) ** 0.5)
