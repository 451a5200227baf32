"""Issue #26, points 3–5: fixtures protect the whole instrument by default; a scene that starts
in collision is refused naming the pair (or runs with the explicit flag); every length,
coordinate and time limit is bounded with a clear error; mesh fixtures in a scene file."""

from __future__ import annotations

import numpy as np
import pytest
from tests.helpers import voxel_mesh

import rcmarm
from rcmarm.cli import main
from rcmarm.control.params import ResolvedRatesParams
from rcmarm.control.stack import make_task
from rcmarm.control.tasks import ForbiddenCapsule, ForbiddenSphere, TaskContext
from rcmarm.exceptions import ControlError, SceneError, StartInCollisionError
from rcmarm.geometry import arm_capsules
from rcmarm.scene import Scene, load_scene, simulate_scene

ARM = "\n[[arm]]\nname = \"{n}\"\nmodel = \"arm_v1\"\nbase = {{ xyz = [0, {y}, 0] }}\n"


def _two_arms(y: float) -> Scene:
    robot = rcmarm.load_robot()
    T = np.eye(4)
    T[1, 3] = y
    return Scene.from_arms([("a", robot, np.eye(4)), ("b", robot, T)])


# ---------------------------------------------------------------- 3. safe defaults
def test_a_fixture_protects_tip_and_shaft_by_default():
    robot = rcmarm.load_robot()
    q = robot.home
    tip = robot.pose(q, robot.arm.tip_frame)[:3, 3]
    shaft = {c.name: c for c in arm_capsules(robot)}["shaft"]
    a, b = shaft.segment(robot.fk(q))
    mid = 0.5 * (a + b)  # a sphere on the shaft, far from the tip
    task = ForbiddenSphere(mid + [0.0, 0.02, 0.0], 0.01)
    names = [c.name for c in task.prepare(robot, q)]
    assert sorted(names) == ["shaft", "tip"]
    ctx = TaskContext(robot, q, robot.fk(q), ResolvedRatesParams(),
                      states={task.name: task.prepare(robot, q)})
    d = task.error(ctx) + task.d_safe
    # the shaft row is the sphere's distance from the shaft (the tip is farther)
    seg = b - a
    s = np.clip((task.center - a) @ seg / (seg @ seg), 0, 1)
    ref = np.linalg.norm(a + s * seg - task.center) - 0.01 - shaft.radius
    assert d[names.index("shaft")] == pytest.approx(ref, abs=1e-12)
    assert np.linalg.norm(tip - task.center) > d.min()
    # told otherwise, the tip alone
    assert [c.name for c in ForbiddenSphere(mid, 0.01, body="tip").prepare(robot, q)] == ["tip"]


# ---------------------------------------------------------------- 4. start in collision
def test_a_scene_that_starts_in_collision_is_refused_naming_the_pair():
    scene = _two_arms(0.005)  # two arms 5 mm apart: their instruments inside each other
    with pytest.raises(StartInCollisionError, match=r"arms a-b: a\.shaft and b\.shaft overlap"):
        simulate_scene(scene, max_time=0.01)
    res = simulate_scene(scene, max_time=0.01, allow_start_in_collision=True)
    assert res.steps >= 1
    assert simulate_scene(_two_arms(0.3), max_time=0.01).steps >= 1  # clear: runs


def test_a_body_inside_a_region_at_the_start_is_refused():
    robot = rcmarm.load_robot()
    tip = robot.pose(robot.home, robot.arm.tip_frame)[:3, 3]
    scene = Scene.from_arms([("a", robot, np.eye(4))], fixtures=[
        {"type": "forbidden_sphere", "center": tip.tolist(), "radius": 0.01}])
    with pytest.raises(StartInCollisionError, match=r"arm a: forbidden_sphere .* inside"):
        simulate_scene(scene, max_time=0.01)


