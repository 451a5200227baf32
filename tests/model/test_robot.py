"""The Robot: input checks, frame lookup, and the RCM property of the RCM arms."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import rcmarm
from helpers import (
    PSM_URDF,
    bundled_available,
    load_model,
    random_q,
    rcm_arm_urdf,
    write_rcm_arm,
)


# ---------------------------------------------------------------- input checks
@pytest.mark.parametrize("bad, word", [
    ([0.0, 0.0], "shape"),
    (np.zeros((1, 7)), "shape"),
    (np.zeros(8), "shape"),
    ([0, 0, 0, math.nan, 0, 0, 0], "NaN"),
    ([0, 0, 0, 0, math.inf, 0, 0], "NaN or inf"),
    (["a"] * 7, "numbers"),
    (None, "shape"),
])
def test_bad_q(psm, bad, word):
    for call in (psm.fk, psm.q_urdf, lambda q: psm.jacobian(q, 0),
                 lambda q: psm.arm_jacobian(q, "rcm"), psm.within_limits):
        with pytest.raises(rcmarm.ConfigurationError, match=word):
            call(bad)


def test_bad_q_names_the_joint(psm):
    q = np.zeros(7)
    q[3] = math.nan
    with pytest.raises(rcmarm.ConfigurationError, match="roll"):
        psm.fk(q)
    with pytest.raises(rcmarm.ConfigurationError, match=r"\(7,\)"):
        psm.fk(np.zeros(3))


@pytest.mark.parametrize("bad", [np.zeros(7), np.zeros((2, 6)), [[math.nan] * 7], [["x"] * 7],
                                 [[0.0] * 7, [0.0] * 6]])
def test_bad_batch(psm, bad):
    with pytest.raises(rcmarm.ConfigurationError):
        psm.fk_batch(bad)


def test_unknown_frame_lists_the_valid_names(psm):
    with pytest.raises(rcmarm.FrameNotFoundError) as info:
        psm.pose(psm.home, "PSM1_tooltip")
    e = info.value
    assert e.name == "PSM1_tooltip"
    assert e.valid == list(psm.frame_names)
    assert "valid frames" in str(e) and "PSM1_tool_tip_link" in str(e)
    assert isinstance(e, KeyError)
    for bad in (len(psm.frame_names), -1, None):
        with pytest.raises(rcmarm.FrameNotFoundError):
            psm.frame_id(bad)
    with pytest.raises(rcmarm.FrameNotFoundError):
        psm.jacobian(psm.home, "nope")
    with pytest.raises(rcmarm.FrameNotFoundError):
        psm.fk_batch(np.zeros((1, 7)), frame="nope")


def test_unknown_joint_lists_the_valid_names(psm):
    assert psm.joint_id("insertion") == 2
    with pytest.raises(rcmarm.JointNotFoundError, match="valid joints: yaw, pitch"):
        psm.joint_id("pitch_2")  # a coupled joint is not in q


def test_within_limits_and_home(model):
    assert model.within_limits(model.home)
    assert np.all(model.lower <= model.upper)
    q = model.home.copy()
    k = int(np.argmax(np.isfinite(model.upper)))
    if np.isfinite(model.upper[k]):
        q[k] = model.upper[k] + 1e-3
        assert not model.within_limits(q)
        assert model.within_limits(q, tol=2e-3)


def test_home(arm_v1, psm):
    np.testing.assert_array_equal(arm_v1.home, np.zeros(11))
    np.testing.assert_array_equal(psm.home, [0, 0, 0.1, 0, 0, 0, 0])
    h = psm.home
    h[0] = 1.0  # a copy
    assert psm.home[0] == 0.0


def test_repr(psm):
    assert repr(psm) == "Robot(name='PSM1', n=7, frames=19, arm=yes)"


# ---------------------------------------------------------------- the RCM property
def _ins_frame(robot) -> int:
    name = robot.actuated_joint_names[robot.arm.insertion]
    return int(robot.tree.moving_frame[robot.joint_names.index(name)])


def _instrument_axis(robot, q):
    """A point on the instrument axis and its direction, found without the model's axis data:
    the insertion link's origin, and the direction that insertion moves the end effector."""
    h = 1e-3  # a prismatic joint moves points linearly: any step is exact
    dq = np.zeros(robot.n)
    dq[robot.arm.insertion] = h
    d = robot.pose(q + dq, robot.arm.eef_frame)[:3, 3] - robot.pose(q - dq, robot.arm.eef_frame)[:3, 3]
    return robot.fk(q)[_ins_frame(robot), :3, 3], d / np.linalg.norm(d)


def _line_distance(p, u, x) -> float:
    r = x - p
    return float(np.linalg.norm(r - (r @ u) * u))


def test_check_rcm(arm_model):
    c = arm_model.check_rcm()
    assert c.max_axis_distance <= 1e-9
    assert c.max_rcm_motion <= 1e-9
    assert c.ok and c.n_samples == 200


def test_instrument_axis_passes_through_the_rcm(arm_model, rng):
    """For random q (all joints), the instrument axis line contains the RCM frame's origin."""
    worst = 0.0
    for q in random_q(arm_model, rng, 100):
        p, u = _instrument_axis(arm_model, q)
        worst = max(worst, _line_distance(p, u, arm_model.pose(q, arm_model.arm.rcm_frame)[:3, 3]))
    assert worst <= 1e-9, worst


