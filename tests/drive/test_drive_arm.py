"""rcmarm.Arm: the CRTK commands against forward kinematics, the joint limits and the RCM.

Most tests run the loop's periods in the test's thread (``start(thread=False)`` +
``step``): deterministic, whatever the machine's load. The threaded 1 kHz loop is exercised
at the end (and through the server in test_server.py).
"""

import math
import time
import warnings

import numpy as np
import pytest

import rcmarm
from helpers import manual_arm as manual
from rcmarm.drive import Arm
from rcmarm.exceptions import ArmDisabled, ConfigurationError, DriveError, TargetRefused
from rcmarm.sim import KinematicPlant


@pytest.fixture(scope="module")
def robot():
    return rcmarm.load_robot()


# The dVRK PSMs whose model is an exact RCM arm (the Si URDF's shaft misses its RCM link by up
# to 4.5 mm: its DH model is the exact one; models/dvrk_psm_si/README.md).
@pytest.fixture(scope="module", params=["dvrk_psm_classic", "dvrk_psm_si_dh"])
def psm(request):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)  # meshes not bundled
        return rcmarm.load_robot(request.param)


def run_until_done(arm, h, limit=20000, every=None):
    for k in range(limit):
        if not h.is_busy():
            return k
        arm.step()
        if every is not None:
            every(arm)
    raise AssertionError(f"move not done after {limit} periods: {h}")


def test_queries_are_the_kinematics_of_the_plant(robot):
    arm = manual(robot)
    q = arm.measured_jp()
    np.testing.assert_array_equal(q, robot.home)
    np.testing.assert_allclose(arm.measured_cp(), robot.pose(robot.home, robot.arm.eef_frame))
    np.testing.assert_allclose(arm.setpoint_cp(), arm.measured_cp())
    np.testing.assert_array_equal(arm.measured_cv(), np.zeros(6))
    np.testing.assert_allclose(arm.measured_rcm(), robot.pose(robot.home, robot.arm.rcm_frame)[:3, 3])
    assert arm.incision_distance() == pytest.approx(0.0, abs=1e-12)
    js = arm.measured_js()
    assert js.name == robot.actuated_joint_names
    arm.stop()


def test_move_cp_reaches_with_the_rcm_held(robot):
    arm = manual(robot)
    X = arm.measured_cp()
    X[:3, 3] += [0.012, -0.006, -0.015]
    h = arm.move_cp(X)
    drift = []
    run_until_done(arm, h, every=lambda a: drift.append(a.incision_distance()))
    assert h.status == "done", h.reason
    prm = arm.controller.params
    Xm = arm.measured_cp()
    assert np.linalg.norm(Xm[:3, 3] - X[:3, 3]) <= prm.p_eps
    assert rcmarm.kinematics.so3.rotation_angle(Xm[:3, :3].T @ X[:3, :3]) <= prm.theta_eps
    assert max(drift) <= 1e-6
    arm.stop()


def test_measured_cv_is_the_rate_of_measured_cp(robot):
    arm = manual(robot)
    X = arm.measured_cp()
    X[:3, 3] += [0.01, 0.01, 0.0]
    arm.move_cp(X)
    arm.step(300)  # mid-move, at speed
    Xa = arm.measured_cp()
    arm.step()
    Xb, tw = arm.measured_cp(), arm.measured_cv()
    v = (Xb[:3, 3] - Xa[:3, 3]) / arm.dt
    w = rcmarm.kinematics.so3.log_so3(Xb[:3, :3] @ Xa[:3, :3].T) / arm.dt
    assert np.linalg.norm(v) > 1e-3  # moving
    # J(q_b) q̇ against the difference over the period that ends at q_b: O(dt) apart
    np.testing.assert_allclose(tw, np.r_[v, w], atol=1e-4 * max(1.0, np.abs(tw).max()))


