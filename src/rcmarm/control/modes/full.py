"""``full``: all arm joints drive the end effector with J_all, minimum-norm rates (eq. 14)."""

from __future__ import annotations

from .base import EndEffectorMode


class Full(EndEffectorMode):
    name = "full"
    description = "J_all, all 11 joints, minimum-norm solution (the RCM is not held)"

    def joints(self, robot):
        arm = self._arm(robot)
        return (*arm.cartesian, *arm.spherical)
