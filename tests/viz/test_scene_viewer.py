"""The scene viewer (``rcmarm view --scene``) on real viser servers: every arm's node at its
base pose and its links at base · fk(q), the fixtures at their world places, the playback of a
``simulate_scene`` run (the arms at the logged q, the active fixture red), fixtures moved in
every arm's task (in that arm's base frame), the CLI; and in headless Chromium, a fixture's
gizmo dragged with the mouse (also for the one-arm viewer).

The expected poses are computed here from the scene's numbers (the TOML / the bases) with
scipy's quaternions and numpy's inverse, not with the viewer's helpers.
"""

from __future__ import annotations

import argparse
import socket
import time
import types
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import rcmarm
from rcmarm.scene import Scene, load_scene, simulate_scene

pytest.importorskip("viser", reason="the viewer needs viser (pip install viser)")

from helpers import CHROMIUM, CHROMIUM_ARGS, free_port, wait_for  # noqa: E402
from helpers import browser as _browser  # noqa: E402
from rcmarm.cli import view as view_cli  # noqa: E402
from rcmarm.viz.fixtures3d import ACTIVE_COLOR, FIXTURE_COLOR  # noqa: E402
from rcmarm.viz.scene_viewer import SceneViewer  # noqa: E402
from rcmarm.viz.viewer import ViewerError  # noqa: E402

# the dVRK models' LFS meshes are missing: drawn as capsules, said once per viewer
pytestmark = pytest.mark.filterwarnings("ignore:.*mesh file:rcmarm.RcmarmWarning")


