"""The web viewer (``rcmarm view``): server-level tests through the Python API and viser's GUI
handles, bad input, the CLI hooks, replay of a saved run, and one real headless-browser test.

Every viewer binds 127.0.0.1 on a port found free by binding port 0 first.
"""

from __future__ import annotations

import argparse
import io
import json
import socket
import time
import types
import urllib.request
from pathlib import Path

import numpy as np
import pytest

import rcmarm
from rcmarm.kinematics.so3 import rot_x

pytest.importorskip("viser", reason="the viewer needs viser (pip install viser)")

from helpers import CHROMIUM, CHROMIUM_ARGS, free_port, wait_for  # noqa: E402
from helpers import browser as _browser  # noqa: E402
from rcmarm.cli import view as view_cli  # noqa: E402
from rcmarm.viz import viewer as viewer_mod  # noqa: E402
from rcmarm.viz.viewer import Viewer, ViewerError  # noqa: E402


def quat_close(a, b, tol: float = 1e-6) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return min(np.abs(a - b).max(), np.abs(a + b).max()) < tol  # q and −q are one rotation


@pytest.fixture(scope="module")
def robot() -> rcmarm.Robot:
    return rcmarm.load_robot()


@pytest.fixture
def viewer(robot):
    v = Viewer(robot, port=free_port())
    yield v
    v.close()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, robot) -> Path:
    """A short saved `rcmarm simulate` run (spherical mode, a 2 cm move)."""
    from rcmarm.sim import save_run, simulate

    X = robot.pose(robot.home, robot.arm.eef_frame)
    X[:3, 3] += [0.02, 0.0, -0.01]
    d = tmp_path_factory.mktemp("run")
    save_run(simulate(robot, None, X, "spherical", max_time=2.0), d)
    return d


# --------------------------------------------------------------------------- serving
def test_serves_the_page_on_the_requested_port(viewer):
    assert viewer.url == f"http://127.0.0.1:{viewer.port}"
    with urllib.request.urlopen(viewer.url, timeout=5) as r:
        assert r.status == 200
        assert b"<html" in r.read(4096).lower()


def test_one_mesh_per_link_and_the_figure_1_frames(viewer, robot):
    links_with_meshes = {robot.frame_id(link.name) for link in robot.urdf.links if link.visuals}
    assert set(viewer.link_meshes) == links_with_meshes
    assert set(viewer.fig1_frames) == {"base", "car", "rcm", "eef"}
    X = robot.fk(robot.home)
    a = robot.arm
    for key, f in (("base", 0), ("car", a.car_frame), ("rcm", a.rcm_frame),
                   ("eef", a.eef_frame)):
        np.testing.assert_allclose(viewer.fig1_frames[key].position, X[f, :3, 3], atol=1e-9)
    np.testing.assert_allclose(viewer.rcm_sphere.position, X[a.rcm_frame, :3, 3], atol=1e-9)


def test_slider_moves_the_arm_and_coupled_links_follow(viewer, robot):
    i7 = robot.joint_id("Joint7")  # the pitch joint: Joint8 = −q7 and Joint9 = q7 follow
    i4 = robot.joint_id("Joint4")
    before = {f: np.array(h.position) for f, h in viewer.link_meshes.items()}
    viewer.joint_sliders[i7].value = 0.3  # fires the slider's callback, as a drag does
    viewer.joint_sliders[i4].value = -0.4
    q = viewer.q
    assert q[i7] == pytest.approx(0.3) and q[i4] == pytest.approx(-0.4)
    assert np.count_nonzero(q - robot.home) == 2
    viewer.refresh()
    X = robot.fk(q)
    for f, h in viewer.link_meshes.items():
        np.testing.assert_allclose(h.position, X[f, :3, 3], atol=1e-6)
        w = viewer_mod._wxyz(X[f, :3, :3])
        assert quat_close(h.wxyz, w), robot.frame_names[f]
    moved = [robot.frame_names[f] for f in viewer.link_meshes
             if np.linalg.norm(viewer.link_meshes[f].position - before[f]) > 1e-3]
    assert {"Link8", "Link9", "Link13"} <= set(moved)
    # the target was placed on the new pose: the arm holds still
    np.testing.assert_allclose(viewer.target, X[robot.arm.eef_frame], atol=1e-12)
    assert not viewer.tracking


def test_set_q_updates_the_sliders_and_validates(viewer, robot):
    q = robot.home.copy()
    q[0] = 0.1
    viewer.set_q(q)
    assert wait_for(lambda: viewer.joint_sliders[0].value == pytest.approx(0.1), 2.0)
    with pytest.raises(rcmarm.ConfigurationError, match="outside the joint limits.*Joint1"):
        viewer.set_q(np.r_[1.0, q[1:]])
    with pytest.raises(rcmarm.ConfigurationError, match="shape"):
        viewer.set_q(q[:3])
    np.testing.assert_array_equal(viewer.q, q)


