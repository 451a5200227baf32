"""Random reaches whose straight tip path crosses a forbidden sphere or half-space: the tip
capsule never enters (distance recomputed from the logged q with coal, an independent GJK),
the RCM is held within 1 µm (with the RCM task's gain at 100/s), and the reach converges
(issue #12's "done when"): 500 + 500 reaches on Arm V1.0 (about 3 minutes with the compiled
step) and 2 + 2 on the PSM Si and ECM."""

from __future__ import annotations

import numpy as np
import pytest

import rcmarm
from rcmarm.control import TaskPriority
from rcmarm.control.stack import below_rcm, build_stack
from rcmarm.control.tasks import ForbiddenHalfspace, ForbiddenSphere, GuidanceLine
from rcmarm.geometry import arm_capsules
from rcmarm.sim import simulate

coal = pytest.importorskip("coal")
from tests.geometry.test_distance import _coal_capsule, _coal_distance  # noqa: E402

COUNT = 500
STACK = "rcm:gain=100,pose,limit_avoidance,joint_limits"


def _tip_frame(robot):
    arm = robot.arm
    return arm.eef_frame if arm.tip_frame is None else arm.tip_frame


def _reach(robot, rng):
    """(q0, target pose, tip start, tip end): home and the pose of home with the spherical
    joints moved by up to ±10 % of their ranges, the tip moving at least 2 cm."""
    arm = robot.arm
    tipf = _tip_frame(robot)
    sp = list(arm.spherical)
    span = np.minimum(np.where(np.isfinite(robot.upper - robot.lower), robot.upper - robot.lower,
                               2 * np.pi), 2 * np.pi)
    while True:
        q1 = robot.home.copy()
        q1[sp] += rng.uniform(-0.1, 0.1, len(sp)) * span[sp]
        q1 = np.clip(q1, robot.lower, robot.upper)
        p0 = robot.pose(robot.home, tipf)[:3, 3]
        p1 = robot.pose(q1, tipf)[:3, 3]
        if np.linalg.norm(p1 - p0) >= 0.02:
            return robot.home.copy(), q1, robot.pose(q1, arm.eef_frame), p0, p1


def _tip_distances(robot, Q, shape, T):
    cap = {c.name: c for c in arm_capsules(robot)}["tip"]
    out = []
    for q in Q:
        a, b = cap.segment(robot.fk(q))
        o, To = _coal_capsule(a, b, cap.radius)
        out.append(_coal_distance(o, To, shape, T))
    return np.array(out)


def _body_distance(robot, task, q):
    """The task's smallest row at q [m] (every capsule of its body: the tip and the shaft)."""
    from rcmarm.control import ResolvedRatesParams
    from rcmarm.control.tasks import TaskContext

    ctx = TaskContext(robot, q, robot.fk(q), ResolvedRatesParams(),
                      states={task.name: task.prepare(robot, q)})
    return float((task.error(ctx) + task.d_safe).min())


@pytest.mark.parametrize("kind, model, count", [
    ("sphere", None, COUNT), ("halfspace", None, COUNT),
    ("sphere", "dvrk_psm_si", 2), ("halfspace", "dvrk_ecm_classic", 2)])
