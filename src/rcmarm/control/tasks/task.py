"""The task base class: a task implements its error and Jacobian; the base makes solver terms.

A task of a task-priority stack is one row block of ``J q̇ = t``:

- an **equality** task has a Jacobian ``J`` (m, n) over all actuated joints and a desired
  task velocity ``t`` (m,). By default ``t = −gain · e`` with ``e`` the task error (current
  minus desired, in task coordinates), a first-order convergence of the error; tasks with
  the document's saturation zones (eqs. 17–20) override :meth:`Task.velocity`.
- an **inequality** task gives bounds ``lower ≤ J q̇ ≤ upper`` (here on the joint rates) and
  is enforced at every priority level as a hard constraint, whatever its place in the stack.
- a **prioritized inequality** (``kind = LEVEL_INEQUALITY``: the safety tasks of
  :mod:`rcmarm.control.tasks.fixture`) gives bounds ``lower ≤ J q̇ ≤ upper`` on its own rows
  and holds them *at its place in the stack*: the levels above may override it, the levels
  below cannot. The controller activates a row (as the equality ``J_i q̇ = bound``) only when
  the solution would leave the bound (docs/safety.md).
- an **objective** is an equality task with ``J = I`` whose velocity is the gradient of a
  scalar criterion (joint-limit distance, manipulability, posture): the document's ``q̇₀``.

Conventions (docs/conventions.md): base frame, rows ``[v; ω]``, SI units; ``n`` = number of
actuated joints, ``m`` = task dimension.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ...exceptions import ArmDescriptionError, ControlError
from ...kinematics.so3 import is_rotation
from ..frozen import Immutable

if TYPE_CHECKING:
    from ...model.arm import RcmArm
    from ...robot import Robot
    from .context import TaskContext

__all__ = ["Task", "TaskTerms", "EQUALITY", "INEQUALITY", "LEVEL_INEQUALITY"]

EQUALITY, INEQUALITY, LEVEL_INEQUALITY = "equality", "inequality", "level_inequality"


class TaskTerms(NamedTuple):
    """One task's solver terms at one step.

    ``J`` (m, n) over all actuated joints; ``t`` (m,) the desired task velocity (equality
    tasks; zeros for an inequality task); ``lower``/``upper`` (m,) bounds on ``J q̇``
    (inequality tasks; None otherwise).
    """

    J: NDArray[np.float64]
    t: NDArray[np.float64]
    lower: NDArray[np.float64] | None = None
    upper: NDArray[np.float64] | None = None


class Task(Immutable, ABC):
    """Base of every task. Subclasses set ``type_name`` and implement :meth:`error` and
    :meth:`jacobian`; most need nothing else.

    A task is an immutable value: its parameters are fixed when it is built (assigning an
    attribute raises :class:`ControlError`); :meth:`replace` makes a changed copy. What a run
    changes (e.g. the RCM task's incision point) is the run's *state*, returned by
    :meth:`prepare` and held by the controller, never stored on the task. So nothing a
    controller compiled from a task can go stale.

    Args:
        gain: convergence gain [1/s] of ``t = −gain · e`` (0 disables the feedback).
        name: label used in reports and logs (defaults to ``type_name``).
    """

    #: registry key (``TASKS[type_name]``) and default label.
    type_name: ClassVar[str] = ""
    #: ``equality``, ``inequality`` (joint-rate bounds at every level) or
    #: ``level_inequality`` (bounds on ``J q̇`` at the task's level); a class may set it per
    #: instance (a guidance task with a tolerance is an inequality, without one an equality).
    kind: str = EQUALITY
    #: True for tasks that follow the controller's target (a step converges when all are met).
    tracks_target: ClassVar[bool] = False
    #: True for objectives (``J = I``, ``t = gain ∇w``): the document's ``q̇₀``.
    is_objective: ClassVar[bool] = False
    #: For a task that follows the target: does it drive (position, orientation) there?
    tracked: ClassVar[tuple[bool, bool]] = (False, False)

    def __init__(self, gain: float = 1.0, name: str | None = None):
        gain = _number("gain", gain)
        if gain < 0:
            raise ControlError(f"{self.type_name}: gain must be >= 0, got {gain}")
        if name is not None and (not isinstance(name, str) or not name):
            raise ControlError(f"{self.type_name}: name must be a non-empty string")
        self.gain = gain
        self.name = name or self.type_name

    # ---------------------------------------------------------------- to implement
    @abstractmethod
    def error(self, ctx: TaskContext) -> NDArray[np.float64]:
        """Task error ``e`` (m,) in task units: current minus desired."""

    @abstractmethod
    def jacobian(self, ctx: TaskContext) -> NDArray[np.float64]:
        """Task Jacobian (m, n) over all actuated joints: ``ė = J q̇``."""

    # ---------------------------------------------------------------- provided
    def velocity(self, ctx: TaskContext) -> NDArray[np.float64]:
        """Desired task velocity ``t`` (m,): ``−gain · e`` unless overridden."""
        return -self.gain * self.error(ctx)

    def reached(self, ctx: TaskContext) -> bool:
        """For a task that follows the target: is it met (within the controller's p_eps /
        θ_eps)? A step converges when every such task is. Default: its velocity is zero."""
        return not np.any(self.velocity(ctx))

    def bounds(self, ctx: TaskContext
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """Bounds ``(lower, upper)`` (m,) on ``J q̇`` for an inequality task, else None."""
        return None

    def prepare(self, robot: Robot, q: NDArray[np.float64]) -> Any:
        """Called when a run starts at configuration ``q`` (n,): checks the task against the
        robot (frame and joint names) and returns the run's state (None for a stateless
        task; the RCM task returns its incision point). The controller keeps it and hands
        it back through :meth:`TaskContext.state`."""
        return None

    def named_joints(self, robot: Robot) -> tuple[int, ...]:
        """Actuated joints this task names explicitly (e.g. a posture task's ``joints``): a
        joint with no arm role (a gripper, a held joint) moves only if a task names it."""
        return ()

    @property
    def state_from_q(self) -> bool:
        """True if the run's state is taken from the configuration where the run starts (so a
        new run after an external change of q takes it again); False for a stateless task or a
        state given as a parameter."""
        return False

    def compute(self, ctx: TaskContext) -> TaskTerms:
        """The solver terms at this step."""
        J = self.jacobian(ctx)
        if self.kind in (INEQUALITY, LEVEL_INEQUALITY):
            b = self.bounds(ctx)
            if b is None:
                raise ControlError(f"inequality task {self.name!r} gives no bounds")
            return TaskTerms(J, np.zeros(J.shape[0]), b[0], b[1])
        return TaskTerms(J, self.velocity(ctx))

    def _repr_args(self) -> dict[str, object]:
        """Parameters shown by ``repr`` (those that matter)."""
        out: dict[str, object] = {"gain": self.gain}
        if self.name != self.type_name:
            out["name"] = self.name
        return out

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self._repr_args().items())
        return f"{type(self).__name__}({args})"


def _arm(robot: Robot) -> RcmArm:
    """The robot's RCM arm parts, or ArmDescriptionError."""
    if robot.arm is None:
        raise ArmDescriptionError("this task needs an arm description (load the arm from its "
                                  "TOML)")
    return robot.arm


