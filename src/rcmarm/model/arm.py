"""Arm description: names an RCM arm's parts beside its URDF (a small TOML file).

```toml
urdf = "arm.urdf"                  # relative to this file
eef_frame = "Link13"               # end effector: origin of the distal wrist axis
rcm_frame = "rcm"                  # frame at the remote center, or "auto"
cartesian_joints = ["Joint1", "Joint2", "Joint3", "Joint4", "Joint5"]
roll_joint = "Joint6"              # spherical arm roll; its origin is p_car
[coupling]                         # needed only when the URDF has no <mimic>
Joint8 = { joint = "Joint7", multiplier = -1.0 }
# several actuated joints driving one URDF joint (a differential wrist): a sum of terms
# wrist_pitch = { terms = [{ joint = "m1", multiplier = 1.0 }, { joint = "m2", multiplier = 1.0 }] }
```

Optional keys: ``tip_frame``, ``pitch_joint``, ``insertion_joint``, ``instrument_roll_joint``,
``wrist_joints`` (inferred along the chain to the end effector when absent), ``gripper_joints``
(a jaw: commanded on its own, never by the arm's controllers), ``held_joints`` (locked, e.g.
set-up joints on brakes), ``home`` (n_act values, the start configuration) and ``[limits]``
(``Joint = { lower = ..., upper = ..., velocity = ... }``, any subset: replaces the URDF's limits
of that joint before they map to the actuated joints; :func:`rcmarm.model.urdf.limit_table`)
and ``[collision]`` (capsules per link for the safety tasks, given or fitted to the link's
meshes: :func:`collision_table`).

Instead of ``urdf``, ``dh = "PSM.json"`` names a dVRK kinematic json and ``tool = "TOOL.json"``
optionally its instrument (both relative to this file; :mod:`rcmarm.model.dh`).

Joint roles: every actuated joint is Cartesian, one of the RCM arm's (roll, pitch, insertion,
instrument roll, wrist), a gripper, held, or has no role. Only the Cartesian and RCM-arm joints
are driven by a controller (:attr:`RcmArm.driven`); the others keep a rate of exactly zero.

:func:`resolve_arm` turns the description (names) into an :class:`RcmArm` (indices) for a
kinematic tree and its coupling; with ``rcm_frame = "auto"`` it adds the RCM frame to the tree.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, overload

import numpy as np
from numpy.typing import NDArray

from ..arm_io import read_toml_table
from ..exceptions import ArmDescriptionError, UnknownChoiceError
from .coupling import Coupling, JointCoupling, LinearCoupling
from .dynamics import DynamicsSpec, parse_dynamics
from .tree import KinematicTree
from .urdf import Mimic, RcmarmWarning, UrdfModel, limit_table

__all__ = ["ArmDescription", "read_arm_toml", "RcmArm", "RcmCheck", "ARM_JACOBIANS",
           "resolve_arm", "line_distances", "best_pivot",
           "DEFAULT_RCM_TOLERANCE", "collision_table", "COLLISION_KEYS", "COLLISION_OPTIONS"]

ARM_JACOBIANS = ("car5", "car6", "rcm", "all")
#: [m] default ``rcm_tolerance``: how far the instrument line may pass from the RCM point
#: before the RCM check warns (CAD exports and xacro models are exact to well below this).
DEFAULT_RCM_TOLERANCE = 5e-4

_KEYS = {"urdf", "eef_frame", "rcm_frame", "tip_frame", "cartesian_joints", "roll_joint",
         "pitch_joint", "insertion_joint", "instrument_roll_joint", "wrist_joints", "home",
         "coupling", "name", "gripper_joints", "held_joints", "rcm_tolerance", "dh", "tool",
         "limits", "dynamics", "package_dirs", "collision"}


@dataclass(frozen=True)
class ArmDescription:
    """The named parts of an RCM arm, as written in its description (names, not indices)."""

    eef_frame: str
    roll_joint: str
    rcm_frame: str = "auto"
    cartesian_joints: tuple[str, ...] = ()
    tip_frame: str | None = None
    pitch_joint: str | None = None
    insertion_joint: str | None = None
    instrument_roll_joint: str | None = None
    wrist_joints: tuple[str, ...] | None = None
    home: tuple[float, ...] | None = None
    coupling: dict[str, JointCoupling] = field(default_factory=dict)
    gripper_joints: tuple[str, ...] = ()
    held_joints: tuple[str, ...] = ()
    rcm_tolerance: float = DEFAULT_RCM_TOLERANCE
    #: the model file's kind ("urdf", or "dh": a dVRK kinematic json) and a dVRK tool json
    model_format: str = "urdf"
    tool: Path | None = None
    #: ``[limits]``: per URDF joint, the limits that replace the URDF's (lower, upper, velocity)
    limits: dict[str, dict[str, float]] = field(default_factory=dict)
    #: ``[dynamics]``: what a physics simulation needs beyond the URDF (defaults when absent)
    dynamics: DynamicsSpec = field(default_factory=DynamicsSpec)
    #: ``package_dirs``: folders (relative to the TOML) where ``package://`` meshes are found
    package_dirs: tuple[Path, ...] = ()
    #: ``[collision]``: capsules per frame name ``{a, b, radius}`` (frame coordinates, m), and
    #: the default instrument capsules ``shaft = {radius, length}`` / ``tip = {radius}`` or
    #: ``false`` to leave one out; a link's ``"mesh"`` (fitted to its geometry) or ``false``
    #: (none), ``auto`` (bool) and ``margin`` (m) (:func:`rcmarm.geometry.arm_capsules`)
    collision: dict[str, dict[str, object] | bool | str | float] = field(default_factory=dict)


@overload
def _str(d: dict, key: str, path: Path, required: Literal[True] = ...) -> str: ...
@overload
def _str(d: dict, key: str, path: Path, required: bool) -> str | None: ...
def _str(d: dict, key: str, path: Path, required: bool = True) -> str | None:
    """``d[key]``, a non-empty string; None when absent and not ``required``."""
    v = d.get(key)
    if v is None:
        if required:
            raise ArmDescriptionError(f"{path}: missing key {key!r}")
        return None
    if not isinstance(v, str) or not v:
        raise ArmDescriptionError(f"{path}: {key!r} must be a non-empty string, got {v!r}")
    return v


def _tolerance(d: dict, path: Path) -> float:
    v = d.get("rcm_tolerance", DEFAULT_RCM_TOLERANCE)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v)
                                                                      and v > 0):
        raise ArmDescriptionError(f"{path}: 'rcm_tolerance' must be a positive number of "
                                  f"meters, got {v!r}")
    return float(v)


def _names(d: dict, key: str, path: Path) -> tuple[str, ...] | None:
    v = d.get(key)
    if v is None:
        return None
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        raise ArmDescriptionError(f"{path}: {key!r} must be a list of joint names, got {v!r}")
    return tuple(v)


_COUPLING_FORMS = ("{ joint = \"a\", multiplier = m, offset = o } or { terms = [{ joint = "
                   "\"a\", multiplier = m }, ...], offset = o }")


def _number(v: object, what: str, path: Path) -> float:
    """A finite number of the [coupling] table (not a bool, not a string)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ArmDescriptionError(f"{path}: {what} must be numbers, got {v!r}")
    if not math.isfinite(v):
        raise ArmDescriptionError(f"{path}: {what}: NaN or inf")
    return float(v)


