"""The document's named Jacobians J_car5, J_car6, J_rcm, J_all (eqs. 7–14).

``method="geometric"`` must equal finite differences of FK (it is the FK-consistent form);
``method="literal"`` evaluates the draft as written and must differ where the draft is wrong
(docs/kinematics.md, "Deviations from the draft").
"""

from __future__ import annotations

import numpy as np
import pytest

import rcmarm
from helpers import fd_jacobian, load_model, random_q, write_rcm_arm

WHICH = ("car5", "car6", "rcm", "all")
FD_TOL = 1e-6


def _point_frame(robot, which: str) -> int:
    """car5/car6 are Jacobians at p_car (the roll-joint frame's origin); rcm/all at p_eef."""
    return robot.arm.car_frame if which in ("car5", "car6") else robot.arm.eef_frame


@pytest.mark.parametrize("which", WHICH)
def test_geometric_matches_finite_differences(arm_model, rng, which):
    robot = arm_model
    f = _point_frame(robot, which)
    cols = list(robot.arm.indices(which))
    worst = 0.0
    for q in random_q(robot, rng, 10):
        J = robot.arm_jacobian(q, which, method="geometric")
        assert J.shape == (6, len(cols))
        Jfd = fd_jacobian(lambda qq: robot.pose(qq, f), q)[:, cols]
        worst = max(worst, float(np.abs(J - Jfd).max(initial=0.0)))
        np.testing.assert_allclose(J, robot.jacobian(q, f)[:, cols], rtol=0, atol=1e-12)
    assert worst <= FD_TOL, worst


def test_column_sets(arm_model):
    arm, names = arm_model.arm, arm_model.actuated_joint_names
    d = arm.description
    assert [names[i] for i in arm.indices("car5")] == list(d.cartesian_joints)
    assert [names[i] for i in arm.indices("car6")] == [*d.cartesian_joints, d.roll_joint]
    assert len(arm.indices("rcm")) == 6
    assert arm.indices("all") == (*arm.indices("car5"), *arm.indices("rcm"))


def test_car_frame_is_the_roll_joint_frame(arm_model):
    arm = arm_model.arm
    assert arm_model.tree.joint_names[arm.car_frame] == arm.description.roll_joint


def test_arm_v1_column_sets(arm_v1):
    """Document: car5 = q1..q5, car6 = q1..q6, rcm = q6..q11, all = q1..q11."""
    names = arm_v1.actuated_joint_names
    assert [names[i] for i in arm_v1.arm.indices("all")] == list(names)
    assert [names[i] for i in arm_v1.arm.indices("car6")] == list(names[:6])
    assert [names[i] for i in arm_v1.arm.indices("rcm")] == list(names[5:])
    assert arm_v1.frame_names[arm_v1.arm.car_frame] == "Link6"
    assert arm_v1.frame_names[arm_v1.arm.eef_frame] == "Link13"


def test_unknown_which_and_method(psm):
    with pytest.raises(ValueError, match="car5"):
        psm.arm_jacobian(psm.home, "car7")
    with pytest.raises(ValueError, match="geometric"):
        psm.arm_jacobian(psm.home, "rcm", method="exact")


@pytest.mark.parametrize("name", ["panda", "ur5", "kinova"])
def test_robot_without_arm_description(name):
    robot = load_model(name)
    assert robot.arm is None
    with pytest.raises(rcmarm.ArmDescriptionError, match="arm description"):
        robot.arm_jacobian(robot.home, "rcm")


# ---------------------------------------------------------------- the draft as written
def _wrist_offset(robot, q) -> float:
    """|p_eef − p_wr|: distance from the first wrist joint's origin to the end effector."""
    X = robot.fk(q)
    wr = robot.tree.moving_frame[robot.joint_names.index(
        robot.actuated_joint_names[robot.arm.wrist[0]])]
    return float(np.linalg.norm(X[robot.arm.eef_frame, :3, 3] - X[wr, :3, 3]))


