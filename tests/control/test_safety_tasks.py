"""The safety tasks (issue #12): distances and Jacobians against finite differences and an
independent distance (coal), TOML capsules, bad input, and the damper in the stack."""

from __future__ import annotations

import numpy as np
import pytest

import rcmarm
from rcmarm.control import TaskPriority
from rcmarm.control.params import ResolvedRatesParams
from rcmarm.control.stack import below_rcm, build_stack
from rcmarm.control.tasks import (
    TASKS,
    ArmAvoidance,
    ForbiddenCapsule,
    ForbiddenConvex,
    ForbiddenHalfspace,
    ForbiddenSphere,
    GuidanceCone,
    GuidanceLine,
    GuidancePlane,
    TaskContext,
    WorkspaceBox,
    WorkspaceEllipsoid,
)
from rcmarm.exceptions import ArmDescriptionError, ControlError
from rcmarm.geometry import arm_capsules

MODELS = rcmarm.__file__.rsplit("/", 1)[0] + "/models"
ARMS = [None, f"{MODELS}/dvrk_psm_classic/dvrk_psm_classic.toml",
        f"{MODELS}/dvrk_psm_si/dvrk_psm_si.toml", f"{MODELS}/dvrk_ecm_classic/dvrk_ecm_classic.toml"]


class _Fixed:
    """Obstacles: fixed segments (a stand-in for the other arm, real geometry)."""

    def __init__(self, A, B, R):
        self.A, self.B, self.R = np.asarray(A), np.asarray(B), np.asarray(R)

    def segments(self):
        return self.A, self.B, self.R


def _random_q(robot, rng):
    lo = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, np.pi)
    q = robot.home + 0.15 * (rng.uniform(lo, hi) - robot.home)
    return np.clip(q, lo, hi)


def _tasks(robot, q):
    """One of each safety task, placed near the tip at q (so every row is within influence)."""
    X = robot.fk(q)
    arm = robot.arm
    tip = X[arm.tip_frame if arm.tip_frame is not None else arm.eef_frame, :3, 3]
    u = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    R = np.linalg.qr(np.array([[1.0, 0.2, 0.1], [0.3, 1, 0.2], [0.1, 0.4, 1]]))[0]
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = R * np.sign(np.linalg.det(R)), tip + [0.004, -0.003, 0.002]
    body = ["tip", "shaft"]
    return [
        ForbiddenHalfspace(tip - 0.01 * u, u, body=body, influence=1.0),
        ForbiddenSphere(tip + 0.03 * u, 0.01, body=body, influence=1.0),
        ForbiddenCapsule(tip + 0.02 * u, tip + 0.02 * u + [0.02, 0.01, 0], 0.005, body=body,
                         influence=1.0),
        ForbiddenConvex(tip + 0.04 * u + 0.01 * np.random.default_rng(0).normal(size=(12, 3)),
                        body=body, influence=1.0),
        GuidanceLine(tip + [0.003, 0.001, 0], u),
        GuidanceLine(tip + [0.003, 0.001, 0], u, tolerance=0.01, name="tube"),
        GuidancePlane(tip + [0.0, 0.0, 0.002], u),
        GuidancePlane(tip + [0.0, 0.0, 0.002], u, tolerance=0.01, name="slab"),
        GuidanceCone(tip - 0.05 * u + [0.004, 0, 0], u, 0.3),
        WorkspaceBox(pose, [0.02, 0.03, 0.04]),
        WorkspaceEllipsoid(pose, [0.02, 0.03, 0.04]),
        ArmAvoidance(_Fixed([tip + [0.021, 0.003, -0.004], tip + [0.002, 0.031, 0.003]],
                            [tip + [0.018, 0.011, 0.05], tip + [0.013, 0.027, -0.02]],
                            [0.01, 0.005]),
                     influence=1.0),
    ]


def _ctx(robot, q):
    return TaskContext(robot, q, robot.fk(q), ResolvedRatesParams())


def test_every_safety_task_is_registered():
    for t in ("forbidden_halfspace", "forbidden_sphere", "forbidden_capsule", "forbidden_convex",
              "guidance_line", "guidance_plane", "guidance_cone", "workspace_box",
              "workspace_ellipsoid", "arm_avoidance"):
        assert t in TASKS


