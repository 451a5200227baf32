"""The Controller contract: every controller, the shared safety rules at the current q, no
stale state (parameters are immutable values; the incision point follows the run)."""

from __future__ import annotations

import numpy as np
import pytest

import rcmarm
import rcmarm.sim
from rcmarm.control import Controller, ResolvedRates, ResolvedRatesParams, TaskPriority
from rcmarm.control.controller import joint_bounds, validate_pose
from rcmarm.control.solvers import DampedLeastSquares
from rcmarm.control.tasks import RcmStationary
from rcmarm.exceptions import NotCompilable, TargetRefused

CONTROLLERS = [
    lambda: ResolvedRates("spherical"),
    lambda: ResolvedRates("cartesian5"),
    lambda: ResolvedRates("cartesian6"),
    lambda: ResolvedRates("full"),
    lambda: TaskPriority(),
    lambda: TaskPriority.from_spec("rcm,position,posture", backend="reference"),
]


def _moved_setup(robot):
    """q with the Cartesian set-up moved ~58 mm off home (the RCM moves with it)."""
    q = robot.home.copy()
    for j, d in zip(robot.arm.cartesian[:3], (0.04, -0.03, 0.03), strict=True):
        q[j] = np.clip(q[j] + d, robot.lower[j], robot.upper[j])
    return q


@pytest.mark.parametrize("make", CONTROLLERS)
def test_every_controller_keeps_the_contract(arm_v1, make):
    ctrl = make()
    assert isinstance(ctrl, Controller)
    f = ctrl.frame(arm_v1)
    assert f in (arm_v1.arm.eef_frame, arm_v1.arm.rcm_frame)
    assert ctrl.name in ("spherical", "cartesian5", "cartesian6", "full")
    q = arm_v1.home
    ctrl.reset(arm_v1, q)
    X = arm_v1.pose(q, f)
    X[:3, 3] += [0.004, -0.003, 0.002]
    X = ctrl.check_target(arm_v1, q, X)
    st = ctrl.step(arm_v1, q, X)
    assert st.status in rcmarm.control.STEP_STATUSES and st.q.shape == (arm_v1.n,)
    # a step toward the target reduces the error (first order: the rates are J^+ t)
    e0 = np.linalg.norm(arm_v1.pose(q, f)[:3, 3] - X[:3, 3])
    e1 = np.linalg.norm(arm_v1.pose(st.q, f)[:3, 3] - X[:3, 3])
    assert e1 < e0


@pytest.mark.parametrize("mode", ["spherical", "full"])
def test_clearance_is_measured_at_the_current_rcm(arm_v1, mode):
    """With the set-up moved off home, a tip target 0.5 mm from the actual RCM is refused,
    and one at home's RCM point (now far from the RCM) is not."""
    ctrl = rcmarm.control.make_controller(mode)
    q = _moved_setup(arm_v1)
    p_rcm = arm_v1.pose(q, "rcm")[:3, 3]
    p_home = arm_v1.pose(arm_v1.home, "rcm")[:3, 3]
    assert np.linalg.norm(p_rcm - p_home) > 0.05
    X = arm_v1.pose(q, ctrl.frame(arm_v1))
    X[:3, 3] = p_rcm + [0.0005, 0.0, 0.0]
    with pytest.raises(TargetRefused) as e:
        ctrl.check_target(arm_v1, q, X)
    assert e.value.reason == "rcm_clearance" and e.value.distance == pytest.approx(5e-4)
    X[:3, 3] = p_home + [0.0005, 0.0, 0.0]
    ctrl.check_target(arm_v1, q, X)  # accepted
    r = rcmarm.sim.simulate(arm_v1, q, X, controller=ctrl, max_time=0.01)
    assert r.status != "refused"


def test_the_rcm_frame_targets_have_no_clearance(arm_v1):
    ctrl = ResolvedRates("cartesian6")
    X = arm_v1.pose(arm_v1.home, "rcm")
    ctrl.check_target(arm_v1, arm_v1.home, X)


def test_malformed_targets_are_refused():
    X = np.eye(4)
    X[3] = [0.0, 0.0, 0.1, 1.0]
    with pytest.raises(rcmarm.ControlError, match="bottom row"):
        validate_pose(X)
    Y = np.eye(4)
    Y[:3, :3] *= 1.01
    with pytest.raises(rcmarm.ControlError, match="rotation"):
        validate_pose(Y)
    with pytest.raises(rcmarm.ControlError, match="NaN"):
        validate_pose(np.full((4, 4), np.nan))
    with pytest.raises(rcmarm.ControlError, match="4x4"):
        validate_pose(np.eye(3))


def test_parameters_are_immutable_and_a_new_value_rebuilds_the_step(arm_v1):
    """Changing a solver's sigma0 in place used to leave the compiled step on the old value."""
    ctrl = ResolvedRates("spherical", solver=DampedLeastSquares(0.02, 0.02))
    with pytest.raises(rcmarm.ControlError, match="immutable"):
        ctrl.solver.sigma0 = 0.5
    tp = TaskPriority()
    with pytest.raises(rcmarm.ControlError, match="immutable"):
        tp.tasks[0].gain = 50.0
    with pytest.raises((rcmarm.ControlError, AttributeError)):  # sns: a frozen dataclass
        tp.solver.lambda_max = 0.3
    # a changed copy, assigned, is what the next step runs (compiled equals reference)
    q = arm_v1.home + 0.05
    X = arm_v1.pose(q, "Link13")
    X[:3, 3] += 0.01
    ctrl.step(arm_v1, q, X)
    ctrl.solver = ctrl.solver.replace(sigma0=0.5, lambda_max=0.5)
    ref = ResolvedRates("spherical", solver=DampedLeastSquares(0.5, 0.5), backend="reference")
    a, b = ctrl.step(arm_v1, q, X), ref.step(arm_v1, q, X)
    assert b.damping > 0.1
    assert a.damping == pytest.approx(b.damping, abs=1e-12)
    np.testing.assert_allclose(a.qd, b.qd, atol=1e-12)


