"""The compiled task-priority step (``rcmarm.control.compiled``, ``rcmarm._core.StackStep``)
against ``TaskPriority._step_reference`` for the default stack (rcm > pose > limit_avoidance,
joint_limits at every level) with the sns algorithm, in depth; tests/control/test_compiled_stack.py
covers the other stacks.

Many random (q, target, incision point) triples on the bundled arm and the PSM: near home, at
random, joints at and near their limits (saturation, task scaling), near-singular configurations
(damping), converged targets, the slow-down zones and saturated speeds, RCM drift to correct, and
non-default task and solver parameters. In every sample the same status, ranks and blocked joints
(no ties: sns makes its decisions with tolerances that rounding noise cannot cross, and returns
the rounding of an exact 0 as 0); q_next to 1e-13, q̇, the twist and every task's residual, scale,
σ_min and damping to 1e-10. Observed: q_next ≤ 5e-16, q̇ ≤ 1.3e-13, reports ≤ 2.1e-13; without
damping (plain pseudo-inverses near singularities) q̇ ≤ 4.4e-11. Also: the SVD kernel, the backend
selection and rebuilding, errors, the report objects and whole simulations.
"""

from __future__ import annotations

import copy
import dataclasses
import pickle
import zlib
from collections import Counter

import numpy as np
import pytest

import rcmarm
from helpers import random_q
from rcmarm import _core
from rcmarm.control import ResolvedRatesParams, TaskPriority
from rcmarm.control.compiled import CompiledStack, compile_stack
from rcmarm.control.controller import joint_bounds
from rcmarm.control.priority import SaturationInNullSpace
from rcmarm.control.task_priority import TaskReport
from rcmarm.control.tasks import (
    EndEffectorPose,
    JointLimitAvoidance,
    JointLimits,
    Posture,
    RcmStationary,
)
from rcmarm.kinematics.so3 import exp_so3
from rcmarm.sim import simulate

TOL = 1e-10  # rates, residuals, scales, σ_min, damping
TOL_Q = 1e-13  # q_next = q + q̇ Δt


# ---------------------------------------------------------------- fast == reference
def _decisions(st) -> tuple:
    return st.status, st.blocked, tuple((r.name, r.type, r.rank) for r in st.tasks)


def _check_close(a, b, where) -> None:
    """The same decisions (status, blocked joints, ranks) and the same values."""
    assert _decisions(a) == _decisions(b), (where, a, b)
    assert np.abs(a.q - b.q).max() <= TOL_Q, where
    assert np.abs(a.qd - b.qd).max() <= TOL and np.abs(a.twist - b.twist).max() <= TOL, where
    for x, y in zip(a.tasks, b.tasks, strict=True):
        for f in ("residual", "scale", "sigma_min", "damping"):
            assert abs(getattr(x, f) - getattr(y, f)) <= TOL, (where, f, x, y)
    assert abs(a.scale - b.scale) <= TOL and abs(a.damping - b.damping) <= TOL, where
    assert abs(a.position_error - b.position_error) <= 1e-14, where
    assert abs(a.orientation_error - b.orientation_error) <= 1e-14, where
    # σ_min: the reference takes it from eigenvalues of the Gram matrix (σ² to ~1e-16)
    assert abs(a.sigma_min ** 2 - b.sigma_min ** 2) <= 1e-14, where


def compare(robot, ctrl, kern, q, X, q0, seen: Counter):
    """One step both ways, the run started at q0 (its RCM point is the incision point): the
    compiled step (``kern``, given the run's state) and the numpy reference."""
    ctrl.reset(robot, q0)
    for k, t in enumerate(ctrl.tasks):
        kern.set_state(k, ctrl.incision_point if isinstance(t, RcmStationary) else None)
    a = kern.step(q, X)
    b = ctrl._step_reference(robot, q, X)
    _check_close(a, b, (q.tolist(), X.tolist(), q0.tolist()))
    seen[b.status] += 1
    seen["blocked"] += bool(b.blocked)
    seen["damped"] += b.damping > 0
    for i, r in enumerate(b.tasks[:3]):
        seen[f"scaled{i}"] += r.scale < 1.0
    return a, b


