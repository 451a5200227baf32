"""Teleoperation: motion scaling, clutch, alignment, registration; the viewer's gizmo and a
remote arm as the driven arm."""

import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import rcmarm
from helpers import CHROMIUM, CHROMIUM_ARGS, browser, free_port, wait_for
from rcmarm.drive import Arm, Server, connect
from rcmarm.kinematics.so3 import rot_x, rot_z, rotation_angle
from rcmarm.teleop import Teleop, TeleopRefused


@pytest.fixture
def arm():
    a = Arm().start(thread=False)
    yield a
    a.stop()


def drive(arm, tele, Xm0, delta, periods=1000, settle=1500):
    """Move the master from Xm0 by ``delta`` (3,) over ``periods`` periods, one update each."""
    for k in range(1, periods + 1):
        X = Xm0.copy()
        X[:3, 3] += np.asarray(delta) * k / periods
        tele.update(X)
        arm.step()
    arm.step(settle)
    return X


def test_scale_clutch_and_release(arm):
    tele = Teleop(arm, scale=0.2)
    Xm = arm.measured_cp() + 0.0  # the master starts aligned with the tool
    Xm[:3, 3] += [0.3, 0.1, 0.05]  # anywhere in its own workspace
    tele.engage(Xm)
    p0 = arm.measured_cp()[:3, 3]
    Xm = drive(arm, tele, Xm, [0.05, 0.0, 0.0])
    moved = arm.measured_cp()[:3, 3] - p0
    assert moved[0] == pytest.approx(0.010, abs=0.5e-3)  # 50 mm of master: 10 mm of tool
    assert np.linalg.norm(moved[1:]) <= 0.2e-3
    # clutch: the master moves 30 mm, the tool does not (it holds its commanded pose)
    tele.clutch(True)
    p1 = tele.target[:3, 3].copy()
    eps = arm.controller.params.p_eps
    Xm = drive(arm, tele, Xm, [0.0, 0.03, 0.0], settle=200)
    assert np.linalg.norm(arm.measured_cp()[:3, 3] - p1) <= eps
    # release: no jump, then motion continues from the commanded pose
    tele.clutch(False)
    np.testing.assert_allclose(tele.update(Xm)[:3, 3], p1, atol=1e-12)
    arm.step(300)
    assert np.linalg.norm(arm.measured_cp()[:3, 3] - p1) <= eps
    drive(arm, tele, Xm, [0.0, 0.0, -0.02])
    dz = arm.measured_cp()[2, 3] - p1[2]
    assert dz == pytest.approx(-0.004, abs=0.5e-3)
    assert arm.incision_distance() <= 1e-9


def test_orientation_follows_one_to_one(arm):
    tele = Teleop(arm, scale=0.2)
    Xm0 = arm.measured_cp()
    tele.engage(Xm0)
    R0 = arm.measured_cp()[:3, :3]
    for k in range(1, 1001):
        X = Xm0.copy()
        X[:3, :3] = rot_z(0.2 * k / 1000) @ Xm0[:3, :3]
        tele.update(X)
        arm.step()
    for _ in range(1500):  # the master holds still, still streaming (a stopped stream holds)
        tele.update(X)
        arm.step()
    R = arm.measured_cp()[:3, :3]
    assert rotation_angle(R.T @ rot_z(0.2) @ R0) <= 2 * arm.controller.params.theta_eps


def test_registration_maps_master_axes(arm):
    tele = Teleop(arm, scale=0.5, registration=rot_z(math.pi / 2), orientation_scale=0.0)
    Xm = np.eye(4)  # no orientation teleoperated: any master orientation engages
    tele.engage(Xm)
    p0 = arm.measured_cp()[:3, 3]
    drive(arm, tele, Xm, [0.01, 0.0, 0.0])
    moved = arm.measured_cp()[:3, 3] - p0
    np.testing.assert_allclose(moved, [0.0, 0.005, 0.0], atol=0.2e-3)  # master x: tool y


def test_misaligned_master_is_refused(arm):
    tele = Teleop(arm, align_tolerance=math.radians(20))
    X = arm.measured_cp()
    X[:3, :3] = rot_x(math.radians(35)) @ X[:3, :3]
    with pytest.raises(TeleopRefused, match="35.0 deg") as e:
        tele.engage(X)
    assert e.value.angle == pytest.approx(math.radians(35))
    assert not tele.engaged
    assert tele.update(X) is None  # not engaged: nothing is sent
    with pytest.raises(rcmarm.exceptions.DriveError, match="scale"):
        Teleop(arm, scale=0.0)


