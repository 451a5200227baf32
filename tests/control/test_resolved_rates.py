"""The resolved-rates controller (eqs. 15–23) in every mode, with limits and RCM safety."""

from __future__ import annotations

import os

import numpy as np
import pytest

import rcmarm
from rcmarm.control import ResolvedRates, ResolvedRatesParams
from rcmarm.sim import simulate

MODES = ("spherical", "cartesian5", "cartesian6", "full")
N_TARGETS = int(os.environ.get("RCMARM_TEST_TARGETS", "100"))


def reachable_target(robot, ctrl, rng, frac=0.12):
    """FK of a random configuration near home over the mode's joints (a reachable target)."""
    js = list(ctrl.mode.joints(robot))
    span = np.minimum(robot.upper - robot.lower, 2 * np.pi)[js]
    q = robot.home.copy()
    q[js] += rng.uniform(-frac, frac, len(js)) * span
    q = np.clip(q, robot.lower, robot.upper)
    return robot.pose(q, ctrl.mode.frame(robot))


@pytest.mark.parametrize("mode", MODES)
def test_converges_to_reachable_targets(arm_v1, mode, rng):
    ctrl = ResolvedRates(mode)
    prm = ctrl.params
    results = [simulate(arm_v1, None, reachable_target(arm_v1, ctrl, rng), controller=ctrl,
                        max_time=8.0) for _ in range(N_TARGETS)]
    ok = [r for r in results if r.converged]
    assert len(ok) >= 0.99 * len(results), [r.reason for r in results if not r.converged]
    for r in ok:
        assert r.final_position_error < prm.p_eps
        assert r.final_orientation_error < prm.theta_eps
    for r in results:
        assert np.all(np.isfinite(r.q))
        # no joint limit exceeded after integration (eq. 23), velocity limits respected
        assert np.all(r.q >= arm_v1.lower - 1e-12) and np.all(r.q <= arm_v1.upper + 1e-12)
        assert np.all(np.abs(r.qd) <= arm_v1.velocity_limit * (1 + 1e-9))
        # the commanded twist never exceeds v_max / w_max
        assert np.linalg.norm(r.twist[:, :3], axis=1).max() <= prm.v_max * (1 + 1e-12)
        if r.twist.shape[1] == 6:
            assert np.linalg.norm(r.twist[:, 3:], axis=1).max() <= prm.w_max * (1 + 1e-12)
        # the achieved motion of the driven frame stays within v_max (first order in dt)
        v = np.linalg.norm(np.diff(r.frame_pose[:, :3, 3], axis=0), axis=1) / prm.dt
        assert v.max() <= prm.v_max * 1.01


def test_speed_profile_follows_eq17_and_eq19(arm_v1):
    ctrl = ResolvedRates("spherical")
    p = ctrl.params
    X0 = arm_v1.pose(arm_v1.home, "Link13")
    q = arm_v1.home.copy()
    q[[5, 6, 7]] += [0.3, 0.2, 0.05]
    X_ref = arm_v1.pose(q, "Link13")
    r = simulate(arm_v1, None, X_ref, controller=ctrl)
    assert r.converged
    assert np.linalg.norm(X_ref[:3, 3] - X0[:3, 3]) > 3 * p.n_t * p.v_max * p.dt
    v = np.linalg.norm(r.twist[:-1, :3], axis=1)
    w = np.linalg.norm(r.twist[:-1, 3:], axis=1)
    e, th = r.position_error[:-1], r.orientation_error[:-1]
    far, mid, near = e >= p.n_t * p.v_max * p.dt, (e >= p.p_eps) & (e < p.n_t * p.v_max * p.dt), \
        e < p.p_eps
    assert far.sum() > 10 and mid.sum() > 10
    np.testing.assert_allclose(v[far], p.v_max, rtol=1e-12)  # cruise at v_max
    np.testing.assert_allclose(v[mid], e[mid] / (p.n_t * p.dt), rtol=1e-12)  # slow-down
    assert np.all(v[near] == 0.0)  # inside p_eps: no linear motion
    farw = th >= p.n_r * p.w_max * p.dt
    midw = (th >= p.theta_eps) & ~farw
    assert farw.sum() > 10 and midw.sum() > 10
    np.testing.assert_allclose(w[farw], p.w_max, rtol=1e-12)
    np.testing.assert_allclose(w[midw], th[midw] / (p.n_r * p.dt), rtol=1e-12)


