"""Tasks of the task-priority stack: every Jacobian against finite differences of FK, the
objectives' gradients against finite differences of their criteria, bounds, the registry."""

from __future__ import annotations

import numpy as np
import pytest

import rcmarm
from helpers import fd_jacobian, fd_point_jacobian
from rcmarm.control import ResolvedRatesParams, TaskPriority, build_stack
from rcmarm.control.tasks import (
    TASKS,
    EndEffectorOrientation,
    EndEffectorPose,
    EndEffectorPosition,
    JointLimitAvoidance,
    JointLimits,
    Manipulability,
    Posture,
    RcmPose,
    RcmStationary,
    TaskContext,
    frame_jacobian,
)
from rcmarm.control.tasks.joint_limit_avoidance import limit_distance
from rcmarm.control.tasks.manipulability import jacobian_derivative, manipulability_gradient

FD_TOL = 1e-7
PRM = ResolvedRatesParams()


def near_home(robot, rng, frac=0.15):
    span = np.minimum(robot.upper - robot.lower, 2 * np.pi)
    return np.clip(robot.home + rng.uniform(-frac, frac, robot.n) * span, robot.lower,
                   robot.upper)


def ctx_at(robot, q, X_ref=None, states=None):
    return TaskContext(robot, q, robot.fk(q), PRM, X_ref, states=states)


# ---------------------------------------------------------------- the Jacobian kernel
def test_frame_jacobian_matches_fd_of_fk_every_frame_and_a_point(arm_model, rng):
    for _ in range(4):
        q = near_home(arm_model, rng)
        X = arm_model.fk(q)
        for f, name in enumerate(arm_model.frame_names):
            Jfd = fd_point_jacobian(arm_model, name, q)
            np.testing.assert_allclose(frame_jacobian(arm_model, X, f), Jfd, atol=FD_TOL)
        pt = rng.normal(size=3) * 0.05
        f = arm_model.arm.eef_frame
        p = X[f, :3, :3] @ pt + X[f, :3, 3]
        Jfd = fd_point_jacobian(arm_model, arm_model.frame_names[f], q, pt)
        np.testing.assert_allclose(frame_jacobian(arm_model, X, f, p), Jfd, atol=FD_TOL)


def test_context_caches_one_jacobian_per_frame(arm_v1):
    ctx = ctx_at(arm_v1, arm_v1.home)
    J1 = ctx.jacobian(arm_v1.arm.eef_frame)
    assert ctx.jacobian(arm_v1.arm.eef_frame) is J1
    with pytest.raises(ValueError):
        J1[0, 0] = 1.0  # read-only: a task cannot corrupt another's Jacobian


# ---------------------------------------------------------------- task Jacobians vs FD
def _tasks(robot, q_ref):
    """Equality tasks whose error has J as its exact derivative, each with a fixed target
    equal to the current pose (where d log(R R_refᵀ) = ω exactly)."""
    X = robot.fk(q_ref)
    arm = robot.arm
    return [
        EndEffectorPose(target=X[arm.eef_frame]),
        EndEffectorPose(frame="tip", target=X[arm.tip_frame]),
        EndEffectorPosition(point=[0.01, -0.02, 0.03], target=[0.0, 0.0, 0.0]),
        EndEffectorOrientation(target=X[arm.eef_frame]),
        RcmStationary(point=X[arm.rcm_frame, :3, 3]),
        RcmPose(target=X[arm.rcm_frame]),
        Posture(q_ref=q_ref, joints=["Joint6", "Joint10"]),
        Posture(q_ref=q_ref),
    ]


def test_every_task_jacobian_is_the_derivative_of_its_error(arm_v1, rng):
    for _ in range(3):
        q = near_home(arm_v1, rng)
        for task in _tasks(arm_v1, q):
            state = {task.name: task.prepare(arm_v1, q)}
            J = task.jacobian(ctx_at(arm_v1, q, states=state))
            Jfd = np.zeros_like(J)
            h = 1e-6
            for i in range(arm_v1.n):
                dq = np.zeros(arm_v1.n)
                dq[i] = h
                ep = task.error(ctx_at(arm_v1, q + dq, states=state))
                em = task.error(ctx_at(arm_v1, q - dq, states=state))
                Jfd[:, i] = (ep - em) / (2 * h)
            np.testing.assert_allclose(J, Jfd, atol=FD_TOL, err_msg=repr(task))


