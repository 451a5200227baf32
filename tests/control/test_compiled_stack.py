"""The compiled task-priority step for any stack of built-in tasks (``rcmarm.control.compiled``,
``rcmarm._core.StackStep``) against the numpy reference (``TaskPriority(backend="reference")``),
and strict priority on both paths.

The reference is independent code: numpy tasks (tasks/*.py), numpy sns (priority/sns.py with
LAPACK SVDs) and the controller's own bookkeeping (task_priority.py). The compiled step shares
none of it: its task rows, SVDs, saturation loop, bounds, reports and statuses are C. The
samples are hard on purpose: joints exactly at a limit and a hair (1e-12 to 1e-6) inside one,
targets that saturate the speeds and push into the limits, the RCM away from its incision point,
the insertion-depth bound, near-singular wrists. The two must make the same decisions in every
sample (status, blocked joints, ranks) and agree to 1e-9 in q_next, q̇ and every report.
"""

from __future__ import annotations

import math
import zlib
from collections import Counter

import numpy as np
import pytest

import rcmarm
from helpers import random_q
from rcmarm import _core
from rcmarm.control import ResolvedRates, ResolvedRatesParams, TaskPriority
from rcmarm.control.compiled import CompiledStack, compile_stack
from rcmarm.control.priority import Level, SaturationInNullSpace
from rcmarm.control.tasks import (
    EndEffectorOrientation,
    EndEffectorPose,
    EndEffectorPosition,
    JointLimitAvoidance,
    JointLimits,
    Manipulability,
    Posture,
    RcmPose,
    RcmStationary,
    Task,
)
from rcmarm.exceptions import NotCompilable
from rcmarm.kinematics.so3 import exp_so3

TOL = 1e-9  # q_next, q̇, the twist, every report's residual, scale, σ_min and damping
FIELDS = ("residual", "scale", "sigma_min", "damping")


# ---------------------------------------------------------------- the stacks
def _other_frame(robot) -> str:
    """A frame on the chain before the end effector (a 'pose on another frame')."""
    return {"arm_v1": "Link12"}.get(robot.name, robot.frame_names[robot.arm.eef_frame - 1])


def _stacks(robot) -> dict[str, object]:
    """The stacks under test, as TaskPriority.from_spec takes them (or task lists)."""
    names = robot.actuated_joint_names
    X0 = robot.pose(robot.home, robot.arm.eef_frame)
    other = _other_frame(robot)
    Xo = robot.pose(robot.home, other).copy()
    Xo[:3, 3] += [0.004, -0.003, 0.002]
    Xo[:3, :3] = exp_so3([0.05, -0.02, 0.03]) @ Xo[:3, :3]
    return {
        "default": None,
        "rcm,position,posture": "rcm,position,posture",
        "rcm,pose,manipulability": "rcm,pose,manipulability",
        "rcm,position,orientation,posture": "rcm,position,orientation,posture",
        "posture-joints": {"tasks": ["rcm", "pose", {"type": "posture", "gain": 2.0,
                                                      "joints": [names[-1], names[-3],
                                                                 names[1]]}]},
        "joint-limits-margin": "rcm:gain=20,pose,limit_avoidance:gain=30,"
                               "joint_limits:margin=0.02:gain=0.5:velocity_scale=0.7",
        "fixed-pose-other-frame": [RcmStationary(), EndEffectorPose(frame=other, target=Xo),
                                   JointLimitAvoidance()],
        "point-and-fixed-targets": [
            RcmStationary(gain=5.0),
            EndEffectorPosition(point=[0.0, 0.01, 0.02], target=X0[:3, 3] + [0.01, 0, -0.01]),
            EndEffectorOrientation(target=exp_so3([0.0, 0.3, 0.0]) @ X0[:3, :3]),
            Manipulability(gain=0.5)],
        "rcm_pose,posture": [RcmPose(), Posture(gain=0.5)],
        "pose,manipulability (no rcm)": "pose,manipulability:gain=2",
        "no-damping": {"tasks": "rcm,pose,limit_avoidance", "options": {"damping": False}},
        "solver-options": {"tasks": "rcm,pose,posture",
                           "options": {"sigma0": 0.1, "lambda_max": 0.05, "rcond": 1e-8}},
    }


