"""Several arms in one MuJoCo model: :class:`MujocoScene`, one ``mj_step`` per physics step for
all of them, and a per-arm view (:class:`MujocoArmView`) with the single-arm
:class:`~rcmarm.sim.plant.Plant` contract, so every arm's control loop runs unchanged.

The model is :func:`rcmarm.export.mjcf_scene.scene_mjcf` of the arms' exports, each with its
collision capsules (the scene's: the geometry its arm–arm avoidance uses), and the tissues.
Contacts of the state after every :meth:`MujocoScene.advance` (:meth:`MujocoScene.contacts`,
computed by one ``mj_forward`` at the state the arms then read):

- **arm–arm**: MuJoCo's contacts between two arms' capsules (its constraint solver keeps them
  apart); the normal force from ``mj_contactForce`` [N].
- **arm–tissue**: for every arm capsule near a tissue, MuJoCo's signed distance
  (``mj_geomDistance``); at a penetration δ > 0 the tissue pushes the arm's deepest point
  along its outward normal with ``F = max(0, k δ + c δ̇)`` (k the tissue's stiffness [N/m], c
  its damping [N s/m], δ̇ the penetration rate at that point), applied at every physics step
  between ``mj_step1`` and ``mj_step2`` (as the single-arm plant's port).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._optional import require
from ..exceptions import ConfigurationError, RcmarmError
from ..model.dynamics import DynamicsSpec
from .mujoco_plant import ArmIO, Substeps, run_steps
from .plant import Plant, PlantState

if TYPE_CHECKING:
    from ..export.mjcf_scene import SceneMjcf, Tissue
    from ..geometry.primitives import Capsule
    from ..robot import Robot

__all__ = ["MujocoScene", "MujocoArmView", "Contact", "ARM_ARM", "ARM_TISSUE"]

ARM_ARM = "arm-arm"
ARM_TISSUE = "arm-tissue"


class Contact(NamedTuple):
    """One contact of a state.

    Attributes:
        kind: :data:`ARM_ARM` or :data:`ARM_TISSUE`.
        body1, body2: the bodies (``<arm>/<link>``; for a tissue contact body2 is
            ``tissue/<name>``).
        pos: (3,) [m] world frame: MuJoCo's contact point (arm–arm), the arm's deepest point
            in the tissue (arm–tissue).
        normal: (3,) unit, world frame: from body1 toward body2 (arm–arm, MuJoCo's contact
            frame); the tissue's outward normal, the direction of its force on the arm
            (arm–tissue).
        force: [N] the normal force (≥ 0).
        depth: [m] the penetration (> 0: the shapes overlap).
    """

    kind: str
    body1: str
    body2: str
    pos: NDArray[np.float64]
    normal: NDArray[np.float64]
    force: float
    depth: float


class MujocoScene:
    """Arms (and tissues) in one MuJoCo model.

    Args:
        arms: ``(name, robot, world_T_base (4, 4), capsules)`` per arm; ``capsules`` None: the
            arm's own (:func:`rcmarm.geometry.arm_capsules`); ``()``: no collision geometry.
        tissues: :class:`~rcmarm.export.mjcf_scene.Tissue` bodies.
        dynamics: the settings of every arm (default: each arm TOML's ``[dynamics]``; one
            model has one timestep, gravity and integrator: arms that differ are refused).
        **changes: keys of :class:`~rcmarm.model.dynamics.DynamicsSpec` to change for every
            arm (``gravity_compensation=True``, ``servo_bandwidth=10.0``, ``timestep=...``);
            the port (``port_stiffness``) is the single-arm plant's and is refused here.

    The arms start at their home configurations; :meth:`start` or each view's ``start``
    places them. ``model``, ``data``: MuJoCo's; ``mjcf``: the export.
    """

    name = "mujoco"

    def __init__(self, arms: Sequence[tuple[str, Robot, ArrayLike, Sequence[Capsule] | None]],
                 tissues: Sequence[Tissue] = (), dynamics: DynamicsSpec | None = None,
                 **changes: Any):
        with require("physics", "the MuJoCo scene plant", needs="mujoco"):
            import mujoco
        from ..export.mjcf import to_mjcf
        from ..export.mjcf_scene import scene_mjcf

        self._mj = mujoco
        if dynamics is not None and not isinstance(dynamics, DynamicsSpec):
            raise ConfigurationError(f"dynamics must be a DynamicsSpec, got {dynamics!r}")
        if tissues and not hasattr(mujoco, "mj_geomDistance"):
            raise ConfigurationError(f"a tissue's contact needs mujoco.mj_geomDistance, which "
                                     f"MuJoCo {mujoco.__version__} lacks: upgrade MuJoCo")
        for key in ("port_stiffness", "port_damping"):
            if changes.get(key):
                raise ConfigurationError(f"{key}: the port is the single-arm MuJoCo plant's; a "
                                         f"scene has none (a tissue body is its contact)")
        exports = []
        for name, robot, base, caps in arms:
            mj = to_mjcf(robot, dynamics, meshes=False,
                         collision=True if caps is None else tuple(caps), **changes)
            if mj.dynamics.port_stiffness > 0 or mj.dynamics.port_damping > 0:
                raise ConfigurationError(f"arm {name!r}: its [dynamics] port is the single-arm "
                                         f"plant's; a scene has none")
            exports.append((name, mj, base))
        self.mjcf: SceneMjcf = scene_mjcf(exports, tissues)
        self.spec = exports[0][1].dynamics
        m = self.model = self.mjcf.compile()
        d = self.data = mujoco.MjData(m)
        self.robots = {name: robot for name, robot, _, _ in arms}
        self._io = {name: ArmIO(mujoco, m, robot, mj.kp, mj.kv, mj.dynamics.actuator,
                                prefix=f"{name}/")
                    for (name, robot, _, _), (_, mj, _) in zip(arms, exports, strict=True)}
        for name, io in self._io.items():
            io.place(d, self.robots[name].home)
        mujoco.mj_forward(m, d)
        self._steps = Substeps(self.spec.timestep)
        self.views = {name: MujocoArmView(self, name) for name in self._io}
        self._pending: dict[str, float] = {}
        self._body_name = [m.body(b).name for b in range(m.nbody)]
        # the arm each geom belongs to (None: a tissue, a visual)
        self._geom_arm = [self._arm_of(m.body(int(m.geom_bodyid[g])).name) for g in range(m.ngeom)]
        tid = {t.name: int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"tissue/{t.name}"))
               for t in tissues}
        self._pairs = [(g, int(m.geom_bodyid[g]), tid[t.name], t) for t in tissues
                       for g in range(m.ngeom)
                       if self._geom_arm[g] is not None and m.geom_contype[g] != 0]
        self._ft, self._jacp = np.zeros(6), np.zeros((3, m.nv))
        self._zero3 = np.zeros(3)
        self._tissue_contacts: list[Contact] = []
        self._contacts: list[Contact] = []

    def _arm_of(self, body: str) -> str | None:
        head = body.split("/", 1)[0]
        return head if head in self._io and (body == head or "/" in body) else None

    # ------------------------------------------------------------------ the scene
    def arm(self, name: str) -> MujocoArmView:
        """The view of arm ``name`` (a :class:`~rcmarm.sim.plant.Plant`)."""
        if name not in self.views:
            raise ConfigurationError(f"the scene plant has no arm {name!r} (arms: "
                                     f"{', '.join(self.views)})")
        return self.views[name]

    def start(self, q0: Mapping[str, ArrayLike] | None = None) -> None:
        """Place the arms at ``q0[name]`` (n,) (the others at home), at rest, time 0."""
        self._check_running()
        q0 = dict(q0 or {})
        bad = sorted(set(q0) - set(self._io))
        if bad:
            raise ConfigurationError(f"start: no arms {bad} in the scene plant")
        self.data.time = 0.0
        for name, io in self._io.items():
            robot = self.robots[name]
            io.place(self.data, np.array(robot.check_q(q0.get(name, robot.home)), dtype=float))
        self._forward()
        self._pending.clear()

    def _forward(self) -> None:
        """The state now computed (``mj_forward``) and its contacts."""
        self._mj.mj_forward(self.model, self.data)
        self._tissue_contacts = []
        if self._pairs:
            self._tissue_force()
        self._contacts = self._arm_contacts() + self._tissue_contacts

    def advance(self, dt: float) -> None:
        """Run ``dt`` [s] of physics for all arms under their set-points (whole physics
        steps); :meth:`contacts` are then those of the state reached (one ``mj_forward``:
        the state the arms read). PlantDiverged when MuJoCo warns or the state is not
        finite."""
        self._check_running()
        ns = self._steps.of(dt)
        if self.spec.actuator == "torque":
            for io in self._io.values():
                io.set_ctrl(self.data)
        run_steps(self._mj, self.model, self.data, ns, self._tissue_force if self._pairs
                  else None, self.spec.timestep)
        self._forward()  # the contacts of the state the arms read now
        self._pending.clear()

    def contacts(self) -> list[Contact]:
        """The contacts of the state now (after :meth:`start` or :meth:`advance`): arm–arm,
        then arm–tissue."""
        return list(self._contacts)

    def close(self) -> None:
        self.model = self.data = None

    # ------------------------------------------------------------------ internals
    def _check_running(self) -> None:
        if self.data is None:
            raise RcmarmError("the MuJoCo scene plant is closed")

    def _request(self, name: str, dt: float) -> None:
        """Arm ``name``'s loop asks for ``dt``: the physics runs once every arm asked."""
        if name in self._pending:
            raise RcmarmError(f"arm {name!r} asked to advance twice before the arms "
                              f"{', '.join(n for n in self._io if n not in self._pending)} "
                              f"did: a scene's arms advance together")
        if self._pending and dt != next(iter(self._pending.values())):
            raise ConfigurationError(f"arm {name!r} advances by {dt!r} s, the others by "
                                     f"{next(iter(self._pending.values()))!r} s")
        self._pending[name] = dt
        if len(self._pending) == len(self._io):
            self.advance(dt)

    def _arm_contacts(self) -> list[Contact]:
        mujoco, m, d = self._mj, self.model, self.data
        out = []
        f6 = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            if c.efc_address < 0:
                continue
            g1, g2 = int(c.geom1), int(c.geom2)
            a1, a2 = self._geom_arm[g1], self._geom_arm[g2]
            if a1 is None or a2 is None or a1 == a2:
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            out.append(Contact(ARM_ARM, self._body_name[m.geom_bodyid[g1]],
                               self._body_name[m.geom_bodyid[g2]], c.pos.copy(),
                               c.frame[:3].copy(), float(f6[0]), -float(c.dist)))
        return out

    def _tissue_force(self) -> None:
        """The tissues' forces on the arms at this physics step (after ``mj_step1``: the
        kinematics and velocities of the state now), as ``qfrc_applied``."""
        mujoco, m, d = self._mj, self.model, self.data
        d.qfrc_applied[:] = 0.0
        found = []
        ft, jacp = self._ft, self._jacp
        for g, body, gt, t in self._pairs:
            # broad phase: the bounding spheres apart
            gap = d.geom_xpos[g] - d.geom_xpos[gt]
            if float(gap @ gap) > (m.geom_rbound[g] + m.geom_rbound[gt]) ** 2:
                continue
            dist = mujoco.mj_geomDistance(m, d, g, gt, 1e-3, ft)
            if not dist < 0.0:
                continue
            p, surface = ft[:3].copy(), ft[3:]
            n = surface - p
            norm = math.sqrt(float(n @ n))
            if norm == 0.0:
                continue
            n /= norm
            mujoco.mj_jac(m, d, jacp, None, p, body)
            rate = -float(n @ (jacp @ d.qvel))  # penetration rate at p [m/s]
            depth = -float(dist)
            f = max(0.0, t.stiffness * depth + t.damping * rate)
            if f > 0.0:
                mujoco.mj_applyFT(m, d, f * n, self._zero3, p, body, d.qfrc_applied)
            found.append(Contact(ARM_TISSUE, self._body_name[body], f"tissue/{t.name}", p, n,
                                 f, depth))
        self._tissue_contacts = found


