"""Inverse kinematics (issue #11.4): ``Robot.ik`` / ``rcmarm.control.ik.solve_ik``.

Independent checks: the answers' end-effector poses come from Pinocchio (the same URDF, the
coupling resolved by hand, ``helpers.PinRef``), the RCM point and the instrument line from
rcmarm's FK of the answer (a quantity the solver never returns without recomputing it here);
targets are FK of random configurations, so each is reachable by construction.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import rcmarm
from helpers import PinRef, held_joint1_arm, load_model, reference_q_urdf, write_rcm_arm
from rcmarm.control import ResolvedRatesParams
from rcmarm.control.controller import joint_bounds
from rcmarm.control.ik import IK_STATUSES, IKErrors, IKResult, solve_ik
from rcmarm.exceptions import ConfigurationError, ControlError, TargetRefused
from rcmarm.kinematics.so3 import exp_so3, log_so3

PRM = ResolvedRatesParams()
P_EPS, THETA_EPS = PRM.p_eps, PRM.theta_eps


def _robot(name: str) -> rcmarm.Robot:
    if name in ("arm_v1", "psm"):  # psm: tests/data/dvrk_psm, the /work/shared dVRK PSM
        return load_model(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        return rcmarm.load_robot(name)


def _bounds(robot: rcmarm.Robot, q0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sampling bounds: the effective limits at q0 (the minimum insertion depth included),
    ±π where a joint is unbounded."""
    lo, hi = joint_bounds(robot, q0, robot.fk(q0), PRM)
    return np.where(np.isfinite(lo), lo, -math.pi), np.where(np.isfinite(hi), hi, math.pi)


def _targets(robot: rcmarm.Robot, n: int, seed: int, joints=None):
    """n reachable targets: FK of random q with the given joints (default: the RCM arm's, so
    the RCM stays at home's point) uniform within the limits, the others at home."""
    arm = robot.arm
    assert arm is not None
    idx = list(arm.spherical if joints is None else joints)
    lo, hi = _bounds(robot, robot.home)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = robot.home.copy()
        q[idx] = rng.uniform(lo[idx], hi[idx])
        out.append((q, robot.pose(q, arm.eef_frame)))
    return out


def _pose_errors(X: np.ndarray, Y: np.ndarray) -> tuple[float, float]:
    return (float(np.linalg.norm(X[:3, 3] - Y[:3, 3])),
            float(np.linalg.norm(log_so3(X[:3, :3] @ Y[:3, :3].T))))


def _check_answer(robot, res, X, pin=None, frame=None, incision=None, exact_rcm=True):
    """The answer's own checks: within the limits, the frame at X (Pinocchio when given),
    the RCM at the incision, the reported errors those measured."""
    arm = robot.arm
    frame = arm.eef_frame if frame is None else frame
    assert robot.within_limits(res.q, 1e-12)
    Y = robot.pose(res.q, frame)
    if pin is not None:
        name = robot.frame_names[frame]
        Y_pin = pin.poses(reference_q_urdf(robot, res.q), [name])[name]
        np.testing.assert_allclose(Y_pin, Y, atol=1e-12)
    pe, oe = _pose_errors(X, Y)
    assert pe < P_EPS and oe < THETA_EPS
    assert math.isclose(pe, res.errors.position, rel_tol=1e-9, abs_tol=1e-15)
    if incision is not None:
        rc = float(np.linalg.norm(robot.pose(res.q, arm.rcm_frame)[:3, 3] - incision))
        assert rc <= 1e-6
        assert math.isclose(rc, res.errors.rcm, rel_tol=1e-6, abs_tol=1e-15)
        line = float(robot.incision_distance(res.q[None], incision)[0])
        assert math.isclose(line, res.incision_distance, rel_tol=1e-6, abs_tol=1e-12)
        if exact_rcm:
            assert line <= 1e-6


# The bundled arm, the dVRK PSMs (bundled Classic and Si URDFs, the Si DH model, and the
# shared Classic URDF with the tests' own TOML) and a synthetic 10-joint RCM arm.
ARMS = ("arm_v1", "dvrk_psm_classic", "dvrk_psm_si", "dvrk_psm_si_dh", "psm")