def _coupling_table(raw: object, p: Path) -> dict[str, JointCoupling]:
    """The [coupling] table: per URDF joint one source (a Mimic) or terms (a LinearCoupling).
    Whether the joints exist and are actuated is checked with the URDF (CouplingError)."""
    if not isinstance(raw, dict):
        raise ArmDescriptionError(f"{p}: [coupling] must be a table")
    coupling: dict[str, JointCoupling] = {}
    for name, spec in raw.items():
        if not isinstance(spec, dict) or ("joint" in spec) == ("terms" in spec):
            raise ArmDescriptionError(f"{p}: coupling {name!r} must be {_COUPLING_FORMS}, "
                                      f"got {spec!r}")
        what = f"coupling {name!r}"
        o = _number(spec.get("offset", 0.0), f"{what}: multiplier/offset", p)
        if "joint" in spec:
            extra = set(spec) - {"joint", "multiplier", "offset"}
            if extra:
                raise ArmDescriptionError(f"{p}: {what}: unknown keys {sorted(extra)}")
            if not isinstance(spec["joint"], str) or not spec["joint"]:
                raise ArmDescriptionError(f"{p}: {what}: 'joint' must be a joint name, got "
                                          f"{spec['joint']!r}")
            m = _number(spec.get("multiplier", 1.0), f"{what}: multiplier/offset", p)
            coupling[name] = Mimic(spec["joint"], m, o)
            continue
        extra = set(spec) - {"terms", "offset"}
        if extra:
            raise ArmDescriptionError(f"{p}: {what}: unknown keys {sorted(extra)} (a coupling "
                                      "with terms takes 'terms' and 'offset')")
        terms = spec["terms"]
        if not isinstance(terms, list) or not terms:
            raise ArmDescriptionError(f"{p}: {what}: 'terms' must be a non-empty list of "
                                      f"{{ joint = \"a\", multiplier = m }}, got {terms!r}")
        out: list[tuple[str, float]] = []
        for k, t in enumerate(terms):
            if not isinstance(t, dict) or not isinstance(t.get("joint"), str) or not t["joint"]:
                raise ArmDescriptionError(f"{p}: {what}: term {k} must be {{ joint = \"a\", "
                                          f"multiplier = m }}, got {t!r}")
            if set(t) - {"joint", "multiplier"}:
                raise ArmDescriptionError(f"{p}: {what}: term {k}: unknown keys "
                                          f"{sorted(set(t) - {'joint', 'multiplier'})}")
            if t["joint"] in (j for j, _ in out):
                raise ArmDescriptionError(f"{p}: {what}: the joint {t['joint']!r} is named in "
                                          "two terms")
            out.append((t["joint"], _number(t.get("multiplier", 1.0),
                                            f"{what}: term {k}: multiplier", p)))
        coupling[name] = LinearCoupling(tuple(out), o)
    return coupling