def _offset_target(robot, viewer, rotate: bool) -> np.ndarray:
    X = robot.pose(viewer.q, viewer.driven_frame)
    X[:3, 3] += [0.015, -0.01, 0.01]
    if rotate:
        X[:3, :3] = rot_x(0.1) @ X[:3, :3]
    return X


@pytest.mark.parametrize("mode", ["spherical", "cartesian5", "cartesian6", "full"])
def test_controller_drives_the_frame_to_the_target(robot, mode):
    with Viewer(robot, port=free_port(), mode=mode) as v:
        assert v.mode == mode
        X = _offset_target(robot, v, rotate=mode != "cartesian5")
        v.set_target(X)
        e0 = v.readout().position_error
        assert e0 > 0.015
        ok = wait_for(lambda: v.readout().position_error < 5e-4, timeout=6.0)
        r = v.readout()
        assert ok, f"{mode}: position error still {r.position_error * 1e3:.3f} mm ({r.status})"
        if mode != "cartesian5":
            assert r.orientation_error < 5e-3
        np.testing.assert_allclose(robot.pose(v.q, v.driven_frame)[:3, 3], X[:3, 3], atol=5e-4)
        if mode == "spherical":  # the Cartesian arm is held: the RCM point does not move
            assert r.rcm_drift < 1e-9
        np.testing.assert_allclose(v.target_controls.position, X[:3, 3], atol=1e-9)


def test_any_controller_drives_the_viewer(robot):
    """A TaskPriority with a custom stack given to the viewer drives the tip; the RCM holds."""
    from rcmarm.control import TaskPriority

    ctrl = TaskPriority.from_spec("rcm,position,posture")
    with Viewer(robot, port=free_port(), controller=ctrl) as v:
        assert v.mode == "full" and v.driven_frame == robot.arm.eef_frame
        X = _offset_target(robot, v, rotate=False)
        v.set_target(X)
        assert wait_for(lambda: v.readout().position_error < 5e-4, timeout=6.0)
        assert v.readout().rcm_drift < 1e-5
    with pytest.raises(rcmarm.ControlError, match="Controller"):
        Viewer(robot, port=free_port(), controller="full")


def test_moving_a_slider_then_the_target_keeps_the_rcm_where_the_arm_is(robot):
    """Full mode: a user q that moves the Cartesian set-up, then a target drag: the RCM stays at
    the new place (it used to be dragged back to the stale incision point, 261 mm)."""
    with Viewer(robot, port=free_port(), mode="full") as v:
        X = _offset_target(robot, v, rotate=False)
        v.set_target(X)
        assert wait_for(lambda: v.readout().position_error < 5e-4, timeout=6.0)
        q = v.q.copy()
        for j, d in zip(robot.arm.cartesian[:3], (0.04, -0.03, 0.03), strict=True):
            q[j] = np.clip(q[j] + d, robot.lower[j], robot.upper[j])
        v.set_q(q)  # what a slider does
        p1 = robot.pose(v.q, robot.arm.rcm_frame)[:3, 3]
        X = _offset_target(robot, v, rotate=False)
        v.set_target(X)
        assert wait_for(lambda: v.readout().position_error < 5e-4, timeout=6.0)
        assert np.linalg.norm(robot.pose(v.q, robot.arm.rcm_frame)[:3, 3] - p1) < 1e-5


def test_gizmo_drag_drives_the_arm(viewer, robot):
    X = _offset_target(robot, viewer, rotate=False)
    g = viewer.target_controls
    g.position = X[:3, 3]
    # what viser calls when a browser drags the gizmo
    viewer._on_gizmo(types.SimpleNamespace(target=g, phase="update", client=None))
    assert viewer.tracking
    assert viewer.wait_idle(6.0)
    assert viewer.readout().position_error < 2e-4
    assert viewer.last_step.status == "converged"


def test_target_at_the_rcm_point_is_refused(viewer, robot):
    X = robot.pose(viewer.q, robot.arm.eef_frame)
    X[:3, 3] = robot.pose(viewer.q, robot.arm.rcm_frame)[:3, 3]
    with pytest.raises(rcmarm.ControlError, match="RCM"):
        viewer.set_target(X)
    g = viewer.target_controls
    g.position = X[:3, 3]
    viewer._on_gizmo(types.SimpleNamespace(target=g, phase="update", client=None))
    r = viewer.readout()
    assert r.status == "refused" and "RCM" in r.message
    assert not viewer.tracking