@pytest.mark.parametrize("path", ARMS)
def test_jacobians_match_finite_differences(path):
    """ḋ = J q̇: each row against central differences of the distance over q."""
    robot = rcmarm.load_robot(path)
    rng = np.random.default_rng(5)
    for _ in range(3):
        q = _random_q(robot, rng)
        for task in _tasks(robot, q):
            ctx = _ctx(robot, q)
            d0, J = task.distances(ctx)
            assert J.shape == (d0.size, robot.n) and np.all(np.isfinite(J))
            h = 1e-6
            Jfd = np.zeros_like(J)
            for j in range(robot.n):
                e = np.zeros(robot.n)
                e[j] = h
                dp = task.distances(_ctx(robot, q + e))[0]
                dm = task.distances(_ctx(robot, q - e))[0]
                Jfd[:, j] = (dp - dm) / (2 * h)
            np.testing.assert_allclose(J, Jfd, atol=2e-6, err_msg=task.name)
            assert np.any(J != 0), task.name  # the check bites


def test_capsule_distances_match_coal():
    """The tasks' distances of the arm's capsules, against coal's GJK on the same capsules."""
    coal = pytest.importorskip("coal")
    from tests.geometry.test_distance import _coal_capsule, _coal_distance

    robot = rcmarm.load_robot()
    rng = np.random.default_rng(7)
    for _ in range(10):
        q = _random_q(robot, rng)
        task = _tasks(robot, q)[1]  # the sphere
        d, _ = task.distances(_ctx(robot, q))
        caps = {c.name: c for c in arm_capsules(robot)}
        for k, cap in enumerate(caps[b] for b in task.body):
            a, b = cap.segment(robot.fk(q))
            o1, T1 = _coal_capsule(a, b, cap.radius)
            dc = _coal_distance(o1, T1, coal.Sphere(task.radius),
                                coal.Transform3s(np.eye(3), task.center))
            if dc > 0:
                assert d[k] == pytest.approx(dc, abs=1e-9)


def test_default_capsules_follow_the_instrument():
    for path in ARMS:
        robot = rcmarm.load_robot(path)
        caps = {c.name: c for c in arm_capsules(robot)}
        assert set(caps) == {"shaft", "tip"}
        arm = robot.arm
        X = robot.fk(robot.home)
        a, b = caps["shaft"].segment(X)
        np.testing.assert_allclose(a, X[arm.depth_frame, :3, 3], atol=1e-12)
        # the shaft passes through the RCM point (it is on the instrument line)
        t = (X[arm.rcm_frame, :3, 3] - a) @ (b - a) / ((b - a) @ (b - a))
        assert 0 < t < 1
        w = a + t * (b - a)
        assert np.linalg.norm(w - X[arm.rcm_frame, :3, 3]) < 1e-3


def test_collision_table_from_toml(tmp_path):
    src = open(f"{MODELS}/arm_v1/arm_v1.toml").read().replace('urdf = "arm_v1.urdf"',
                                                              f'urdf = "{MODELS}/arm_v1/arm_v1.urdf"')
    p = tmp_path / "arm.toml"
    p.write_text(src + '\n[collision]\nLink9 = { a = [0, 0, 0], b = [0, 0, 0.2], radius = 0.03 }\n'
                 'shaft = { radius = 0.005, length = 0.2 }\ntip = false\n')
    caps = {c.name: c for c in arm_capsules(rcmarm.load_robot(p))}
    assert set(caps) == {"shaft", "Link9"}
    assert caps["shaft"].radius == 0.005 and caps["Link9"].radius == 0.03
    assert np.linalg.norm(np.subtract(caps["shaft"].b, caps["shaft"].a)) == pytest.approx(0.2)
    for bad, what in [('Link9 = { a = [0, 0], b = [0, 0, 1], radius = 0.1 }', "3 numbers"),
                      ('Link9 = { a = [0, 0, 0], radius = 0.1 }', "missing"),
                      ('Link9 = { a = [0, 0, 0], b = [0, 0, 0], radius = -1 }', ">= 0"),
                      ('shaft = { radius = 0.1, colour = 1 }', "unknown")]:
        p.write_text(src + "\n[collision]\n" + bad + "\n")
        with pytest.raises(ArmDescriptionError, match=what):
            rcmarm.load_robot(p)
    p.write_text(src + '\n[collision]\nNoSuchLink = { a = [0, 0, 0], b = [0, 0, 0], radius = 1 }\n')
    with pytest.raises(ArmDescriptionError, match="NoSuchLink"):
        arm_capsules(rcmarm.load_robot(p))


