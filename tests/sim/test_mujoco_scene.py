"""Several arms in one MuJoCo model (issue #26, point 7): the model's kinematics of every arm
is rcmarm's (MuJoCo's xpos/xmat against robot.fk at the arm's base), its collision geoms are
the scene's capsules, a two-arm scene reaches its targets on it as on the kinematic plant,
contacts are reported exactly when two arms' capsules overlap (recomputed from the capsules),
and a tissue pushes back with its stiffness times the penetration (closed form)."""

from __future__ import annotations

import json
import warnings

import mujoco
import numpy as np
import pytest
from tests.scene.test_scene import _crossing_scene  # Arm V1.0 and a PSM swapping tips

import rcmarm
from helpers import fd_point_jacobian, random_q
from rcmarm.cli import main
from rcmarm.exceptions import ConfigurationError, RcmarmError, SceneError
from rcmarm.export import to_mjcf
from rcmarm.export.mjcf_scene import Tissue, scene_mjcf
from rcmarm.geometry import arm_capsules
from rcmarm.geometry.distance import closest_segment_segment
from rcmarm.kinematics.se3 import transform_from_xyz_rpy
from rcmarm.scene import Scene, load_scene, load_scene_run, save_scene_run, simulate_scene
from rcmarm.sim.mujoco_scene import ARM_ARM, ARM_TISSUE, MujocoScene


def _load(name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)  # the dVRK meshes are absent
        return rcmarm.load_robot(name)


def _qpos(m, d, arm, robot, q):
    for j, v in zip(robot.joint_names, robot.q_urdf(q), strict=True):
        d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{arm}/{j}")]] = v


def _capsule_distance(A1, B1, r1, A2, B2, r2) -> float:
    c1, c2, _, _ = closest_segment_segment(A1[None], B1[None], A2[None], B2[None])
    return float(np.linalg.norm(c1[0] - c2[0])) - r1 - r2


@pytest.mark.parametrize("seed", [0, 1])
def test_multi_arm_model_fk_is_rcmarms(seed):
    """Three arms at random bases in one model: every body, site and capsule geom of every arm
    is where base @ robot.fk(q) puts it, to 1e-12."""
    rng = np.random.default_rng(seed)
    names = ("arm_v1", "dvrk_psm_classic", "dvrk_psm_si")
    robots = [_load(n) for n in names]
    bases = [transform_from_xyz_rpy(rng.uniform(-0.5, 0.5, 3), rng.uniform(-np.pi, np.pi, 3))
             for _ in robots]
    exports = [(f"a{i}", to_mjcf(r, collision=True, meshes=False), b)
               for i, (r, b) in enumerate(zip(robots, bases, strict=True))]
    m = scene_mjcf(exports).compile()
    d = mujoco.MjData(m)
    Q = [random_q(r, rng) for r in robots]
    for i, (r, q) in enumerate(zip(robots, Q, strict=True)):
        _qpos(m, d, f"a{i}", r, q)
    mujoco.mj_kinematics(m, d)
    checked = 0
    for i, (r, q, T) in enumerate(zip(robots, Q, bases, strict=True)):
        X = np.einsum("ij,fjk->fik", T, r.fk(q))
        for f, fname in enumerate(r.frame_names):
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"a{i}/{fname}")
            if b < 0:
                continue  # an added frame (a site, or nothing)
            np.testing.assert_allclose(d.xpos[b], X[f, :3, 3], rtol=0, atol=1e-12)
            np.testing.assert_allclose(d.xmat[b].reshape(3, 3), X[f, :3, :3], rtol=0, atol=1e-12)
            checked += 1
        arm = r.arm
        for site, f in (("rcm", arm.rcm_frame), ("eef", arm.eef_frame), ("tip", arm.tip_frame)):
            s = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"a{i}/{site}")
            np.testing.assert_allclose(d.site_xpos[s], X[f, :3, 3], rtol=0, atol=1e-12)
        for c in arm_capsules(r):
            g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"a{i}/capsule_{c.name}")
            A = T[:3, :3] @ c.segment(r.fk(q))[0] + T[:3, 3]
            B = T[:3, :3] @ c.segment(r.fk(q))[1] + T[:3, 3]
            half = m.geom_size[g, 1]
            axis = d.geom_xmat[g].reshape(3, 3)[:, 2]
            ends = sorted([d.geom_xpos[g] - half * axis, d.geom_xpos[g] + half * axis],
                          key=lambda p: float(np.linalg.norm(p - A)))
            np.testing.assert_allclose(ends, [A, B], rtol=0, atol=1e-12)
            assert m.geom_size[g, 0] == c.radius
    assert checked >= 20


