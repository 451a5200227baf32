"""The arm in MuJoCo: a :class:`~rcmarm.sim.plant.Plant` with inertia, gravity, joint servos,
friction and, optionally, the port in the tissue.

The control loop reads the measured q, q̇ of the actuated joints, writes its set-point (q_des,
q̇_des) to the servos, and :meth:`MujocoPlant.advance` runs the physics for the control period
in substeps of the model's timestep (0.5 ms by default). The model is
:func:`rcmarm.export.to_mjcf` of the robot, built with the arm TOML's ``[dynamics]`` table
(:class:`rcmarm.model.dynamics.DynamicsSpec`) and the changes passed here.

The port: with ``port_stiffness > 0`` the instrument line is held at the incision point (the
RCM point at :meth:`start`) by a lateral spring-damper, ``F = −k e − c ė``, where ``e`` is the
vector from the incision point to the closest point of the shaft line (perpendicular to the
shaft: the shaft slides and turns freely in the port). F acts on the instrument body at that
point, recomputed every physics substep; :meth:`extras` reports |F| [N] (the lateral force
on the tissue) and |e| [m] (the RCM drift at the shaft line, measured in MuJoCo).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._optional import require
from ..exceptions import ConfigurationError, RcmarmError
from ..exceptions import PlantDiverged as PlantDiverged
from ..model.dynamics import DynamicsSpec
from .plant import Plant, PlantState

if TYPE_CHECKING:
    from ..export.mjcf import MjcfModel
    from ..robot import Robot

__all__ = ["MujocoPlant", "PlantDiverged", "ArmIO", "Substeps", "run_steps"]


class ArmIO:
    """One arm's joints and servos in a MuJoCo model (its joints named ``prefix`` + the URDF
    names, its actuators named ``prefix`` + the actuated joint names): what a plant reads and
    writes. ``kp``, ``kv`` (n,) are the export's servo gains, ``actuator`` its kind."""

    def __init__(self, mujoco, m, robot: Robot, kp: NDArray[np.float64],
                 kv: NDArray[np.float64], actuator: str, prefix: str = ""):
        def jid(name: str) -> int:
            return int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, prefix + name))

        ids = [jid(j) for j in robot.joint_names]
        self.qadr = np.array([m.jnt_qposadr[j] for j in ids], dtype=np.intp)  # q_urdf order
        self.vadr = np.array([m.jnt_dofadr[j] for j in ids], dtype=np.intp)
        act = [robot.joint_names.index(j) for j in robot.actuated_joint_names]
        self.qa, self.va = self.qadr[act], self.vadr[act]
        aid = [int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, prefix + j))
               for j in robot.actuated_joint_names]
        # a block of ctrl (a slice: no copy on assignment)
        self.ctrl = slice(aid[0], aid[0] + robot.n)
        if aid != list(range(aid[0], aid[0] + robot.n)):
            raise RcmarmError(f"the actuators of {prefix or 'the arm'} are not one block")
        self.n = robot.n
        self.robot = robot
        self.coupling = robot.coupling
        self.actuator = actuator
        self.kp, self.kv = np.array(kp, dtype=float), np.array(kv, dtype=float)
        # position servos: ctrl = q_des + kv/kp q̇_des gives kp (q_des − q) + kv (q̇_des − q̇)
        self.ff = np.divide(self.kv, self.kp, out=np.zeros(robot.n), where=self.kp > 0)
        self.q_des, self.qd_des = np.zeros(robot.n), np.zeros(robot.n)

    def place(self, d, q: NDArray[np.float64]) -> None:
        """The arm at ``q`` (n,) at rest, its set-point there (call ``mj_forward`` after)."""
        d.qpos[self.qadr] = self.robot.q_urdf(q)
        d.qvel[self.vadr] = 0.0
        self.q_des, self.qd_des = np.array(q, dtype=float), np.zeros(self.n)
        self.set_ctrl(d)

    def read(self, d) -> PlantState:
        return PlantState(float(d.time), d.qpos[self.qa], d.qvel[self.va])  # (copies)

    def write(self, d, q_des: NDArray[np.float64], qd_des: NDArray[np.float64]) -> None:
        q_des = np.asarray(q_des, dtype=float)
        qd_des = np.asarray(qd_des, dtype=float)
        n = self.n
        # (a sum is finite only when every term is: one reduction instead of two scans)
        if q_des.shape != (n,) or qd_des.shape != (n,) or not math.isfinite(
                float(q_des.sum() + qd_des.sum())):
            raise ConfigurationError(f"set-point must be finite ({n},) vectors q_des, qd_des; "
                                     f"got shapes {q_des.shape}, {qd_des.shape}")
        self.q_des, self.qd_des = q_des.copy(), qd_des.copy()
        self.set_ctrl(d)

    def set_ctrl(self, d) -> None:
        act = self.actuator
        if act == "position":  # kp (c − q) − kv q̇ with c = q_des + kv/kp q̇_des
            d.ctrl[self.ctrl] = self.q_des + self.ff * self.qd_des
        elif act == "velocity":
            d.ctrl[self.ctrl] = self.qd_des
        else:  # torque: the PD law at the measured state, held over the period
            q, qd = d.qpos[self.qa], d.qvel[self.va]
            d.ctrl[self.ctrl] = self.kp * (self.q_des - q) + self.kv * (self.qd_des - qd)

    def effort(self, d) -> NDArray[np.float64]:
        """The actuators' generalized forces (n,) [N m, N] on the actuated joints."""
        return d.qfrc_actuator[self.va]  # (a copy: fancy indexing)

    def coupling_error(self, d) -> float:
        """The largest violation of ``q_urdf = A q + b`` in MuJoCo's joint values [rad, m]."""
        return float(np.abs(d.qpos[self.qadr] - self.coupling.to_urdf(d.qpos[self.qa])).max())


