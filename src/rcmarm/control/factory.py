"""``make_controller``: the controller a control mode runs by default."""

from __future__ import annotations

from collections.abc import Mapping

from ..exceptions import ControlError
from .controller import Controller
from .modes import MODES
from .params import ResolvedRatesParams
from .resolved_rates import ResolvedRates
from .task_priority import TaskPriority

__all__ = ["make_controller"]


def make_controller(mode: str = "spherical", params: ResolvedRatesParams | None = None, *,
                    stack: str | Mapping | None = None, algorithm: str | None = None,
                    solver: str = "dls", backend: str = "auto") -> Controller:
    """The controller of a mode.

    ``spherical``, ``cartesian5`` and ``cartesian6`` run :class:`ResolvedRates`. ``full`` runs
    :class:`TaskPriority` with the default stack (RCM stationary > end-effector pose >
    joint-limit avoidance) or ``stack``/``algorithm``; ``stack="none"`` gives the plain
    minimum-norm J_all of resolved rates (the RCM is then not held). ``backend``: see
    :class:`ResolvedRates` and :class:`TaskPriority` (``auto``, ``fast``, ``reference``).
    """
    if mode not in MODES:
        raise ControlError(f"unknown control mode {mode!r}; valid: {', '.join(MODES)}")
    if mode == "full" and stack != "none":
        return TaskPriority.from_spec(stack, algorithm=algorithm, params=params,
                                      backend=backend)
    if stack not in (None, "none") or algorithm is not None:
        raise ControlError("--stack and --algorithm apply to mode 'full' only")
    return ResolvedRates(mode, params=params, solver=solver, backend=backend)
