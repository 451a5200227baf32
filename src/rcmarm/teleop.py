"""Teleoperation (``rcmarm.teleop.Teleop``): see :mod:`rcmarm.drive.teleop`."""

from .drive.teleop import Teleop as Teleop
from .drive.teleop import TeleopRefused as TeleopRefused