def test_collision_geometry_is_optional_and_keeps_an_arm_off_itself():
    robot = rcmarm.load_robot()
    bare = to_mjcf(robot).compile()
    assert not any(bare.geom_contype[g] or bare.geom_conaffinity[g] for g in range(bare.ngeom))
    m = to_mjcf(robot, collision=True).compile()
    caps = [m.geom(g).name for g in range(m.ngeom) if m.geom_contype[g]]
    assert caps == ["capsule_shaft", "capsule_tip"]
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert d.ncon == 0  # the shaft and the tip overlap at the wrist: not a contact
    two = scene_mjcf([("A", to_mjcf(robot, collision=True), np.eye(4)),
                      ("B", to_mjcf(robot, collision=True), np.eye(4))]).compile()
    d2 = mujoco.MjData(two)
    mujoco.mj_forward(two, d2)
    bodies = {(two.body(two.geom_bodyid[c.geom1]).name.split("/")[0],
               two.body(two.geom_bodyid[c.geom2]).name.split("/")[0]) for c in d2.contact}
    assert bodies and all(a != b for a, b in bodies)  # the coincident arms touch each other only


def _side_by_side(overlap: float):
    """Arm V1.0 twice, B's base turned 0.4 rad about x about A's shaft at the wrist height and
    moved along y so that the two shafts' capsules overlap by ``overlap`` m (negative: apart),
    by bisection on the recomputed capsule distance."""
    a = rcmarm.load_robot()
    caps = arm_capsules(a)
    X = a.fk(a.home)
    A0, B0 = caps[0].segment(X)
    pivot = 0.5 * (A0 + B0)
    c, s = np.cos(0.4), np.sin(0.4)
    R = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])

    def base(y):
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = pivot - R @ pivot + [0.0, y, 0.0]
        return T

    def dist(y):
        T = base(y)
        A1, B1 = (T[:3, :3] @ p + T[:3, 3] for p in caps[0].segment(X))
        return _capsule_distance(A0, B0, caps[0].radius, A1, B1, caps[0].radius)

    lo, hi = 0.0, 0.1  # dist(lo) < 0 < dist(hi)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if dist(mid) < -overlap else (lo, mid)
    y = 0.5 * (lo + hi)
    assert abs(dist(y) + overlap) < 1e-12
    return a, base(y)


@pytest.mark.parametrize("overlap", [0.001, 0.0005, -0.0005])
def test_contacts_are_reported_when_capsules_overlap(overlap):
    """Two arms' shafts crossing: a contact between the two shaft bodies exactly when the
    recomputed capsule distance is negative, its depth that overlap (MuJoCo's capsule-capsule
    distance is exact); none when apart."""
    a, TB = _side_by_side(overlap)
    sc = MujocoScene([("A", a, np.eye(4), None), ("B", a, TB, None)], gravity_compensation=True)
    sc.start()
    cs = sc.contacts()
    shaft = a.frame_names[arm_capsules(a)[0].frame]
    if overlap < 0:
        assert cs == []
        return
    assert len(cs) == 1, cs
    c = cs[0]
    assert c.kind == ARM_ARM and {c.body1, c.body2} == {f"A/{shaft}", f"B/{shaft}"}
    assert abs(c.depth - overlap) < 1e-9
    assert c.force > 0
    # the two arms are pushed apart: the contact's force grows their distance
    for _ in range(20):
        sc.advance(0.001)
    X = a.fk(sc.arm("A").read().q)
    XB = a.fk(sc.arm("B").read().q)
    A1, B1 = arm_capsules(a)[0].segment(X)
    A2, B2 = (TB[:3, :3] @ p + TB[:3, 3] for p in arm_capsules(a)[0].segment(XB))
    assert _capsule_distance(A1, B1, 0.004, A2, B2, 0.004) > -overlap


def _min_distances(scene, res):
    """Per logged sample, the smallest distance between the two arms' capsules [m]."""
    a, b = scene.arms
    out = []
    for qa, qb in zip(res.q["A"], res.q["B"], strict=True):
        A1, B1, R1 = a.world_segments(qa)
        A2, B2, R2 = b.world_segments(qb)
        out.append(min(_capsule_distance(A1[i], B1[i], R1[i], A2[j], B2[j], R2[j])
                       for i in range(len(R1)) for j in range(len(R2))))
    return np.array(out)