def test_rcm_frame_is_fixed_while_the_spherical_arm_moves(arm_model, rng):
    """Cartesian joints fixed, roll/pitch/insertion/instrument roll/wrist random: the RCM frame
    origin does not move, and the instrument body point at the RCM stays at the RCM while
    roll, pitch and instrument roll move (insertion fixed)."""
    robot, arm = arm_model, arm_model.arm
    ins = _ins_frame(robot)
    for _ in range(5):
        base = random_q(robot, rng)
        Q = random_q(robot, rng, 50)
        Q[:, list(arm.cartesian)] = base[list(arm.cartesian)]
        X = robot.fk_batch(Q)
        p_rcm = X[:, arm.rcm_frame, :3, 3]
        assert np.abs(p_rcm - p_rcm[0]).max() <= 1e-12
        Q[:, arm.insertion] = base[arm.insertion]
        Q[:, list(arm.wrist)] = base[list(arm.wrist)]
        X = robot.fk_batch(Q)
        # the body point of the instrument (insertion link) at the RCM, in configuration 0
        b = np.linalg.solve(X[0, ins], np.append(p_rcm[0], 1.0))
        moved = np.einsum("nij,j->ni", X[:, ins], b)[:, :3]
        assert np.abs(moved - p_rcm[0]).max() <= 1e-9
        # so every instrument point keeps its distance to the RCM (README check on the PSM)
        r = np.linalg.norm(X[:, arm.eef_frame, :3, 3] - p_rcm[0], axis=1)
        assert np.ptp(r) <= 1e-9


def test_roll_axis_passes_through_the_rcm(arm_model, rng):
    robot, arm = arm_model, arm_model.arm
    for q in random_q(robot, rng, 20):
        X = robot.fk(q)
        z = X[arm.car_frame, :3, :3] @ robot.tree.axis[arm.car_frame]
        assert _line_distance(X[arm.car_frame, :3, 3], z, X[arm.rcm_frame, :3, 3]) <= 1e-9


def test_check_rcm_detects_a_broken_rcm(tmp_path):
    """Move one parallelogram pivot by 1 mm: the RCM is lost and check_rcm says so."""
    good = write_rcm_arm(tmp_path)
    assert good.check_rcm().ok
    xml = rcm_arm_urdf().replace('origin xyz="0.4 0 -0.2"', 'origin xyz="0.401 0 -0.2"')
    assert xml != rcm_arm_urdf()
    (tmp_path / "rcm_arm.urdf").write_text(xml)
    with pytest.warns(rcmarm.RcmarmWarning, match="from the instrument line"):
        broken = rcmarm.load_robot(tmp_path / "rcm_arm.toml")  # said at load, too
    c = broken.check_rcm()
    assert not c.ok and c.max_axis_distance > 1e-4


def test_auto_rcm_on_the_psm(tmp_path, rng):
    """rcm_frame = "auto": the RCM is found where the roll and insertion axes meet; on the PSM
    it is PSM1_RCM_link's origin."""
    toml = tmp_path / "psm_auto.toml"
    toml.write_text(f'urdf = "{PSM_URDF.resolve()}"\neef_frame = "PSM1_wrist_yaw_link"\n'
                    'rcm_frame = "auto"\nroll_joint = "yaw"\nhome = [0, 0, 0.1, 0, 0, 0, 0]\n')
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        robot = rcmarm.load_robot(toml)
    arm = robot.arm
    names = robot.actuated_joint_names
    assert robot.frame_names[arm.rcm_frame] == "rcm"
    # inferred along the chain after the roll joint: pitch, the first prismatic joint, the
    # next revolute joint, then the rest of the chain to the end effector
    assert [names[i] for i in arm.spherical] == ["yaw", "pitch", "insertion", "roll",
                                                 "wrist_pitch", "wrist_yaw"]
    for q in random_q(robot, rng, 50):
        np.testing.assert_allclose(robot.pose(q, "rcm")[:3, 3],
                                   robot.pose(q, "PSM1_RCM_link")[:3, 3], atol=1e-9)
    assert robot.check_rcm().max_axis_distance <= 1e-9


def test_auto_rcm_on_the_synthetic_arm(tmp_path, rng):
    robot = write_rcm_arm(tmp_path, rcm="auto")
    assert robot.frame_names[robot.arm.rcm_frame] == "rcm"
    for q in random_q(robot, rng, 20):
        np.testing.assert_allclose(robot.pose(q, "rcm")[:3, 3], robot.pose(q, "rcm_link")[:3, 3],
                                   atol=1e-12)


@pytest.mark.skipif(not bundled_available(), reason="bundled Arm V1.0 not there yet")
def test_auto_rcm_on_arm_v1(tmp_path, rng):
    src = rcmarm.model.bundled_model_path()
    text = src.read_text().replace('urdf = "arm_v1.urdf"',
                                   f'urdf = "{(src.parent / "arm_v1.urdf").resolve()}"')
    text = text.replace('rcm_frame = "rcm"', 'rcm_frame = "auto"')
    assert 'rcm_frame = "auto"' in text
    (tmp_path / "auto.toml").write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        robot = rcmarm.load_robot(tmp_path / "auto.toml")
    assert robot.frame_names[robot.arm.rcm_frame] == "rcm_auto"  # "rcm" is taken
    for q in random_q(robot, rng, 20):
        np.testing.assert_allclose(robot.pose(q, "rcm_auto")[:3, 3],
                                   robot.pose(q, "rcm")[:3, 3], atol=1e-9)


def test_check_rcm_needs_an_arm():
    with pytest.raises(rcmarm.ArmDescriptionError):
        load_model("ur5").check_rcm()
