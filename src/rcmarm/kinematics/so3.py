"""SO(3) helpers on plain ndarrays.

Conventions (docs/conventions.md): a rotation matrix ``R_A_B`` maps coordinates in frame B to
frame A. Roll-pitch-yaw (URDF ``rpy``) are fixed-axis angles, ``R = Rz(yaw) Ry(pitch) Rx(roll)``
(the design document's eq. 3).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _core
from ..exceptions import InvalidArgumentError

# log(R)'s branch thresholds, shared with the compiled core (one source: _core.CONSTANTS).
_SMALL = _core.CONSTANTS["so3_small_angle"]
_NEAR_PI = _core.CONSTANTS["so3_near_pi"]
_TINY = _core.CONSTANTS["tiny"]

__all__ = [
    "skew",
    "vee",
    "rot_x",
    "rot_y",
    "rot_z",
    "rpy_to_matrix",
    "matrix_to_rpy",
    "axis_angle_to_matrix",
    "exp_so3",
    "log_so3",
    "rotation_angle",
]


def is_rotation(R: NDArray[np.float64], tol: float = 1e-6) -> bool:
    """Is ``R`` (3, 3) a proper rotation: ``|RᵀR − I| <= tol`` entrywise and ``det R > 0``?

    On Python floats (the nine entries of RᵀR and the triple product for det R): every
    control step and IK solve validates its target with it, and the numpy form (a matmul, an
    identity, a LAPACK det) cost ~8 µs of array overhead for 60 flops. NaN is no rotation.
    """
    a = np.asarray(R, dtype=float)
    if a.shape != (3, 3):
        raise InvalidArgumentError(f"is_rotation: expected a 3x3 matrix, got shape {a.shape}")
    c0, c1, c2 = a.T.tolist()  # the columns
    for i, u in enumerate((c0, c1, c2)):
        for j, v in enumerate((c0, c1, c2)):
            d = u[0] * v[0] + u[1] * v[1] + u[2] * v[2] - (1.0 if i == j else 0.0)
            if not abs(d) <= tol:  # (NaN compares false)
                return False
    det = (c0[0] * (c1[1] * c2[2] - c1[2] * c2[1]) - c1[0] * (c0[1] * c2[2] - c0[2] * c2[1])
           + c2[0] * (c0[1] * c1[2] - c0[2] * c1[1]))
    return det >= 0


def skew(r: ArrayLike) -> NDArray[np.float64]:
    """Cross-product matrix ``[r×]`` (3×3) such that ``skew(r) @ v == cross(r, v)``."""
    x, y, z = np.asarray(r, dtype=float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def vee(S: ArrayLike) -> NDArray[np.float64]:
    """Inverse of :func:`skew` for a 3×3 matrix, using its skew-symmetric part."""
    S = np.asarray(S, dtype=float)
    return 0.5 * np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])


def rot_x(a: float) -> NDArray[np.float64]:
    """Rotation by ``a`` [rad] about x."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> NDArray[np.float64]:
    """Rotation by ``a`` [rad] about y."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> NDArray[np.float64]:
    """Rotation by ``a`` [rad] about z."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_to_matrix(rpy: ArrayLike) -> NDArray[np.float64]:
    """Fixed-axis roll-pitch-yaw [rad] to a rotation matrix, ``Rz(y) Ry(p) Rx(r)`` (eq. 3)."""
    r, p, y = np.asarray(rpy, dtype=float)
    return rot_z(y) @ rot_y(p) @ rot_x(r)


def matrix_to_rpy(R: ArrayLike) -> NDArray[np.float64]:
    """Inverse of :func:`rpy_to_matrix`; pitch in [-π/2, π/2]. At gimbal lock roll is set to 0."""
    R = np.asarray(R, dtype=float)
    sp = -R[2, 0]
    pitch = np.arctan2(sp, np.hypot(R[0, 0], R[1, 0]))
    if np.hypot(R[0, 0], R[1, 0]) < 1e-12:
        roll = 0.0
        yaw = np.arctan2(-R[0, 1], R[1, 1])
    else:
        roll = np.arctan2(R[2, 1], R[2, 2])
        yaw = np.arctan2(R[1, 0], R[0, 0])
    return np.array([roll, pitch, yaw])


def axis_angle_to_matrix(axis: ArrayLike, angle: float) -> NDArray[np.float64]:
    """Rodrigues' formula: rotation by ``angle`` [rad] about the unit vector ``axis``."""
    u = np.asarray(axis, dtype=float)
    K = skew(u)
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def exp_so3(w: ArrayLike) -> NDArray[np.float64]:
    """Exponential map: rotation vector ``w`` (axis·angle, [rad]) to a rotation matrix."""
    w = np.asarray(w, dtype=float)
    theta = float(np.linalg.norm(w))
    if theta < 1e-12:
        return np.eye(3) + skew(w)
    return axis_angle_to_matrix(w / theta, theta)


def rotation_angle(R: ArrayLike) -> float:
    """Angle [rad] in [0, π] of a rotation matrix, computed stably by atan2 (not arccos)."""
    R = np.asarray(R, dtype=float)
    s = np.linalg.norm(vee(R))
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    return float(np.arctan2(s, c))


def log_so3(R: ArrayLike) -> NDArray[np.float64]:
    """Logarithm map: rotation matrix to rotation vector ``θ·u`` with θ in [0, π].

    The design document's eq. 18 gives ``θ = arccos((tr R − 1)/2)`` and
    ``η = vee(R − Rᵀ)/2``; that η equals ``sin θ · u``, which is not a unit vector and vanishes at
    θ = π. Here θ comes from atan2 (accurate at every angle), near 0 a series is used, and near π
    the axis is read from the symmetric part ``(R + Rᵀ)/2 = cos θ I + (1 − cos θ) u uᵀ``.
    """
    R = np.asarray(R, dtype=float)
    v = vee(R)  # sin θ · u
    s = float(np.linalg.norm(v))
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    theta = float(np.arctan2(s, c))
    if theta < _SMALL:
        # θ/sin θ = 1 + θ²/6 + O(θ⁴)
        return v * (1.0 + theta * theta / 6.0)
    if theta < np.pi - _NEAR_PI:
        return v * (theta / s)
    # Near π: sin θ is tiny, take the axis from the symmetric part, sign from v.
    B = 0.5 * (R + R.T) - c * np.eye(3)  # (1 - cos θ) u uᵀ
    k = int(np.argmax(np.diag(B)))
    u = B[:, k] / np.sqrt(max(B[k, k], _TINY))
    u /= np.linalg.norm(u)
    if float(u @ v) < 0.0:
        u = -u
    return u * theta