def read_arm_toml(path: str | os.PathLike) -> tuple[ArmDescription, Path]:
    """Read an arm description; returns it and the resolved URDF (or DH json) path."""
    p = Path(path)
    d = read_toml_table(p, "arm description", ArmDescriptionError)
    unknown = set(d) - _KEYS
    if unknown:
        raise ArmDescriptionError(f"{p}: unknown keys {sorted(unknown)} "
                                  f"(valid: {', '.join(sorted(_KEYS))})")
    if ("urdf" in d) == ("dh" in d):
        raise ArmDescriptionError(f"{p}: give the model as 'urdf' or as 'dh' (a dVRK "
                                  "kinematic json), exactly one of them")
    if "tool" in d and "dh" not in d:
        raise ArmDescriptionError(f"{p}: 'tool' (a dVRK tool json) goes with 'dh'")
    fmt = "urdf" if "urdf" in d else "dh"
    urdf = Path(_str(d, fmt, p))
    if not urdf.is_absolute():
        urdf = p.resolve().parent / urdf
    tool = _str(d, "tool", p, required=False)
    tool_path = None if tool is None else (Path(tool) if Path(tool).is_absolute()
                                           else p.resolve().parent / tool)
    coupling = _coupling_table(d.get("coupling", {}), p)
    home = d.get("home")
    if home is not None:
        if not isinstance(home, list) or not all(isinstance(x, (int, float))
                                                 and not isinstance(x, bool) for x in home):
            raise ArmDescriptionError(f"{p}: 'home' must be a list of numbers (not bools)")
        if not all(math.isfinite(x) for x in home):
            raise ArmDescriptionError(f"{p}: 'home' holds NaN or inf")
        home = tuple(float(x) for x in home)
    desc = ArmDescription(
        eef_frame=_str(d, "eef_frame", p),
        roll_joint=_str(d, "roll_joint", p),
        rcm_frame=_str(d, "rcm_frame", p, required=False) or "auto",
        cartesian_joints=_names(d, "cartesian_joints", p) or (),
        tip_frame=_str(d, "tip_frame", p, required=False),
        pitch_joint=_str(d, "pitch_joint", p, required=False),
        insertion_joint=_str(d, "insertion_joint", p, required=False),
        instrument_roll_joint=_str(d, "instrument_roll_joint", p, required=False),
        wrist_joints=_names(d, "wrist_joints", p),
        home=home,
        coupling=coupling,
        gripper_joints=_names(d, "gripper_joints", p) or (),
        held_joints=_names(d, "held_joints", p) or (),
        rcm_tolerance=_tolerance(d, p),
        model_format=fmt,
        tool=tool_path,
        limits=limit_table(d.get("limits", {}), str(p)),
        dynamics=parse_dynamics(d.get("dynamics", {}), str(p)),
        package_dirs=_package_dirs(d, p),
        collision=collision_table(d.get("collision", {}), p),
    )
    return desc, urdf


