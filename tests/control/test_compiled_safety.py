"""The compiled safety tasks (``_core/tasks_fixtures.c``'s prioritized inequalities and guidance equalities)
against the numpy reference, on hard samples: the fixture placed at random about the tip, so
that its rows are far, within the influence distance, violated by the motion the levels below
ask for, or already crossed; the arm avoidance against random capsules near the instrument.

The reference is the numpy tasks (tasks/*.py with geometry/distance.py) and the numpy row
activation (``TaskPriority._solve_active``); the compiled step shares none of that code. Both
must make the same decisions (status, blocked joints, every task's rank: the same rows
activated) and agree to 1e-9 (``test_compiled_stack._same``).
"""

from __future__ import annotations

import warnings
import zlib
from collections import Counter

import numpy as np
import pytest
from tests.control.test_compiled_stack import _same, _sample, _states
from tests.helpers import torus_mesh, voxel_mesh

import rcmarm
from rcmarm.control import ResolvedRatesParams, SlowPathWarning, TaskPriority
from rcmarm.control.compiled import CompiledStack, compile_stack
from rcmarm.control.stack import below_rcm, build_stack
from rcmarm.control.tasks import (
    ArmAvoidance,
    ForbiddenCapsule,
    ForbiddenConvex,
    ForbiddenHalfspace,
    ForbiddenMesh,
    ForbiddenSphere,
    GuidanceCone,
    GuidanceLine,
    GuidanceMesh,
    GuidancePlane,
    WorkspaceBox,
    WorkspaceEllipsoid,
)
from rcmarm.exceptions import ControlError, NotCompilable
from rcmarm.kinematics.so3 import exp_so3
from rcmarm.sim import simulate

KINDS = ("sphere", "halfspace", "capsule", "convex", "line", "line_tol", "plane", "plane_tol", "cone",
         "box", "ellipsoid", "avoid", "two", "mesh", "guidance_mesh")


class Fixed:
    """Other arms' capsules, fixed (an ``Obstacles``)."""

    def __init__(self, A, B, R):
        self.seg = (np.asarray(A, float), np.asarray(B, float), np.asarray(R, float))

    def segments(self):
        return self.seg


def _tip(robot, q):
    arm = robot.arm
    return robot.pose(q, arm.eef_frame if arm.tip_frame is None else arm.tip_frame)[:3, 3]


def _unit(v):
    return v / np.linalg.norm(v)


