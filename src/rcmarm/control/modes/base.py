"""Control modes: which joints move, which frame is driven, and the task Jacobian."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ...exceptions import ArmDescriptionError
from ...kinematics.jacobian import frame_jacobian as _frame_jacobian
from ..params import ResolvedRatesParams

if TYPE_CHECKING:
    from ...robot import Robot

__all__ = ["ControlMode", "ModeTask"]


class ModeTask(NamedTuple):
    """One step's task: ``J q̇_joints = t``."""

    J: NDArray[np.float64]  # (m, k) over the mode's joints
    t: NDArray[np.float64]  # (m,) desired task velocity (the saturated twist, eqs. 17–20)
    position_error: float  # [m]
    orientation_error: float  # [rad]


class ControlMode(ABC):
    """A control mode of the document. Subclasses set ``name`` and implement three methods."""

    name: str = ""
    description: str = ""

    @staticmethod
    def _arm(robot: Robot):
        if robot.arm is None:
            raise ArmDescriptionError("control modes need an arm description (load the arm "
                                      "from its TOML)")
        return robot.arm

    @abstractmethod
    def joints(self, robot: Robot) -> tuple[int, ...]:
        """Actuated joint indices the mode moves; the others are held."""

    @abstractmethod
    def frame(self, robot: Robot) -> int:
        """Index of the frame whose pose the target gives."""

    @abstractmethod
    def task(self, robot: Robot, X: NDArray[np.float64], X_ref: NDArray[np.float64],
             prm: ResolvedRatesParams) -> ModeTask:
        """The task at poses ``X`` (n_frames, 4, 4) for the target pose ``X_ref`` (4, 4)."""

    @staticmethod
    def frame_jacobian(robot: Robot, X: NDArray[np.float64], frame: int,
                       joints: tuple[int, ...]) -> NDArray[np.float64]:
        """(6, k) geometric Jacobian of ``frame``'s origin over ``joints`` at poses X.

        The exact (FK) Jacobian ``J_urdf A``; for a true RCM arm it equals the document's
        geometric J_rcm / J_car (eqs. 7–14, tested to 1e-12) and it stays exact for arms whose
        RCM is only approximate.
        """
        return _frame_jacobian(robot.tree, robot.coupling, X, frame)[:, list(joints)]

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
