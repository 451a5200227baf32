"""The compiled resolved-rates step (``rcmarm._core.StackStep`` as a one-level stack: one
``rates`` task on the DLS solver row) against ``_step_reference``.

Many random (q, target) pairs in all four modes on the bundled arm and the PSM, covering joints at
their limits (blocked and re-solved), velocity- and position-scaled steps, damping near
singularities, converged steps, the minimum-insertion-depth bound, and stalls: the same status and
blocked joints, q_next, q̇ and the twist to 1e-12, σ_min to 1e-9. A joint at a limit blocks only
for an outward rate above 1e-9 (``_RATE_TOL``), so no choice depends on rounding noise and the
statuses are always equal. Also the DLS kernel on its own, the backend selection, errors (the same
messages) and a whole simulated reach.
"""

from __future__ import annotations

import zlib
from collections import Counter

import numpy as np
import pytest

import rcmarm
from helpers import random_q
from rcmarm import _core
from rcmarm.control import STEP_STATUSES, ResolvedRates, ResolvedRatesParams
from rcmarm.control.controller import joint_bounds
from rcmarm.control.modes import Spherical
from rcmarm.control.resolved_rates import _RATE_TOL
from rcmarm.control.solvers import DampedLeastSquares
from rcmarm.kinematics.so3 import exp_so3
from rcmarm.sim import simulate

MODES = ("spherical", "full", "cartesian6", "cartesian5")
TOL = 1e-12


def _target(robot, ctrl, q, rng, kind: int):
    X = robot.pose(q, ctrl.mode.frame(robot))
    Xr = X.copy()
    if kind == 0:  # already there
        return Xr
    if kind == 1:  # inside p_eps and theta_eps
        Xr[:3, 3] += rng.normal(size=3) * 1e-6
        Xr[:3, :3] = exp_so3(rng.normal(size=3) * 1e-5) @ X[:3, :3]
        return Xr
    # the slow-down zones (small errors) or the saturated speeds (large errors)
    big = kind == 2
    Xr[:3, 3] += rng.normal(size=3) * (0.05 if big else 1e-3)
    Xr[:3, :3] = exp_so3(rng.normal(size=3) * (0.8 if big else 0.02)) @ X[:3, :3]
    return Xr


def compare(robot, ctrl, q, Xr, seen: Counter | None = None):
    a = ctrl.step(robot, q, Xr)
    b = ctrl._step_reference(robot, q, Xr)
    # A joint at a limit blocks only for an outward rate above _RATE_TOL: no rounding-noise ties.
    assert (a.status, a.blocked) == (b.status, b.blocked)
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=TOL)
    np.testing.assert_allclose(a.qd, b.qd, rtol=0, atol=TOL)
    np.testing.assert_allclose(a.twist, b.twist, rtol=0, atol=TOL)
    assert abs(a.sigma_min - b.sigma_min) <= 1e-9
    assert abs(a.damping - b.damping) <= 1e-9
    assert abs(a.scale - b.scale) <= 1e-12
    assert abs(a.position_error - b.position_error) <= 1e-12
    assert abs(a.orientation_error - b.orientation_error) <= 1e-12
    assert type(a.sigma_min) is float and type(a.scale) is float and a.tasks == ()
    if seen is not None:
        seen[b.status] += 1
        seen["blocked"] += bool(b.blocked)
        seen["damped"] += b.damping > 0
        seen["scaled"] += b.scale < 1.0 and not b.blocked
    return a, b


@pytest.mark.parametrize("mode", MODES)
def test_fast_step_equals_reference(arm_model, mode):
    robot = arm_model
    if mode.startswith("cartesian") and not robot.arm.cartesian:
        with pytest.raises(rcmarm.ControlError, match="no Cartesian joints"):  # the PSM
            ResolvedRates(mode).step(robot, robot.home, robot.pose(robot.home, "PSM1_RCM_link"))
        return
    ctrl = ResolvedRates(mode)
    rng = np.random.default_rng(zlib.crc32(f"{robot.name}/{mode}".encode()))
    seen: Counter = Counter()
    for i in range(400):
        q = random_q(robot, rng)
        if i % 3 == 0:  # a joint at one of its limits
            j = rng.integers(robot.n)
            q[j] = robot.lower[j] if rng.random() < 0.5 else robot.upper[j]
        if i % 5 == 0:  # near a limit (position scaling)
            j = rng.integers(robot.n)
            q[j] = robot.upper[j] - 1e-5
        if i % 4 == 0:  # joints at zero: aligned axes, near-singular configurations
            q[rng.integers(robot.n, size=2)] = 0.0
        compare(robot, ctrl, q, _target(robot, ctrl, q, rng, i % 4), seen)
    assert seen["converged"] > 0 and seen["moving"] + seen["limited"] + seen["stalled"] > 0
    if seen["moving"] + seen["limited"] > 0:
        assert seen["blocked"] > 0 and seen["scaled"] > 0, seen
    else:  # the PSM's Cartesian modes: no Cartesian joints, and its RCM frame precedes the roll
        assert seen["stalled"] == 400 - seen["converged"], seen