STACKS = ("default", "rcm,position,posture", "rcm,pose,manipulability",
          "rcm,position,orientation,posture", "posture-joints", "joint-limits-margin",
          "fixed-pose-other-frame", "point-and-fixed-targets", "rcm_pose,posture",
          "pose,manipulability (no rcm)", "no-damping", "solver-options")

PARAMS = {
    "default": ResolvedRatesParams(),
    "fast-and-deep": ResolvedRatesParams(v_max=0.5, w_max=5.0, n_t=2.0, n_r=2.0,
                                         min_insertion_depth=0.03),
}


def _controller(robot, key: str, backend: str, params=None) -> TaskPriority:
    spec = _stacks(robot)[key]
    if isinstance(spec, list):
        return TaskPriority(spec, params=params, backend=backend)
    return TaskPriority.from_spec(spec, params=params, backend=backend)


# ---------------------------------------------------------------- hard samples
def _sample(robot, rng, i: int):
    """(q, X_ref, q0 whose RCM point is the incision point)."""
    arm = robot.arm
    lo, hi = robot.lower, robot.upper
    if i % 3 == 0:
        q = random_q(robot, rng)
    else:  # near home
        q = np.clip(robot.home + rng.uniform(-0.15, 0.15, robot.n)
                    * np.minimum(hi - lo, 2 * np.pi), lo, hi)
    if i % 2 == 0:  # joints exactly at a limit, or a hair inside one
        for j in rng.choice(robot.n, size=rng.integers(1, 4), replace=False):
            h = 0.0 if rng.random() < 0.4 else 10 ** rng.uniform(-12, -6)
            q[j] = lo[j] + h if rng.random() < 0.5 else hi[j] - h
    if i % 7 == 3:  # near the wrist and pitch singularities
        sing = [arm.pitch, *arm.wrist]
        q[sing] = rng.choice([0.0, 1e-4, 1e-2], size=len(sing))
        q = np.clip(q, lo, hi)
    X = robot.pose(q, arm.eef_frame).copy()
    kind = i % 5
    if kind == 0:  # converged (inside p_eps, theta_eps)
        X[:3, 3] += rng.normal(size=3) * 1e-6
    else:  # the slow-down zones, or saturated speeds pushing into the limits
        big = kind >= 3
        X[:3, 3] += rng.normal(size=3) * (0.05 if big else 1e-3)
        X[:3, :3] = exp_so3(rng.normal(size=3) * (0.8 if big else 0.02)) @ X[:3, :3]
    q0 = q.copy()
    if i % 4 != 1 and arm.cartesian:  # the RCM off its incision point: the rcm task acts
        c = list(arm.cartesian)
        q0[c] += rng.normal(size=len(c)) * 10 ** rng.uniform(-6, -2.5)
        q0 = np.clip(q0, lo, hi)
    return q, X, q0


def _states(robot, ctrl: TaskPriority):
    """Each task's run state, as the controller hands it to the compiled step."""
    return [ctrl.incision_point if isinstance(t, RcmStationary) else None for t in ctrl.tasks]


def _diff(a, b) -> float:
    """Largest difference between two StepResults (after the same decisions)."""
    d = max(np.abs(a.q - b.q).max(), np.abs(a.qd - b.qd).max(),
            np.abs(a.twist - b.twist).max(), abs(a.scale - b.scale),
            abs(a.damping - b.damping), abs(a.position_error - b.position_error),
            abs(a.orientation_error - b.orientation_error))
    for x, y in zip(a.tasks, b.tasks, strict=True):
        d = max(d, *(abs(getattr(x, f) - getattr(y, f)) for f in FIELDS))
    return float(d)