def test_scene_without_avoidance_collides_and_reports_the_contacts():
    """tests/scene/test_scene.py's crossing scene (Arm V1.0 and a PSM Classic whose tips start
    5 cm apart, driven to swap places) without the arm-arm task: on MuJoCo they run into each other: every step that ends
    with the capsules overlapping (recomputed from the logged q) has an arm-arm contact, and
    no step with them apart has one; the solver keeps the overlap small."""
    scene, targets = _crossing_scene("dvrk_psm_classic", 0.05)
    a, b = scene.arms
    scene = Scene.from_arms([("A", a.robot, a.base), ("B", b.robot, b.base)], avoidance=False)
    res = simulate_scene(scene, targets, max_time=1.0, plant="mujoco",
                         plant_options={"gravity_compensation": True})
    assert res.plant == "mujoco"
    dmin = _min_distances(scene, res)
    c = res.contacts
    steps = set(c["step"][c["kind"] == ARM_ARM].tolist())
    # the contacts of step k are those of the state logged at sample k; the recomputation
    # from the actuated q assumes the coupling exact, which MuJoCo's equality constraints
    # (the PSM's parallelogram) hold to some 50 µm under the 150 N the servos push with
    tol = 1e-4
    overlapping = set(np.flatnonzero(dmin < -tol).tolist())
    apart = set(np.flatnonzero(dmin > tol).tolist())
    assert len(overlapping) > 50  # they did collide
    assert overlapping <= steps and not (apart & steps)
    assert dmin.min() > -1e-3  # MuJoCo's contacts hold them (0.3 mm deep under 150 N)
    assert float(c["force"].max()) > 0
    # each contact's depth is its capsules' overlap (the deepest pair of each step)
    for k in sorted(steps)[::10]:
        assert abs(c["depth"][c["step"] == k].max() + dmin[k]) < tol


@pytest.fixture(scope="module")
def apart_scene():
    a = rcmarm.load_robot()
    b = _load("dvrk_psm_classic")
    TB = np.eye(4)
    TB[:3, 3] = [0.0, 0.35, 0.0]
    scene = Scene.from_arms([("A", a, np.eye(4)), ("B", b, TB)])
    targets = {}
    for arm in scene.arms:
        X = arm.base @ arm.robot.pose(arm.q0, arm.robot.arm.eef_frame)
        X[:3, 3] += [0.01, -0.01, -0.01]
        targets[arm.name] = X
    return scene, targets


@pytest.mark.parametrize("options", [{"gravity_compensation": True}, {}])
def test_two_arm_scene_reaches_its_targets_on_mujoco(apart_scene, options):
    """Both arms reach their targets on MuJoCo (gravity compensated or not) as on the
    kinematic plant: the same status, the end effectors within the tolerance of the target
    (recomputed by FK from the measured q), no contact (the arms are 35 cm apart)."""
    scene, targets = apart_scene
    kin = simulate_scene(scene, targets, max_time=3.0)
    phy = simulate_scene(scene, targets, max_time=3.0, plant="mujoco", plant_options=options)
    assert kin.status == phy.status == {"A": "converged", "B": "converged"}
    for arm in scene.arms:
        p_eps = arm.controller.params.p_eps
        for res in (kin, phy):
            X = arm.base @ arm.robot.pose(res.q[arm.name][-1], arm.robot.arm.eef_frame)
            assert np.linalg.norm(X[:3, 3] - targets[arm.name][:3, 3]) <= p_eps
    assert abs(phy.steps - kin.steps) < 0.2 * kin.steps
    assert len(phy.contacts["step"]) == 0


def _pressing(shape: str, k: float, c: float = 2.0):
    """Arm V1.0 at home (the shaft straight down) over a tissue whose top is 2 mm below the
    tip capsule's lowest point."""
    r = rcmarm.load_robot()
    tip = arm_capsules(r)[1]
    X = r.fk(r.home)
    A, B = tip.segment(X)
    low = min(A[2], B[2]) - tip.radius
    top = low - 0.002
    pose = np.eye(4)
    pose[:3, 3] = [B[0] + 0.003, B[1] - 0.002, top - 0.02]  # the contact off the centre
    t = (Tissue("liver", "box", pose, k, c, size=(0.1, 0.08, 0.04)) if shape == "box" else
         Tissue("liver", "sphere", pose, k, c, radius=0.02))
    if shape == "sphere":  # the sphere's top right under the tip
        pose[:3, 3] = [B[0], B[1], top - 0.02]
    sc = MujocoScene([("A", r, np.eye(4), None)], [t], gravity_compensation=True)
    return r, tip, sc, top