def test_rcm_task_moves_only_with_the_cartesian_joints(arm_v1, rng):
    # On a true RCM arm the spherical joints do not move the RCM point (the RCM property).
    q = near_home(arm_v1, rng)
    t = RcmStationary()
    J = t.jacobian(ctx_at(arm_v1, q))
    assert J.shape == (3, arm_v1.n)
    assert np.abs(J[:, list(arm_v1.arm.spherical)]).max() < 1e-12
    assert np.linalg.matrix_rank(J) == 3
    np.testing.assert_allclose(J, fd_jacobian(lambda qq: arm_v1.pose(qq, "rcm"), q)[:3],
                               atol=FD_TOL)


def test_pose_task_velocity_is_the_documents_twist(arm_v1, rng):
    from rcmarm.control.twist import twist_from_poses

    q = near_home(arm_v1, rng)
    X_ref = arm_v1.pose(near_home(arm_v1, rng), "Link13")
    ctx = ctx_at(arm_v1, q, X_ref)
    t = EndEffectorPose().velocity(ctx)
    np.testing.assert_array_equal(t, twist_from_poses(X_ref, arm_v1.pose(q, "Link13"), PRM)[0])
    assert np.linalg.norm(t[:3]) <= PRM.v_max * (1 + 1e-12)
    # position/orientation tasks are its two halves
    np.testing.assert_allclose(EndEffectorPosition().velocity(ctx), t[:3], atol=1e-15)
    np.testing.assert_allclose(EndEffectorOrientation().velocity(ctx), t[3:], atol=1e-15)


def test_rcm_correction_pulls_back_to_the_incision_point(arm_v1):
    q = arm_v1.home
    p0 = arm_v1.pose(q, "rcm")[:3, 3] + np.array([1e-4, 0.0, -2e-4])
    t = RcmStationary(point=p0, gain=20.0)
    v = t.velocity(ctx_at(arm_v1, q))
    np.testing.assert_allclose(v, 20.0 * (p0 - arm_v1.pose(q, "rcm")[:3, 3]), atol=1e-15)
    # without a given point, the run's state is the RCM point of the start
    t2 = RcmStationary()
    q1 = q.copy()
    q1[0] += 0.05
    p1 = t2.prepare(arm_v1, q1)
    np.testing.assert_allclose(p1, arm_v1.pose(q1, "rcm")[:3, 3], atol=1e-15)
    assert not np.any(t2.velocity(ctx_at(arm_v1, q1, states={"rcm": p1})))
    q2 = q1.copy()
    q2[1] += 0.01  # the arm moved: the task pulls back to the run's incision point
    v = t2.velocity(ctx_at(arm_v1, q2, states={"rcm": p1}))
    np.testing.assert_allclose(v, t2.gain * (p1 - arm_v1.pose(q2, "rcm")[:3, 3]), atol=1e-15)
    assert np.linalg.norm(v) > 1e-3


# ---------------------------------------------------------------- objectives
def test_limit_distance_gradient_vs_fd(arm_v1, rng):
    lo, hi = np.asarray(arm_v1.lower), np.asarray(arm_v1.upper)
    q = near_home(arm_v1, rng, 0.4)
    w, g = limit_distance(q, lo, hi)
    h = 1e-6
    gfd = np.array([(limit_distance(q + h * e, lo, hi)[0] - limit_distance(q - h * e, lo, hi)[0])
                    / (2 * h) for e in np.eye(arm_v1.n)])
    np.testing.assert_allclose(g, gfd, atol=1e-9)
    assert w <= 0.0 and limit_distance(0.5 * (lo + hi), lo, hi)[0] == 0.0
    # the objective's velocity climbs it: t = gain ∇w
    task = JointLimitAvoidance(gain=3.0)
    np.testing.assert_allclose(task.velocity(ctx_at(arm_v1, q)), 3.0 * g, atol=1e-15)