def test_damping_and_singular_configurations(psm, arm_v1):
    """Damping active (σ_min < σ₀) in many steps, up to exactly singular Jacobians."""
    seen: Counter = Counter()
    for robot in (psm, arm_v1):
        for mode in ("spherical", "full"):
            ctrl = ResolvedRates(mode)
            rng = np.random.default_rng(7)
            for i in range(200):
                q = random_q(robot, rng)
                q[robot.arm.pitch] = 0.0
                q[list(robot.arm.wrist)] = rng.choice([0.0, 1e-4, 1e-2], size=len(robot.arm.wrist))
                if i % 2:
                    q[robot.arm.instrument_roll] = 0.0
                compare(robot, ctrl, q, _target(robot, ctrl, q, rng, 2 + i % 2), seen)
    assert seen["damped"] > 50, seen


def test_minimum_insertion_depth_bound(arm_model):
    """The insertion joint held at the depth bound (a joint_bounds lower limit above the URDF
    one) is blocked when the target pulls the instrument out, and a step towards it is scaled."""
    robot = arm_model
    seen: Counter = Counter()
    for mode in ("spherical", "full"):
        ctrl = ResolvedRates(mode, params=ResolvedRatesParams(min_insertion_depth=0.03))
        rng = np.random.default_rng(11)
        ins = robot.arm.insertion
        for i in range(60):
            q = random_q(robot, rng)
            lo = joint_bounds(robot, q, robot.fk(q), ctrl.params)[0][ins]
            if not lo > robot.lower[ins] or lo + 0.02 > robot.upper[ins]:
                continue
            q[ins] = lo + (0.0 if i % 2 == 0 else 2e-5)
            X = robot.pose(q, ctrl.mode.frame(robot))
            X_rcm = robot.pose(q, robot.arm.rcm_frame)
            Xr = X.copy()
            Xr[:3, 3] += 0.5 * (X_rcm[:3, 3] - X[:3, 3])  # back towards the RCM point
            a, b = compare(robot, ctrl, q, Xr, seen)
            seen["ins_blocked"] += robot.actuated_joint_names[ins] in b.blocked
            seen["ins_scaled"] += b.scale < 1.0 and not b.blocked
            assert a.q[ins] >= lo - 1e-12
    assert seen["ins_blocked"] > 0 and seen["ins_scaled"] > 0, seen


def test_a_rate_at_rounding_level_does_not_block(arm_v1):
    """cartesian5 with no orientation error: the tilting joints' exact rates are 0 and come
    out as ±1e-17. At a limit, the sign of that noise used to decide whether they blocked (and
    the status); with the rate tolerance neither path blocks them."""
    ctrl = ResolvedRates("cartesian5")
    for j in (3, 4):  # Joint4, Joint5
        for lim in (arm_v1.lower[j], arm_v1.upper[j]):
            q = arm_v1.home.copy()
            q[j] = lim
            Xr = arm_v1.pose(q, ctrl.mode.frame(arm_v1))
            Xr[:3, 3] += [0.01, -0.02, 0.005]
            a, b = compare(arm_v1, ctrl, q, Xr)
            assert 0.0 < abs(b.qd[j]) < _RATE_TOL and b.blocked == () and b.status == "moving"


def test_all_mode_joints_blocked_stalls(arm_v1):
    ctrl = ResolvedRates("cartesian6")
    q = arm_v1.home.copy()
    joints = list(ctrl.mode.joints(arm_v1))
    q[joints] = arm_v1.upper[joints]
    X = arm_v1.pose(q, ctrl.mode.frame(arm_v1))
    for sign in (1.0, -1.0):
        Xr = X.copy()
        Xr[:3, 3] += sign * np.array([0.01, 0.02, 0.03])
        compare(arm_v1, ctrl, q, Xr)


