"""SE(3) helpers: transforms from URDF origins, inverse, pose error."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from rcmarm.kinematics import se3, so3


def _random_pose(rng) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    X[:3, 3] = rng.uniform(-1, 1, 3)
    return X


def test_transform_from_xyz_rpy(rng):
    xyz, rpy = rng.uniform(-1, 1, 3), rng.uniform(-3, 3, 3)
    X = se3.transform_from_xyz_rpy(xyz, rpy)
    np.testing.assert_allclose(X[:3, :3], Rotation.from_euler("xyz", rpy).as_matrix(), atol=1e-15)
    np.testing.assert_array_equal(X[:3, 3], xyz)
    np.testing.assert_array_equal(X[3], [0, 0, 0, 1])
    xyz2, rpy2 = se3.xyz_rpy_from_transform(X)
    np.testing.assert_allclose(se3.transform_from_xyz_rpy(xyz2, rpy2), X, atol=1e-14)


def test_make_transform_defaults():
    np.testing.assert_array_equal(se3.make_transform(), np.eye(4))
    X = se3.make_transform(p=[1, 2, 3])
    np.testing.assert_array_equal(X[:3, 3], [1, 2, 3])


def test_inverse(rng):
    for _ in range(20):
        X = _random_pose(rng)
        np.testing.assert_allclose(se3.inverse(X) @ X, np.eye(4), atol=1e-14)
        np.testing.assert_allclose(se3.inverse(X), np.linalg.inv(X), atol=1e-13)


def test_pose_error(rng):
    """e = [p_ref − p_cur; θu] with exp(θu) R_cur = R_ref (base frame)."""
    for _ in range(50):
        X_ref, X_cur = _random_pose(rng), _random_pose(rng)
        e = se3.pose_error(X_ref, X_cur)
        np.testing.assert_allclose(e[:3], X_ref[:3, 3] - X_cur[:3, 3], atol=1e-15)
        np.testing.assert_allclose(so3.exp_so3(e[3:]) @ X_cur[:3, :3], X_ref[:3, :3], atol=1e-13)
        ref = Rotation.from_matrix(X_ref[:3, :3] @ X_cur[:3, :3].T).as_rotvec()
        np.testing.assert_allclose(e[3:], ref, atol=1e-9)
    np.testing.assert_array_equal(se3.pose_error(X_ref, X_ref), 0.0)


def test_pose_error_is_a_first_order_twist(rng):
    """For a small twist t applied as X_ref = [exp(ω)R, p + v], pose_error ≈ t."""
    X = _random_pose(rng)
    t = 1e-6 * rng.normal(size=6)
    X_ref = X.copy()
    X_ref[:3, :3] = so3.exp_so3(t[3:]) @ X[:3, :3]
    X_ref[:3, 3] += t[:3]
    np.testing.assert_allclose(se3.pose_error(X_ref, X), t, atol=1e-15)