def _decisions(st) -> tuple:
    return st.status, st.blocked, tuple((x.name, x.type, x.rank) for x in st.tasks)


def reference_noise(robot, ref: TaskPriority, q, X) -> float:
    """How much the reference itself changes when q moves by one ulp (the joints not at a
    limit): its own rounding noise at this state. Near a double singularity (a projected
    Jacobian's σ ~ 1e-10, at the rank threshold, after a level with σ ~ 1e-6) it is far above
    1e-9 (the one such state of the samples: 1.4, a saturation sub-step keeping or dropping
    that direction), and no second implementation can agree better than that; inf when the
    reference's own decisions change."""
    b = ref._step_reference(robot, q, X)
    rng = np.random.default_rng(0)
    inside = (q > robot.lower + 1e-9) & (q < robot.upper - 1e-9)
    worst = 0.0
    for _ in range(4):
        qp = q.copy()
        qp[inside] = qp[inside] * (1.0 + 2.3e-16 * rng.choice([-1.0, 1.0], inside.sum()))
        c = ref._step_reference(robot, qp, X)
        if _decisions(c) != _decisions(b):
            return math.inf
        worst = max(worst, _diff(b, c))
    return worst


def _same(robot, a, b, where, ref=None, q=None, X=None, seen=None) -> float:
    """Assert the same decisions and values to TOL; return the largest difference. Where the
    reference's own rounding noise at the state (:func:`reference_noise`) exceeds TOL/10, the
    values must agree to 10 times that noise instead (counted in ``seen['ill']``)."""
    assert _decisions(a) == _decisions(b), (where, a, b)
    d = _diff(a, b)
    if d > TOL and ref is not None:
        noise = reference_noise(robot, ref, q, X)
        assert noise > TOL / 10, (where, d, noise, a, b)
        assert d <= 10 * noise, (where, d, noise, a, b)
        seen["ill"] += 1
        return 0.0
    assert d <= TOL, (where, d, a, b)
    # σ_min: the reference takes it from the eigenvalues of a Gram matrix (σ² to ~1e-16)
    assert abs(a.sigma_min ** 2 - b.sigma_min ** 2) <= 1e-13, where
    return d


