"""``cartesian6``: joints 1–6 move the RCM frame to a target pose (J_car6, eq. 8)."""

from __future__ import annotations

import math

from ..controller import Controls
from ..twist import feedforward_twist, twist_from_poses
from .base import ControlMode, ModeTask


class Cartesian6(ControlMode):
    name = "cartesian6"
    description = "J_car6, joints 1-6 move the RCM frame (position and orientation)"

    def joints(self, robot):
        arm = self._arm(robot)
        return (*arm.cartesian, arm.roll)

    def frame(self, robot):
        return self._arm(robot).rcm_frame

    def task(self, robot, X, X_ref, prm, feedforward=None):
        arm = self._arm(robot)
        t, p_e, rv = twist_from_poses(X_ref, X[arm.rcm_frame], prm)
        t = feedforward_twist(t, feedforward, prm)
        # J_car6 (eq. 8) is written at p_car; the driven point is the RCM point.
        J = self.frame_jacobian(robot, X, arm.rcm_frame, self.joints(robot))
        return ModeTask(J, t, math.hypot(*p_e), math.hypot(*rv))  # no overflow (1e200 m)

    def controls(self, robot):
        return Controls(True, True, "the RCM frame's position and orientation")

    def compiled(self, robot):
        return True
