"""Scenes (issue #12): two arms driven toward crossing targets never come closer than d_safe
(recomputed from the logged q with coal, an independent GJK); the scene TOML; bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import rcmarm
from rcmarm.exceptions import SceneError
from rcmarm.scene import Scene, arm_distances, fixture_distances, load_scene, simulate_scene

coal = pytest.importorskip("coal")
from tests.geometry.test_distance import _coal_capsule, _coal_distance  # noqa: E402


def _coal_min_distance(scene, result, stride=1):
    """The smallest distance between the two arms' capsules at every ``stride``-th sample,
    by coal."""
    a, b = scene.arms
    out = []
    for qa, qb in zip(result.q[a.name][::stride], result.q[b.name][::stride], strict=True):
        A1, B1, R1 = a.world_segments(qa)
        A2, B2, R2 = b.world_segments(qb)
        best = np.inf
        for i in range(len(R1)):
            o1, T1 = _coal_capsule(A1[i], B1[i], R1[i])
            for j in range(len(R2)):
                o2, T2 = _coal_capsule(A2[j], B2[j], R2[j])
                best = min(best, _coal_distance(o1, T1, o2, T2))
        out.append(best)
    return np.array(out)


def _crossing_scene(second: str, gap: float, d_safe: float = 0.01):
    """Arm V1.0 at the world origin and ``second`` placed so that its tip is ``gap`` m beside
    Arm V1.0's tip (+y, with a small tilt about z); the targets swap the two tips' places."""
    a = rcmarm.load_robot()
    b = rcmarm.load_robot(second)
    tipA = a.pose(a.home, a.arm.tip_frame)[:3, 3]
    tipB = b.pose(b.home, b.arm.tip_frame)[:3, 3]
    c, s = np.cos(0.3), np.sin(0.3)
    TB = np.eye(4)
    TB[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    TB[:3, 3] = tipA + [0.0, gap, 0.0] - TB[:3, :3] @ tipB
    scene = Scene.from_arms([("A", a, np.eye(4)), ("B", b, TB)], d_safe=d_safe)
    XA = a.pose(a.home, a.arm.eef_frame)
    XB = TB @ b.pose(b.home, b.arm.eef_frame)
    tA, tB = XA.copy(), XB.copy()
    tA[:3, 3] += [0.0, gap, -0.005]
    tB[:3, 3] += [0.0, -gap, 0.005]
    return scene, {"A": tA, "B": tB}


@pytest.mark.parametrize("second, gap", [("dvrk_psm_classic", 0.05), ("arm_v1", 0.06),
                                         ("dvrk_psm_si", 0.05)])
def test_crossing_targets_keep_d_safe(second, gap):
    scene, targets = _crossing_scene(second, gap)
    res = simulate_scene(scene, targets, max_time=1.5)
    d = _coal_min_distance(scene, res, stride=5)
    assert d[0] > 0.02  # they start apart
    assert d.min() >= 0.01 - 1e-6, d.min()  # never closer than d_safe (to second order)
    ours = arm_distances(scene, res)[("A", "B")][::5]
    # our distance is coal's; on parallel shafts (two Arm V1.0 at home) coal's GJK stops up to
    # 1e-7 m above the minimum, which ours (realized by two points) never exceeds
    assert np.all(ours <= d + 1e-9) and np.all(d - ours <= 2e-7)
    assert ours.min() >= 0.01 - 1e-6
    # the constraint was active (the targets cross: without it they would collide)
    assert res.active["A"]["arm_avoidance"].any() and res.active["B"]["arm_avoidance"].any()


def test_without_avoidance_the_same_targets_collide():
    """The check bites: the same scene without the arm-arm task goes through d_safe."""
    scene, targets = _crossing_scene("dvrk_psm_classic", 0.05)
    a, b = scene.arms
    bare = Scene.from_arms([("A", a.robot, a.base), ("B", b.robot, b.base)], avoidance=False)
    res = simulate_scene(bare, targets, max_time=1.5)
    assert _coal_min_distance(bare, res, stride=5).min() < 0.01 - 1e-3


def test_scene_toml_round_trip(tmp_path):
    p = tmp_path / "scene.toml"
    p.write_text("""
[avoidance]
d_safe = 0.012

[[arm]]
name = "left"
model = "arm_v1"
base = { xyz = [0.0, 0.0, 0.0], rpy = [0.0, 0.0, 0.0] }

[[arm]]
name = "right"
model = "dvrk_psm_classic"
base = { xyz = [0.71, 0.06, -0.91], rpy = [0.0, 0.0, 0.3] }

[[fixture]]
type = "forbidden_sphere"
center = [0.75, 0.0, -1.0]
radius = 0.005
arms = ["left"]