def _norm(v: NDArray[np.float64]) -> float:
    """Euclidean norm without overflow (a target 1e200 m away has a finite distance)."""
    return math.hypot(*(float(x) for x in v))


#: The largest magnitude of a task's lengths, coordinates and joint values [m, rad]: an
#: anatomy, a workspace and a robot's base frame are metres across; a 1e308 radius or point
#: (a typo) would overflow the distances and leave the task violated but never active.
MAX_MAGNITUDE = 1e3


def _number(what: str, v: object, bound: float | None = None) -> float:
    """A finite float, or ControlError naming the parameter (a bool is no number: a TOML
    ``radius = true`` would otherwise be 1 m); with ``bound``, ``|v| ≤ bound``."""
    if isinstance(v, (bool, np.bool_)):
        raise ControlError(f"{what} must be a number, got {v!r}")
    try:
        f = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ControlError(f"{what} must be a number, got {v!r}") from None
    if not math.isfinite(f):
        raise ControlError(f"{what} must be finite, got {v!r}")
    if bound is not None and abs(f) > bound:
        raise ControlError(f"{what} must be within ±{bound:g}, got {v!r}")
    return f


def _length(what: str, v: object) -> float:
    """A length or distance [m]: :func:`_number` within ±:data:`MAX_MAGNITUDE`."""
    return _number(what, v, MAX_MAGNITUDE)


def _vector(what: str, v: object, size: int | None = None) -> NDArray[np.float64]:
    """A finite float vector (of ``size`` if given) within ±:data:`MAX_MAGNITUDE` (points
    [m], joint values), or ControlError."""
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise ControlError(f"{what} must be numbers, got {v!r}") from None
    if a.ndim != 1 or (size is not None and a.size != size):
        want = f"{size} numbers" if size is not None else "a vector"
        raise ControlError(f"{what}: expected {want}, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ControlError(f"{what} holds NaN or inf")
    if a.size and np.abs(a).max() > MAX_MAGNITUDE:
        raise ControlError(f"{what} must be within ±{MAX_MAGNITUDE:g} (metres or radians), got "
                           f"{a.tolist()}")
    a.setflags(write=False)  # a task's parameters are fixed
    return a


def _pose_or_none(what: str, v: object) -> NDArray[np.float64] | None:
    """A 4×4 rigid transform or None, or ControlError."""
    if v is None:
        return None
    try:
        X = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise ControlError(f"{what} must be a 4x4 pose, got {v!r}") from None
    if X.shape != (4, 4) or not np.all(np.isfinite(X)):
        raise ControlError(f"{what} must be a finite 4x4 pose, got shape {X.shape}")
    if np.abs(X[:3, 3]).max() > MAX_MAGNITUDE:
        raise ControlError(f"{what}: its position must be within ±{MAX_MAGNITUDE:g} m")
    if not is_rotation(X[:3, :3]):
        raise ControlError(f"{what}: the rotation is not a proper rotation matrix")
    X.setflags(write=False)
    return X
