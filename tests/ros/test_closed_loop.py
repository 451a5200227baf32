"""rcmarm driving a ROS arm (issue 21.2): one process serves a simulated PSM with
``rcmarm ros``, another runs rcmarm's task-priority controller (RCM, a forbidden sphere in the
straight line's way, the pose) on it through the ``ros`` plant, and Debian's ``rosbag record``
records the served arm's topics. From the bag alone (FK of the recorded measured_js): the tip
capsule never entered the sphere and the instrument line stayed at the incision; without the
sphere task the same move goes through the sphere (the check can fail).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from ros_helpers import SRC, serve, stop

import rcmarm
from rcmarm.control.tasks import ForbiddenSphere
from rcmarm.scene import fixture_distances

HERE = Path(__file__).parent


def _record(env, path: Path, topics):
    p = subprocess.Popen(["rosbag", "record", "-O", str(path), *topics], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True)
    time.sleep(2.0)  # subscribed before the move starts (no assertion hinges on it)
    return p


def _stop_record(p, path: Path):
    os.killpg(p.pid, signal.SIGINT)
    p.wait(timeout=30)
    end = time.monotonic() + 10
    while not path.exists() and time.monotonic() < end:
        time.sleep(0.1)
    assert path.exists(), f"rosbag record left no {path}"


@pytest.mark.parametrize("sphere", ["sphere", "none"])
def test_task_priority_over_ros_keeps_out_of_a_sphere(ros_env, tmp_path, sphere):
    pytest.importorskip("rosbags")
    from rcmarm.ros.bags import read_bag, replay

    server, lines = serve(ros_env, "dvrk_psm_classic", "--publish-rate", "250")
    bag = tmp_path / "loop.bag"
    rec = _record(ros_env, bag, ["/PSM1/measured_js", "/PSM1/measured_cp"])
    try:
        env = dict(ros_env, PYTHONPATH=os.pathsep.join(
            p for p in (SRC, ros_env.get("PYTHONPATH")) if p))
        c = subprocess.run([sys.executable, str(HERE / "closed_loop.py"), "/PSM1", sphere],
                           env=env, capture_output=True, text=True, timeout=240)
        assert c.returncode == 0, c.stderr
        out = json.loads(c.stdout.strip().splitlines()[-1])
    finally:
        _stop_record(rec, bag)
        rc, log = stop(server, lines)
    assert rc == 0, log
    assert out["fault"] == "", out
    assert out["status"] == "done", out
    assert np.linalg.norm(np.subtract(out["measured"], out["goal"])) <= 1e-4 + 1e-9
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        robot = rcmarm.load_robot("dvrk_psm_classic")
    r = read_bag(bag)
    rep = replay(r, robot)
    assert rep.summary["measured_js"]["messages"] > 100
    # the FK of the recorded joints is the recorded pose (the served arm's own FK)
    assert rep.summary["fk_position_error"]["max"] < 1e-6
    assert rep.summary["incision_distance_max"] < 1e-9
    idx = [i for i in range(robot.n) if i not in robot.arm.gripper]
    Q = np.tile(robot.home, (len(r.js_t), 1))
    Q[:, idx] = r.position
    ball = ForbiddenSphere(out["center"], out["radius"])
    margin = fixture_distances(robot, Q, [ball])["forbidden_sphere"]  # |w - c| - R - r
    tip = np.array([robot.pose(q, robot.arm.eef_frame)[:3, 3] for q in Q])
    assert np.linalg.norm(tip[-1] - tip[0]) > 0.03  # the arm went the whole way
    print(f"{sphere}: smallest margin {margin.min() * 1e3:.4f} mm, {len(r.js_t)} samples, "
          f"incision {rep.summary['incision_distance_max']:.3g} m, set-points sent "
          f"{out['published']}")
    if sphere == "sphere":
        assert margin.min() >= -1e-4, margin.min()  # outside, to the damper's 0.1 mm
    else:
        assert margin.min() < -0.005  # the straight line goes 5+ mm into it