def _pose(wxyz, position) -> np.ndarray:
    w, x, y, z = np.asarray(wxyz, dtype=float)
    X = np.eye(4)
    X[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
    X[:3, 3] = position
    return X


def _rigid(rng: np.random.Generator, center, spread: float) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    X[:3, 3] = np.asarray(center) + rng.uniform(-spread, spread, 3)
    return X


def _robots() -> dict[str, rcmarm.Robot]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        return {m: rcmarm.load_robot(m) for m in ("arm_v1", "dvrk_psm_si", "dvrk_ecm_classic",
                                                  "dvrk_psm_classic")}


ROBOTS = _robots()


def _family_scene(seed: int) -> tuple[Scene, list[dict]]:
    """Arm V1.0, the PSM Si and the ECM at random base poses; a sphere for all, a tilted
    half-space for two, a rotated workspace box for the ECM (world-frame tables)."""
    rng = np.random.default_rng(seed)
    bases = {"v1": _rigid(rng, [0.0, 0.0, 0.0], 0.1), "si": _rigid(rng, [0.6, 0.3, -0.8], 0.1),
             "ecm": _rigid(rng, [0.5, -0.3, -0.8], 0.1)}
    box = _rigid(rng, [0.5, 0.0, -0.9], 0.05)
    n = rng.normal(size=3)
    fixtures = [
        {"type": "forbidden_sphere", "center": rng.uniform(-0.2, 0.2, 3).tolist(),
         "radius": 0.02},
        {"type": "forbidden_halfspace", "point": [0.4, 0.1, -1.1],
         "normal": (n / np.linalg.norm(n)).tolist(), "arms": ["v1", "si"]},
        {"type": "workspace_box", "center": box.tolist(), "half_extents": [0.1, 0.05, 0.08],
         "arms": ["ecm"]},
    ]
    models = {"v1": "arm_v1", "si": "dvrk_psm_si", "ecm": "dvrk_ecm_classic"}
    scene = Scene.from_arms([(k, ROBOTS[models[k]], bases[k]) for k in bases],
                            fixtures=fixtures)
    return scene, fixtures


@pytest.fixture(scope="module", params=[0, 1], ids=["seed0", "seed1"])
def family(request):
    return _family_scene(request.param)


# --------------------------------------------------------------------------- drawing
def test_every_arm_node_at_its_base_and_its_links_at_base_fk(family):
    scene, _ = family
    rng = np.random.default_rng(7)
    with SceneViewer(scene, port=free_port(), capsules=True) as v:
        assert set(v.arm_nodes) == {"v1", "si", "ecm"}
        for arm in scene.arms:
            node = v.arm_nodes[arm.name]
            assert node.name == f"/arms/{arm.name}"
            np.testing.assert_allclose(_pose(node.wxyz, node.position), arm.base, atol=1e-9)
            lo, hi = arm.robot.lower, arm.robot.upper
            q = np.where(np.isfinite(lo) & np.isfinite(hi), rng.uniform(lo, hi), arm.q0)
            v.set_q(arm.name, q)
        v.refresh()
        for arm in scene.arms:
            node = _pose(v.arm_nodes[arm.name].wxyz, v.arm_nodes[arm.name].position)
            X = arm.robot.fk(v.q[arm.name])
            meshes = v.link_meshes[arm.name]
            assert len(meshes) >= 3, arm.name
            for f, h in meshes.items():
                assert h.name.startswith(f"/arms/{arm.name}/robot/")
                drawn = node @ _pose(h.wxyz, h.position)  # the scene graph composes the two
                np.testing.assert_allclose(drawn, arm.base @ X[f], atol=1e-6,
                                           err_msg=f"{arm.name} {arm.robot.frame_names[f]}")
            # the capsules sit on their frames: the drawn segment ends are base · fk · a, b
            assert set(v.capsule_meshes[arm.name]) == {c.name for c in arm.capsules}
            for c in arm.capsules:
                h = v.capsule_meshes[arm.name][c.name]
                T = node @ _pose(h.wxyz, h.position)
                a, b = c.segment(X)
                np.testing.assert_allclose(T[:3, :3] @ c.a + T[:3, 3],
                                           arm.base[:3, :3] @ a + arm.base[:3, 3], atol=1e-6)
            rcm = arm.base @ X[arm.robot.arm.rcm_frame]
            np.testing.assert_allclose(node[:3, :3] @ v.rcm_spheres[arm.name].position
                                       + node[:3, 3], rcm[:3, 3], atol=1e-6)
        # the checkboxes hide the meshes and the capsules of every arm
        v.meshes_checkbox.value = False
        v.capsules_checkbox.value = False
        for arm in scene.arms:
            assert not any(h.visible for h in v.link_meshes[arm.name].values())
            assert not any(h.visible for h in v.capsule_meshes[arm.name].values())
        v.meshes_checkbox.value = True
        assert all(h.visible for hs in v.link_meshes.values() for h in hs.values())


def test_fixtures_are_drawn_once_at_their_world_places(family):
    scene, fixtures = family
    with SceneViewer(scene, port=free_port()) as v:
        assert v.fixture_names == ["forbidden_sphere", "forbidden_halfspace", "workspace_box"]
        (sphere,) = v.fixture_handles["forbidden_sphere"]
        np.testing.assert_allclose(sphere.position, fixtures[0]["center"], atol=1e-9)
        (slab,) = v.fixture_handles["forbidden_halfspace"]
        n, p = np.array(fixtures[1]["normal"]), np.array(fixtures[1]["point"])
        S = _pose(slab.wxyz, slab.position)
        np.testing.assert_allclose(S[:3, 2], n, atol=1e-9)  # the slab's normal is the plane's
        assert (S[:3, 3] - p) @ n == pytest.approx(-0.001, abs=1e-9)  # just below the plane
        (box,) = v.fixture_handles["workspace_box"]
        np.testing.assert_allclose(_pose(box.wxyz, box.position), fixtures[2]["center"],
                                   atol=1e-9)
        # each gizmo on its fixture's anchor, in the world
        np.testing.assert_allclose(v.fixture_gizmos["forbidden_sphere"].position,
                                   fixtures[0]["center"], atol=1e-9)
        np.testing.assert_allclose(v.fixture_gizmos["workspace_box"].position,
                                   np.array(fixtures[2]["center"])[:3, 3], atol=1e-9)


def test_tissues_are_drawn_at_their_poses_in_their_shapes(tmp_path):
    """The [[tissue]] bodies of a scene file (a box, a sphere, an STL mesh scaled), each a node
    at its world pose with its size, radius or triangles (the mesh's corners times its scale,
    in the tissue frame), in its colour."""
    rng = np.random.default_rng(4)
    poses = [_rigid(rng, [0.7, 0.0, -1.05], 0.05) for _ in range(3)]
    tri = np.array([[[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0]], [[0, 0, 0], [0, 0.01, 0],
                                                             [0, 0, 0.01]]], dtype=np.float32)
    stl = tmp_path / "organ.stl"
    with open(stl, "wb") as f:  # binary STL: 80-byte header, count, 50 bytes a triangle
        f.write(b"\0" * 80 + np.uint32(len(tri)).tobytes())
        for t in tri:
            f.write(np.zeros(3, np.float32).tobytes() + t.tobytes() + b"\0\0")

    def pose(T):
        xyz = T[:3, 3].tolist()
        rpy = Rotation.from_matrix(T[:3, :3]).as_euler("xyz").tolist()
        return f"{{ xyz = {xyz}, rpy = {rpy} }}"

    (tmp_path / "scene.toml").write_text(f"""
[[arm]]
name = "v1"
model = "arm_v1"

[[tissue]]
name = "liver"
shape = "box"
size = [0.1, 0.08, 0.04]
stiffness = 500.0
pose = {pose(poses[0])}

[[tissue]]
name = "ball"
shape = "sphere"
radius = 0.02
stiffness = 500.0
pose = {pose(poses[1])}

[[tissue]]
name = "organ"
shape = "mesh"
mesh = "organ.stl"
scale = [2.0, 1.0, 3.0]
stiffness = 500.0
pose = {pose(poses[2])}
""")
    scene = load_scene(tmp_path / "scene.toml")
    with SceneViewer(scene, port=free_port()) as v:
        assert list(v.tissue_handles) == ["liver", "ball", "organ"]
        for name, T in zip(v.tissue_handles, poses, strict=True):
            h = v.tissue_handles[name]
            np.testing.assert_allclose(_pose(h.wxyz, h.position), T, atol=1e-6)
            assert tuple(h.color) == tuple(round(255 * c) for c in scene.tissues[0].rgba[:3])
        assert v.tissue_handles["liver"].dimensions == pytest.approx((0.1, 0.08, 0.04))
        assert v.tissue_handles["ball"].radius == pytest.approx(0.02)
        m = v.tissue_handles["organ"]
        np.testing.assert_allclose(m.vertices[m.faces], tri * [2.0, 1.0, 3.0], atol=1e-7)


# --------------------------------------------------------------------------- moving a fixture
@pytest.mark.parametrize("seed", [0, 1])
def test_moving_a_fixture_moves_the_task_of_every_arm_in_its_base_frame(seed):
    scene, fixtures = _family_scene(seed)
    untouched = {a.name: a.controller for a in scene.arms}
    with SceneViewer(scene, port=free_port()) as v:
        delta = np.array([0.03, -0.02, 0.05])
        new = np.array(fixtures[0]["center"]) + delta
        v.move_fixture("forbidden_sphere", new)
        for arm in scene.arms:
            (t,) = [t for t in arm.controller.tasks if t.name == "forbidden_sphere"]
            expect = np.linalg.inv(arm.base) @ np.r_[new, 1.0]
            np.testing.assert_allclose(t.center, expect[:3], atol=1e-12)
            assert t.radius == 0.02
            assert arm.controller is not untouched[arm.name]  # rebuilt with the moved task
            assert arm.controller.solver == untouched[arm.name].solver
            # the other tasks are the same objects (the avoidance keeps its view of the others)
            old = {u.name: u for u in untouched[arm.name].tasks}
            for u in arm.controller.tasks:
                if u.name != "forbidden_sphere":
                    assert u is old[u.name]
        np.testing.assert_allclose(v.fixture_handles["forbidden_sphere"][0].position, new,
                                   atol=1e-12)
        np.testing.assert_allclose(v.fixture_gizmos["forbidden_sphere"].position, new,
                                   atol=1e-12)
        assert scene.fixtures[0].spec["center"] == pytest.approx(new.tolist())

        # the half-space of two arms: its point moves, its normal (a direction) does not
        ecm_before = scene.arm("ecm").controller
        p_new = np.array(fixtures[1]["point"]) + [0.0, 0.1, -0.02]
        v.move_fixture("forbidden_halfspace", p_new)
        assert scene.arm("ecm").controller is ecm_before  # the ECM has no half-space
        for name in ("v1", "si"):
            arm = scene.arm(name)
            (t,) = [t for t in arm.controller.tasks if t.name == "forbidden_halfspace"]
            Tinv = np.linalg.inv(arm.base)
            np.testing.assert_allclose(t.point, (Tinv @ np.r_[p_new, 1.0])[:3], atol=1e-12)
            np.testing.assert_allclose(t.normal, Tinv[:3, :3] @ fixtures[1]["normal"],
                                       atol=1e-12)

        # a pose-centred box: its translation moves, its axes stay
        B = np.array(fixtures[2]["center"])
        c_new = B[:3, 3] + [-0.01, 0.02, 0.03]
        v.move_fixture("workspace_box", c_new)
        arm = scene.arm("ecm")
        (t,) = [t for t in arm.controller.tasks if t.name == "workspace_box"]
        B2 = B.copy()
        B2[:3, 3] = c_new
        np.testing.assert_allclose(t.center, np.linalg.inv(arm.base) @ B2, atol=1e-12)

        # the gizmo's own callback (what a browser's drag calls) does the same
        g = v.fixture_gizmos["forbidden_sphere"]
        g.position = tuple(new + [0.0, 0.0, 0.01])
        for cb in g._impl_aux.update_cb:  # viser's callbacks of this gizmo
            cb(types.SimpleNamespace(target=g, phase="update", client=None, client_id=None))
        (t,) = [t for t in scene.arm("si").controller.tasks if t.name == "forbidden_sphere"]
        expect = np.linalg.inv(scene.arm("si").base) @ np.r_[new + [0.0, 0.0, 0.01], 1.0]
        np.testing.assert_allclose(t.center, expect[:3], atol=1e-12)

        # NaN from a browser's gizmo: refused, said in the panel, the fixture kept
        g.position = (np.nan, 0.0, 0.0)
        for cb in g._impl_aux.update_cb:
            cb(types.SimpleNamespace(target=g, phase="update", client=None, client_id=None))
        assert "3 finite numbers" in v.status_text()
        np.testing.assert_allclose(t.center, expect[:3], atol=1e-12)
        np.testing.assert_allclose(g.position, new + [0.0, 0.0, 0.01], atol=1e-12)  # put back
        with pytest.raises(ViewerError, match="3 finite numbers"):
            v.move_fixture("forbidden_sphere", [np.nan, 0.0, 0.0])
        with pytest.raises(ViewerError, match="no fixture 'nope'.*forbidden_sphere"):
            v.move_fixture("nope", new)
        np.testing.assert_allclose(v.fixture_position("forbidden_sphere"),
                                   new + [0.0, 0.0, 0.01], atol=1e-12)


# --------------------------------------------------------------------------- playback
def _reach_scene(seed: int = 3) -> tuple[Scene, dict[str, np.ndarray], np.ndarray]:
    """Arm V1.0 at a rotated base reaches past a forbidden sphere (world frame) in its tip's
    way (docs/safety.md's reach); a PSM Classic, far away, holds its pose."""
    rng = np.random.default_rng(seed)
    robot = ROBOTS["arm_v1"]
    B = _rigid(rng, [0.0, 0.0, 0.0], 0.05)
    tip = robot.pose(robot.home, "tip")[:3, 3]
    center = B[:3, :3] @ (tip + [0.02, 0.004, -0.0025]) + B[:3, 3]
    psm = ROBOTS["dvrk_psm_classic"]
    Bp = _rigid(rng, [1.5, 1.5, 0.0], 0.05)
    scene = Scene.from_arms([("v1", robot, B), ("psm", psm, Bp)], fixtures=[
        {"type": "forbidden_sphere", "center": center.tolist(), "radius": 0.006,
         "arms": ["v1"]}])
    X = robot.pose(robot.home, "Link13")
    X[:3, 3] += [0.04, 0.01, -0.005]
    targets = {"v1": B @ X, "psm": Bp @ psm.pose(psm.home, psm.arm.eef_frame)}
    return scene, targets, center


@pytest.fixture(scope="module")
def reach():
    scene, targets, center = _reach_scene()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        result = simulate_scene(scene, targets, max_time=2.0)
    return scene, targets, center, result


def test_playback_sets_every_arm_to_the_logged_q_and_colours_the_active_fixture(reach):
    scene, _, _, result = reach
    act = result.active["v1"]["forbidden_sphere"]
    assert act.any() and not act.all(), "the reach should touch the sphere for a while"
    k_on, k_off = int(np.argmax(act)), 0
    with SceneViewer(scene, port=free_port(), result=result) as v:
        (h,) = v.fixture_handles["forbidden_sphere"]
        for k in (len(result.t) // 3, k_on, k_off, len(result.t) - 1):
            v.set_time(float(result.t[k]))
            assert v.time == pytest.approx(result.t[k])
            v.refresh()
            for arm in scene.arms:
                np.testing.assert_array_equal(v.q[arm.name], result.q[arm.name][k])
                X = arm.robot.fk(result.q[arm.name][k])
                f = arm.robot.arm.eef_frame
                m = v.link_meshes[arm.name][f]
                np.testing.assert_allclose(_pose(m.wxyz, m.position), X[f], atol=1e-6)
            want = ACTIVE_COLOR if act[k] else FIXTURE_COLOR
            assert tuple(np.asarray(h.color).tolist()) == want, k
        # play to the end
        v.set_time(0.0)
        v.playback.speed_number.value = 20.0
        v.play()
        assert v.playing
        assert wait_for(lambda: not v.playing, timeout=10.0)
        assert v.time == pytest.approx(result.t[-1])
        for arm in scene.arms:
            np.testing.assert_array_equal(v.q[arm.name], result.q[arm.name][-1])
        # NaN from the browser's time box keeps the sample; a NaN speed plays at 1x
        v.playback.time_slider.value = float("nan")
        assert v.time == pytest.approx(result.t[-1])
        v.set_time(float(result.t[-1]) - 0.2)
        v.playback.speed_number.value = float("nan")
        v.play()
        assert wait_for(lambda: not v.playing, timeout=10.0)
        assert v.time == pytest.approx(result.t[-1]) and np.isfinite(v.playback.clock)


def test_the_capsules_of_an_arm_whose_avoidance_acts_are_red():
    from rcmarm.scene import SceneResult
    from rcmarm.viz.scene_viewer import _CAPSULE_COLOR

    scene, _ = _family_scene(0)
    t = np.array([0.0, 0.001, 0.002])
    q = {a.name: np.tile(a.q0, (3, 1)) for a in scene.arms}
    on = np.array([False, True, False])
    result = SceneResult(t, q, {a.name: "max_time" for a in scene.arms},
                         {"si": {"arm_avoidance": on}, "v1": {"arm_avoidance": ~on}}, 2)
    with SceneViewer(scene, port=free_port(), result=result, capsules=True) as v:
        def colours(arm):
            return {tuple(np.asarray(h.color).tolist()) for h in v.capsule_meshes[arm].values()}

        for k in range(3):
            v.set_time(float(t[k]))
            assert colours("si") == {ACTIVE_COLOR if on[k] else _CAPSULE_COLOR}
            assert colours("v1") == {_CAPSULE_COLOR if on[k] else ACTIVE_COLOR}
            assert colours("ecm") == {_CAPSULE_COLOR}  # nothing logged for it


def test_a_moved_fixture_acts_in_the_next_run(reach):
    """The sphere moved out of the way (by move_fixture) is no longer met when the scene is
    simulated again with the arms' rebuilt controllers (the Simulate button), and the new run
    is played; its margins are shown."""
    _, _, _, first = reach
    scene, targets, center = _reach_scene()
    with SceneViewer(scene, port=free_port(), result=first, targets=targets) as v:
        assert v.max_time == pytest.approx(first.t[-1])
        k = int(np.argmax(first.active["v1"]["forbidden_sphere"]))
        v.set_time(float(first.t[k]))
        text = v.status_text()
        m = v.margins["v1: forbidden_sphere"][k]
        assert f"| v1: forbidden_sphere | {1e3 * m:.3f} |" in text and "| arms v1-psm |" in text
        v.move_fixture("forbidden_sphere", center + [0.0, 0.0, 0.2])
        assert "simulated with the fixtures where they were" in v.status_text()
        v.simulate_button.value = True  # a click: the run is simulated in a thread
        assert wait_for(lambda: v.result is not first and not v.simulate_button.disabled,
                        60.0)
        again = v.result
        assert v.time == 0.0 and v.message == ""
        assert not again.active["v1"]["forbidden_sphere"].any()
        assert again.status["v1"] == "converged"
        assert v.margins["v1: forbidden_sphere"].min() > 0.1  # 20 cm away, less the radii
        np.testing.assert_array_equal(v.playback.t, again.t)


def test_bad_runs_and_bad_input(reach, tmp_path):
    scene, _, _, result = reach
    other, _ = _family_scene(0)
    with pytest.raises(ViewerError, match="the run's arms"):
        SceneViewer(other, port=free_port(), result=result)
    short = type(result)(result.t, {k: q[:, :3] for k, q in result.q.items()}, result.status)
    with pytest.raises(ViewerError, match="shape"):
        SceneViewer(scene, port=free_port(), result=short)
    with pytest.raises(ViewerError, match="scene file not found"):
        SceneViewer(tmp_path / "nope.toml", port=free_port())
    bad = tmp_path / "bad.toml"
    bad.write_text("[[arm]]\nname = 'a'\nmodel = 'arm_v1'\nbase = { xyz = [0, 0] }\n")
    with pytest.raises(rcmarm.exceptions.SceneError, match="xyz and rpy"):
        SceneViewer(bad, port=free_port())
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ViewerError, match=f"port {port} is in use"):
            SceneViewer(scene, port=port)
    with SceneViewer(scene, port=free_port()) as v:  # no run: the arms at q0, no playback
        for arm in scene.arms:
            np.testing.assert_array_equal(v.q[arm.name], arm.q0)
        with pytest.raises(ViewerError, match="no run to play"):
            v.play()
        with pytest.raises(rcmarm.RcmarmError, match="shape"):
            v.set_q("v1", [0.0, 0.0])


# --------------------------------------------------------------------------- the CLI
EXAMPLE = Path(__file__).parents[2] / "examples" / "two_arms_scene.toml"


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="rcmarm")
    view_cli.register(parser.add_subparsers(dest="command"))
    return parser.parse_args(argv)


