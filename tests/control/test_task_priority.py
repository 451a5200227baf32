"""The task-priority controller on the bundled arm: reaching with the RCM held, strict
priority, algorithmic singularities, tasks scaled at a joint limit, reports and logs.

Independent references: the RCM drift and the limits are measured on the joint trajectory
with the batch FK; Jacobians come from ``robot.jacobian``; task velocities from the
document's twist (``twist_from_poses``); errors from ``pose_error`` of FK.
"""

from __future__ import annotations

import csv
import os

import numpy as np
import pytest

import rcmarm
from rcmarm.control import ResolvedRatesParams, TaskPriority
from rcmarm.control.controller import joint_bounds
from rcmarm.control.priority import PRIORITY_SOLVERS, Level, NullSpace, SingularityRobust
from rcmarm.control.tasks import (
    EndEffectorPose,
    JointLimitAvoidance,
    Manipulability,
    Posture,
    RcmPose,
    RcmStationary,
    Task,
)
from rcmarm.control.twist import twist_from_poses
from rcmarm.kinematics.se3 import pose_error
from rcmarm.sim import load_run, save_run, simulate
from rcmarm.sim.log import log_columns

N_TARGETS = int(os.environ.get("RCMARM_TP_TARGETS", "200"))
STRICT = ("nullspace", "robust", "sns", "hqp")
PRM = ResolvedRatesParams()
DRIFT_MAX = 1e-4  # [m]: 0.1 mm


# ---------------------------------------------------------------- helpers
def make_case(robot, rng, frac=0.1):
    """(q0, X_target): home with the Cartesian set-up perturbed (±frac of each range); the
    target is FK of q0 with the spherical joints moved (±frac of their range, 2π at most).
    Start and target share the RCM point: reachable with the RCM held."""
    arm = robot.arm
    span = np.minimum(robot.upper - robot.lower, 2 * np.pi)
    cart, sph = list(arm.cartesian), list(arm.spherical)
    q0 = robot.home.copy()
    q0[cart] += rng.uniform(-frac, frac, len(cart)) * span[cart]
    qt = q0.copy()
    qt[sph] += rng.uniform(-frac, frac, len(sph)) * span[sph]
    qt = np.clip(qt, robot.lower, robot.upper)
    return q0, robot.pose(qt, arm.eef_frame)


def near_target(robot, rng, q, delta=2e-3):
    """A target pose in the proportional zones of eqs. 17/19 (slow: no limit is active)."""
    return robot.pose(q + rng.uniform(-delta, delta, robot.n), robot.arm.eef_frame)


def run(robot, ctrl, q0, X, max_steps=6000):
    """Step from q0 to X. Returns (converged, Q (k+1, n), QD (k, n))."""
    ctrl.reset(robot, q0)
    q, Q, QD = q0.copy(), [q0.copy()], []
    for _ in range(max_steps):
        st = ctrl.step(robot, q, X)
        if st.status == "converged":
            return True, np.array(Q), np.array(QD).reshape(-1, robot.n)
        q = st.q
        Q.append(q)
        QD.append(st.qd)
    return False, np.array(Q), np.array(QD)


def check_run(robot, Q, QD, X, converged, strict_rcm=True):
    """The invariants of every run, measured independently of the controller."""
    arm = robot.arm
    p = robot.fk_batch(Q, arm.rcm_frame)[:, :3, 3]
    drift = float(np.linalg.norm(p - p[0], axis=1).max())
    if strict_rcm:
        assert drift < DRIFT_MAX, drift
    assert np.all(np.isfinite(Q))
    assert np.all(Q >= robot.lower - 1e-12) and np.all(Q <= robot.upper + 1e-12)
    if len(QD):
        assert np.all(np.abs(QD) <= robot.velocity_limit * (1 + 1e-9))
    if converged:
        e = pose_error(X, robot.pose(Q[-1], arm.eef_frame))
        assert np.linalg.norm(e[:3]) < PRM.p_eps and np.linalg.norm(e[3:]) < PRM.theta_eps
    return drift


def _reach(robot, n, seed, algorithm="sns"):
    rng = np.random.default_rng(seed)
    ctrl = TaskPriority(algorithm=algorithm)
    ok, worst = 0, 0.0
    for _ in range(n):
        q0, X = make_case(robot, rng)
        conv, Q, QD = run(robot, ctrl, q0, X)
        worst = max(worst, check_run(robot, Q, QD, X, conv, algorithm != "gradient"))
        ok += conv
    return ok, worst