def _insert(r, depth):
    """The home configuration with the instrument moved ``depth`` m down (the insertion)."""
    k = r.actuated_joint_names.index(r.frame_joint(r.arm.insertion_frame))
    q = r.home.copy()
    q[k] += 1e-3
    dz = r.fk(q)[r.arm.tip_frame][2, 3] - r.fk(r.home)[r.arm.tip_frame][2, 3]
    q = r.home.copy()
    q[k] += depth * 1e-3 / -dz
    return q


@pytest.mark.parametrize("shape, k", [("box", 200.0), ("box", 1000.0), ("sphere", 500.0)])
def test_tissue_force_is_stiffness_times_penetration(shape, k):
    """The tip pressed into the tissue and held: the reported force is k × the penetration
    recomputed from rcmarm's FK of the measured q and the tip capsule (closed form, at rest),
    normal to the surface; the arm's servos carry it (effort = −Jᵀ F); zero force and no
    contact when the tip is 2 mm above."""
    r, tip, sc, top = _pressing(shape, k)
    view = sc.arm("A")
    view.start(r, r.home)
    assert sc.contacts() == []
    for _ in range(300):
        view.advance(0.001)
    assert sc.contacts() == [] and view.extras()["contact_force"] == 0.0
    view.write(_insert(r, 0.006), np.zeros(r.n))  # 4 mm beyond the surface
    for _ in range(1500):
        view.advance(0.001)
    st = view.read()
    assert np.abs(st.qd).max() < 1e-6  # at rest
    (c,) = sc.contacts()
    assert c.kind == ARM_TISSUE and c.body2 == "tissue/liver"
    assert c.body1 == f"A/{r.frame_names[tip.frame]}"
    A, B = tip.segment(r.fk(st.q))
    if shape == "box":
        depth = top - (min(A[2], B[2]) - tip.radius)
        normal = np.array([0.0, 0.0, 1.0])
    else:
        centre = sc.mjcf.tissues[0].pose[:3, 3]
        c1, _, _, _ = closest_segment_segment(A[None], B[None], centre[None], centre[None])
        gap = c1[0] - centre
        depth = 0.02 + tip.radius - float(np.linalg.norm(gap))
        normal = gap / np.linalg.norm(gap)
    assert 0.002 < depth < 0.0045
    assert abs(c.depth - depth) < 1e-6
    assert abs(c.force - k * depth) < 1e-3 * k * depth + 1e-6  # the damping adds nothing at rest
    np.testing.assert_allclose(c.normal, normal, atol=2e-5)  # (MuJoCo's sphere-capsule)
    assert view.extras()["contact_force"] == c.force
    # the servos hold the force: effort = −J_pᵀ F at the contact point (J by finite
    # differences of rcmarm's FK; statics under gravity compensation)
    frame = r.frame_names[tip.frame]
    Xf = r.pose(st.q, frame)
    p_local = Xf[:3, :3].T @ (c.pos - Xf[:3, 3])
    J = fd_point_jacobian(r, frame, st.q, p_local)[:3]
    np.testing.assert_allclose(view.effort(), -J.T @ (c.force * c.normal), atol=2e-3 * c.force)


def test_tissue_damping_resists_the_approach():
    """Pressing in, the force exceeds k δ (the damping term c δ̇ > 0); it never pulls."""
    r, _, sc, _ = _pressing("box", 200.0, c=50.0)
    view = sc.arm("A")
    view.start(r, r.home)
    view.write(_insert(r, 0.006), np.zeros(r.n))
    ratios = []
    for _ in range(400):
        view.advance(0.001)
        for c in sc.contacts():
            assert c.force >= 0
            ratios.append(c.force / (200.0 * c.depth))
    assert max(ratios) > 1.05


