"""Driving an arm: :class:`Arm` (a real-time control loop over a plant, with the CRTK command
names), smooth moves, the network server and its client (docs/drive.md)."""

from .arm import Arm as Arm
from .arm import Jaw as Jaw
from .arm import JointState as JointState
from .client import RemoteArm as RemoteArm
from .client import RemoteMoveHandle as RemoteMoveHandle
from .client import connect as connect
from .moves import MOVE_STATUSES as MOVE_STATUSES
from .moves import CartesianMove as CartesianMove
from .moves import JointMove as JointMove
from .moves import MoveHandle as MoveHandle
from .moves import MoveLimits as MoveLimits
from .server import DEFAULT_ADDRESS as DEFAULT_ADDRESS
from .server import Server as Server
from .teleop import Teleop as Teleop
from .teleop import TeleopRefused as TeleopRefused
from .timing import TimingStats as TimingStats