# ---------------------------------------------------------------- reaching, RCM held
def test_default_stack_reaches_targets_and_holds_the_rcm(arm_v1):
    """Issue #4's measure: >= 200 reachable targets, >= 99 % reached, RCM drift < 0.1 mm at every
    step, no joint limit exceeded (check_run asserts the invariants on every run)."""
    ok, worst = _reach(arm_v1, N_TARGETS, 4)
    assert ok >= 0.99 * N_TARGETS, f"{ok}/{N_TARGETS} reached"
    assert worst < DRIFT_MAX


@pytest.mark.parametrize("algorithm", ["nullspace", "robust", "hqp", "gradient"])
def test_every_algorithm_reaches(arm_v1, algorithm):
    ok, _ = _reach(arm_v1, 2, 6, algorithm)
    assert ok == 2


def test_simulate_runs_it_and_logs_each_task(arm_v1, tmp_path):
    rng = np.random.default_rng(7)
    q0, X = make_case(arm_v1, rng)
    ctrl = TaskPriority()
    r = simulate(arm_v1, q0, X, controller=ctrl, max_time=4.0)
    assert r.converged and r.mode == "full"
    assert r.rcm_drift < DRIFT_MAX
    assert list(r.task_errors) == ["rcm", "pose", "limit_avoidance", "joint_limits"]
    assert r.task_errors["rcm"].shape == r.t.shape
    # met at every step (the last row is the converged step: no motion, residual = |t|)
    assert r.task_errors["rcm"][:-1].max() < 1e-9 and r.task_errors["pose"][:-1].max() < 1e-9
    assert r.task_errors["rcm"][-1] < 1e-5 and r.task_errors["pose"][-1] == 0.0
    assert r.task_errors["joint_limits"].max() == 0.0
    summary = save_run(r, tmp_path / "run")
    assert summary["max_task_residual"]["pose"] < 1e-9
    with open(summary["log"]) as f:
        rows = list(csv.DictReader(f))
    np.testing.assert_array_equal([float(x["task_limit_avoidance"]) for x in rows],
                                  r.task_errors["limit_avoidance"])
    _, arrays = load_run(tmp_path / "run")
    np.testing.assert_array_equal(arrays["task_pose"], r.task_errors["pose"])
    # resolved rates keep their log as it was
    rr = simulate(arm_v1, None, arm_v1.pose(arm_v1.home, "Link13"), mode="spherical")
    assert rr.task_errors == {} and not any(c.startswith("task_") for c in log_columns(rr))


def test_a_reused_controller_takes_each_runs_incision_point(arm_v1):
    """simulate() resets the controller: the RCM task holds the RCM where each run starts."""
    rng = np.random.default_rng(8)
    ctrl = TaskPriority()
    for _ in range(2):
        q0, X = make_case(arm_v1, rng)
        r = simulate(arm_v1, q0, X, controller=ctrl, max_time=4.0)
        assert r.converged and r.rcm_drift < DRIFT_MAX
        np.testing.assert_allclose(ctrl.incision_point, r.rcm[0], atol=1e-15)


def test_target_at_the_rcm_is_refused(arm_v1):
    X = arm_v1.pose(arm_v1.home, "Link13")
    X[:3, 3] = arm_v1.pose(arm_v1.home, "rcm")[:3, 3]
    with pytest.raises(rcmarm.ControlError, match="refused"):
        TaskPriority().check_target(arm_v1, arm_v1.home, X)
    assert simulate(arm_v1, None, X, controller=TaskPriority()).status == "refused"


# ---------------------------------------------------------------- strict priority
def _J_rcm(robot, q):
    return robot.jacobian(q, "rcm")[:3]