def test_home_button_and_mode_dropdown(viewer, robot):
    q = robot.home.copy()
    q[robot.joint_id("Joint6")] = 0.5
    viewer.set_q(q)
    viewer.home_button.value = True  # a click
    np.testing.assert_array_equal(viewer.q, robot.home)
    viewer.mode_dropdown.value = "cartesian6"
    assert viewer.mode == "cartesian6"
    assert viewer.driven_frame == robot.arm.rcm_frame
    np.testing.assert_allclose(viewer.target, robot.pose(viewer.q, robot.arm.rcm_frame))
    with pytest.raises(rcmarm.ControlError, match="unknown control mode"):
        viewer.set_mode("nope")


def test_joints_near_a_limit_are_highlighted(viewer, robot):
    i = robot.joint_id("Joint7")
    q = robot.home.copy()
    q[i] = robot.upper[i] - 0.02 * (robot.upper[i] - robot.lower[i])
    viewer.set_q(q)
    assert viewer.readout().near_limits == ("Joint7",)
    # the scene thread refreshes the readout panel (~10 Hz)
    assert wait_for(lambda: viewer.joint_sliders[i].label.startswith("⚠"), 3.0)
    assert "Joint7" in viewer.readout_markdown.content.split("Near a limit")[1]
    assert not any(s.label.startswith("⚠") for k, s in enumerate(viewer.joint_sliders) if k != i)
    viewer.go_home()
    assert wait_for(lambda: not viewer.joint_sliders[i].label.startswith("⚠"), 3.0)


def test_link_frames_checkbox(viewer, robot):
    assert not any(h.visible for h in viewer.link_frames.values())
    viewer.link_frames_checkbox.value = True
    assert all(h.visible for h in viewer.link_frames.values())
    q = robot.home.copy()
    q[robot.joint_id("Joint11")] = 1.0
    viewer.set_q(q)
    viewer.refresh()
    X = robot.fk(q)
    for f, h in viewer.link_frames.items():
        np.testing.assert_allclose(h.position, X[f, :3, 3], atol=1e-6)


def test_control_loop_runs_at_a_fixed_rate(robot):
    """200 Hz of controller steps: about 100 steps in 0.5 s, never free-running."""
    with Viewer(robot, port=free_port(), control_rate=200.0) as v:
        X = robot.pose(v.q, v.driven_frame)
        X[:3, 3] += [0.05, 0.0, 0.0]  # far: still moving after 0.5 s at 200 Hz
        steps = []
        orig = v._ctrl.step

        def counting(*a, **k):
            steps.append(time.perf_counter())
            return orig(*a, **k)

        v._ctrl.step = counting
        v.set_target(X)
        time.sleep(0.5)
        n = len(steps)
        assert v.tracking
        assert 40 <= n <= 115, n


def test_close_stops_the_threads_and_frees_the_port(robot):
    port = free_port()
    v = Viewer(robot, port=port)
    threads = list(v._threads)
    assert all(t.is_alive() for t in threads) and len(threads) == 2
    v.close()
    assert not any(t.is_alive() for t in threads)
    v.close()  # idempotent
    with socket.socket() as s:  # the port can be bound again
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))


# --------------------------------------------------------------------------- replay
def test_replay_of_a_saved_run(robot, run_dir):
    from rcmarm.sim import load_run

    summary, arrays = load_run(run_dir)
    with Viewer(robot, port=free_port(), run=run_dir) as v:
        assert v.mode == summary["mode"]
        t = arrays["t"]
        k = len(t) // 3
        v.set_replay_time(float(t[k]))
        np.testing.assert_allclose(v.q, arrays["q"][k])
        r = v.readout()
        assert r.status == "replay"
        assert r.position_error == pytest.approx(arrays["position_error"][k])
        v.refresh()
        X = robot.fk(v.q)
        f = robot.arm.eef_frame
        np.testing.assert_allclose(v.link_meshes[f].position, X[f, :3, 3], atol=1e-6)
        assert all(s.disabled for s in v.joint_sliders)
        with pytest.raises(rcmarm.ControlError, match="no live control"):
            v.set_target(X[f])
        v.speed_number.value = 20.0
        v.play()
        assert v.playing
        assert wait_for(lambda: not v.playing, timeout=5.0)  # stops at the end
        assert v.replay_time == pytest.approx(t[-1])
        np.testing.assert_allclose(v.q, arrays["q"][-1])
        assert v.time_slider.value == pytest.approx(t[-1])