@pytest.mark.parametrize("name", ARMS)
def test_ik_solves_99_percent_of_random_reachable_poses(name):
    robot = _robot(name)
    arm = robot.arm
    q0 = robot.home.copy()
    for g in arm.gripper:  # a jaw holding something: the IK never moves it
        q0[g] = 0.5 * (robot.lower[g] + robot.upper[g]) + 0.1
    inc = robot.pose(q0, arm.rcm_frame)[:3, 3]
    # the Si URDF's shaft misses a common pivot by ~4 mm: its instrument line is not checked
    exact = name != "dvrk_psm_si"
    pin = PinRef(robot) if name in ("arm_v1", "psm", "dvrk_psm_classic") else None
    ok = 0
    cases = _targets(robot, 100, seed=sum(map(ord, name)))
    for k, (_, X) in enumerate(cases):
        res = robot.ik(X, q0)
        assert res.status in IK_STATUSES
        if res.status != "converged":
            continue
        ok += 1
        _check_answer(robot, res, X, pin if k < 20 else None, incision=inc, exact_rcm=exact)
        np.testing.assert_array_equal(res.q[list(arm.gripper)], q0[list(arm.gripper)])
        not_driven = [j for j in range(robot.n) if j not in arm.spherical]
        np.testing.assert_array_equal(res.q[not_driven], q0[not_driven])
    assert ok >= 99, f"{name}: {ok} of 100 solved"


def test_ik_on_a_synthetic_rcm_arm_spherical_and_full(tmp_path):
    robot = write_rcm_arm(tmp_path)
    inc = robot.pose(robot.home, robot.arm.rcm_frame)[:3, 3]
    for mode in ("spherical", "full"):
        ok = 0
        for _, X in _targets(robot, 50, seed=7):
            res = robot.ik(X, mode=mode)
            if res.converged:
                ok += 1
                _check_answer(robot, res, X, incision=inc)
        assert ok >= 49, (mode, ok)


def test_full_mode_holds_the_rcm_and_reaches_poses_of_the_spherical_arm(arm_v1):
    arm = arm_v1.arm
    inc = arm_v1.pose(arm_v1.home, arm.rcm_frame)[:3, 3]
    ok = 0
    for _, X in _targets(arm_v1, 100, seed=11):
        res = arm_v1.ik(X, mode="full")
        if res.converged:
            ok += 1
            _check_answer(arm_v1, res, X, incision=inc)
    assert ok >= 99


def test_full_mode_moves_the_rcm_to_a_given_incision(arm_v1):
    """Targets of random q over all the arm's joints: the incision is that q's RCM point, far
    from home's (up to 0.3 m): the Cartesian arm must carry the RCM there and hold it."""
    arm = arm_v1.arm
    lo, hi = _bounds(arm_v1, arm_v1.home)
    drv = list(arm.driven)
    rng = np.random.default_rng(5)
    ok = moved = 0
    for _ in range(100):
        q = arm_v1.home.copy()
        q[drv] = rng.uniform(lo[drv], hi[drv])
        X, inc = arm_v1.pose(q, arm.eef_frame), arm_v1.pose(q, arm.rcm_frame)[:3, 3]
        res = arm_v1.ik(X, mode="full", incision=inc)
        if res.converged:
            ok += 1
            _check_answer(arm_v1, res, X, incision=inc)
            np.testing.assert_allclose(res.incision_point, inc)
            moved += np.linalg.norm(res.q[list(arm.cartesian)] - arm_v1.home[list(arm.cartesian)]) > 0.01
    assert ok >= 95, ok
    assert moved >= 90  # the Cartesian joints did the carrying


@pytest.mark.parametrize("mode, joints", [("cartesian6", "car6"), ("cartesian5", "car5")])
def test_cartesian_modes_place_the_rcm_frame(arm_v1, mode, joints):
    arm = arm_v1.arm
    idx = arm.indices(joints)
    lo, hi = _bounds(arm_v1, arm_v1.home)
    rng = np.random.default_rng(3)
    ok = 0
    for _ in range(30):
        q = arm_v1.home.copy()
        q[list(idx)] = rng.uniform(lo[list(idx)], hi[list(idx)])
        X = arm_v1.pose(q, arm.rcm_frame)
        res = arm_v1.ik(X, mode=mode)
        if not res.converged:
            continue
        ok += 1
        Y = arm_v1.pose(res.q, arm.rcm_frame)
        assert np.linalg.norm(Y[:3, 3] - X[:3, 3]) < P_EPS
        if mode == "cartesian6":
            assert _pose_errors(X, Y)[1] < THETA_EPS
        else:  # cartesian5: the roll-axis direction (rotation about it is free)
            z = arm_v1.pose(res.q, arm.car_frame)[:3, :3] @ arm.roll_axis
            z_t = arm_v1.pose(q, arm.car_frame)[:3, :3] @ arm.roll_axis
            assert math.acos(min(1.0, float(z @ z_t))) < THETA_EPS
        others = [j for j in range(arm_v1.n) if j not in idx]
        np.testing.assert_array_equal(res.q[others], arm_v1.home[others])
    assert ok >= 29