def test_jacobian_derivative_vs_fd(arm_model, rng):
    for _ in range(3):
        q = near_home(arm_model, rng)
        f = arm_model.arm.eef_frame
        dJ = jacobian_derivative(arm_model, arm_model.fk(q), f)
        h = 1e-6
        for a in range(arm_model.n):
            dq = np.zeros(arm_model.n)
            dq[a] = h
            fd = (arm_model.jacobian(q + dq, f) - arm_model.jacobian(q - dq, f)) / (2 * h)
            np.testing.assert_allclose(dJ[a], fd, atol=FD_TOL)


def test_manipulability_gradient_vs_fd(arm_v1, rng):
    def w(q):
        J = arm_v1.jacobian(q, "Link13")
        return float(np.sqrt(np.linalg.det(J @ J.T)))

    for _ in range(3):
        q = near_home(arm_v1, rng)
        task = Manipulability(gain=2.0)
        val, g = task.value(ctx_at(arm_v1, q))
        assert abs(val - w(q)) < 1e-12
        h = 1e-6
        gfd = np.array([(w(q + h * e) - w(q - h * e)) / (2 * h) for e in np.eye(arm_v1.n)])
        np.testing.assert_allclose(g, gfd, atol=1e-7)
        np.testing.assert_allclose(task.velocity(ctx_at(arm_v1, q)), 2.0 * g, atol=1e-15)
    # at a singular Jacobian the gradient is zero rather than NaN
    J = np.zeros((6, 11))
    assert manipulability_gradient(J, np.zeros((11, 6, 11)))[1].tolist() == [0.0] * 11


# ---------------------------------------------------------------- joint limits
def test_joint_limit_bounds_keep_q_inside_after_integration(arm_v1, rng):
    jl = JointLimits()
    for _ in range(20):
        q = rng.uniform(arm_v1.lower, arm_v1.upper)
        ctx = ctx_at(arm_v1, q)
        lb, ub = jl.bounds(ctx)
        assert np.all(lb <= 0.0) and np.all(ub >= 0.0)
        assert np.all(ub <= arm_v1.velocity_limit) and np.all(lb >= -arm_v1.velocity_limit)
        for qd in (lb, ub):
            qn = q + qd * PRM.dt
            assert np.all(qn >= arm_v1.lower - 1e-12) and np.all(qn <= arm_v1.upper + 1e-12)
    q = np.asarray(arm_v1.upper) - 1e-5  # 10 µm / µrad from every upper limit
    lb, ub = jl.bounds(ctx_at(arm_v1, q))
    np.testing.assert_allclose(ub, 1e-5 / PRM.dt, rtol=1e-6)
    # outside the range: may come back, not go further out
    q = np.asarray(arm_v1.upper) + 0.01
    lb, ub = jl.bounds(ctx_at(arm_v1, q))
    assert np.all(ub == 0.0) and np.all(lb < 0.0)
    # a margin and a gain tighten the bounds
    q = arm_v1.home
    lb2, ub2 = JointLimits(gain=0.5, margin=0.01, velocity_scale=0.5).bounds(ctx_at(arm_v1, q))
    lb1, ub1 = jl.bounds(ctx_at(arm_v1, q))
    assert np.all(ub2 <= ub1) and np.all(lb2 >= lb1)
    np.testing.assert_allclose(ub2, 0.5 * np.asarray(arm_v1.velocity_limit))


@pytest.mark.parametrize("kwargs", [{"gain": 0.0}, {"gain": 1.5}, {"margin": -1.0},
                                    {"velocity_scale": 0.0}, {"gain": float("nan")}])
def test_joint_limits_reject_bad_parameters(kwargs):
    with pytest.raises(rcmarm.ControlError):
        JointLimits(**kwargs)


# ---------------------------------------------------------------- registry and parsing
def test_registry_has_one_class_per_name():
    assert set(TASKS) == {"pose", "position", "orientation", "rcm", "rcm_pose", "joint_limits",
                          "posture", "manipulability", "limit_avoidance",
                          # the safety tasks (docs/safety.md)
                          "forbidden_halfspace", "forbidden_sphere", "forbidden_capsule",
                          "forbidden_convex", "forbidden_mesh", "guidance_line", "guidance_plane",
                          "guidance_cone", "guidance_mesh",
                          "workspace_box", "workspace_ellipsoid", "arm_avoidance"}
    for name, cls in TASKS.items():
        assert cls.type_name == name
    assert len({cls.__module__ for cls in TASKS.values()}) == len(TASKS)  # one file each


