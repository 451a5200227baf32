"""The viewer under hostile input (issue #15.6, #15.7): every value from the browser is
checked (finite, within the limits; a clamped value is shown in its box), the scene thread
keeps serving, and aborted connections are reported once, in one line, without tracebacks."""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import time
import urllib.request

import numpy as np
import pytest

import rcmarm
from helpers import free_port

pytest.importorskip("viser", reason="the viewer needs viser (pip install viser)")

from rcmarm.viz.viewer import Viewer, browser_float  # noqa: E402


@pytest.fixture(scope="module")
def robot():
    return rcmarm.load_robot()


@pytest.fixture
def viewer(robot):
    v = Viewer(robot, port=free_port())
    yield v
    v.close()


def _scene_alive(v: Viewer) -> bool:
    return all(t.is_alive() for t in v._threads)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])  # msgpack floats
def test_a_bad_slider_value_is_refused_and_the_box_restored(viewer, robot, bad):
    i = robot.joint_id("Joint7")
    q0 = viewer.q.copy()
    viewer.joint_sliders[i].value = bad  # as a websocket message would set it
    np.testing.assert_array_equal(viewer.q, q0)
    assert viewer.joint_sliders[i].value == pytest.approx(q0[i])
    assert "not a finite number" in viewer.readout().message
    time.sleep(0.2)  # a few scene updates
    assert _scene_alive(viewer)
    viewer.joint_sliders[i].value = 0.2  # and it still works
    assert viewer.q[i] == pytest.approx(0.2)
    assert np.all(np.isfinite(viewer.q))


def test_a_typed_value_beyond_the_limit_is_clamped_in_the_box_too(viewer, robot):
    i = robot.joint_id("Joint7")
    hi = float(robot.upper[i])
    viewer.joint_sliders[i].value = hi + 5.0
    assert viewer.q[i] == hi
    assert viewer.joint_sliders[i].value == hi  # the box shows what the arm does
    viewer.joint_sliders[i].value = float(robot.lower[i]) - 1.0
    assert viewer.q[i] == viewer.joint_sliders[i].value == float(robot.lower[i])


def test_a_mode_that_is_not_a_choice_is_ignored(viewer):
    viewer.mode_dropdown.value = "warp_drive"
    assert viewer.mode == "spherical" and viewer.mode_dropdown.value == "spherical"
    assert _scene_alive(viewer)


def test_replay_time_and_speed_from_the_browser_are_checked(robot, tmp_path):
    from rcmarm.sim import simulate

    X = robot.pose(robot.home, robot.arm.eef_frame)
    X[:3, 3] += [0.01, 0.0, 0.0]
    simulate(robot, None, X).save(tmp_path / "r")
    v = Viewer(robot, port=free_port(), run=tmp_path / "r")
    try:
        v.set_replay_time(0.1)
        k = v._replay.k
        v.time_slider.value = math.nan
        assert v._replay.k == k and v.time_slider.value == pytest.approx(v._replay.t[k])
        v.speed_number.value = math.nan
        v.play()
        time.sleep(0.3)
        assert _scene_alive(v) and math.isfinite(v._replay.clock)
    finally:
        v.close()


def test_browser_float():
    assert browser_float(1) == 1.0 and browser_float(np.float32(2.5)) == 2.5
    for bad in (math.nan, math.inf, "3", None, True, [1.0], 10 ** 400):
        assert browser_float(bad) is None


def test_aborted_connections_are_reported_once_and_the_server_keeps_serving():
    port = free_port()
    p = subprocess.Popen([sys.executable, "-m", "rcmarm.cli", "view", "--port", str(port)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().startswith("rcmarm view:")  # serving
        for k in range(20):  # a port scan: connect and close, or send junk and close
            with socket.create_connection(("127.0.0.1", port)) as s:
                if k % 2:
                    s.sendall(b"\x16\x03\x01 not http\r\n\r\n")
                    time.sleep(0.02)
        time.sleep(0.5)
        with urllib.request.urlopen(f"http://127.0.0.1:{port}", timeout=30) as r:
            assert r.status == 200
    finally:
        p.terminate()
        _, err = p.communicate(timeout=60)
    assert "Traceback" not in err, err
    lines = [ln.strip() for ln in err.splitlines() if "connection" in ln]
    assert len(lines) == 1 and lines[0].startswith("rcmarm view: a connection failed"), err


def test_labels_of_coincident_frames_are_stacked_not_overprinted():
    import warnings

    from rcmarm.viz.viewer import LABEL_GAP, label_positions

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        v = Viewer("dvrk_psm_classic", port=free_port())
    try:
        v.refresh()
        X = v.robot.fk(v.q)
        pos = {k: np.asarray(h.position) for k, h in v.fig1_labels.items()}
        frames = {k: X[v._fig1_index[k], :3, 3] for k in v.fig1_labels}
        # the PSM's base, p_car and RCM sit at one point: three labels one gap apart
        assert np.linalg.norm(frames["base"] - frames["rcm"]) < LABEL_GAP
        z = sorted(pos[k][2] for k in ("base", "car", "rcm"))
        assert min(np.diff(z)) >= LABEL_GAP - 1e-12
        np.testing.assert_allclose(pos["base"], frames["base"] + [0.6 * LABEL_GAP, 0,
                                                                  0.6 * LABEL_GAP])
        # the target label sits below the target, the end effector's above its frame
        t = np.asarray(v.target_label.position)
        assert t[2] < v.target[2, 3] < pos["eef"][2]
        assert pos["eef"][2] - t[2] >= 1.5 * LABEL_GAP
    finally:
        v.close()
    far = label_positions({"a": np.zeros(3), "b": np.array([1.0, 0, 0])})
    assert far["a"][2] == far["b"][2]  # apart: no stacking
