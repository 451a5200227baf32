"""Robot models: URDF parsing, joint coupling, arm descriptions."""

from .arm import ArmDescription as ArmDescription
from .coupling import Coupling as Coupling
from .loader import bundled_model_path as bundled_model_path
from .loader import load_robot as load_robot
from .robot import RcmArm as RcmArm
from .robot import RcmCheck as RcmCheck
from .robot import Robot as Robot
from .urdf import Mimic as Mimic
from .urdf import RcmarmWarning as RcmarmWarning
from .urdf import parse_urdf as parse_urdf
from .urdf import parse_urdf_string as parse_urdf_string