def test_results_are_fresh_arrays_and_plain_values(arm_v1):
    ctrl = ResolvedRates("full")
    q = arm_v1.home + 0.05
    Xr = arm_v1.pose(q, 13)
    Xr[:3, 3] += 0.01
    a = ctrl.step(arm_v1, q, Xr)
    b = ctrl.step(arm_v1, q, Xr)
    assert a.q is not b.q and a.qd is not b.qd and np.array_equal(a.q, b.q)
    # the compiled step: the task-priority core's, one rates task on the DLS solver row; it
    # returns plain values (compiled.step_result's order), no task reports
    st = ctrl._fast_cache[2]
    assert type(st) is _core.StackStep
    qn, qd, tw, code, pe, oe, smin, lam, scale, blocked, reports = st.step(q, Xr)
    np.testing.assert_array_equal(qn, a.q)
    np.testing.assert_array_equal(qd, a.qd)
    assert (STEP_STATUSES[code], pe, oe, smin, lam, scale, blocked, reports) == \
        (a.status, a.position_error, a.orientation_error, a.sigma_min, a.damping, a.scale,
         a.blocked, ())
    assert tw.shape == (6,) and a.tasks == ()


# ---------------------------------------------------------------- the DLS kernel
@pytest.mark.parametrize("shape", [(6, 6), (6, 11), (6, 4), (5, 5), (5, 2), (6, 1), (6, 0),
                                   (5, 0), (3, 7)])
def test_dls_kernel_equals_the_reference_solver(shape, rng):
    m, k = shape
    dls = DampedLeastSquares(0.02, 0.02)
    for i in range(200):
        J = rng.normal(size=shape) * rng.choice([1.0, 0.3, 1e-3], size=(m, 1))
        if k >= 2 and i % 3 == 0:  # rank deficient or nearly so: damping active
            J[:, -1] = J[:, 0] * (1 + rng.choice([0.0, 1e-9, 1e-3]))
        if i % 7 == 0:
            J *= 0.01
        t = rng.normal(size=m) * 0.05
        qd, smin, lam = _core._dls(J, t, dls.sigma0, dls.lambda_max)
        ref = dls.solve(J, t)
        np.testing.assert_allclose(qd, ref.qd, rtol=0, atol=TOL * max(1.0, np.abs(ref.qd).max(initial=0.0)))
        assert abs(smin - ref.sigma_min) <= 1e-9
        assert abs(lam - ref.damping) <= 1e-9


# ---------------------------------------------------------------- backend selection
def test_backend_selection(arm_v1):
    q = arm_v1.home + 0.05
    Xr = arm_v1.pose(q, 13)
    Xr[:3, 3] += 0.01

    class MyMode(Spherical):
        name = "mine"

    class MyDLS(DampedLeastSquares):
        pass

    cases = {ResolvedRates(): True, ResolvedRates(backend="reference"): False,
             ResolvedRates(solver="pinv"): False, ResolvedRates(mode=MyMode()): False,
             ResolvedRates(solver=MyDLS()): False}
    for ctrl, fast in cases.items():
        res = ctrl.step(arm_v1, q, Xr)
        assert (ctrl._fast_cache[2] is not None) is fast
        ref = ctrl._step_reference(arm_v1, q, Xr)
        np.testing.assert_allclose(res.q, ref.q, rtol=0, atol=TOL)
    with pytest.raises(rcmarm.ControlError, match="backend"):
        ResolvedRates(backend="numba")


def test_new_parameters_rebuild_the_compiled_step(arm_v1):
    ctrl = ResolvedRates("spherical", solver=DampedLeastSquares(0.5, 0.1))
    q = arm_v1.home + 0.05
    Xr = arm_v1.pose(q, 13)
    Xr[:3, 3] += 0.02
    compare(arm_v1, ctrl, q, Xr)
    ctrl.params = ResolvedRatesParams(v_max=0.01, min_insertion_depth=0.0)
    a, b = compare(arm_v1, ctrl, q, Xr)
    assert np.linalg.norm(a.twist[:3]) == pytest.approx(0.01)
    ctrl.mode = rcmarm.control.MODES["full"]()
    compare(arm_v1, ctrl, q, Xr)


