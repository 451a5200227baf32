"""The arm's dynamics settings: the arm description's ``[dynamics]`` table (plain data).

What a physics simulation of the arm needs beyond the URDF (read by
:func:`rcmarm.export.to_mjcf` and :class:`rcmarm.sim.mujoco_plant.MujocoPlant`)::

    [dynamics]
    actuator = "position"        # position | velocity | torque servos, one per actuated joint
    timestep = 0.0005            # physics step [s]
    gravity = [0.0, 0.0, -9.81]  # [m/s²], base frame
    gravity_compensation = false # feed the gravity terms of the inverse dynamics forward
    servo_bandwidth = 20.0       # [Hz]: default gains kp = M_ii ω², kv = 2 ζ M_ii ω, ω = 2π f
    servo_damping_ratio = 1.0    # ζ
    default_link_mass = 0.1      # [kg] for a moving link whose URDF has no <inertial>
    damping = 0.0                # joint viscous damping [N·m·s/rad, N·s/m], every joint
    armature = 0.001             # rotor inertia reflected at the joint [kg·m², kg]
    frictionloss = 0.0           # dry friction [N·m, N]
    port_stiffness = 0.0         # [N/m] the incision's lateral spring (0: no port)
    port_damping = 0.0           # [N·s/m]

    [dynamics.joints.Joint1]     # per URDF joint: any of kp, kv, damping, armature,
    kp = 5000.0                  # frictionloss, effort (the actuator's force limit)

Every key is optional; an arm TOML without the table gets these defaults.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from ..exceptions import ArmDescriptionError

__all__ = ["DynamicsSpec", "JointDynamics", "parse_dynamics", "ACTUATORS"]

#: The servo kinds: position (a PD servo on q_des with the velocity feed-forward), velocity
#: (a velocity servo on q̇_des) and torque (the PD law computed at the control rate, held).
ACTUATORS = ("position", "velocity", "torque")

_JOINT_KEYS = ("kp", "kv", "damping", "armature", "frictionloss", "effort")


@dataclass(frozen=True)
class JointDynamics:
    """Per-joint overrides (None: the arm-wide value or the derived gain)."""

    kp: float | None = None
    kv: float | None = None
    damping: float | None = None
    armature: float | None = None
    frictionloss: float | None = None
    effort: float | None = None


@dataclass(frozen=True)
class DynamicsSpec:
    """The ``[dynamics]`` table (units SI; see the module docstring for each key)."""

    actuator: str = "position"
    timestep: float = 0.0005
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    gravity_compensation: bool = False
    servo_bandwidth: float = 20.0
    servo_damping_ratio: float = 1.0
    default_link_mass: float = 0.1
    damping: float = 0.0
    armature: float = 0.001
    frictionloss: float = 0.0
    port_stiffness: float = 0.0
    port_damping: float = 0.0
    joints: dict[str, JointDynamics] = field(default_factory=dict)

    def joint(self, name: str) -> JointDynamics:
        """The overrides of one URDF joint (all None when the table names none)."""
        return self.joints.get(name, JointDynamics())

    def replace(self, **changes) -> DynamicsSpec:
        """A copy with some keys changed, checked like the TOML's."""
        return parse_dynamics({**_as_table(self), **changes}, "dynamics options",
                              allow_joints_objects=True)


def _as_table(spec: DynamicsSpec) -> dict:
    out = {f.name: getattr(spec, f.name) for f in dataclasses.fields(spec)}
    out["gravity"] = list(spec.gravity)
    return out


def _num(v: object, what: str, where: str, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
            or (v <= 0 if positive else v < 0):
        raise ArmDescriptionError(f"{where}: [dynamics] {what} must be a finite number "
                                  f"{'> 0' if positive else '>= 0'}, got {v!r}")
    return float(v)


def parse_dynamics(raw: object, where: str, allow_joints_objects: bool = False
                   ) -> DynamicsSpec:
    """The ``[dynamics]`` table as a :class:`DynamicsSpec`, or ArmDescriptionError naming the
    key (``where``: the file, for the message). Joint names are checked against the robot
    by the exporter."""
    if not isinstance(raw, dict):
        raise ArmDescriptionError(f"{where}: [dynamics] must be a table")
    names = {f.name for f in dataclasses.fields(DynamicsSpec)}
    unknown = set(raw) - names
    if unknown:
        raise ArmDescriptionError(f"{where}: [dynamics] unknown keys {sorted(unknown)} "
                                  f"(valid: {', '.join(sorted(names))})")
    d = DynamicsSpec()
    act = raw.get("actuator", d.actuator)
    if act not in ACTUATORS:
        raise ArmDescriptionError(f"{where}: [dynamics] actuator must be one of "
                                  f"{', '.join(ACTUATORS)}, got {act!r}")
    g = raw.get("gravity", list(d.gravity))
    if not isinstance(g, (list, tuple)) or len(g) != 3 or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
            for x in g):
        raise ArmDescriptionError(f"{where}: [dynamics] gravity must be 3 finite numbers "
                                  f"[m/s²], got {g!r}")
    gravity = (float(g[0]), float(g[1]), float(g[2]))
    comp = raw.get("gravity_compensation", d.gravity_compensation)
    if not isinstance(comp, bool):
        raise ArmDescriptionError(f"{where}: [dynamics] gravity_compensation must be true or "
                                  f"false, got {comp!r}")
    joints_raw = raw.get("joints", {})
    if not isinstance(joints_raw, dict):
        raise ArmDescriptionError(f"{where}: [dynamics.joints] must be a table of joints")
    joints: dict[str, JointDynamics] = {}
    for jname, jt in joints_raw.items():
        if allow_joints_objects and isinstance(jt, JointDynamics):
            joints[jname] = jt
            continue
        if not isinstance(jt, dict) or set(jt) - set(_JOINT_KEYS):
            raise ArmDescriptionError(
                f"{where}: [dynamics.joints.{jname}] must be a table of "
                f"{', '.join(_JOINT_KEYS)}, got {jt!r}")
        joints[jname] = JointDynamics(**{
            k: _num(v, f"joints.{jname}.{k}", where, positive=k == "effort")
            for k, v in jt.items()})
    pos = ("timestep", "servo_bandwidth", "servo_damping_ratio", "default_link_mass")
    nonneg = ("damping", "armature", "frictionloss", "port_stiffness", "port_damping")
    vals = {k: _num(raw.get(k, getattr(d, k)), k, where, positive=True) for k in pos}
    vals.update({k: _num(raw.get(k, getattr(d, k)), k, where) for k in nonneg})
    if vals["timestep"] > 0.1:
        raise ArmDescriptionError(f"{where}: [dynamics] timestep {vals['timestep']!r} s is "
                                  "too long for a physics step (at most 0.1 s)")
    return DynamicsSpec(actuator=act, gravity=gravity,
                        gravity_compensation=comp, joints=joints, **vals)