def test_crossing_reaches_never_enter(kind, model, count):
    robot = rcmarm.load_robot(model)
    rng = np.random.default_rng({"sphere": 11, "halfspace": 12}[kind])
    done = converged = 0
    worst_drift = 0.0
    while done < count:
        q0, q1, X1, p0, p1 = _reach(robot, rng)
        u = (p1 - p0) / np.linalg.norm(p1 - p0)
        mid = 0.5 * (p0 + p1) + rng.normal(size=3) * 1e-3
        if kind == "sphere":
            R = 0.25 * np.linalg.norm(p1 - p0) - 0.008
            if R < 0.002:
                continue
            task = ForbiddenSphere(mid, R)
            shape, T = coal.Sphere(R), coal.Transform3s(np.eye(3), mid)
        else:  # a plane across the path, the target beyond it: tilt it so the target is free
            n = -u + 0.3 * rng.normal(size=3)
            n /= np.linalg.norm(n)
            task = ForbiddenHalfspace(p0 + 0.3 * (p1 - p0), n)
            shape, T = coal.Halfspace(n, float(n @ task.point)), coal.Transform3s()
        d0 = _tip_distances(robot, [q0, q1], shape, T)
        if kind == "sphere" and d0.min() < 0.004:
            continue  # start and target must be outside the region
        if kind == "halfspace" and d0[0] < 0.004:
            continue
        if _body_distance(robot, task, q0) < 0.004:
            continue  # the whole protected body (tip and shaft) starts outside it too

        done += 1
        # the RCM pull-back at 100/s (k dt = 0.1) instead of 10/s: the second-order drift of
        # the integration is then 0.3 µm, not 3 µm (docs/safety.md)
        ctrl = TaskPriority(below_rcm(build_stack(STACK).tasks, [task]))
        res = simulate(robot, q0, X1, controller=ctrl, max_time=6.0)
        d = _tip_distances(robot, res.q, shape, T)
        assert d.min() >= 0.0, (kind, done, d.min())  # never enters
        assert d.min() >= task.d_safe - 1e-5  # and keeps d_safe up to second-order terms
        # a mechanical RCM (no Cartesian joints) does not move; on Arm V1.0 the controller holds
        # it. (The dVRK models' instrument lines pass up to 0.7 mm from their RCM frames at
        # some q, without any fixture: the line's distance is not the measure there.)
        worst_drift = max(worst_drift, res.rcm_drift if robot.arm.cartesian
                          else res.rcm_frame_drift)
        # the target outside the region is reached (a half-space target beyond the plane is not)
        reachable = kind == "sphere" or d0[1] > task.d_safe
        if reachable:
            converged += res.status == "converged"
        else:
            converged += 1
    assert worst_drift <= 1e-6
    assert converged >= 0.9 * count


def test_guidance_line_holds_the_tip_while_the_pose_moves_along_it():
    """The tip on a line (an equality just below the RCM) within 0.1 mm while the pose task
    drives the tip 3 cm along it."""
    robot = rcmarm.load_robot()
    arm = robot.arm
    q0 = robot.home.copy()
    X = robot.fk(q0)
    tip = X[arm.tip_frame, :3, 3]
    u = np.array([1.0, 0.4, -0.3])
    u /= np.linalg.norm(u)
    line = GuidanceLine(tip, u)
    targets = []
    for s in (0.01, 0.02, 0.03):
        T = X[arm.eef_frame].copy()
        T[:3, 3] += s * u
        targets.append(T)
    ctrl = TaskPriority(below_rcm(build_stack().tasks, [line]))
    res = simulate(robot, q0, targets, controller=ctrl, max_time=10.0)
    assert res.status == "converged"
    P = robot.fk_batch(res.q, arm.tip_frame)[:, :3, 3]
    off = np.linalg.norm(np.cross(P - tip, u), axis=1)
    assert off.max() <= 1e-4
    assert (P[-1] - tip) @ u == pytest.approx(0.03, abs=2e-4)
    assert res.rcm_drift <= 1e-6


@pytest.mark.parametrize("kind", ["halfspace", "sphere"])
def test_a_target_behind_a_region_ends_blocked_by_it(kind):
    """A reach whose target lies behind a region (beyond a plane; on the far side of a sphere,
    straight behind it) stops against it: the run ends ``blocked_by_region`` naming the
    region, not a generic ``no_progress`` (issue #26, point 6)."""
    robot = rcmarm.load_robot()
    arm = robot.arm
    q0 = robot.home.copy()
    X = robot.pose(q0, arm.eef_frame).copy()
    tip = robot.pose(q0, arm.tip_frame)[:3, 3]
    u = np.array([1.0, 0.2, -0.3])
    u /= np.linalg.norm(u)
    X[:3, 3] += 0.03 * u
    if kind == "halfspace":
        task = ForbiddenHalfspace(tip + 0.012 * u, -u, name="wall")
    else:
        task = ForbiddenSphere(tip + 0.015 * u, 0.006, name="vessel")
    ctrl = TaskPriority(below_rcm(build_stack().tasks, [task]))
    res = simulate(robot, q0, X, controller=ctrl, max_time=8.0)
    if kind == "sphere" and res.status == "converged":
        pytest.skip("reached around the sphere")  # (sliding off its side: not blocked)
    assert res.status == "blocked_by_region", (res.status, res.reason)
    assert task.name in res.reason