@pytest.mark.parametrize("algorithm", STRICT)
def test_lower_tasks_never_change_the_higher_ones(arm_v1, algorithm):
    rng = np.random.default_rng(9)
    lower_variants = [
        [],
        [Posture(gain=1.0)],
        [Posture(q_ref=arm_v1.home + 0.1, gain=0.5)],
        [Manipulability(gain=0.1)],
        [JointLimitAvoidance(gain=10.0)],
    ]
    if algorithm in ("sns", "hqp"):  # lower tasks strong enough to be slowed by the limits
        lower_variants += [[Posture(q_ref=arm_v1.home + 0.2, gain=5.0)],
                           [JointLimitAvoidance(gain=300.0)]]
    scaled = []
    for _ in range(4):
        q, _ = make_case(arm_v1, rng, 0.15)
        X = near_target(arm_v1, rng, q)
        t_pose = twist_from_poses(X, arm_v1.pose(q, "Link13"), PRM)[0]
        J_eef, J_rcm = arm_v1.jacobian(q, "Link13"), _J_rcm(arm_v1, q)
        ref = None
        for lower in lower_variants:
            ctrl = TaskPriority([RcmStationary(), EndEffectorPose(), *lower], algorithm)
            ctrl.reset(arm_v1, q)  # incision point = current RCM: t_rcm = 0
            st = ctrl.step(arm_v1, q, X)
            # compatible, and the two levels not slowed by a limit
            assert st.tasks[0].scale == st.tasks[1].scale == 1.0 and np.any(t_pose)
            np.testing.assert_allclose(J_rcm @ st.qd, 0.0, atol=1e-9)
            np.testing.assert_allclose(J_eef @ st.qd, t_pose, atol=1e-9)
            if ref is None:
                ref = (J_rcm @ st.qd, J_eef @ st.qd)
            np.testing.assert_allclose(J_rcm @ st.qd, ref[0], atol=1e-9)
            np.testing.assert_allclose(J_eef @ st.qd, ref[1], atol=1e-9)
            if lower:  # ... while the lower task does act
                assert st.tasks[2].rank == arm_v1.n - 9
                scaled.append(st.tasks[2].scale < 1.0)
    if algorithm in ("sns", "hqp"):
        assert any(scaled)  # the limits did slow a lower task somewhere


def test_the_augmented_gradient_method_is_not_strict(arm_v1):
    """Where the stacked tasks are compatible it meets both; the difference is at conflicts."""
    rng = np.random.default_rng(10)
    q0, X = make_case(arm_v1, rng, 0.15)
    ctrl = TaskPriority([RcmStationary(), EndEffectorPose(), Posture()], "gradient")
    ctrl.reset(arm_v1, q0)
    st = ctrl.step(arm_v1, q0, X)
    np.testing.assert_allclose(_J_rcm(arm_v1, q0) @ st.qd, 0.0, atol=1e-9)


def test_a_zero_gain_task_is_no_task_and_a_met_task_gives_no_motion(arm_v1):
    rng = np.random.default_rng(11)
    q0, X = make_case(arm_v1, rng)
    for algorithm in STRICT:
        a = TaskPriority([RcmStationary(), EndEffectorPose()], algorithm)
        b = TaskPriority([RcmStationary(), EndEffectorPose(), Posture(gain=0.0)], algorithm)
        a.reset(arm_v1, q0)
        b.reset(arm_v1, q0)
        np.testing.assert_allclose(a.step(arm_v1, q0, X).qd, b.step(arm_v1, q0, X).qd,
                                   atol=1e-12)
    ctrl = TaskPriority()
    X0 = arm_v1.pose(q0, "Link13")
    st = ctrl.step(arm_v1, q0, X0)
    assert st.status == "converged" and not np.any(st.qd)
    np.testing.assert_array_equal(st.q, q0)


