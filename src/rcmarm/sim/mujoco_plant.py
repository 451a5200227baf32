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
from ..model.dynamics import DynamicsSpec
from .plant import Plant, PlantState

if TYPE_CHECKING:
    from ..export.mjcf import MjcfModel
    from ..robot import Robot

__all__ = ["MujocoPlant", "PlantDiverged"]


class PlantDiverged(RcmarmError):
    """The physics blew up (MuJoCo's accelerations went bad or the state is not finite): the
    gains are too high for the timestep, or the model is ill-conditioned."""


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
        self._robot = robot
        jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in robot.joint_names]
        self._qadr = np.array([m.jnt_qposadr[j] for j in jid], dtype=np.intp)  # q_urdf order
        self._vadr = np.array([m.jnt_dofadr[j] for j in jid], dtype=np.intp)
        act = [robot.joint_names.index(j) for j in robot.actuated_joint_names]
        self._qa, self._va = self._qadr[act], self._vadr[act]
        self._n = robot.n
        self._kp, self._kv = mj.kp.copy(), mj.kv.copy()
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
        self._port = spec.port_stiffness > 0 or spec.port_damping > 0
        self._force = np.zeros(3)
        self._nwarn = self._warnings()
        self._substeps_of: dict[float, int] = {}

    def read(self) -> PlantState:
        d = self.data
        return PlantState(float(d.time), d.qpos[self._qa].copy(), d.qvel[self._va].copy())

    def write(self, q_des: NDArray[np.float64], qd_des: NDArray[np.float64]) -> None:
        q_des = np.asarray(q_des, dtype=float)
        qd_des = np.asarray(qd_des, dtype=float)
        n = self._n
        if q_des.shape != (n,) or qd_des.shape != (n,) or not (
                np.isfinite(q_des).all() and np.isfinite(qd_des).all()):
            raise ConfigurationError(f"set-point must be finite ({n},) vectors q_des, qd_des; "
                                     f"got shapes {q_des.shape}, {qd_des.shape}")
        self._q_des, self._qd_des = q_des.copy(), qd_des.copy()
        self._set_ctrl()

    def advance(self, dt: float) -> None:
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
        w = self._warnings()
        if w != self._nwarn or said or not np.isfinite(d.qpos).all():
            self._nwarn = w
            what = said[0].strip() if said else "the state is not finite"
            raise PlantDiverged(f"the MuJoCo simulation diverged at t = {d.time:.4g} s "
                                f"({what}): the servo gains are too high for the timestep "
                                f"{self.spec.timestep:g} s, or the model is ill-conditioned")

    def close(self) -> None:
        self.model = self.data = None

    # ------------------------------------------------------------------ measurements
    def extras(self) -> dict[str, float]:
        """What MuJoCo measures beside q, q̇, now: ``port_force`` [N] the lateral force on
        the tissue (0 without a port), ``shaft_distance`` [m] the distance of the shaft line
        (MuJoCo's instrument site) from the incision point, ``coupling_error`` [rad, m] the
        largest violation of ``q_urdf = A q + b`` in MuJoCo's joint values."""
        if self._port:
            mujoco = self._mj
            mujoco.mj_kinematics(self.model, self.data)  # the state now (advance ends after
            mujoco.mj_comPos(self.model, self.data)      # the integration)
            mujoco.mj_comVel(self.model, self.data)
            f, e = self._port_force()
        else:
            mujoco = self._mj
            mujoco.mj_kinematics(self.model, self.data)
            f, e = np.zeros(3), self._lateral()[0]
        d = self.data
        qa = d.qpos[self._qa]
        coupling = float(np.max(np.abs(d.qpos[self._qadr] - self._robot.q_urdf(qa)),
                                initial=0.0))
        return {"port_force": float(np.linalg.norm(f)),
                "shaft_distance": float(np.linalg.norm(e)),
                "coupling_error": coupling}

    # ------------------------------------------------------------------ internals
    def _warnings(self) -> int:
        w = self.data.warning
        bad = self._mj.mjtWarning
        return int(sum(w[int(k)].number for k in (bad.mjWARN_BADQACC, bad.mjWARN_BADQPOS,
                                                   bad.mjWARN_BADQVEL)))

    def _set_ctrl(self) -> None:
        d, act = self.data, self.spec.actuator
        if act == "position":  # kp (c − q) − kv q̇ with c = q_des + kv/kp q̇_des
            with np.errstate(divide="ignore", invalid="ignore"):
                ff = np.where(self._kp > 0, self._kv / self._kp, 0.0)
            d.ctrl[:] = self._q_des + ff * self._qd_des
        elif act == "velocity":
            d.ctrl[:] = self._qd_des
        else:  # torque: the PD law at the measured state, held over the period
            q, qd = d.qpos[self._qa], d.qvel[self._va]
            d.ctrl[:] = self._kp * (self._q_des - q) + self._kv * (self._qd_des - qd)

    def _lateral(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``e`` (3,) from the incision point to the closest point ``c`` of the shaft line,
        ``c`` and the shaft direction ``u`` (from the kinematics in ``data``)."""
        d, s = self.data, self._site["instrument"]
        a = d.site_xpos[s]
        u = d.site_xmat[s].reshape(3, 3) @ self._axis
        c = a + np.dot(self.incision_point - a, u) * u
        return c - self.incision_point, c, u

    def _port_force(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The port's force on the shaft (3,) and the lateral offset e (3,)."""
        e, c, u = self._lateral()
        vel = np.empty(6)  # [ω; v] of the instrument site, world frame
        self._mj.mj_objectVelocity(self.model, self.data, self._mj.mjtObj.mjOBJ_SITE,
                                   self._site["instrument"], vel, 0)
        v_c = vel[3:] + np.cross(vel[:3], c - self.data.site_xpos[self._site["instrument"]])
        v_lat = v_c - np.dot(v_c, u) * u
        return -self.spec.port_stiffness * e - self.spec.port_damping * v_lat, e

    def _apply_port(self) -> None:
        d = self.data
        f, e = self._port_force()
        d.qfrc_applied[:] = 0.0
        _, c, _ = self._lateral()
        self._mj.mj_applyFT(self.model, d, f, np.zeros(3), c, self._body, d.qfrc_applied)
