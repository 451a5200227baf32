"""``spherical``: the spherical arm and wrist (joints 6–11) drive the end effector (eqs. 21–22)."""

from __future__ import annotations

import math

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
        f = self.frame(robot)
        t, p_e, rv = twist_from_poses(X_ref, X[f], prm)
        J = self.frame_jacobian(robot, X, f, self.joints(robot))  # J_rcm (eq. 13)
        return ModeTask(J, t, math.hypot(*p_e), math.hypot(*rv))  # no overflow (1e200 m)