def _target(robot, q, rng, kind: int):
    X = robot.pose(q, robot.arm.eef_frame)
    Xr = X.copy()
    if kind == 0:  # there: converged
        return Xr
    if kind == 1:  # inside p_eps and theta_eps: converged
        Xr[:3, 3] += rng.normal(size=3) * 1e-6
        Xr[:3, :3] = exp_so3(rng.normal(size=3) * 1e-5) @ X[:3, :3]
        return Xr
    big = kind == 2  # saturated speeds, or the slow-down zones
    Xr[:3, 3] += rng.normal(size=3) * (0.05 if big else 1e-3)
    Xr[:3, :3] = exp_so3(rng.normal(size=3) * (0.8 if big else 0.02)) @ X[:3, :3]
    return Xr


def _sample(robot, rng, i: int):
    """(q, X_ref, q at which the incision point is taken)."""
    arm = robot.arm
    if i % 2:
        q = random_q(robot, rng)
    else:  # near home
        q = np.clip(robot.home + rng.uniform(-0.1, 0.1, robot.n)
                    * np.minimum(robot.upper - robot.lower, 2 * np.pi), robot.lower, robot.upper)
    if i % 3 == 0:  # joints at their limits
        for j in rng.integers(robot.n, size=rng.integers(1, 5)):
            q[j] = robot.lower[j] if rng.random() < 0.5 else robot.upper[j]
    if i % 5 == 0:  # near a limit
        j = rng.integers(robot.n)
        q[j] = robot.upper[j] - 10 ** rng.uniform(-7, -2)
    if i % 4 == 0:  # aligned axes
        q[rng.integers(robot.n, size=2)] = 0.0
    if i % 7 == 0:  # near the wrist and pitch singularities
        sing = [arm.pitch, *arm.wrist]
        q[sing] = rng.choice([0.0, 1e-4, 1e-2], size=len(sing))
    q = np.clip(q, robot.lower, robot.upper)
    X = _target(robot, q, rng, i % 4 if i % 5 else 2 + i % 2)
    q0 = q.copy()
    if i % 3 != 2:  # the RCM away from the incision point: the rcm task acts
        q0[list(arm.cartesian)] += rng.normal(size=len(arm.cartesian)) * 10 ** rng.uniform(-6, -2)
        q0 = np.clip(q0, robot.lower, robot.upper)
    return q, X, q0


def _run(robot, ctrl, n: int, seed: str) -> Counter:
    rng = np.random.default_rng(zlib.crc32(seed.encode()))
    kern = compile_stack(robot, ctrl.tasks, ctrl.params, ctrl.solver)
    seen: Counter = Counter()
    for i in range(n):
        q, X, q0 = _sample(robot, rng, i)
        compare(robot, ctrl, kern, q, X, q0, seen)
    return seen


def test_default_stack_equals_reference(arm_v1):
    seen = _run(arm_v1, TaskPriority(), 1500, "arm_v1/default")
    assert seen["converged"] > 100 and seen["moving"] > 100 and seen["limited"] > 100, seen
    assert seen["blocked"] > 50 and seen["damped"] > 50, seen
    assert seen["scaled1"] > 50 and seen["scaled2"] > 50, seen  # pose and limit_avoidance slowed


def test_psm_equals_reference(psm):
    """7 joints, no Cartesian joints: the RCM task has rank 0 (it moves with no joint)."""
    seen = _run(psm, TaskPriority(), 400, "psm/default")
    assert seen["converged"] > 0 and seen["moving"] > 0 and seen["limited"] > 0, seen


@pytest.mark.parametrize("spec, options, params", [
    ("rcm:gain=30,pose,limit_avoidance:gain=300,joint_limits:gain=0.5:margin=0.01", {}, {}),
    ("rcm,pose,limit_avoidance:gain=100,joint_limits:velocity_scale=0.3:margin=0.2", {}, {}),
    (None, {"damping": False}, {}),
    (None, {"sigma0": 0.1, "lambda_max": 0.05, "rcond": 1e-8}, {}),
    (None, {}, {"sigma_damping": 0.1, "lambda_max": 0.05, "v_max": 0.5, "w_max": 5.0,
                "n_t": 2.0, "n_r": 2.0}),
    (None, {}, {"min_insertion_depth": 0.0, "dt": 2e-3}),
    ("joint_limits,rcm:name=incision,pose:frame=Link13,limit_avoidance:gain=0", {}, {}),
], ids=["gains-margin-gain", "velocity-scale", "no-damping", "solver-options", "params",
        "no-depth-bound", "order-names-zero-gain"])
