"""Geometric Jacobians in numpy (the reference path), base frame, rows ``[v; ω]``.

Column k of the URDF-joint Jacobian of a point ``p`` fixed to frame f, for a moving joint on
the chain from the root to f, with joint axis ``z_k`` and origin ``p_k`` in the base frame:
revolute ``[z_k × (p − p_k); z_k]``, prismatic ``[z_k; 0]`` (eqs. 7–8 are written for revolute
joints only; see docs/kinematics.md). Joints off the chain give zero columns. The actuated
Jacobian is ``J = J_urdf A`` (eq. 2).

This is rcmarm's one numpy frame Jacobian: :func:`frame_jacobian` (coupled) over
:func:`jacobian_urdf`, both from the poses of an FK already done, in one vectorised pass. The
compiled core (:mod:`.fast`) computes the same from q and is tested against it (1e-12).
:func:`jacobian_derivative` is its derivative ``∂J/∂q``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..model.coupling import Coupling
from ..model.tree import KinematicTree

__all__ = ["joint_axes", "jacobian_urdf", "frame_jacobian", "jacobian_derivative"]

Axes = tuple[NDArray[np.float64], NDArray[np.float64]]


def cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``a × b`` over the last axis (size 3), broadcasting; faster than ``np.cross`` on
    small arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def joint_axes(tree: KinematicTree, X: NDArray[np.float64]) -> Axes:
    """Base-frame axes ``z_k`` (n_urdf, 3) and origins ``p_k`` (n_urdf, 3) of the moving joints."""
    fr = tree.moving_frame
    z = np.einsum("kij,kj->ki", X[fr, :3, :3], tree.axis[fr])
    return z, X[fr, :3, 3]


def jacobian_urdf(tree: KinematicTree, X: NDArray[np.float64], frame: int,
                  point: NDArray[np.float64] | None = None, axes: Axes | None = None
                  ) -> NDArray[np.float64]:
    """(6, n_urdf) Jacobian over the moving URDF joints of a point moving with ``frame``.

    Args:
        tree: the kinematic tree.
        X: poses of every frame (n_frames, 4, 4) in the base frame at the configuration
            (from :func:`rcmarm.kinematics.fk.fk_all` or ``robot.fk``).
        frame: frame index; ``v`` is the velocity of a point fixed to this frame.
        point: that point in base-frame coordinates [m] (3,); None for the frame origin.
        axes: ``joint_axes(tree, X)`` if already computed.
    """
    z, o = joint_axes(tree, X) if axes is None else axes  # (n_urdf, 3) each
    p = X[frame, :3, 3] if point is None else point
    mask = tree.chain_mask(frame)
    rev = tree.moving_revolute
    lin = np.where(rev[:, None], cross(z, p - o), z)  # (n_urdf, 3)
    Ju = np.empty((6, z.shape[0]))
    Ju[:3] = (lin * mask[:, None]).T
    Ju[3:] = (z * (mask & rev)[:, None]).T
    return Ju


def frame_jacobian(tree: KinematicTree, coupling: Coupling, X: NDArray[np.float64],
                   frame: int, point: NDArray[np.float64] | None = None,
                   axes: Axes | None = None) -> NDArray[np.float64]:
    """Geometric Jacobian (6, n) over the actuated joints, ``J_urdf A`` (eq. 2): the quantity
    of :meth:`rcmarm.Robot.jacobian`, from poses ``X``. Arguments as :func:`jacobian_urdf`
    (``point`` in base-frame coordinates)."""
    return jacobian_urdf(tree, X, frame, point, axes) @ coupling.A


def jacobian_derivative(tree: KinematicTree, coupling: Coupling, X: NDArray[np.float64],
                        frame: int) -> NDArray[np.float64]:
    """``∂J/∂q_a`` for every actuated joint a: (n, 6, n), J the frame's geometric Jacobian.

    Analytic, from the poses ``X`` (n_frames, 4, 4). For URDF joints i, j on the chain to the
    frame, with axes ``z``, origins ``o`` and the point ``p`` (the frame origin):

    - a revolute joint i before j turns everything after it: ``∂z_j = z_i × z_j`` and
      ``∂(p − o_j) = z_i × (p − o_j)``; a prismatic one before j changes neither;
    - a joint i at or after j moves only p: ``∂(p − o_j) = J_v,i``;
    - column j is ``[z_j × (p − o_j); z_j]`` (revolute) or ``[z_j; 0]`` (prismatic).

    The coupling ``q_urdf = A q + b`` maps it: ``∂J/∂q_a = Σ_i A_ia (∂J_urdf/∂q_urdf,i) A``.
    """
    z, o = joint_axes(tree, X)  # (n_u, 3)
    p = X[frame, :3, 3]
    m = tree.chain_mask(frame)
    rev = tree.moving_revolute
    mf = tree.moving_frame
    d = p - o  # (n_u, 3)
    jv = np.where(rev[:, None], cross(z, d), z)  # (n_u, 3) linear columns
    both = m[:, None] & m[None, :]  # (i, j) on the chain
    before = (mf[:, None] < mf[None, :]) & both  # i strictly before j
    Zi, Zj, Dj = z[:, None, :], z[None, :, :], d[None, :, :]
    dz = np.where((before & rev[:, None])[..., None], cross(Zi, Zj), 0.0)  # (n_u, n_u, 3)
    dd = np.where(before[..., None],
                  np.where(rev[:, None, None], cross(Zi, Dj), 0.0),
                  np.broadcast_to(jv[:, None, :], dz.shape))
    dd = np.where(both[..., None], dd, 0.0)
    rj = rev[None, :, None]
    dJv = np.where(rj, cross(dz, Dj) + cross(Zj, dd), dz)
    dJw = np.where(rj, dz, 0.0)
    Hu = np.concatenate([dJv, dJw], axis=2).transpose(0, 2, 1)  # (n_u, 6, n_u): [i, :, j]
    A = coupling.A  # (n_u, n)
    n_u, n = A.shape
    dJ = (A.T @ Hu.reshape(n_u, 6 * n_u)).reshape(n, 6, n_u)  # Σ_i A_ia ∂J_urdf/∂q_i
    return dJ @ A
