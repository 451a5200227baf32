"""``make_controller``: the controller a control mode runs by default."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

from ..exceptions import ControlError
from .controller import Controller
from .modes import MODES
from .params import ResolvedRatesParams
from .resolved_rates import ResolvedRates
from .stack import POSITION_STACK
from .task_priority import TaskPriority

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["make_controller"]


def make_controller(mode: str = "spherical", params: ResolvedRatesParams | None = None, *,
                    stack: str | Mapping | None = None, algorithm: str | None = None,
                    solver: str = "dls", backend: str = "auto",
                    robot: Robot | None = None) -> Controller:
    """The controller of a mode.

    ``spherical``, ``cartesian5`` and ``cartesian6`` run :class:`ResolvedRates`. ``full`` runs
    :class:`TaskPriority` with the default stack (RCM stationary > end-effector pose >
    joint-limit avoidance) or ``stack``/``algorithm``; ``stack="none"`` gives the plain
    minimum-norm J_all of resolved rates (the RCM is then not held). ``backend``: see
    :class:`ResolvedRates` and :class:`TaskPriority` (``auto``, ``fast``, ``reference``).

    ``robot``: the arm it is for, if known. On an arm with fewer than six joints to drive (an
    endoscope arm: yaw, pitch, insertion, roll) ``full``'s default stack is then
    :data:`~rcmarm.control.stack.POSITION_STACK` (RCM > tip position > limit avoidance): a pose
    task those joints cannot meet would end near a singularity.
    """
    if mode not in MODES:
        raise ControlError(f"unknown control mode {mode!r}; valid: {', '.join(MODES)}")
    if mode == "full" and stack != "none":
        if (stack is None and robot is not None and robot.arm is not None
                and len(robot.arm.driven) < 6):
            stack = POSITION_STACK
        return TaskPriority.from_spec(stack, algorithm=algorithm, params=params,
                                      backend=backend)
    if stack not in (None, "none") or algorithm is not None:
        raise ControlError("--stack and --algorithm apply to mode 'full' only")
    return ResolvedRates(mode, params=params, solver=solver, backend=backend)
