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

__all__ = ["MujocoPlant", "PlantDiverged"]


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
        self._n = 0

    # ------------------------------------------------------------------ the contract
    def start(self, robot: Robot, q0: ArrayLike) -> None:
        from ..export.mjcf import to_mjcf

        mujoco = self._mj
        q = np.array(robot.check_q(q0), dtype=float)
        self.mjcf = mj = to_mjcf(robot, self._dynamics, meshes=self._meshes, **self._changes)
        self.spec = spec = mj.dynamics
        m = self.model = mj.compile()
        d = self.data = mujoco.MjData(m)
        self._coupling = robot.coupling
        jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in robot.joint_names]
        self._qadr = np.array([m.jnt_qposadr[j] for j in jid], dtype=np.intp)  # q_urdf order
        self._vadr = np.array([m.jnt_dofadr[j] for j in jid], dtype=np.intp)
        act = [robot.joint_names.index(j) for j in robot.actuated_joint_names]
        self._qa, self._va = self._qadr[act], self._vadr[act]
        self._n = robot.n
        self._kp, self._kv = mj.kp.copy(), mj.kv.copy()
        # position servos: ctrl = q_des + kv/kp q̇_des gives kp (q_des − q) + kv (q̇_des − q̇)
        self._ff = np.divide(self._kv, self._kp, out=np.zeros(robot.n), where=self._kp > 0)
        d.qpos[self._qadr] = robot.q_urdf(q)
        d.qvel[:] = 0.0
        self._q_des, self._qd_des = q.copy(), np.zeros_like(q)
        self._set_ctrl()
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
        self._substeps_of: dict[float, int] = {}

    def read(self) -> PlantState:
        d = self.data
        if d is None:
            raise RcmarmError("the MuJoCo plant is not running: call start(robot, q0) first")
        return PlantState(float(d.time), d.qpos[self._qa], d.qvel[self._va])  # (copies)

    def write(self, q_des: NDArray[np.float64], qd_des: NDArray[np.float64]) -> None:
        if self.data is None:
            raise RcmarmError("the MuJoCo plant is not running: call start(robot, q0) first")
        q_des = np.asarray(q_des, dtype=float)
        qd_des = np.asarray(qd_des, dtype=float)
        n = self._n
        # (a sum is finite only when every term is: one reduction instead of two scans)
        if q_des.shape != (n,) or qd_des.shape != (n,) or not math.isfinite(
                float(q_des.sum() + qd_des.sum())):
            raise ConfigurationError(f"set-point must be finite ({n},) vectors q_des, qd_des; "
                                     f"got shapes {q_des.shape}, {qd_des.shape}")
        self._q_des, self._qd_des = q_des.copy(), qd_des.copy()
        self._set_ctrl()

    def advance(self, dt: float) -> None:
        if self.data is None:
            raise RcmarmError("the MuJoCo plant is not running: call start(robot, q0) first")
        ns = self._substeps_of.get(dt)
        if ns is None:
            if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
                raise ConfigurationError(f"dt must be a positive number of seconds, got {dt!r}")
            ns = max(1, int(round(dt / self.spec.timestep)))
            if abs(ns * self.spec.timestep - dt) > 1e-9 * max(1.0, dt):
                raise ConfigurationError(
                    f"the control period {dt:g} s is no whole number of physics steps of "
                    f"{self.spec.timestep:g} s ([dynamics] timestep)")
            self._substeps_of[dt] = ns
        mujoco, m, d = self._mj, self.model, self.data
        if self.spec.actuator == "torque":  # the PD law of this period, held
            self._set_ctrl()
        # MuJoCo's warnings come here, not to its MUJOCO_LOG.TXT in the working folder.
        said: list[str] = []
        before = mujoco.get_mju_user_warning()
        mujoco.set_mju_user_warning(said.append)
        try:
            if not self._port:
                mujoco.mj_step(m, d, ns)
            else:
                for _ in range(ns):
                    mujoco.mj_step1(m, d)
                    self._apply_port()
                    mujoco.mj_step2(m, d)
        finally:
            mujoco.set_mju_user_warning(before)
        if said or not math.isfinite(float(d.qpos.sum())):
            what = said[0].strip() if said else "the state is not finite"
            raise PlantDiverged(f"the MuJoCo simulation diverged at t = {d.time:.4g} s "
                                f"({what}): the servo gains are too high for the timestep "
                                f"{self.spec.timestep:g} s, or the model is ill-conditioned")

    def close(self) -> None:
        self.model = self.data = None

    # ------------------------------------------------------------------ measurements
    def effort(self) -> NDArray[np.float64]:
        """The actuators' generalized forces (n,) [N m, N] on the actuated joints, now (what
        ``Arm.measured_jf`` reports)."""
        if self.data is None:
            raise RcmarmError("the MuJoCo plant is not running: call start(robot, q0) first")
        return self.data.qfrc_actuator[self._va]  # (a copy: fancy indexing)

    def extras(self) -> dict[str, float]:
        """What MuJoCo measures beside q, q̇, now: ``port_force`` [N] the lateral force on
        the tissue (0 without a port), ``shaft_distance`` [m] the distance of the shaft line
        (MuJoCo's instrument site) from the incision point, ``coupling_error`` [rad, m] the
        largest violation of ``q_urdf = A q + b`` in MuJoCo's joint values."""
        d = self.data
        self._mj.mj_kinematics(self.model, d)  # the state now (a step ends integrated)
        e = self._lateral()[0]
        qa = d.qpos[self._qa]
        coupling = float(np.abs(d.qpos[self._qadr] - self._coupling.to_urdf(qa)).max())
        return {"port_force": self._force,  # as applied over the last substep
                "shaft_distance": math.sqrt(float(e @ e)),
                "coupling_error": coupling}

    # ------------------------------------------------------------------ internals
    def _set_ctrl(self) -> None:
        d, act = self.data, self.spec.actuator
        if act == "position":  # kp (c − q) − kv q̇ with c = q_des + kv/kp q̇_des
            d.ctrl[:] = self._q_des + self._ff * self._qd_des
        elif act == "velocity":
            d.ctrl[:] = self._qd_des
        else:  # torque: the PD law at the measured state, held over the period
            q, qd = d.qpos[self._qa], d.qvel[self._va]
            d.ctrl[:] = self._kp * (self._q_des - q) + self._kv * (self._qd_des - qd)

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
