"""``cartesian6``: joints 1–6 move the RCM frame to a target pose (J_car6, eq. 8)."""

from __future__ import annotations

import numpy as np

from ...kinematics.arm_jacobians import arm_jacobian
from ..twist import twist_from_poses
from .base import ControlMode, ModeTask


class Cartesian6(ControlMode):
    name = "cartesian6"
    description = "J_car6, joints 1-6 move the RCM frame (position and orientation)"

    def joints(self, robot):
        arm = self._arm(robot)
        return (*arm.cartesian, arm.roll)

    def frame(self, robot):
        return self._arm(robot).rcm_frame

    def task(self, robot, X, X_ref, prm):
        arm = self._arm(robot)
        t, p_e, rv = twist_from_poses(X_ref, X[arm.rcm_frame], prm)
        J = arm_jacobian(robot, X, "car6", "geometric")
        # J_car6 is written at p_car (eq. 8); the driven point is the RCM: v += ω × r.
        r = X[arm.rcm_frame, :3, 3] - X[arm.car_frame, :3, 3]
        J = J.copy()
        J[:3] += np.cross(J[3:].T, r).T
        return ModeTask(J, t, float(p_e @ p_e) ** 0.5, float(rv @ rv) ** 0.5)
