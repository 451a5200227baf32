"""The safety tasks (issue #12): the cost of a control step, and random crossing reaches.

    python benchmarks/bench_safety.py                    # ~1 min: step costs, 20 + 20 reaches
    python benchmarks/bench_safety.py --reaches 500      # 500 + 500 reaches (~30 min)
    python benchmarks/bench_safety.py --reaches 100 --rcm-gain 100 --skip-costs

1. Cost of one ``TaskPriority.step`` on the bundled Arm V1.0, at a moving state, in one process
   (the median of interleaved blocks): the default stack compiled (the anchor) and in numpy,
   and the default stack with a forbidden sphere whose damper row is active, and with arm–arm
   avoidance against 50 capsules of another arm (2 × 50 = 100 capsule pairs, 10 within the
   influence distance; or none, the other arm 30 cm farther), in numpy and compiled. A step
   whose first solve leaves a bound solves the levels again with each safety level's rows
   together (TaskPriority._solve_active, the level's QP): the table gives the rank of the rows
   the levels below keep. Then the compiled default stack and the mesh stacks in a loop, as
   a run steps them (``--loop-steps`` consecutive steps, each from the last one's q; every
   step timed): the mesh searches start at each capsule's nearest triangle of the last step.
2. A two-arm scene: two PSM Classic arms with capsules fitted to their meshes (100 pairs per
   arm) crossing over a forbidden sphere, every control step of the run timed.
3. ``--crossings K``: the crossing scenes of tests/control/test_joint_inequalities.py (two
   PSMs, Arm V1.0 + PSM, three PSMs; ``tests/helpers.py crossing_scene``), K of each (30, 20,
   12 there): how many came closer than d_safe and the closest.
4. Random reaches whose straight tip path crosses a forbidden sphere or half-space (as
   ``tests/control/test_safety_reaches.py``): the tip capsule's smallest distance over every
   logged step (recomputed from q), the worst RCM drift, and how many converged, with and
   without the fixture (same targets).

Prints markdown tables (docs/safety.md, "Measured").
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
import warnings

import numpy as np

import rcmarm
from rcmarm.control import TaskPriority
from rcmarm.control.stack import below_rcm, build_stack
from rcmarm.control.tasks import ArmAvoidance, ForbiddenHalfspace, ForbiddenMesh, ForbiddenSphere
from rcmarm.geometry import arm_capsules
from rcmarm.geometry.distance import segment_halfspace, segment_sphere
from rcmarm.kinematics.so3 import exp_so3
from rcmarm.sim import simulate


class Fixed:
    """Another arm's capsules, fixed."""

    def __init__(self, A, B, R):
        self.seg = (A, B, R)

    def segments(self):
        return self.seg


def torus(R: float, r: float, nu: int, nv: int, center, axis_R) -> tuple:
    """A closed torus mesh (2 nu nv triangles): vertices (V, 3), triangles (T, 3)."""
    u = 2 * np.pi * np.arange(nu) / nu
    v = 2 * np.pi * np.arange(nv) / nv
    U, W = np.meshgrid(u, v, indexing="ij")
    P = np.stack([(R + r * np.cos(W)) * np.cos(U), (R + r * np.cos(W)) * np.sin(U),
                  r * np.sin(W)], axis=-1).reshape(-1, 3)
    i, j = np.arange(nu)[:, None], np.arange(nv)[None, :]
    a, b = i * nv + j, ((i + 1) % nu) * nv + j
    c, d = ((i + 1) % nu) * nv + (j + 1) % nv, i * nv + (j + 1) % nv
    T = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                        np.stack([a, c, d], -1).reshape(-1, 3)])
    return P @ np.asarray(axis_R).T + center, T


def _kept(st, c) -> int:
    """The rows the safety levels of controller ``c`` kept in its step ``st``."""
    return sum(r.rank for r, t in zip(st.tasks, c.tasks, strict=False)
               if t.kind == "level_inequality")


def step_costs(setup, blocks: int, calls: int) -> list[tuple[str, float, int]]:
    """Each controller of ``setup`` (:func:`cost_setup`) at its moving state, the first step
    after a reset (median of interleaved blocks), with the rows its safety levels kept."""
    robot, q, X, ctrls = setup
    times: dict[str, list[float]] = {k: [] for k in ctrls}
    active: dict[str, int] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k, c in ctrls.items():
            c.reset(robot, q)
            active[k] = _kept(c.step(robot, q, X), c)
        for _ in range(blocks):
            for name, c in ctrls.items():
                one = []
                for _ in range(calls):
                    c.reset(robot, q)
                    t0 = time.perf_counter()
                    c.step(robot, q, X)
                    one.append(time.perf_counter() - t0)
                times[name].append(statistics.median(one))
    return [(k, 1e6 * statistics.median(v), active[k]) for k, v in times.items()]