def test_view_scene_run_simulates_and_plays(monkeypatch, capsys):
    seen = {}

    def fake_serve(self):  # stands for "serve until Ctrl-C"
        seen["viewer"] = self
        seen["q"] = self.q
        raise KeyboardInterrupt

    monkeypatch.setattr(SceneViewer, "serve_forever", fake_serve)
    argv = ["view", "--scene", str(EXAMPLE), "--run", "--max-time", "0.05", "--port", "0",
            "--capsules"]
    assert view_cli.run_view(_parse(argv)) == 0
    out = capsys.readouterr()
    v = seen["viewer"]
    assert v.closed and f"at {v.url}" in out.out and "v1, psm" in out.out
    assert v.result is not None and v.result.t[-1] == pytest.approx(0.05)
    assert set(v.capsule_meshes["v1"]) == {"shaft", "tip"}
    scene = load_scene(EXAMPLE)
    for arm in scene.arms:
        np.testing.assert_array_equal(seen["q"][arm.name], arm.q0)  # the first sample


def test_a_saved_scene_run_is_read_back_and_replayed(reach, tmp_path, monkeypatch, capsys):
    """save_scene_run → load_scene_run gives the run back (t, q, status, active); `rcmarm view
    --scene FILE --log DIR` plays it; a folder that is no scene run exits 2 in one line."""
    from rcmarm import cli
    from rcmarm.scene import load_scene_run, save_scene_run

    scene, _, _, result = reach
    save_scene_run(scene, result, tmp_path / "run", plots=False)
    back = load_scene_run(tmp_path / "run")
    np.testing.assert_array_equal(back.t, result.t)
    assert back.status == result.status and back.steps == result.steps
    for arm in scene.arms:
        np.testing.assert_array_equal(back.q[arm.name], result.q[arm.name])
        for task, a in result.active[arm.name].items():
            np.testing.assert_array_equal(back.active[arm.name][task], a)

    # the CLI plays a saved run of the example scene
    ex = load_scene(EXAMPLE)
    save_scene_run(ex, simulate_scene(ex, max_time=0.05), tmp_path / "ex", plots=False)
    seen = {}

    def fake_serve(self):
        seen["viewer"] = self
        raise KeyboardInterrupt

    monkeypatch.setattr(SceneViewer, "serve_forever", fake_serve)
    argv = ["view", "--scene", str(EXAMPLE), "--log", str(tmp_path / "ex"), "--port", "0"]
    assert view_cli.run_view(_parse(argv)) == 0
    v = seen["viewer"]
    assert len(v.result.t) == 51 and v.result.active["v1"]["forbidden_halfspace"].shape == (51,)
    assert "playing run" in capsys.readouterr().out
    # a run of another scene, a folder that is no scene run
    other = Scene.from_arms([("x", ROBOTS["arm_v1"], np.eye(4))])
    save_scene_run(other, simulate_scene(other, max_time=0.01), tmp_path / "other", plots=False)
    for d, what in ((tmp_path / "other", "the run's arms (x)"),
                    (tmp_path, "summary.json missing")):
        assert cli.main(argv[:3] + ["--log", str(d), "--port", str(free_port())]) == 2
        err = capsys.readouterr().err
        assert what in err and len(err.strip().splitlines()) == 1, err
    (tmp_path / "ex" / "scene_run.npz").write_bytes(b"not a zip")
    with pytest.raises(rcmarm.exceptions.SceneError, match="scene_run.npz"):
        load_scene_run(tmp_path / "ex")


