"""Robot models: URDF and dVRK DH parsing, the kinematic tree, joint coupling, arm descriptions,
the comparison of two models of one arm.

Plain data and its validation; no kinematics (:mod:`rcmarm.kinematics` computes on these) and
no :class:`rcmarm.Robot` (the facade above both, :mod:`rcmarm.robot`): :func:`compare_models`
fits two robots it is given through their public methods.
"""

from .arm import ArmDescription as ArmDescription
from .arm import RcmArm as RcmArm
from .arm import RcmCheck as RcmCheck
from .arm import resolve_arm as resolve_arm
from .compare import ModelComparison as ModelComparison
from .compare import compare_models as compare_models
from .coupling import Coupling as Coupling
from .coupling import LinearCoupling as LinearCoupling
from .dh import DhModel as DhModel
from .dh import read_dh as read_dh
from .loader import bundled_model_path as bundled_model_path
from .loader import bundled_models as bundled_models
from .loader import read_model as read_model
from .tree import KinematicTree as KinematicTree
from .urdf import Mimic as Mimic
from .urdf import RcmarmWarning as RcmarmWarning
from .urdf import parse_urdf as parse_urdf
from .urdf import parse_urdf_string as parse_urdf_string