def test_the_cli_refuses_in_one_line_and_runs_with_the_flag(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text(ARM.format(n="a", y=0.0) + ARM.format(n="b", y=0.005))
    assert main(["simulate", "--scene", str(f), "--max-time", "0.01", "--out",
                 str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "starts in collision" in err[0] and "a.shaft" in err[0]
    rc = main(["simulate", "--scene", str(f), "--max-time", "0.01", "--out",
               str(tmp_path / "o2"), "--allow-start-in-collision", "--exit-zero"])
    assert rc == 0


def test_the_benchmark_scene_starts_clear():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parents[2] / "benchmarks"))
    try:
        import bench_safety
    finally:
        sys.path.pop(0)
    # its scene, rebuilt as bench_safety.scene_costs builds it (the arms turned about c)
    import tempfile

    from rcmarm.scene.run import start_collisions

    with tempfile.TemporaryDirectory() as tmp:
        robot = bench_safety._psm_with_fitted_capsules(tmp)
        scene, targets = bench_safety.two_psm_scene(robot, "reference")
        assert len(scene.arms) == 2 and set(targets) == {"a", "b"}
        assert start_collisions(scene) == []


# ---------------------------------------------------------------- 5. bounded values
@pytest.mark.parametrize("make, what", [
    (lambda: ForbiddenSphere([0, 0, 0], 1e308), "radius"),
    (lambda: ForbiddenSphere([0, 0, 0], 0.01, d_safe=1e308), "d_safe"),
    (lambda: ForbiddenSphere([0, 0, 0], 0.01, influence=1e308), "influence"),
    (lambda: ForbiddenSphere([1e308, 0, 0], 0.01), "center"),
    (lambda: ForbiddenCapsule([0, 0, 1e308], [0, 0, 0], 0.01), "a"),
    (lambda: make_task("forbidden_halfspace", point=[0, 0, 1e308], normal=[0, 0, 1]), "point"),
    (lambda: make_task("workspace_box", center=[0, 0, 0], half_extents=[1e308, 1, 1]),
     "half_extents"),
    (lambda: make_task("arm_avoidance", d_safe=1e308), "d_safe"),
])
def test_lengths_and_coordinates_are_bounded(make, what):
    with pytest.raises(ControlError, match=f"{what}.*within"):
        make()


@pytest.mark.parametrize("kw, what", [({"d_safe": 1e308}, "d_safe"),
                                      ({"influence": 1e9}, "influence"),
                                      ({"share": 0}, "share"), ({"share": 0.0}, "share")])
def test_scene_avoidance_values_are_bounded(kw, what):
    robot = rcmarm.load_robot()
    with pytest.raises(SceneError, match=what):
        Scene.from_arms([("a", robot, np.eye(4)), ("b", robot, np.eye(4))], **kw)


@pytest.mark.parametrize("value", ["1e308", "1e9", "nan", "0", "-1"])
def test_scene_max_time_is_bounded(value, tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text(ARM.format(n="a", y=0.0) + ARM.format(n="b", y=0.3))
    assert main(["simulate", "--scene", str(f), "--max-time", value, "--out",
                 str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "max_time" in err[0] and "Traceback" not in err[0], err


def test_a_base_position_out_of_bounds_is_refused(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(ARM.format(n="a", y="1e308"))
    with pytest.raises(SceneError, match="within"):
        load_scene(f)


# ---------------------------------------------------------------- mesh fixtures in a scene
def test_a_mesh_fixture_from_an_stl_file(tmp_path):
    """``mesh = "file.stl"`` (relative to the scene file, world frame): the arm gets a
    forbidden_mesh in its base frame, and a body inside it at the start is refused."""
    robot = rcmarm.load_robot()
    tip = robot.pose(robot.home, robot.arm.tip_frame)[:3, 3]
    m = np.zeros((3, 3, 1), bool)
    m[0, :, 0] = m[:, 0, 0] = True
    V, T = voxel_mesh(m, 0.01, origin=tip + [0.02, -0.015, -0.005])
    tris = V[T].astype(np.float32)
    data = bytearray(80) + np.uint32(len(tris)).tobytes()
    for t in tris:
        data += np.zeros(3, np.float32).tobytes() + t.tobytes() + b"\0\0"
    (tmp_path / "organ.stl").write_bytes(bytes(data))
    f = tmp_path / "s.toml"
    base_y = 0.1
    f.write_text(ARM.format(n="a", y=base_y) + "\n[[fixture]]\ntype = \"forbidden_mesh\"\n"
                 "mesh = \"organ.stl\"\n")
    scene = load_scene(f)
    task = next(t for t in scene.arms[0].controller.tasks if t.type_name == "forbidden_mesh")
    # the mesh in the arm's base frame: the file's world coordinates minus the base offset
    np.testing.assert_allclose(task.vertices.min(axis=0),
                               tris.reshape(-1, 3).min(axis=0) - [0, base_y, 0], atol=1e-6)
    assert simulate_scene(scene, max_time=0.01).steps >= 1  # starts clear
    g = tmp_path / "in.toml"  # the same arm moved into it
    g.write_text(ARM.format(n="a", y=0.0).replace("[0, 0.0, 0]", str(
        [0.025, 0.0, 0.0])) + "\n[[fixture]]\ntype = \"forbidden_mesh\"\n"
                 "mesh = \"organ.stl\"\n")
    with pytest.raises(StartInCollisionError, match="forbidden_mesh"):
        simulate_scene(load_scene(g), max_time=0.01)
    bad = tmp_path / "bad.toml"
    bad.write_text(ARM.format(n="a", y=0.0) + "\n[[fixture]]\ntype = \"forbidden_mesh\"\n"
                   "mesh = \"nope.stl\"\n")
    with pytest.raises(SceneError):
        load_scene(bad)


def test_a_capsule_coordinate_out_of_bounds_is_refused(tmp_path):
    """An arm's [collision] capsule at 1e308 m: an error naming it, not a NaN margin that
    hides the other pairs in a scene's summary."""
    src = rcmarm.model.bundled_model_path()
    text = src.read_text().replace('urdf = "', f'urdf = "{src.parent}/')
    p = tmp_path / "arm.toml"
    p.write_text(text + '\n[collision]\nLink9 = { a = [0, 0, 1e308], b = [0, 0, 0], '
                 'radius = 0.01 }\n')
    robot = rcmarm.load_robot(p)
    with pytest.raises(rcmarm.ConfigurationError, match="Link9.*within"):
        arm_capsules(robot)