def test_replace_names_unknown_parameters():
    t = RcmStationary(gain=3.0)
    assert t.replace(gain=5.0).gain == 5.0 and t.gain == 3.0
    with pytest.raises(rcmarm.ControlError, match="gian"):
        t.replace(gian=5.0)


def test_backend_fast_refuses_what_has_no_compiled_form(arm_v1):
    with pytest.raises(NotCompilable, match="pinv"):
        ResolvedRates("spherical", solver="pinv", backend="fast").step(
            arm_v1, arm_v1.home, arm_v1.pose(arm_v1.home, "Link13"))
    with pytest.warns(rcmarm.control.SlowPathWarning, match="numpy"):
        ResolvedRates("spherical", solver="pinv").step(
            arm_v1, arm_v1.home, arm_v1.pose(arm_v1.home, "Link13"))
    with pytest.raises(rcmarm.ControlError, match="backend"):
        TaskPriority(backend="fastest")


@pytest.mark.parametrize("backend", ["fast", "reference"])
def test_a_reused_controller_never_drags_the_rcm_to_a_stale_incision_point(arm_v1, backend):
    """A TaskPriority that ran at home, then is stepped (no reset) from a configuration
    whose set-up was moved: it holds the RCM where the arm now is."""
    ctrl = TaskPriority(backend=backend)
    q = arm_v1.home
    X = arm_v1.pose(q, "Link13")
    X[:3, 3] += [0.01, 0.0, -0.01]
    for _ in range(20):
        q = ctrl.step(arm_v1, q, X).q
    q1 = _moved_setup(arm_v1)  # moved by hand: 58 mm
    p1 = arm_v1.pose(q1, "rcm")[:3, 3]
    X1 = arm_v1.pose(q1, "Link13")
    X1[:3, 3] += [0.01, 0.005, -0.01]
    q = q1
    for _ in range(1000):
        q = ctrl.step(arm_v1, q, X1).q
    assert np.linalg.norm(arm_v1.pose(q, "rcm")[:3, 3] - p1) < 1e-5
    np.testing.assert_allclose(ctrl.incision_point, p1, atol=1e-15)


@pytest.mark.parametrize("backend", ["fast", "reference"])
def test_a_servo_lagging_plant_is_not_an_external_change(arm_v1, backend):
    """Measured q that lags the command (a first-order servo) keeps the run's incision point."""
    ctrl = TaskPriority(backend=backend)
    q = arm_v1.home.copy()
    ctrl.reset(arm_v1, q)
    p0 = ctrl.incision_point.copy()
    X = arm_v1.pose(q, "Link13")
    X[:3, 3] += [0.02, 0.0, -0.01]
    q_des = q.copy()
    a = 1.0 - np.exp(-1e-3 / 0.02)
    for _ in range(500):
        st = ctrl.step(arm_v1, q, X)
        q_des = q_des + (st.q - q)
        q = q + (q_des - q) * a
    np.testing.assert_array_equal(ctrl.incision_point, p0)


@pytest.mark.parametrize("mode", ["spherical", "full"])
def test_converged_means_within_the_tolerances(arm_v1, mode):
    """Extreme but valid parameters (n_t = 1e308) make the commanded speed underflow; the step
    must not read converged 37 mm from the target."""
    prm = ResolvedRatesParams(n_t=1e308, n_r=1e308)
    ctrl = (ResolvedRates(mode, params=prm, backend="reference") if mode == "spherical"
            else TaskPriority(params=prm, backend="reference"))
    q = arm_v1.home
    X = arm_v1.pose(q, "Link13")
    X[:3, 3] += [0.02, 0.02, -0.02]
    st = ctrl.step(arm_v1, q, X)
    assert st.position_error > 0.03 and st.status != "converged"


def test_insertion_depth_is_measured_from_the_current_rcm(arm_v1):
    prm = ResolvedRatesParams(min_insertion_depth=0.03)
    for q in (arm_v1.home, _moved_setup(arm_v1)):
        X = arm_v1.fk(q)
        lo, _ = joint_bounds(arm_v1, q, X, prm)
        a = arm_v1.arm
        z = X[a.insertion_frame, :3, :3] @ a.insertion_axis
        depth = (X[a.depth_frame, :3, 3] - X[a.rcm_frame, :3, 3]) @ z
        # at the bound, the depth is exactly the minimum
        assert lo[a.insertion] == pytest.approx(q[a.insertion] + 0.03 - depth, abs=1e-15)


def test_reset_at_home_then_a_step_elsewhere_starts_the_run_there(arm_v1):
    """reset() defaults to home; a first step from a q whose set-up is elsewhere takes the
    incision point there (both backends, the same point)."""
    q1 = _moved_setup(arm_v1)
    p1 = arm_v1.pose(q1, "rcm")[:3, 3]
    X = arm_v1.pose(q1, "Link13")
    X[:3, 3] += [0.005, 0.0, 0.0]
    for backend in ("fast", "reference"):
        ctrl = TaskPriority(backend=backend)
        ctrl.reset(arm_v1)
        st = ctrl.step(arm_v1, q1, X)
        np.testing.assert_allclose(ctrl.incision_point, p1, atol=1e-15)
        assert st.tasks[0].residual < 1e-9  # the RCM task holds (no pull toward home's point)
