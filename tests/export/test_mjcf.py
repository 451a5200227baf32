"""MJCF export: MuJoCo (an independent engine) compiles the export, and its forward kinematics
of every site equals rcmarm's at random q; the inertials, limits, coupling and servos are the
ones asked for."""

from __future__ import annotations

import warnings
from pathlib import Path

import mujoco
import numpy as np
import pytest

import rcmarm
from helpers import random_q, rcm_arm_urdf
from rcmarm.exceptions import ArmDescriptionError, JointNotFoundError
from rcmarm.export import to_mjcf
from rcmarm.export.mjcf import full_mass_matrix

MODELS = ("arm_v1", "dvrk_psm_classic", "dvrk_psm_si", "dvrk_ecm_classic")


def _load(name: str) -> rcmarm.Robot:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)  # the dVRK meshes are absent
        return rcmarm.load_robot(name)


def continuous_mimic_arm(tmp_path: Path) -> rcmarm.Robot:
    """The synthetic RCM arm of tests/helpers.py with its parallelogram joints J8, J9 as
    continuous joints mimicking J7 (q8 = −q7, q9 = −q8), with inertials on two links."""
    text = rcm_arm_urdf(mimic_tags=True)
    for j in ("J8", "J9"):
        text = text.replace(f'<joint name="{j}" type="revolute">', f'<joint name="{j}" '
                            'type="continuous">')
    text = text.replace('<link name="L2"/>', '<link name="L2"><inertial><origin xyz="0.05 0 0.1" '
                        'rpy="0.3 0.2 0.1"/><mass value="2.0"/><inertia ixx="0.02" ixy="0.001" '
                        'ixz="0" iyy="0.025" iyz="0.002" izz="0.015"/></inertial></link>')
    assert text.count('type="continuous"') == 2
    (tmp_path / "arm.urdf").write_text(text)
    (tmp_path / "arm.toml").write_text(
        'urdf = "arm.urdf"\neef_frame = "L13"\nrcm_frame = "rcm_link"\n'
        'cartesian_joints = ["J1", "J2"]\nroll_joint = "J6"\npitch_joint = "J7"\n'
        'insertion_joint = "J10"\ninstrument_roll_joint = "J11"\n'
        'wrist_joints = ["J12", "J13"]\n')
    return rcmarm.load_robot(tmp_path / "arm.toml")


def _site_errors(robot: rcmarm.Robot, seed: int, n: int = 30) -> float:
    mj = to_mjcf(robot)
    m = mj.compile()
    d = mujoco.MjData(m)
    arm = robot.arm
    sites = {"rcm": arm.rcm_frame, "eef": arm.eef_frame, "tip": arm.tip_frame,
             "instrument": arm.instrument_frame}
    sites = {k: v for k, v in sites.items() if v is not None and v >= 0}
    assert {"rcm", "eef", "instrument"} <= set(sites)
    adr = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]
           for j in robot.joint_names]
    rng = np.random.default_rng(seed)
    worst = 0.0
    for q in random_q(robot, rng, n):
        d.qpos[adr] = robot.q_urdf(q)
        mujoco.mj_kinematics(m, d)
        for s, f in sites.items():
            i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s)
            X = robot.pose(q, f)
            worst = max(worst, float(np.abs(d.site_xpos[i] - X[:3, 3]).max()),
                        float(np.abs(d.site_xmat[i].reshape(3, 3) - X[:3, :3]).max()))
    return worst


@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("seed", [0, 7])
def test_mujoco_fk_of_every_site_equals_rcmarm(name, seed):
    assert _site_errors(_load(name), seed) <= 1e-9


