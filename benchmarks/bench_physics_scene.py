"""Several arms in one MuJoCo model (docs/physics.md, section "Scenes on MuJoCo").

    python benchmarks/bench_physics_scene.py [--configs 200] [--seed 0]

Prints Markdown tables:

1. the multi-arm model's kinematics against rcmarm's (4 arms at random bases, random q):
   the largest body/site/capsule-end error;
2. two arms 35 cm apart reaching 1.7 cm offsets: status, steps, final error per plant and the
   real-time factor, beside MuJoCo's bare ``mj_step`` of the same model;
3. the crossing scene (Arm V1.0 and a PSM Classic swapping tip places) on MuJoCo, with and
   without the arm-arm task: smallest capsule distance (recomputed from the logged q), contact
   steps, peak normal force, deepest overlap;
4. the tip pressed 4 mm past a tissue box's surface and held: the penetration recomputed from
   rcmarm's FK, the force reported, k × penetration.
"""

from __future__ import annotations

import argparse
import time
import warnings

import mujoco
import numpy as np

import rcmarm
from rcmarm.export import to_mjcf
from rcmarm.export.mjcf_scene import Tissue, scene_mjcf
from rcmarm.geometry import arm_capsules
from rcmarm.geometry.distance import closest_segment_segment
from rcmarm.kinematics.se3 import transform_from_xyz_rpy
from rcmarm.scene import Scene, simulate_scene
from rcmarm.sim.mujoco_scene import ARM_ARM, MujocoScene


def load(name=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        return rcmarm.load_robot(name)


def fk_table(n_configs: int, rng) -> None:
    names = ("arm_v1", "dvrk_psm_classic", "dvrk_psm_si", "dvrk_ecm_classic")
    robots = [load(n) for n in names]
    bases = [transform_from_xyz_rpy(rng.uniform(-0.5, 0.5, 3), rng.uniform(-np.pi, np.pi, 3))
             for _ in robots]
    m = scene_mjcf([(f"a{i}", to_mjcf(r, collision=True, meshes=False), b)
                    for i, (r, b) in enumerate(zip(robots, bases, strict=True))]).compile()
    d = mujoco.MjData(m)
    jadr = [[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"a{i}/{j}")]
             for j in r.joint_names] for i, r in enumerate(robots)]
    err = 0.0
    for _ in range(n_configs):
        Q = [rng.uniform(np.maximum(r.lower, -np.pi), np.minimum(r.upper, np.pi)) for r in robots]
        for r, q, adr in zip(robots, Q, jadr, strict=True):
            d.qpos[adr] = r.q_urdf(q)
        mujoco.mj_kinematics(m, d)
        for i, (r, q, T) in enumerate(zip(robots, Q, bases, strict=True)):
            X = np.einsum("ij,fjk->fik", T, r.fk(q))
            for f, fname in enumerate(r.frame_names):
                b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"a{i}/{fname}")
                if b >= 0:
                    err = max(err, float(np.abs(d.xpos[b] - X[f, :3, 3]).max()),
                              float(np.abs(d.xmat[b] - X[f, :3, :3].ravel()).max()))
    print(f"| {len(robots)} arms ({', '.join(names)}), {n_configs} random q | "
          f"largest body position/rotation error vs base @ robot.fk | {err:.2g} |\n")


def reach_table() -> None:
    a, b = load(), load("dvrk_psm_classic")
    TB = np.eye(4)
    TB[:3, 3] = [0.0, 0.35, 0.0]
    scene = Scene.from_arms([("A", a, np.eye(4)), ("B", b, TB)])
    targets = {}
    for arm in scene.arms:
        X = arm.base @ arm.robot.pose(arm.q0, arm.robot.arm.eef_frame)
        X[:3, 3] += [0.01, -0.01, -0.01]
        targets[arm.name] = X
    print("| plant | status | steps | final error A, B [mm] | wall [s] | real-time factor |")
    print("|---|---|---|---|---|---|")
    for label, plant, opts in (("kinematic", None, None),
                               ("mujoco", "mujoco", {}),
                               ("mujoco + gravity comp.", "mujoco",
                                {"gravity_compensation": True})):
        t0 = time.perf_counter()
        r = simulate_scene(scene, targets, max_time=3.0, plant=plant, plant_options=opts)
        wall = time.perf_counter() - t0
        errs = [np.linalg.norm((arm.base @ arm.robot.pose(r.q[arm.name][-1],
                                                          arm.robot.arm.eef_frame))[:3, 3]
                               - targets[arm.name][:3, 3]) * 1e3 for arm in scene.arms]
        st = ", ".join(sorted(set(r.status.values())))
        print(f"| {label} | {st} | {r.steps} | {errs[0]:.3f}, {errs[1]:.3f} | {wall:.3f} | "
              f"{r.t[-1] / wall:.1f}× |")
    sc = MujocoScene([(x.name, x.robot, x.base, x.capsules) for x in scene.arms])
    n = 4000
    t0 = time.perf_counter()
    mujoco.mj_step(sc.model, sc.data, n)
    wall = time.perf_counter() - t0
    print(f"| bare mj_step of the model ({n} steps of {sc.spec.timestep:g} s) | | | | "
          f"{wall:.3f} | {n * sc.spec.timestep / wall:.1f}× |\n")