def test_move_cp_follows_the_line_within_its_speed(robot):
    arm = manual(robot, move_limits=rcmarm.drive.MoveLimits(v=0.02, a=0.1))
    X0 = arm.measured_cp()
    X = X0.copy()
    X[:3, 3] += [0.02, 0.0, 0.0]
    h = arm.move_cp(X)
    P = [arm.measured_cp()[:3, 3]]
    run_until_done(arm, h, every=lambda a: P.append(a.measured_cp()[:3, 3]))
    P = np.array(P)
    speed = np.linalg.norm(np.diff(P, axis=0), axis=1) / arm.dt
    assert speed.max() <= 0.02 * 1.05  # the planned speed, with the controller's tracking
    off_line = np.linalg.norm(np.cross(P - X0[:3, 3], [1.0, 0.0, 0.0]), axis=1)
    assert off_line.max() <= 2e-4
    assert h.duration >= 1.0  # 20 mm at 20 mm/s at best


def test_move_jp_within_velocity_limits_and_exact(robot):
    arm = manual(robot)
    q1 = arm.measured_jp()
    q1[:] = np.clip(q1 + np.linspace(-0.05, 0.05, len(q1)), robot.lower + 1e-3, robot.upper - 1e-3)
    h = arm.move_jp(q1, instrument_out=True)  # the Cartesian stage moves too: the RCM with it
    Q = [arm.setpoint_jp()]
    run_until_done(arm, h, every=lambda a: Q.append(a.setpoint_jp()))
    V = np.diff(np.array(Q), axis=0) / arm.dt
    assert np.all(np.abs(V) <= arm.velocity_limit * (1 + 1e-9))
    np.testing.assert_allclose(arm.measured_jp(), q1, atol=1e-12)
    assert h.status == "done"


def test_servo_cp_circle_with_feedforward(robot):
    # a 1 cm radius circle at 31 mm/s, one set-point per period, as a 1 kHz client streams it
    arm = manual(robot)
    X0 = arm.measured_cp()
    c, r, w = X0[:3, 3] - [0.01, 0, 0], 0.01, 3.1
    errs, errs_noff = [], []
    for use_ff, out in ((True, errs), (False, errs_noff)):
        arm = manual(robot)
        for k in range(2500):
            t = k * arm.dt
            X = X0.copy()
            X[:3, 3] = c + r * np.array([math.cos(w * t), math.sin(w * t), 0.0])
            tw = np.r_[r * w * np.array([-math.sin(w * t), math.cos(w * t), 0.0]), 0, 0, 0]
            arm.servo_cp(X, tw if use_ff else None)
            arm.step()
            if t > 0.3:
                out.append(np.linalg.norm(arm.measured_cp()[:3, 3] - X[:3, 3]))
        assert arm.incision_distance() <= 1e-9
        assert arm.servo_applied == arm.servo_received == 2500
    # measured after the period that applied the set-point X(t): the tracking error
    assert max(errs) <= 0.2e-3
    assert max(errs_noff) > 1e-3  # the lag that the feed-forward removes (~1.5 mm)


def test_a_stopped_stream_settles_and_holds(robot):
    arm = manual(robot)
    X = arm.measured_cp()
    tw = np.r_[0.02, 0, 0, 0, 0, 0]
    for _ in range(200):  # moving at 20 mm/s
        X = X.copy()
        X[0, 3] += 0.02 * arm.dt
        arm.servo_cp(X, tw)
        arm.step()
    # the stream stops: after stream_timeout the arm holds where it IS (set-point = measured)
    n = round(arm.stream_timeout / arm.dt)
    arm.step(n)
    p_at_timeout = arm.measured_cp()[:3, 3]
    arm.step(2)
    assert arm.stream_stats()["timed_out"] == 1 and arm._cmd.kind == "hold"
    last, held = arm.last_stream_timeout
    assert (held - last) * arm.dt == pytest.approx(arm.stream_timeout + arm.dt)
    p = arm.measured_cp()[:3, 3]
    arm.step(500)
    np.testing.assert_array_equal(arm.measured_cp()[:3, 3], p)  # holding
    np.testing.assert_allclose(arm.setpoint_jp(), arm.measured_jp())
    # where it was when the stream timed out, and no farther from the last set-point than
    # the stream's speed for one stream timeout (no run-away)
    assert np.linalg.norm(p - p_at_timeout) <= 1e-9
    assert np.linalg.norm(p - X[:3, 3]) <= 0.02 * arm.stream_timeout


