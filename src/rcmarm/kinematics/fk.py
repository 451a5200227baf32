"""Forward kinematics, reference implementation (eqs. 3–6), on a :class:`KinematicTree`.

For the joint into frame i: ``X_parent_i = X0_i · M_i(q)`` with ``X0_i`` the URDF origin
(eq. 3's ``Rot(z,γ) Rot(y,β) Rot(x,α)`` and the translation ``d_i``) and the joint motion
``M_i`` a rotation ``Rot(η_i, q_i)`` (revolute) or a translation ``q_i η_i`` (prismatic); then
``X_0_i = X_0_parent · X_parent_i`` (eq. 6). Eq. 4 of the document is garbled; this is the
FK-consistent form (docs/kinematics.md).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..model.tree import PRISMATIC, REVOLUTE, KinematicTree

__all__ = ["joint_motion", "fk_all", "fk_frames_batch"]


def joint_motion(jtype: int, axis: NDArray[np.float64], q: float) -> NDArray[np.float64]:
    """The 4×4 motion ``M(q)`` of one joint in its own frame."""
    M = np.eye(4)
    if jtype == REVOLUTE:
        u = axis
        c, s = np.cos(q), np.sin(q)
        K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
        M[:3, :3] = np.eye(3) + s * K + (1.0 - c) * (K @ K)
    elif jtype == PRISMATIC:
        M[:3, 3] = q * axis
    return M


def fk_all(tree: KinematicTree, q_urdf: NDArray[np.float64]) -> NDArray[np.float64]:
    """Poses ``X_0_i`` (n_frames, 4, 4) of every frame for URDF joint values (n_urdf,)."""
    X = np.empty((tree.n_frames, 4, 4))
    X[0] = tree.X0[0]
    for i in range(1, tree.n_frames):
        Xl = tree.X0[i]
        k = tree.qidx[i]
        if k >= 0:
            Xl = Xl @ joint_motion(int(tree.jtype[i]), tree.axis[i], float(q_urdf[k]))
        X[i] = X[tree.parent[i]] @ Xl
    return X


def _motion_batch(jtype: int, axis: NDArray[np.float64], q: NDArray[np.float64]):
    """(N, 4, 4) joint motions for N joint values."""
    N = q.shape[0]
    M = np.zeros((N, 4, 4))
    M[:, 3, 3] = 1.0
    if jtype == REVOLUTE:
        u = axis
        K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
        K2 = K @ K
        c, s = np.cos(q), np.sin(q)
        M[:, :3, :3] = np.eye(3) + s[:, None, None] * K + (1.0 - c)[:, None, None] * K2
    else:
        M[:, 0, 0] = M[:, 1, 1] = M[:, 2, 2] = 1.0
        if jtype == PRISMATIC:
            M[:, :3, 3] = q[:, None] * axis
    return M


def fk_frames_batch(tree: KinematicTree, Q_urdf: NDArray[np.float64],
                    frames: NDArray[np.intp]) -> NDArray[np.float64]:
    """Poses (N, len(frames), 4, 4) of the given frames for N URDF configurations (N, n_urdf).

    Vectorized over N (one numpy operation per frame on the union of the frames' chains).
    """
    N = Q_urdf.shape[0]
    needed: set[int] = set()
    for f in frames:
        needed.update(int(i) for i in tree.chain(int(f)))
    X: dict[int, NDArray[np.float64]] = {}
    for i in sorted(needed):  # tree order: a parent comes before its children
        k = tree.qidx[i]
        if k >= 0:
            Xl = tree.X0[i] @ _motion_batch(int(tree.jtype[i]), tree.axis[i], Q_urdf[:, k])
        else:
            Xl = np.broadcast_to(tree.X0[i], (N, 4, 4))
        p = int(tree.parent[i])
        X[i] = Xl.copy() if p < 0 else X[p] @ Xl
    return np.stack([X[int(f)] for f in frames], axis=1)