@pytest.mark.parametrize("argv, what", [
    (["view", "--scene", "nope.toml"], "scene file not found: nope.toml"),
    (["view", "arm_v1", "--scene", str(EXAMPLE)], "has no MODEL"),
    (["view", "--scene", str(EXAMPLE), "--mode", "full"], "has no --mode"),
    (["view", "--scene", str(EXAMPLE), "--log", "runs/a", "--run"], "give one"),
    (["view", "--scene", str(EXAMPLE), "--log", "nope_dir"], "scene run folder not found"),
    (["view", "--scene", str(EXAMPLE), "--run", "--max-time", "-1"], "--max-time must be"),
    (["view", "--run"], "--run needs --scene"),
])
def test_view_scene_bad_input_exits_2_with_one_line(argv, what, capsys):
    from rcmarm import cli

    assert cli.main(argv + ["--port", str(free_port())]) == 2
    err = capsys.readouterr().err
    assert what in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err


# --------------------------------------------------------------------------- the browser
def _project(cam, p) -> np.ndarray:
    """Pixel (u, v) of the world point p in the client's camera (viser: OpenCV convention,
    x right, y down, z forward; vertical field of view)."""
    w, x, y, z = cam.wxyz
    R = Rotation.from_quat([x, y, z, w]).as_matrix()
    pc = R.T @ (np.asarray(p, dtype=float) - cam.position)
    assert pc[2] > 0, "behind the camera"
    f = (cam.image_height / 2) / np.tan(cam.fov / 2)
    return np.array([cam.image_width / 2 + f * pc[0] / pc[2],
                     cam.image_height / 2 + f * pc[1] / pc[2]])


