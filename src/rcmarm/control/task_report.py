"""What a task-priority step reports per task, and the stack facts the numpy step
(:mod:`rcmarm.control.task_priority`) and the compiled step (:mod:`rcmarm.control.compiled`)
share: the data below both."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

from ..exceptions import ArmDescriptionError
from .tasks import JointLimits, Task
from .tasks.task import INEQUALITY

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["TaskReport", "REPORT_FIELDS", "SCALE_TOL", "idle_joints", "holds_default_limits"]

#: A task scale within this of 1 is 1 (not slowed) [-].
SCALE_TOL = 1e-9


@dataclass(frozen=True)
class TaskReport:
    """What one task got at one step (``StepResult.tasks``).

    Attributes:
        name: the task's label.
        type: its registry name (``rcm``, ``pose``, ...).
        residual: ``|J_k q̇ − t_k|`` with the commanded q̇ [task units: m/s, rad/s, ...]; for
            an inequality task, the largest bound violation (0 when met).
        scale: factor in [0, 1] its velocity was slowed by to respect the limits (the
            solver's task scaling times the controller's overall scaling); 1 if not slowed.
        rank: rank of its Jacobian projected into the null space of the tasks above.
        sigma_min: smallest nonzero singular value of that projected Jacobian.
        damping: λ the solver used for it.
    """

    name: str
    type: str
    residual: float
    scale: float = 1.0
    rank: int = 0
    sigma_min: float = 0.0
    damping: float = 0.0


def idle_joints(robot: Robot, tasks: Sequence[Task]) -> tuple[int, ...]:
    """The actuated joints a stack never drives: no arm role to drive (not in
    :attr:`RcmArm.driven`) and named by no task."""
    driven = set(_arm(robot).driven)
    for t in tasks:
        driven.update(t.named_joints(robot))
    return tuple(j for j in range(robot.n) if j not in driven)


def holds_default_limits(tasks: Sequence[Task]) -> bool:
    """Does the stack hold the default joint limits (a JointLimits of gain 1 and full
    velocity)? If not, ``JointLimits()`` holds as well: the hard limits hold whatever the stack
    says."""
    return any(type(c) is JointLimits and c.gain == 1.0 and c.velocity_scale == 1.0
               for c in tasks if c.kind == INEQUALITY)


def _arm(robot: Robot):
    if robot.arm is None:
        raise ArmDescriptionError("task-priority control needs an arm description (load the "
                                  "arm from its TOML)")
    return robot.arm


#: The TaskReport fields, in order (the compiled step's report tuples hold them so).
REPORT_FIELDS = tuple(f.name for f in fields(TaskReport))