def test_teleop_of_a_remote_arm():
    with Server(Arm(), "tcp://127.0.0.1:0") as server:
        remote = connect(server.address)
        tele = Teleop(remote, scale=0.2)
        Xm = remote.measured_cp()
        tele.engage(Xm)
        p0 = remote.measured_cp()[:3, 3]
        for k in range(1, 201):
            X = Xm.copy()
            X[1, 3] += 0.05 * k / 200
            tele.update(X)
            time.sleep(0.002)
        time.sleep(1.0)
        moved = remote.measured_cp()[:3, 3] - p0
        assert moved[1] == pytest.approx(0.010, abs=0.5e-3)
        remote.close()


def test_viewer_gizmo_is_the_master():
    from rcmarm.viz.viewer import Viewer

    arm = Arm()
    with Viewer(arm.robot, port=0) as viewer:
        tele = viewer.attach_teleop(arm, scale=0.2)
        assert arm.running
        Xm = arm.setpoint_cp()
        p0 = Xm[:3, 3].copy()
        viewer.set_target(Xm)  # the first drag engages, aligned
        for k in range(1, 101):
            X = Xm.copy()
            X[0, 3] += 0.05 * k / 100
            viewer.set_target(X)
            time.sleep(0.005)
        time.sleep(1.0)
        assert tele.engaged
        moved = arm.measured_cp()[:3, 3] - p0
        # the gizmo at rest is still streamed (a keep-alive): the tool reaches its target
        assert np.linalg.norm(arm.measured_cp()[:3, 3] - tele.target[:3, 3]) <= 2e-4
        assert moved[0] == pytest.approx(0.010, abs=0.5e-3)
        time.sleep(0.2)
        np.testing.assert_allclose(viewer.q, arm.measured_q())  # shows the arm as measured
    arm.stop()


def test_rcmarm_teleop_command():
    p = subprocess.Popen([sys.executable, "-m", "rcmarm.cli", "teleop", "--port", "0"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = p.stdout.readline()
        assert "rcmarm teleop" in line and "http://127.0.0.1:" in line, line
    finally:
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=20)
    assert p.returncode == 0 and "Traceback" not in err, err


def test_browser_teleop_panel():
    """Headless Chromium: the Teleop panel is on the page and its clutch, clicked there,
    clutches the teleoperation."""
    from rcmarm.viz.viewer import Viewer

    sync_playwright = browser()
    arm = Arm()
    with Viewer(arm.robot, port=free_port()) as v, sync_playwright() as p:
        tele = v.attach_teleop(arm, scale=0.2)
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            page = b.new_page(viewport={"width": 1100, "height": 800})
            page.goto(v.url)
            page.wait_for_selector("canvas", timeout=20_000)
            page.get_by_text("Drag the gizmo to engage.").wait_for(timeout=20_000)
            assert not tele.clutched
            page.get_by_text("Clutch", exact=True).click()
            assert wait_for(lambda: tele.clutched, 10.0)
        finally:
            b.close()
    arm.stop()


def test_clutch_strokes_add_up(arm):
    # ten 1 mm master strokes, clutching each time before the tool has caught up: the tool
    # re-anchors to its commanded pose, so the strokes add up to 10 mm (re-anchoring where the
    # lagging tool was lost ~11 %)
    tele = Teleop(arm, scale=1.0)
    Xm = arm.measured_cp()
    tele.engage(Xm)
    p0 = arm.measured_cp()[:3, 3].copy()
    for _ in range(10):
        for k in range(1, 21):  # 1 mm in 20 ms
            X = Xm.copy()
            X[0, 3] += 0.001 * k / 20
            tele.update(X)
            arm.step()
        tele.clutch(True)
        assert arm.measured_cp()[0, 3] - p0[0] < tele.target[0, 3] - p0[0] - 1e-4  # lagging
        tele.update(Xm)  # the master goes back while clutched
        tele.clutch(False)
    for _ in range(1500):  # the master still, streaming
        tele.update(Xm)
        arm.step()
    moved = arm.measured_cp()[:3, 3] - p0
    assert moved[0] == pytest.approx(0.010, abs=0.1e-3)
    assert np.linalg.norm(moved[1:]) <= 0.1e-3
