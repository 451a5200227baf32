"""Kinematics: SO(3)/SE(3) helpers, forward kinematics, Jacobians."""

from . import se3 as se3
from . import so3 as so3
