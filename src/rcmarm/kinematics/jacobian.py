"""Geometric Jacobians, reference implementation, in the base frame with rows ``[v; ω]``.

Column k of the URDF-joint Jacobian of a point ``p`` fixed to frame f, for a moving joint on
the chain from the root to f, with joint axis ``z_k`` and origin ``p_k`` in the base frame:
revolute ``[z_k × (p − p_k); z_k]``, prismatic ``[z_k; 0]`` (eqs. 7–8 are written for revolute
joints only; see docs/kinematics.md). Joints off the chain give zero columns. The actuated
Jacobian is ``J = J_urdf A`` (eq. 2).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..model.tree import REVOLUTE, KinematicTree

__all__ = ["joint_axes", "jacobian_urdf"]


def joint_axes(tree: KinematicTree, X: NDArray[np.float64]):
    """Base-frame axes ``z_k`` (n_urdf, 3) and origins ``p_k`` (n_urdf, 3) of the moving joints."""
    fr = tree.moving_frame
    z = np.einsum("kij,kj->ki", X[fr, :3, :3], tree.axis[fr])
    return z, X[fr, :3, 3]


def jacobian_urdf(tree: KinematicTree, X: NDArray[np.float64], frame: int,
                  point: NDArray[np.float64]) -> NDArray[np.float64]:
    """(6, n_urdf) Jacobian of the base-frame ``point`` [m] moving with ``frame``.

    ``X`` holds the poses of all frames (from :func:`fk_all`) at the current configuration.
    """
    J = np.zeros((6, len(tree.moving_joint_names)))
    for i in tree.chain(frame):
        k = tree.qidx[i]
        if k < 0:
            continue
        z = X[i, :3, :3] @ tree.axis[i]
        if tree.jtype[i] == REVOLUTE:
            J[:3, k] = np.cross(z, point - X[i, :3, 3])
            J[3:, k] = z
        else:
            J[:3, k] = z
    return J