def loop_costs(setup, blocks: int, steps: int) -> list[tuple[str, float, float, float]]:
    """The compiled default and mesh controllers of ``setup`` in a loop, as a run steps them:
    from the same state, ``steps`` consecutive steps toward the target (each from the last
    one's q), every step timed, blocks interleaved: (name, median µs, p99 µs, the share of
    steps with rows kept)."""
    robot, q0, X, ctrls = setup
    names = [k for k in ctrls if "anchor" in k or ("mesh" in k and k.endswith("compiled"))]
    times: dict[str, list[float]] = {k: [] for k in names}
    active: dict[str, int] = dict.fromkeys(names, 0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(blocks):
            for name in names:
                c = ctrls[name]
                c.reset(robot, q0)
                q = q0
                for _ in range(steps):
                    t0 = time.perf_counter()
                    st = c.step(robot, q, X)
                    times[name].append(time.perf_counter() - t0)
                    active[name] += _kept(st, c) > 0
                    q = st.q
    return [(k, 1e6 * statistics.median(times[k]), 1e6 * float(np.percentile(times[k], 99)),
             active[k] / len(times[k])) for k in names]


def cost_setup():
    """The bundled Arm V1.0 at a moving state, its target, and the controllers whose steps
    :func:`step_costs` and :func:`loop_costs` time: ``(robot, q, X, {name: controller})``."""
    robot = rcmarm.load_robot()
    arm = robot.arm
    q = robot.home + 0.05
    X = robot.pose(q, arm.eef_frame).copy()
    X[:3, 3] += [0.01, -0.008, 0.012]
    X[:3, :3] = exp_so3([0.1, -0.15, 0.1]) @ X[:3, :3]
    tip = robot.pose(q, arm.tip_frame)[:3, 3]
    u = (X[:3, 3] - robot.pose(q, arm.eef_frame)[:3, 3])
    u /= np.linalg.norm(u)
    sphere = ForbiddenSphere(tip + 0.012 * u, 0.004)  # in the way, within influence
    rng = np.random.default_rng(0)
    A = tip + rng.normal(size=(50, 3)) * 0.05 + [0.0, 0.12, 0.0]
    A[:10] = tip + [0.0, 0.04, 0.0] + rng.normal(size=(10, 3)) * 0.005  # 10 near ones
    B = A + rng.normal(size=(50, 3)) * 0.03
    avoid = ArmAvoidance(Fixed(A, B, np.full(50, 0.01)), d_safe=0.01)
    base = build_stack().tasks
    far = ArmAvoidance(Fixed(A + [0.0, 0.3, 0.0], B + [0.0, 0.3, 0.0], np.full(50, 0.01)),
                       d_safe=0.01)  # the other arm 30 cm farther: no pair within influence
    # a 10,000-triangle torus (a concave region) 3 mm ahead of the tip, the tip and the shaft
    # protected (the default body): rows active, the mesh queried by the step each period
    V, T = torus(0.02, 0.006, 100, 50, tip + (0.006 + 0.003 + 0.004) * u
                 + 0.02 * np.cross(u, [0.0, 0.0, 1.0]) / np.linalg.norm(np.cross(u, [0, 0, 1])),
                 exp_so3(0.7 * np.cross(u, [0.0, 0.0, 1.0])))
    mesh = ForbiddenMesh(V, T)
    far_mesh = ForbiddenMesh(V + [0.0, 0.3, 0.0], T)
    ctrls = {
        "default stack, compiled (anchor)": TaskPriority(),
        "default + forbidden_mesh (10k triangles, tip + shaft, active), compiled":
            TaskPriority(below_rcm(base, [mesh]), backend="fast"),
        "default + forbidden_mesh (10k triangles, tip + shaft, 30 cm away), compiled":
            TaskPriority(below_rcm(base, [far_mesh]), backend="fast"),
        "default + forbidden_mesh (10k triangles, tip + shaft, active), numpy":
            TaskPriority(below_rcm(base, [mesh]), backend="reference"),
        "default stack, numpy": TaskPriority(backend="reference"),
        "default + forbidden sphere (active), numpy":
            TaskPriority(below_rcm(base, [sphere]), backend="reference"),
        "default + sphere + arm avoidance (100 pairs), numpy":
            TaskPriority(below_rcm(base, [avoid, sphere]), backend="reference"),
        "default + forbidden sphere (active), compiled":
            TaskPriority(below_rcm(base, [sphere]), backend="fast"),
        "default + sphere + arm avoidance (100 pairs, none near), compiled":
            TaskPriority(below_rcm(base, [far, sphere]), backend="fast"),
        "default + sphere + arm avoidance (100 pairs), compiled":
            TaskPriority(below_rcm(base, [avoid, sphere]), backend="fast"),
    }
    return robot, q, X, ctrls


def _psm_with_fitted_capsules(folder: str):
    """The bundled PSM Classic with ``[collision] auto = true``: its shaft and tip and one
    capsule fitted to each of its 8 link meshes (10 capsules)."""
    import importlib.resources
    import pathlib

    src = pathlib.Path(str(importlib.resources.files("rcmarm") / "models" / "dvrk_psm_classic"))
    text = (src / "dvrk_psm_classic.toml").read_text()
    text = text.replace('urdf = "psm.urdf"', f'urdf = "{src / "psm.urdf"}"')
    text = text.replace('package_dirs = ["."]', f'package_dirs = ["{src}"]')
    p = pathlib.Path(folder) / "psm_fitted.toml"
    p.write_text(text + "\n[collision]\nauto = true\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        robot = rcmarm.load_robot(p)
        arm_capsules(robot)  # fitted once (the meshes read)
    return robot


def two_psm_scene(robot, backend: str):
    """The two-PSM scene of :func:`scene_costs` and its targets: the second arm turned 150°
    about a vertical axis 4 cm beside the first one's tip, the tips 7.7 cm apart, the arms'
    bodies on opposite sides (as on a patient cart), each tip driven to where the other one
    starts (orientations kept), a forbidden sphere above the middle. (At 2.5 cm, tips 4.8 cm
    apart, the instrument housings started 8.6 mm inside each other.)"""
    from rcmarm.scene import Scene

    tip = robot.pose(robot.home, robot.arm.tip_frame)[:3, 3]
    c = tip + [0.0, 0.04, 0.0]
    th = np.radians(150.0)
    TB = np.eye(4)
    TB[:3, :3] = [[np.cos(th), -np.sin(th), 0.0], [np.sin(th), np.cos(th), 0.0],
                  [0.0, 0.0, 1.0]]
    TB[:3, 3] = c - TB[:3, :3] @ c
    tip_b = TB[:3, :3] @ tip + TB[:3, 3]
    fx = [{"type": "forbidden_sphere", "center": (0.5 * (tip + tip_b) + [0.0, 0.0, 0.012]
                                                  ).tolist(), "radius": 0.006}]
    scene = Scene.from_arms([("a", robot, np.eye(4)), ("b", robot, TB)], fixtures=fx,
                            backend=backend)
    targets = {}
    for arm, move in zip(scene.arms, (tip_b - tip, tip - tip_b), strict=True):
        T = arm.base @ robot.pose(robot.home, robot.arm.eef_frame)
        T[:3, 3] += move
        targets[arm.name] = T
    return scene, targets


def scene_costs(max_time: float) -> list[tuple[str, str, float, float, float, float]]:
    """Two PSM Classic arms with fitted capsules (10 each: 100 pairs per arm), tips 7.7 cm
    apart (:func:`two_psm_scene`: it starts clear, as simulate_scene requires), driven to each
    other's place, a forbidden sphere above the middle; every control step of the run timed
    (each arm's ``TaskPriority.step``, compiled and numpy) with the rows its safety tasks
    activated."""
    import tempfile

    from rcmarm.scene import simulate_scene

    out = []
    with tempfile.TemporaryDirectory() as tmp:
        robot = _psm_with_fitted_capsules(tmp)
        for backend in ("fast", "reference"):
            scene, targets = two_psm_scene(robot, backend)
            pairs = len(scene.arms[0].capsules) * len(scene.arms[1].capsules)
            times: list[float] = []
            rows: list[int] = []
            for arm in scene.arms:
                ctrl = arm.controller
                step = ctrl.step

                def timed(robot_, q, X, *a, _step=step, _t=times, _r=rows, **k):
                    t0 = time.perf_counter()
                    st = _step(robot_, q, X, *a, **k)
                    _t.append(time.perf_counter() - t0)
                    _r.append(sum(r.rank for r in st.tasks[1:3]))  # avoidance, sphere
                    return st

                ctrl.step = timed  # type: ignore[method-assign]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                simulate_scene(scene, targets, max_time=max_time if backend == "fast" else 0.3)
            t = np.array(times) * 1e6
            out.append((backend, f"{pairs} pairs, {len(t)} steps, rows active in "
                        f"{np.mean(np.array(rows) > 0):.0%} (at most {max(rows)})",
                        float(np.median(t)), float(np.percentile(t, 99)), float(t.max()),
                        float(np.median(t[np.array(rows) > 0])) if any(rows) else 0.0))
    return out


def crossings(count: int) -> list[tuple[str, int, int, float]]:
    """The crossing scenes (tests/control/test_joint_inequalities.py CROSSINGS' sets): per set,
    (models, scenes, scenes closer than d_safe − 1 µm, the closest distance [m])."""
    import pathlib
    import sys

    from rcmarm.scene import arm_distances, simulate_scene

    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
    from helpers import crossing_scene

    sets = [(("dvrk_psm_classic",) * 2, 0, {}), (("arm_v1", "dvrk_psm_classic"), 0, {}),
            (("dvrk_psm_classic",) * 3, 7, {"radius": (0.018, 0.03), "dz": 0.02})]
    out = []
    for models, seed, kw in sets:
        dips, worst = 0, np.inf
        for k in range(count):
            scene, targets = crossing_scene(models, np.random.default_rng([seed, k]), **kw)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = simulate_scene(scene, targets, max_time=1.5)
            d = min(float(v.min()) for v in arm_distances(scene, res).values())
            dips += d < 0.01 - 1e-6  # crossing_scene's d_safe
            worst = min(worst, d)
        out.append((" + ".join(models), count, dips, worst))
    return out


def _reach(robot, rng):
    arm = robot.arm
    sp = list(arm.spherical)
    span = np.minimum(np.where(np.isfinite(robot.upper - robot.lower), robot.upper - robot.lower,
                               2 * np.pi), 2 * np.pi)
    while True:
        q1 = robot.home.copy()
        q1[sp] += rng.uniform(-0.1, 0.1, len(sp)) * span[sp]
        q1 = np.clip(q1, robot.lower, robot.upper)
        p0 = robot.pose(robot.home, arm.tip_frame)[:3, 3]
        p1 = robot.pose(q1, arm.tip_frame)[:3, 3]
        if np.linalg.norm(p1 - p0) >= 0.02:
            return q1, robot.pose(q1, arm.eef_frame), p0, p1


def reaches(kind: str, count: int, seed: int, rcm_gain: float = 10.0) -> dict:
    robot = rcmarm.load_robot()
    cap = {c.name: c for c in arm_capsules(robot)}["tip"]
    rng = np.random.default_rng(seed)

    def dist(Q, task):
        out = []
        for q in Q:
            a, b = cap.segment(robot.fk(q))
            if kind == "sphere":
                d = segment_sphere(a, b, task.center, task.radius)[0]
            else:
                d = segment_halfspace(a, b, task.point, task.normal)[0]
            out.append(float(d) - cap.radius)
        return np.array(out)

    st = {"runs": 0, "entered": 0, "min_d": np.inf, "drift": 0.0, "converged": 0,
          "reachable": 0, "free_converged": 0, "free_entered": 0, "steps": []}
    q0 = robot.home.copy()
    while st["runs"] < count:
        q1, X1, p0, p1 = _reach(robot, rng)
        u = (p1 - p0) / np.linalg.norm(p1 - p0)
        if kind == "sphere":
            R = 0.25 * np.linalg.norm(p1 - p0) - 0.008
            if R < 0.002:
                continue
            # the tip alone (the table's figures; the default body is the tip and the shaft,
            # whose start the sampling below does not check)
            task = ForbiddenSphere(0.5 * (p0 + p1) + rng.normal(size=3) * 1e-3, R, body="tip")
        else:
            n = -u + 0.3 * rng.normal(size=3)
            task = ForbiddenHalfspace(p0 + 0.3 * (p1 - p0), n / np.linalg.norm(n), body="tip")
        d01 = dist([q0, q1], task)
        if d01[0] < 0.004 or (kind == "sphere" and d01[1] < 0.004):
            continue
        st["runs"] += 1
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            stack = build_stack(f"rcm:gain={rcm_gain},pose,limit_avoidance,joint_limits").tasks
            res = simulate(robot, q0, X1, controller=TaskPriority(below_rcm(stack, [task])),
                           max_time=6.0)
            free = simulate(robot, q0, X1, controller=TaskPriority(stack), max_time=6.0)
        d = dist(res.q, task)
        st["entered"] += bool(d.min() < 0)
        st["min_d"] = min(st["min_d"], float(d.min()))
        st["drift"] = max(st["drift"], res.rcm_drift)
        st["free_entered"] += bool(dist(free.q, task).min() < 0)
        if d01[1] > task.d_safe:
            st["reachable"] += 1
            st["converged"] += res.status == "converged"
            st["free_converged"] += free.status == "converged"
            st["steps"].append(res.steps)
        st["free_drift"] = max(st.get("free_drift", 0.0), free.rcm_drift)
    return st


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reaches", type=int, default=20, help="reaches per region (default 20)")
    ap.add_argument("--blocks", type=int, default=15)
    ap.add_argument("--calls", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skip-costs", action="store_true")
    ap.add_argument("--loop-steps", type=int, default=300,
                    help="consecutive steps of each loop run (the costs' second table)")
    ap.add_argument("--scene-time", type=float, default=2.0,
                    help="simulated seconds of the two-PSM scene (0: skip)")
    ap.add_argument("--crossings", type=int, default=0,
                    help="crossing scenes per set (0: skip; the tests run 30, 20, 12)")
    ap.add_argument("--rcm-gain", type=float, default=10.0,
                    help="gain of the RCM task [1/s] (default 10, the default stack's)")
    a = ap.parse_args()
    print(f"rcmarm {rcmarm.__version__}, numpy {np.__version__}, {platform.machine()}, "
          f"{platform.python_version()}\n")
    if not a.skip_costs:
        setup = cost_setup()
        rows = step_costs(setup, a.blocks, a.calls)
        anchor = rows[0][1]
        print("| step (TaskPriority.step, Arm V1.0) | rows activated | µs (median) | "
              "× compiled default |")
        print("|---|---|---|---|")
        for name, us, act in rows:
            print(f"| {name} | {act} | {us:.1f} | {us / anchor:.1f} |")
        print()
        rows = loop_costs(setup, max(1, a.blocks // 3), a.loop_steps)
        anchor = rows[0][1]
        print(f"| {a.loop_steps} steps in a loop (compiled) | µs median | p99 | × default "
              "median | steps with rows kept |")
        print("|---|---|---|---|---|")
        for name, med, p99, share in rows:
            print(f"| {name} | {med:.1f} | {p99:.1f} | {med / anchor:.1f} | "
                  f"{100 * share:.0f} % |")
        print()
    if a.scene_time > 0:
        print("| two PSM Classic, fitted capsules (scene step of one arm) | backend | µs median | "
              "p99 | max | median with rows active |")
        print("|---|---|---|---|---|---|")
        for backend, what, med, p99, mx, act in scene_costs(a.scene_time):
            print(f"| {what} | {backend} | {med:.1f} | {p99:.1f} | {mx:.1f} | {act:.1f} |")
        print()
    if a.crossings:
        print("| crossing scenes | scenes | below d_safe | closest [mm] (d_safe 10 mm) |")
        print("|---|---|---|---|")
        for models, cnt, dips, worst in crossings(a.crossings):
            print(f"| {models} | {cnt} | {dips} | {1e3 * worst:.4f} |", flush=True)
        print()
    if a.reaches:
        print("| region | reaches | tip entered | smallest d − 0 [mm] (d_safe 2 mm) | worst RCM "
              "drift [µm] (without fixture) | converged (target outside) | median steps | "
              "without the fixture: entered / converged |")
        print("|---|---|---|---|---|---|---|---|")
        for k, kind in enumerate(("sphere", "halfspace")):
            t0 = time.perf_counter()
            st = reaches(kind, a.reaches, a.seed + k, a.rcm_gain)
            print(f"| {kind} | {st['runs']} | {st['entered']} | {1e3 * st['min_d']:.4f} | "
                  f"{1e6 * st['drift']:.2f} ({1e6 * st['free_drift']:.2f}) | "
                  f"{st['converged']}/{st['reachable']} | "
                  f"{int(np.median(st['steps'])) if st['steps'] else 0} | "
                  f"{st['free_entered']} / {st['free_converged']}/{st['reachable']} |"
                  f"  <!-- {time.perf_counter() - t0:.0f} s -->", flush=True)


if __name__ == "__main__":
    main()