def _fixture(kind: str, robot, q, X, rng):
    """A fixture about the tip at q, in the way of the motion toward X (a few mm: within the
    influence distance; sometimes crossed already)."""
    p = _tip(robot, q)
    u = X[:3, 3] - robot.pose(q, robot.arm.eef_frame)[:3, 3]
    u = _unit(u + 1e-3 * rng.normal(size=3)) if np.linalg.norm(u) > 1e-9 else _unit(
        rng.normal(size=3))
    gap = rng.uniform(-0.002, 0.012)  # negative: already inside / crossed
    body = ("tip", "shaft") if rng.random() < 0.3 else ("tip",)
    if kind == "sphere":
        r = rng.uniform(0.002, 0.008)
        return ForbiddenSphere(p + (r + 0.004 + gap) * u + 2e-3 * rng.normal(size=3), r,
                               body=body)
    if kind == "halfspace":
        return ForbiddenHalfspace(p + (0.004 + gap) * u, -u + 0.3 * rng.normal(size=3),
                                  body=body)
    if kind == "capsule":
        c = p + (0.007 + gap) * u
        e = _unit(np.cross(u, rng.normal(size=3))) * rng.uniform(0.0, 0.02)
        return ForbiddenCapsule(c - e, c + e, rng.uniform(0.0, 0.003), body=body)
    if kind == "convex":  # a random polytope (8 to 20 points' hull) in the way
        c = p + (0.008 + gap) * u
        V = c + rng.normal(size=(rng.integers(8, 21), 3)) * rng.uniform(0.002, 0.005)
        return ForbiddenConvex(V, body=body)
    if kind in ("line", "line_tol"):
        d = u + rng.normal(size=3) * 0.5
        off = rng.normal(size=3) * 1e-3
        return GuidanceLine(p + off, d, tolerance=0.0 if kind == "line" else
                            rng.uniform(0.0005, 0.003))
    if kind in ("plane", "plane_tol"):
        return GuidancePlane(p + rng.normal(size=3) * 1e-3, u + rng.normal(size=3),
                             tolerance=0.0 if kind == "plane" else rng.uniform(0.0005, 0.003))
    if kind == "cone":
        return GuidanceCone(p - 0.02 * u + rng.normal(size=3) * 2e-3, -u + 0.3 * rng.normal(size=3),
                            rng.uniform(0.05, 0.5), d_safe=rng.choice([0.0, 0.001]))
    if kind == "box":
        R = exp_so3(rng.normal(size=3))
        C = np.eye(4)
        C[:3, :3], C[:3, 3] = R, p + rng.normal(size=3) * 2e-3
        return WorkspaceBox(C, rng.uniform(0.002, 0.01, 3))
    if kind == "ellipsoid":
        C = np.eye(4)
        s = rng.uniform(0.003, 0.012, 3)
        C[:3, :3] = exp_so3(rng.normal(size=3))  # the tip near the surface, moving out
        C[:3, 3] = p - (0.9 * s.min() + rng.uniform(-0.002, 0.002)) * u
        return WorkspaceEllipsoid(C, s)
    if kind == "mesh":  # a concave closed mesh (an L of voxels, or a torus) in the way
        c = p + (0.006 + gap) * u
        R = exp_so3(rng.normal(size=3))
        if rng.random() < 0.5:
            m = np.zeros((3, 3, 1), bool)
            m[0, :, 0] = m[:, 0, 0] = True
            V, T = voxel_mesh(m, rng.uniform(0.002, 0.004))
            V = (V - V.mean(axis=0)) @ R.T + c
        else:
            V, T = torus_mesh(rng.uniform(0.004, 0.008), rng.uniform(0.001, 0.003), 24, 12,
                              center=c, axis_R=R)
        return ForbiddenMesh(V, T, body=body)
    if kind == "guidance_mesh":  # a bumpy sheet across the way, the tip on its allowed side
        n = 8
        e1 = _unit(np.cross(u, rng.normal(size=3)))
        e2 = np.cross(u, e1)
        g = np.linspace(-0.03, 0.03, n)
        G1, G2 = np.meshgrid(g, g, indexing="ij")
        H = (0.004 + gap) + 0.002 * rng.normal(size=G1.shape)
        V = (p + G1[..., None] * e1 + G2[..., None] * e2 + H[..., None] * u).reshape(-1, 3)
        i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
        a, b, cc, d = i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1
        T = np.concatenate([np.stack([a, b, cc], -1).reshape(-1, 3),
                            np.stack([a, cc, d], -1).reshape(-1, 3)])
        # normals (e1 x e2 = u) point away from the tip: flip them toward it
        return GuidanceMesh(V, T[:, ::-1], body=body)
    if kind == "avoid":  # 30 capsules, a third of them near the instrument
        k = 30
        A = p + rng.normal(size=(k, 3)) * 0.05
        A[:10] = p + (0.015 + gap) * u + rng.normal(size=(10, 3)) * 0.006
        B = A + rng.normal(size=(k, 3)) * 0.02
        return ArmAvoidance(Fixed(A, B, rng.uniform(0.0, 0.01, k)), d_safe=0.005,
                            share=rng.choice([0.5, 1.0]))
    raise AssertionError(kind)


def _stack(kind, robot, q, X, rng):
    base = build_stack().tasks
    if kind == "two":  # two fixtures, and one below the pose task
        a = _fixture("sphere", robot, q, X, rng)
        b = _fixture("avoid", robot, q, X, rng)
        c = _fixture("halfspace", robot, q, X, rng).replace(name="low")
        tasks = list(below_rcm(base, [a, b]))
        tasks.insert(tasks.index(next(t for t in tasks if t.type_name == "pose")) + 1, c)
        return tasks
    return list(below_rcm(base, [_fixture(kind, robot, q, X, rng)]))