# ---------------------------------------------------------------- algorithmic singularity
def _shaft_setup(robot, q, d):
    """RCM task (J1, 3 rows) and the velocity task of the point of the instrument shaft at
    distance d beyond the RCM (J2, 3 rows), both full rank; J2 P1 loses rank as d → 0: with
    the RCM held, a point at the incision cannot move sideways."""
    X = robot.fk(q)
    arm = robot.arm
    f_ins = int(robot.tree.moving_frame[robot.joint_names.index(
        robot.actuated_joint_names[arm.insertion])])
    z = X[f_ins, :3, :3] @ robot.tree.axis[f_ins]  # shaft direction, base frame
    p = X[arm.rcm_frame, :3, 3] + d * z
    local = X[f_ins, :3, :3].T @ (p - X[f_ins, :3, 3])
    J1 = robot.jacobian(q, "rcm")[:3]
    J2 = robot.jacobian(q, f_ins, local)[:3]
    side = np.cross(z, [0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.cross(z, [1.0, 0, 0])
    return J1, J2, 0.01 * side / np.linalg.norm(side), f_ins, local


def test_algorithmic_singularity_plain_blows_up_robust_stays_bounded(arm_v1):
    q = arm_v1.home
    rob = SingularityRobust()
    prods = []
    for d in (3e-2, 1e-2, 1e-3, 1e-4, 1e-5):
        J1, J2, v, *_ = _shaft_setup(arm_v1, q, d)
        assert np.linalg.matrix_rank(J1) == 3 and np.linalg.matrix_rank(J2) == 3
        lv = [Level("rcm", J1, np.zeros(3)), Level("shaft", J2, v)]
        ns = NullSpace().solve(lv)
        sigma = ns.levels[1].sigma_min
        P1 = np.eye(arm_v1.n) - np.linalg.pinv(J1) @ J1
        # independent: the projected Jacobian's smallest singular value
        assert sigma == pytest.approx(np.linalg.svd(J2 @ P1, compute_uv=False)[2], rel=1e-6)
        assert sigma < 2 * d + 1e-12  # σ ∝ d: the lateral motion needs ω ~ v/d
        prods.append(np.linalg.norm(ns.qd) * sigma)
        np.testing.assert_allclose(J1 @ ns.qd, 0.0, atol=1e-9 * max(1.0, np.abs(ns.qd).max()))
        qd = rob.solve(lv).qd
        assert np.linalg.norm(qd) <= np.linalg.norm(v) / PRM.sigma_damping * (1 + 1e-9)
        np.testing.assert_allclose(J1 @ qd, 0.0, atol=1e-9)  # the RCM still exact
    prods = np.array(prods)
    # the plain method: |q̇| grows like 1/σ (|q̇|·σ constant) down to σ ~ 1e-5
    assert np.linalg.norm(NullSpace().solve(lv).qd) > 100.0
    np.testing.assert_allclose(prods[1:], prods[-1], rtol=0.05)


class ShaftPoint(Task):
    """A test task (one class, error + Jacobian, as any task): move the shaft point at
    distance d beyond the RCM sideways at a given velocity."""

    type_name = "shaft_point"

    def __init__(self, f_ins, local, v):
        super().__init__(1.0)
        self.f_ins, self.local, self.v = f_ins, local, v

    def error(self, ctx):
        return np.zeros(3)

    def jacobian(self, ctx):
        X = ctx.X[self.f_ins]
        return ctx.jacobian(self.f_ins, X[:3, :3] @ self.local + X[:3, 3])[:3]

    def velocity(self, ctx):
        return self.v


@pytest.mark.parametrize("algorithm", ["sns", "robust", "hqp"])
def test_the_controller_stays_bounded_at_the_algorithmic_singularity(arm_v1, algorithm):
    q = arm_v1.home
    for d in (1e-2, 1e-4, 1e-6):
        _, _, v, f_ins, local = _shaft_setup(arm_v1, q, d)
        ctrl = TaskPriority([RcmStationary(), ShaftPoint(f_ins, local, v)], algorithm)
        ctrl.reset(arm_v1, q)
        st = ctrl.step(arm_v1, q, arm_v1.pose(q, "Link13"))
        assert np.all(np.isfinite(st.qd))
        assert np.all(np.abs(st.qd) <= arm_v1.velocity_limit * (1 + 1e-9))
        np.testing.assert_allclose(_J_rcm(arm_v1, q) @ st.qd, 0.0, atol=1e-9)


# ---------------------------------------------------------------- a task at a joint limit
def cosine(a, b):
    return float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))


@pytest.mark.parametrize("algorithm", ["sns", "hqp"])
def test_primary_task_at_a_joint_limit_is_scaled_not_distorted(arm_v1, algorithm):
    """RCM set-up move (rcm_pose, level 1) that needs the x joint, 20 µm from its limit."""
    q = arm_v1.home.copy()
    q[0] = arm_v1.upper[0] - 2e-5
    X_rcm = arm_v1.pose(q, "rcm")
    X_ref = X_rcm.copy()
    X_ref[:3, 3] += 0.01 * np.array([1.0, 1.0, 0.5])
    X_ref[:3, :3] = rcmarm.kinematics.so3.exp_so3([0.0, 0.0, 0.01]) @ X_rcm[:3, :3]
    ctrl = TaskPriority([RcmPose(target=X_ref), Posture()], algorithm)
    ctrl.reset(arm_v1, q)
    st = ctrl.step(arm_v1, q, arm_v1.pose(q, "Link13"))
    t = twist_from_poses(X_ref, X_rcm, PRM)[0]
    J = arm_v1.jacobian(q, "rcm")
    achieved = J @ st.qd
    rep = st.tasks[0]
    assert st.q[0] <= arm_v1.upper[0] + 1e-15 and arm_v1.within_limits(st.q)
    assert rep.scale < 1.0 and st.status == "limited"
    assert cosine(achieved, t) > 1 - 1e-9
    assert np.linalg.norm(achieved) / np.linalg.norm(t) == pytest.approx(rep.scale, rel=1e-6)
    # the x joint used exactly the room it had (it stops at its limit)
    assert st.q[0] == pytest.approx(arm_v1.upper[0], abs=1e-12)
    # clipping the unconstrained solution instead would bend the direction
    free = NullSpace().solve([Level("rcm_pose", J, t)]).qd
    clipped = np.clip(free, -np.inf, (arm_v1.upper - q) / PRM.dt)
    assert cosine(J @ clipped, t) < 1 - 1e-6