def _package_dirs(d: dict, p: Path) -> tuple[Path, ...]:
    """``package_dirs``: a list of folder paths (strings), relative to the TOML's folder."""
    v = d.get("package_dirs", [])
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, list) or not all(isinstance(x, str) and x for x in v):
        raise ArmDescriptionError(f"{p}: 'package_dirs' must be a list of folder paths "
                                  f"(strings), got {v!r}")
    base = p.resolve().parent
    return tuple(Path(x).expanduser() if Path(x).expanduser().is_absolute()
                 else base / x for x in v)


#: The keys of a ``[collision]`` entry: a link's capsule, and the default instrument capsules.
COLLISION_KEYS = {"capsule": ("a", "b", "radius"), "shaft": ("radius", "length"),
                  "tip": ("radius",)}
#: ``[collision]`` keys that are options, not capsules: fit every link (``auto``), inflate the
#: fitted radii (``margin``, m).
COLLISION_OPTIONS = ("auto", "margin")


def collision_table(raw: object, p: Path) -> dict[str, dict[str, object] | bool | str | float]:
    """The ``[collision]`` table, checked for its form (numbers, keys); the frame names are
    resolved by :func:`rcmarm.geometry.arm_capsules`::

        [collision]
        Link9 = { a = [0, 0, 0], b = [0, 0, 0.2], radius = 0.03 }  # in Link9's coordinates [m]
        Link7 = "mesh"                                             # fitted to Link7's geometry
        Link8 = false                                              # no capsule (not even auto)
        auto = true               # fit every link with geometry and no entry here
        margin = 0.002            # [m] added to the fitted radii
        shaft = { radius = 0.004, length = 0.3 }                   # the default instrument shaft
        tip = false                                                # no tip capsule
    """
    if not isinstance(raw, dict):
        raise ArmDescriptionError(f"{p}: [collision] must be a table")
    out: dict[str, dict[str, object] | bool | str | float] = {}
    for name, spec in raw.items():
        if name == "auto":
            if not isinstance(spec, bool):
                raise ArmDescriptionError(f"{p}: [collision] auto must be true or false, "
                                          f"got {spec!r}")
            out[name] = spec
            continue
        if name == "margin":
            x = _number(spec, "[collision] margin", p)
            if x < 0:
                raise ArmDescriptionError(f"{p}: [collision] margin must be >= 0 [m], got {x}")
            out[name] = x
            continue
        kind = name if name in ("shaft", "tip") else "capsule"
        if spec is False:
            out[name] = False
            continue
        if kind == "capsule" and spec == "mesh":
            out[name] = "mesh"
            continue
        keys = COLLISION_KEYS[kind]
        form = ", ".join(f"{k} = ..." for k in keys)
        if not isinstance(spec, dict):
            raise ArmDescriptionError(
                f"{p}: [collision] {name} must be {{ {form} }}"
                + (', "mesh" (fitted to the link\'s geometry)' if kind == "capsule" else "")
                + f" or false; got {spec!r}")
        extra = sorted(set(spec) - set(keys))
        missing = sorted(set(keys) - set(spec)) if kind == "capsule" else []
        if extra or missing:
            raise ArmDescriptionError(f"{p}: [collision] {name}: unknown keys {extra} / missing "
                                      f"keys {missing} (the form is {{ {form} }})")
        entry: dict[str, object] = {}
        for k, v in spec.items():
            if k in ("a", "b"):
                if not isinstance(v, list) or len(v) != 3:
                    raise ArmDescriptionError(f"{p}: [collision] {name}.{k} must be 3 numbers")
                entry[k] = tuple(_number(x, f"[collision] {name}.{k}", p) for x in v)
            else:
                x = _number(v, f"[collision] {name}.{k}", p)
                if x < 0 or (k == "length" and x == 0):
                    raise ArmDescriptionError(f"{p}: [collision] {name}.{k} must be "
                                              f"{'> 0' if k == 'length' else '>= 0'}, got {x}")
                entry[k] = x
        out[name] = entry
    return out