def _drag_gizmo_x(page, server, anchor, scale: float, pixels: float = 80.0):
    """Look at ``anchor`` (world) from the front-left, press the mouse on the gizmo's x arrow
    (at 0.7 of its length ``scale``) and drag it ``pixels`` along the arrow's image, in 20
    real mouse moves. Returns (camera, the grab point's final pixel)."""
    (client,) = server.get_clients().values()
    cam = client.camera
    assert wait_for(lambda: cam._state.update_timestamp != 0.0, 10.0)
    cam.up_direction = (0.0, 0.0, 1.0)
    cam.position = tuple(np.asarray(anchor) + [0.05, -0.3, 0.1])  # then look_at: it stays
    cam.look_at = tuple(anchor)
    time.sleep(1.5)  # the browser renders the new view
    box = page.locator("canvas").first.bounding_box()
    off = np.array([box["x"], box["y"]])
    a = _project(cam, anchor) + off
    grab = _project(cam, np.asarray(anchor) + [0.7 * scale, 0.0, 0.0]) + off
    d = grab - a
    d /= np.linalg.norm(d)
    assert np.linalg.norm(grab - a) > 15, "the arrow is seen end-on"
    page.mouse.move(*grab)
    page.mouse.down()
    for i in range(1, 21):
        page.mouse.move(*(grab + d * pixels * i / 20))
        time.sleep(0.03)
    page.mouse.up()
    return cam, grab + d * pixels - off