def test_views_advance_together(apart_scene):
    scene, _ = apart_scene
    sc = MujocoScene([(a.name, a.robot, a.base, a.capsules) for a in scene.arms])
    va, vb = sc.arm("A"), sc.arm("B")
    va.start(scene.arms[0].robot, scene.arms[0].q0)
    t0 = va.read().t
    va.advance(0.001)
    assert va.read().t == t0  # B has not asked yet
    with pytest.raises(RcmarmError, match="twice"):
        va.advance(0.001)
    vb.advance(0.001)
    assert abs(va.read().t - t0 - 0.001) < 1e-12 and vb.read().t == va.read().t
    with pytest.raises(ConfigurationError, match="is .*not"):
        vb.start(rcmarm.load_robot(), rcmarm.load_robot().home)
    with pytest.raises(ConfigurationError, match="no arm"):
        sc.arm("C")
    with pytest.raises(ConfigurationError, match="port"):
        MujocoScene([("A", scene.arms[0].robot, np.eye(4), None)], port_stiffness=100.0)


TISSUE_SCENE = """
[[arm]]
name = "v1"
model = "arm_v1"
target = {{ xyz = [0.7135534, 0.0, -1.0126534], rpy = [3.1415927, 1.5707963, 0.0] }}

[[tissue]]
name = "liver"
shape = "box"
size = [0.1, 0.1, 0.04]
pose = {{ xyz = [0.7135534, 0.0, {z}] }}
stiffness = 300.0
damping = 3.0
"""