def test_parameters_equal_reference(arm_v1, spec, options, params):
    """The parameters the compiled step takes: the tasks' gains, the joint limits' gain, margin
    and velocity scale (then JointLimits() holds as well), the solver's options, the
    controller's parameters; the order of the stack's entries as far as it does not matter."""
    if spec is None:
        ctrl = TaskPriority(options=options, params=ResolvedRatesParams(**params))
    else:
        s = rcmarm.control.stack.build_stack(spec)
        ctrl = TaskPriority(s.tasks, params=ResolvedRatesParams(**params))
    seen = _run(arm_v1, ctrl, 400, f"arm_v1/{spec}/{options}/{params}")
    assert seen["moving"] + seen["limited"] > 100, seen


def test_fixed_incision_point_and_insertion_depth(arm_v1):
    """RcmStationary(point=...) and the insertion joint held at its depth bound."""
    robot = arm_v1
    ctrl = TaskPriority([RcmStationary(point=robot.pose(robot.home, "rcm")[:3, 3] + 1e-4),
                         EndEffectorPose(), JointLimitAvoidance()],
                        params=ResolvedRatesParams(min_insertion_depth=0.03))
    kern = compile_stack(robot, ctrl.tasks, ctrl.params, ctrl.solver)
    rng = np.random.default_rng(3)
    seen: Counter = Counter()
    ins = robot.arm.insertion
    for i in range(120):
        q = random_q(robot, rng)
        lo = joint_bounds(robot, q, robot.fk(q), ctrl.params)[0][ins]
        if lo > robot.lower[ins] and lo + 0.02 < robot.upper[ins]:
            q[ins] = lo + (0.0 if i % 2 else 2e-5)
        X = robot.pose(q, "Link13")
        X[:3, 3] += 0.5 * (robot.pose(q, "rcm")[:3, 3] - X[:3, 3])  # pull out towards the RCM
        a, b = compare(robot, ctrl, kern, q, X, q, seen)
        assert a.q[ins] >= lo - 1e-12
    assert seen["limited"] > 10, seen


# ---------------------------------------------------------------- the SVD kernel
@pytest.mark.parametrize("shape", [(3, 11), (6, 8), (6, 6), (11, 2), (2, 8), (1, 5), (5, 1),
                                   (4, 4), (6, 11), (10, 8), (3, 12), (12, 12), (0, 4), (4, 0)])
def test_svd_kernel(shape, rng):
    """_svd_full: B = U diag(σ) W[:, :p]ᵀ with W orthogonal (its last columns the null space),
    σ as LAPACK's; rank-deficient, graded, zero and > 6-column (generic Jacobi) matrices."""
    m, c = shape
    p = min(m, c)
    for i in range(60):
        B = rng.normal(size=shape) * rng.choice([1.0, 1e-3], size=(m, 1))
        if p >= 2 and i % 3 == 0:  # rank deficient, or nearly
            B[-1] = B[0] * (1 + rng.choice([0.0, 1e-9]))
        if i % 11 == 0:
            B[:] = 0.0
        sig, Ut, W = _core._svd_full(B)
        assert sig.shape == (p,) and Ut.shape == (p, m) and W.shape == (c, c)
        ref = np.linalg.svd(B, compute_uv=False) if B.size else np.zeros(0)
        np.testing.assert_allclose(sig, ref, rtol=0, atol=1e-14 * max(1.0, ref.max(initial=0)))
        np.testing.assert_allclose(W.T @ W, np.eye(c), rtol=0, atol=1e-14)
        scale = 1e-14 * max(1.0, ref.max(initial=0))
        np.testing.assert_allclose(Ut.T @ (sig[:, None] * W[:, :p].T), B, rtol=0, atol=scale)
        if p:
            assert np.all(np.diff(sig) <= 0)
        np.testing.assert_allclose(B @ W[:, p:], 0.0, atol=scale)  # the null space


