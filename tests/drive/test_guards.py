"""Guarded commands of rcmarm.Arm: goals checked against what the arm can reach, bounded
moves, hostile numbers refused cleanly, streamed set-points never chased far, a stopped
stream held where the arm is, the RCM kept on the incision by joint moves."""

import math
import warnings

import numpy as np
import pytest

import rcmarm
from helpers import manual_arm as manual
from helpers import run_move as run
from rcmarm.drive import Arm
from rcmarm.drive.moves import CartesianMove, JointMove, MoveLimits
from rcmarm.exceptions import ConfigurationError, DriveError, RcmarmError, TargetRefused
from rcmarm.sim import KinematicPlant


@pytest.fixture(scope="module")
def robot():
    return rcmarm.load_robot()


def _refused(fn, reason):
    with pytest.raises(TargetRefused) as e:
        fn()
    assert e.value.reason == reason, e.value
    assert "\n" not in str(e.value)
    return e.value


def test_move_cp_refuses_an_unreachable_goal_saying_why(robot):
    arm = manual(robot)
    X0 = arm.measured_cp()
    p_rcm = arm.measured_rcm()
    u = (X0[:3, 3] - p_rcm) / np.linalg.norm(X0[:3, 3] - p_rcm)  # the shaft, outward
    q = arm.setpoint_jp()

    def at(p):
        X = X0.copy()
        X[:3, 3] = p
        return X

    # the insertion (0.15 m at most) cannot take the tip 0.4 m past the RCM
    e = _refused(lambda: arm.move_cp(at(p_rcm + 0.4 * u)), "reach")
    assert "Joint10" in str(e) and "400 mm" in str(e)
    _refused(lambda: arm.move_cp(at(X0[:3, 3] + [10.0, 0, 0])), "reach")
    # 5 mm past the RCM: shallower than min_insertion_depth (10 mm)
    e = _refused(lambda: arm.move_cp(at(p_rcm + 0.005 * u)), "insertion_depth")
    assert "min_insertion_depth" in str(e)
    _refused(lambda: arm.move_cp(at(p_rcm)), "rcm_clearance")
    # refused before anything was planned: the arm holds where it was
    assert arm._cmd.kind == "hold" and not arm.is_busy()
    arm.step(50)
    np.testing.assert_array_equal(arm.setpoint_jp(), q)
    # and a reachable goal next to them is accepted and reached
    h = arm.move_cp(at(X0[:3, 3] + [0.01, 0.0, -0.01]))
    run(arm, h)
    assert h.status == "done"


def test_every_move_has_a_bounded_duration(robot):
    arm = manual(robot, max_move_duration=0.5)
    X = arm.measured_cp()
    X[:3, 3] += [0.02, 0.0, 0.0]  # 20 mm at 20 mm/s: over a second
    e = _refused(lambda: arm.move_cp(X), "duration")
    assert "max_move_duration 0.5" in str(e)
    q = arm.setpoint_jp()
    q[5] += 1.0  # the pitch, 1 rad at 1 rad/s
    _refused(lambda: arm.move_jp(q), "duration")
    with pytest.raises(ConfigurationError, match="max_move_duration"):
        Arm(robot, max_move_duration=math.inf)


@pytest.mark.parametrize("bad", [math.nan, math.inf, 1e308, -1e308])
def test_hostile_numbers_are_refused_cleanly(robot, bad):
    arm = manual(robot)
    X = arm.measured_cp()
    X[0, 3] = bad
    q = arm.setpoint_jp()
    q[5] = bad
    for fn in (lambda: arm.move_cp(X), lambda: arm.servo_cp(X), lambda: arm.move_jp(q),
               lambda: arm.servo_jp(q), lambda: arm.servo_jv(q),
               lambda: arm.servo_cv([bad, 0, 0, 0, 0, 0])):
        with pytest.raises(RcmarmError) as e:
            fn()
        assert "\n" not in str(e.value) and "ruckig" not in str(e.value).lower()
    assert arm._cmd.kind == "hold"


def test_the_trajectory_generator_never_raises_its_own_error():
    # a joint without a finite limit takes any number: ruckig's own multi-line error becomes
    # one DriveError line
    v = np.ones(1)
    with pytest.raises(DriveError) as e:
        JointMove(np.zeros(1), np.array([1e308]), v, v, v)
    assert "\n" not in str(e.value)
    X1 = np.eye(4)
    X1[0, 3] = 1e308
    with pytest.raises(DriveError):
        CartesianMove(np.eye(4), X1, MoveLimits())


