"""CRTK parity: measured_js unpacks as a dVRK script expects, the velocity and relative
commands, measured_jf from a plant with efforts (MuJoCo's static balance as the reference)."""

import math
import warnings

import numpy as np
import pytest

import rcmarm
from helpers import manual_arm as manual
from helpers import run_move as run
from rcmarm.drive import Arm, Server, connect
from rcmarm.exceptions import DriveError, TargetRefused
from rcmarm.kinematics.so3 import rot_z, rotation_angle


@pytest.fixture(scope="module")
def robot():
    return rcmarm.load_robot()


def test_measured_js_unpacks_as_the_dvrk_s(robot):
    arm = manual(robot)
    q1 = arm.setpoint_jp()
    q1[5] += 0.05
    arm.move_jp(q1)
    arm.step(40)  # moving
    position, velocity, effort, time = arm.measured_js()
    np.testing.assert_array_equal(position, arm.measured_jp())
    np.testing.assert_array_equal(velocity, arm.measured_jv())
    assert np.abs(velocity).max() > 0
    assert effort.shape == (0,)  # the kinematic plant measures no efforts
    assert time == pytest.approx(40 * arm.dt)  # the plant's clock: 40 periods
    assert arm.measured_js().name == arm.joint_names
    with pytest.raises(DriveError, match="no joint efforts"):
        arm.measured_jf()
    p, v, e, t = arm.setpoint_js()
    np.testing.assert_array_equal(p, arm.setpoint_jp())


def test_measured_js_of_a_remote_arm():
    with Server(Arm(), "tcp://127.0.0.1:0") as server:
        c = connect(server.address)
        position, velocity, effort, time = c.measured_js()
        np.testing.assert_allclose(position, server.arms["arm"].measured_jp())
        assert velocity.shape == position.shape and effort.shape == (0,) and time >= 0
        assert c.measured_js().name == c.joint_names
        c.close()


def test_servo_jv_moves_the_set_point_at_the_velocity(robot):
    arm = manual(robot)
    q0 = arm.setpoint_jp()
    v = np.zeros(len(q0))
    v[5], v[7] = 0.2, -0.01  # pitch [rad/s], insertion [m/s]
    for _ in range(30):
        arm.servo_jv(v)
        arm.step()
    np.testing.assert_allclose(arm.setpoint_jp(), q0 + 30 * arm.dt * v, atol=1e-12)
    arm.step(round(arm.stream_timeout / arm.dt) + 5)  # the stream stops: it holds
    sp = arm.setpoint_jp()
    arm.step(100)
    np.testing.assert_array_equal(arm.setpoint_jp(), sp)
    assert arm.incision_distance() <= 1e-9
    with pytest.raises(TargetRefused, match="over its limit"):
        arm.servo_jv(10 * arm.velocity_limit * (np.arange(len(q0)) == 5))


def test_servo_cv_moves_the_tool_at_the_twist(robot):
    arm = manual(robot)
    X0 = arm.measured_cp()
    tw = np.array([0.01, -0.005, 0.0, 0.0, 0.0, 0.0])  # [m/s]
    n = 500
    for _ in range(n):
        arm.servo_cv(tw)
        arm.step()
    moved = arm.measured_cp()[:3, 3] - X0[:3, 3]
    # the feed-forward tracks the moving reference: within 0.1 mm of v t
    np.testing.assert_allclose(moved, tw[:3] * n * arm.dt, atol=1e-4)
    assert arm.incision_distance() <= 1e-9
    with pytest.raises(TargetRefused, match="v_max"):
        arm.servo_cv([1.0, 0, 0, 0, 0, 0])


def test_relative_commands(robot):
    arm = manual(robot)
    q0 = arm.setpoint_jp()
    dq = np.zeros(len(q0))
    dq[5:8] = [0.03, -0.02, 0.005]
    h = arm.move_jr(dq)
    run(arm, h)
    np.testing.assert_allclose(arm.measured_jp(), q0 + dq, atol=1e-12)
    X0 = arm.setpoint_cp()
    dX = np.eye(4)
    dX[:3, 3] = [0.004, 0.0, -0.006]
    dX[:3, :3] = rot_z(0.05)
    h = arm.move_cr(dX)
    run(arm, h)
    assert h.status == "done", h.reason
    X = arm.measured_cp()
    prm = arm.controller.params
    assert np.linalg.norm(X[:3, 3] - (X0[:3, 3] + dX[:3, 3])) <= prm.p_eps
    assert rotation_angle(X[:3, :3].T @ rot_z(0.05) @ X0[:3, :3]) <= prm.theta_eps
    # streamed relative set-points, from the current set-point each time
    q1 = arm.setpoint_jp()
    arm.servo_jr(0.01 * (np.arange(len(q1)) == 5))
    arm.step(20)
    assert arm.setpoint_jp()[5] == pytest.approx(q1[5] + 0.01)
    Xs = arm.setpoint_cp()
    d = np.eye(4)
    d[2, 3] = -0.001
    arm.servo_cr(d)  # 1 mm down from the current set-point's pose
    arm.step()
    np.testing.assert_allclose(arm._cmd.target[:3, 3], Xs[:3, 3] + [0, 0, -0.001], atol=1e-15)
    arm.step(20)
    assert arm.setpoint_cp()[2, 3] < Xs[2, 3] - 1e-4  # on its way


def test_measured_jf_of_mujoco_balances_gravity():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        arm = Arm(plant="mujoco").start(thread=False)
    arm.step(3000)  # settle under gravity and the servos
    assert np.abs(arm.measured_jv()).max() < 1e-3
    f = arm.measured_jf()
    position, velocity, effort, time = arm.measured_js()
    np.testing.assert_array_equal(effort, f)
    # static balance (the equation of motion at rest): the actuators hold what gravity
    # pulls (the bias force) less what the passive and constraint forces take
    d, pl = arm.plant.data, arm.plant
    bias = d.qfrc_bias[pl._io.va][arm._idx]
    rest = (d.qfrc_bias - d.qfrc_passive - d.qfrc_constraint - d.qfrc_applied)[pl._io.va][arm._idx]
    assert np.abs(bias).max() > 1.0  # there is a load to hold
    np.testing.assert_allclose(f, rest, atol=1e-3 * np.abs(bias).max())
    assert math.isfinite(float(f.sum()))