# ---------------------------------------------------------------- backend selection
def _compiled(ctrl, robot, q, X) -> bool:
    """Step once from a reset at q; the result equals the reference's; was it compiled?"""
    ctrl.reset(robot, q)
    a = ctrl.step(robot, q, X)
    b = ctrl._step_reference(robot, q, X)
    _check_close(a, b, repr(ctrl))
    return isinstance(ctrl._kernel[2], CompiledStack)


def test_backend_selection(arm_v1):
    """auto and fast compile every stack of built-in tasks with sns; auto runs the rest in
    numpy (with a warning), fast refuses it (tests/control/test_compiled_stack.py names it)."""
    robot = arm_v1
    q = robot.home + 0.05
    X = robot.pose(q, "Link13")
    X[:3, 3] += 0.01

    class MySNS(SaturationInNullSpace):  # a subclass that changes nothing: still sns
        pass

    class MyRcm(RcmStationary):  # the same
        pass

    compiled = [TaskPriority(), TaskPriority.from_spec("rcm,pose,limit_avoidance"),
                TaskPriority.from_spec("rcm:name=incision,pose:frame=Link13,limit_avoidance"),
                TaskPriority(options={"damping": False}), TaskPriority(algorithm=MySNS()),
                TaskPriority.from_spec("rcm,pose"), TaskPriority.from_spec("rcm,pose,posture"),
                TaskPriority.from_spec("pose,rcm,limit_avoidance"),
                TaskPriority.from_spec("rcm,pose:frame=tip,limit_avoidance"),
                TaskPriority([RcmStationary(), EndEffectorPose(target=X), JointLimitAvoidance()]),
                TaskPriority([MyRcm(), EndEffectorPose(), JointLimitAvoidance()]),
                TaskPriority([RcmStationary(), EndEffectorPose(), JointLimitAvoidance(),
                              JointLimits(), JointLimits(margin=0.1, name="margin")]),
                TaskPriority([RcmStationary(), EndEffectorPose(), JointLimitAvoidance(),
                              Posture()])]
    for ctrl in compiled:
        assert _compiled(ctrl, robot, q, X), ctrl
        ctrl.backend = "fast"
        assert _compiled(ctrl, robot, q, X), ctrl
    assert not _compiled(TaskPriority(backend="reference"), robot, q, X)
    for algo in ("hqp", "nullspace", "robust", "gradient"):
        if algo == "hqp":
            pytest.importorskip("qpsolvers")
        with pytest.warns(rcmarm.RcmarmWarning, match="numpy"):
            assert not _compiled(TaskPriority(algorithm=algo), robot, q, X)
        with pytest.raises(rcmarm.exceptions.NotCompilable, match=algo):
            TaskPriority(algorithm=algo, backend="fast").step(robot, q, X)
    with pytest.raises(rcmarm.ControlError, match="backend"):
        TaskPriority(backend="numba")
    assert TaskPriority.from_spec(None, backend="reference").backend == "reference"


