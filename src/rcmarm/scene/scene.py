"""``rcmarm.Scene``: N arms in one world frame, each with its base pose, model, controller
and fixtures, and the arm–arm avoidance between them (docs/safety.md, "Scenes").

A scene file (TOML)::

    [avoidance]                  # optional: the arm-arm task of every arm
    d_safe = 0.01                # [m] between the capsules of two arms (>= 0)
    gain = 10.0                  # k of the velocity damper [1/s] (> 0)
    influence = 0.05             # [m] (> 0)
    level = 1                    # index in each arm's stack, >= 1 (default: just below the RCM)
    share = 0.5                  # the own part of a pair's damper budget, in (0, 1]
    enabled = true

    [[arm]]
    name = "left"
    model = "arm_v1"             # a bundled name, or a file relative to the scene file
    base = { xyz = [0, -0.1, 0], rpy = [0, 0, 0] }   # world_T_base (or a 4x4 list)
    stack = "rcm,pose,limit_avoidance,joint_limits"  # optional (the default stack)
    q0 = [...]                   # optional (home), within the joint limits
    target = { xyz = [...], rpy = [...] }            # optional end-effector target, world frame

    [[fixture]]                  # world frame; every arm gets it just below its RCM task
    type = "forbidden_sphere"
    center = [0.7, 0.0, -0.95]
    radius = 0.01
    arms = ["left"]              # optional: the arms it applies to (default: all)

    [[tissue]]                   # a soft body the instruments can touch (the MuJoCo plant)
    name = "liver"
    shape = "box"                # box (size = edge lengths [m]), sphere (radius), mesh (mesh =
    size = [0.1, 0.1, 0.04]      #   an STL/OBJ file relative to the scene file, scale)
    pose = { xyz = [0.7, 0.0, -1.05], rpy = [0, 0, 0] }   # world_T_tissue
    stiffness = 200.0            # [N/m] normal force per metre of penetration
    damping = 2.0                # [N s/m] per m/s of penetration rate

Fixtures and targets are given in the world frame; each arm's tasks get them in its base
frame (the controllers work there). Tissues act on the MuJoCo plant only
(``simulate_scene(..., plant="mujoco")``, docs/physics.md): the kinematic plant has no
contact.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..arm_io import read_toml_table
from ..control.stack import below_rcm, build_stack, make_task
from ..control.task_priority import TaskPriority
from ..control.tasks import ArmAvoidance, Task
from ..exceptions import ConfigurationError, RcmarmError, SceneError
from ..export.mjcf_scene import Tissue
from ..geometry.capsules import Capsule, arm_capsules
from ..kinematics.se3 import inverse, transform_from_xyz_rpy
from ..kinematics.so3 import is_rotation
from ..robot import Robot, load_robot

__all__ = ["Scene", "SceneArm", "SceneFixture", "ArmView", "load_scene", "pose_from_spec"]

F = NDArray[np.float64]

#: fixture parameters that are points (3,) / directions (3,) / point sets (k, 3) / poses or
#: points (the workspace tasks' ``center``): how they move from the world to an arm's base.
_POINTS = {"point", "origin", "apex", "a", "b"}
_DIRECTIONS = {"normal", "direction", "axis"}
_SCENE_KEYS = {"arm", "fixture", "avoidance", "tissue"}
_ARM_KEYS = {"name", "model", "base", "stack", "q0", "target"}
_AVOID_KEYS = {"d_safe", "gain", "influence", "level", "share", "enabled"}


def pose_from_spec(spec: object, what: str) -> F:
    """A 4×4 pose from ``{xyz = [...], rpy = [...]}`` (m, rad: fixed-axis roll, pitch, yaw as
    in URDF) or a 4×4 nested list; SceneError otherwise."""
    if isinstance(spec, Mapping):
        bad = sorted(set(spec) - {"xyz", "rpy"})
        if bad:
            raise SceneError(f"{what}: unknown keys {bad} (give xyz and rpy)")
        try:
            xyz = np.array(spec.get("xyz", [0.0, 0.0, 0.0]), dtype=float)
            rpy = np.array(spec.get("rpy", [0.0, 0.0, 0.0]), dtype=float)
        except (TypeError, ValueError):
            raise SceneError(f"{what}: xyz and rpy must be numbers") from None
        if xyz.shape != (3,) or rpy.shape != (3,) or not (np.all(np.isfinite(xyz))
                                                          and np.all(np.isfinite(rpy))):
            raise SceneError(f"{what}: xyz and rpy must be 3 finite numbers each")
        return transform_from_xyz_rpy(xyz, rpy)
    try:
        X = np.array(spec, dtype=float)
    except (TypeError, ValueError):
        raise SceneError(f"{what}: a pose is {{xyz = [...], rpy = [...]}} or a 4x4 list") from None
    if X.shape != (4, 4) or not np.all(np.isfinite(X)):
        raise SceneError(f"{what}: a pose is {{xyz = [...], rpy = [...]}} or a 4x4 list")
    if not is_rotation(X[:3, :3]) or np.any(X[3] != [0, 0, 0, 1]):
        raise SceneError(f"{what}: not a rigid transform")
    return X


class ArmView:
    """The other arms' capsules, in one arm's base frame, at the scene's current q (an
    :class:`~rcmarm.control.tasks.arm_avoidance.Obstacles`): the scene refreshes it before each
    arm steps."""

    def __init__(self) -> None:
        z = np.zeros((0, 3))
        self._seg: tuple[F, F, F] = (z, z.copy(), np.zeros(0))

    def set(self, A: F, B: F, R: F) -> None:
        """Set the capsules: segment ends ``A``, ``B`` (K, 3) [m] and radii ``R`` (K,) [m], in
        this arm's base frame."""
        self._seg = (A, B, R)

    def segments(self) -> tuple[F, F, F]:
        """The capsules (A (K, 3), B (K, 3), R (K,)) [m], this arm's base frame."""
        return self._seg