def test_servo_jp_is_rate_limited(robot):
    arm = manual(robot)
    q = arm.measured_jp()
    q1 = q.copy()
    q1[5] = q[5] + 0.05  # the pitch (within the servo step, 0.1 rad)
    arm.servo_jp(q1)
    arm.step(10)
    assert arm.measured_jp()[5] - q[5] == pytest.approx(10 * arm.dt * arm.velocity_limit[5])


def test_disable_refuses_and_enable_resumes(robot):
    arm = manual(robot)
    X = arm.measured_cp()
    X[2, 3] -= 0.01
    h = arm.move_cp(X)
    arm.step(50)
    arm.disable()
    assert h.status == "disabled"
    p = arm.measured_cp()
    arm.step(100)
    np.testing.assert_array_equal(arm.measured_cp(), p)  # holding
    with pytest.raises(ArmDisabled, match="enable"):
        arm.move_cp(X)
    with pytest.raises(ArmDisabled):
        arm.servo_jp(arm.measured_jp())
    arm.enable()
    h = arm.move_cp(X)
    run_until_done(arm, h)
    assert h.status == "done"


def test_commands_supersede_and_cancel(robot):
    arm = manual(robot)
    X = arm.measured_cp()
    X[2, 3] -= 0.01
    h1 = arm.move_cp(X)
    arm.step(10)
    h2 = arm.move_jp(arm.setpoint_jp())
    assert h1.status == "superseded"
    h2.cancel()
    assert h2.status == "cancelled" and not h2.is_busy()
    q = arm.measured_jp()
    arm.step(50)
    np.testing.assert_array_equal(arm.measured_jp(), q)


def test_bad_commands_name_the_problem(robot):
    arm = manual(robot)
    with pytest.raises(ConfigurationError, match="shape"):
        arm.servo_jp([0.0, 1.0])
    with pytest.raises(ConfigurationError, match="NaN"):
        arm.move_jp(np.full(robot.n, np.nan))
    q = arm.measured_jp()
    q[0] = robot.upper[0] + 0.1
    with pytest.raises(ConfigurationError, match="Joint1 .* outside its limits"):
        arm.move_jp(q)
    X = np.eye(4)
    X[:3, 3] = arm.measured_rcm()
    with pytest.raises(TargetRefused):
        arm.move_cp(X)
    with pytest.raises(rcmarm.ControlError, match="4x4"):
        arm.servo_cp(np.eye(3))
    with pytest.raises(ConfigurationError, match="twist"):
        arm.servo_cp(arm.measured_cp(), twist=[0, 0, np.inf, 0, 0, 0])
    with pytest.raises(DriveError, match="not started"):
        Arm(robot).move_cp(X)
    with pytest.raises(ConfigurationError, match="rate"):
        Arm(robot, rate=-5)
    ctrl = rcmarm.control.ResolvedRates("spherical")  # dt 1 ms
    with pytest.raises(ConfigurationError, match="period"):
        Arm(robot, rate=500, controller=ctrl)


def test_psm_arm_joints_exclude_the_jaw(psm):
    arm = manual(psm)
    assert arm.joint_names == tuple(n for n in psm.actuated_joint_names if n != "jaw")
    assert arm.jaw is not None and arm.jaw.joint_names == ("jaw",)
    jaw0 = arm.jaw.measured_jp().copy()
    X = arm.measured_cp()
    X[:3, 3] += [0.005, 0.005, -0.01]
    h = arm.move_cp(X)
    drift = []
    run_until_done(arm, h, every=lambda a: drift.append(a.incision_distance()))
    assert h.status == "done", h.reason
    assert max(drift) <= 1e-6
    np.testing.assert_array_equal(arm.jaw.measured_jp(), jaw0)  # never driven by the arm
    lo, hi = psm.lower[psm.actuated_joint_names.index("jaw")], psm.upper[psm.actuated_joint_names.index("jaw")]
    target = lo + 0.7 * (hi - lo)
    hj = arm.jaw.move_jp(target)
    arm.step(5000)
    assert hj.wait(2.0) and hj.status == "done"
    assert arm.jaw.measured_jp()[0] == pytest.approx(target, abs=1e-9)
    with pytest.raises(rcmarm.ControlError, match="outside the limits"):
        arm.jaw.servo_jp(hi + 1.0)
    arm.stop()