def test_the_kernel_is_rebuilt(arm_v1):
    """Assigning params, solver, tasks or backend rebuilds the compiled step; a reset gives
    it the new run's incision point."""
    robot = arm_v1
    q = robot.home + 0.05
    X = robot.pose(q, "Link13")
    X[:3, 3] += 0.01
    ctrl = TaskPriority()
    assert _compiled(ctrl, robot, q, X)
    k = ctrl._kernel
    ctrl.params = ResolvedRatesParams(v_max=0.01)
    assert ctrl._kernel is None
    ctrl.reset(robot, q)
    a = ctrl.step(robot, q, X)
    assert np.linalg.norm(a.twist[:3]) == pytest.approx(0.01) and ctrl._kernel is not k
    _check_close(a, ctrl._step_reference(robot, q, X), "params")
    ctrl.solver = SaturationInNullSpace(sigma0=0.5, lambda_max=0.1)
    assert _compiled(ctrl, robot, q, X)
    assert ctrl.step(robot, q, X).tasks[1].damping > 0.0
    ctrl.tasks = (ctrl.tasks[0].replace(gain=50.0), *ctrl.tasks[1:])
    q0 = q.copy()
    q0[:3] -= 0.001  # a run whose incision point is 1.7 mm off the RCM at q
    ctrl.reset(robot, q0)
    kern = ctrl._build_kernel(robot)[2]
    kern.watch(0.0, 0.0, ())  # the step itself would see an external change (a new run)
    b = ctrl._step_reference(robot, q, X)
    _check_close(kern.step(q, X), b, "tasks")
    assert b.tasks[0].residual < 1e-12 and np.linalg.norm(
        robot.jacobian(q, "rcm")[:3] @ b.qd) > 0.05 * b.tasks[0].scale
    ctrl.backend = "reference"
    ctrl.step(robot, q, X)
    assert ctrl._kernel[2] is None
    other = rcmarm.load_robot()  # a new robot: a new run (reset) and kernel
    ctrl.backend = "fast"
    st = ctrl.step(other, q, X)
    assert ctrl._kernel[0] is other and isinstance(ctrl._kernel[2], CompiledStack)
    np.testing.assert_allclose(ctrl.incision_point, other.pose(q, "rcm")[:3, 3])
    assert st.tasks[0].residual < 1e-12


# ---------------------------------------------------------------- results and errors
def test_reports_and_results(arm_v1):
    robot = arm_v1
    q = robot.home + 0.05
    X = robot.pose(q, "Link13")
    X[:3, 3] += 0.01
    ctrl = TaskPriority()
    for target in (X, robot.pose(q, "Link13")):  # moving, converged
        ctrl.reset(robot, q)
        a = ctrl.step(robot, q, target)
        b = ctrl._step_reference(robot, q, target)
        assert type(a) is type(b) and a.status == b.status
        for x, y in zip(a.tasks, b.tasks, strict=True):
            assert type(x) is TaskReport and vars(x).keys() == vars(y).keys()
            assert [type(getattr(x, f.name)) for f in dataclasses.fields(TaskReport)] == \
                   [type(getattr(y, f.name)) for f in dataclasses.fields(TaskReport)]
            assert (x.name, x.type, x.rank) == (y.name, y.type, y.rank)
            with pytest.raises(dataclasses.FrozenInstanceError):
                x.scale = 0.5
            assert dataclasses.replace(x, residual=y.residual, sigma_min=y.sigma_min) == \
                   dataclasses.replace(y, scale=x.scale, damping=x.damping)
            hash(x)
        for f in ("sigma_min", "damping", "scale", "position_error", "orientation_error"):
            assert type(getattr(a, f)) is float
        assert type(a.blocked) is tuple and a.twist.shape == (6,) and a.q.shape == (robot.n,)
    a2 = ctrl.step(robot, q, X)
    a3 = ctrl.step(robot, q, X)
    assert a2.q is not a3.q and a2.qd is not a3.qd and np.array_equal(a2.q, a3.q)



def test_reports_are_plain_values_until_read(arm_v1):
    """The C step returns plain values; the StepResult holds its reports as PlainReports and
    makes them TaskReports when ``tasks`` is first read, equal to the TaskReport constructor's
    and to the reference's field for field (the decisions exactly, the numbers to 1e-10)."""
    import pickle

    from rcmarm.control.controller import PlainReports

    robot = arm_v1
    q = robot.home + 0.05
    X = robot.pose(q, "Link13")
    X[:3, 3] += 0.01
    ctrl = TaskPriority()
    ctrl.reset(robot, q)
    a = ctrl.step(robot, q, X)
    raw = vars(a)["_tasks"]
    assert type(raw) is PlainReports and all(type(x) is tuple for x in raw)
    assert a.tasks == tuple(TaskReport(*x) for x in raw)
    assert type(vars(a)["_tasks"]) is tuple  # made once, kept
    assert a.tasks is a.tasks
    b = ctrl._step_reference(robot, q, X)
    for x, y in zip(a.tasks, b.tasks, strict=True):
        assert (x.name, x.type, x.rank) == (y.name, y.type, y.rank)
        for f in ("residual", "scale", "sigma_min", "damping"):
            assert abs(getattr(x, f) - getattr(y, f)) <= 1e-10
    c = pickle.loads(pickle.dumps(ctrl.step(robot, q, X)))  # unread reports survive a pickle
    assert c.tasks == a.tasks
    assert dataclasses.replace(a, scale=0.5).tasks == a.tasks