@dataclass
class SceneArm:
    """One arm of a scene: its robot, ``base`` = world_T_base (4, 4), controller, start q,
    target (world frame, or None), its capsules and the view of the other arms its
    avoidance task reads."""

    name: str
    robot: Robot
    base: F
    controller: TaskPriority
    q0: F
    target: F | None = None
    capsules: tuple[Capsule, ...] = ()
    view: ArmView = field(default_factory=ArmView)

    def world_segments(self, q: ArrayLike) -> tuple[F, F, F]:
        """This arm's capsules at q in the world frame: ``(A (k, 3), B (k, 3), radii (k,))``."""
        X = self.robot.fk(q)
        R, p = self.base[:3, :3], self.base[:3, 3]
        A = np.array([R @ c.segment(X)[0] + p for c in self.capsules])
        B = np.array([R @ c.segment(X)[1] + p for c in self.capsules])
        return A, B, np.array([c.radius for c in self.capsules])

    def to_base(self, X_world: F) -> F:
        """A world pose in this arm's base frame."""
        return inverse(self.base) @ X_world


@dataclass(frozen=True)
class SceneFixture:
    """One ``[[fixture]]`` of a scene: its world-frame table (``spec``, as in the TOML) and,
    per arm that has it, the name of its task in that arm's controller (``tasks``: arm name ->
    task name; the task's geometry is the table's, moved to that arm's base frame)."""

    spec: Mapping[str, Any]
    tasks: Mapping[str, str]

    @property
    def name(self) -> str:
        """The task's name in the first arm that has it."""
        return next(iter(self.tasks.values()))

    def translated(self, delta: ArrayLike) -> SceneFixture:
        """This fixture moved by ``delta`` (3,) [m, world frame]: its points, vertices and
        centre (a pose's translation) move, its directions stay."""
        d = np.asarray(delta, dtype=float)
        spec: dict[str, Any] = dict(self.spec)
        for k, v in self.spec.items():
            if k in _POINTS or k == "vertices":
                spec[k] = (np.asarray(v, dtype=float) + d).tolist()
            elif k == "center":
                a = np.array(v, dtype=float)
                if a.shape == (4, 4):
                    a[:3, 3] += d
                else:
                    a = a + d
                spec[k] = a.tolist()
        return SceneFixture(spec, self.tasks)