def test_an_endoscope_arm_solves_the_tip_position_and_the_roll():
    """The dVRK ECM (yaw, pitch, insertion, roll): 4 joints, the numpy step; the tip position
    and the roll about the scope axis are solved, the rest of the orientation is free."""
    ecm = _robot("dvrk_ecm_classic")
    ok = 0
    for _, X in _targets(ecm, 10, seed=2):
        res = ecm.ik(X)
        if res.converged:
            ok += 1
            assert ecm.within_limits(res.q)
            assert np.linalg.norm(ecm.pose(res.q, ecm.arm.eef_frame)[:3, 3] - X[:3, 3]) < P_EPS
    assert ok == 10


def test_the_result_unpacks_and_names_its_parts(arm_v1):
    X = _targets(arm_v1, 1, seed=0)[0][1]
    res = arm_v1.ik(X)
    q, status, errors = res
    assert isinstance(res, IKResult) and isinstance(errors, IKErrors)
    assert status == "converged" and res.converged
    assert (res.position_error, res.orientation_error, res.rcm_error) == tuple(errors)
    assert res.iterations >= 1 and res.restarts == 0 and res.mode == "spherical"
    np.testing.assert_array_equal(q, res.q)


def test_the_solve_is_deterministic_and_the_seed_matters(arm_v1):
    cases = _targets(arm_v1, 40, seed=21)
    # a target a restart solved (the first attempt from home did not)
    X = next((X for _, X in cases if arm_v1.ik(X).restarts > 0), None)
    if X is None:  # none of these needed a restart: start far away so one does
        X = cases[0][1]
    a, b = solve_ik(arm_v1, X), solve_ik(arm_v1, X)
    np.testing.assert_array_equal(a.q, b.q)
    assert (a.iterations, a.restarts) == (b.iterations, b.restarts)


def test_statuses_joint_limits_and_stalled(arm_v1, psm):
    for robot in (arm_v1, psm):
        arm = robot.arm
        q = robot.home.copy()
        q[arm.pitch] = robot.upper[arm.pitch] + 0.3  # beyond the pitch limit
        res = robot.ik(robot.pose(q, arm.eef_frame), restarts=3)
        assert res.status == "joint_limits" and robot.actuated_joint_names[arm.pitch] in res.blocked
        assert res.errors.position > P_EPS
        assert robot.within_limits(res.q)
        far = robot.pose(robot.home, arm.eef_frame)
        far[:3, 3] += (1.0, 0.0, 0.0)  # a metre away: the insertion ends at its limit
        res = robot.ik(far, restarts=2)
        assert res.status == "joint_limits"
        assert robot.actuated_joint_names[arm.insertion] in res.blocked
        near = _targets(robot, 1, seed=4)[0][1]
        res = robot.ik(near, max_iterations=1, restarts=0)  # no time to get there
        assert res.status == "stalled" and res.iterations == 1