def test_a_controller_pickles_and_copies(arm_v1):
    """The compiled step is not part of the state: copies rebuild it on their first step."""
    robot = arm_v1
    q = robot.home + 0.05
    X = robot.pose(q, "Link13")
    X[:3, 3] += 0.01
    ctrl = TaskPriority()
    st = ctrl.step(robot, q, X)
    for other in (pickle.loads(pickle.dumps(ctrl)), copy.deepcopy(ctrl)):
        assert other._kernel is None
        np.testing.assert_array_equal(other.step(robot, q, X).q, st.q)
        assert other._kernel[2] is not None


def test_errors_are_the_same(arm_v1):
    robot = arm_v1
    X = robot.pose(robot.home, "Link13")
    fast, ref = TaskPriority(), TaskPriority(backend="reference")
    for q in ([0.0] * 3, np.full(11, np.nan), "abc", np.zeros((11, 1))):
        msgs = []
        for ctrl in (TaskPriority(), fast, fast, ref):  # a first step (reset), later steps
            with pytest.raises(rcmarm.ConfigurationError) as e:
                ctrl.step(robot, q, X)
            msgs.append(str(e.value))
        assert len(set(msgs)) == 1, msgs
    bad_targets = (np.eye(3), X * np.nan, "pose", [[1.0, 2.0], [3.0]], np.full((4, 4), np.inf),
                   None)
    for bad in bad_targets:
        msgs = []
        for ctrl in (fast, ref):
            with pytest.raises(rcmarm.ControlError, match="target") as e:
                ctrl.step(robot, robot.home, bad)
            msgs.append(str(e.value))
        assert msgs[0] == msgs[1], msgs


# ---------------------------------------------------------------- whole runs
def test_simulations_are_the_same(arm_v1):
    """Reaches (one into the joint limits, one that stalls there) and a tracked trajectory:
    the same trajectories, statuses and task residuals with both backends."""
    robot = arm_v1
    arm = robot.arm
    rng = np.random.default_rng(21)
    span = np.minimum(robot.upper - robot.lower, 2 * np.pi)
    sph = list(arm.spherical)
    cases = []
    for frac in (0.1, 0.6, 1.0):
        q0 = robot.home.copy()
        q0[list(arm.cartesian)] += rng.uniform(-0.1, 0.1, 5) * span[list(arm.cartesian)]
        qt = q0.copy()
        qt[sph] += rng.uniform(-frac, frac, len(sph)) * span[sph]
        cases.append((q0, robot.pose(np.clip(qt, robot.lower, robot.upper), "Link13")))
    X0 = robot.pose(robot.home, "Link13")
    cases.append((robot.home, lambda t: np.block([
        [exp_so3([0.0, 0.0, 0.2 * np.sin(t)]) @ X0[:3, :3], X0[:3, 3:] + 0.01 * np.sin(t)],
        [np.zeros((1, 3)), np.ones((1, 1))]])))
    statuses = set()
    for q0, target in cases:
        f = simulate(robot, q0, target, controller=TaskPriority(), max_time=1.5)
        r = simulate(robot, q0, target, controller=TaskPriority(backend="reference"),
                     max_time=1.5)
        assert (f.status, f.step_status) == (r.status, r.step_status)
        np.testing.assert_allclose(f.q, r.q, rtol=0, atol=1e-9)
        np.testing.assert_allclose(f.eef, r.eef, rtol=0, atol=1e-9)
        for k in r.task_errors:
            np.testing.assert_allclose(f.task_errors[k], r.task_errors[k], rtol=0, atol=1e-9)
        statuses |= set(r.step_status)
    assert {"moving", "limited", "converged"} <= statuses, statuses