def _fixture_in_base(spec: Mapping[str, Any], base: F, what: str) -> Task:
    """A fixture task from its world-frame table, moved to an arm's base frame."""
    if "type" not in spec:
        raise SceneError(f"{what}: a fixture needs a 'type'")
    Tinv = inverse(base)
    R, p = Tinv[:3, :3], Tinv[:3, 3]
    params: dict[str, Any] = {}
    try:
        for k, v in spec.items():
            if k in ("type", "arms"):
                continue
            if k in _POINTS:
                v = (R @ np.asarray(v, dtype=float) + p).tolist()
            elif k in _DIRECTIONS:
                v = (R @ np.asarray(v, dtype=float)).tolist()
            elif k == "vertices":
                v = (np.asarray(v, dtype=float) @ R.T + p).tolist()
            elif k == "center":
                a = np.asarray(v, dtype=float)
                v = (Tinv @ a).tolist() if a.shape == (4, 4) else (R @ a + p).tolist()
            params[k] = v
        return make_task(str(spec["type"]), **params)
    except (TypeError, ValueError) as e:
        raise SceneError(f"{what}: {e}") from None


@dataclass
class Scene:
    """N arms in one world frame (see the module's doc for the TOML form).

    Attributes:
        arms: the :class:`SceneArm` s, in order.
        avoidance: the arm–arm task's parameters (d_safe, gain, influence, level, share), or
            None when the scene has fewer than two arms or it is disabled.
        fixtures: the :class:`SceneFixture` s (world-frame tables, and each one's task name
            in every arm that has it), in the file's order.
        tissues: the soft bodies (:class:`rcmarm.export.mjcf_scene.Tissue`, world frame) the
            MuJoCo plant puts in the scene.
    """

    arms: list[SceneArm]
    avoidance: dict[str, Any] | None = None
    fixtures: list[SceneFixture] = field(default_factory=list)
    tissues: list[Tissue] = field(default_factory=list)

    def arm(self, name: str) -> SceneArm:
        """The arm named ``name``; SceneError naming the scene's arms if none is."""
        for a in self.arms:
            if a.name == name:
                return a
        raise SceneError(f"the scene has no arm {name!r} (arms: "
                         f"{', '.join(a.name for a in self.arms)})")

    def refresh(self, Q: Sequence[ArrayLike]) -> None:
        """Give every arm's view the other arms' capsules at configurations ``Q`` (one per
        arm), in its base frame."""
        world = [a.world_segments(q) for a, q in zip(self.arms, Q, strict=True)]
        for i, a in enumerate(self.arms):
            others = [w for j, w in enumerate(world) if j != i and len(w[2])]
            if not others:
                a.view.set(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
                continue
            Tinv = inverse(a.base)
            R, p = Tinv[:3, :3], Tinv[:3, 3]
            A = np.vstack([o[0] for o in others]) @ R.T + p
            B = np.vstack([o[1] for o in others]) @ R.T + p
            a.view.set(A, B, np.concatenate([o[2] for o in others]))

    @classmethod
    def from_arms(cls, arms: Sequence[tuple[str, Robot, ArrayLike]], *,
                  fixtures: Sequence[Mapping[str, Any]] = (), d_safe: float = 0.01,
                  gain: float = 10.0, influence: float = 0.05, level: int | None = None,
                  share: float | None = None, stack: str | None = None,
                  avoidance: bool = True, backend: str = "auto",
                  tissues: Sequence[Tissue] = ()) -> Scene:
        """A scene from ``(name, robot, world_T_base)`` triples, each arm with the default
        stack (or ``stack``), the ``fixtures`` (world-frame tables as in the TOML) and the
        arm–arm avoidance (``share`` default ½: a pair is two arms) just below its RCM task (or
        at ``level``), and the ``tissues`` (for the MuJoCo plant)."""
        raw = [{"name": n, "robot": r, "base": pose_from_spec(np.asarray(b, dtype=float).tolist(),
                                                              f"arm {n!r}: base")}
               for n, r, b in arms]
        avoid = {"d_safe": d_safe, "gain": gain, "influence": influence, "level": level,
                 "share": share, "enabled": avoidance}
        scene = cls._build(raw, list(fixtures), avoid, stack, backend)
        scene.tissues = list(tissues)
        return scene

    @classmethod
    def _build(cls, raw: list[dict[str, Any]], fixtures: list[Mapping[str, Any]],
               avoid: dict[str, Any], default_stack: str | None, backend: str) -> Scene:
        names = [r["name"] for r in raw]
        if not raw:
            raise SceneError("a scene needs at least one [[arm]]")
        if len(set(names)) != len(names):
            raise SceneError(f"arm names must be unique, got {names}")
        for fx in fixtures:
            for n in fx.get("arms", names):
                if n not in names:
                    raise SceneError(f"fixture {fx.get('type')!r}: no arm {n!r} (arms: "
                                     f"{', '.join(names)})")
        n_arms = len(raw)
        use_avoid = n_arms > 1 and avoid.get("enabled", True)
        if not isinstance(avoid.get("enabled", True), bool):
            raise SceneError(f"[avoidance] enabled must be true or false, got "
                             f"{avoid['enabled']!r}")
        share = avoid.get("share")
        share = 0.5 if share is None else share  # a pair: two arms, half the budget each
        if isinstance(share, bool) or not isinstance(share, (int, float)) \
                or not 0.0 < share <= 1.0:
            raise SceneError(f"[avoidance] share must be a number in (0, 1], got {share!r}")
        level = avoid.get("level")
        if level is not None and (isinstance(level, bool) or not isinstance(level, int)
                                  or level < 1):
            raise SceneError(f"[avoidance] level must be a whole number >= 1 (its index in "
                             f"each arm's stack; 0 would put it above the RCM task), got "
                             f"{level!r}")
        arms = []
        fx_names: list[dict[str, str]] = [{} for _ in fixtures]
        for r in raw:
            robot, base = r["robot"], r["base"]
            view = ArmView()
            stack_spec = r.get("stack", default_stack)
            try:
                tasks = list(build_stack(stack_spec).tasks)
                mine = [k for k, fx in enumerate(fixtures) if r["name"] in fx.get("arms", names)]
                fx_tasks = [_fixture_in_base(fixtures[k], base,
                                             f"fixture {k} ({fixtures[k].get('type')})")
                            for k in mine]
                fx_tasks = [t.replace(name=f"{t.name}_{k}") if any(
                    u.name == t.name for u in fx_tasks[:k]) else t
                    for k, t in enumerate(fx_tasks)]
                for k, t in zip(mine, fx_tasks, strict=True):
                    fx_names[k][r["name"]] = t.name
                safety = list(fx_tasks)
                if use_avoid:
                    safety.insert(0, ArmAvoidance(view, d_safe=avoid["d_safe"],
                                                  gain=avoid["gain"],
                                                  influence=avoid["influence"], share=share))
                if level is None:
                    tasks = list(below_rcm(tasks, safety))
                elif level > len(tasks):
                    raise SceneError(f"[avoidance] level {level} is beyond the stack's "
                                     f"{len(tasks)} tasks")
                else:
                    tasks = tasks[:level] + safety + tasks[level:]
                ctrl = TaskPriority(tasks, backend=backend)
            except RcmarmError as e:
                raise SceneError(f"arm {r['name']!r}: {e}") from None
            q0 = robot.home.copy() if r.get("q0") is None else robot.check_q(r["q0"])
            out = [robot.actuated_joint_names[j] for j in range(robot.n)
                   if not robot.lower[j] - 1e-9 <= q0[j] <= robot.upper[j] + 1e-9]
            if out:
                raise SceneError(f"arm {r['name']!r}: q0 is outside the joint limits at "
                                 f"{', '.join(out)}")
            target = r.get("target")
            arms.append(SceneArm(r["name"], robot, base, ctrl, np.array(q0, dtype=float),
                                 target, arm_capsules(robot), view))
        avoidance = ({k: v for k, v in avoid.items() if k != "enabled"} | {"share": share}
                     if use_avoid else None)
        return cls(arms, avoidance, [SceneFixture(dict(fx), n)
                                     for fx, n in zip(fixtures, fx_names, strict=True) if n])


def load_scene(path: str | os.PathLike, backend: str = "auto") -> Scene:
    """A :class:`Scene` from its TOML file (see the module's doc); SceneError naming the
    problem."""
    p = Path(path)
    d = read_toml_table(p, "scene", SceneError)
    bad = sorted(set(d) - _SCENE_KEYS)
    if bad:
        raise SceneError(f"{p}: unknown keys {bad} (valid: {', '.join(sorted(_SCENE_KEYS))})")
    arms_raw = d.get("arm", [])
    if not isinstance(arms_raw, list) or not arms_raw:
        raise SceneError(f"{p}: a scene needs at least one [[arm]] table")
    raw = []
    for k, a in enumerate(arms_raw):
        if not isinstance(a, dict):
            raise SceneError(f"{p}: [[arm]] {k} must be a table")
        bad = sorted(set(a) - _ARM_KEYS)
        if bad:
            raise SceneError(f"{p}: [[arm]] {k}: unknown keys {bad} (valid: "
                             f"{', '.join(sorted(_ARM_KEYS))})")
        name = a.get("name", f"arm{k}")
        if not isinstance(name, str) or not name:
            raise SceneError(f"{p}: [[arm]] {k}: name must be a non-empty string")
        model = a.get("model")
        if model is not None and not isinstance(model, str):
            raise SceneError(f"{p}: arm {name!r}: model must be a bundled name or a file")
        if model is not None and ("/" in model or model.endswith((".toml", ".urdf"))):
            mp = Path(model)
            model = str(mp if mp.is_absolute() else p.resolve().parent / mp)
        try:
            robot = load_robot(model)
        except RcmarmError as e:
            raise SceneError(f"{p}: arm {name!r}: {e}") from None
        if robot.arm is None:
            raise SceneError(f"{p}: arm {name!r}: the model needs an arm description (TOML)")
        entry: dict[str, Any] = {"name": name, "robot": robot,
                                 "base": pose_from_spec(a.get("base", {}), f"arm {name!r}: base")}
        if "stack" in a:
            entry["stack"] = a["stack"]
        if "q0" in a:
            try:
                entry["q0"] = robot.check_q(a["q0"])
            except RcmarmError as e:
                raise SceneError(f"{p}: arm {name!r}: q0: {e}") from None
        if "target" in a:
            entry["target"] = pose_from_spec(a["target"], f"arm {name!r}: target")
        raw.append(entry)
    fixtures = d.get("fixture", [])
    if not isinstance(fixtures, list) or not all(isinstance(f, dict) for f in fixtures):
        raise SceneError(f"{p}: [[fixture]] entries must be tables")
    avoid_raw = d.get("avoidance", {})
    if not isinstance(avoid_raw, dict):
        raise SceneError(f"{p}: [avoidance] must be a table")
    bad = sorted(set(avoid_raw) - _AVOID_KEYS)
    if bad:
        raise SceneError(f"{p}: [avoidance]: unknown keys {bad} (valid: "
                         f"{', '.join(sorted(_AVOID_KEYS))})")
    avoid: dict[str, Any] = {"d_safe": 0.01, "gain": 10.0, "influence": 0.05, "level": None,
                             "share": None, "enabled": True} | avoid_raw
    for key in ("d_safe", "gain", "influence"):
        v = avoid[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise SceneError(f"{p}: [avoidance] {key} must be a finite number, got {v!r}")
    tissues = _tissues(p, d.get("tissue", []))
    try:
        scene = Scene._build(raw, fixtures, avoid, None, backend)
    except SceneError as e:
        raise SceneError(f"{p}: {e}") from None
    scene.tissues = tissues
    return scene


def _tissues(p: Path, raw: object) -> list[Tissue]:
    """The ``[[tissue]]`` tables of scene file ``p``."""
    if not isinstance(raw, list) or not all(isinstance(t, dict) for t in raw):
        raise SceneError(f"{p}: [[tissue]] entries must be tables")
    out: list[Tissue] = []
    for k, t in enumerate(raw):
        name = t.get("name", f"tissue{k}")
        pose = pose_from_spec(t.get("pose", {}), f"{p}: tissue {name!r}: pose")
        try:
            out.append(Tissue.from_table(t, pose, p.resolve().parent, f"tissue{k}"))
        except ConfigurationError as e:
            raise SceneError(f"{p}: {e}") from None
    names = [t.name for t in out]
    if len(set(names)) != len(names):
        raise SceneError(f"{p}: tissue names must be unique, got {names}")
    return out
