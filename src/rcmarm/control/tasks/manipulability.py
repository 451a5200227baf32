"""``manipulability``: climb the gradient of Yoshikawa's manipulability (an objective)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ...kinematics.jacobian import joint_axes
from .context import _chain_data, _cross, frame_jacobian
from .end_effector_pose import _frame
from .task import Task

if TYPE_CHECKING:
    from ...model.robot import Robot
    from .context import TaskContext

__all__ = ["Manipulability", "jacobian_derivative", "manipulability_gradient"]


def jacobian_derivative(robot: Robot, X: NDArray[np.float64], frame: int
                        ) -> NDArray[np.float64]:
    """``∂J/∂q_a`` for every actuated joint a: (n, 6, n), J the frame's geometric Jacobian.

    Analytic, from the poses ``X`` (n_frames, 4, 4). For URDF joints i, j on the chain to the
    frame, with axes ``z``, origins ``o`` and the point ``p`` (the frame origin):

    - a revolute joint i before j turns everything after it: ``∂z_j = z_i × z_j`` and
      ``∂(p − o_j) = z_i × (p − o_j)``; a prismatic one before j changes neither;
    - a joint i at or after j moves only p: ``∂(p − o_j) = J_v,i``;
    - column j is ``[z_j × (p − o_j); z_j]`` (revolute) or ``[z_j; 0]`` (prismatic).

    The coupling ``q_urdf = A q + b`` maps it: ``∂J/∂q_a = Σ_i A_ia (∂J_urdf/∂q_urdf,i) A``.
    """
    cd = _chain_data(robot)
    z, o = joint_axes(robot.tree, X)  # (n_u, 3)
    p = X[frame, :3, 3]
    m = cd.mask(frame)
    rev = cd.revolute
    mf = robot.tree.moving_frame
    d = p - o  # (n_u, 3)
    jv = np.where(rev[:, None], _cross(z, d), z)  # (n_u, 3) linear columns
    both = m[:, None] & m[None, :]  # (i, j) on the chain
    before = (mf[:, None] < mf[None, :]) & both  # i strictly before j
    Zi, Zj, Dj = z[:, None, :], z[None, :, :], d[None, :, :]
    dz = np.where((before & rev[:, None])[..., None], _cross(Zi, Zj), 0.0)  # (n_u, n_u, 3)
    dd = np.where(before[..., None],
                  np.where(rev[:, None, None], _cross(Zi, Dj), 0.0),
                  np.broadcast_to(jv[:, None, :], dz.shape))
    dd = np.where(both[..., None], dd, 0.0)
    rj = rev[None, :, None]
    dJv = np.where(rj, _cross(dz, Dj) + _cross(Zj, dd), dz)
    dJw = np.where(rj, dz, 0.0)
    Hu = np.concatenate([dJv, dJw], axis=2).transpose(0, 2, 1)  # (n_u, 6, n_u): [i, :, j]
    A = cd.A  # (n_u, n)
    n_u, n = A.shape
    dJ = (A.T @ Hu.reshape(n_u, 6 * n_u)).reshape(n, 6, n_u)  # Σ_i A_ia ∂J_urdf/∂q_i
    return dJ @ A


def manipulability_gradient(J: NDArray[np.float64], dJ: NDArray[np.float64]
                            ) -> tuple[float, NDArray[np.float64]]:
    """Yoshikawa's ``w = sqrt(det(J Jᵀ))`` and ``∂w/∂q_a = w · tr((J Jᵀ)⁻¹ ∂J_a Jᵀ)`` (n,).

    ``J`` (m, n), ``dJ`` (n, m, n) from :func:`jacobian_derivative`. At a singularity
    (w ≈ 0) the gradient is returned as zeros."""
    M = J @ J.T
    det = float(np.linalg.det(M))
    if det <= 1e-24:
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

    def reset(self, robot: Robot, q: NDArray[np.float64]) -> None:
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