def _run(robot, key: str, n: int, params=None) -> Counter:
    ref = _controller(robot, key, "reference", params)
    kern = compile_stack(robot, ref.tasks, ref.params, ref.solver)
    assert isinstance(kern, CompiledStack)
    rng = np.random.default_rng(zlib.crc32(f"{robot.name}/{key}/{params}".encode()))
    seen: Counter = Counter()
    worst = 0.0
    for i in range(n):
        q, X, q0 = _sample(robot, rng, i)
        ref.reset(robot, q0)
        for k, s in enumerate(_states(robot, ref)):
            kern.set_state(k, s)
        b = ref._step_reference(robot, q, X)
        a = kern.step(q, X)
        worst = max(worst, _same(robot, a, b, (key, i, q.tolist(), X.tolist(), q0.tolist()),
                                 ref, q, X, seen))
        seen[b.status] += 1
        seen["blocked"] += bool(b.blocked)
        seen["saturated"] += any(r.scale < 1.0 for r in b.tasks)
        seen["damped"] += b.damping > 0.0
    seen["worst_e12"] = int(worst * 1e12)
    assert seen["ill"] <= max(2, n // 50), seen  # ill-conditioned states are rare
    return seen


# ---------------------------------------------------------------- compiled == reference
@pytest.mark.parametrize("key", STACKS)
def test_any_stack_equals_the_reference_on_the_bundled_arm(arm_v1, key):
    seen = _run(arm_v1, key, 400)
    assert seen["moving"] + seen["limited"] > 100, seen
    # (fixed targets and the RCM-pose stack's, which the end-effector targets never meet)
    assert seen["converged"] > 10 or key in ("fixed-pose-other-frame", "point-and-fixed-targets",
                                             "rcm_pose,posture"), seen
    assert seen["limited"] > 10 and seen["blocked"] > 10 and seen["saturated"] > 10, seen


@pytest.mark.parametrize("key", ["default", "rcm,position,posture", "rcm,pose,manipulability",
                                 "rcm,position,orientation,posture", "posture-joints",
                                 "joint-limits-margin", "fixed-pose-other-frame"])
def test_any_stack_equals_the_reference_on_the_psm(psm, key):
    """7 joints, no Cartesian joints: the RCM task has rank 0 (no joint moves the RCM)."""
    seen = _run(psm, key, 200)
    assert seen["moving"] + seen["limited"] > 60, seen
    assert seen["limited"] > 5 and seen["blocked"] > 5, seen


@pytest.mark.parametrize("key", ["default", "rcm,position,orientation,posture",
                                 "rcm,pose,manipulability"])
def test_fast_speeds_and_the_insertion_depth_bound(arm_v1, key):
    seen = _run(arm_v1, key, 200, PARAMS["fast-and-deep"])
    assert seen["limited"] > 20, seen


@pytest.mark.parametrize("key", ["default", "rcm,position,posture", "rcm,pose,manipulability",
                                 "rcm,position,orientation,posture"])
def test_the_controller_runs_the_compiled_step(arm_v1, key):
    """Through TaskPriority.step: backend 'fast' compiles (the kernel is a CompiledStack) and
    a whole run gives the numpy controller's results, step by step."""
    robot = arm_v1
    fast = _controller(robot, key, "fast")
    ref = _controller(robot, key, "reference")
    rng = np.random.default_rng(5)
    q = np.clip(robot.home + rng.uniform(-0.1, 0.1, robot.n), robot.lower, robot.upper)
    X = robot.pose(q, robot.arm.eef_frame).copy()
    X[:3, 3] += [0.02, -0.01, 0.015]
    X[:3, :3] = exp_so3([0.2, 0.1, -0.3]) @ X[:3, :3]
    fast.reset(robot, q)
    ref.reset(robot, q)
    qa, qb = q, q
    statuses = set()
    for i in range(300):
        a, b = fast.step(robot, qa, X), ref.step(robot, qb, X)
        assert isinstance(fast._kernel[2], CompiledStack)
        _same(robot, a, b, i)
        qa, qb = a.q, b.q
        statuses.add(b.status)
    assert statuses & {"moving", "limited"}, statuses


# ---------------------------------------------------------------- what does not compile
class ShaftPoint(Task):
    """A user-defined task: no compiled form."""

    type_name = "shaft_point"

    def error(self, ctx):
        return ctx.X[ctx.arm.eef_frame, :3, 3] * 0.0

    def jacobian(self, ctx):
        return ctx.jacobian(ctx.arm.eef_frame)[:3]


class LooseRcm(RcmStationary):
    """A subclass that changes the math of a compiled task."""

    def error(self, ctx):
        return 0.5 * super().error(ctx)


class NamedRcm(RcmStationary):
    """A subclass that changes nothing but the label: compiles."""

    type_name = "rcm"


def test_what_has_no_compiled_form_raises_not_compilable_naming_it(arm_v1):
    robot = arm_v1
    X = robot.pose(robot.home, robot.arm.eef_frame)
    for tasks, words in (([RcmStationary(), EndEffectorPose(), ShaftPoint(name="shaft")],
                          ["'shaft'", "ShaftPoint"]),
                         ([LooseRcm(), EndEffectorPose()], ["'rcm'", "LooseRcm", "error"])):
        ctrl = TaskPriority(tasks, backend="fast")
        with pytest.raises(NotCompilable) as e:
            ctrl.step(robot, robot.home, X)
        assert all(w in str(e.value) for w in words), str(e.value)
        with pytest.raises(NotCompilable):
            compile_stack(robot, ctrl.tasks, ctrl.params, ctrl.solver)
    # the algorithms: only sns compiles; hqp says it runs in numpy with qpsolvers
    for algo, words in (("hqp", ["hqp", "numpy", "qpsolvers"]), ("nullspace", ["nullspace"]),
                        ("robust", ["robust"]), ("gradient", ["gradient"])):
        ctrl = TaskPriority(algorithm=algo, backend="fast")
        with pytest.raises(NotCompilable) as e:
            compile_stack(robot, ctrl.tasks, ctrl.params, ctrl.solver)
        assert all(w in str(e.value) for w in words), str(e.value)

    class MySNS(SaturationInNullSpace):
        def _level(self, *args):
            return super()._level(*args)

    with pytest.raises(NotCompilable, match="MySNS"):
        compile_stack(robot, TaskPriority().tasks, ResolvedRatesParams(), MySNS())
    # a subclass that changes only the label compiles (and runs the same math)
    kern = compile_stack(robot, (NamedRcm(), EndEffectorPose(), JointLimits()),
                         ResolvedRatesParams(), SaturationInNullSpace())
    assert isinstance(kern, CompiledStack)


def test_compiled_forms_and_the_type_table():
    """Every built-in task compiles to a C type of the table; TASK_TYPES is the C table."""
    robot = rcmarm.load_robot()
    assert set(_core.TASK_TYPES) >= {"rcm", "pose", "position", "orientation", "posture",
                                     "limit_avoidance", "manipulability", "joint_limits"}
    assert sorted(_core.TASK_TYPES.values()) == list(range(len(_core.TASK_TYPES)))
    # every task of the registry compiles
    assert all(hasattr(cls, "compile") for cls in rcmarm.control.tasks.TASKS.values())
    for cls in rcmarm.control.tasks.TASKS.values():
        if cls.kind == "level_inequality":
            continue  # (the safety tasks need their geometry: tests/control/test_compiled_safety)
        name, floats, ints = cls().compile(robot)
        assert name in _core.TASK_TYPES, cls
        assert all(isinstance(x, float) for x in floats) and all(isinstance(i, int) for i in ints)
    # rcm_pose is the pose task's C function on the RCM frame; its reports keep its own type
    assert RcmPose().compile(robot) == ("pose", (), (robot.arm.rcm_frame,))
    ctrl = TaskPriority([RcmPose(), Posture()], backend="fast")
    q = robot.home
    st = ctrl.step(robot, q, robot.pose(q, robot.arm.rcm_frame))
    assert [r.type for r in st.tasks] == ["rcm_pose", "posture", "joint_limits"]


def test_set_state_and_bad_input(arm_v1):
    robot = arm_v1
    ctrl = TaskPriority(backend="reference")
    kern = compile_stack(robot, ctrl.tasks, ctrl.params, ctrl.solver)
    q = robot.home
    X = robot.pose(q, robot.arm.eef_frame).copy()
    X[:3, 3] += [0.0, 0.0, -0.003]
    p = robot.pose(q, robot.arm.rcm_frame)[:3, 3]
    kern.set_state(0, p + [0.001, 0.0, 0.0])  # the RCM 1 mm off: the rcm task pulls it back
    st = kern.step(q, X)
    np.testing.assert_allclose(st.tasks[0].residual, 0.0, atol=1e-12)
    J = robot.jacobian(q, robot.arm.rcm_frame)[:3]
    np.testing.assert_allclose(J @ st.qd, ctrl.tasks[0].gain * np.array([0.001, 0.0, 0.0])
                               * st.tasks[0].scale, atol=1e-12)
    kern.set_state(0, None)  # None: the RCM point at the next step
    np.testing.assert_allclose(J @ kern.step(q, X).qd, 0.0, atol=1e-14)
    with pytest.raises(ValueError, match="no state"):
        kern.set_state(1, [0.0, 0.0, 0.0])
    with pytest.raises(IndexError):
        kern.set_state(7, None)
    with pytest.raises(ValueError):
        kern.set_state(0, [0.0, np.nan, 0.0])
    with pytest.raises(rcmarm.ConfigurationError):
        kern.step(np.zeros(3), X)
    with pytest.raises(rcmarm.ControlError, match="target"):
        kern.step(q, np.eye(3))
    with pytest.raises(rcmarm.ControlError, match="NaN"):
        kern.step(q, X * np.nan)


# ---------------------------------------------------------------- strict priority
def _hard_samples(robot, n: int, seed: int):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        q, X, q0 = _sample(robot, rng, 2 * i)  # always a joint at or a hair inside a limit
        if i % 5 == 0:
            X = robot.pose(q, robot.arm.eef_frame).copy()
            X[:3, 3] += rng.normal(size=3) * 0.05
        out.append((q, X, q0))
    return out


def _rcm_terms(robot, q, p0, gain=10.0):
    """J₁ (3, n) and t₁ = gain (p0 − p) of the rcm task, from FK (independent of the tasks)."""
    J1 = robot.jacobian(q, robot.arm.rcm_frame)[:3]
    return J1, gain * (p0 - robot.pose(q, robot.arm.rcm_frame)[:3, 3])


def _strict_runs(robot, algo: str, backend: str):
    """For each hard sample: (J₁q̇, s t₁) of the default stack and J₁q̇ of the stack with the
    lower levels changed or removed."""
    def make(spec):
        return TaskPriority.from_spec(spec, algorithm=algo, backend=backend)

    # rcm gain 300: the pull back to the incision point meets the velocity limits and the
    # joints at their limits (the level is scaled: a real test of s)
    stacks = [make("rcm:gain=300,pose,limit_avoidance"), make("rcm:gain=300,pose"),
              make("rcm:gain=300,pose,posture:gain=5"), make("rcm:gain=300")]
    for q, X, q0 in _hard_samples(robot, 60, 11):
        J1, t1 = _rcm_terms(robot, q, robot.pose(q0, robot.arm.rcm_frame)[:3, 3], 300.0)
        rates = []
        for ctrl in stacks:
            ctrl.reset(robot, q0)
            st = ctrl._step_reference(robot, q, X) if backend == "reference" else _fast_step(
                robot, ctrl, q, X)
            rates.append((J1 @ st.qd, st.tasks[0].scale * t1, st))
        yield rates


def _fast_step(robot, ctrl, q, X):
    kern = compile_stack(robot, ctrl.tasks, ctrl.params, ctrl.solver)
    for k, s in enumerate(_states(robot, ctrl)):
        kern.set_state(k, s)
    return kern.step(q, X)


@pytest.mark.parametrize("algo, backend", [("sns", "fast"), ("sns", "reference"),
                                           ("hqp", "reference"), ("nullspace", "reference"),
                                           ("robust", "reference")])
def test_strict_priority_on_hard_states(arm_v1, algo, backend):
    """Level 1 (the RCM) gets exactly its scaled velocity, |J₁q̇ − s t₁| ≤ 1e-9, at states
    with joints at and a hair inside their limits; and for the algorithms that keep the bounds
    themselves (sns, hqp), the lower levels act only in its null space: changing or removing
    them leaves J₁q̇ unchanged to 1e-9. (nullspace and robust scale the whole q̇ by one factor
    to respect the bounds, which depends on every level: for them the second property is
    checked on their solver, below.)"""
    if algo == "hqp":
        pytest.importorskip("qpsolvers")
    whole_step_scaling = algo in ("nullspace", "robust")
    n_scaled = 0
    for rates in _strict_runs(arm_v1, algo, backend):
        for J1qd, st1, st in rates:
            np.testing.assert_allclose(J1qd, st1, rtol=0, atol=1e-9)
            n_scaled += st.tasks[0].scale < 1.0
        if not whole_step_scaling:
            for J1qd, _, _ in rates[1:]:
                np.testing.assert_allclose(J1qd, rates[0][0], rtol=0, atol=1e-9)
    if not whole_step_scaling:
        assert n_scaled > 0  # the limits slowed the RCM task somewhere (a real test of s)


@pytest.mark.parametrize("algo", ["sns", "hqp", "nullspace", "robust"])
def test_lower_levels_act_in_the_null_space_of_higher_ones_solver_level(arm_v1, algo):
    """The solvers themselves on the task terms of hard states: J₁q̇ and J₂q̇ do not depend on
    level 3 (changed, or removed), with the rate bounds for the algorithms that use them."""
    if algo == "hqp":
        pytest.importorskip("qpsolvers")
    robot = arm_v1
    solver = TaskPriority(algorithm=algo).solver
    rng = np.random.default_rng(3)
    for q, _, q0 in _hard_samples(robot, 40, 17):
        J1, t1 = _rcm_terms(robot, q, robot.pose(q0, robot.arm.rcm_frame)[:3, 3])
        J2 = robot.jacobian(q, robot.arm.eef_frame)
        t2 = np.concatenate([0.05 * rng.normal(size=3), 0.5 * rng.normal(size=3)])
        g = rng.normal(size=robot.n)
        lb, ub = -np.abs(rng.normal(size=robot.n)), np.abs(rng.normal(size=robot.n))
        lb[rng.integers(robot.n, size=3)] = 0.0  # joints at a limit: no rate outward
        L1, L2 = Level("rcm", J1, t1), Level("pose", J2, t2)
        base = solver.solve([L1, L2], lb, ub).qd
        for L3 in (Level("posture", np.eye(robot.n), g, True),
                   Level("posture", np.eye(robot.n), -30 * g, True),
                   Level("part", np.eye(robot.n)[:4], g[:4], True)):
            qd = solver.solve([L1, L2, L3], lb, ub).qd
            np.testing.assert_allclose(J1 @ qd, J1 @ base, rtol=0, atol=1e-9)
            np.testing.assert_allclose(J2 @ qd, J2 @ base, rtol=0, atol=1e-9)


# ---------------------------------------------------------------- converged, extreme values
def test_converged_only_within_the_tolerances_and_no_overflow(arm_v1):
    """n_t = 1e308 makes the slow-down twist underflow toward 0; a target 1e200 m away
    overflows |p_e|² — neither reads converged, and the far target gets v_max along the error
    (resolved rates and the compiled task-priority step, beside the reference)."""
    robot = arm_v1
    q = robot.home
    X = robot.pose(q, robot.arm.eef_frame)
    near = X.copy()
    near[:3, 3] += [3e-4, 0.0, 0.0]  # outside p_eps = 1e-4
    far = X.copy()
    far[:3, 3] += [1e200, -1e200, 0.5e200]
    u = np.array([1.0, -1.0, 0.5]) / 1.5
    for params, target in ((ResolvedRatesParams(n_t=1e308), near),
                           (ResolvedRatesParams(), far)):
        for mode in ("spherical", "full"):
            st = ResolvedRates(mode, params).step(robot, q, target)
            assert st.status != "converged", (mode, st)
            assert math.isfinite(st.position_error) and st.position_error > 1e-4
            if target is far:
                np.testing.assert_allclose(st.twist[:3], params.v_max * u, rtol=1e-12)
        for spec in (None, "rcm,position,posture"):
            f = TaskPriority.from_spec(spec, params=params, backend="fast")
            r = TaskPriority.from_spec(spec, params=params, backend="reference")
            f.reset(robot, q)
            r.reset(robot, q)
            a, b = f.step(robot, q, target), r.step(robot, q, target)
            assert a.status != "converged" and b.status != "converged", (a, b)
            assert math.isfinite(a.position_error) and a.position_error > 1e-4
            if target is far:
                np.testing.assert_allclose(a.twist[:3], params.v_max * u, rtol=1e-12)
            _same(robot, a, b, spec)
    # and inside both tolerances it is converged, with no motion
    inside = X.copy()
    inside[:3, 3] += [5e-5, 0.0, 0.0]
    for ctrl in (ResolvedRates("full"), TaskPriority(backend="fast")):
        ctrl.reset(robot, q)
        st = ctrl.step(robot, q, inside)
        assert st.status == "converged" and np.abs(st.qd).max() == 0.0