def test_spherical_mode_holds_cartesian_arm_and_rcm(arm_v1, rng):
    ctrl = ResolvedRates("spherical")
    cart = list(arm_v1.arm.cartesian)
    for _ in range(5):
        q0 = arm_v1.home.copy()
        q0[cart] += rng.uniform(-0.05, 0.05, len(cart))
        r = simulate(arm_v1, q0, reachable_target(arm_v1, ctrl, rng), controller=ctrl)
        assert r.converged
        assert np.all(r.q[:, cart] == q0[cart])  # joints 1–5 never move (eq. 22)
        assert np.all(r.qd[:, cart] == 0.0)
        assert r.rcm_drift <= 1e-9


def test_psm_spherical_converges(psm, rng):
    ctrl = ResolvedRates("spherical")
    rs = [simulate(psm, None, reachable_target(psm, ctrl, rng), controller=ctrl)
          for _ in range(5)]
    assert all(r.converged for r in rs)
    assert max(r.rcm_drift for r in rs) <= 1e-12


def test_joint_at_limit_is_removed_and_others_keep_going(arm_v1):
    ctrl = ResolvedRates("spherical")
    q = arm_v1.home.copy()
    ins = arm_v1.arm.insertion
    q[ins] = arm_v1.upper[ins]  # fully inserted
    X = arm_v1.pose(q, "Link13")
    X_ref = X.copy()
    X_ref[:3, 3] += [0.01, 0.0, -0.05]  # deeper (the instrument points down at home)
    st = ctrl.step(arm_v1, q, X_ref)
    assert "Joint10" in st.blocked
    assert st.q[ins] <= arm_v1.upper[ins]
    assert st.qd[ins] == 0.0
    assert np.abs(st.qd).max() > 0  # the other joints still move
    assert st.status == "limited"


def test_velocity_limit_scales_whole_step_keeping_direction(arm_v1):
    prm = ResolvedRatesParams(v_max=5.0, w_max=50.0)  # ask far beyond the joints' limits
    ctrl = ResolvedRates("spherical", params=prm)
    q = arm_v1.home.copy()
    q2 = q.copy()
    q2[[5, 6, 9]] += [0.4, 0.3, 0.5]
    X_ref = arm_v1.pose(q2, "Link13")
    st = ctrl.step(arm_v1, q, X_ref)
    js = list(arm_v1.arm.spherical)
    task = ctrl.mode.task(arm_v1, arm_v1.fk(q), X_ref, prm)
    unscaled = ctrl.solver.solve(task.J, task.t).qd
    assert st.scale < 1.0
    assert np.all(np.abs(st.qd) <= arm_v1.velocity_limit * (1 + 1e-12))
    # the most-loaded joint runs exactly at its limit
    np.testing.assert_allclose((np.abs(st.qd[js]) / arm_v1.velocity_limit[js]).max(), 1.0)
    cos = st.qd[js] @ unscaled / (np.linalg.norm(st.qd[js]) * np.linalg.norm(unscaled))
    assert cos > 1 - 1e-12  # scaled, not clipped per component


def test_position_limit_never_exceeded_in_one_step(arm_v1):
    ctrl = ResolvedRates("spherical", params=ResolvedRatesParams(v_max=1.0, w_max=10.0))
    q = arm_v1.home.copy()
    j = arm_v1.arm.pitch
    q[j] = arm_v1.upper[j] - 1e-5  # a hair below the limit
    q2 = q.copy()
    q2[j] = arm_v1.upper[j]
    X_far = arm_v1.pose(q2, "Link13")
    X_far[:3, 3] += 0.1 * (X_far[:3, 3] - arm_v1.pose(q, "Link13")[:3, 3]) / 1e-6
    st = ctrl.step(arm_v1, q, X_far)
    assert np.all(st.q <= arm_v1.upper) and np.all(st.q >= arm_v1.lower)


