"""Arms with fewer than six joints to drive: the Classic ECM (yaw, pitch, insertion, roll). The
default mode drives what the arm can, the tip position and the roll about the scope axis, and
converges; messages say what was reached."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

import rcmarm
from rcmarm.control import ResolvedRates, TaskPriority, make_controller
from rcmarm.kinematics.so3 import log_so3
from rcmarm.sim import simulate

ECM = Path(__file__).parents[1] / "data" / "dvrk_ecm_classic" / "ecm.toml"


@pytest.fixture(scope="module")
def ecm() -> rcmarm.Robot:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)  # its meshes are not here
        return rcmarm.load_robot(ECM)


def _targets(ecm, rng, k):
    """Position targets off the home orientation: the tip moved 5-15 mm, any rotation asked."""
    out = []
    while len(out) < k:
        q = ecm.home + rng.uniform(-0.3, 0.3, ecm.n) * [1, 1, 0.1, 1]
        q = np.clip(q, ecm.lower + 0.05, ecm.upper - 0.05)
        X = ecm.pose(q, ecm.arm.eef_frame)
        X[:3, 3] += rng.normal(0.0, 0.005, 3)
        out.append(X)
    return out


def test_the_reduced_task_is_the_derivative_of_position_and_scope_roll(ecm, rng):
    mode = rcmarm.control.MODES["spherical"]()
    prm = rcmarm.control.ResolvedRatesParams()
    h = 1e-6
    for _ in range(5):
        q = ecm.home + rng.uniform(-0.3, 0.3, ecm.n) * [1, 1, 0.1, 1]
        X = ecm.fk(q)
        task = mode.task(ecm, X, X[ecm.arm.eef_frame], prm)
        assert task.J.shape == (4, 4)
        z = ecm.arm.instrument_lines(X)[1]
        for j in range(ecm.n):
            dq = np.zeros(ecm.n)
            dq[j] = h
            Xp, Xm = ecm.pose(q + dq, ecm.arm.eef_frame), ecm.pose(q - dq, ecm.arm.eef_frame)
            dp = (Xp[:3, 3] - Xm[:3, 3]) / (2 * h)
            droll = log_so3(Xp[:3, :3] @ Xm[:3, :3].T) @ z / (2 * h)
            np.testing.assert_allclose(task.J[:3, j], dp, atol=1e-8)
            assert task.J[3, j] == pytest.approx(droll, abs=1e-8)


@pytest.mark.parametrize("backend", ["auto", "reference"])
def test_spherical_mode_reaches_position_targets(ecm, rng, backend):
    ctrl = ResolvedRates("spherical", backend=backend)
    for X in _targets(ecm, rng, 8):
        r = simulate(ecm, None, X, controller=ctrl, max_time=5.0)
        assert r.converged, r.reason
        assert r.final_position_error < ctrl.params.p_eps
        assert "roll about the instrument axis" in r.reason


def test_full_mode_on_an_endoscope_arm_drives_the_position(ecm, rng):
    ctrl = make_controller("full", robot=ecm)
    assert isinstance(ctrl, TaskPriority)
    assert [t.type_name for t in ctrl.tasks][:2] == ["rcm", "position"]
    for X in _targets(ecm, rng, 4):
        r = simulate(ecm, None, X, mode="full", max_time=5.0)
        assert r.converged, r.reason
        assert "position" in r.reason and "no orientation task" in r.reason


def test_cartesian_modes_refuse_an_arm_without_cartesian_joints(ecm):
    X = ecm.pose(ecm.home, ecm.arm.rcm_frame)
    for mode in ("cartesian5", "cartesian6"):
        with pytest.raises(rcmarm.ControlError, match="has no Cartesian joints"):
            ResolvedRates(mode).step(ecm, ecm.home, X)


def test_a_position_stack_says_what_it_reached(arm_v1):
    X = arm_v1.pose(arm_v1.home, "Link13")
    X[:3, 3] += [0.02, 0.01, -0.01]
    X[:3, :3] = rcmarm.kinematics.so3.exp_so3([0.0, 0.0, 0.14]) @ X[:3, :3]  # 8 degrees
    r = simulate(arm_v1, None, X, controller=TaskPriority.from_spec("rcm,position"))
    assert r.converged and r.final_orientation_error > 0.1
    assert "within p_eps" in r.reason and "theta_eps" not in r.reason
    assert "no orientation task" in r.reason