class Substeps:
    """The number of physics steps of ``timestep`` [s] in a control period (cached per
    period; ConfigurationError for a period that is no whole number of them)."""

    def __init__(self, timestep: float):
        self.timestep = timestep
        self._of: dict[float, int] = {}

    def of(self, dt: float) -> int:
        ns = self._of.get(dt)
        if ns is None:
            if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
                raise ConfigurationError(f"dt must be a positive number of seconds, got {dt!r}")
            ns = max(1, int(round(dt / self.timestep)))
            if abs(ns * self.timestep - dt) > 1e-9 * max(1.0, dt):
                raise ConfigurationError(
                    f"the control period {dt:g} s is no whole number of physics steps of "
                    f"{self.timestep:g} s ([dynamics] timestep)")
            self._of[dt] = ns
        return ns


def run_steps(mujoco, m, d, ns: int, hook, timestep: float) -> None:
    """``ns`` physics steps; with ``hook`` (a callable) it runs between ``mj_step1`` and
    ``mj_step2`` of each (applied forces of the state now). MuJoCo's warnings come here, not
    to its MUJOCO_LOG.TXT in the working folder: PlantDiverged on one, or a state not
    finite."""
    said: list[str] = []
    before = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(said.append)
    try:
        if hook is None:
            mujoco.mj_step(m, d, ns)
        else:
            for _ in range(ns):
                mujoco.mj_step1(m, d)
                hook()
                mujoco.mj_step2(m, d)
    finally:
        mujoco.set_mju_user_warning(before)
    if said or not math.isfinite(float(d.qpos.sum())):
        what = said[0].strip() if said else "the state is not finite"
        raise PlantDiverged(f"the MuJoCo simulation diverged at t = {d.time:.4g} s "
                            f"({what}): the servo gains are too high for the timestep "
                            f"{timestep:g} s, or the model is ill-conditioned")


