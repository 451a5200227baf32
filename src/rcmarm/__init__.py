"""rcmarm: kinematics, control and simulation of surgical robot arms with a remote center of
motion (RCM).

>>> import rcmarm
>>> robot = rcmarm.load_robot()          # the bundled Arm V1.0
>>> X = robot.pose(robot.home, "Link13")  # 4×4 pose in the base frame
"""

from . import _core

# Without the built extension, the folder of its C sources (src/rcmarm/_core/, no __init__.py)
# imports as an empty namespace package: say what is missing instead of failing later.
if not hasattr(_core, "Model"):
    raise ImportError("rcmarm._core, the compiled core, is not built: run `pip install -e .` "
                      "(or `python setup.py build_ext --inplace`) in the source tree")

from ._version import __version__ as __version__
from .drive import Arm as Arm
from .drive import Server as Server
from .drive import connect as connect
from .exceptions import ArmDescriptionError as ArmDescriptionError
from .exceptions import ArmDisabled as ArmDisabled
from .exceptions import ArmFault as ArmFault
from .exceptions import ArmNotReady as ArmNotReady
from .exceptions import ArmOwned as ArmOwned
from .exceptions import BagError as BagError
from .exceptions import ConfigurationError as ConfigurationError
from .exceptions import ControlError as ControlError
from .exceptions import CouplingError as CouplingError
from .exceptions import DriveError as DriveError
from .exceptions import FrameNotFoundError as FrameNotFoundError
from .exceptions import InvalidArgumentError as InvalidArgumentError
from .exceptions import JointNotFoundError as JointNotFoundError
from .exceptions import MeshError as MeshError
from .exceptions import MissingDependencyError as MissingDependencyError
from .exceptions import ModelMismatchError as ModelMismatchError
from .exceptions import NotCompilable as NotCompilable
from .exceptions import OutputFolderError as OutputFolderError
from .exceptions import PlanError as PlanError
from .exceptions import PlantDiverged as PlantDiverged
from .exceptions import ProtocolError as ProtocolError
from .exceptions import RcmarmError as RcmarmError
from .exceptions import RcmarmWarning as RcmarmWarning
from .exceptions import RemoteError as RemoteError
from .exceptions import RerunError as RerunError
from .exceptions import SceneError as SceneError
from .exceptions import SlowPathWarning as SlowPathWarning
from .exceptions import StoreIntegrityError as StoreIntegrityError
from .exceptions import StudyError as StudyError
from .exceptions import TargetRefused as TargetRefused
from .exceptions import TeleopRefused as TeleopRefused
from .exceptions import UnknownChoiceError as UnknownChoiceError
from .exceptions import UnsupportedJointError as UnsupportedJointError
from .exceptions import URDFError as URDFError
from .exceptions import ViewerError as ViewerError
from .model import ArmDescription as ArmDescription
from .robot import Robot as Robot
from .robot import load_robot as load_robot
from .scene import Scene as Scene
from .scene import load_scene as load_scene