# --------------------------------------------------------------------------- bad input
def test_unknown_model_path(tmp_path):
    with pytest.raises(rcmarm.RcmarmError, match="model file not found: .*nope.urdf"):
        Viewer(tmp_path / "nope.urdf", port=free_port())
    with pytest.raises(rcmarm.RcmarmError, match="is a folder"):
        Viewer(tmp_path, port=free_port())


def test_port_in_use(robot):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ViewerError, match=f"^port {port} is in use"):
            Viewer(robot, port=port)


def test_unknown_mode(robot):
    with pytest.raises(rcmarm.ControlError, match="unknown control mode 'fast'"):
        Viewer(robot, port=free_port(), mode="fast")


def _broken_runs(tmp_path: Path, run_dir: Path) -> dict[str, tuple[Path, str]]:
    empty = tmp_path / "empty"
    empty.mkdir()
    bad_json = tmp_path / "bad_json"
    bad_json.mkdir()
    (bad_json / "summary.json").write_text("{not json")
    no_npz = tmp_path / "no_npz"
    no_npz.mkdir()
    (no_npz / "summary.json").write_text(json.dumps({"mode": "spherical"}))
    wrong = tmp_path / "wrong_joints"
    wrong.mkdir()
    (wrong / "summary.json").write_text((run_dir / "summary.json").read_text())
    with np.load(run_dir / "run.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["q"] = arrays["q"][:, :3]
    np.savez(wrong / "run.npz", **arrays)
    return {"missing folder": (tmp_path / "absent", "run folder not found"),
            "empty folder": (empty, "summary.json missing"),
            "bad JSON": (bad_json, "malformed JSON"),
            "no run.npz": (no_npz, "run.npz missing"),
            "wrong joints": (wrong, "the run has 3 joints, the model 'arm_v1' has 11")}


def test_malformed_run_dirs(tmp_path, robot, run_dir):
    port = free_port()
    for d, message in _broken_runs(tmp_path, run_dir).values():
        with pytest.raises(rcmarm.RcmarmError, match=message):
            Viewer(robot, port=port, run=d)
        # nothing was left serving
        with socket.socket() as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(("127.0.0.1", port))


def test_is_loopback():
    for h in ("127.0.0.1", "localhost", "::1", "127.0.0.2"):
        assert viewer_mod.is_loopback(h)
    for h in ("0.0.0.0", "192.168.1.2", "::", "example.org"):
        assert not viewer_mod.is_loopback(h)


# --------------------------------------------------------------------------- CLI hooks
def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="rcmarm")
    view_cli.register(parser.add_subparsers(dest="command"))
    return parser.parse_args(argv)


def test_add_view_command_parses_the_options():
    a = _parse(["view", "m.toml", "--port", "9000", "--host", "::1", "--log", "runs/a",
                "--mode", "full"])
    assert (a.model, a.port, a.host, a.log, a.mode) == ("m.toml", 9000, "::1", "runs/a", "full")
    assert a.func is view_cli.run_view
    a = _parse(["view"])
    assert (a.model, a.port, a.host, a.log, a.mode) == (None, 8080, "127.0.0.1", None, None)
    with pytest.raises(SystemExit):
        _parse(["view", "--mode", "fast"])


def test_run_view_prints_the_url_and_stops_cleanly(monkeypatch, capsys):
    port = free_port()
    served = {}

    def fake_serve(self):  # stands for "serve until Ctrl-C"
        served["url"] = self.url
        raise KeyboardInterrupt

    monkeypatch.setattr(Viewer, "serve_forever", fake_serve)
    assert view_cli.run_view(_parse(["view", "--port", str(port)])) == 0
    out = capsys.readouterr()
    assert f"http://127.0.0.1:{port}" in out.out and served["url"] in out.out
    assert "viser" not in out.out  # viser's own banner is kept out of the CLI's output


