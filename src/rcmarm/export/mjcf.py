"""MJCF export: the arm as a MuJoCo model (bodies, joints, inertials, meshes, the coupling as
equality constraints, one servo per actuated joint, sites at the RCM, end effector and tip).

The body tree is rcmarm's frame tree: one body per URDF link, placed as rcmarm places it
(the joint origin at q = 0), its joint at the body origin along the URDF axis, so MuJoCo's
forward kinematics at ``qpos = A q + b`` equals rcmarm's (tests hold the sites to 1e-9 m).
Frames that are no URDF link (an added ``rcm`` frame) and the arm's named frames are sites.

The coupling ``q_urdf = A q + b`` (eq. 2; the parallelogram q7, −q7, q7 and every mimic) is one
``<equality><joint polycoef="b m 0 0 0">`` per one-source coupled joint, a fixed tendon held
at ``b`` for a multi-source one (MuJoCo's joint equality couples two joints only).

Dynamics come from the URDF ``<inertial>`` (as given; a moving link without one gets
``default_link_mass`` at the middle of the link, see :func:`to_mjcf`) and from the arm TOML's
``[dynamics]`` table (:class:`rcmarm.model.dynamics.DynamicsSpec`).
"""

from __future__ import annotations

import math
import os
import re
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .._optional import require
from ..exceptions import ArmDescriptionError, JointNotFoundError, RcmarmError
from ..geometry.primitives import Capsule
from ..kinematics.fk import fk_all
from ..model.dynamics import DynamicsSpec

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["MjcfModel", "to_mjcf", "SITES", "MESH_FORMATS"]

#: The sites every export carries (those the arm has): name -> what it marks.
SITES = {"rcm": "the RCM point (the arm's rcm_frame)", "eef": "the end effector (eef_frame)",
         "tip": "the instrument tip (tip_frame)",
         "instrument": "the instrument line's frame (its origin; the line runs along "
                       "robot.arm.instrument_axis in it)"}

#: Mesh files MuJoCo reads; visuals in other formats (.dae) are left out of the export.
MESH_FORMATS = (".stl", ".obj")

# MuJoCo's joint kind per URDF type.
_MJ_JOINT = {"revolute": "hinge", "continuous": "hinge", "prismatic": "slide"}


def _f(x: float) -> str:
    """A float written so that it reads back bit for bit."""
    return repr(float(x))


def _v(a) -> str:
    return " ".join(_f(x) for x in np.asarray(a, dtype=float).ravel())


