"""Robot models: URDF parsing, the kinematic tree, joint coupling, arm descriptions.

Plain data and its validation; no kinematics (:mod:`rcmarm.kinematics` computes on these) and
no :class:`rcmarm.Robot` (the facade above both, :mod:`rcmarm.robot`).
"""

from .arm import ArmDescription as ArmDescription
from .arm import RcmArm as RcmArm
from .arm import RcmCheck as RcmCheck
from .arm import resolve_arm as resolve_arm
from .coupling import Coupling as Coupling
from .loader import bundled_model_path as bundled_model_path
from .loader import read_model as read_model
from .tree import KinematicTree as KinematicTree
from .urdf import Mimic as Mimic
from .urdf import RcmarmWarning as RcmarmWarning
from .urdf import parse_urdf as parse_urdf
from .urdf import parse_urdf_string as parse_urdf_string