def test_build_stack_string_and_table():
    s = build_stack("rcm:gain=20,pose,posture:gain=2", algorithm="hqp")
    assert [t.name for t in s.tasks] == ["rcm", "pose", "posture"]
    assert s.algorithm == "hqp" and s.tasks[0].gain == 20.0 and s.tasks[2].gain == 2.0
    tbl = {"algorithm": "robust", "options": {"form": "chiaverini"},
           "tasks": [{"type": "rcm"}, {"type": "pose"}, {"type": "posture", "gain": 1.0,
                                                         "name": "home"}, "posture"]}
    s = build_stack(tbl)
    assert s.algorithm == "robust" and s.options == {"form": "chiaverini"}
    assert [t.name for t in s.tasks] == ["rcm", "pose", "home", "posture"]
    assert build_stack("posture,posture").tasks[1].name == "posture_2"
    ctrl = TaskPriority.from_spec(tbl)
    assert ctrl.solver.form == "chiaverini"
    assert [t.name for t in ctrl.tasks][-1] == "joint_limits"  # the limits always hold


def test_build_stack_from_a_toml_file(tmp_path):
    import tomllib

    p = tmp_path / "stack.toml"
    p.write_text('algorithm = "sns"\ntasks = [{type = "rcm"}, {type = "pose"}, '
                 '{type = "posture", gain = 1.0}]\n')
    s = build_stack(tomllib.loads(p.read_text()))
    assert [type(t).__name__ for t in s.tasks] == ["RcmStationary", "EndEffectorPose", "Posture"]
    s2 = build_stack(str(p), algorithm="hqp")  # or the file's path
    assert [t.name for t in s2.tasks] == [t.name for t in s.tasks] and s2.algorithm == "hqp"
    with pytest.raises(rcmarm.ControlError, match="not found"):
        build_stack(tmp_path / "missing.toml")
    (tmp_path / "bad.toml").write_text("tasks = [")
    with pytest.raises(rcmarm.ControlError, match="malformed"):
        build_stack(tmp_path / "bad.toml")


@pytest.mark.parametrize("spec, words", [
    ("rcm,poses", ["poses", "pose", "posture", "rcm_pose"]),
    ({"tasks": [{"type": "nope"}]}, ["nope", "limit_avoidance"]),
    ("posture:gian=2", ["gian", "gain", "q_ref"]),
    ({"tasks": ["pose"], "algo": "sns"}, ["algo", "algorithm", "tasks"]),
    ({"tasks": ["pose"], "algorithm": "qp"}, ["qp", "sns", "hqp", "nullspace", "robust"]),
    ({"tasks": ["pose"], "options": {"foo": 1}}, ["foo", "sigma0"]),
    ("", ["empty"]),
    ("posture:gain", ["key=value"]),
])
def test_unknown_names_list_the_valid_ones(spec, words):
    with pytest.raises(rcmarm.ControlError) as e:
        build_stack(spec)
    for w in words:
        assert w in str(e.value)


def test_controller_rejects_bad_stacks():
    with pytest.raises(rcmarm.ControlError, match="unique"):
        TaskPriority([Posture(), Posture()])
    with pytest.raises(rcmarm.ControlError, match="sns"):
        TaskPriority(algorithm="fastest")
    with pytest.raises(rcmarm.ControlError, match="equality"):
        TaskPriority([JointLimits()])
    with pytest.raises(rcmarm.FrameNotFoundError, match="Link13"):
        TaskPriority([EndEffectorPose(frame="nope")]).reset(rcmarm.load_robot())


def test_repr_shows_what_matters():
    assert repr(RcmStationary(gain=5.0)) == "RcmStationary(gain=5.0)"
    assert repr(Posture(gain=2.0, name="home")) == "Posture(gain=2.0, name='home')"
    assert "sns" in repr(TaskPriority()).lower() or "Saturation" in repr(TaskPriority())