def _quat(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method; exact to
    rounding, no library needed for 3×3)."""
    t = np.trace(R)
    if t > 0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    a = np.array(q)
    return a / np.linalg.norm(a)


def _place(el: ET.Element, X: NDArray[np.float64]) -> None:
    el.set("pos", _v(X[:3, 3]))
    el.set("quat", _v(_quat(X[:3, :3])))


@dataclass(frozen=True)
class MjcfModel:
    """An exported MuJoCo model.

    Attributes:
        xml: the MJCF text; meshes are named by their keys in ``meshes`` (``meshdir``
            ``meshes``, as :meth:`write` lays them out).
        meshes: asset file name -> the mesh file it copies.
        joint_names: the actuated joints, in q order; actuator k drives q[k].
        coupled: the coupled URDF joints (each held by an equality constraint).
        dynamics: the settings it was built with.
        kp, kv: (n,) the servo gains of the actuated joints [N/m, N·m/rad; N·s/m, N·m·s/rad].
        default_inertial: the moving links that had no URDF ``<inertial>`` (given
            ``default_link_mass``).
    """

    xml: str
    meshes: dict[str, Path]
    joint_names: tuple[str, ...]
    coupled: tuple[str, ...]
    dynamics: DynamicsSpec
    kp: NDArray[np.float64]
    kv: NDArray[np.float64]
    default_inertial: tuple[str, ...] = field(default=())

    def assets(self) -> dict[str, bytes]:
        """The mesh files by asset name (for ``mujoco.MjModel.from_xml_string``)."""
        return {f"meshes/{k}": p.read_bytes() for k, p in self.meshes.items()}

    def compile(self) -> Any:
        """The model compiled by MuJoCo (``mujoco.MjModel``)."""
        with require("physics", "the MuJoCo export", needs="mujoco"):
            import mujoco
        try:
            return mujoco.MjModel.from_xml_string(self.xml, self.assets())
        except ValueError as e:  # MuJoCo's compiler error
            raise RcmarmError(f"MuJoCo refused the exported model: {e}") from e

    def write(self, out_dir: str | os.PathLike, name: str = "robot") -> Path:
        """Write ``out_dir/<name>.xml`` and ``out_dir/meshes/*`` (each file whole: written
        to a temporary file, then renamed); returns the XML path."""
        return write_model(out_dir, name, self.xml, self.meshes)


def write_model(out_dir: str | os.PathLike, name: str, xml: str, meshes: dict[str, Path]
                ) -> Path:
    """Write ``out_dir/<name>.xml`` and the ``meshes`` (asset name -> file) to
    ``out_dir/meshes/``, each file whole; the XML's path."""
    out = Path(out_dir)
    try:
        (out / "meshes").mkdir(parents=True, exist_ok=True)
        for k, p in meshes.items():
            _write_whole(out / "meshes" / k, p.read_bytes())
        xml_path = out / f"{_file_name(name)}.xml"
        _write_whole(xml_path, xml.encode("utf-8"))
    except OSError as e:
        raise RcmarmError(f"cannot write the MJCF export to {out}: {e}") from e
    return xml_path


def _file_name(name: str) -> str:
    """A name from the URDF made safe as a file name in the export's folder (no folders, no
    leading dot)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name).lstrip(".") or "robot"


def _write_whole(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _default_inertial(robot: Robot, frame: int, Xz: NDArray[np.float64]
                      ) -> tuple[NDArray[np.float64], float]:
    """Centre of mass (3,) in the link frame and the radius of gyration [m] of a link with no
    URDF inertial: the middle of the segment from the link origin to its children's joint
    origins (the link origin for a leaf), a sphere of half that length (at least 1 cm)."""
    kids = [c for c in range(robot.n_frames) if robot.frame_parents[c] == frame]
    if not kids:
        return np.zeros(3), 0.01
    ends = np.array([np.linalg.inv(Xz[frame]) @ Xz[c] for c in kids])[:, :3, 3]
    end = ends.mean(axis=0)
    return end / 2.0, max(0.01, float(np.linalg.norm(end)) / 2.0)


def to_mjcf(robot: Robot, dynamics: DynamicsSpec | None = None, *, meshes: bool = True,
            collision: bool | Sequence[Capsule] = False, **changes) -> MjcfModel:
    """The robot as a MuJoCo model (see the module docstring).

    Args:
        robot: a robot with an arm description (its RCM, end-effector and tip frames become
            sites ``rcm``, ``eef``, ``tip``, ``instrument``).
        dynamics: the settings (default: the arm TOML's ``[dynamics]`` table).
        meshes: include the visual meshes (STL, OBJ found on disk) as geoms without contact.
        collision: the collision geometry: False none; True the arm's capsules
            (:func:`rcmarm.geometry.arm_capsules`: the instrument's shaft and tip, the arm
            TOML's ``[collision]`` entries and the capsules it asks fitted to the links,
            :func:`rcmarm.geometry.link_capsules`); or the capsules to use. Each is a
            ``capsule`` geom named ``capsule_<name>`` in its frame's body (a ``sphere`` when
            its segment is a point), massless (the inertials are the URDF's), ``group`` 2,
            ``contype = 2``, ``conaffinity = 1``: it touches a default geom (contype 1) but
            not the arm's own capsules (:func:`scene_mjcf` gives every arm its own bits).
        changes: keys of :class:`DynamicsSpec` to change (``gravity_compensation=True``...).

    The servo gains a joint's ``[dynamics.joints]`` entry does not set are derived from the
    arm: with ``M_A = Aᵀ M(q_home) A`` the joint-space inertia reflected to the actuated
    joints (armature included) and ``m_k = 1 / (M_A⁻¹)[k,k]`` the inertia joint k meets when
    the others are free (at most ``M_A[k,k]``: the conservative choice, which keeps a PD law
    held over a control period stable), ``kp_k = m_k ω²`` and ``kv_k = 2 ζ m_k ω`` with
    ``ω = 2π servo_bandwidth``, ``ζ = servo_damping_ratio``: every joint a critically damped
    servo of the same bandwidth. Needs MuJoCo (``pip install 'rcmarm[physics]'``).

    Raises:
        ArmDescriptionError: no arm description; a ``[dynamics.joints]`` name the robot lacks.
        MissingDependencyError: MuJoCo is not installed.
    """
    if robot.arm is None:
        raise ArmDescriptionError("the MJCF export needs an arm description (load the arm "
                                  "from its TOML)")
    spec = dynamics if dynamics is not None else robot.arm.description.dynamics
    if changes:
        spec = spec.replace(**changes)
    for j in spec.joints:
        if j not in robot.joint_names:
            raise JointNotFoundError(j, robot.joint_names)
    with require("physics", "the MuJoCo export", needs="mujoco"):
        import mujoco
    n = robot.n
    # Pass 1 with unit gains, to measure the inertia the servos see; pass 2 with the gains.
    kp1, kv1 = np.ones(n), np.ones(n)
    caps = _collision_capsules(robot, collision)
    xml, mesh_files, default_links = _build(robot, spec, kp1, kv1, meshes, caps)
    m = _compile(mujoco, xml, mesh_files)
    d = mujoco.MjData(m)
    A = robot.coupling.A
    d.qpos[:] = robot.q_urdf(robot.home)
    mujoco.mj_forward(m, d)
    M = full_mass_matrix(mujoco, m, d)
    Ma = 1.0 / np.diag(np.linalg.inv(A.T @ M @ A))  # the inertia each joint's servo meets
    w = 2.0 * math.pi * spec.servo_bandwidth
    kp = Ma * w * w
    kv = 2.0 * spec.servo_damping_ratio * Ma * w
    for k, name in enumerate(robot.actuated_joint_names):
        jd = spec.joint(name)
        kp[k] = kp[k] if jd.kp is None else jd.kp
        kv[k] = kv[k] if jd.kv is None else jd.kv
    xml, mesh_files, default_links = _build(robot, spec, kp, kv, meshes, caps)
    act = set(robot.actuated_joint_names)
    return MjcfModel(xml, mesh_files, robot.actuated_joint_names,
                     tuple(j for j in robot.joint_names if j not in act), spec, kp, kv,
                     default_links)


def full_mass_matrix(mujoco, m, d) -> NDArray[np.float64]:
    """The dense joint-space inertia (nv, nv) of MuJoCo data after ``mj_forward``
    (``mj_fullM`` takes ``d.qM`` up to MuJoCo 3, ``d`` itself from MuJoCo 4)."""
    M = np.zeros((m.nv, m.nv))
    if hasattr(d, "qM"):
        mujoco.mj_fullM(m, M, d.qM)
    else:
        mujoco.mj_fullM(m, d, M)
    return M


def _compile(mujoco, xml: str, mesh_files: dict[str, Path]):
    try:
        return mujoco.MjModel.from_xml_string(
            xml, {f"meshes/{k}": p.read_bytes() for k, p in mesh_files.items()})
    except ValueError as e:
        raise RcmarmError(f"MuJoCo refused the exported model: {e}") from e


def _collision_capsules(robot: Robot, collision: bool | Sequence[Capsule]
                        ) -> tuple[Capsule, ...]:
    if collision is True:
        from ..geometry.capsules import arm_capsules

        return arm_capsules(robot)
    if collision is False:
        return ()
    caps = tuple(collision)
    for c in caps:
        if not isinstance(c, Capsule) or not 0 <= c.frame < robot.n_frames:
            raise ArmDescriptionError(f"collision: a capsule of one of the robot's "
                                      f"{robot.n_frames} frames expected, got {c!r}")
    return caps


def _build(robot: Robot, spec: DynamicsSpec, kp: NDArray[np.float64], kv: NDArray[np.float64],
           with_meshes: bool, capsules: Sequence[Capsule] = ()
           ) -> tuple[str, dict[str, Path], tuple[str, ...]]:
    arm = robot.arm
    assert arm is not None
    # Placements at q_urdf = 0, where every joint motion is the identity: X0[f] is the pose
    # of frame f relative to its parent, as rcmarm's tree holds it.
    Xz = fk_all(robot.tree, np.zeros(len(robot.joint_names)))
    parents = robot.frame_parents
    X0 = np.array([Xz[f] if parents[f] < 0 else np.linalg.inv(Xz[parents[f]]) @ Xz[f]
                   for f in range(robot.n_frames)])
    urdf_joints = {j.name: j for j in robot.urdf.joints}
    links = {lk.name: lk for lk in robot.urdf.links}
    act = robot.actuated_joint_names
    lower, upper = robot.lower, robot.upper

    root = ET.Element("mujoco", model=robot.name)
    ET.SubElement(root, "compiler", angle="radian", inertiafromgeom="false",
                  meshdir=".", autolimits="true", balanceinertia="false",
                  boundmass="0", boundinertia="0")
    ET.SubElement(root, "option", timestep=_f(spec.timestep), integrator="implicitfast",
                  gravity=_v(spec.gravity))
    asset = ET.SubElement(root, "asset")
    world = ET.SubElement(root, "worldbody")
    mesh_files: dict[str, Path] = {}
    default_links: list[str] = []
    body_of: dict[int, ET.Element] = {0: world}
    # Pose of each frame relative to the body it lives in (itself, or an ancestor link).
    in_body: dict[int, tuple[int, NDArray[np.float64]]] = {0: (0, np.eye(4))}
    gravcomp = "1" if spec.gravity_compensation else "0"
    root_link = links.get(robot.frame_names[0])
    if root_link is not None:
        for vi, vis in enumerate(root_link.visuals):
            _visual(world, asset, vis, f"{root_link.name}_{vi}",
                    mesh_files if with_meshes else None)
    for f in range(1, robot.n_frames):
        p = int(parents[f])
        pb, Xp = in_body[p]
        name = robot.frame_names[f]
        jname = robot.frame_joint(f)
        if name not in links or jname is None:  # an added frame: a place in its parent body
            in_body[f] = (pb, Xp @ X0[f])
            continue
        body = ET.SubElement(body_of[pb], "body", name=name, gravcomp=gravcomp)
        _place(body, Xp @ X0[f])
        body_of[f] = body
        in_body[f] = (f, np.eye(4))
        uj = urdf_joints[jname]
        link = links[name]
        moving = uj.type in _MJ_JOINT
        if link.inertial is not None and link.inertial.mass > 0:
            ine = link.inertial
            I = ine.origin[:3, :3] @ ine.inertia @ ine.origin[:3, :3].T  # in the link frame
            ET.SubElement(body, "inertial", pos=_v(ine.origin[:3, 3]), mass=_f(ine.mass),
                          fullinertia=_v([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2],
                                          I[1, 2]]))
        elif moving:
            com, r = _default_inertial(robot, f, Xz)
            i = 0.4 * spec.default_link_mass * r * r
            ET.SubElement(body, "inertial", pos=_v(com), mass=_f(spec.default_link_mass),
                          diaginertia=_v([i, i, i]))
            default_links.append(name)
        if moving:
            # [dynamics.joints] first, then the URDF's <dynamics>, then [dynamics]
            jd = spec.joint(jname)
            damping = _first(jd.damping, uj.damping, spec.damping)
            friction = _first(jd.frictionloss, uj.friction, spec.frictionloss)
            je = ET.SubElement(body, "joint", name=jname, type=_MJ_JOINT[uj.type],
                               axis=_v(robot.joint_axis(jname)), pos="0 0 0",
                               damping=_f(damping), frictionloss=_f(friction),
                               armature=_f(_first(jd.armature, spec.armature)))
            if jname in act:
                k = act.index(jname)
                if math.isfinite(lower[k]) and math.isfinite(upper[k]):
                    je.set("range", _v([lower[k], upper[k]]))
        for vi, vis in enumerate(link.visuals):
            _visual(body, asset, vis, f"{name}_{vi}", mesh_files if with_meshes else None)
    sites = {"rcm": arm.rcm_frame, "eef": arm.eef_frame, "tip": arm.tip_frame,
             "instrument": arm.instrument_frame}
    for sname, sf in sites.items():
        if sf is None or sf < 0:
            continue
        b, X = in_body[sf]
        s = ET.SubElement(body_of[b], "site", name=sname, size="0.002", group="3")
        _place(s, X)
    used: set[str] = set()
    # contacts as stiff as the step allows (MuJoCo's advice: a time constant of at least two
    # steps; its default, 20 ms, lets servos push one arm's capsule 4 mm into another's)
    solref = _v([4.0 * spec.timestep, 1.0])
    for cap in capsules:
        b, X = in_body[cap.frame]
        _capsule_geom(body_of[b], cap, X, used, solref)
    # The coupling: every coupled URDF joint held at A q + b.
    equality = ET.SubElement(root, "equality")
    tendons = None
    c = robot.coupling
    eq_ref = _v([2.0 * spec.timestep, 1.0])
    for i, jname in enumerate(c.urdf_joint_names):
        if jname in act:
            continue
        terms = c.terms[i]
        if len(terms) == 1:
            a, mult = terms[0]
            ET.SubElement(equality, "joint", name=f"couple_{jname}", joint1=jname,
                          joint2=act[a], polycoef=_v([c.b[i], mult, 0, 0, 0]), solref=eq_ref,
                          solimp="0.99 0.999 0.001")
        else:
            if tendons is None:
                tendons = ET.SubElement(root, "tendon")
            t = ET.SubElement(tendons, "fixed", name=f"couple_{jname}")
            ET.SubElement(t, "joint", joint=jname, coef="1")
            for a, mult in terms:
                ET.SubElement(t, "joint", joint=act[a], coef=_f(-mult))
            ET.SubElement(equality, "tendon", name=f"couple_{jname}", tendon1=f"couple_{jname}",
                          polycoef=_v([c.b[i], 0, 0, 0, 0]), solref=eq_ref,
                          solimp="0.99 0.999 0.001")
    actuator = ET.SubElement(root, "actuator")
    for k, jname in enumerate(act):
        jd = spec.joint(jname)
        if spec.actuator == "position":  # force = kp (ctrl − q) − kv q̇
            a_el = ET.SubElement(actuator, "general", name=jname, joint=jname,
                                 gainprm=_f(kp[k]), biastype="affine",
                                 biasprm=_v([0.0, -kp[k], -kv[k]]))
        elif spec.actuator == "velocity":  # force = kv (ctrl − q̇)
            a_el = ET.SubElement(actuator, "general", name=jname, joint=jname,
                                 gainprm=_f(kv[k]), biastype="affine",
                                 biasprm=_v([0.0, 0.0, -kv[k]]))
        elif np.count_nonzero(c.A[:, k]) == 1:  # torque: force = ctrl
            a_el = ET.SubElement(actuator, "motor", name=jname, joint=jname, gear="1")
        else:
            # A torque drives its coupled joints too, as the mechanism transmits it: through
            # a fixed tendon of coefficients A[:, k], the generalized force A[:, k] τ (a
            # torque on the joint alone would meet the light link there, not the inertia
            # Aᵀ M A the gains were made for, and a held PD law would go unstable).
            if tendons is None:
                tendons = ET.SubElement(root, "tendon")
            t = ET.SubElement(tendons, "fixed", name=f"drive_{jname}")
            for row in np.flatnonzero(c.A[:, k]):
                ET.SubElement(t, "joint", joint=c.urdf_joint_names[row], coef=_f(c.A[row, k]))
            a_el = ET.SubElement(actuator, "motor", name=jname, tendon=f"drive_{jname}",
                                 gear="1")
        if jd.effort is not None:
            a_el.set("forcerange", _v([-jd.effort, jd.effort]))
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n", mesh_files, tuple(default_links)


def _capsule_geom(body: ET.Element, c: Capsule, X: NDArray[np.float64], used: set[str],
                  solref: str) -> None:
    """Capsule ``c`` as a contact geom of ``body``; ``X`` the pose of its frame in the body."""
    if c.radius <= 0:
        return  # a point touches nothing (MuJoCo refuses a geom of size 0)
    name = f"capsule_{c.name}"
    k = 1
    while name in used:  # two capsules of one name (say two "shaft" entries): both kept
        k += 1
        name = f"capsule_{c.name}_{k}"
    used.add(name)
    a = X[:3, :3] @ np.asarray(c.a) + X[:3, 3]
    b = X[:3, :3] @ np.asarray(c.b) + X[:3, 3]
    attrs = {"name": name, "group": "2", "mass": "0", "contype": "2", "conaffinity": "1",
             "rgba": "0.9 0.5 0.1 0.4", "size": _f(c.radius), "solref": solref}
    if np.array_equal(a, b):
        ET.SubElement(body, "geom", attrs, type="sphere", pos=_v(a))
    else:
        ET.SubElement(body, "geom", attrs, type="capsule", fromto=_v(np.concatenate([a, b])))


def _first(*values: float | None) -> float:
    """The first value that is given (not None)."""
    return next(float(v) for v in values if v is not None)


def _visual(body: ET.Element, asset: ET.Element, vis, name: str,
            mesh_files: dict[str, Path] | None) -> None:
    """A visual as a geom without contact or mass (the inertials are the URDF's)."""
    attrs = {"contype": "0", "conaffinity": "0", "group": "1", "mass": "0"}
    if vis.rgba is not None:
        attrs["rgba"] = _v(vis.rgba)
    if vis.kind == "mesh":
        if mesh_files is None or vis.path is None or vis.path.suffix.lower() not in MESH_FORMATS:
            return
        fname = f"{_file_name(name)}{vis.path.suffix.lower()}"
        mesh_files[fname] = vis.path
        ET.SubElement(asset, "mesh", name=name, file=f"meshes/{fname}", scale=_v(vis.scale))
        g = ET.SubElement(body, "geom", attrs, type="mesh", mesh=name)
    elif vis.kind == "box" and vis.size is not None:
        g = ET.SubElement(body, "geom", attrs, type="box", size=_v(np.asarray(vis.size) / 2))
    elif vis.kind == "cylinder" and vis.radius is not None and vis.length is not None:
        g = ET.SubElement(body, "geom", attrs, type="cylinder",
                          size=_v([vis.radius, vis.length / 2]))
    elif vis.kind == "sphere" and vis.radius is not None:
        g = ET.SubElement(body, "geom", attrs, type="sphere", size=_v([vis.radius]))
    else:
        return
    if g.get("type") != "mesh" and not all(float(x) > 0 for x in g.get("size", "").split()):
        body.remove(g)  # a degenerate primitive (size 0): nothing to draw
        return
    _place(g, vis.origin)
