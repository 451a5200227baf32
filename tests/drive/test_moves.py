"""Smooth moves: the planned trajectories against their limits, their end points, and their
velocities against finite differences of their positions."""

import numpy as np
import pytest

from rcmarm.drive import CartesianMove, JointMove, MoveLimits
from rcmarm.exceptions import DriveError
from rcmarm.kinematics.so3 import log_so3, rotation_angle, rpy_to_matrix


def _samples(mv, dt=1e-3):
    ts = np.arange(0.0, mv.duration + 5 * dt, dt)
    return ts, [mv.at(t) for t in ts]


def test_joint_move_within_limits_and_synchronised():
    rng = np.random.default_rng(3)
    for _ in range(20):
        q0, q1 = rng.uniform(-1, 1, 5), rng.uniform(-1, 1, 5)
        v, a = rng.uniform(0.2, 1.0, 5), rng.uniform(1.0, 5.0, 5)
        j = a * 20
        mv = JointMove(q0, q1, v, a, j)
        ts, s = _samples(mv)
        P = np.array([p for p, _ in s])
        V = np.array([vv for _, vv in s])
        np.testing.assert_allclose(P[0], q0, atol=1e-12)
        np.testing.assert_allclose(P[-1], q1, atol=1e-12)
        assert np.all(np.abs(V) <= v * (1 + 1e-9))
        # the sampled positions move at the reported velocity (central differences)
        fd = (P[2:] - P[:-2]) / (ts[2:] - ts[:-2])[:, None]
        np.testing.assert_allclose(fd, V[1:-1], atol=a.max() * 2e-3)
        acc = np.diff(V, axis=0) / 1e-3
        assert np.all(np.abs(acc) <= a * (1 + 1e-6) + 1e-9)
        # time-synchronised: every joint still moving until close to the end
        moving = np.abs(V[len(ts) // 2]) > 0
        assert moving[np.abs(q1 - q0) > 1e-6].all()


def test_cartesian_move_is_a_line_and_a_slerp_within_limits():
    X0, X1 = np.eye(4), np.eye(4)
    X0[:3, 3] = [0.1, 0.0, 0.2]
    X1[:3, :3] = rpy_to_matrix([0.3, -0.2, 0.5])
    X1[:3, 3] = [0.13, 0.02, 0.18]
    lim = MoveLimits(v=0.02, a=0.1, j=1.0, w=0.3, alpha=1.0, jerk_w=10.0)
    mv = CartesianMove(X0, X1, lim)
    ts, s = _samples(mv)
    np.testing.assert_allclose(s[0][0], X0, atol=1e-12)
    np.testing.assert_allclose(s[-1][0], X1, atol=1e-12)
    d = X1[:3, 3] - X0[:3, 3]
    axis = log_so3(X1[:3, :3]) / rotation_angle(X1[:3, :3])
    for X, tw in s:
        p = X[:3, 3] - X0[:3, 3]
        # on the segment
        assert np.linalg.norm(np.cross(p, d)) <= 1e-12
        # the rotation is about the one axis of the slerp
        w = log_so3(X0[:3, :3].T @ X[:3, :3])
        assert np.linalg.norm(np.cross(w, axis)) <= 1e-9
        assert np.linalg.norm(tw[:3]) <= lim.v * (1 + 1e-9)
        assert np.linalg.norm(tw[3:]) <= lim.w * (1 + 1e-9)
    # the twist is the derivative of the pose (finite differences)
    h = 1e-6
    for t in np.linspace(0.05, mv.duration - 0.05, 7):
        (Xa, _), (Xb, _), (_, tw) = mv.at(t - h), mv.at(t + h), mv.at(t)
        v = (Xb[:3, 3] - Xa[:3, 3]) / (2 * h)
        w = log_so3(Xb[:3, :3] @ Xa[:3, :3].T) / (2 * h)
        np.testing.assert_allclose(tw, np.r_[v, w], atol=1e-7)


def test_pure_rotation_and_zero_moves():
    X0, X1 = np.eye(4), np.eye(4)
    X1[:3, :3] = rpy_to_matrix([0.0, 0.0, 1.0])
    mv = CartesianMove(X0, X1, MoveLimits(w=0.5))
    assert mv.duration >= 1.0 / 0.5  # 1 rad at 0.5 rad/s at best
    still = CartesianMove(X0, X0, MoveLimits())
    assert still.duration == 0.0
    np.testing.assert_array_equal(still.at(0.0)[0], X0)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), True])
def test_bad_limits(bad):
    with pytest.raises(DriveError, match="move limit v"):
        MoveLimits(v=bad)


def test_a_move_at_a_profile_boundary_is_planned():
    # 2 mm at the default limits: ruckig 0.19 alone fails ("error in step 1"), both limits
    # being met at the same instant
    from rcmarm.drive.moves import CartesianMove, MoveLimits

    X0, X1 = np.eye(4), np.eye(4)
    X1[2, 3] = -0.0020000000000000018
    mv = CartesianMove(X0, X1, MoveLimits())
    assert 0.4 <= mv.duration <= 0.401
    X, tw = mv.at(mv.duration / 2)
    assert abs(X[2, 3] - X1[2, 3] / 2) <= 1e-9 and np.linalg.norm(tw[:3]) <= 0.02 * (1 + 1e-9)