def _spread(lo: float, hi: float, k: int = 5) -> NDArray[np.float64]:
    """k joint values spread over [lo, hi] (within ±π/2 of 0 for a wide or unbounded range)."""
    lo, hi = max(lo, -math.pi / 2), min(hi, math.pi / 2)
    return lo + (hi - lo) * np.linspace(0.1, 0.9, k)


def line_distances(p: NDArray[np.float64], a: NDArray[np.float64], u: NDArray[np.float64]
                   ) -> NDArray[np.float64]:
    """Distances [m] of points ``p`` ((3,) or (N, 3)) from the lines through ``a`` (N, 3)
    along the unit vectors ``u`` (N, 3)."""
    d = p - a
    return np.linalg.norm(d - np.sum(d * u, axis=-1)[..., None] * u, axis=-1)


def best_pivot(a: NDArray[np.float64], u: NDArray[np.float64]
               ) -> tuple[NDArray[np.float64], float]:
    """The point closest, in least squares, to the lines through ``a`` (N, 3) along the unit
    vectors ``u`` (N, 3), and the largest distance of a line from it [m]. Raises
    ArmDescriptionError when the lines are all parallel (no pivot)."""
    P = np.eye(3)[None] - u[:, :, None] * u[:, None, :]  # (N, 3, 3) projectors off each line
    M, b = P.sum(axis=0), np.einsum("nij,nj->i", P, a)
    if np.linalg.cond(M) > 1e10:
        raise ArmDescriptionError("the instrument lines are parallel over the sampled roll and "
                                  "pitch: they have no common pivot (not an RCM arm?)")
    p = np.linalg.solve(M, b)
    return p, float(line_distances(p, a, u).max())


