"""The feedforward twist of ``step(robot, q, X_ref, feedforward=twist)`` (issue #11.4).

- the compiled steps (resolved rates: ``_core.StackStep`` with one rates task, every mode;
  task priority: ``_core.StackStep``, several stacks) equal the numpy references with a feedforward, to 1e-12;
- the law itself, checked by hand: at the target the commanded twist is the feedforward; the sum
  saturates at v_max / ω_max along its direction; a moving reference is never ``converged``;
  a zero feedforward is the plain step; a task with a fixed target ignores it;
- ``simulate``: a 1 cm circle at 31 mm/s lags ~1.54 mm without it (n_t Δt v = 50 ms · 31 mm/s)
  and is tracked within 0.2 mm with it, from the trajectory's finite difference or its given
  ``velocity(t)``, in spherical mode and with a task-priority stack;
- bad feedforwards are ControlErrors in both backends.
"""

from __future__ import annotations

import warnings
import zlib

import numpy as np
import pytest

from helpers import load_model, random_q
from rcmarm import ControlError
from rcmarm.control import ResolvedRates, ResolvedRatesParams, TaskPriority
from rcmarm.control.compiled import compile_stack
from rcmarm.control.tasks import EndEffectorPose, RcmStationary
from rcmarm.control.twist import with_feedforward
from rcmarm.kinematics.so3 import exp_so3
from rcmarm.sim import simulate
from rcmarm.sim.targets import Target

TOL = 1e-12
MODES = ("spherical", "full", "cartesian6", "cartesian5")
PRM = ResolvedRatesParams()


def _ff(rng, kind: int) -> np.ndarray:
    """A feedforward: small (inside the limits), large (saturated), or zero."""
    if kind == 0:
        return np.zeros(6)
    s = 0.02 if kind == 1 else 0.2
    return np.concatenate([rng.normal(size=3) * s, rng.normal(size=3) * 20 * s])


def _near(robot, frame, q, rng, kind):
    X = robot.pose(q, frame).copy()
    if kind == 0:  # at the target (inside p_eps, θ_eps)
        X[:3, 3] += rng.normal(size=3) * 1e-6
        return X
    big = kind == 2
    X[:3, 3] += rng.normal(size=3) * (0.03 if big else 5e-4)
    X[:3, :3] = exp_so3(rng.normal(size=3) * (0.5 if big else 0.01)) @ X[:3, :3]
    return X


def _same(a, b):
    assert (a.status, a.blocked) == (b.status, b.blocked)
    for f in ("q", "qd", "twist"):
        np.testing.assert_allclose(getattr(a, f), getattr(b, f), rtol=0, atol=TOL)
    assert abs(a.position_error - b.position_error) <= TOL
    assert abs(a.orientation_error - b.orientation_error) <= TOL
    assert abs(a.scale - b.scale) <= TOL


@pytest.mark.parametrize("name, mode", [*(("arm_v1", m) for m in MODES),
                                        ("psm", "spherical"), ("psm", "full")])
