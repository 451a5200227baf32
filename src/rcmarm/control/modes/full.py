"""``full``: all arm joints drive the end effector with J_all, minimum-norm rates (eq. 14)."""

from __future__ import annotations

import math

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
        f = self.frame(robot)
        t, p_e, rv = twist_from_poses(X_ref, X[f], prm)
        J = self.frame_jacobian(robot, X, f, self.joints(robot))  # J_all (eq. 14)
        return ModeTask(J, t, math.hypot(*p_e), math.hypot(*rv))  # no overflow (1e200 m)
