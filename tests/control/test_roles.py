"""Joint roles: a joint with no arm role to drive (a gripper, a held joint) is never driven by a
controller; its rate is exactly zero unless a task names it."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import rcmarm
from helpers import PSM_DIR, PSM_TOML, held_joint1_arm, load_model, random_q
from rcmarm.control import ResolvedRates, TaskPriority
from rcmarm.sim import simulate

STACKS = [None, "rcm,position,posture", "rcm,pose,manipulability",
          "rcm,position,orientation,posture"]


@pytest.fixture(scope="module")
def psm() -> rcmarm.Robot:
    return load_model("psm")


def test_the_psm_jaw_is_a_gripper(psm):
    jaw = psm.joint_id("jaw")
    assert psm.arm.gripper == (jaw,) and psm.arm.role(jaw) == "gripper"
    assert jaw not in psm.arm.driven and jaw not in psm.arm.wrist


@pytest.mark.parametrize("backend", ["fast", "reference"])
@pytest.mark.parametrize("spec", STACKS)
def test_full_mode_never_moves_the_jaw(psm, spec, backend, rng):
    """Limit avoidance, posture and manipulability used to drive the jaw (0 -> 0.52 rad)."""
    jaw = psm.joint_id("jaw")
    ctrl = TaskPriority.from_spec(spec, backend=backend)
    for _ in range(40):
        q = random_q(psm, rng)
        X = psm.pose(q, psm.arm.eef_frame)
        X[:3, 3] += rng.normal(0.0, 0.01, 3)
        ctrl.reset(psm, q)
        st = ctrl.step(psm, q, X)
        assert st.qd[jaw] == 0.0 and st.q[jaw] == q[jaw]


@pytest.mark.parametrize("spec", STACKS)
def test_compiled_and_numpy_agree_with_a_held_jaw(psm, spec, rng):
    f = TaskPriority.from_spec(spec, backend="fast")
    r = TaskPriority.from_spec(spec, backend="reference")
    for _ in range(60):
        q = random_q(psm, rng)
        X = psm.pose(q, psm.arm.eef_frame)
        X[:3, 3] += rng.normal(0.0, 0.01, 3)
        f.reset(psm, q)
        r.reset(psm, q)
        a, b = f.step(psm, q, X), r.step(psm, q, X)
        assert a.status == b.status and a.blocked == b.blocked
        np.testing.assert_allclose(a.qd, b.qd, atol=1e-9)
        np.testing.assert_allclose(a.sigma_min, b.sigma_min, atol=1e-9)
        for ra, rb in zip(a.tasks, b.tasks, strict=True):
            assert ra.rank == rb.rank
            assert ra.residual == pytest.approx(rb.residual, abs=1e-9)


def test_a_full_mode_reach_keeps_the_jaw_and_converges(psm):
    q0 = psm.home.copy()
    q0[psm.joint_id("jaw")] = 0.3  # holding a needle
    X = psm.pose(q0, psm.arm.eef_frame)
    X[:3, 3] += [0.01, -0.005, 0.005]
    r = simulate(psm, q0, X, mode="full", max_time=5.0)
    assert r.converged and r.rcm_drift < 1e-5
    assert np.all(r.q[:, psm.joint_id("jaw")] == 0.3)
    for mode in ("spherical", "full"):
        rr = simulate(psm, q0, X, controller=ResolvedRates(mode), max_time=5.0)
        assert rr.converged and np.all(rr.q[:, psm.joint_id("jaw")] == 0.3)


def test_a_task_that_names_the_jaw_drives_it(psm):
    jaw = psm.joint_id("jaw")
    q = psm.home.copy()
    q_ref = q.copy()
    q_ref[jaw] = 0.4
    for backend in ("fast", "reference"):
        ctrl = TaskPriority.from_spec(
            {"tasks": [{"type": "rcm"}, {"type": "pose"},
                       {"type": "posture", "joints": ["jaw"], "q_ref": q_ref.tolist()}]},
            backend=backend)
        X = psm.pose(q, psm.arm.eef_frame)
        X[:3, 3] += [0.005, 0.0, 0.0]
        st = ctrl.step(psm, q, X)
        assert st.qd[jaw] > 0.1


def test_held_joints_are_never_driven(tmp_path):
    """A set-up joint on its brake: held, not Cartesian; full mode moves the rest."""
    robot = held_joint1_arm(tmp_path)
    j1 = robot.joint_id("Joint1")
    assert robot.arm.role(j1) == "held" and j1 not in robot.arm.driven
    X = robot.pose(robot.home, robot.arm.eef_frame)
    X[:3, 3] += [0.01, 0.01, -0.01]
    for ctrl in (TaskPriority(), ResolvedRates("full"), ResolvedRates("cartesian5")):
        ctrl.reset(robot, robot.home)
        st = ctrl.step(robot, robot.home, X if ctrl.frame(robot) == robot.arm.eef_frame
                       else robot.pose(robot.home, robot.arm.rcm_frame) @ _shift())
        assert st.qd[j1] == 0.0


def _shift() -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [0.005, 0.0, 0.0]
    return T


def test_a_joint_in_two_roles_is_refused(tmp_path):
    text = (PSM_TOML.read_text().replace('gripper_joints = ["jaw"]', 'gripper_joints = ["jaw", '
                                         '"wrist_yaw"]'))
    p = tmp_path / "psm.toml"
    p.write_text(text.replace('urdf = "psm.urdf"', f'urdf = "{PSM_DIR / "psm.urdf"}"'))
    with pytest.raises(rcmarm.ArmDescriptionError, match="wrist_yaw"), warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)  # the PSM's meshes are not here
        rcmarm.load_robot(p)


def test_the_gripper_has_its_own_command(psm):
    from rcmarm.control import gripper_step

    jaw = psm.joint_id("jaw")
    q = psm.home.copy()
    v = psm.velocity_limit[jaw]
    q1 = gripper_step(psm, q, 0.5, 1e-3)
    assert q1[jaw] == pytest.approx(min(0.5, v * 1e-3)) and np.all(np.delete(q1 - q, jaw) == 0)
    assert gripper_step(psm, q, 0.5, 1e-3, rate=0.2)[jaw] == pytest.approx(2e-4)
    with pytest.raises(rcmarm.ControlError, match="outside the limits"):
        gripper_step(psm, q, 10.0, 1e-3)
    with pytest.raises(rcmarm.ArmDescriptionError, match="no gripper"):
        gripper_step(rcmarm.load_robot(), rcmarm.load_robot().home, 0.1, 1e-3)
    # in a run: the arm reaches its target, the jaw its value, each by its own command
    X = psm.pose(q, psm.arm.eef_frame)
    X[:3, 3] += [0.005, 0.0, 0.0]
    r = simulate(psm, q, X, mode="full", jaw=0.3, max_time=5.0)
    assert r.converged
    jaws = r.q[:, jaw]
    assert np.all(np.diff(jaws) >= 0) and jaws[-1] > 0.0
    assert np.all(np.abs(np.diff(jaws)) <= v * 1e-3 + 1e-15)
