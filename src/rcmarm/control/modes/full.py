"""``full``: all arm joints drive the end effector with J_all, minimum-norm rates (eq. 14)."""

from __future__ import annotations

from .base import ControlMode


class Full(ControlMode):
    name = "full"
    description = "J_all, all 11 joints, minimum-norm solution (the RCM is not held)"

    def joints(self, robot):
        arm = self._arm(robot)
        return (*arm.cartesian, *arm.spherical)

    def frame(self, robot):
        return self._arm(robot).eef_frame

    def task(self, robot, X, X_ref, prm, feedforward=None):
        return self.pose_task(robot, X, X_ref, prm, self.frame(robot), self.joints(robot),
                              feedforward)

    def controls(self, robot):
        return self.pose_controls(robot, self.joints(robot))

    def compiled(self, robot):
        return len(self.joints(robot)) >= 6  # the compiled step's 6-D pose task