@pytest.mark.parametrize("make, what", [
    (lambda: ForbiddenSphere([0, 0, 0], -1.0), "radius"),
    (lambda: ForbiddenSphere([0, 0, np.nan], 1.0), "NaN"),
    (lambda: ForbiddenHalfspace([0, 0, 0], [0, 0, 0]), "nonzero"),
    (lambda: ForbiddenConvex([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]), "volume"),
    (lambda: GuidanceCone([0, 0, 0], [0, 0, 1], 2.0), "half_angle"),
    (lambda: WorkspaceBox([0, 0, 0], [1, 0, 1]), "half_extents"),
    (lambda: ForbiddenSphere([0, 0, 0], 1.0, influence=0), "influence"),
    (lambda: ArmAvoidance(share=2.0), "share"),
])
def test_bad_parameters_raise_control_error(make, what):
    with pytest.raises(ControlError, match=what):
        make()


def test_unknown_body_and_too_stiff_damper():
    robot = rcmarm.load_robot()
    ctrl = TaskPriority(below_rcm(build_stack().tasks, [ForbiddenSphere([1, 0, 0], 0.01,
                                                                         body="elbow")]))
    with pytest.raises(ControlError, match="elbow"):
        ctrl.reset(robot, robot.home)
    ctrl = TaskPriority(below_rcm(build_stack().tasks, [ForbiddenSphere([1, 0, 0], 0.01,
                                                                         gain=5000.0)]))
    X = robot.pose(robot.home, robot.arm.eef_frame)
    with pytest.raises(ControlError, match="exceeds 1"):
        ctrl.step(robot, robot.home, X)


def test_damper_bound_holds_at_full_speed_in_one_step():
    """A target straight through a half-space 3 mm below the tip: the first step's ḋ is the
    damper's bound −k(d − d_safe) exactly (active), and the pose task would have gone faster."""
    robot = rcmarm.load_robot()
    arm = robot.arm
    q = robot.home
    X = robot.fk(q)
    tip = X[arm.tip_frame, :3, 3]
    target = X[arm.eef_frame].copy()
    target[:3, 3] += [0, 0, -0.05]
    fx = ForbiddenHalfspace(tip - [0, 0, 0.003 + 0.004 + 0.002], [0, 0, 1])
    free = TaskPriority(backend="reference").step(robot, q, target)
    ctrl = TaskPriority(below_rcm(build_stack().tasks, [fx]), backend="reference")
    st = ctrl.step(robot, q, target)
    ctx = _ctx(robot, q)
    d, J = fx.distances(ctx)
    lower = fx.bounds(ctx)[0]
    assert J[0] @ free.qd < lower[0] - 1e-3  # unconstrained it would cross the damper bound
    assert J[0] @ st.qd == pytest.approx(lower[0], abs=1e-9)
    assert d[0] - fx.d_safe == pytest.approx(0.003, abs=1e-9)
    rep = {r.name: r for r in st.tasks}
    assert rep["forbidden_halfspace"].residual < 1e-12 and rep["forbidden_halfspace"].rank == 1


def test_gradient_algorithm_refuses_safety_tasks():
    with pytest.raises(ControlError, match="no priority"):
        TaskPriority(below_rcm(build_stack().tasks, [ForbiddenSphere([1, 0, 0], 0.01)]),
                     algorithm="gradient")


@pytest.mark.parametrize("algorithm", ["sns", "hqp", "robust", "nullspace"])
def test_every_algorithm_keeps_the_damper_bound(algorithm):
    """The activation works with every priority algorithm: ḋ ≥ −k(d − d_safe) in the step,
    and the RCM task above is not disturbed."""
    robot = rcmarm.load_robot()
    arm = robot.arm
    q = robot.home + 0.02
    X = robot.fk(q)
    tip = X[arm.tip_frame, :3, 3]
    target = X[arm.eef_frame].copy()
    target[:3, 3] += [0.01, 0.0, -0.05]
    fx = ForbiddenSphere(tip + [0.0, 0.0, -0.012], 0.004)
    ctrl = TaskPriority(below_rcm(build_stack().tasks, [fx]), algorithm=algorithm)
    st = ctrl.step(robot, q, target)
    ctx = _ctx(robot, q)
    _, J = fx.distances(ctx)
    lower = fx.bounds(ctx)[0]
    assert J[0] @ st.qd >= lower[0] - 1e-9
    free = TaskPriority(algorithm=algorithm).step(robot, q, target)
    assert J[0] @ free.qd < lower[0] - 1e-4  # without the fixture the bound would be crossed
    rcm = {r.name: r for r in st.tasks}["rcm"]
    assert rcm.residual < 1e-9
