"""CRTK operating states of rcmarm.Arm, and the faults that stop it where it is.

The loop runs in the test's thread (``start(thread=False)`` + ``step``): deterministic. The
faults are made by plants that misbehave on purpose (a servo that lags, a joint reading past
its limit, an RCM carried off the incision, a plant reporting a fault), so each fault's check
is exercised against a known cause.
"""

import numpy as np
import pytest

import rcmarm
from helpers import manual_arm as manual
from rcmarm.drive import Arm
from rcmarm.drive.arm import FAULT_KINDS, OPERATING_STATES
from rcmarm.exceptions import ArmDisabled, ArmFault, ArmNotReady, ConfigurationError, DriveError
from rcmarm.sim import KinematicPlant


@pytest.fixture(scope="module")
def robot():
    return rcmarm.load_robot()


def goal(arm, dp=(0.01, 0.0, -0.01)):
    X = arm.measured_cp()
    X[:3, 3] += dp
    return X


def run(arm, h, limit=20000):
    for _ in range(limit):
        if not h.is_busy():
            return
        arm.step()
    raise AssertionError(f"move not done after {limit} periods: {h}")


def test_operating_state_follows_the_crtk_machine(robot):
    arm = Arm(robot)
    arm.start(thread=False, enable=False)
    assert arm.operating_state() == ("DISABLED", True, False, "")
    with pytest.raises(ArmDisabled) as e:
        arm.move_cp(goal(arm))
    assert e.value.state == "DISABLED"
    arm.state_command("enable")
    assert arm.operating_state().state == "ENABLED"
    h = arm.move_cp(goal(arm))
    assert arm.is_busy() and arm.operating_state().is_busy
    arm.step(100)
    arm.state_command("pause")
    assert arm.operating_state() == ("PAUSED", True, False, "")
    assert h.status == "cancelled" and "paused" in h.reason
    p = arm.measured_cp()
    arm.step(200)
    np.testing.assert_array_equal(arm.measured_cp(), p)  # paused: holding
    for cmd in (lambda: arm.move_cp(goal(arm)), lambda: arm.servo_jp(arm.setpoint_jp()),
                lambda: arm.move_jp(arm.setpoint_jp())):
        with pytest.raises(ArmNotReady, match="paused") as e:
            cmd()
        assert e.value.state == "PAUSED"
    arm.state_command("resume")
    h = arm.move_cp(goal(arm, (0.0, 0.005, 0.0)))
    run(arm, h)
    assert h.status == "done" and not arm.is_busy()
    with pytest.raises(ConfigurationError, match="unknown state command 'go'.*enable"):
        arm.state_command("go")
    assert set(OPERATING_STATES) == {"DISABLED", "ENABLED", "PAUSED", "FAULT"}


def test_unhome_refuses_motion_and_home_moves_home(robot):
    q0 = robot.home.copy()
    q0[5:8] = [0.1, -0.1, 0.02]  # pitch, roll, insertion away from home
    arm = manual(robot, q0=q0)
    arm.state_command("unhome")
    st = arm.operating_state()
    assert st.state == "ENABLED" and not st.is_homed
    with pytest.raises(ArmNotReady, match="not homed"):
        arm.move_cp(goal(arm))
    with pytest.raises(ArmNotReady, match="not homed"):
        arm.servo_jp(arm.setpoint_jp())
    h = arm.state_command("home")
    assert h is not None and arm.is_busy()
    run(arm, h)
    assert h.status == "done"
    np.testing.assert_allclose(arm.measured_jp(), robot.home, atol=1e-12)
    assert arm.operating_state() == ("ENABLED", True, False, "")
    arm.move_cp(goal(arm))  # homed: accepted


class _Plant(KinematicPlant):
    """A kinematic plant whose reading is corrupted from period ``after`` on: ``offset`` (n,)
    added to q, or ``report`` set as its fault."""

    def __init__(self, after, offset=None, report="", servo_tau=None):
        super().__init__(servo_tau)
        self.after, self.offset, self.report = after, offset, report
        self.reads = 0
        self.fault = ""

    def read(self):
        self.reads += 1
        st = super().read()
        if self.reads > self.after:
            self.fault = self.report
            if self.offset is not None:
                return st._replace(q=st.q + self.offset)
        return st


def _faulted(arm, h, kind):
    """Run until the fault; check it is named everywhere and that the arm stopped there."""
    for _ in range(5000):
        q = arm.measured_jp()  # what the next period reads (and checks)
        arm.step()
        if arm.operating_state().state == "FAULT":
            break
    st = arm.operating_state()
    assert st.state == "FAULT" and st.fault.startswith(kind + ":"), st
    assert h.status == "failed" and kind in h.reason
    # stopped where it is: the set-point became the measured position, and stays there
    np.testing.assert_allclose(arm.setpoint_jp(), np.clip(q, arm.robot.lower, arm.robot.upper))
    sp = arm.setpoint_jp()
    arm.step(100)
    np.testing.assert_array_equal(arm.setpoint_jp(), sp)
    for cmd in (lambda: arm.move_cp(goal(arm)), lambda: arm.servo_jp(arm.setpoint_jp()),
                lambda: arm.servo_cp(arm.setpoint_cp()), arm.enable):
        with pytest.raises(ArmFault) as e:
            cmd()
        assert e.value.fault == kind and kind in str(e.value)
    return st