def _open(p, url):
    browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
    page = browser.new_page(viewport={"width": 1100, "height": 800})
    page.goto(url)
    page.wait_for_selector("canvas", timeout=60_000)
    # the "software WebGL" notice of a GPU-less browser is not part of the viewer
    page.add_style_tag(content=".mantine-Notification-root{display:none!important}")
    return browser, page


def _check_drag(moved_world: np.ndarray, cam, end_px, anchor_after, scale: float) -> None:
    # along +x only (a translation arrow), by about what the mouse moved: the grab point is
    # drawn where the mouse let go (a few pixels: the throttled updates, perspective)
    assert moved_world[0] > 0.01, moved_world
    np.testing.assert_allclose(moved_world[1:], 0.0, atol=1e-6)
    px = _project(cam, np.asarray(anchor_after) + [0.7 * scale, 0.0, 0.0])
    assert np.linalg.norm(px - end_px) < 12, (px, end_px)


def test_browser_drag_of_a_fixture_gizmo_moves_the_task():
    """The one-arm viewer in Chromium: a real mouse drag of the sphere's gizmo x arrow moves
    the controller's sphere along +x, by about the distance the mouse moved."""
    from rcmarm.control import TaskPriority
    from rcmarm.control.stack import below_rcm, build_stack
    from rcmarm.control.tasks import ForbiddenSphere
    from rcmarm.viz.viewer import Viewer

    sync_playwright = _browser()
    robot = ROBOTS["arm_v1"]
    c0 = robot.pose(robot.home, "tip")[:3, 3] + [0.25, 0.0, 0.05]  # clear of the target gizmo
    ctrl = TaskPriority(below_rcm(build_stack().tasks, [ForbiddenSphere(c0, radius=0.01)]))
    with Viewer(robot, port=free_port(), controller=ctrl) as v, sync_playwright() as p:
        browser, page = _open(p, v.url)
        try:
            assert wait_for(lambda: len(v.server.get_clients()) == 1, 10.0)
            v.show_meshes(False)
            cam, end = _drag_gizmo_x(page, v.server, c0, 0.04)
            assert wait_for(lambda: not np.allclose(
                [t for t in v._ctrl.tasks if t.name == "forbidden_sphere"][0].center, c0), 5.0)
            time.sleep(0.3)  # the last throttled update
            (t,) = [t for t in v._ctrl.tasks if t.name == "forbidden_sphere"]
            _check_drag(t.center - c0, cam, end, t.center, 0.04)
            assert t.radius == 0.01
            np.testing.assert_allclose(v.fixture_handles["forbidden_sphere"][0].position,
                                       t.center)
        finally:
            browser.close()


