"""``cartesian5``: joints 1–5 move the RCM point and the roll-axis direction (J_car5, eq. 7).

Five joints give five task coordinates: the RCM position (3) and the direction of the roll
axis (2; a rotation about the axis itself is not controlled). The target is an RCM pose;
the roll-axis direction it asks for is the axis as the target frame would carry it.
"""

from __future__ import annotations

import math

import numpy as np

from ... import _core
from ..controller import Controls
from ..twist import angular_velocity, linear_velocity, with_feedforward
from .base import ControlMode, ModeTask


def _perp_basis(z: np.ndarray) -> np.ndarray:
    """(2, 3): two unit vectors orthogonal to the unit vector z and to each other."""
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(z, a)
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(z, e1)])


class Cartesian5(ControlMode):
    name = "cartesian5"
    description = "J_car5, joints 1-5 move the RCM point and the roll-axis direction"

    def joints(self, robot):
        return self._arm(robot).cartesian

    def frame(self, robot):
        return self._arm(robot).rcm_frame

    def task(self, robot, X, X_ref, prm, feedforward=None):
        arm = self._arm(robot)
        X_rcm, X_car = X[arm.rcm_frame], X[arm.car_frame]
        z = X_car[:3, :3] @ arm.roll_axis  # roll axis, base frame
        z_ref = X_ref[:3, :3] @ (X_rcm[:3, :3].T @ z)  # the same axis carried by the target
        c = np.cross(z, z_ref)
        theta = float(np.arctan2(np.linalg.norm(c), z @ z_ref))
        nc = float(np.linalg.norm(c))
        if nc > _core.CONSTANTS["parallel"]:  # as the compiled step
            rv = theta * c / nc
        elif theta > 1.0:  # opposite directions: any axis orthogonal to z
            rv = theta * _perp_basis(z)[0]
        else:
            rv = np.zeros(3)
        p_e = X_ref[:3, 3] - X_rcm[:3, 3]
        v, w = linear_velocity(p_e, prm), angular_velocity(rv, prm)
        if feedforward is not None:  # the RCM frame's velocity; ω then projected as w is
            v = with_feedforward(v, feedforward[:3], prm.v_max)
            w = with_feedforward(w, feedforward[3:], prm.w_max)
        # J_car5 (eq. 7) moved from p_car to the RCM point; the angular rows projected on the
        # plane normal to the roll axis (the rates that tilt it).
        J = self.frame_jacobian(robot, X, arm.rcm_frame, self.joints(robot))
        E = _perp_basis(z)
        return ModeTask(np.vstack([J[:3], E @ J[3:]]), np.concatenate([v, E @ w]),
                        math.hypot(*p_e), theta)

    def controls(self, robot):
        return Controls(True, True, "the RCM position and the roll-axis direction")

    def compiled(self, robot):
        return True
