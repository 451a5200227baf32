"""Faults and bad input on the ROS graph, with Debian's own tools as the peers (``rostopic
pub``): a topic published by two nodes (the first keeps it; logged), a publisher of the wrong
message type (refused by ROS; the arm does not move), the ROS master dying and coming back (the
arm holds, logged; topics registered again and the arm is driven again)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
import warnings
from pathlib import Path

import numpy as np
from ros_helpers import online, serve, stop

import rcmarm
from helpers import free_port

HERE = Path(__file__).parent


def _home():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = rcmarm.load_robot("dvrk_psm_classic")
    return np.asarray(r.home)[[i for i in range(r.n) if i not in r.arm.gripper]]


def _js(env):
    p = subprocess.run(["/usr/bin/python3", str(HERE / "ros_probe.py"), "/PSM1/measured_js"],
                       env=env, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    return np.array(json.loads(p.stdout))


def _pub(env, name, topic, typ, msg, rate=50):
    return subprocess.Popen(["rostopic", "pub", "-r", str(rate), topic, typ, msg,
                             f"__name:={name}"], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)


def _end(p):
    os.killpg(p.pid, signal.SIGINT)
    try:
        p.wait(timeout=15)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()


def _until(pred, timeout=20.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.2)
    return pred()


def test_two_publishers_the_first_keeps_the_topic(ros_env):
    server, lines = serve(ros_env, "dvrk_psm_classic")
    q = _home()
    a, b = q.copy(), q.copy()
    a[0] += 0.05
    b[0] -= 0.05
    fmt = lambda v: "{position: [" + ", ".join(f"{x:.6f}" for x in v) + "]}"  # noqa: E731
    pa = _pub(ros_env, "pub_a", "/PSM1/servo_jp", "sensor_msgs/JointState", fmt(a))
    try:
        assert _until(lambda: abs(_js(ros_env)[0] - a[0]) < 1e-5)
        pb = _pub(ros_env, "pub_b", "/PSM1/servo_jp", "sensor_msgs/JointState", fmt(b))
        try:
            time.sleep(3.0)
            np.testing.assert_allclose(_js(ros_env), np.round(a, 6), atol=1e-9)  # still A
        finally:
            _end(pb)
    finally:
        _end(pa)
        rc, log = stop(server, lines)
    assert rc == 0, log
    assert "/PSM1/servo_jp is published by two nodes (/pub_a, /pub_b): ignoring /pub_b" in log


def test_wrong_message_type_is_refused_by_ros(ros_env):
    server, lines = serve(ros_env, "dvrk_psm_classic")
    q0 = _js(ros_env)
    p = _pub(ros_env, "pub_wrong", "/PSM1/servo_jp", "std_msgs/String", "data: '1 2 3'")
    try:
        time.sleep(3.0)
        np.testing.assert_array_equal(_js(ros_env), q0)  # nothing moved, the bridge serves
    finally:
        _end(p)
        rc, log = stop(server, lines)
    assert rc == 0, log


def _roscore(env, port):
    p = subprocess.Popen(["roscore", "-p", str(port)], env=env, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, start_new_session=True)
    assert _until(lambda: online(env["ROS_MASTER_URI"]), 30), "roscore did not start"
    return p


def test_master_dies_and_comes_back(ros_env):
    port = free_port()
    env = dict(ros_env, ROS_MASTER_URI=f"http://127.0.0.1:{port}")
    core = _roscore(env, port)
    server = None
    try:
        server, lines = serve(env, "dvrk_psm_classic")
        q0 = _js(env)
        _end(core)
        time.sleep(4.0)  # the bridge's watch polls at 1 Hz
        core = _roscore(env, port)
        goal = q0.copy()
        goal[0] += 0.05

        def moved():
            pub = subprocess.run(
                ["rostopic", "pub", "-1", "/PSM1/move_jp", "sensor_msgs/JointState",
                 "{position: [" + ", ".join(f"{x:.6f}" for x in goal) + "]}"],
                env=env, capture_output=True, timeout=60)
            return pub.returncode == 0 and abs(_js(env)[0] - round(goal[0], 6)) < 1e-6

        assert _until(moved, 60), "the arm was not driven after the master came back"
    finally:
        if server is not None:
            rc, log = stop(server, lines)
        _end(core)
    assert rc == 0, log
    assert "the ROS master is unreachable: the arms hold" in log
    assert "the ROS master is back: topics registered again" in log


def test_a_second_server_for_the_same_arm_replaces_the_first(ros_env):
    """ROS 1 shuts a node down when another takes its name: the first ``rcmarm ros`` for
    /PSM1 then stops in one line (exit 2) instead of serving a dead node."""
    p1, l1 = serve(ros_env, "dvrk_psm_classic")
    p2, l2 = serve(ros_env, "dvrk_psm_classic")
    try:
        out1, _ = p1.communicate(timeout=60)
    finally:
        rc2, log2 = stop(p2, l2)
    assert p1.returncode == 2
    assert ("rcmarm: error: ROS shut the node /rcmarm_PSM1 down (another node took its "
            "name?): the arms are stopped") in out1
    assert rc2 == 0, log2


def test_a_subscriber_that_never_reads_slows_no_one(ros_env):
    """A reader stuck in its callbacks on three 1 kHz topics: 8 s later another reader still
    gets measured_js at most of its rate (a queue of 10 and a thread per connection)."""
    server, lines = serve(ros_env, "dvrk_psm_classic", "--publish-rate", "1000")
    stuck = subprocess.Popen(["/usr/bin/python3", str(HERE / "ros_readers.py"), "stuck",
                              "/PSM1"], env=ros_env, stdout=subprocess.PIPE, text=True,
                             start_new_session=True)
    try:
        assert stuck.stdout.readline().strip() == "stuck"
        time.sleep(8.0)  # its sockets' buffers fill
        c = subprocess.run(["/usr/bin/python3", str(HERE / "ros_readers.py"), "count", "/PSM1",
                            "3"], env=ros_env, capture_output=True, text=True, timeout=60)
        assert c.returncode == 0, c.stderr
        n = int(c.stdout.strip().splitlines()[-1])
    finally:
        os.killpg(stuck.pid, signal.SIGKILL)
        stuck.wait()
        rc, log = stop(server, lines)
    assert rc == 0, log
    print(f"measured_js beside a stuck reader: {n} in 3 s")
    assert n >= 1000, n  # of the 3000 published in 3 s; nothing at all if the publisher blocked


def test_malformed_messages_are_dropped(ros_env):
    """JointState-typed bytes that are no JointState (an array declaring 2^30 elements): rospy
    fails to deserialize them and drops them; the arm does not move and the bridge serves on
    (a valid servo_jp afterwards is followed)."""
    server, lines = serve(ros_env, "dvrk_psm_classic")
    try:
        q0 = _js(ros_env)
        m = subprocess.run(["/usr/bin/python3", str(HERE / "malformed_pub.py"),
                            "/PSM1/servo_jp"], env=ros_env, capture_output=True, text=True,
                           timeout=120)
        assert m.returncode == 0, m.stderr
        assert m.stdout.startswith("connected 1")  # the bridge was connected (rospy then drops
        # the connection on the bytes it cannot read: in its log file, not on the console)
        time.sleep(1.0)
        np.testing.assert_array_equal(_js(ros_env), q0)
        goal = q0.copy()
        goal[0] += 0.01
        ok = subprocess.run(["rostopic", "pub", "-1", "/PSM1/servo_jp", "sensor_msgs/JointState",
                             "{position: [" + ", ".join(f"{x:.6f}" for x in goal) + "]}"],
                            env=ros_env, capture_output=True, timeout=60)
        assert ok.returncode == 0
        assert _until(lambda: abs(_js(ros_env)[0] - round(goal[0], 6)) < 1e-9)
    finally:
        rc, log = stop(server, lines)
    assert rc == 0, log
    assert "servo set-points received 1, applied 1" in log  # the valid one only
