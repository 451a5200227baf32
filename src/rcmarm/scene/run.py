"""Simulating a :class:`~rcmarm.scene.Scene`: all arms step together, each seeing the others'
capsules at the same instant; and the safety report of a run (distances recomputed from the
logged q)."""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..control.params import ResolvedRatesParams
from ..control.tasks import TaskContext
from ..control.tasks.task import EQUALITY, LEVEL_INEQUALITY
from ..exceptions import (
    ArmDescriptionError,
    ConfigurationError,
    RcmarmError,
    SceneError,
    StartInCollisionError,
)
from ..geometry.distance import closest_segment_segment
from ..sim.loop import ArmLoop, ReachRule, advance_all
from ..sim.plant import KinematicPlant, Plant
from ..sim.simulate import MAX_LOG_ROWS
from .scene import Scene

__all__ = ["SceneResult", "simulate_scene", "scene_plant", "CONTACT_KEYS", "contact_summary",
           "arm_distances", "fixture_distances", "scene_margins", "save_scene_run",
           "load_scene_run", "PlotMargins", "start_collisions"]

F = NDArray[np.float64]


@dataclass
class SceneResult:
    """A scene run, N samples (the start and one per step).

    Attributes:
        t: (N,) [s].
        q: per arm name, (N, n) configurations (the plant's measured q on the MuJoCo plant).
        status: per arm, ``converged`` (its target reached), ``max_time`` or ``plant_error``
            (the physics diverged; ``reason`` says how).
        active: per arm, per safety task (prioritized inequality) name, (N,) bool: its rows
            entered the solve at that step (the constraint was active; False at the start
            sample).
        steps: control steps run.
        plant: ``kinematic`` or ``mujoco``.
        contacts: the MuJoCo plant's contacts, K rows over the run (:data:`CONTACT_KEYS`):
            ``step`` (K,) the sample (≥ 1) whose state has it, ``kind`` (K,) ``arm-arm`` or
            ``arm-tissue``, ``body1``, ``body2`` (K,), ``pos``, ``normal`` (K, 3) [m] world
            frame, ``force`` (K,) [N] normal force, ``depth`` (K,) [m] penetration; empty on
            the kinematic plant.
        reason: why the run ended early (``plant_error``), else "".
    """

    t: F
    q: dict[str, F]
    status: dict[str, str]
    active: dict[str, dict[str, NDArray[np.bool_]]] = field(default_factory=dict)
    steps: int = 0
    plant: str = "kinematic"
    contacts: dict[str, NDArray[Any]] = field(default_factory=dict)
    reason: str = ""


#: The arrays of :attr:`SceneResult.contacts`.
CONTACT_KEYS = ("step", "kind", "body1", "body2", "pos", "normal", "force", "depth")


def _contact_arrays(rows: list[tuple[int, Any]]) -> dict[str, NDArray[Any]]:
    """:attr:`SceneResult.contacts` from ``(step, Contact)`` rows."""
    def strings(i: int) -> NDArray[Any]:
        return np.array([c[i] for _, c in rows], dtype=str) if rows else np.zeros(0, dtype="<U1")

    return {"step": np.array([k for k, _ in rows], dtype=np.int64),
            "kind": strings(0), "body1": strings(1), "body2": strings(2),
            "pos": np.array([c.pos for _, c in rows], dtype=float).reshape(-1, 3),
            "normal": np.array([c.normal for _, c in rows], dtype=float).reshape(-1, 3),
            "force": np.array([c.force for _, c in rows], dtype=float),
            "depth": np.array([c.depth for _, c in rows], dtype=float)}


def scene_plant(scene: Scene, plant: Any = None, options: Mapping[str, Any] | None = None
                ) -> Any:
    """The plant a scene runs on: None for the kinematic one (q follows q_des), a
    :class:`rcmarm.sim.mujoco_scene.MujocoScene` of the scene's arms (their capsules as
    collision geometry) and tissues for ``"mujoco"`` (built with ``options``: keys of
    :class:`~rcmarm.model.dynamics.DynamicsSpec`), or the MujocoScene given."""
    options = dict(options or {})
    if plant is None or plant == "kinematic":
        if options:
            raise SceneError(f"plant options {sorted(options)} need plant='mujoco'")
        return None
    if plant == "mujoco":
        from ..sim.mujoco_scene import MujocoScene

        try:
            return MujocoScene([(a.name, a.robot, a.base, a.capsules) for a in scene.arms],
                               scene.tissues, **options)
        except (ConfigurationError, ArmDescriptionError) as e:  # a bad option, an arm's table
            raise SceneError(f"the MuJoCo scene plant: {e}") from None
    if hasattr(plant, "arm") and hasattr(plant, "contacts") and not options:
        missing = [a.name for a in scene.arms if a.name not in getattr(plant, "views", {})]
        if missing:
            raise SceneError(f"the scene plant has no arms {missing}")
        return plant
    raise SceneError(f"a scene runs on plant 'kinematic' or 'mujoco' (or a MujocoScene), got "
                     f"{plant!r}")