def test_a_lagging_servo_is_a_tracking_error_fault(robot):
    # a servo with a 1 s time constant: during a joint move it falls behind its set-point
    arm = manual(robot, plant=KinematicPlant(servo_tau=1.0), tracking_tolerance=(0.01, 0.02))
    q1 = arm.setpoint_jp()
    q1[5] += 0.3  # the pitch, 0.3 rad
    h = arm.move_jp(q1)
    st = _faulted(arm, h, "tracking_error")
    assert "Joint6" in st.fault and "0.02" in st.fault
    # acknowledged by disable, then enabled again: the arm moves from where it stopped
    arm.disable()
    assert arm.operating_state().state == "DISABLED" and "tracking_error" in arm.last_fault
    arm.enable()
    assert arm.operating_state() == ("ENABLED", True, False, "")


def test_a_joint_read_past_its_limit_is_a_fault(robot):
    off = np.zeros(robot.n)
    off[8] = robot.upper[8] + 0.05  # the instrument roll reads 0.05 rad past its upper limit
    arm = manual(robot, plant=_Plant(after=200, offset=off))
    h = arm.move_cp(goal(arm))
    st = _faulted(arm, h, "joint_limit")
    assert "Joint11" in st.fault


def test_an_rcm_carried_off_the_incision_is_a_fault(robot):
    off = np.zeros(robot.n)
    off[0] = 0.003  # the Cartesian stage's x reads 3 mm off: the RCM with it
    arm = manual(robot, plant=_Plant(after=200, offset=off), rcm_tolerance=0.002)
    h = arm.move_cp(goal(arm))
    st = _faulted(arm, h, "rcm_drift")
    assert "3 mm" in st.fault or "3.0" in st.fault


def test_a_plant_reporting_a_fault_stops_the_arm(robot):
    arm = manual(robot, plant=_Plant(after=300, report="amplifier over-current"))
    h = arm.move_cp(goal(arm))
    st = _faulted(arm, h, "plant")
    assert "amplifier over-current" in st.fault


class _Raising(KinematicPlant):
    def __init__(self):
        super().__init__()
        self.calls = 0

    def write(self, q_des, qd_des):
        self.calls += 1
        if self.calls == 50:
            raise OSError("bus error")
        super().write(q_des, qd_des)


def test_a_plant_exception_is_a_fault_that_needs_a_restart(robot):
    arm = manual(robot, plant=_Raising())
    h = arm.move_cp(goal(arm))
    with pytest.raises(OSError):
        arm.step(100)
    st = arm.operating_state()
    assert st.state == "FAULT" and st.fault.startswith("plant: OSError: bus error")
    assert h.status == "failed" and "bus error" in h.reason
    with pytest.raises(ArmFault, match="bus error"):
        arm.step()
    arm.disable()
    with pytest.raises(DriveError, match="stop\\(\\) and start\\(\\)"):
        arm.enable()
    arm.stop()
    arm.start(thread=False)
    assert arm.operating_state() == ("ENABLED", True, False, "")
    assert FAULT_KINDS == ("tracking_error", "plant", "rcm_drift", "joint_limit")


def test_start_from_many_threads_starts_one_loop(robot):
    import threading

    for _ in range(5):
        arm = Arm(robot)
        barrier = threading.Barrier(16)
        outcome = []

        def go(arm=arm, barrier=barrier, outcome=outcome):
            barrier.wait()
            try:
                arm.start()
                outcome.append("started")
            except DriveError as e:
                outcome.append(str(e))

        threads = [threading.Thread(target=go) for _ in range(16)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        loops = [t for t in threading.enumerate() if t.name == f"rcmarm-arm-{arm.name}"]
        assert outcome.count("started") == 1, outcome
        assert all("already started" in o for o in outcome if o != "started")
        assert len(loops) == 1
        arm.stop()
        assert not any(t.name == f"rcmarm-arm-{arm.name}" for t in threading.enumerate())


def test_quiet_windows(robot):
    # a manual arm has no loop to keep off: always quiet; a running loop gives bounded,
    # non-negative windows (the server's Python work happens only inside them)
    arm = manual(robot)
    assert arm.quiet() == float("inf")
    arm.stop()
    with Arm(robot) as arm:
        lefts, waited = [], 0
        tick0 = arm._tick
        while arm._tick < tick0 + 100 and len(lefts) < 1_000_000:
            t = arm._tick
            lefts.append(arm.quiet())
            waited += arm._tick != t  # it waited for a period to run
        assert all(0.0 <= x < arm.dt for x in lefts)
        assert waited > 0