def test_continuous_mimic_arm(tmp_path):
    robot = continuous_mimic_arm(tmp_path)
    assert _site_errors(robot, 3) <= 1e-9
    mj = to_mjcf(robot)
    m = mj.compile()
    # the continuous mimics are unlimited hinges held by joint equalities q = −q_src
    for j in ("J8", "J9"):
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        assert m.jnt_type[jid] == mujoco.mjtJoint.mjJNT_HINGE and not m.jnt_limited[jid]
    assert set(mj.coupled) == {"J8", "J9"}
    # the given inertial, rotated into the link frame: same mass and principal moments
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "L2")
    assert m.body_mass[b] == pytest.approx(2.0, abs=1e-12)
    I = np.array([[0.02, 0.001, 0], [0.001, 0.025, 0.002], [0, 0.002, 0.015]])
    assert np.sort(m.body_inertia[b]) == pytest.approx(np.sort(np.linalg.eigvalsh(I)), abs=1e-12)
    # the links without one get default_link_mass, and say so
    assert "L1" in mj.default_inertial and "L2" not in mj.default_inertial
    l1 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "L1")
    assert m.body_mass[l1] == pytest.approx(mj.dynamics.default_link_mass)


def test_the_coupling_holds_in_the_physics(tmp_path):
    """Driven by its servos, MuJoCo's joints keep q_urdf = A q + b (the equality constraints
    of the parallelogram and of the continuous mimics)."""
    for robot in (_load("arm_v1"), continuous_mimic_arm(tmp_path)):
        m = to_mjcf(robot, gravity_compensation=True).compile()
        d = mujoco.MjData(m)
        adr = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]
               for j in robot.joint_names]
        act = [adr[robot.joint_names.index(j)] for j in robot.actuated_joint_names]
        q1 = np.clip(robot.home + 0.2, robot.lower, robot.upper)
        d.qpos[adr] = robot.q_urdf(robot.home)
        d.ctrl[:] = q1
        mujoco.mj_step(m, d, 2000)  # 1 s
        qa = d.qpos[act]
        assert np.abs(d.qpos[adr] - robot.q_urdf(qa)).max() < 1e-3
        assert np.abs(qa - q1).max() < 1e-2  # the servos got there


def test_arm_v1_masses_and_limits():
    robot = _load("arm_v1")
    m = to_mjcf(robot).compile()
    urdf_mass = sum(lk.inertial.mass for lk in robot.urdf.links[1:] if lk.inertial)
    assert m.body_mass.sum() == pytest.approx(urdf_mass, rel=1e-12)  # base fixed in world
    for k, j in enumerate(robot.actuated_joint_names):
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        assert m.jnt_range[jid] == pytest.approx([robot.lower[k], robot.upper[k]], abs=0)
    assert m.neq == 2 and m.nu == robot.n
    assert m.opt.timestep == 0.0005 and tuple(m.opt.gravity) == (0.0, 0.0, -9.81)
    assert m.nmesh == 14  # the arm's STL meshes


def test_default_gains_give_the_servo_bandwidth():
    """kp = m ω², kv = 2ζ m ω with m = 1/diag((Aᵀ M A)⁻¹) from the reflected inertia at home:
    the closed-loop pole of each joint, s² m + kv s + kp = 0, is at −ω (critically damped)."""
    robot = _load("dvrk_psm_si")
    mj = to_mjcf(robot, servo_bandwidth=10.0)
    m = mj.compile()
    d = mujoco.MjData(m)
    d.qpos[:] = robot.q_urdf(robot.home)
    mujoco.mj_forward(m, d)
    A = robot.coupling.A
    Ma = 1 / np.diag(np.linalg.inv(A.T @ full_mass_matrix(mujoco, m, d) @ A))
    w = 2 * np.pi * 10.0
    assert mj.kp == pytest.approx(Ma * w * w, rel=1e-12)
    assert mj.kv == pytest.approx(2 * Ma * w, rel=1e-12)
    roots = [np.roots([M, kv, kp]) for M, kv, kp in zip(Ma, mj.kv, mj.kp, strict=True)]
    assert np.allclose(np.real(roots), -w, rtol=1e-4)