def test_run_view_bad_input_raises_rcmarm_errors(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(rcmarm.RcmarmError, match=f"port {port} is in use"):
            view_cli.run_view(_parse(["view", "--port", str(port)]))
    with pytest.raises(rcmarm.RcmarmError, match="summary.json missing"):
        view_cli.run_view(_parse(["view", "--port", str(free_port()), "--log",
                                    str(tmp_path)]))


def test_cli_view_errors_exit_2(capsys):
    from rcmarm import cli

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert cli.main(["view", "--port", str(port)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"rcmarm: error: port {port} is in use on 127.0.0.1; pick another with --port"


# --------------------------------------------------------------------------- the browser
def _pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def _arm_blue(img: np.ndarray) -> int:
    """Pixels of the blue pitch links (URDF colour 64, 112, 181, shaded)."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(np.count_nonzero((b > r + 60) & (b > g + 30) & (b > 90)))


def _arm_dark(img: np.ndarray) -> int:
    """Pixels of the dark grey base (URDF colour 76, 76, 76, shaded)."""
    return int(np.count_nonzero(img.max(axis=-1) < 70))


def test_browser_draws_the_arm(robot):
    """Headless Chromium opens the page: the canvas shows the arm (its blue and dark links);
    hiding the meshes from Python removes them; a second tab shares the state and closing it
    loses nothing; "Focus on instrument" and "Whole arm" with the browser open move the
    browser's own camera (what it reports back) where focus() put it (setting look_at before
    position left it looking past the arm)."""
    sync_playwright = _browser()
    with Viewer(robot, port=free_port()) as v, sync_playwright() as p:
        v.focus("arm")  # the whole arm (the default camera frames the instrument)
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1100, "height": 800})
            page.goto(v.url)
            page.wait_for_selector("canvas", timeout=60_000)
            assert wait_for(lambda: len(v.server.get_clients()) == 1, 10.0)

            def scene() -> np.ndarray:  # the 3-D view, left of the GUI panel
                return _pixels(page.screenshot())[:, :700]

            assert wait_for(lambda: _arm_blue(scene()) > 2000, 20.0, 0.5), \
                "the arm's blue links never appeared"
            shot = scene()
            n_colours = len(np.unique(shot.reshape(-1, 3) @ np.array([1, 256, 65536])))
            assert n_colours > 200, n_colours
            assert shot.std() > 20, shot.std()
            blue, dark = _arm_blue(shot), _arm_dark(shot)
            assert dark > 2000, dark

            v.show_meshes(False)
            # (frame axes and the gizmo are blue too: they stay)
            assert wait_for(lambda: _arm_dark(scene()) < dark / 10, 10.0, 0.3), \
                "hiding the meshes did not change the picture"
            assert _arm_blue(scene()) < blue / 3
            v.show_meshes(True)
            assert wait_for(lambda: _arm_blue(scene()) > blue / 2, 10.0, 0.3)

            # A second tab sees the same state; closing one tab loses nothing.
            page2 = browser.new_page(viewport={"width": 1100, "height": 800})
            page2.goto(v.url)
            page2.wait_for_selector("canvas", timeout=60_000)
            assert wait_for(lambda: len(v.server.get_clients()) == 2, 10.0)
            q = robot.home.copy()
            q[robot.joint_id("Joint4")] = 0.6
            v.set_q(q)
            page2.close()
            assert wait_for(lambda: len(v.server.get_clients()) == 1, 10.0)
            np.testing.assert_array_equal(v.q, q)
            # the remaining tab redraws the arm in its new pose
            assert wait_for(lambda: np.abs(scene() - shot).max(axis=-1).mean() > 1.0, 10.0,
                            0.3)

            (client,) = v.server.get_clients().values()
            for what in ("instrument", "arm", "instrument", "arm"):
                look, pos = v.focus(what)

                def there(look=look, pos=pos) -> bool:
                    return bool(np.allclose(client.camera.look_at, look, atol=1e-4)
                                and np.allclose(client.camera.position, pos, atol=1e-4))

                assert wait_for(there, 10.0, 0.1), (what, client.camera.look_at, look)
            assert wait_for(lambda: _arm_dark(scene()) > dark / 2, 20.0, 0.5), \
                "the whole arm's view does not show the arm's base"
        finally:
            browser.close()


# --------------------------------------------------------------------------- other models
PSM = Path(__file__).parents[1] / "data" / "dvrk_psm"


def test_a_urdf_without_an_arm_description():
    """Sliders and meshes, but no target, no controller thread, only the base frame."""
    with Viewer(PSM / "psm.urdf", port=free_port()) as v:
        assert v.robot.arm is None and v.target_controls is None
        assert [t.name for t in v._threads] == ["rcmarm-view-scene"]
        assert set(v.fig1_frames) == {"base"}
        v.joint_sliders[0].value = 0.2
        assert v.q[0] == pytest.approx(0.2)
        with pytest.raises(rcmarm.ControlError, match="no live control"):
            v.set_target(np.eye(4))
        r = v.readout()
        assert np.isnan(r.position_error) and np.isnan(r.sigma_min)


def test_the_dvrk_psm_follows_a_target():
    with Viewer(PSM / "psm.toml", port=free_port()) as v:
        X = v.robot.pose(v.q, v.driven_frame)
        X[:3, 3] += [0.005, -0.004, 0.003]
        v.set_target(X)
        assert wait_for(lambda: v.readout().position_error < 2e-4, 6.0), v.readout()