def test_arm_v1_has_no_jaw(robot):
    assert Arm(robot).jaw is None


class _BrokenPlant(KinematicPlant):
    def __init__(self):
        super().__init__()
        self.calls = 0

    def write(self, q_des, qd_des):
        self.calls += 1
        if self.calls > 20:
            raise OSError("bus error")
        super().write(q_des, qd_des)


def test_a_plant_fault_stops_the_loop_and_is_reported(robot):
    arm = Arm(robot, plant=_BrokenPlant()).start()
    X = arm.measured_cp()
    X[2, 3] -= 0.01
    h = arm.move_cp(X)
    assert not h.wait(5.0)
    assert h.status == "failed" and "bus error" in h.reason
    assert "bus error" in arm.fault
    with pytest.raises(DriveError, match="fault"):
        arm.move_cp(X)
    arm.stop()


def test_the_threaded_loop_at_1khz(robot):
    with Arm(robot) as arm:
        assert arm.running and arm.rate == 1000.0
        X = arm.measured_cp()
        X[:3, 3] += [0.005, 0.0, -0.005]
        h = arm.move_cp(X)
        assert h.wait(20.0), h.reason
        assert np.linalg.norm(arm.measured_cp()[:3, 3] - X[:3, 3]) <= arm.controller.params.p_eps
        s = arm.timing_stats()
        assert s.total > 100 and s.count > 0
        assert s.mean == pytest.approx(1e-3, rel=0.5)  # paced by the clock, not free-running
        time.sleep(0.05)
    assert not arm.running


def test_streamed_set_points_are_applied_one_per_period(robot):
    from rcmarm.drive.arm import SERVO_QUEUE

    arm = manual(robot)
    X0 = arm.measured_cp()
    targets = []
    for k in range(SERVO_QUEUE + 2):  # a burst within one period
        X = X0.copy()
        X[0, 3] += 1e-4 * (k + 1)
        targets.append(X)
        arm.servo_cp(X)
    applied = []
    for _ in range(SERVO_QUEUE + 3):
        arm.step()
        applied.append(arm._cmd.target[0, 3])
    # the first, then the newest SERVO_QUEUE in order (the one between them dropped), then held
    expect = [targets[0][0, 3], *[t[0, 3] for t in targets[-SERVO_QUEUE:]]]
    assert applied[:SERVO_QUEUE + 1] == expect
    assert applied[-1] == targets[-1][0, 3]
    assert arm.stream_stats() == {"received": SERVO_QUEUE + 2, "applied": SERVO_QUEUE + 1,
                                  "timed_out": 0}


@pytest.mark.parametrize("mode", ["spherical", "full"])
def test_endoscope_arm_moves_within_what_it_controls(mode):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        ecm = rcmarm.load_robot("dvrk_ecm_classic")
    arm = manual(ecm, mode=mode)
    assert arm.jaw is None and len(arm.joint_names) == 4
    X = arm.measured_cp()
    X[:3, 3] += [0.005, 0.003, -0.01]  # the camera tip; its orientation cannot all follow
    h = arm.move_cp(X)
    run_until_done(arm, h)
    assert h.status == "done", h.reason
    assert np.linalg.norm(arm.measured_cp()[:3, 3] - X[:3, 3]) <= arm.controller.params.p_eps
    # the ECM URDF's camera axis passes 0.12 mm from its RCM link (rcmarm info): the held
    # pivot is the RCM point, so the line moves by less than that
    assert arm.incision_distance() <= 1.3e-4