def test_browser_drag_in_the_scene_viewer_moves_every_arms_task():
    """The scene viewer in Chromium: dragging the sphere's gizmo (world x) moves the sphere
    task of both arms, each in its own (rotated) base frame."""
    sync_playwright = _browser()
    rng = np.random.default_rng(11)
    bases = {"v1": _rigid(rng, [0.0, 0.0, 0.0], 0.05), "si": _rigid(rng, [0.7, 0.3, -0.8], 0.05)}
    c0 = np.array([0.9, 0.0, -0.7])
    scene = Scene.from_arms([("v1", ROBOTS["arm_v1"], bases["v1"]),
                             ("si", ROBOTS["dvrk_psm_si"], bases["si"])],
                            fixtures=[{"type": "forbidden_sphere", "center": c0.tolist(),
                                       "radius": 0.01}])
    with SceneViewer(scene, port=free_port()) as v, sync_playwright() as p:
        browser, page = _open(p, v.url)
        try:
            assert wait_for(lambda: len(v.server.get_clients()) == 1, 10.0)
            v.meshes_checkbox.value = False
            cam, end = _drag_gizmo_x(page, v.server, c0, 0.06)
            assert wait_for(lambda: not np.allclose(v.fixture_position("forbidden_sphere"),
                                                    c0), 5.0)
            time.sleep(0.3)
            now = v.fixture_position("forbidden_sphere")
            _check_drag(now - c0, cam, end, now, 0.06)
            for name, B in bases.items():
                (t,) = [t for t in scene.arm(name).controller.tasks
                        if t.name == "forbidden_sphere"]
                np.testing.assert_allclose(t.center, (np.linalg.inv(B) @ np.r_[now, 1.0])[:3],
                                           atol=1e-9)
        finally:
            browser.close()