[[fixture]]
type = "workspace_box"
center = [0.7, 0.0, -1.0]
half_extents = [0.1, 0.1, 0.1]
""")
    scene = load_scene(p)
    left, right = scene.arms
    assert [t.type_name for t in left.controller.tasks] == [
        "rcm", "arm_avoidance", "forbidden_sphere", "workspace_box", "pose", "limit_avoidance",
        "joint_limits"]
    assert "forbidden_sphere" not in [t.type_name for t in right.controller.tasks]
    assert scene.avoidance["d_safe"] == 0.012
    # the world-frame fixture is moved into the right arm's base frame
    box = [t for t in right.controller.tasks if t.type_name == "workspace_box"][0]
    world = right.base @ box.center
    np.testing.assert_allclose(world[:3, 3], [0.7, 0.0, -1.0], atol=1e-12)
    # distances from the logged q: the box holds the start (inside: positive)
    res = simulate_scene(scene, max_time=0.01)
    fd = fixture_distances(right.robot, res.q["right"], right.controller.tasks)
    assert set(fd) == {"workspace_box"} and fd["workspace_box"][0] > 0


TWO = ("[[arm]]\nname = 'a'\nmodel = 'arm_v1'\n[[arm]]\nname = 'b'\nmodel = 'dvrk_psm_classic'\n"
       "base = { xyz = [0.7, 0.06, -0.9], rpy = [0.0, 0.0, 0.0] }\n")


@pytest.mark.parametrize("text, what", [
    ("", "at least one"),
    ("[[arm]]\nmodel = 'no_such_arm'\n", "no bundled model"),
    ("[[arm]]\nmodel = 'arm_v1'\nbase = { xyz = [0, 0] }\n", "3 finite"),
    ("[[arm]]\nmodel = 'arm_v1'\ncolour = 1\n", "unknown keys"),
    ("[[arm]]\nname = 'a'\n[[arm]]\nname = 'a'\n", "unique"),
    ("[[arm]]\n[[fixture]]\ntype = 'forbidden_sphere'\ncenter = [0, 0, 0]\nradius = -1\n",
     "radius"),
    ("[[arm]]\n[[fixture]]\ntype = 'no_such_task'\n", "unknown task type"),
    ("[[arm]]\n[[fixture]]\ntype = 'forbidden_sphere'\ncenter = [0, 0, 0]\nradius = 1\n"
     "arms = ['x']\n", "no arm 'x'"),
    ("[avoidance]\nd_safe = 'far'\n[[arm]]\n", "finite number"),
    ("[[arm]]\nmodel = 'arm_v1'\nq0 = [0, 0]\n", "q0"),
    ("not toml = = 1", "malformed"),
    # issue 20.8: values that were accepted (or a traceback)
    (TWO + "[avoidance]\nlevel = -100\n", r"level must be a whole number >= 1"),
    (TWO + "[avoidance]\nlevel = 0\n", r"above the RCM task"),
    (TWO + "[avoidance]\nlevel = 1.5\n", r"level must be a whole number"),
    (TWO + "[avoidance]\nlevel = true\n", r"level must be a whole number"),
    (TWO + "[avoidance]\nlevel = 'x'\n", r"level must be a whole number"),
    (TWO + "[avoidance]\nlevel = 99\n", r"level 99 is beyond the stack"),
    (TWO + "[avoidance]\nd_safe = -1\n", r"d_safe must be >= 0"),
    (TWO + "[avoidance]\nshare = 0\n", r"share must be a number in \(0, 1\]"),
    (TWO + "[avoidance]\nshare = 1.5\n", r"share must be a number in \(0, 1\]"),
    (TWO + "[avoidance]\nenabled = 'yes'\n", r"enabled must be true or false"),
    ("[[arm]]\n[[fixture]]\ntype = 'forbidden_sphere'\ncenter = [0, 0, 0]\nradius = true\n",
     "radius must be a number, got True"),
    ("[[arm]]\nmodel = 'arm_v1'\nq0 = [5, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]\n",
     "q0 is outside the joint limits at Joint1"),
])
def test_bad_scene_files_name_the_problem(tmp_path, text, what):
    p = tmp_path / "scene.toml"
    p.write_text(text)
    with pytest.raises(SceneError, match=what):
        load_scene(p)


def test_a_model_file_relative_to_the_scene(tmp_path):
    import shutil

    src = Path(rcmarm.__file__).parent / "models" / "dvrk_psm_classic"
    shutil.copytree(src, tmp_path / "arms")
    p = tmp_path / "scene.toml"
    p.write_text('[[arm]]\nname = "psm"\nmodel = "arms/dvrk_psm_classic.toml"\n'
                 'q0 = [0.1, 0.0, 0.12, 0.0, 0.0, 0.0, 0.0]\n')
    scene = load_scene(p)
    assert scene.arms[0].robot.n == 7 and scene.avoidance is None  # one arm: no avoidance
    np.testing.assert_allclose(scene.arms[0].q0[:3], [0.1, 0.0, 0.12])