def test_dynamics_table(tmp_path):
    robot = continuous_mimic_arm(tmp_path)
    text = (tmp_path / "arm.toml").read_text()
    (tmp_path / "dyn.toml").write_text(text + '[dynamics]\nactuator = "torque"\ntimestep = 0.001\n'
                                       'gravity = [0, 0, -1.62]\n[dynamics.joints.J1]\nkp = 123.0\n'
                                       'effort = 5.0\ndamping = 0.5\n')
    robot = rcmarm.load_robot(tmp_path / "dyn.toml")
    spec = robot.arm.description.dynamics
    assert spec.actuator == "torque" and spec.joint("J1").kp == 123.0
    mj = to_mjcf(robot)
    m = mj.compile()
    assert mj.kp[0] == 123.0 and m.opt.timestep == 0.001 and m.opt.gravity[2] == -1.62
    a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "J1")
    assert tuple(m.actuator_forcerange[a]) == (-5.0, 5.0) and m.actuator_forcelimited[a]
    assert m.dof_damping[m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "J1")]] == 0.5
    for bad, msg in (('actuator = "muscle"', "actuator"), ("timestep = -1", "timestep"),
                     ("stiffness = 3", "unknown keys"), ("gravity = [0, 0]", "gravity"),
                     ("[dynamics.joints.J1]\nkp = true", "kp")):
        (tmp_path / "bad.toml").write_text(text + "[dynamics]\n" + bad + "\n")
        with pytest.raises(ArmDescriptionError, match=msg):
            rcmarm.load_robot(tmp_path / "bad.toml")
    (tmp_path / "bad.toml").write_text(text + "[dynamics.joints.Nope]\nkp = 1.0\n")
    with pytest.raises(JointNotFoundError, match="Nope"):
        to_mjcf(rcmarm.load_robot(tmp_path / "bad.toml"))


def test_write_is_a_loadable_folder(tmp_path):
    robot = _load("arm_v1")
    path = to_mjcf(robot).write(tmp_path / "out")
    assert path == tmp_path / "out" / "robot.xml"
    assert len(list((tmp_path / "out" / "meshes").iterdir())) == 14
    m = mujoco.MjModel.from_xml_path(str(path))  # the files alone, as MuJoCo reads them
    assert m.nmesh == 14 and m.nu == robot.n
    assert not [p for p in (tmp_path / "out").rglob(".*")]  # no temporary file left
    # a robot name is no path: the file stays in the folder
    path = to_mjcf(robot).write(tmp_path / "out2", name="../../evil name")
    assert path.parent == tmp_path / "out2" and path.name == "_.._evil_name.xml"


def test_needs_an_arm_description():
    robot = rcmarm.load_robot(Path(rcmarm.__file__).parent / "models/arm_v1/arm_v1.urdf")
    with pytest.raises(ArmDescriptionError, match="arm description"):
        to_mjcf(robot)


def test_urdf_joint_dynamics(tmp_path):
    """A URDF's <dynamics damping friction> reaches MuJoCo's joint; [dynamics.joints] wins."""
    continuous_mimic_arm(tmp_path)
    urdf = (tmp_path / "arm.urdf").read_text()
    for j in ("J1", "J2"):
        urdf = urdf.replace(f'<joint name="{j}" type="revolute">',
                            f'<joint name="{j}" type="revolute"><dynamics damping="0.3" '
                            'friction="0.05"/>')
    (tmp_path / "arm.urdf").write_text(urdf)
    toml = (tmp_path / "arm.toml").read_text()
    (tmp_path / "arm.toml").write_text(toml + "[dynamics]\ndamping = 0.01\n"
                                       "[dynamics.joints.J2]\ndamping = 2.0\n")
    robot = rcmarm.load_robot(tmp_path / "arm.toml")
    uj = {j.name: j for j in robot.urdf.joints}
    assert (uj["J1"].damping, uj["J1"].friction, uj["J6"].damping) == (0.3, 0.05, None)
    m = to_mjcf(robot).compile()

    def dof(j):
        return m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]
    assert m.dof_damping[dof("J1")] == 0.3 and m.dof_frictionloss[dof("J1")] == 0.05
    assert m.dof_damping[dof("J2")] == 2.0  # the joint's own entry
    assert m.dof_damping[dof("J6")] == 0.01 and m.dof_frictionloss[dof("J6")] == 0.0
    (tmp_path / "bad.urdf").write_text(urdf.replace('damping="0.3"', 'damping="-1"', 1))
    (tmp_path / "bad.toml").write_text(toml.replace("arm.urdf", "bad.urdf"))
    with pytest.raises(rcmarm.RcmarmError, match="damping"):
        rcmarm.load_robot(tmp_path / "bad.toml")