def start_collisions(scene: Scene) -> list[str]:
    """What is in collision at the arms' start configurations, one line each: every two arms'
    capsules closer than the avoidance's d_safe (``arms a-b: a.shaft and b.tip 3.1 mm apart
    (d_safe 10 mm)``) and every arm's safety task with a row below 0 (its body inside the
    region, or out of its guidance or workspace set). Empty: the scene starts clear."""
    from ..control.tasks.fixture import DistanceTask

    out = []
    arms = scene.arms
    if scene.avoidance is not None:
        d_safe = float(scene.avoidance["d_safe"])
        for i in range(len(arms)):
            for j in range(i + 1, len(arms)):
                a, b = arms[i], arms[j]
                A1, B1, R1 = a.world_segments(a.q0)
                A2, B2, R2 = b.world_segments(b.q0)
                if not len(R1) or not len(R2):
                    continue
                p, m = len(R1), len(R2)
                c1, c2, _, _ = closest_segment_segment(
                    np.repeat(A1, m, axis=0), np.repeat(B1, m, axis=0), np.tile(A2, (p, 1)),
                    np.tile(B2, (p, 1)))
                dd = np.linalg.norm(c1 - c2, axis=1) - np.repeat(R1, m) - np.tile(R2, p)
                for k in np.flatnonzero(dd < d_safe):
                    ca, cb = a.capsules[k // m], b.capsules[k % m]
                    out.append(f"arms {a.name}-{b.name}: {a.name}.{ca.name} and {b.name}."
                               f"{cb.name} {'overlap' if dd[k] < 0 else 'are'} "
                               f"{1e3 * abs(dd[k]):.1f} mm{' deep' if dd[k] < 0 else ' apart'}"
                               f" (d_safe {1e3 * d_safe:g} mm)")
    for a in arms:
        ctrl = a.controller
        tasks = [t for t in ctrl.tasks if isinstance(t, DistanceTask)
                 and t.kind == LEVEL_INEQUALITY and t.type_name != "arm_avoidance"]
        if not tasks:
            continue
        ctx = TaskContext(a.robot, a.q0, a.robot.fk(a.q0), ctrl.params,
                          states={t.name: t.prepare(a.robot, a.q0) for t in tasks})
        for t in tasks:
            d = t.error(ctx) + t.d_safe
            if d.size and float(d.min()) < 0.0:
                out.append(f"arm {a.name}: {t.name} ({t.type_name}): its body is "
                           f"{1e3 * -float(d.min()):.1f} mm inside")
    return out


def simulate_scene(scene: Scene, targets: Mapping[str, ArrayLike] | None = None,
                   max_time: float = 5.0, dt: float | None = None, plant: Any = None,
                   plant_options: Mapping[str, Any] | None = None,
                   stall_window: float = 0.5,
                   plants: Mapping[str, Plant] | None = None, *,
                   allow_start_in_collision: bool = False) -> SceneResult:
    """Run all arms of ``scene`` toward their targets (world frame, 4×4 end-effector poses:
    ``targets[name]``, else the arm's ``target``, else its start pose) until every arm's
    reach is done or ``max_time`` [s] passed.

    Each arm runs on its arm loop (:class:`rcmarm.sim.loop.ArmLoop`) and its plant: the
    kinematic one (q follows q_des), ``plant="mujoco"`` (:func:`scene_plant`: all arms in one
    MuJoCo model, each arm a view of it; its contacts logged, :attr:`SceneResult.contacts`),
    or ``plants[name]`` (any :class:`~rcmarm.sim.plant.Plant` per arm). At each step every
    arm's view of the others is refreshed at the measured q's, every controller steps at its
    arm's measured q, every set-point (the command stream integrated within the limits, the
    rates as feed-forward) is written, then each plant advances dt (a plant shared by the
    arms once: :func:`~rcmarm.sim.loop.advance_all`).

    When a reach is done is the done rule of every arm loop (:class:`~rcmarm.sim.loop.
    ReachRule`, ``stall_window`` [s]): the run ends at the first step at which every arm's
    rule has a verdict (``converged`` within p_eps/θ_eps, or ``stalled`` / ``singular`` /
    ``no_progress``: an arm blocked by another may move again, so the run goes on while one
    arm is under way); that step's command is not applied (as in :func:`rcmarm.sim.simulate`:
    its sample repeats the state). Each arm's status is its verdict then; ``max_time`` if it
    has none when the time is up; ``plant_error`` for all when the physics diverged.

    A scene that starts in collision (:func:`start_collisions`) raises
    :class:`~rcmarm.exceptions.StartInCollisionError` naming what collides, unless
    ``allow_start_in_collision``. ``max_time`` is at most :data:`~rcmarm.sim.simulate.
    MAX_LOG_ROWS` control steps (as a single arm's logged rows).
    """
    arms = scene.arms
    targets = dict(targets or {})
    bad = sorted(set(targets) - {a.name for a in arms})
    if bad:
        raise SceneError(f"targets for unknown arms {bad}")
    plants = dict(plants or {})
    bad = sorted(set(plants) - {a.name for a in arms})
    if bad:
        raise SceneError(f"plants for unknown arms {bad}")
    if plants and plant is not None:
        raise SceneError("give the scene's plant (plant=) or one per arm (plants=), not both")
    X_ref = []
    for a in arms:
        T = targets.get(a.name, a.target)
        if T is None:
            X = a.robot.pose(a.q0, a.robot.arm.eef_frame)  # type: ignore[union-attr]
        else:
            X = a.to_base(np.asarray(T, dtype=float))
        X_ref.append(a.controller.check_target(a.robot, a.q0, X))
    step_dt = dt or arms[0].controller.params.dt
    try:
        max_time = float(max_time)
    except (TypeError, ValueError):
        raise SceneError(f"max_time must be a number of seconds, got {max_time!r}") from None
    if not (np.isfinite(max_time) and max_time > 0):
        raise SceneError(f"max_time must be a positive number of seconds, got {max_time}")
    if not max_time / step_dt < MAX_LOG_ROWS:
        raise SceneError(f"max_time {max_time:g} s is {max_time / step_dt:.3g} control steps of "
                         f"{step_dt:g} s, above the limit of {MAX_LOG_ROWS:.0e} per run (every "
                         "step's q is logged); shorten max_time")
    if not allow_start_in_collision:
        hits = start_collisions(scene)
        if hits:
            raise StartInCollisionError(
                "the scene starts in collision: " + "; ".join(hits[:4])
                + (f"; and {len(hits) - 4} more" if len(hits) > 4 else "")
                + " (move the arms or the fixtures apart, or allow_start_in_collision=True / "
                "--allow-start-in-collision)")
    if not (np.isfinite(stall_window) and stall_window > 0):
        raise SceneError(f"stall_window must be a positive number of seconds, got "
                         f"{stall_window}")
    n_steps = int(round(max_time / step_dt))
    sp = scene_plant(scene, plant, plant_options)
    if sp is not None:  # one physics model: every arm a view of it
        sp.start({a.name: a.q0 for a in arms})
        plants = {a.name: sp.arm(a.name) for a in arms}
    loops = [ArmLoop(a.robot, a.controller, plants.get(a.name) or KinematicPlant(),
                     state=False) for a in arms]
    for a, lp in zip(arms, loops, strict=True):
        lp.start(a.q0)  # the plant at q0 and read; the controller reset there
    # the done rule per arm (the time limit is the run's: the loop below)
    rules = [ReachRule(a.controller.params, a.controller.controls(a.robot), stall_window)
             for a in arms]
    verdicts: list[str | None] = [None] * len(arms)
    logs = [[lp.q.copy()] for lp in loops]
    ineq = [[t.name for t in a.controller.tasks if t.kind == LEVEL_INEQUALITY] for a in arms]
    act: list[dict[str, list[bool]]] = [{n: [False] for n in names} for names in ineq]
    status = {a.name: "max_time" for a in arms}
    contacts: list[tuple[int, Any]] = []
    reason = ""
    k = 0
    while k < n_steps:
        k += 1
        scene.refresh([lp.q for lp in loops])
        steps = [lp.control(X) for lp, X in zip(loops, X_ref, strict=True)]
        for i, st in enumerate(steps):
            rep = {r.name: r for r in st.tasks}
            for n in ineq[i]:
                act[i][n].append(rep[n].rank > 0)
        verdicts = [rule.check(k - 1, st) for rule, st in zip(rules, steps, strict=True)]
        done = all(v is not None for v in verdicts)
        if not done:  # the step that ends the run is not applied (as in simulate)
            try:
                for lp, st in zip(loops, steps, strict=True):
                    lp.write(lp.setpoint(st.q), st.qd)
                advance_all(loops)
            except ConfigurationError:
                raise  # a bad setting (a period that is no whole number of physics steps)
            except RcmarmError as e:  # the physics diverged
                status = {a.name: "plant_error" for a in arms}
                reason = str(e)
                k -= 1
                for ac in act:
                    for rows in ac.values():
                        rows.pop()
                break
        if sp is not None:  # the contacts of the state of sample k
            contacts += [(k, c) for c in sp.contacts()]
        for lg, lp in zip(logs, loops, strict=True):
            lg.append(lp.q.copy())
        if done:
            status = {a.name: str(v) for a, v in zip(arms, verdicts, strict=True)}
            break
    else:  # the time is up: each arm's verdict at the last step, or max_time
        status = {a.name: v or "max_time" for a, v in zip(arms, verdicts, strict=True)}
    if sp is not None and sp is not plant:  # built here: released here
        sp.close()
    t = np.arange(k + 1, dtype=float) * step_dt
    return SceneResult(t, {a.name: np.array(lg) for a, lg in zip(arms, logs, strict=True)},
                       status, {a.name: {n: np.array(v) for n, v in ac.items()}
                                for a, ac in zip(arms, act, strict=True)}, k,
                       "kinematic" if sp is None and not plants else
                       "mujoco" if sp is not None else
                       ",".join(sorted({lp.plant.name or "plant" for lp in loops})),
                       _contact_arrays(contacts) if sp is not None else {}, reason)


def contact_summary(result: SceneResult) -> dict[str, Any]:
    """The contacts of a MuJoCo scene run in numbers: ``count`` (contact rows), ``steps``
    (control steps that ended with a contact) and per pair (``A-B`` for two arms, ``A-tissue/
    liver`` for an arm and a tissue) its ``max_force`` [N], ``max_depth`` [m] and ``steps``."""
    c = result.contacts
    if not c or not len(c["step"]):
        return {"count": 0, "steps": 0, "pairs": {}}
    pairs: dict[str, dict[str, Any]] = {}
    for i in range(len(c["step"])):
        a1 = str(c["body1"][i]).split("/", 1)[0]
        b2 = str(c["body2"][i])
        other = b2 if b2.startswith("tissue/") else b2.split("/", 1)[0]
        key = "-".join(sorted((a1, other))) if not other.startswith("tissue/") else f"{a1}-{other}"
        e = pairs.setdefault(key, {"max_force": 0.0, "max_depth": 0.0, "steps": set()})
        e["max_force"] = max(e["max_force"], float(c["force"][i]))
        e["max_depth"] = max(e["max_depth"], float(c["depth"][i]))
        e["steps"].add(int(c["step"][i]))
    return {"count": int(len(c["step"])), "steps": int(len(set(c["step"].tolist()))),
            "pairs": {k: v | {"steps": len(v["steps"])} for k, v in sorted(pairs.items())}}


def arm_distances(scene: Scene, result: SceneResult) -> dict[tuple[str, str], F]:
    """The smallest capsule–capsule distance [m] between every two arms at every sample,
    recomputed from the logged q: ``{(arm a, arm b): (N,)}``."""
    out = {}
    arms = scene.arms
    for i in range(len(arms)):
        for j in range(i + 1, len(arms)):
            a, b = arms[i], arms[j]
            d = []
            for qa, qb in zip(result.q[a.name], result.q[b.name], strict=True):
                A1, B1, R1 = a.world_segments(qa)
                A2, B2, R2 = b.world_segments(qb)
                p, m = len(R1), len(R2)
                c1, c2, _, _ = closest_segment_segment(
                    np.repeat(A1, m, axis=0), np.repeat(B1, m, axis=0), np.tile(A2, (p, 1)),
                    np.tile(B2, (p, 1)))
                dd = np.linalg.norm(c1 - c2, axis=1) - np.repeat(R1, m) - np.tile(R2, p)
                d.append(dd.min())
            out[(a.name, b.name)] = np.array(d)
    return out


def fixture_distances(robot, Q: ArrayLike, tasks, params: ResolvedRatesParams | None = None,
                      ) -> dict[str, F]:
    """Per safety task (a prioritized inequality, or a guidance equality), its smallest row
    ``d − d_safe`` [m] at every configuration of ``Q`` (N, n) (negative: violated; for a
    guidance equality, minus the largest offset): what a run's log says about its
    constraints, recomputed from q. The arm–arm task is left out (see :func:`arm_distances`)."""
    from ..control.tasks.fixture import DistanceTask

    prm = params or ResolvedRatesParams()
    out: dict[str, list[float]] = {}
    Qa = np.asarray(Q, dtype=float)
    # the arm-arm task reads the other arms *now*: its distances over a log are
    # arm_distances's, from every arm's logged q
    safety = [t for t in tasks if isinstance(t, DistanceTask) and t.type_name != "arm_avoidance"]
    states = {t.name: t.prepare(robot, Qa[0]) for t in safety}
    for q in Qa:
        ctx = TaskContext(robot, q, robot.fk(q), prm, states=states)
        for t in safety:
            e = t.error(ctx)
            v = (-float(np.max(np.abs(e))) if t.kind == EQUALITY
                 else float(np.min(e, initial=np.inf)))
            out.setdefault(t.name, []).append(v)
    return {k: np.array(v) for k, v in out.items()}


def scene_margins(scene: Scene, result: SceneResult) -> dict[str, F]:
    """Every constraint's margin ``d − d_safe`` [m] over the run, recomputed from the logged q:
    ``arms A–B`` for each two arms (d_safe of the scene's avoidance), and ``<arm>: <task>``
    for each fixture of each arm."""
    out: dict[str, F] = {}
    d_safe = (scene.avoidance or {}).get("d_safe", 0.0)
    for (a, b), d in arm_distances(scene, result).items():
        out[f"arms {a}-{b}"] = d - d_safe
    for arm in scene.arms:
        for name, m in fixture_distances(arm.robot, result.q[arm.name], arm.controller.tasks,
                                         arm.controller.params).items():
            out[f"{arm.name}: {name}"] = m
    return out


#: What draws a scene run's ``safety.png``: ``plot(t (N,) [s], margins {name: (N,) [m]}, path,
#: active {name: (N,) bool}, title=...) -> path``, e.g. :func:`rcmarm.viz.safety.plot_safety`
#: (this layer computes the margins; the figures are the viz layer's).
PlotMargins = Callable[..., Path]


def save_scene_run(scene: Scene, result: SceneResult, out_dir: str | os.PathLike,
                   plots: PlotMargins | None | bool = None) -> dict:
    """Write a scene run to ``out_dir`` with the run writer of single-arm runs
    (:mod:`rcmarm.sim.log`: the folder written as a unit, a ``scene-run`` marker, replaced
    whole or not at all): ``scene_run.npz`` (``t``, ``q_<arm>``, the margins ``margin_<k>``,
    the activity ``active_<k>``, a MuJoCo run's contacts ``contact_<key>``), ``summary.json``
    (per arm its status, per constraint its smallest margin [m] and the share of steps it was
    active; the plant, a MuJoCo run's contacts in numbers) and, with ``plots`` (a
    :data:`PlotMargins`, e.g. ``rcmarm.viz.safety.plot_safety``), ``safety.png``. Returns
    the summary. ``plots`` None or False: no figure."""
    from ..sim.log import run_folder, write_arrays, write_summary

    if plots is True:
        raise SceneError("save_scene_run: plots= takes the function that draws the figure "
                         "(rcmarm.viz.safety.plot_safety), or None for none")
    margins = scene_margins(scene, result)
    active: dict[str, NDArray[np.bool_]] = {}
    for arm in scene.arms:
        for name, a in result.active.get(arm.name, {}).items():
            key = f"arms {arm.name}" if name == "arm_avoidance" else f"{arm.name}: {name}"
            active[key] = a
    summary = {
        "steps": result.steps, "time": float(result.t[-1]),
        "status": result.status,
        "min_margin": {k: float(v.min()) for k, v in margins.items()},
        "active_share": {k: float(np.mean(v)) for k, v in active.items()},
        "avoidance": scene.avoidance,
        "plant": result.plant,
    }
    if result.plant != "kinematic":
        summary["contacts"] = contact_summary(result)
        if result.reason:
            summary["reason"] = result.reason
    # which safety task was active at each step, per arm (the viewer's playback colours them)
    acts = [(arm, task, a) for arm, tasks in result.active.items() for task, a in tasks.items()]
    summary["active_tasks"] = [[arm, task] for arm, task, _ in acts]
    arrays: dict[str, Any] = {"t": result.t} | {f"q_{k}": v for k, v in result.q.items()} | {
        f"margin_{i}": v for i, v in enumerate(margins.values())} | {
        f"active_{i}": a for i, (_, _, a) in enumerate(acts)} | {
        f"contact_{k}": v for k, v in result.contacts.items()}
    out = Path(os.path.abspath(out_dir))
    with run_folder(out, "scene-run") as stage:  # refuses a folder of another kind
        write_arrays(stage / "scene_run.npz", arrays)
        files = [str(out / "scene_run.npz")]
        if plots:
            # an arm pair's activity: either arm's avoidance task active
            pair_active = {}
            for k in margins:
                if k.startswith("arms "):
                    x, y = k[5:].split("-", 1)
                    pair_active[k] = (active.get(f"arms {x}", False)
                                      | active.get(f"arms {y}", False))
                elif k in active:
                    pair_active[k] = active[k]
            png = plots(result.t, margins, stage / "safety.png", pair_active,
                        title="scene: margins to d_safe")
            files.append(str(out / Path(png).name))
        summary["files"] = files + [str(out / "summary.json")]
        write_summary(stage, summary)
    return summary


def load_scene_run(run_dir: str | os.PathLike) -> SceneResult:
    """A scene run saved by :func:`save_scene_run` (``rcmarm simulate --scene --out DIR``) as
    a :class:`SceneResult` (``active`` is empty for a run saved before it was recorded),
    read by the reader of single-arm runs (:func:`rcmarm.sim.log.load_run`, ``kind=
    "scene-run"``: the sizes the arrays declare are checked before anything is
    decompressed). SceneError naming what is missing or malformed."""
    from ..exceptions import RcmarmError
    from ..sim.log import load_run

    d = Path(run_dir)
    if not d.is_dir():
        raise SceneError(f"scene run folder not found: {d}")
    try:
        summary, _ = load_run(d, arrays=False, kind="scene-run")
        status = summary.get("status")
        if not isinstance(status, dict) or not status:
            raise SceneError(f"{d / 'summary.json'}: not a scene run (no per-arm 'status')")
        _, arrays = load_run(d, kind="scene-run")
    except SceneError:
        raise
    except RcmarmError as e:
        raise SceneError(str(e)) from None
    npz = d / "scene_run.npz"
    names = [str(k) for k in status]
    missing = [f"q_{k}" for k in names if f"q_{k}" not in arrays]
    if missing:
        raise SceneError(f"{npz}: arrays {', '.join(missing)} missing")
    active: dict[str, dict[str, NDArray[np.bool_]]] = {}
    keys = summary.get("active_tasks", [])
    if not isinstance(keys, list):
        raise SceneError(f"{d / 'summary.json'}: 'active_tasks' must be a list")
    for i, key in enumerate(keys):
        if (not isinstance(key, list) or len(key) != 2 or f"active_{i}" not in arrays
                or not all(isinstance(x, str) for x in key)):
            raise SceneError(f"{d}: active task {i} ({key!r}) malformed or its array missing")
        active.setdefault(key[0], {})[key[1]] = np.asarray(arrays[f"active_{i}"], dtype=bool)
    steps = summary.get("steps")
    rows = len(arrays["t"])
    contacts = {k: arrays[f"contact_{k}"] for k in CONTACT_KEYS if f"contact_{k}" in arrays}
    if contacts and (len(contacts) != len(CONTACT_KEYS)
                     or len({len(v) for v in contacts.values()}) != 1):
        raise SceneError(f"{npz}: the contact arrays are incomplete or of different lengths")
    plant = summary.get("plant", "kinematic")
    return SceneResult(np.asarray(arrays["t"], dtype=float),
                       {k: np.asarray(arrays[f"q_{k}"], dtype=float) for k in names},
                       {k: str(v) for k, v in status.items()}, active,
                       steps if isinstance(steps, int) else rows - 1,
                       plant if isinstance(plant, str) else "kinematic", contacts,
                       str(summary.get("reason", "")))