class MujocoArmView(Plant):
    """One arm of a :class:`MujocoScene` behind the single-arm :class:`Plant` contract:
    ``read``/``write`` are this arm's joints and servos; ``advance(dt)`` runs the physics once
    every arm of the scene has asked for the same dt (the arms advance together);
    :meth:`effort` and :meth:`extras` as the single-arm plant's."""

    name = "mujoco"

    def __init__(self, scene: MujocoScene, arm: str):
        self.scene = scene
        self.arm = arm

    def start(self, robot: Robot, q0: ArrayLike) -> None:
        own = self.scene.robots[self.arm]
        if robot is not own and (robot.joint_names != own.joint_names
                                 or robot.actuated_joint_names != own.actuated_joint_names):
            raise ConfigurationError(f"arm {self.arm!r} of the scene plant is {own.name}, not "
                                     f"{robot.name}")
        s = self.scene
        s._check_running()
        s._io[self.arm].place(s.data, np.array(own.check_q(q0), dtype=float))
        s._forward()

    def read(self) -> PlantState:
        self.scene._check_running()
        return self.scene._io[self.arm].read(self.scene.data)

    def write(self, q_des: NDArray[np.float64], qd_des: NDArray[np.float64]) -> None:
        self.scene._check_running()
        self.scene._io[self.arm].write(self.scene.data, q_des, qd_des)

    def advance(self, dt: float) -> None:
        self.scene._request(self.arm, dt)

    def close(self) -> None:  # the scene owns the model
        pass

    def effort(self) -> NDArray[np.float64]:
        """The actuators' generalized forces (n,) [N m, N] on this arm's actuated joints."""
        self.scene._check_running()
        return self.scene._io[self.arm].effort(self.scene.data)

    def extras(self) -> dict[str, float]:
        """``coupling_error`` [rad, m] as the single-arm plant's; ``contact_force`` [N] the
        sum of the normal forces of this arm's contacts at the last physics step."""
        s = self.scene
        s._check_running()
        mine = [c.force for c in s._contacts
                if self.arm in (c.body1.split("/", 1)[0], c.body2.split("/", 1)[0])]
        return {"coupling_error": s._io[self.arm].coupling_error(s.data),
                "contact_force": float(sum(mine))}
