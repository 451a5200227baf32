"""``manipulability``: climb the gradient of Yoshikawa's manipulability (an objective)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ...kinematics import jacobian as _jac
from .context import frame_jacobian
from .end_effector_pose import _frame
from .task import Task, _arm

if TYPE_CHECKING:
    from ...robot import Robot
    from .context import TaskContext

__all__ = ["Manipulability", "jacobian_derivative", "manipulability_gradient", "DET_TOL"]

#: det(J Jᵀ) at or below this is a singularity: the gradient is returned as zeros.
DET_TOL = 1e-24


def jacobian_derivative(robot: Robot, X: NDArray[np.float64], frame: int
                        ) -> NDArray[np.float64]:
    """``∂J/∂q_a`` for every actuated joint a: (n, 6, n), J the frame's geometric Jacobian,
    from the poses ``X`` (n_frames, 4, 4): the robot's
    :func:`rcmarm.kinematics.jacobian.jacobian_derivative` (analytic; see there)."""
    return _jac.jacobian_derivative(robot.tree, robot.coupling, X, frame)


def manipulability_gradient(J: NDArray[np.float64], dJ: NDArray[np.float64]
                            ) -> tuple[float, NDArray[np.float64]]:
    """Yoshikawa's ``w = sqrt(det(J Jᵀ))`` and ``∂w/∂q_a = w · tr((J Jᵀ)⁻¹ ∂J_a Jᵀ)`` (n,).

    ``J`` (m, n), ``dJ`` (n, m, n) from :func:`jacobian_derivative`. At a singularity
    (w ≈ 0) the gradient is returned as zeros."""
    M = J @ J.T
    det = float(np.linalg.det(M))
    if det <= DET_TOL:
        return max(det, 0.0) ** 0.5, np.zeros(J.shape[1])
    w = det ** 0.5
    B = np.linalg.solve(M, J).T  # (n, m) = Jᵀ M⁻¹
    return w, w * np.einsum("arc,cr->a", dJ, B)


class Manipulability(Task):
    """``q̇₀ = gain · ∇w(q)``, ``w = sqrt(det(J Jᵀ))`` of the end effector's (6, n) Jacobian.

    ``J = I`` (n, n); the error is ``−∇w``. The gradient is analytic
    (:func:`jacobian_derivative`), from the step's single FK.

    Args:
        frame: frame name; None for the arm's ``eef_frame``.
        gain: [1/s per unit of ∇w].
        name: report label.
    """

    type_name = "manipulability"
    is_objective = True

    def __init__(self, frame: str | None = None, gain: float = 1.0, name: str | None = None):
        super().__init__(gain, name)
        self.frame = frame

    def prepare(self, robot: Robot, q: NDArray[np.float64]) -> None:
        if self.frame is not None:
            robot.frame_id(self.frame)

    def value(self, ctx: TaskContext) -> tuple[float, NDArray[np.float64]]:
        """``(w, ∇w)`` at the step's configuration."""
        f = _frame(ctx, self.frame)
        J = frame_jacobian(ctx.robot, ctx.X, f)
        return manipulability_gradient(J, jacobian_derivative(ctx.robot, ctx.X, f))

    def error(self, ctx: TaskContext) -> NDArray[np.float64]:
        """``−∇w`` (n,)."""
        return -self.value(ctx)[1]

    def jacobian(self, ctx: TaskContext) -> NDArray[np.float64]:
        return np.eye(ctx.n)

    def _repr_args(self) -> dict[str, object]:
        out = super()._repr_args()
        if self.frame is not None:
            out["frame"] = self.frame
        return out

    def compile(self, robot: Robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form (:mod:`rcmarm.control.compiled`): the gain and the
        singularity threshold of :func:`manipulability_gradient`, and the frame."""
        f = _arm(robot).eef_frame if self.frame is None else robot.frame_id(self.frame)
        return "manipulability", (self.gain, DET_TOL), (f,)