def test_scene_toml_tissue_run_and_cli(tmp_path, capsys):
    """A [[tissue]] in the scene file, the arm's target 1 cm into it: on MuJoCo the controller
    still reaches it (it integrates its command until the measured pose is there: the servos
    push through), the run logs the tissue's force (saved and read back), k × the
    penetration recomputed from the logged q at the end (≈ 3 N); the kinematic plant has no
    contact."""
    f = tmp_path / "tissue.toml"
    f.write_text(TISSUE_SCENE.format(z=-1.0168534 - 0.02))  # the top at the tip's lowest point
    scene = load_scene(f)
    (t,) = scene.tissues
    assert t.stiffness == 300.0 and t.size == (0.1, 0.1, 0.04)
    res = simulate_scene(scene, max_time=2.0, plant="mujoco",
                         plant_options={"gravity_compensation": True})
    assert res.status == {"v1": "converged"}
    c = res.contacts
    assert set(c["kind"]) == {ARM_TISSUE} and c["step"].max() == res.steps
    last = np.flatnonzero(c["step"] == res.steps)
    arm = scene.arms[0]

    def depth(q):  # the tip capsule's lowest point below the top
        A, B, R = arm.world_segments(q)
        return -1.0168534 - (min(A[1, 2], B[1, 2]) - R[1])

    d = depth(res.q["v1"][-1])
    assert len(last) == 1 and abs(c["depth"][last[0]] - d) < 1e-6
    assert 0.009 < d < 0.011
    # k δ + c δ̇, δ̇ from the last period (the converged sample is the one before it again)
    rate = (depth(res.q["v1"][-2]) - depth(res.q["v1"][-3])) / (res.t[1] - res.t[0])
    assert abs(c["force"][last[0]] - 300.0 * d - 3.0 * rate) < 1e-3 * 300.0 * d
    summary = save_scene_run(scene, res, tmp_path / "run")
    assert summary["plant"] == "mujoco"
    assert summary["contacts"]["pairs"]["v1-tissue/liver"]["max_force"] == c["force"].max()
    back = load_scene_run(tmp_path / "run")
    assert back.plant == "mujoco"
    for k, v in c.items():
        np.testing.assert_array_equal(back.contacts[k], v)
    kin = simulate_scene(scene, max_time=2.0)
    assert kin.status == {"v1": "converged"} and kin.contacts == {}
    rc = main(["simulate", "--scene", str(f), "--plant", "mujoco", "--gravity-compensation",
               "--max-time", "2", "--out", str(tmp_path / "cli"), "--no-plots", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["contacts"]["pairs"]["v1-tissue/liver"]["max_force"] > 2.5


@pytest.mark.parametrize("table, what", [
    ('shape = "box"\nsize = [0.1, 0.1, 0.04]', "stiffness"),
    ('shape = "box"\nsize = [0.1, 0.1, 0.04]\nstiffness = 0.0', "stiffness"),
    ('shape = "box"\nsize = [0.1, -0.1, 0.04]\nstiffness = 1.0', "size"),
    ('shape = "box"\nsize = [0.1, 0.1, 1e308]\nstiffness = 1.0', "size"),
    ('shape = "sphere"\nstiffness = 1.0', "radius"),
    ('shape = "cone"\nstiffness = 1.0', "shape"),
    ('shape = "mesh"\nmesh = "nope.stl"\nstiffness = 1.0', "not found"),
    ('shape = "box"\nsize = [0.1, 0.1, 0.1]\nstiffness = 1.0\ndamping = -1.0', "damping"),
    ('shape = "box"\nsize = [0.1, 0.1, 0.1]\nstiffness = 1.0\ncolour = 1', "unknown"),
    ('shape = "box"\nsize = [0.1, 0.1, 0.1]\nstiffness = 1.0\npose = { xyz = [1e9, 0, 0] }',
     "pose"),
])
def test_bad_tissue_is_refused(tmp_path, table, what):
    f = tmp_path / "bad.toml"
    f.write_text('[[arm]]\nmodel = "arm_v1"\n\n[[tissue]]\n' + table + "\n")
    with pytest.raises(SceneError, match=what):
        load_scene(f)


@pytest.mark.parametrize("argv, what", [
    (["--plant", "mujoco", "--port-stiffness", "100"], "port"),
    (["--plant", "mujoco", "--noise", "0.001"], "sensor"),
    (["--servo-bandwidth", "10"], "needs --plant mujoco"),
    (["--plant", "mujoco", "--physics-dt", "0.0003"], "whole number"),
])
def test_scene_cli_plant_options_refused(tmp_path, capsys, argv, what):
    f = tmp_path / "tissue.toml"
    f.write_text(TISSUE_SCENE.format(z=-1.1))
    assert main(["simulate", "--scene", str(f), "--out", str(tmp_path / "o"), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert what in err and len(err.splitlines()) == 1


def test_export_cli_writes_the_scene_model(tmp_path, capsys):
    """``rcmarm export mjcf --scene FILE``: one model file MuJoCo loads from disk, with every
    arm's bodies prefixed and the tissue; ``--collision`` for one arm adds its capsules."""
    f = tmp_path / "tissue.toml"
    f.write_text(TISSUE_SCENE.format(z=-1.1))
    assert main(["export", "mjcf", "--scene", str(f), "--out", str(tmp_path / "x"),
                 "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["arms"] == ["v1"] and info["tissues"] == ["liver"]
    m = mujoco.MjModel.from_xml_path(info["xml"])
    names = {m.body(b).name for b in range(m.nbody)}
    assert {"v1/Link13", "tissue/liver"} <= names
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "v1/capsule_tip") >= 0
    assert main(["export", "mjcf", "--collision", "--out", str(tmp_path / "y"), "--json"]) == 0
    one = mujoco.MjModel.from_xml_path(json.loads(capsys.readouterr().out)["xml"])
    assert mujoco.mj_name2id(one, mujoco.mjtObj.mjOBJ_GEOM, "capsule_shaft") >= 0
    assert main(["export", "mjcf", "arm_v1", "--scene", str(f), "--out", str(tmp_path / "z")]) == 2


def test_a_diverging_scene_ends_with_plant_error(apart_scene):
    """Torque servos of 200 Hz held over 1 ms periods blow up: the run stops at the step the
    physics diverged, every arm ``plant_error``, MuJoCo's reason kept, the log whole up to
    there."""
    scene, targets = apart_scene
    res = simulate_scene(scene, targets, max_time=0.5, plant="mujoco",
                         plant_options={"servo_bandwidth": 200.0, "actuator": "torque"})
    assert set(res.status.values()) == {"plant_error"}
    assert "diverged" in res.reason and res.steps < 50
    assert all(len(q) == len(res.t) == res.steps + 1 for q in res.q.values())
    assert all(np.isfinite(q).all() for q in res.q.values())
    for arm in res.active.values():
        assert all(len(v) == len(res.t) for v in arm.values())


@pytest.mark.parametrize("plant, options, what", [
    ("mujoco", {"nope": 1.0}, "nope"),
    ("ros", None, "kinematic' or 'mujoco"),
    (None, {"gravity_compensation": True}, "need plant='mujoco'"),
    ("mujoco", {"port_stiffness": 100.0}, "port"),
])
def test_bad_scene_plant_is_refused(apart_scene, plant, options, what):
    scene, targets = apart_scene
    with pytest.raises(SceneError, match=what):
        simulate_scene(scene, targets, max_time=0.1, plant=plant, plant_options=options)