@dataclass(frozen=True)
class RcmArm:
    """An RCM arm's parts resolved to indices (built by :func:`resolve_arm`).

    Frame indices refer to ``robot.frame_names``; joint indices to ``robot.actuated_joint_names``
    (the q vector). ``car_frame`` is the roll joint's frame, whose origin is ``p_car``.
    """

    description: ArmDescription
    eef_frame: int
    rcm_frame: int
    tip_frame: int | None
    car_frame: int
    cartesian: tuple[int, ...]
    roll: int
    pitch: int
    insertion: int
    instrument_roll: int
    wrist: tuple[int, ...]
    home: NDArray[np.float64]
    #: frame moved by the insertion joint, and the frame (first wrist joint, else the end
    #: effector) whose depth past the RCM point the minimum insertion depth bounds.
    insertion_frame: int = -1
    depth_frame: int = -1
    #: unit axes, in their own frames, of the insertion joint and of the roll joint (car_frame).
    insertion_axis: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    roll_axis: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    #: joints with the gripper role (a jaw) and the held role (locked): never driven.
    gripper: tuple[int, ...] = ()
    held: tuple[int, ...] = ()
    #: the instrument line: the instrument-roll joint's frame and its unit axis in that frame.
    instrument_frame: int = -1
    instrument_axis: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))

    def instrument_lines(self, X: NDArray[np.float64]
                         ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The instrument line (a point (…, 3) and a unit direction (…, 3), base frame) at
        the poses ``X`` (…, n_frames, 4, 4)."""
        Xi = X[..., self.instrument_frame, :, :]
        return Xi[..., :3, 3], Xi[..., :3, :3] @ self.instrument_axis

    @property
    def driven(self) -> tuple[int, ...]:
        """The joints a controller may drive: the Cartesian and the RCM arm's joints. Every
        other actuated joint (gripper, held, no role) keeps a rate of exactly zero."""
        return (*self.cartesian, *self.spherical)

    def role(self, joint: int) -> str:
        """The role of actuated joint ``joint``: ``cartesian``, ``roll``, ``pitch``,
        ``insertion``, ``instrument_roll``, ``wrist``, ``gripper``, ``held`` or ``none``."""
        if joint in self.cartesian:
            return "cartesian"
        for name in ("roll", "pitch", "insertion", "instrument_roll"):
            if getattr(self, name) == joint:
                return name
        for name in ("wrist", "gripper", "held"):
            if joint in getattr(self, name):
                return name
        return "none"

    @property
    def spherical(self) -> tuple[int, ...]:
        """The joints of J_rcm (document: q6…q11): roll, pitch, insertion, roll, wrist."""
        return (self.roll, self.pitch, self.insertion, self.instrument_roll, *self.wrist)

    def indices(self, which: str) -> tuple[int, ...]:
        """Actuated joint indices of the columns of ``arm_jacobian(q, which)``."""
        if which == "car5":
            return self.cartesian
        if which == "car6":
            return (*self.cartesian, self.roll)
        if which == "rcm":
            return self.spherical
        if which == "all":
            return (*self.cartesian, *self.spherical)
        raise UnknownChoiceError("arm Jacobian", which, ARM_JACOBIANS)


@dataclass(frozen=True)
class RcmCheck:
    """Result of :meth:`Robot.check_rcm`: how well the instrument line keeps to the RCM point.

    The instrument line is the instrument-roll axis (the shaft, the scope): the line an
    incision sees.

    Attributes:
        max_axis_distance: [m] largest distance of the instrument line from the RCM point.
        max_rcm_motion: [m] largest motion of the RCM point (the ``rcm_frame`` origin).
        n_samples: configurations sampled.
        pivot: (3,) [m] base frame: the best common pivot of the sampled lines (least squares).
        pivot_distance: [m] largest distance of the lines from that pivot (0 on a true RCM arm).
        pivot_offset: [m] distance of the RCM point (at home) from the pivot.
        tolerance: [m] the arm description's ``rcm_tolerance``, which decides :attr:`ok`.
    """

    max_axis_distance: float
    max_rcm_motion: float
    n_samples: int
    pivot: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pivot_distance: float = 0.0
    pivot_offset: float = 0.0
    tolerance: float = DEFAULT_RCM_TOLERANCE

    @property
    def ok(self) -> bool:
        return (self.max_axis_distance <= self.tolerance
                and self.max_rcm_motion <= self.tolerance)


#: ``fk(tree, q_urdf) -> X`` (n_frames, 4, 4): the poses of every frame in the base frame;
#: :func:`resolve_arm` needs one, at home, for ``rcm_frame = "auto"``
#: (:func:`rcmarm.kinematics.fk.fk_all` is one).
FkFunction = Callable[[KinematicTree, NDArray[np.float64]], NDArray[np.float64]]


def resolve_arm(desc: ArmDescription, urdf: UrdfModel, tree: KinematicTree, coupling: Coupling,
                joint_types: Sequence[str], lower: NDArray[np.float64],
                upper: NDArray[np.float64], fk: FkFunction, *, stacklevel: int = 2
                ) -> tuple[RcmArm, KinematicTree]:
    """Resolve an arm description's names to indices on ``tree`` (compiled from ``urdf``).

    Infers the parts the description leaves out along the chain from the base to the end
    effector, after the roll joint: the pitch joint (the next actuated joint), the insertion
    joint (the next prismatic one), the instrument roll (the next non-prismatic one) and the
    wrist (the rest). ``joint_types``, ``lower``, ``upper`` are per actuated joint.
    With ``rcm_frame = "auto"`` the RCM frame (``rcm``, or ``rcm_auto`` when ``rcm`` is taken)
    is added, attached to the roll link at the closest point of the roll and insertion axes
    at q = 0 clipped to the limits (one ``fk``); a gap above 1 µm warns (attributed
    ``stacklevel`` frames up).

    Returns:
        the arm, and the tree it refers to (``tree`` itself, or a new one with the RCM frame).

    Raises:
        ArmDescriptionError: unknown or coupled joints, parts out of chain order, a
            non-prismatic insertion joint, parallel roll and insertion axes, a bad ``home``.
    """
    names = coupling.actuated_joint_names
    act = {nm: i for i, nm in enumerate(names)}
    mimics = coupling.mimics()
    n = len(names)

    def joint(name: str | None, what: str) -> int:
        if name not in act:
            if name in mimics:
                m = mimics[name]
                if isinstance(m, LinearCoupling):
                    raise ArmDescriptionError(f"{what} {name!r} is a coupled joint ({name} = "
                                              f"{m}); name one of its sources "
                                              f"{', '.join(map(repr, m.joints))}")
                raise ArmDescriptionError(f"{what} {name!r} is a coupled joint; name its "
                                          f"source {m.joint!r}")
            raise ArmDescriptionError(f"{what} {name!r} is not an actuated joint "
                                      f"(actuated: {', '.join(act)})")
        return act[name]

    for key in ("eef_frame", "tip_frame"):
        fname = getattr(desc, key)
        if fname is not None and fname not in tree.frame_index:
            raise ArmDescriptionError(f"{key} {fname!r} is not a frame of the robot "
                                      f"(frames: {', '.join(tree.frame_names)})")
    eef = tree.frame_index[desc.eef_frame]
    cart = tuple(joint(nm, "cartesian joint") for nm in desc.cartesian_joints)
    roll = joint(desc.roll_joint, "roll_joint")
    # Actuated joints met along the chain to the end effector, in order (a URDF joint driven
    # by several brings each of its sources, in the order of q).
    chain_act: list[int] = []
    for f in tree.chain(eef):
        k = tree.qidx[f]
        if k >= 0:
            for a in coupling.sources(int(k)):
                if a not in chain_act:
                    chain_act.append(a)
    for a in (*cart, roll):
        if a not in chain_act:
            raise ArmDescriptionError(f"joint {names[a]!r} is not on the chain from the base "
                                      f"to {desc.eef_frame!r}")
    after = chain_act[chain_act.index(roll) + 1:]

    def pick(name: str | None, what: str, pred) -> int:
        if name is not None:
            return joint(name, what)
        for a in after:
            if pred(a):
                return a
        raise ArmDescriptionError(f"cannot infer the {what} after the roll joint; name it")

    pitch = pick(desc.pitch_joint, "pitch_joint", lambda a: True)
    if pitch not in after:
        raise ArmDescriptionError("pitch_joint must come after roll_joint on the chain")
    ins = pick(desc.insertion_joint, "insertion_joint",
               lambda a: joint_types[a] == "prismatic" and after.index(a) > after.index(pitch))
    if ins not in after:
        raise ArmDescriptionError("insertion_joint must come after pitch_joint on the chain")
    iroll = pick(desc.instrument_roll_joint, "instrument_roll_joint",
                 lambda a: joint_types[a] != "prismatic" and after.index(a) > after.index(ins))
    gripper = tuple(joint(nm, "gripper joint") for nm in desc.gripper_joints)
    held = tuple(joint(nm, "held joint") for nm in desc.held_joints)
    if desc.wrist_joints is not None:
        wrist = tuple(joint(nm, "wrist joint") for nm in desc.wrist_joints)
    else:  # the rest of the chain, but a gripper or a held joint is no wrist joint
        wrist = tuple(a for a in after[after.index(iroll) + 1:] if a not in (*gripper, *held))
    if joint_types[ins] != "prismatic":
        raise ArmDescriptionError(f"insertion_joint {names[ins]!r} must be prismatic")
    used = [*cart, roll, pitch, ins, iroll, *wrist, *gripper, *held]
    if len(set(used)) != len(used):
        twice = sorted({names[a] for a in used if used.count(a) > 1})
        raise ArmDescriptionError(f"joint(s) {', '.join(twice)} named twice among the arm's "
                                  "parts (each joint has one role)")
    car_name = tree.frame_names[tree.joint_frame(desc.roll_joint)]

    home0 = np.clip(np.zeros(n), lower, upper)
    car_f, iroll_f = tree.frame_index[car_name], tree.joint_frame(names[iroll])
    inst_axis = tree.axis[iroll_f].copy()
    inst_axis.setflags(write=False)
    tol = desc.rcm_tolerance
    if desc.rcm_frame == "auto":
        # The RCM is the common pivot of the instrument line (the instrument-roll axis: the
        # shaft or scope, the line an incision sees) as roll and pitch turn; it is attached to
        # the roll link, on the roll axis, where roll leaves it fixed.
        rcm_name = "rcm" if "rcm" not in tree.frame_index else "rcm_auto"
        pts, dirs = [], []
        for qr in _spread(lower[roll], upper[roll]):
            for qp in _spread(lower[pitch], upper[pitch]):
                qs = home0.copy()
                qs[roll], qs[pitch] = qr, qp
                X = fk(tree, coupling.to_urdf(qs))
                pts.append(X[iroll_f, :3, 3])
                dirs.append(X[iroll_f, :3, :3] @ inst_axis)
        p, miss = best_pivot(np.array(pts), np.array(dirs))
        if miss > tol:
            warnings.warn(f"rcm_frame = 'auto': the instrument line (the axis of "
                          f"{names[iroll]!r}) misses a common pivot by up to {miss * 1e3:.3g} mm "
                          f"as roll and pitch turn (rcm_tolerance {tol * 1e3:g} mm): not a "
                          "true RCM arm? The RCM is placed at the best pivot",
                          RcmarmWarning, stacklevel=stacklevel + 1)
        X = fk(tree, coupling.to_urdf(home0))
        X_car_rcm = np.eye(4)
        X_car_rcm[:3, 3] = X[car_f, :3, :3].T @ (p - X[car_f, :3, 3])
        tree = KinematicTree.from_urdf(urdf, extra_frames=((rcm_name, car_name, X_car_rcm),))
        eef = tree.frame_index[desc.eef_frame]
    else:
        rcm_name = desc.rcm_frame
        if rcm_name not in tree.frame_index:
            raise ArmDescriptionError(f"rcm_frame {rcm_name!r} is not a frame of the robot "
                                      f"(frames: {', '.join(tree.frame_names)}); or use "
                                      "rcm_frame = \"auto\"")
        X = fk(tree, coupling.to_urdf(home0))
        off = float(line_distances(X[tree.frame_index[rcm_name], :3, 3],
                                   X[iroll_f, :3, 3], X[iroll_f, :3, :3] @ inst_axis))
        if off > tol:
            warnings.warn(f"rcm_frame {rcm_name!r} lies {off * 1e3:.3g} mm from the instrument "
                          f"line (the axis of {names[iroll]!r}) at home (rcm_tolerance "
                          f"{tol * 1e3:g} mm): it is not the incision point that the RCM task "
                          "holds and the target checks use; name the frame at the remote "
                          "center, or rcm_frame = \"auto\"", RcmarmWarning,
                          stacklevel=stacklevel + 1)
    if desc.home is not None:
        home = np.array(desc.home, dtype=float)
        if home.shape != (n,):
            raise ArmDescriptionError(f"'home' has {home.size} values, the robot has "
                                      f"{n} actuated joints")
        if np.any(home < lower) or np.any(home > upper):
            raise ArmDescriptionError("'home' is outside the joint limits")
    else:
        home = np.clip(np.zeros(n), lower, upper)
    home.setflags(write=False)
    car_frame = tree.frame_index[car_name]
    ins_f = tree.joint_frame(names[ins])
    depth_f = tree.joint_frame(names[wrist[0]]) if wrist else eef
    ax_ins, ax_roll = tree.axis[ins_f].copy(), tree.axis[car_frame].copy()
    ax_ins.setflags(write=False)
    ax_roll.setflags(write=False)
    arm = RcmArm(desc, eef, tree.frame_index[rcm_name],
                 tree.frame_index[desc.tip_frame] if desc.tip_frame else None,
                 car_frame, cart, roll, pitch, ins, iroll, wrist, home,
                 ins_f, depth_f, ax_ins, ax_roll, gripper, held, tree.joint_frame(names[iroll]),
                 inst_axis)
    return arm, tree