def test_literal_rcm_is_off_by_the_wrist_offset(arm_model, rng):
    """Eqs. 11–13 evaluate B at the wrist origin p_wr but use it at p_eef: with a wrist
    offset (9.1 mm on both arms) J_rcm literal misses ω × (p_eef − p_wr)."""
    robot = arm_model
    q = random_q(robot, rng)
    off = _wrist_offset(robot, q)
    assert off > 5e-3
    cols = list(robot.arm.indices("rcm"))
    Jfd = fd_jacobian(lambda qq: robot.pose(qq, robot.arm.eef_frame), q)[:, cols]
    Jl = robot.arm_jacobian(q, "rcm", method="literal")
    diff = np.abs(Jl - Jfd).max()
    assert diff > 1e-3
    assert diff <= off + 1e-6  # |Δv| = |ω × (p_eef − p_wr)| <= offset for unit ω
    np.testing.assert_allclose(Jl[3:], Jfd[3:], atol=FD_TOL)  # the angular rows are right


def test_literal_all_has_its_cartesian_columns_at_p_car(arm_v1, rng):
    """Eq. 14 puts J_car5 (at p_car) beside J_rcm (at p_eef): its Cartesian columns are the
    velocity of p_car, not of the end effector."""
    robot = arm_v1
    q = random_q(robot, rng)
    n5 = len(robot.arm.indices("car5"))
    Jl = robot.arm_jacobian(q, "all", method="literal")
    np.testing.assert_allclose(Jl[:, :n5], robot.arm_jacobian(q, "car5", method="literal"),
                               atol=1e-14)
    Jfd = fd_jacobian(lambda qq: robot.pose(qq, robot.arm.eef_frame), q)
    assert np.abs(Jl[:, :n5] - Jfd[:, :n5]).max() > 1e-3
    assert np.abs(Jl - Jfd).max() > 1e-3


def test_literal_car_columns_of_prismatic_joints(arm_v1, rng):
    """Eqs. 7–8 give every column as [z × (p_car − p_i); z]; for a prismatic joint it must be
    [z; 0] (Arm V1.0's Joint1..3 are prismatic). Revolute columns are right."""
    robot = arm_v1
    q = random_q(robot, rng)
    cols = list(robot.arm.indices("car6"))
    prism = [c for c, a in enumerate(cols) if robot.joint_types[a] == "prismatic"]
    rev = [c for c, a in enumerate(cols) if robot.joint_types[a] != "prismatic"]
    assert prism and rev
    Jl = robot.arm_jacobian(q, "car6", method="literal")
    Jfd = fd_jacobian(lambda qq: robot.pose(qq, robot.arm.car_frame), q)[:, cols]
    assert np.abs(Jl[:, prism] - Jfd[:, prism]).max() > 1e-3
    np.testing.assert_allclose(Jl[:, rev], Jfd[:, rev], atol=FD_TOL)


def test_literal_pitch_axis_on_arm_v1(arm_v1, rng):
    """Eq. 10 takes the pitch axis as z7; the coupled axes give Σ A[k,7] z_k = z7 − z8 + z9,
    which equals z7 on Arm V1.0 because its three pitch axes are parallel and point the same
    way in the base frame."""
    robot = arm_v1
    q = random_q(robot, rng)
    X = robot.fk(q)
    z = {n: X[robot.frame_id(n), :3, :3] @ robot.tree.axis[robot.frame_id(n)]
         for n in ("Link7", "Link8", "Link9")}
    np.testing.assert_allclose(z["Link7"], z["Link8"], atol=1e-12)
    np.testing.assert_allclose(z["Link7"], z["Link9"], atol=1e-12)
    c = robot.arm.indices("rcm").index(robot.arm.pitch)
    Jl = robot.arm_jacobian(q, "rcm", method="literal")
    Jg = robot.arm_jacobian(q, "rcm")
    np.testing.assert_allclose(Jl[3:, c], Jg[3:, c], atol=1e-12)


def test_literal_equals_geometric_without_wrist_offset(rng, tmp_path):
    """Where the draft's assumptions hold (revolute Cartesian joints, no wrist offset, eef at
    the wrist origin), literal = geometric for car6 and rcm: the literal code is the draft."""
    robot = write_rcm_arm(tmp_path, wrist_offset=0.0)
    q = random_q(robot, rng)
    for which in ("car6", "rcm"):
        np.testing.assert_allclose(robot.arm_jacobian(q, which, method="literal"),
                                   robot.arm_jacobian(q, which), atol=1e-12)
