"""The geometric Jacobian ``robot.jacobian`` against finite differences of FK and Pinocchio."""

from __future__ import annotations

import numpy as np
import pytest

import rcmarm
from helpers import (
    PinRef,
    distal_frame,
    fd_jacobian,
    fd_point_jacobian,
    random_q,
    reference_q_urdf,
)

FD_TOL = 1e-6
PIN_TOL = 1e-12
N_Q = 8


def _fd_all_frames(robot, q, h=1e-6):
    """Central differences of every frame at once: (n_frames, 6, n)."""
    X = robot.fk(q)
    J = np.zeros((X.shape[0], 6, robot.n))
    for i in range(robot.n):
        dq = np.zeros(robot.n)
        dq[i] = h
        Xp, Xm = robot.fk(q + dq), robot.fk(q - dq)
        J[:, :3, i] = (Xp[:, :3, 3] - Xm[:, :3, 3]) / (2 * h)
        W = (Xp[:, :3, :3] - Xm[:, :3, :3]) / (2 * h) @ np.swapaxes(X[:, :3, :3], 1, 2)
        J[:, 3:, i] = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=1)
    return J


def test_jacobian_every_frame_vs_finite_differences(model, rng):
    worst = 0.0
    for q in random_q(model, rng, N_Q):
        Jfd = _fd_all_frames(model, q)
        for f in range(len(model.frame_names)):
            J = model.jacobian(q, f)
            assert J.shape == (6, model.n)
            worst = max(worst, float(np.abs(J - Jfd[f]).max()))
    assert worst <= FD_TOL, worst


def test_jacobian_of_a_point_vs_finite_differences(model, rng):
    frames = (*model.frame_names[1::3], distal_frame(model))
    worst = 0.0
    for q in random_q(model, rng, 4):
        for name in frames:
            point = rng.uniform(-0.3, 0.3, 3)
            J = model.jacobian(q, name, point=point)
            worst = max(worst, float(np.abs(J - fd_point_jacobian(model, name, q, point)).max()))
    assert worst <= FD_TOL, worst


def test_point_shifts_only_the_linear_part(model, rng):
    q = random_q(model, rng)
    name = distal_frame(model)
    point = np.array([0.1, -0.2, 0.05])
    J0, Jp = model.jacobian(q, name), model.jacobian(q, name, point=point)
    R = model.pose(q, name)[:3, :3]
    np.testing.assert_array_equal(Jp[3:], J0[3:])
    np.testing.assert_allclose(Jp[:3], J0[:3] + np.cross(J0[3:].T, R @ point).T, atol=1e-14)


def test_jacobian_vs_pinocchio_local_world_aligned(model, rng):
    """Pinocchio's frame Jacobian (LOCAL_WORLD_ALIGNED, rows [v; ω]) mapped through the
    coupling: J = J_pin[:, idx_v of each URDF joint] @ A."""
    ref = PinRef(model)
    A = model.coupling.A
    links = [lk.name for lk in model.urdf.links]
    worst = 0.0
    for q in random_q(model, rng, N_Q):
        qu = reference_q_urdf(model, q)
        for name in links:
            worst = max(worst, float(np.abs(model.jacobian(q, name)
                                            - ref.jacobian(qu, name) @ A).max()))
    assert worst <= PIN_TOL, worst


def test_jacobian_of_a_point_vs_pinocchio(model, rng):
    ref = PinRef(model)
    A = model.coupling.A
    name = distal_frame(model)
    for q in random_q(model, rng, 4):
        point = rng.uniform(-0.3, 0.3, 3)
        Jp = ref.jacobian(reference_q_urdf(model, q), name, point=point) @ A
        np.testing.assert_allclose(model.jacobian(q, name, point=point), Jp, rtol=0,
                                   atol=PIN_TOL)


def test_root_frame_jacobian_is_zero(model, rng):
    np.testing.assert_array_equal(model.jacobian(random_q(model, rng), 0), 0.0)


def test_fd_reference_is_sensitive(model, rng):
    """The finite-difference reference sees a wrong column (so the tests above can fail)."""
    q = random_q(model, rng)
    name = distal_frame(model)
    J = model.jacobian(q, name)
    Jfd = fd_jacobian(lambda qq: model.pose(qq, name), q)
    k = int(np.argmax(np.abs(J).sum(axis=0)))
    J[:, k] *= -1.0
    assert np.abs(J - Jfd).max() > 1e-3


@pytest.mark.parametrize("point", [[0.0, 0.0], [np.nan, 0.0, 0.0], "abc"])
def test_bad_point(psm, point):
    with pytest.raises(rcmarm.ConfigurationError, match="point"):
        psm.jacobian(psm.home, "PSM1_tool_tip_link", point=point)
