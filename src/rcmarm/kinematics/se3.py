"""SE(3) helpers: 4×4 homogeneous transforms on plain ndarrays.

``X_A_B`` (a pose of frame B in frame A) maps coordinates in B to A; inner frames cancel in
products: ``X_A_C = X_A_B @ X_B_C``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .so3 import log_so3, matrix_to_rpy, rpy_to_matrix

__all__ = ["make_transform", "transform_from_xyz_rpy", "xyz_rpy_from_transform", "inverse",
           "pose_error"]


def make_transform(R: ArrayLike | None = None, p: ArrayLike | None = None) -> NDArray[np.float64]:
    """Homogeneous transform (4×4) from a rotation (3×3) and a translation (3,) [m] (eq. 5)."""
    X = np.eye(4)
    if R is not None:
        X[:3, :3] = R
    if p is not None:
        X[:3, 3] = p
    return X


def transform_from_xyz_rpy(xyz: ArrayLike, rpy: ArrayLike) -> NDArray[np.float64]:
    """The transform of a URDF ``<origin xyz rpy>``: translation [m] and fixed-axis rpy [rad]."""
    return make_transform(rpy_to_matrix(rpy), xyz)


def xyz_rpy_from_transform(X: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Inverse of :func:`transform_from_xyz_rpy`."""
    X = np.asarray(X, dtype=float)
    return X[:3, 3].copy(), matrix_to_rpy(X[:3, :3])


def inverse(X: ArrayLike) -> NDArray[np.float64]:
    """Inverse of a rigid transform, using ``Rᵀ`` (no general matrix inverse)."""
    X = np.asarray(X, dtype=float)
    Xi = np.eye(4)
    Xi[:3, :3] = X[:3, :3].T
    Xi[:3, 3] = -X[:3, :3].T @ X[:3, 3]
    return Xi


def pose_error(X_ref: ArrayLike, X_cur: ArrayLike) -> NDArray[np.float64]:
    """Pose error (6,) ``[p_e; θ u]`` in the base frame (eq. 16 with eq. 18 done robustly).

    ``p_e = p_ref − p_cur`` [m]; ``θ u = log(R_ref R_curᵀ)`` [rad], the rotation that takes the
    current orientation to the reference, expressed in the base frame.
    """
    X_ref = np.asarray(X_ref, dtype=float)
    X_cur = np.asarray(X_cur, dtype=float)
    e = np.empty(6)
    e[:3] = X_ref[:3, 3] - X_cur[:3, 3]
    e[3:] = log_so3(X_ref[:3, :3] @ X_cur[:3, :3].T)
    return e