def _distance(A1, B1, r1, A2, B2, r2):
    c1, c2, _, _ = closest_segment_segment(A1[None], B1[None], A2[None], B2[None])
    return float(np.linalg.norm(c1[0] - c2[0])) - r1 - r2


def crossing_table() -> None:
    a, b = load(), load("dvrk_psm_classic")
    tipA = a.pose(a.home, a.arm.tip_frame)[:3, 3]
    tipB = b.pose(b.home, b.arm.tip_frame)[:3, 3]
    c, s = np.cos(0.3), np.sin(0.3)
    TB = np.eye(4)
    TB[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    TB[:3, 3] = tipA + [0.0, 0.05, 0.0] - TB[:3, :3] @ tipB
    tA = a.pose(a.home, a.arm.eef_frame)
    tB = TB @ b.pose(b.home, b.arm.eef_frame)
    tA[:3, 3] += [0.0, 0.05, -0.005]
    tB[:3, 3] += [0.0, -0.05, 0.005]
    print("| arm-arm task | plant | smallest capsule distance [mm] | contact steps | "
          "peak normal force [N] | deepest overlap [mm] |")
    print("|---|---|---|---|---|---|")
    for avoid in (True, False):
        scene = Scene.from_arms([("A", a, np.eye(4)), ("B", b, TB)], avoidance=avoid)
        for plant in (None, "mujoco"):
            r = simulate_scene(scene, {"A": tA, "B": tB}, max_time=1.5, plant=plant,
                               plant_options={"gravity_compensation": True} if plant else None)
            A_, B_ = scene.arms
            dmin = min(min(_distance(P1[i], Q1[i], R1[i], P2[j], Q2[j], R2[j])
                           for i in range(len(R1)) for j in range(len(R2)))
                       for (P1, Q1, R1), (P2, Q2, R2) in
                       ((A_.world_segments(qa), B_.world_segments(qb))
                        for qa, qb in zip(r.q["A"], r.q["B"], strict=True)))
            cs = r.contacts
            arm_arm = cs["kind"] == ARM_ARM if cs else np.zeros(0, bool)
            steps = len(set(cs["step"][arm_arm].tolist())) if cs else 0
            force = float(cs["force"][arm_arm].max()) if steps else 0.0
            depth = float(cs["depth"][arm_arm].max()) * 1e3 if steps else 0.0
            print(f"| {'on (d_safe 10 mm)' if avoid else 'off'} | {plant or 'kinematic'} | "
                  f"{dmin * 1e3:.3f} | {steps if plant else '–'} | "
                  f"{force:.3g} | {depth:.3g} |")
    print()


def tissue_table() -> None:
    r = load()
    tip = arm_capsules(r)[1]
    X = r.fk(r.home)
    A, B = tip.segment(X)
    top = min(A[2], B[2]) - tip.radius - 0.002
    pose = np.eye(4)
    pose[:3, 3] = [B[0] + 0.003, B[1] - 0.002, top - 0.02]
    k_ins = r.actuated_joint_names.index(r.frame_joint(r.arm.insertion_frame))
    q1 = r.home.copy()
    q1[k_ins] += 1e-3
    dz = r.fk(q1)[r.arm.tip_frame][2, 3] - X[r.arm.tip_frame][2, 3]
    q_press = r.home.copy()
    q_press[k_ins] += 0.006 * 1e-3 / -dz
    print("| stiffness k [N/m] | damping [N s/m] | penetration (rcmarm FK) [mm] | force [N] | "
          "k × penetration [N] | relative difference |")
    print("|---|---|---|---|---|---|")
    for k in (100.0, 300.0, 1000.0, 5000.0):
        sc = MujocoScene([("A", r, np.eye(4), None)],
                         [Tissue("box", "box", pose, k, 2.0, size=(0.1, 0.08, 0.04))],
                         gravity_compensation=True)
        v = sc.arm("A")
        v.start(r, r.home)
        v.write(q_press, np.zeros(r.n))
        for _ in range(1500):
            v.advance(0.001)
        st = v.read()
        A, B = tip.segment(r.fk(st.q))
        depth = top - (min(A[2], B[2]) - tip.radius)
        f = sum(c.force for c in sc.contacts())
        print(f"| {k:g} | 2 | {depth * 1e3:.4f} | {f:.5g} | {k * depth:.5g} | "
              f"{abs(f - k * depth) / (k * depth):.1e} |")
    print()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--configs", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    print(f"MuJoCo {mujoco.__version__}, numpy {np.__version__}\n")
    fk_table(args.configs, np.random.default_rng(args.seed))
    reach_table()
    crossing_table()
    tissue_table()


if __name__ == "__main__":
    main()