def test_errors(arm_v1):
    ctrl = ResolvedRates("spherical")
    X = arm_v1.pose(arm_v1.home, 13)
    for q in ([0.0] * 3, np.full(11, np.nan), "abc"):
        with pytest.raises(rcmarm.ConfigurationError) as fast:
            ctrl.step(arm_v1, q, X)
        with pytest.raises(rcmarm.ConfigurationError) as ref:
            ctrl._step_reference(arm_v1, q, X)
        assert str(fast.value) == str(ref.value)
    for bad in (np.eye(3), X * np.nan, "pose", [[1.0, 2.0], [3.0]], np.full((4, 4), np.inf)):
        with pytest.raises(rcmarm.ControlError, match="target") as fast:
            ctrl.step(arm_v1, arm_v1.home, bad)
        with pytest.raises(rcmarm.ControlError, match="target") as ref:
            ctrl._step_reference(arm_v1, arm_v1.home, bad)
        assert str(fast.value) == str(ref.value)


def test_a_simulated_reach_is_the_same(arm_v1):
    q0 = arm_v1.home
    X = arm_v1.pose(q0, "Link13")
    X[:3, 3] += [0.02, 0.01, -0.03]
    X[:3, :3] = exp_so3([0.0, 0.0, 0.3]) @ X[:3, :3]
    fast = simulate(arm_v1, q0, X, controller=ResolvedRates("spherical"), max_time=0.4)
    ref = simulate(arm_v1, q0, X, controller=ResolvedRates("spherical", backend="reference"),
                   max_time=0.4)
    assert fast.step_status == ref.step_status
    np.testing.assert_allclose(fast.q, ref.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.eef, ref.eef, rtol=0, atol=1e-12)


# ---------------------------------------------------------------- the set-up across the boundary
def test_step_spec_errors_name_the_key(arm_v1):
    """StackStep(model, spec): a dict of named values; a missing, unknown or malformed entry is
    a clear error naming it, never a silent default."""
    from rcmarm.kinematics.fast import compiled_model

    ctrl = ResolvedRates("spherical")
    q = arm_v1.home + 0.05
    X = arm_v1.pose(q, 13)
    ctrl.step(arm_v1, q, X)
    model = compiled_model(arm_v1)
    from rcmarm.control.compiled import step_spec

    sol = ctrl.solver
    task = {"type": _core.TASK_TYPES["rates"], "floats": (0.0, 0.0, 1.0),
            "ints": (0, arm_v1.arm.eef_frame, arm_v1.arm.car_frame,
                     *ctrl.mode.joints(arm_v1)),
            "name": "spherical", "type_name": "rates", "tracks": True, "kind": 0}
    dls = {"algorithm": "dls", "sigma0": sol.sigma0, "lambda_max": sol.lambda_max}
    good = step_spec(arm_v1, ctrl.params, dls, (task,))
    res = _core.StackStep(model, good).step(q, X)
    ref = ctrl._step_reference(arm_v1, q, X)
    np.testing.assert_allclose(res[0], ref.q, rtol=0, atol=TOL)
    cases = [
        ({k: v for k, v in good.items() if k != "v_max"}, "no 'v_max'"),
        ({**good, "vmax": 1.0}, "unknown key 'vmax'"),
        ({**good, "solver": {**dls, "algorithm": "qp"}}, "unknown algorithm 'qp'"),
        ({**good, "solver": {**dls, "rcond": 1e-6}}, "solver: unknown key 'rcond'"),
        ({**good, "solver": {"algorithm": "dls", "sigma0": 0.1}}, "solver: no 'lambda_max'"),
        ({**good, "tasks": ({**task, "ints": (5, 0, 0)},)}, "rates: ints"),
        ({**good, "tasks": ({**task, "ints": (*task["ints"], 99)},)}, "joint index 99"),
        ({**good, "tasks": (task, task)}, "one rates task"),
        ({**good, "tasks": ({k: v for k, v in task.items() if k != "kind"},)}, "task: no 'kind'"),
    ]
    for spec, msg in cases:
        with pytest.raises(ValueError, match=msg):
            _core.StackStep(model, spec)
    sns = {"algorithm": "sns", "sigma0": 0.1, "lambda_max": 0.0, "rcond": 1e-10,
           "rcond_sat": 1e-10, "bound_tol": 1e-9, "move_tol": 1e-8, "s_gap": 1e-9}
    with pytest.raises(ValueError, match="rates task needs the dls"):
        _core.StackStep(model, {**good, "solver": sns})
    with pytest.raises(TypeError, match="must be a dict"):
        _core.StackStep(model, {**good, "solver": ("dls", 0.1, 0.1)})
