"""``spherical``: the spherical arm and wrist (joints 6–11) drive the end effector (eqs. 21–22)."""

from __future__ import annotations

from .base import ControlMode


class Spherical(ControlMode):
    name = "spherical"
    description = "J_rcm, joints 6-11 move, the Cartesian arm is held (eqs. 21-22)"

    def joints(self, robot):
        return self._arm(robot).spherical

    def frame(self, robot):
        return self._arm(robot).eef_frame

    def task(self, robot, X, X_ref, prm, feedforward=None):
        return self.pose_task(robot, X, X_ref, prm, self.frame(robot), self.joints(robot),
                              feedforward)

    def controls(self, robot):
        return self.pose_controls(robot, self.joints(robot))

    def compiled(self, robot):
        return len(self.joints(robot)) >= 6  # the compiled step's 6-D pose task