@pytest.mark.parametrize("algorithm", ["sns", "hqp"])
def test_secondary_task_at_the_insertion_limit_keeps_the_rcm(arm_v1, algorithm):
    """Pulling the tip out along the shaft at the minimum insertion depth: the RCM (level 1)
    is exact, the pose (level 2) is slowed with its direction kept."""
    q = arm_v1.home.copy()
    lo, _ = joint_bounds(arm_v1, q, arm_v1.fk(q), PRM)
    q[arm_v1.arm.insertion] = lo[arm_v1.arm.insertion] + 2e-6  # 2 µm above the depth limit
    lo, _ = joint_bounds(arm_v1, q, arm_v1.fk(q), PRM)
    X = arm_v1.fk(q)
    z = X[arm_v1.arm.rcm_frame, :3, 3] - X[arm_v1.arm.eef_frame, :3, 3]
    X_ref = X[arm_v1.arm.eef_frame].copy()
    X_ref[:3, 3] += 0.01 * z / np.linalg.norm(z)  # 1 cm out along the shaft
    ctrl = TaskPriority([RcmStationary(), EndEffectorPose(), Posture()], algorithm)
    ctrl.reset(arm_v1, q)
    st = ctrl.step(arm_v1, q, X_ref)
    t = twist_from_poses(X_ref, X[arm_v1.arm.eef_frame], PRM)[0]
    np.testing.assert_allclose(_J_rcm(arm_v1, q) @ st.qd, 0.0, atol=1e-9)
    achieved = arm_v1.jacobian(q, "Link13") @ st.qd
    assert st.tasks[1].scale < 0.1 and cosine(achieved, t) > 1 - 1e-9
    assert st.q[arm_v1.arm.insertion] >= lo[arm_v1.arm.insertion] - 1e-12


def test_fast_demands_respect_the_velocity_limits(arm_v1):
    prm = ResolvedRatesParams(v_max=2.0, w_max=20.0, n_t=1.0, n_r=1.0)
    rng = np.random.default_rng(12)
    q0, X = make_case(arm_v1, rng, 0.15)
    for algorithm in PRIORITY_SOLVERS:
        ctrl = TaskPriority(algorithm=algorithm, params=prm)
        ctrl.reset(arm_v1, q0)
        st = ctrl.step(arm_v1, q0, X)
        assert np.all(np.abs(st.qd) <= arm_v1.velocity_limit * (1 + 1e-9))
        assert st.scale < 1.0 and st.status == "limited"
        if algorithm in ("sns", "hqp"):  # the pose slowed, its direction kept
            t = twist_from_poses(X, arm_v1.pose(q0, "Link13"), prm)[0]
            assert cosine(arm_v1.jacobian(q0, "Link13") @ st.qd, t) > 1 - 1e-9


# ---------------------------------------------------------------- the step's report
def test_step_result_reports(arm_v1):
    rng = np.random.default_rng(13)
    q0, _ = make_case(arm_v1, rng)
    X = near_target(arm_v1, rng, q0)
    ctrl = TaskPriority()
    ctrl.reset(arm_v1, q0)
    st = ctrl.step(arm_v1, q0, X)
    Xe = arm_v1.pose(q0, "Link13")
    t, p_e, rv = twist_from_poses(X, Xe, PRM)
    # the compiled step (the default) computes the twist in C: equal to rounding
    np.testing.assert_allclose(st.twist, t, rtol=0, atol=1e-15)
    assert st.position_error == pytest.approx(np.linalg.norm(p_e), abs=1e-15)
    assert st.orientation_error == pytest.approx(np.linalg.norm(rv), abs=1e-15)
    J_rcm = _J_rcm(arm_v1, q0)
    P = np.eye(arm_v1.n) - np.linalg.pinv(J_rcm) @ J_rcm
    smin = np.linalg.svd(arm_v1.jacobian(q0, "Link13") @ P, compute_uv=False)[5]
    assert st.sigma_min == pytest.approx(smin, rel=1e-9)
    names = [r.name for r in st.tasks]
    assert names == ["rcm", "pose", "limit_avoidance", "joint_limits"]
    rep = dict(zip(names, st.tasks, strict=True))
    assert rep["pose"].residual == pytest.approx(
        np.linalg.norm(arm_v1.jacobian(q0, "Link13") @ st.qd - t), abs=1e-12)
    assert rep["rcm"].rank == 3 and rep["pose"].rank == 6
    assert rep["limit_avoidance"].rank == arm_v1.n - 9
    assert all(r.scale == 1.0 for r in st.tasks) and st.status == "moving"
    np.testing.assert_allclose(st.q, q0 + st.qd * PRM.dt, atol=1e-15)