def test_resolved_rates_compiled_equals_numpy_with_feedforward(name, mode):
    robot = load_model(name)  # the PSM has no Cartesian arm (its refusal: test_fast_step.py)
    ctrl = ResolvedRates(mode, backend="fast")
    frame = ctrl.frame(robot)
    rng = np.random.default_rng(zlib.crc32(f"{robot.name}{mode}".encode()))
    statuses = set()
    for i in range(150):
        q = random_q(robot, rng) if i % 2 else robot.home + rng.normal(size=robot.n) * 0.05
        q = np.clip(q, robot.lower, robot.upper)
        X = _near(robot, frame, q, rng, i % 3)
        ff = _ff(rng, (i // 3) % 3)
        a = ctrl.step(robot, q, X, feedforward=ff)
        b = ctrl._step_reference(robot, q, X, feedforward=ff)
        _same(a, b)
        statuses.add(b.status)
    assert {"converged", "moving", "limited"} <= statuses


STACKS = ("rcm,pose,limit_avoidance", "rcm,position,orientation", "rcm,pose,posture",
          "rcm,pose,manipulability", "rcm_pose")


@pytest.mark.parametrize("spec", STACKS)
def test_task_priority_compiled_equals_numpy_with_feedforward(arm_v1, spec):
    robot = arm_v1
    ctrl = TaskPriority.from_spec(spec, backend="reference")
    kern = compile_stack(robot, ctrl.tasks, ctrl.params, ctrl.solver)
    rng = np.random.default_rng(zlib.crc32(spec.encode()))
    statuses = set()
    for i in range(120):
        q = robot.home + rng.normal(size=robot.n) * 0.2
        q = np.clip(q, robot.lower, robot.upper)
        q0 = q.copy()
        q0[list(robot.arm.cartesian)] += rng.normal(size=len(robot.arm.cartesian)) * 1e-4
        frame = robot.arm.rcm_frame if spec == "rcm_pose" else robot.arm.eef_frame
        X = _near(robot, frame, q, rng, i % 3)
        ff = _ff(rng, (i // 3) % 3)
        ctrl.reset(robot, q0)
        for k, t in enumerate(ctrl.tasks):
            kern.set_state(k, ctrl.incision_point if isinstance(t, RcmStationary) else None)
        a = kern.step(q, X, ff)
        b = ctrl._step_reference(robot, q, X, feedforward=ff)
        _same(a, b)
        for x, y in zip(a.tasks, b.tasks, strict=True):
            assert abs(x.residual - y.residual) <= TOL
        statuses.add(b.status)
    assert "converged" in statuses and "moving" in statuses


def test_the_law_at_the_target_the_twist_is_the_feedforward(arm_v1, psm):
    for robot in (arm_v1, psm):
        for ctrl in (ResolvedRates("spherical"), ResolvedRates("spherical", backend="reference"),
                     TaskPriority(), TaskPriority(backend="reference")):
            ctrl.reset(robot, robot.home)
            X = robot.pose(robot.home, robot.arm.eef_frame)
            ff = np.array([0.01, -0.02, 0.005, 0.1, 0.0, -0.2])
            st = ctrl.step(robot, robot.home, X, feedforward=ff)
            assert st.status == "moving"  # a moving reference: never converged
            np.testing.assert_allclose(st.twist, ff, rtol=0, atol=1e-15)
            J = robot.jacobian(robot.home, robot.arm.eef_frame)
            np.testing.assert_allclose(J @ st.qd, ff, rtol=0, atol=1e-9)  # the frame moves so
            # a zero feedforward is no feedforward: converged, no motion
            st0 = ctrl.step(robot, robot.home, X, feedforward=np.zeros(6))
            assert st0.status == "converged" and not st0.qd.any()


def test_the_sum_saturates_along_its_direction(arm_v1):
    X0 = arm_v1.pose(arm_v1.home, "Link13")
    X = X0.copy()
    X[:3, 3] += (0.001, 0.0, 0.0)  # proportional term 1 mm / 50 ms = 20 mm/s along x
    ff = np.array([0.0, 0.06, 0.0, 0.0, 0.0, 3.0])  # 60 mm/s along y, 3 rad/s about z
    for backend in ("fast", "reference"):
        st = ResolvedRates("spherical", backend=backend).step(arm_v1, arm_v1.home, X,
                                                               feedforward=ff)
        v, w = st.twist[:3], st.twist[3:]
        assert abs(np.linalg.norm(v) - PRM.v_max) < 1e-15  # |(0.02, 0.06)| > v_max = 0.05
        np.testing.assert_allclose(v / np.linalg.norm(v), np.array([0.02, 0.06, 0]) /
                                   np.hypot(0.02, 0.06), atol=1e-12)
        np.testing.assert_allclose(w, [0.0, 0.0, PRM.w_max], atol=1e-12)
    np.testing.assert_array_equal(with_feedforward(np.zeros(3), np.array([0.01, 0, 0]), 0.05),
                                  [0.01, 0, 0])


def test_a_fixed_target_task_ignores_the_feedforward(arm_v1):
    """A pose task with its own fixed target does not follow the controller's target, so the
    target's velocity is not its business (both backends)."""
    X = arm_v1.pose(arm_v1.home, "Link13")
    for backend in ("fast", "reference"):
        ctrl = TaskPriority([RcmStationary(), EndEffectorPose(target=X)], backend=backend)
        ctrl.reset(arm_v1, arm_v1.home)
        st = ctrl.step(arm_v1, arm_v1.home, X, feedforward=np.full(6, 0.01))
        assert not st.qd.any()  # the fixed-target task is met, the rcm task too
        np.testing.assert_allclose(st.twist, np.full(6, 0.01))  # the report: the target's


def test_an_endoscope_arm_takes_the_roll_of_the_feedforward(tmp_path):
    """The 4-joint dVRK ECM (numpy step): the rows [v; zᵀω] follow [ff_v; zᵀff_ω]."""
    import rcmarm

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)  # no meshes here
        ecm = rcmarm.load_robot("dvrk_ecm_classic")
    X = ecm.pose(ecm.home, ecm.arm.eef_frame)
    ff = np.array([0.002, -0.001, 0.003, 0.05, -0.04, 0.1])
    st = ResolvedRates("spherical").step(ecm, ecm.home, X, feedforward=ff)
    z = ecm.arm.instrument_lines(ecm.fk(ecm.home))[1]
    J = ecm.jacobian(ecm.home, ecm.arm.eef_frame)
    np.testing.assert_allclose(J[:3] @ st.qd, ff[:3], atol=1e-9)
    assert abs(z @ J[3:] @ st.qd - z @ ff[3:]) < 1e-9


def _circle(X0, radius=0.01, speed=0.031):
    w = speed / radius

    def fn(t):
        X = X0.copy()
        a = w * t
        X[:3, 3] += radius * np.array([np.cos(a) - 1.0, np.sin(a), 0.0])
        return X

    def vel(t):
        a = w * t
        return np.array([-np.sin(a) * speed, np.cos(a) * speed, 0.0, 0.0, 0.0, 0.0])

    return fn, vel


@pytest.mark.parametrize("kind", ["spherical", "stack"])
def test_a_circle_at_31_mm_per_s_is_tracked_within_0_2_mm(arm_v1, kind):
    X0 = arm_v1.pose(arm_v1.home, "Link13")
    fn, vel = _circle(X0)

    def lag(target, feedforward=True):
        ctrl = ResolvedRates("spherical") if kind == "spherical" else TaskPriority()
        r = simulate(arm_v1, None, target, controller=ctrl, max_time=3.0,
                     feedforward=feedforward)
        assert r.status == "completed"
        p = arm_v1.fk_batch(r.q, "Link13")[:, :3, 3]
        e = np.linalg.norm(r.target[:, :3, 3] - p, axis=1)
        return e[500:].max(), r  # after the first half second (the start-up)

    plain, _ = lag(fn, feedforward=False)
    assert 1.45e-3 < plain < 1.65e-3  # n_t Δt v = 0.05 s · 31 mm/s = 1.55 mm: the lag
    fd, r = lag(fn)  # the finite difference of fn over the next period
    assert fd < 0.2e-3
    given, _ = lag(Target("trajectory", fn=fn, velocity=vel))
    assert given < 0.2e-3
    assert r.rcm_drift < 1e-6


def test_bad_feedforwards_are_control_errors(arm_v1):
    X = arm_v1.pose(arm_v1.home, "Link13")
    for ctrl in (ResolvedRates("spherical"), ResolvedRates("spherical", backend="reference"),
                 TaskPriority(), TaskPriority(backend="reference")):
        for bad, words in ((np.zeros(5), "6 numbers"), ([0, 0, np.nan, 0, 0, 0], "NaN"),
                           ("fast", "6 numbers"), (np.zeros((2, 3)), "6 numbers")):
            with pytest.raises(ControlError, match=words):
                ctrl.step(arm_v1, arm_v1.home, X, feedforward=bad)
    with pytest.raises(ControlError, match="velocity"):
        simulate(arm_v1, None, Target("trajectory", fn=lambda t: X, velocity=lambda t: [0, 1]),
                 max_time=0.01)


def test_a_user_mode_without_feedforward_runs_and_refuses_one(arm_v1):
    from rcmarm.control.modes import Spherical

    class Mine(Spherical):  # written before feedforward existed
        name = "mine"

        def task(self, robot, X, X_ref, prm):
            return self.pose_task(robot, X, X_ref, prm, self.frame(robot), self.joints(robot))

    ctrl = ResolvedRates(Mine(), backend="reference")
    X = arm_v1.pose(arm_v1.home, "Link13")
    X[:3, 3] += 0.001
    st = ctrl.step(arm_v1, arm_v1.home, X)
    assert st.status == "moving"
    with pytest.raises(ControlError, match="takes no feedforward"):
        ctrl.step(arm_v1, arm_v1.home, X, feedforward=np.zeros(6))
