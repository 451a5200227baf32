"""``rcmarm ros`` over a real roscore, driven by a dVRK-style rospy client that knows only the
dVRK's topic names and message types (tests/ros/dvrk_client.py, run under the system Python
as a dVRK script is): disable refuses a move, enable, home, move_jp and move_cp complete
with ``is_busy`` as on a dVRK, a servo_cp stream is followed, NaN / far / stale set-points
are refused with a message on ``error`` while the arm holds, the RCM stays at the incision.
"""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from ros_helpers import serve, stop

import rcmarm
from rcmarm.control.params import ResolvedRatesParams

HERE = Path(__file__).parent


@pytest.fixture
def served_psm(ros_env):
    p, lines = serve(ros_env, "dvrk_psm_classic")
    yield ros_env
    rc, out = stop(p, lines)
    assert rc == 0, out
    assert "rcmarm ros: stopped" in out


def test_dvrk_client_drives_a_served_psm(served_psm):
    env = served_psm
    c = subprocess.run(["/usr/bin/python3", str(HERE / "dvrk_client.py"), "/PSM1"], env=env,
                       capture_output=True, text=True, timeout=240)
    assert c.returncode == 0, c.stderr
    out = json.loads(c.stdout.strip().splitlines()[-1])
    assert out["connected"]
    robot = rcmarm.load_robot("dvrk_psm_classic")
    idx = [i for i in range(robot.n) if i not in robot.arm.gripper]
    assert out["joint_names"] == [robot.actuated_joint_names[i] for i in idx]
    assert out["initial_state"] == ["ENABLED", True, False]
    # disabled: the move is refused, the arm does not move, the refusal is on /PSM1/error
    assert out["disabled"]
    assert out["moved_while_disabled"] < 1e-12
    assert any("move_jp" in e and "disabled" in e.lower() for e in out["errors_while_disabled"])
    assert out["enabled"] and out["homed"]
    # move_jp: busy, then done at the goal (a joint move ends exactly there)
    assert out["move_jp_done"] and out["move_jp_saw_busy"]
    np.testing.assert_allclose(out["move_jp_measured"], out["move_jp_goal"], atol=1e-9)
    # move_cp: done within the controller's p_eps of the goal
    p_eps = ResolvedRatesParams().p_eps
    assert out["move_cp_done"] and out["move_cp_saw_busy"]
    err = np.linalg.norm(np.subtract(out["move_cp_measured"], out["move_cp_goal"]))
    assert err <= p_eps + 1e-9
    # the servo_cp stream (5 mm/s) is followed: when it stops, the arm holds where it is, at
    # most the stream's speed times the arm's stream timeout behind its last set-point
    lag = 0.005 * rcmarm.Arm(robot).stream_timeout
    err = np.linalg.norm(np.subtract(out["servo_cp_measured"], out["servo_cp_last"]))
    assert err <= lag + p_eps
    # hostile set-points: refused, named, the arm holds
    assert out["hostile_moved"] < 1e-9
    errs = " | ".join(out["hostile_errors"])
    assert "NaN" in errs, errs
    assert "servo_step" in errs or "servo step" in errs, errs
    assert "stale header stamp" in errs, errs
    # the RCM stayed at the incision the whole time (the spherical mode holds it)
    assert out["incision_samples"] > 100
    assert out["incision_max"] < 1e-9
    assert out["final_state"] == ["ENABLED", True, False]


def test_written_crtk_msgs_let_rostopic_read_operating_state(served_psm, tmp_path, capsys):
    """``rcmarm ros --write-msgs DIR``: Debian's rostopic (no catkin workspace) imports
    crtk_msgs.msg from DIR and echoes the served arm's operating_state and state_command."""
    from rcmarm.cli import main

    assert main(["ros", "--write-msgs", str(tmp_path)]) == 0
    env = dict(served_psm, PYTHONPATH=str(tmp_path))
    p = subprocess.run(["rostopic", "echo", "-n", "1", "/PSM1/operating_state"], env=env,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert 'state: "ENABLED"' in p.stdout and "is_homed: True" in p.stdout
    info = subprocess.run(["rostopic", "info", "/PSM1/state_command"], env=env,
                          capture_output=True, text=True, timeout=60)
    assert "Type: crtk_msgs/StringStamped" in info.stdout, info.stdout


def test_record_a_served_arm(ros_env, tmp_path):
    """``rcmarm ros --record BAG``: a move_jp sent with rostopic, the bag read back: the FK of
    its measured_js is its measured_cp, the move's goal is in it, and operating_state went
    busy and back."""
    pytest.importorskip("rosbags")
    from rosbags.highlevel import AnyReader

    from rcmarm.ros.bags import read_bag, replay

    bag = tmp_path / "served.mcap"
    p, lines = serve(ros_env, "dvrk_psm_classic", "--record", str(bag))
    robot = rcmarm.load_robot("dvrk_psm_classic")
    idx = [i for i in range(robot.n) if i not in robot.arm.gripper]
    goal = np.asarray(robot.home)[idx]
    goal[0] += 0.1
    try:
        pub = subprocess.run(
            ["rostopic", "pub", "-1", "/PSM1/move_jp", "sensor_msgs/JointState",
             "{position: [" + ", ".join(f"{x:.6f}" for x in goal) + "]}"],
            env=ros_env, capture_output=True, text=True, timeout=60)
        assert pub.returncode == 0, pub.stderr
        time.sleep(3.0)  # the move (0.1 rad at 0.4 rad/s, jerk-limited) and a rest
    finally:
        rc, out = stop(p, lines)
    assert rc == 0, out
    assert f"wrote {bag}" in out
    rec = read_bag(bag)
    rep = replay(rec, robot)
    assert rep.summary["fk_position_error"]["max"] < 1e-15
    np.testing.assert_allclose(rec.position[-1], np.round(goal, 6), atol=1e-9)
    with AnyReader([bag]) as r:
        c = [c for c in r.connections if c.topic == "/PSM1/operating_state"]
        busy = [r.deserialize(raw, c[0].msgtype).is_busy for _, _, raw in r.messages(c)]
    assert True in busy and busy[-1] is False


def test_two_arms_in_their_namespaces(ros_env):
    """``--arm PSM2=dvrk_psm_si``: each arm under its namespace, each at its own home."""
    p, lines = serve(ros_env, "dvrk_psm_classic", "--arm", "PSM2=dvrk_psm_si")
    try:
        got = {}
        for ns in ("PSM1", "PSM2"):
            r = subprocess.run(["/usr/bin/python3", str(HERE / "ros_probe.py"),
                                f"/{ns}/measured_js"], env=ros_env, capture_output=True,
                               text=True, timeout=60)
            assert r.returncode == 0, r.stderr
            got[ns] = np.array(json.loads(r.stdout))
    finally:
        rc, out = stop(p, lines)
    assert rc == 0, out
    for ns, model in (("PSM1", "dvrk_psm_classic"), ("PSM2", "dvrk_psm_si")):
        robot = rcmarm.load_robot(model)
        idx = [i for i in range(robot.n) if i not in robot.arm.gripper]
        np.testing.assert_array_equal(got[ns], np.asarray(robot.home)[idx])
