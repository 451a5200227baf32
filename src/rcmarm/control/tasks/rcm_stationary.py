"""``rcm``: hold the remote center of motion at the incision point (3 rows)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .task import Task, _arm, _vector

if TYPE_CHECKING:
    from ...robot import Robot
    from .context import TaskContext

__all__ = ["RcmStationary", "DEFAULT_RCM_GAIN"]

#: The RCM task's drift-correction gain [1/s] (kΔt = 0.01 at 1 kHz): higher holds a kinematic
#: arm's RCM closer, but makes the loop over a dynamic plant unstable (docs/control.md).
DEFAULT_RCM_GAIN = 10.0


class RcmStationary(Task):
    """The RCM point's linear velocity is zero, with a drift correction.

    ``J`` (3, n) is the linear part of the Jacobian of the arm's ``rcm`` frame origin (base
    frame; only the Cartesian joints move it on a true RCM arm). The desired velocity is
    ``t = gain · (p_rcm0 − p_rcm)`` [m/s]: zero while the RCM is at the incision point
    ``p_rcm0``, and a first-order pull back (time constant 1/gain) that removes the
    second-order drift of integrating ``q + q̇Δt`` (eq. 23).

    Args:
        point: the incision point p_rcm0 (3,) [m] in the base frame; None takes the RCM
            point at the start of each run (:meth:`prepare`: the controller's ``reset``, or its
            first step after the arm was moved from outside).
        gain: drift-correction gain [1/s]; ``gain · Δt`` must stay well below 1. 100/s
            (``kΔt = 0.1`` at 1 kHz) holds a kinematic arm's RCM within 1 µm where the default
            10/s leaves up to 7 µm, but over a plant with dynamics (MuJoCo) it fights the
            tracking lag: docs/control.md, "The RCM drift correction".
        name: report label.
    """

    type_name = "rcm"

    def __init__(self, point: ArrayLike | None = None, gain: float = DEFAULT_RCM_GAIN,
                 name: str | None = None):
        super().__init__(gain, name)
        self.point = None if point is None else _vector("rcm: point", point, 3)

    def prepare(self, robot: Robot, q: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """The run's incision point p_rcm0 (3,) [m]: ``point``, or the RCM point at q."""
        if self.point is not None:
            return self.point
        if robot.arm is None:
            return None
        p0 = robot.pose(q, robot.arm.rcm_frame)[:3, 3].copy()
        p0.setflags(write=False)
        return p0

    @property
    def state_from_q(self) -> bool:
        """The incision point is the RCM point where the run starts unless ``point`` is
        given."""
        return self.point is None

    def error(self, ctx: TaskContext) -> NDArray[np.float64]:
        """``p_rcm − p_rcm0`` (3,) [m]."""
        return ctx.X[ctx.arm.rcm_frame, :3, 3] - ctx.state(self)

    def jacobian(self, ctx: TaskContext) -> NDArray[np.float64]:
        return ctx.jacobian(ctx.arm.rcm_frame)[:3]

    def _repr_args(self) -> dict[str, object]:
        out = super()._repr_args()
        if self.point is not None:
            out["point"] = self.point.tolist()
        return out

    def compile(self, robot: Robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form (:mod:`rcmarm.control.compiled`): its gain and the RCM
        frame; the incision point is the run's state (``CompiledStack.set_state``)."""
        return "rcm", (self.gain,), (_arm(robot).rcm_frame,)