def test_minimum_insertion_depth_is_kept(arm_v1):
    prm = ResolvedRatesParams(min_insertion_depth=0.05)
    ctrl = ResolvedRates("spherical", params=prm)
    a = arm_v1.arm
    X_rcm = arm_v1.pose(arm_v1.home, a.rcm_frame)
    X_ref = arm_v1.pose(arm_v1.home, a.eef_frame)
    X_ref[:3, 3] = X_rcm[:3, 3] + 0.01 * X_rcm[:3, 2]  # 10 mm past the RCM: too shallow
    r = simulate(arm_v1, None, X_ref, controller=ctrl, max_time=3.0)
    assert not r.converged and r.status in ("stalled", "no_progress")
    wrist_f = arm_v1.tree.moving_frame[arm_v1.joint_names.index("Joint12")]
    for q in r.q[:: max(1, len(r.q) // 50)]:
        X = arm_v1.fk(q)
        z = X[arm_v1.tree.moving_frame[arm_v1.joint_names.index("Joint10")], :3, 2]
        depth = (X[wrist_f, :3, 3] - X[a.rcm_frame, :3, 3]) @ z
        assert depth >= 0.05 - 1e-9


def test_target_at_rcm_is_refused(arm_v1):
    X_ref = arm_v1.pose(arm_v1.home, arm_v1.arm.rcm_frame)
    r = simulate(arm_v1, None, X_ref, mode="spherical")
    assert r.status == "refused" and "RCM" in r.reason
    assert r.steps == 0 and np.all(np.isfinite(r.position_error))


def test_unreachable_target_stalls_cleanly(arm_v1):
    X_ref = arm_v1.pose(arm_v1.home, "Link13")
    X_ref[:3, 3] += [0.0, 0.0, -0.5]  # half a metre deeper than the instrument reaches
    r = simulate(arm_v1, None, X_ref, mode="spherical", max_time=5.0)
    assert r.status == "stalled", r.reason
    assert "Joint10" in r.reason
    assert np.all(np.isfinite(r.q)) and np.all(np.isfinite(r.qd))
    assert r.t[-1] < 5.0


def test_singular_target_ends_cleanly(arm_v1):
    # The spherical arm's singularity: instrument axis along the roll axis (q7 = -45°),
    # outside the pitch limits on purpose.
    q = arm_v1.home.copy()
    q[arm_v1.arm.pitch] = -np.pi / 4
    X_ref = arm_v1.pose(q, "Link13")
    r = simulate(arm_v1, None, X_ref, mode="spherical", max_time=5.0)
    assert r.status in ("stalled", "singular", "no_progress")
    assert np.all(np.isfinite(r.q)) and np.all(np.isfinite(r.qd))
    assert np.abs(r.qd).max() <= arm_v1.velocity_limit.max()


def test_nan_target_is_an_error(arm_v1):
    X = arm_v1.pose(arm_v1.home, "Link13")
    X[0, 3] = np.nan
    with pytest.raises(rcmarm.ControlError, match="NaN"):
        simulate(arm_v1, None, X)


def test_bad_parameters():
    with pytest.raises(rcmarm.ControlError, match="dt"):
        ResolvedRatesParams(dt=-1.0)
    with pytest.raises(rcmarm.ControlError, match="v_max"):
        ResolvedRatesParams(v_max=float("nan"))
    with pytest.raises(rcmarm.ControlError, match="unknown"):
        ResolvedRatesParams.from_dict({"dtt": 1.0})
    with pytest.raises(rcmarm.ControlError, match="mode"):
        ResolvedRates("sideways")
