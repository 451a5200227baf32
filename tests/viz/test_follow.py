"""A live view of any arm (issue 20): ``Viewer.follow(arm)`` for an ``Arm`` in this process and
for a served one (``rcmarm.connect``), ``rcmarm view --connect``; ``set_q`` takes the arm's
joint vector without the jaw (``set_q(arm.measured_jp())`` failed on a PSM)."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest

pytest.importorskip("viser")
pytest.importorskip("zmq")

import rcmarm  # noqa: E402
from helpers import free_port, wait_for  # noqa: E402
from rcmarm.drive import Arm, Server, connect  # noqa: E402
from rcmarm.exceptions import ConfigurationError, ViewerError  # noqa: E402
from rcmarm.viz.viewer import Viewer  # noqa: E402

PSM = "dvrk_psm_classic"


def _psm() -> rcmarm.Robot:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        return rcmarm.load_robot(PSM)


def _shown(viewer: Viewer, arm) -> bool:
    """The viewer shows the arm's measured joints (names matched), the jaw's too."""
    names = viewer.robot.actuated_joint_names
    q = viewer.q
    ok = np.allclose([q[names.index(n)] for n in arm.joint_names], arm.measured_jp(),
                     rtol=0, atol=1e-12)
    if arm.jaw is not None:
        ok &= np.allclose([q[names.index(n)] for n in arm.jaw.joint_names],
                          arm.jaw.measured_jp(), rtol=0, atol=1e-12)
    return bool(ok)


def test_set_q_takes_the_arm_joints_without_the_jaw():
    robot = _psm()
    with Arm(robot) as arm, Viewer(robot, port=free_port()) as v:
        q = arm.measured_jp().copy()
        assert q.shape == (robot.n - len(robot.arm.gripper),)
        q[0] += 0.1
        jaw_before = v.q[list(robot.arm.gripper)]
        v.set_q(q)  # failed: a (6,) vector for 7 joints
        np.testing.assert_allclose(v.q[[i for i in range(robot.n) if i not in robot.arm.gripper]],
                                   q, rtol=0, atol=0)
        np.testing.assert_array_equal(v.q[list(robot.arm.gripper)], jaw_before)
        with pytest.raises(ConfigurationError):
            v.set_q(q[:4])  # neither length
        with pytest.raises(ConfigurationError):
            v.set_q(["a"] * q.size)


def test_follow_an_arm_in_this_process():
    robot = _psm()
    with Arm(robot) as arm, Viewer(robot, port=free_port()) as v:
        f = v.follow(arm, rate=50.0)
        try:
            target = arm.measured_jp().copy()
            target[0] += 0.2
            target[3] -= 0.3
            arm.move_jp(target).wait(10.0)
            jaw = arm.jaw
            assert jaw is not None
            jaw.move_jp(0.4).wait(10.0)
            # the view follows: the arm's joints and the jaw, by name
            assert wait_for(lambda: _shown(v, arm), timeout=5.0)
            np.testing.assert_allclose(arm.measured_jp(), target, rtol=0, atol=1e-9)
            assert f.running and f.shown > 1 and f.error is None
        finally:
            f.stop()
        assert not f.running


def test_follow_a_served_arm_and_lose_it():
    robot = _psm()
    arm = Arm(robot, name="psm1")
    server = Server(arm, "tcp://127.0.0.1:0").start()
    remote = connect(server.address, "psm1")
    try:
        with Viewer(robot, port=free_port()) as v:
            f = v.follow(remote, rate=50.0)
            q = remote.measured_jp().copy()
            q[1] += 0.15
            remote.move_jp(q).wait(10.0)
            assert wait_for(lambda: _shown(v, arm), timeout=5.0)
            server.close()  # the server goes away: the follower says so and stops
            assert wait_for(lambda: not f.running, timeout=15.0)
            assert f.error is not None
            assert v.readout().status == "lost"
    finally:
        remote.close()
        server.close()


def test_follow_refuses_an_arm_of_another_model():
    with Arm() as arm, Viewer(_psm(), port=free_port()) as v:  # Arm V1.0 into a PSM view
        with pytest.raises(ViewerError, match="not joints of the viewer's model"):
            v.follow(arm)
        with pytest.raises(ViewerError, match="rate"):
            Viewer.follow(v, arm, rate=float("nan"))


def test_rcmarm_view_connect():
    robot = _psm()
    arm = Arm(robot, name="psm1")
    server = Server(arm, "tcp://127.0.0.1:0").start()
    cmd = [sys.executable, "-m", "rcmarm.cli", "view", PSM, "--port", str(free_port()),
           "--connect", server.address, "--arm", "psm1"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = p.stdout.readline()
        assert f"following psm1 at {server.address}" in line, (line, p.stderr.read())
    finally:
        p.terminate()
        p.wait(timeout=20)
        server.close()


@pytest.mark.parametrize("args, words", [
    (["--keys", "nowhere"], "--arm and --keys need --connect"),
    (["--connect", "tcp://127.0.0.1:9", "--log", "nowhere"], "give one"),
])
def test_rcmarm_view_connect_bad_options(args, words):
    r = subprocess.run([sys.executable, "-m", "rcmarm.cli", "view", *args], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2 and words in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
