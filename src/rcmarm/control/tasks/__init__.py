"""Tasks of a task-priority stack, registered by name (``TASKS``). A new task is one file.

Each task gives, at every control step, a Jacobian ``J`` (m, n) over all actuated joints
and a desired velocity ``t`` (m,) — or, for an inequality task, bounds — through
:meth:`Task.compute`, from a shared :class:`TaskContext` (one FK per step).
"""

from .arm_avoidance import ArmAvoidance as ArmAvoidance
from .context import TaskContext as TaskContext
from .context import frame_jacobian as frame_jacobian
from .end_effector_orientation import EndEffectorOrientation as EndEffectorOrientation
from .end_effector_pose import EndEffectorPose as EndEffectorPose
from .end_effector_position import EndEffectorPosition as EndEffectorPosition
from .forbidden_capsule import ForbiddenCapsule as ForbiddenCapsule
from .forbidden_convex import ForbiddenConvex as ForbiddenConvex
from .forbidden_halfspace import ForbiddenHalfspace as ForbiddenHalfspace
from .forbidden_mesh import ForbiddenMesh as ForbiddenMesh
from .forbidden_sphere import ForbiddenSphere as ForbiddenSphere
from .guidance_cone import GuidanceCone as GuidanceCone
from .guidance_line import GuidanceLine as GuidanceLine
from .guidance_mesh import GuidanceMesh as GuidanceMesh
from .guidance_plane import GuidancePlane as GuidancePlane
from .joint_limit_avoidance import JointLimitAvoidance as JointLimitAvoidance
from .joint_limits import JointLimits as JointLimits
from .manipulability import Manipulability as Manipulability
from .posture import Posture as Posture
from .rcm_pose import RcmPose as RcmPose
from .rcm_stationary import RcmStationary as RcmStationary
from .task import Task as Task
from .task import TaskTerms as TaskTerms
from .workspace_box import WorkspaceBox as WorkspaceBox
from .workspace_ellipsoid import WorkspaceEllipsoid as WorkspaceEllipsoid

TASKS: dict[str, type[Task]] = {c.type_name: c for c in (
    EndEffectorPose, EndEffectorPosition, EndEffectorOrientation, RcmStationary, RcmPose,
    JointLimits, Posture, Manipulability, JointLimitAvoidance,
    # the safety tasks (docs/safety.md)
    ForbiddenHalfspace, ForbiddenSphere, ForbiddenCapsule, ForbiddenConvex, ForbiddenMesh,
    GuidanceLine, GuidancePlane, GuidanceCone, GuidanceMesh, WorkspaceBox, WorkspaceEllipsoid,
    ArmAvoidance)}