def _kern(robot, tasks, params=None):
    ref = TaskPriority(tasks, params=params, backend="reference")
    kern = compile_stack(robot, ref.tasks, ref.params, ref.solver)
    assert isinstance(kern, CompiledStack)
    return ref, kern


def _push(ref, kern):
    """The avoidance tasks' obstacles, as TaskPriority.step hands them over (the mesh tasks'
    meshes are handed over by compile_stack: the step computes their rows itself)."""
    for i, t in enumerate(ref.tasks):
        if isinstance(t, ArmAvoidance):
            kern.set_obstacles(i, *t.obstacles.segments())


def _run(robot, kind: str, n: int, params=None) -> Counter:
    rng = np.random.default_rng(zlib.crc32(f"{robot.name}/{kind}/{params}".encode()))
    seen: Counter = Counter()
    for i in range(n):
        q, X, q0 = _sample(robot, rng, i)
        ref, kern = _kern(robot, _stack(kind, robot, q, X, rng), params)
        ref.reset(robot, q0)
        for k, s in enumerate(_states(robot, ref)):
            kern.set_state(k, s)
        _push(ref, kern)
        b = ref._step_reference(robot, q, X)
        a = kern.step(q, X)
        _same(robot, a, b, (kind, i), ref, q, X, seen)
        seen[b.status] += 1
        fx = [r for r, t in zip(b.tasks, ref.tasks, strict=False)
              if t.type_name not in ("rcm", "pose", "limit_avoidance", "joint_limits")]
        seen["active"] += any(r.rank > 0 for r in fx)
        seen["violated"] += any(r.residual > 0 for r in fx)
    # ill-conditioned states are rare (the cluttered avoidance samples activate up to n nearly
    # parallel rows: a few in a hundred)
    assert seen["ill"] <= max(2, n // 20), seen
    return seen


@pytest.mark.parametrize("kind", KINDS)
def test_the_compiled_safety_tasks_equal_the_reference(arm_v1, kind):
    seen = _run(arm_v1, kind, 120)
    assert seen["moving"] + seen["limited"] > 40, seen
    # the rows are activated in a good share of the samples (an equality always acts)
    assert seen["active"] > 20, seen


@pytest.mark.parametrize("kind", ["sphere", "halfspace", "line", "box", "avoid", "two"])
def test_on_the_psm_with_its_idle_jaw(psm, kind):
    """7 joints, the jaw never driven (its Jacobian columns are zeroed in every row)."""
    seen = _run(psm, kind, 80)
    assert seen["active"] > 10, seen


@pytest.mark.parametrize("model", ["dvrk_ecm_classic", "dvrk_psm_si"])
@pytest.mark.parametrize("kind", ["convex", "plane_tol", "ellipsoid", "two"])
def test_on_the_endoscope_and_the_si_psm(model, kind):
    """The family: the 4-joint ECM (the pose task cannot be met, only its position and roll)
    and the Si PSM."""
    seen = _run(rcmarm.load_robot(model), kind, 40)
    assert seen["active"] > 4, seen


@pytest.mark.parametrize("kind", ["sphere", "avoid", "cone"])
def test_fast_speeds_and_the_insertion_depth_bound(arm_v1, kind):
    params = ResolvedRatesParams(v_max=0.5, w_max=5.0, n_t=2.0, n_r=2.0,
                                 min_insertion_depth=0.03)
    seen = _run(arm_v1, kind, 60, params)
    assert seen["limited"] > 5, seen


def test_a_run_through_the_controller_equals_the_reference_step_by_step(arm_v1):
    """TaskPriority(backend='fast') compiles the stack (no SlowPathWarning) and a whole reach
    past a sphere and beside moving obstacles gives the numpy controller's q, step by step."""
    robot = arm_v1
    q0 = robot.home.copy()
    X = robot.pose(q0, robot.arm.eef_frame).copy()
    p = _tip(robot, q0)
    X[:3, 3] += [0.02, -0.01, 0.01]
    u = _unit(X[:3, 3] - robot.pose(q0, robot.arm.eef_frame)[:3, 3])
    obs = Fixed(p + [[0.0, 0.03, 0.0]], p + [[0.0, 0.03, 0.04]], [0.005])

    def make(backend):
        return TaskPriority(below_rcm(build_stack().tasks, [
            ArmAvoidance(obs, d_safe=0.01), ForbiddenSphere(p + 0.01 * u, 0.004)]),
            backend=backend)

    with warnings.catch_warnings():
        warnings.simplefilter("error", SlowPathWarning)
        fast = make("fast")
        fast.reset(robot, q0)
        fast.step(robot, q0, X)
    ref = make("reference")
    fast.reset(robot, q0)
    ref.reset(robot, q0)
    qa = qb = q0
    statuses, active = set(), 0
    for i in range(400):
        obs.seg = (obs.seg[0] + [0.0, -1e-5, 0.0], obs.seg[1] + [0.0, -1e-5, 0.0], obs.seg[2])
        a, b = fast.step(robot, qa, X), ref.step(robot, qb, X)
        assert isinstance(fast._kernel[2], CompiledStack)
        _same(robot, a, b, i)
        qa, qb = a.q, b.q
        statuses.add(b.status)
        active += b.tasks[1].rank > 0 or b.tasks[2].rank > 0
    assert active > 50 and statuses & {"moving", "limited"}, (active, statuses)


def test_the_crossing_reach_is_the_same_compiled(arm_v1):
    """simulate() with the compiled stack: the reach past a sphere gives the reference's log."""
    robot = arm_v1
    q0 = robot.home.copy()
    X = robot.pose(q0, robot.arm.eef_frame).copy()
    X[:3, 3] += [0.03, 0.0, -0.01]
    p = _tip(robot, q0)
    sphere = ForbiddenSphere(p + [0.015, 0.0, -0.005] + [0, 0.001, 0], 0.005)
    _same_reach(robot, q0, X, sphere, 1.5)


def _same_reach(robot, q0, X, fixture, max_time):
    """simulate() with the fixture below the rcm task, compiled and numpy: the same log (q to
    1e-8, the status); the compiled run."""
    res = {b: simulate(robot, q0, X, max_time=max_time, controller=TaskPriority(
        below_rcm(build_stack().tasks, [fixture]), backend=b)) for b in ("fast", "reference")}
    a, b = res["fast"], res["reference"]
    assert a.q.shape == b.q.shape
    assert np.abs(a.q - b.q).max() <= 1e-8
    assert a.status == b.status
    return a


def test_a_reach_across_a_mesh_is_the_same_compiled(arm_v1):
    """simulate() past a 2,400-triangle torus, tip and shaft protected: the compiled step,
    whose searches start at each capsule's nearest triangle of the last period, logs the
    numpy step's q (which searches from the root every time)."""
    robot = arm_v1
    q0 = robot.home.copy()
    X = robot.pose(q0, robot.arm.eef_frame).copy()
    X[:3, 3] += [0.03, 0.0, -0.01]
    p = _tip(robot, q0)
    V, T = torus_mesh(0.01, 0.003, 60, 20, center=p + [0.016, 0.0, -0.004] + [0.0, 0.008, 0.0],
                      axis_R=np.array([[1.0, 0, 0], [0, 0.6, -0.8], [0, 0.8, 0.6]]))
    mesh = ForbiddenMesh(V, T)
    a = _same_reach(robot, q0, X, mesh, 1.0)
    # the mesh's rows were active (the torus is in the way)
    ctrl = TaskPriority(below_rcm(build_stack().tasks, [mesh]), backend="fast")
    ranks = [ctrl.step(robot, q, X).tasks[1].rank for q in a.q[::20]]
    assert max(ranks) > 0, ranks
    # the step needs its mesh: set_mesh takes a MeshTree for a mesh task only
    ref, kern = _kern(robot, below_rcm(build_stack().tasks, [mesh]))
    assert ref.tasks[1] is mesh
    with pytest.raises(TypeError, match="MeshTree"):
        kern.set_mesh(1, object())
    with pytest.raises(ValueError, match="takes no mesh"):
        kern.set_mesh(0, mesh.mesh.triangle_tree)
    with pytest.raises(IndexError):
        kern.set_mesh(99, mesh.mesh.triangle_tree)


def test_what_does_not_compile_and_bad_input(arm_v1):
    robot = arm_v1
    X = robot.pose(robot.home, robot.arm.eef_frame)

    class MySphere(ForbiddenSphere):  # its own distance: not the compiled math
        def segment_distance(self, a, b):
            return super().segment_distance(a, b)

    ctrl = TaskPriority(below_rcm(build_stack().tasks, [MySphere([1, 0, 0], 0.01)]),
                        backend="fast")
    with pytest.raises(NotCompilable, match="MySphere"):
        ctrl.step(robot, robot.home, X)
    auto = TaskPriority(below_rcm(build_stack().tasks, [MySphere([1, 0, 0], 0.01)]))
    with pytest.warns(SlowPathWarning, match="MySphere"):
        auto.step(robot, robot.home, X)
    # the damper's k dt <= 1 is checked when compiling, as the numpy step checks it
    with pytest.raises(ControlError, match="exceeds 1"):
        _kern(robot, below_rcm(build_stack().tasks, [ForbiddenSphere([1, 0, 0], 0.01,
                                                                     gain=2000.0)]))
    avoid = ArmAvoidance(Fixed(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)))
    ref, kern = _kern(robot, below_rcm(build_stack().tasks, [avoid]))
    i = [t.name for t in ref.tasks].index("arm_avoidance")
    with pytest.raises(ValueError, match="NaN"):
        kern.set_obstacles(i, [[np.nan, 0, 0]], [[0, 0, 0]], [0.01])
    with pytest.raises(ValueError, match="negative"):
        kern.set_obstacles(i, [[0, 0, 0]], [[0, 0, 0]], [-0.01])
    with pytest.raises(ValueError, match="shape"):
        kern.set_obstacles(i, [[0, 0, 0]], [[0, 0, 0], [1, 1, 1]], [0.01])
    with pytest.raises(ValueError, match="avoids no other arm"):
        kern.set_obstacles(0, [[0, 0, 0]], [[0, 0, 0]], [0.01])
    with pytest.raises(IndexError):
        kern.set_obstacles(99, [[0, 0, 0]], [[0, 0, 0]], [0.01])
    # no obstacles: no rows; many: the rows grow
    kern.set_obstacles(i, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    assert kern.step(robot.home, X).tasks[i].rank == 0
    rng = np.random.default_rng(3)
    A = _tip(robot, robot.home) + rng.normal(size=(400, 3)) * 0.01
    kern.set_obstacles(i, A, A + 0.01, np.full(400, 0.002))
    st = kern.step(robot.home, X)
    assert np.all(np.isfinite(st.qd))


def test_scene_arms_run_compiled(tmp_path):
    """A two-arm scene with the default backend compiles every arm's stack (the avoidance
    reads the other arm through the scene's view at each step) and logs what the numpy
    scene logs."""
    from rcmarm.scene import Scene, simulate_scene

    robot = rcmarm.load_robot()
    base2 = np.eye(4)
    base2[:3, 3] = [0.0, 0.16, 0.0]
    runs = {}
    for backend in ("fast", "reference"):
        scene = Scene.from_arms([("a", robot, np.eye(4)), ("b", robot, base2)],
                                backend=backend)
        for arm, dy in zip(scene.arms, (0.03, -0.03), strict=True):
            T = arm.base @ robot.pose(robot.home, robot.arm.eef_frame)
            T[:3, 3] += [0.0, dy, -0.01]
            arm.target = T
        with warnings.catch_warnings():
            warnings.simplefilter("error", SlowPathWarning)
            runs[backend] = simulate_scene(scene, max_time=0.6)
    for name in ("a", "b"):
        a, b = runs["fast"].q[name], runs["reference"].q[name]
        assert a.shape == b.shape and np.abs(a - b).max() <= 1e-8
