"""SO(3) helpers against scipy.spatial.transform and hand-written formulas."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rcmarm.kinematics import so3


def _random_rotvecs(rng, n: int) -> np.ndarray:
    """Rotation vectors over the whole ball, plus the hard cases: angles within 1e-9 of π and
    tiny angles (1e-14 .. 1e-5), and exactly 0 and π."""
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    theta = np.concatenate([
        rng.uniform(0, np.pi, n // 4),
        np.pi - rng.uniform(0, 1e-9, n // 4),
        np.pi - 10.0 ** rng.uniform(-9, -2, n // 8),
        10.0 ** rng.uniform(-14, -5, n // 4),
    ])
    theta = np.concatenate([theta, np.zeros(n - theta.size)])
    theta[-1] = np.pi
    return u * theta[:, None]


def test_skew_and_vee(rng):
    r, v = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(so3.skew(r) @ v, np.cross(r, v), atol=1e-15)
    np.testing.assert_allclose(so3.vee(so3.skew(r)), r, atol=0)


@pytest.mark.parametrize("fn, axis", [(so3.rot_x, "x"), (so3.rot_y, "y"), (so3.rot_z, "z")])
def test_elementary_rotations(fn, axis, rng):
    for a in rng.uniform(-4, 4, 10):
        np.testing.assert_allclose(fn(a), Rotation.from_euler(axis, a).as_matrix(), atol=1e-15)


def test_rpy_convention_vs_scipy(rng):
    """URDF rpy is fixed-axis: R = Rz(y) Ry(p) Rx(r) = scipy's extrinsic 'xyz' (r, p, y)."""
    for rpy in rng.uniform(-np.pi, np.pi, (200, 3)):
        R = so3.rpy_to_matrix(rpy)
        np.testing.assert_allclose(R, Rotation.from_euler("xyz", rpy).as_matrix(), atol=1e-15)
        np.testing.assert_allclose(R, so3.rot_z(rpy[2]) @ so3.rot_y(rpy[1]) @ so3.rot_x(rpy[0]),
                                   atol=1e-15)


def test_rpy_round_trip(rng):
    for rpy in rng.uniform([-np.pi, -np.pi / 2, -np.pi], [np.pi, np.pi / 2, np.pi], (200, 3)):
        np.testing.assert_allclose(so3.rpy_to_matrix(so3.matrix_to_rpy(so3.rpy_to_matrix(rpy))),
                                   so3.rpy_to_matrix(rpy), atol=1e-14)
        np.testing.assert_allclose(so3.matrix_to_rpy(so3.rpy_to_matrix(rpy)), rpy, atol=1e-8)


@pytest.mark.parametrize("pitch", [np.pi / 2, -np.pi / 2])
def test_rpy_gimbal_lock(pitch):
    R = so3.rpy_to_matrix([0.3, pitch, -0.7])
    rpy = so3.matrix_to_rpy(R)
    assert rpy[0] == 0.0
    np.testing.assert_allclose(so3.rpy_to_matrix(rpy), R, atol=1e-12)


def test_exp_vs_scipy(rng):
    for w in _random_rotvecs(rng, 400):
        np.testing.assert_allclose(so3.exp_so3(w), Rotation.from_rotvec(w).as_matrix(),
                                   atol=1e-15)


def test_log_vs_scipy_and_round_trip(rng):
    """log(R) equals scipy's as_rotvec (to 1e-9 at every angle, near π and near 0 included);
    exp(log(R)) = R to 1e-14."""
    worst = 0.0
    for w in _random_rotvecs(rng, 400):
        R = Rotation.from_rotvec(w).as_matrix()
        v = so3.log_so3(R)
        ref = Rotation.from_matrix(R).as_rotvec()
        theta = np.linalg.norm(ref)
        if np.pi - theta < 1e-12:  # at π, w and −w are the same rotation
            ref = ref if ref @ v >= 0 else -ref
        worst = max(worst, float(np.abs(v - ref).max()))
        np.testing.assert_allclose(so3.exp_so3(v), R, atol=1e-14)
        assert np.linalg.norm(v) <= np.pi + 1e-15
    assert worst <= 1e-9, worst


def test_log_recovers_the_rotation_vector(rng):
    """The input rotation vector itself comes back (|θ| < π), relative error 1e-9."""
    for w in _random_rotvecs(rng, 400)[:-1]:
        v = so3.log_so3(so3.exp_so3(w))
        assert np.linalg.norm(v - w) <= 1e-9 * max(1.0, np.linalg.norm(w)) + 1e-15


def test_log_tiny_angle_is_relative_accurate():
    for t in (1e-14, 1e-10, 1e-7, 1e-5):
        w = np.array([t, -2 * t, 0.5 * t])
        np.testing.assert_allclose(so3.log_so3(so3.exp_so3(w)), w, rtol=1e-9, atol=0)
    np.testing.assert_array_equal(so3.log_so3(np.eye(3)), 0.0)


def test_log_near_pi_is_not_the_draft_eq18(rng):
    """Eq. 18's η = vee(R − Rᵀ)/2 = sin θ · u: not a unit vector, and ~0 near π; log_so3 gives
    θ·u with |u| = 1."""
    u = np.array([1.0, 2.0, -2.0]) / 3.0
    R = so3.exp_so3((np.pi - 1e-9) * u)
    eta = so3.vee(R)
    assert np.linalg.norm(eta) < 1e-8
    v = so3.log_so3(R)
    np.testing.assert_allclose(v, (np.pi - 1e-9) * u, atol=1e-9)


def test_rotation_angle(rng):
    for w in _random_rotvecs(rng, 400):
        R = so3.exp_so3(w)
        ref = Rotation.from_matrix(R).magnitude()
        assert abs(so3.rotation_angle(R) - ref) <= 1e-12
        assert abs(so3.rotation_angle(R) - np.linalg.norm(w)) <= 1e-12


def test_axis_angle_matches_exp(rng):
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    np.testing.assert_allclose(so3.axis_angle_to_matrix(u, 0.7), so3.exp_so3(0.7 * u), atol=1e-15)


def test_is_rotation_against_the_matrix_form():
    """``is_rotation`` (Python floats) against the rule written with numpy arrays,
    ``|RᵀR − I| ≤ tol`` entrywise and ``det R ≥ 0``: rotations, perturbed ones on both sides of
    the tolerance, reflections, scaled ones, NaN and inf."""
    from rcmarm.kinematics.so3 import exp_so3, is_rotation

    def rule(R, tol=1e-6):
        return bool(np.abs(R.T @ R - np.eye(3)).max() <= tol and np.linalg.det(R) >= 0)

    rng = np.random.default_rng(17)
    seen = {True: 0, False: 0}
    for k in range(4000):
        R = exp_so3(rng.normal(size=3))
        kind = k % 5
        if kind == 1:
            R = R + rng.normal(size=(3, 3)) * 10 ** rng.uniform(-8, -5)
        elif kind == 2:
            R = -R  # a reflection: det -1
        elif kind == 3:
            R = R * (1 + 10 ** rng.uniform(-8, -5))
        elif kind == 4:
            R = R.copy()
            R[rng.integers(3), rng.integers(3)] = np.nan if k % 2 else np.inf
        assert is_rotation(R) == rule(R), R
        seen[rule(R)] += 1
    assert min(seen.values()) > 500
    assert not is_rotation(np.zeros((3, 3)))
    with pytest.raises(ValueError):
        is_rotation(np.eye(4))