class MujocoPlant(Plant):
    """The arm simulated by MuJoCo behind the :class:`Plant` contract.

    Args:
        dynamics: the settings (default: the robot's arm TOML ``[dynamics]``).
        meshes: load the visual meshes (they have no contact and no mass; off by default:
            the physics does not need them).
        **changes: keys of :class:`~rcmarm.model.dynamics.DynamicsSpec` to change, e.g.
            ``gravity_compensation=True``, ``port_stiffness=500.0``, ``actuator="torque"``,
            ``timestep=0.001``, ``servo_bandwidth=10.0``.

    After :meth:`start`: ``model``, ``data`` (MuJoCo's), ``mjcf`` (the export),
    ``incision_point`` (3,) [m].
    """

    name = "mujoco"

    def __init__(self, dynamics: DynamicsSpec | None = None, *, meshes: bool = False,
                 **changes: Any):
        with require("physics", "the MuJoCo plant", needs="mujoco"):
            import mujoco
        self._mj = mujoco
        if dynamics is not None and not isinstance(dynamics, DynamicsSpec):
            raise ConfigurationError(f"dynamics must be a DynamicsSpec, got {dynamics!r}")
        if changes:  # checked now, not at start
            (dynamics or DynamicsSpec()).replace(**changes)
        self._dynamics = dynamics
        self._changes = changes
        self._meshes = bool(meshes)
        self.model: Any = None
        self.data: Any = None
        self.mjcf: MjcfModel | None = None
        self.incision_point = np.zeros(3)

    # ------------------------------------------------------------------ the contract
    def start(self, robot: Robot, q0: ArrayLike) -> None:
        from ..export.mjcf import to_mjcf

        mujoco = self._mj
        q = np.array(robot.check_q(q0), dtype=float)
        self.mjcf = mj = to_mjcf(robot, self._dynamics, meshes=self._meshes, **self._changes)
        self.spec = spec = mj.dynamics
        m = self.model = mj.compile()
        d = self.data = mujoco.MjData(m)
        self._io = io = ArmIO(mujoco, m, robot, mj.kp, mj.kv, spec.actuator)
        io.place(d, q)
        mujoco.mj_forward(m, d)
        self._site = {s: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s)
                      for s in ("rcm", "instrument")}
        assert robot.arm is not None  # to_mjcf refuses a robot without one
        self._axis = np.asarray(robot.arm.instrument_axis, dtype=float)
        self._body = int(m.site_bodyid[self._site["instrument"]])
        self.incision_point = d.site_xpos[self._site["rcm"]].copy()
        self._site_pos = d.site_xpos[self._site["instrument"]]
        self._site_rot = d.site_xmat[self._site["instrument"]].reshape(3, 3)
        assert self._site_rot.base is not None  # a view, not a copy
        self._port = spec.port_stiffness > 0 or spec.port_damping > 0
        self._force = 0.0  # |F| of the last substep [N]
        self._vel, self._zero3 = np.empty(6), np.zeros(3)
        self._steps = Substeps(spec.timestep)

    def read(self) -> PlantState:
        d = self.data
        if d is None:
            raise RcmarmError("the MuJoCo plant is not running: call start(robot, q0) first")
        return self._io.read(d)

    def write(self, q_des: NDArray[np.float64], qd_des: NDArray[np.float64]) -> None:
        if self.data is None:
            raise RcmarmError("the MuJoCo plant is not running: call start(robot, q0) first")
        self._io.write(self.data, q_des, qd_des)

    def advance(self, dt: float) -> None:
        if self.data is None:
            raise RcmarmError("the MuJoCo plant is not running: call start(robot, q0) first")
        ns = self._steps.of(dt)
        if self.spec.actuator == "torque":  # the PD law of this period, held
            self._io.set_ctrl(self.data)
        run_steps(self._mj, self.model, self.data, ns, self._apply_port if self._port else None,
                  self.spec.timestep)

    def close(self) -> None:
        self.model = self.data = None

    # ------------------------------------------------------------------ measurements
    def effort(self) -> NDArray[np.float64]:
        """The actuators' generalized forces (n,) [N m, N] on the actuated joints, now (what
        ``Arm.measured_jf`` reports)."""
        if self.data is None:
            raise RcmarmError("the MuJoCo plant is not running: call start(robot, q0) first")
        return self._io.effort(self.data)

    def extras(self) -> dict[str, float]:
        """What MuJoCo measures beside q, q̇, now: ``port_force`` [N] the lateral force on
        the tissue (0 without a port), ``shaft_distance`` [m] the distance of the shaft line
        (MuJoCo's instrument site) from the incision point, ``coupling_error`` [rad, m] the
        largest violation of ``q_urdf = A q + b`` in MuJoCo's joint values."""
        d = self.data
        self._mj.mj_kinematics(self.model, d)  # the state now (a step ends integrated)
        e = self._lateral()[0]
        coupling = self._io.coupling_error(d)
        return {"port_force": self._force,  # as applied over the last substep
                "shaft_distance": math.sqrt(float(e @ e)),
                "coupling_error": coupling}

    # ------------------------------------------------------------------ internals
    def _lateral(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``e`` (3,) from the incision point to the closest point ``c`` of the shaft line,
        ``c`` and the shaft direction ``u`` (from the kinematics in ``data``)."""
        a = self._site_pos  # views into MuJoCo's data: the state now
        u = self._site_rot @ self._axis
        c = a + ((self.incision_point - a) @ u) * u
        return c - self.incision_point, c, u

    def _apply_port(self) -> None:
        """The port's force on the shaft, F = −k e − c ė_lateral at the closest point c of the
        shaft line, as the generalized force ``qfrc_applied`` of this substep (after
        ``mj_step1``: the kinematics and velocities of the state now)."""
        d, s = self.data, self._site["instrument"]
        e, c, u = self._lateral()
        vel = self._vel  # [ω; v] of the instrument site, world frame
        self._mj.mj_objectVelocity(self.model, d, self._mj.mjtObj.mjOBJ_SITE, s, vel, 0)
        w, r = vel[:3], c - self._site_pos
        # v_c = v + ω × r, written out: np.cross costs tens of µs on 3-vectors
        v_c = vel[3:] + np.array([w[1] * r[2] - w[2] * r[1], w[2] * r[0] - w[0] * r[2],
                                  w[0] * r[1] - w[1] * r[0]])
        v_lat = v_c - (v_c @ u) * u
        f = -self.spec.port_stiffness * e - self.spec.port_damping * v_lat
        self._force = math.sqrt(float(f @ f))
        d.qfrc_applied[:] = 0.0
        self._mj.mj_applyFT(self.model, d, f, self._zero3, c, self._body, d.qfrc_applied)
