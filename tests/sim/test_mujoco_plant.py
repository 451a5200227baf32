"""The MuJoCo plant behind the Plant contract, and simulate(plant=...): a real MuJoCo model of
the arm under rcmarm's controller (gravity, servos, the port), noise and latency."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import mujoco
import numpy as np
import pytest

import rcmarm
from rcmarm.exceptions import ConfigurationError, ControlError
from rcmarm.sim import KinematicPlant, make_plant, simulate
from rcmarm.sim.mujoco_plant import MujocoPlant, PlantDiverged
from rcmarm.sim.plant import PLANT_REGISTRY
from rcmarm.sim.sensing import Sensed
from rcmarm.sim.simulate import SIM_STATUSES


@pytest.fixture(scope="module")
def robot():
    return rcmarm.load_robot()


def _offset(robot, dp, q=None):
    q = robot.home if q is None else q
    X = robot.pose(q, robot.arm.eef_frame)
    X[:3, 3] += dp
    return X


DEFAULT = [0.02, 0.01, -0.03]  # the README's reach


def test_registered_and_the_contract(robot):
    assert PLANT_REGISTRY["mujoco"] == "rcmarm.sim.mujoco_plant:MujocoPlant"
    p = make_plant("mujoco", gravity_compensation=True)
    assert isinstance(p, MujocoPlant) and p.name == "mujoco" and not p.paced
    q0 = robot.home
    p.start(robot, q0)
    s = p.read()
    assert s.t == 0.0 and np.array_equal(s.q, q0) and not s.qd.any()
    s.q[0] = 1.0
    assert p.read().q[0] == q0[0]  # copies
    q1 = np.clip(q0 + 0.05, robot.lower, robot.upper)
    p.write(q1, np.zeros(robot.n))
    for _ in range(1000):
        p.advance(0.001)
    s = p.read()
    assert s.t == pytest.approx(1.0, abs=1e-12)
    assert np.abs(s.q - q1).max() < 2e-3 and np.abs(s.qd).max() < 1e-2  # settled there
    # the measured state is MuJoCo's own
    qadr = [p.model.jnt_qposadr[mujoco.mj_name2id(p.model, mujoco.mjtObj.mjOBJ_JOINT, j)]
            for j in robot.actuated_joint_names]
    assert np.array_equal(s.q, p.data.qpos[qadr])
    with pytest.raises(ConfigurationError, match="set-point"):
        p.write(np.full(robot.n, np.nan), np.zeros(robot.n))
    with pytest.raises(ConfigurationError, match="whole number of physics steps"):
        p.advance(0.0007)
    p.close()
    with pytest.raises(rcmarm.RcmarmError, match="not running"):
        p.read()


def test_gravity_sags_the_arm_and_compensation_holds_it(robot):
    """Without compensation a PD servo settles where kp e = g(q); with it the arm holds q0.
    The sag of the vertical axis matches the gravity term over the gain."""
    sag = {}
    for comp in (False, True):
        p = MujocoPlant(gravity_compensation=comp)
        p.start(robot, robot.home)
        for _ in range(500):
            p.advance(0.001)
        sag[comp] = np.abs(p.read().q - robot.home).max()
        if not comp:
            m, d = p.model, p.data
            d.qvel[:] = 0
            mujoco.mj_forward(m, d)
            g = d.qfrc_bias.copy()  # gravity terms at rest (q̇ = 0)
            A = robot.coupling.A
            ga = A.T @ g[[m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]
                          for j in robot.joint_names]]
            e = robot.home - p.read().q  # kp e = Aᵀ g at equilibrium
            k = int(np.argmax(np.abs(ga)))
            assert p.mjcf.kp[k] * e[k] == pytest.approx(ga[k], rel=0.05)
    assert sag[False] > 1e-4 and sag[True] < 1e-6


def test_simulate_mujoco_reaches_the_default_target(robot):
    X = _offset(robot, DEFAULT)
    r = simulate(robot, None, X, mode="spherical", plant="mujoco")
    assert r.status == "converged" and r.plant == "mujoco"
    assert r.final_position_error <= r.params["p_eps"]
    ps = r.plant_series
    assert ps["q_des"].shape == r.q.shape and ps["shaft_distance"].shape == r.t.shape
    s = r.summary()
    assert s["plant"] == "mujoco" and s["max_tracking_error"] > 0
    # the RCM drift MuJoCo measures at its shaft line agrees with rcmarm's from measured q
    assert np.abs(ps["shaft_distance"] - r.incision_distance).max() < 1e-4
    assert s["max_port_force"] == 0.0  # no port asked for


@pytest.mark.parametrize("mode", ["spherical", "full"])
def test_gravity_compensation_ends_within_p_eps(robot, mode):
    X = _offset(robot, DEFAULT)
    r = simulate(robot, None, X, mode=mode, plant=MujocoPlant(gravity_compensation=True))
    assert r.status == "converged"
    assert r.final_position_error <= r.params["p_eps"]
    assert r.final_orientation_error <= r.params["theta_eps"]


def test_the_port_force_is_the_spring_of_the_drift(robot):
    k, c = 800.0, 4.0
    X = _offset(robot, DEFAULT)
    r = simulate(robot, None, X, mode="spherical", plant=MujocoPlant(port_stiffness=k,
                                                                     port_damping=c))
    assert r.status == "converged"
    ps = r.plant_series
    assert ps["port_force"].max() > 0.05  # gravity sags the arm off the incision: a real load
    # at rest (the last rows) the force is k × the lateral offset, whatever the velocity was
    assert ps["port_force"][-1] == pytest.approx(k * ps["shaft_distance"][-1], rel=0.02)
    assert np.all(ps["port_force"] >= k * ps["shaft_distance"] * 0.0)
    # the port pulls the shaft back: less drift than without it, same target
    free = simulate(robot, None, X, mode="spherical", plant="mujoco")
    stiff = simulate(robot, None, X, mode="spherical", plant=MujocoPlant(port_stiffness=2e4,
                                                                         port_damping=50.0))
    assert stiff.plant_series["shaft_distance"].max() < free.plant_series["shaft_distance"].max()


def test_latency_and_noise(robot):
    X = _offset(robot, DEFAULT)
    r = simulate(robot, None, X, mode="spherical", plant="mujoco", noise=2e-5, latency=2,
                 seed=3, max_time=3.0)
    assert r.status in SIM_STATUSES and r.reason
    assert r.status == "converged", r.reason
    assert "q_true" in r.plant_series
    assert not np.array_equal(r.plant_series["q_true"], r.q)  # measured ≠ true
    # the error at the true q, by FK (independent of what the controller measured)
    X = rcmarm.load_robot().pose(r.plant_series["q_true"][-1], "Link13")
    true_err = np.linalg.norm(X[:3, 3] - r.target[-1][:3, 3])
    assert r.summary()["final_true_position_error"] == pytest.approx(true_err, abs=1e-12)
    assert true_err < 3 * r.params["p_eps"]


def test_latency_delays_the_measurement(robot):
    p = Sensed(KinematicPlant(), latency=2)
    p.start(robot, robot.home)
    seen = []
    for k in range(1, 5):
        q = robot.home.copy()
        q[0] = 0.001 * k
        p.write(q, np.zeros(robot.n))
        p.advance(0.001)
        seen.append(p.read().q[0])
    assert seen == [0.0, 0.0, 0.001, 0.002]
    for bad in (-1, 1.5, True):
        with pytest.raises(ConfigurationError, match="latency"):
            Sensed(KinematicPlant(), latency=bad)
    with pytest.raises(ConfigurationError, match="noise"):
        Sensed(KinematicPlant(), noise=-1.0)


def test_kinematic_plant_loop_equals_the_inline_integrator(robot):
    """The plant loop with a perfect plant reproduces simulate's inline path (to rounding),
    and plant=None / "kinematic" is the inline path itself, bit for bit."""
    X = _offset(robot, DEFAULT)
    a = simulate(robot, None, X, mode="spherical")
    b = simulate(robot, None, X, mode="spherical", plant="kinematic")
    c = simulate(robot, None, X, mode="spherical", plant=KinematicPlant())
    assert np.array_equal(a.q, b.q) and a.plant == b.plant == "kinematic" and not b.plant_series
    assert c.status == a.status and c.steps == a.steps
    assert np.abs(c.q - a.q).max() < 1e-12
    assert np.array_equal(c.plant_series["q_des"], c.q)  # a perfect plant: q is q_des


def test_a_diverging_plant_ends_with_a_status(robot):
    X = _offset(robot, DEFAULT)
    joints = {"Joint1": {"kp": 1e13, "kv": 0.0}}
    from rcmarm.model.dynamics import JointDynamics
    plant = MujocoPlant(joints={k: JointDynamics(**v) for k, v in joints.items()})
    r = simulate(robot, None, X, mode="spherical", plant=plant, max_time=1.0)
    assert r.status == "plant_error" and "diverged" in r.reason
    assert np.isfinite(r.q).all()
    p = MujocoPlant(joints={k: JointDynamics(**v) for k, v in joints.items()})
    p.start(robot, robot.home)
    with pytest.raises(PlantDiverged):
        for _ in range(1000):
            p.write(robot.home + 0.01, np.zeros(robot.n))
            p.advance(0.001)


def test_bad_options(robot):
    with pytest.raises(ControlError, match="servo_tau"):
        simulate(robot, None, _offset(robot, DEFAULT), plant="mujoco", servo_tau=0.01)
    with pytest.raises(rcmarm.RcmarmError, match="actuator"):
        MujocoPlant(actuator="hydraulic")
    with pytest.raises(ConfigurationError, match="unknown plant"):
        make_plant("bullet")
    with pytest.raises(ConfigurationError, match="noise"):
        simulate(robot, None, _offset(robot, DEFAULT), noise="loud")
    with pytest.raises(rcmarm.RcmarmError, match="unknown keys"):
        MujocoPlant(stiffness=3.0)


@pytest.mark.parametrize("actuator", ["velocity", "torque"])
def test_other_actuators_reach(robot, actuator):
    X = _offset(robot, DEFAULT)
    r = simulate(robot, None, X, mode="spherical",
                 plant=MujocoPlant(actuator=actuator, gravity_compensation=True), max_time=3.0)
    assert r.status == "converged", r.reason


def test_psm_under_dynamics():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        robot = rcmarm.load_robot("dvrk_psm_classic")
    X = robot.pose(robot.home, robot.arm.eef_frame)
    X[:3, 3] += [0.01, -0.01, 0.01]
    r = simulate(robot, None, X, mode="spherical", plant=MujocoPlant(gravity_compensation=True,
                                                                     port_stiffness=500.0,
                                                                     port_damping=5.0))
    assert r.status == "converged", r.reason
    assert r.summary()["max_shaft_distance"] < 1e-3


def test_missing_mujoco_names_the_extra(tmp_path):
    """MuJoCo made missing for real (a meta-path finder in a fresh interpreter): the core and
    the kinematic simulation work, the MuJoCo plant says which extra to install."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(textwrap.dedent('''
        import importlib.abc, sys
        class _B(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name.partition(".")[0] == "mujoco":
                    raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        sys.meta_path.insert(0, _B())
    '''))
    code = textwrap.dedent('''
        import rcmarm, rcmarm.export, rcmarm.sim.mujoco_plant
        from rcmarm.sim import make_plant, simulate
        from rcmarm.export import to_mjcf
        r = rcmarm.load_robot()
        X = r.pose(r.home, "Link13"); X[:3, 3] += [0.02, 0.01, -0.03]
        print(simulate(r, None, X).status)
        for f in (lambda: make_plant("mujoco"), lambda: to_mjcf(r)):
            try:
                f()
            except rcmarm.exceptions.MissingDependencyError as e:
                print(e)
    ''')
    path = [str(site), str(Path(rcmarm.__file__).parents[1]), os.environ.get("PYTHONPATH")]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in path if p)}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, env=env, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == [
        "converged",
        "the MuJoCo plant needs mujoco: pip install 'rcmarm[physics]'",
        "the MuJoCo export needs mujoco: pip install 'rcmarm[physics]'"]


def test_the_arm_drives_the_mujoco_plant():
    """rcmarm.Arm's loop over the MuJoCo plant (the Plant contract, by name and by instance):
    a Cartesian move ends on its target under gravity-compensated dynamics."""
    arm = rcmarm.Arm(plant=MujocoPlant(gravity_compensation=True))
    arm.start(thread=False)
    try:
        X = arm.measured_cp()
        X[:3, 3] += [0.01, 0.0, -0.01]
        arm.move_cp(X)
        arm.step(3000)
        assert np.linalg.norm(arm.measured_cp()[:3, 3] - X[:3, 3]) < 1e-5
        assert arm.plant.read().t == pytest.approx(3.0, abs=1e-9)
    finally:
        arm.stop()
    named = rcmarm.Arm(plant="mujoco")
    assert isinstance(named.plant, MujocoPlant)