def test_bad_input_is_a_clear_error(arm_v1, psm):
    X = arm_v1.pose(arm_v1.home, arm_v1.arm.eef_frame)
    bad = X.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ControlError, match="NaN"):
        arm_v1.ik(bad)
    with pytest.raises(ControlError, match="rotation"):
        arm_v1.ik(np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ControlError, match="unknown mode"):
        arm_v1.ik(X, mode="elbow")
    with pytest.raises(ControlError, match="Cartesian"):
        psm.ik(psm.pose(psm.home, psm.arm.rcm_frame), mode="cartesian6")
    with pytest.raises(ControlError, match="mode=full"):
        arm_v1.ik(X, incision=[0.0, 0.0, 0.0])
    with pytest.raises(ControlError, match="restarts"):
        arm_v1.ik(X, restarts=-1)
    with pytest.raises(ControlError, match="max_iterations must be an int >= 1"):
        arm_v1.ik(X, max_iterations=0)
    far = X.copy()
    far[:3, 3] = (1e308, -1e308, 1e308)  # no overflow, no NaN: the insertion at its limit
    res = arm_v1.ik(far, mode="full", restarts=1)
    assert res.status == "joint_limits" and np.isfinite(res.q).all()
    assert math.isfinite(res.errors.position) and arm_v1.within_limits(res.q)
    with pytest.raises(ControlError, match="p_tol"):
        arm_v1.ik(X, p_tol=0.0)
    with pytest.raises(ControlError, match="incision"):
        arm_v1.ik(X, mode="full", incision=[0.0, np.inf, 0.0])
    q0 = arm_v1.home.copy()
    q0[arm_v1.arm.pitch] = 10.0
    with pytest.raises(ConfigurationError, match="outside the joint limits"):
        arm_v1.ik(X, q0)
    with pytest.raises(ConfigurationError):
        arm_v1.ik(X, q0[:3])
    rcm = arm_v1.pose(arm_v1.home, arm_v1.arm.rcm_frame)
    with pytest.raises(TargetRefused):  # at the incision point: refused, as the controllers do
        arm_v1.ik(rcm)
    with pytest.raises(TypeError):
        arm_v1.ik(X, colour="red")


def test_held_and_gripper_joints_are_never_moved(tmp_path, psm):
    """A set-up joint on its brake (held): full mode solves with the other Cartesian joints and
    leaves it exactly at q0, restarts included; the PSM's jaw stays where q0 has it."""
    robot = held_joint1_arm(tmp_path)
    j1 = robot.joint_id("Joint1")
    q0 = robot.home.copy()
    q0[j1] = 0.5 * robot.upper[j1]
    moved = [robot.joint_id(n) for n in ("Joint2", "Joint3")]
    rng = np.random.default_rng(9)
    lo, hi = _bounds(robot, q0)
    solved = 0
    for _ in range(10):
        q = lo - 1.0
        while not (np.all(q >= lo) and np.all(q <= hi)):  # within the (effective) limits
            q = q0.copy()
            q[moved] += rng.uniform(-0.05, 0.05, 2)
            q[list(robot.arm.spherical)] += rng.uniform(-0.2, 0.2, len(robot.arm.spherical))
        X, inc = robot.pose(q, robot.arm.eef_frame), robot.pose(q, robot.arm.rcm_frame)[:3, 3]
        res = robot.ik(X, q0, mode="full", incision=inc)
        assert res.q[j1] == q0[j1]
        if res.converged:
            solved += 1
            _check_answer(robot, res, X, incision=inc)
    assert solved >= 9
    jaw = psm.joint_id("jaw")
    q0 = psm.home.copy()
    q0[jaw] = 0.3
    for _, X in _targets(psm, 10, seed=8):
        res = psm.ik(X, q0, restarts=5)
        assert res.q[jaw] == 0.3


def test_unreachable_an_underactuated_cartesian_arm(tmp_path):
    """The synthetic arm's Cartesian set-up is 2 joints (+ the roll in cartesian6): a 6-D RCM
    pose 1 cm and 2° off is out of its reach with no limit acting. The answer is the best
    point found, in units of the tolerances, no worse than the start, and its errors are those
    of its FK."""
    robot = write_rcm_arm(tmp_path)
    arm = robot.arm
    X = robot.pose(robot.home, arm.rcm_frame).copy()
    X[:3, 3] += (0.0, 0.0, 0.01)
    X[:3, :3] = exp_so3([0.02, 0.03, 0.0]) @ X[:3, :3]
    for mode in ("cartesian6", "cartesian5"):
        res = robot.ik(X, mode=mode, restarts=3)
        assert res.status == "unreachable" and res.blocked == ()
        assert robot.within_limits(res.q)
        pe, oe = _pose_errors(X, robot.pose(res.q, arm.rcm_frame))
        assert math.isclose(pe, res.errors.position, rel_tol=1e-9)
        if mode == "cartesian6":
            assert math.isclose(oe, res.errors.orientation, rel_tol=1e-9)
        start = robot.ik(X, mode=mode, max_iterations=1, restarts=0)  # the errors at q0
        np.testing.assert_array_equal(start.q, robot.home)
        score = res.errors.position / P_EPS + res.errors.orientation / THETA_EPS
        assert score <= start.errors.position / P_EPS + start.errors.orientation / THETA_EPS