# --------------------------------------------------------------------------- the doc
def test_the_docs_python_example_runs(monkeypatch, capsys):
    """docs/viewer.md's scene example runs as written (a shorter run, no serve_forever)."""
    import re

    doc = (Path(__file__).parents[2] / "docs" / "viewer.md").read_text(encoding="utf-8")
    section = doc[doc.index("## Scenes"):]
    code = re.findall(r"```python\n(.*?)```", section, re.S)[0]
    assert "max_time=1.5" in code and "v.serve_forever()" in code
    code = code.replace("max_time=1.5", "max_time=0.2").replace("v.serve_forever()", "pass")
    code = code.replace("port=0", f"port={free_port()}")
    monkeypatch.chdir(Path(__file__).parents[2])
    ns: dict = {}
    exec(compile(code, "docs/viewer.md", "exec"), ns)  # noqa: S102 - the doc's own code
    assert "['forbidden_halfspace']" in capsys.readouterr().out
    v, scene = ns["v"], ns["scene"]
    assert v.closed and v.result is ns["run"]
    (t,) = [t for t in scene.arm("psm").controller.tasks if t.name == "forbidden_halfspace"]
    np.testing.assert_allclose(t.point, np.array([0.7, 0.05, -1.04]) - scene.arm("psm").base[:3, 3],
                               atol=1e-12)  # the PSM's base is not rotated: a shift
