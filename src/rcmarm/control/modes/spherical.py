"""``spherical``: the spherical arm and wrist (joints 6–11) drive the end effector (eqs. 21–22)."""

from __future__ import annotations

from .base import EndEffectorMode


class Spherical(EndEffectorMode):
    name = "spherical"
    description = "J_rcm, joints 6-11 move, the Cartesian arm is held (eqs. 21-22)"

    def joints(self, robot):
        return self._arm(robot).spherical