def test_a_far_servo_set_point_is_refused_and_the_arm_holds(robot):
    arm = manual(robot)
    X0 = arm.measured_cp()
    X = X0.copy()
    X[0, 3] += 0.005  # within the 10 mm step
    arm.servo_cp(X)
    arm.step(20)
    assert arm._cmd.kind == "servo_cp"
    far = X0.copy()
    far[0, 3] += 1.0
    e = _refused(lambda: arm.servo_cp(far), "servo_step")
    assert "999 mm" in str(e) and "holds" in str(e)
    sp = arm.setpoint_jp()
    arm.step(100)
    np.testing.assert_array_equal(arm.setpoint_jp(), sp)  # held, neither chased
    q = arm.setpoint_jp()
    q[5] += 0.3  # 0.3 rad of pitch: over the 0.1 rad step
    e = _refused(lambda: arm.servo_jp(q), "servo_step")
    assert "Joint6" in str(e)
    # the step is configurable
    arm2 = manual(robot, servo_step=(0.002, 0.1))
    _refused(lambda: arm2.servo_cp(X), "servo_step")


def test_a_stopped_stream_holds_where_the_arm_is(robot):
    # a plant that lags its set-point (first-order servo, 50 ms): when the stream stops, the
    # arm must stop where it IS, not travel on to where the last set-point pointed
    arm = manual(robot, plant=KinematicPlant(servo_tau=0.05))
    q0 = arm.setpoint_jp()
    target = q0.copy()
    target[5] += 0.09  # 0.09 rad of pitch, within the servo step
    for _ in range(30):  # a 30-message stream, then silence
        arm.servo_jp(target)
        arm.step()
    n = round(arm.stream_timeout / arm.dt) + 2
    arm.step(n)
    assert arm.stream_stats()["timed_out"] == 1
    held = arm.setpoint_jp()
    q_at_hold = arm.measured_jp()
    arm.step(500)
    np.testing.assert_array_equal(arm.setpoint_jp(), held)
    # the arm stopped near where it was at the timeout, far short of the stream's target
    assert abs(arm.measured_jp()[5] - q_at_hold[5]) < 1e-3
    assert target[5] - arm.measured_jp()[5] > 0.03


def test_cartesian_stage_joint_moves_are_refused_with_the_instrument_in(robot):
    for mode in ("spherical", "full"):
        arm = manual(robot, mode=mode)
        q = arm.setpoint_jp()
        q[0] += 0.01  # the stage's x, 1 cm: the RCM with it
        e = _refused(lambda: arm.move_jp(q), "rcm")  # noqa: B023
        assert "Joint1" in str(e) and "instrument_out" in str(e)
        _refused(lambda: arm.servo_jp(q), "rcm")  # noqa: B023
        v = np.zeros(len(q))
        v[0] = 0.01
        _refused(lambda: arm.servo_jv(v), "rcm")  # noqa: B023
        assert arm.incision_distance() == pytest.approx(0.0, abs=1e-12)
        # the caller says the instrument is out: the move runs, the incision follows the RCM
        h = arm.move_jp(q, instrument_out=True)
        run(arm, h)
        assert h.status == "done"
        np.testing.assert_allclose(arm.incision_point, arm.measured_rcm(), atol=1e-12)
        # and a Cartesian move from there keeps the RCM at the new incision, no fault
        X = arm.measured_cp()
        X[:3, 3] += [0.0, 0.005, -0.005]
        h = arm.move_cp(X)
        drift = []
        run(arm, h)
        drift.append(arm.incision_distance())
        assert h.status == "done", h.reason
        assert max(drift) <= 1e-6 and arm.operating_state().state == "ENABLED"


def test_joint_moves_of_the_rcm_arm_are_accepted(robot):
    arm = manual(robot)
    q = arm.setpoint_jp()
    q[5:8] += [0.05, -0.05, 0.01]  # pitch, roll, insertion: the RCM stays
    h = arm.move_jp(q)
    run(arm, h)
    assert h.status == "done" and arm.incision_distance() <= 1e-9


def test_jaw_set_point_of_the_wrong_shape_is_a_clear_error():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        psm = rcmarm.load_robot("dvrk_psm_classic")
    arm = manual(psm)
    with pytest.raises(ConfigurationError, match="jaw set-point must be a number or 1"):
        arm.jaw.servo_jp([0.1, 0.2, 0.3])
    with pytest.raises(ConfigurationError, match="jaw"):
        arm.jaw.move_jp("open")
    with pytest.raises(ConfigurationError, match="NaN"):
        arm.jaw.servo_jp(math.nan)
