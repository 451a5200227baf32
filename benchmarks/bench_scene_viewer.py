"""What the scene viewer costs per frame: one push of every arm's link poses (and capsules) to
the viser scene, which its scene thread does at 30 Hz while a run plays; and its start-up.

    python benchmarks/bench_scene_viewer.py            # 300 pushes per case
    python benchmarks/bench_scene_viewer.py --quick    # 60

One process, no browser connected (viser then only updates its scene state: the cost of the
Python side). The anchor is ``robot.fk`` of every arm of the scene (the kinematics a push
needs); each case is timed in rotating order over rounds (medians), and the table gives the
time per push and its ratio to the anchor, and to the 33 ms frame budget of 30 Hz.
"""

from __future__ import annotations

import argparse
import socket
import statistics
import time
import warnings

import numpy as np

import rcmarm
from rcmarm.scene import Scene
from rcmarm.viz.scene_viewer import SceneViewer


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _scene(n: int) -> Scene:
    models = ["arm_v1", "dvrk_psm_si", "dvrk_ecm_classic", "dvrk_psm_classic"]
    arms = []
    for i in range(n):
        X = np.eye(4)
        X[:3, 3] = [0.5 * i, 0.0, 0.0]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
            arms.append((f"a{i}", rcmarm.load_robot(models[i % len(models)]), X))
    return Scene.from_arms(arms, fixtures=[{"type": "forbidden_sphere",
                                            "center": [0.3, 0.0, -0.9], "radius": 0.01}])


def _measure(n: int, reps: int, rounds: int, rng: np.random.Generator) -> tuple:
    scene = _scene(n)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
        v = SceneViewer(scene, port=_port(), capsules=True, scene_rate=0.5)
    t_start = time.perf_counter() - t0
    try:
        qs = [{arm.name: np.clip(arm.q0 + rng.normal(0, 0.05, arm.robot.n),
                                 arm.robot.lower, arm.robot.upper)
               for arm in scene.arms} for _ in range(reps)]

        def anchor() -> None:
            for Q in qs:
                for arm in scene.arms:
                    arm.robot.fk(Q[arm.name])

        def push() -> None:  # what the scene thread does when q changed
            for Q in qs:
                with v._lock:
                    v._q = Q
                    v._version += 1
                v._push()

        times: dict[str, list[float]] = {"fk": [], "push": []}
        for _ in range(rounds):
            for name, fn in (("fk", anchor), ("push", push)):
                t = time.perf_counter()
                fn()
                times[name].append((time.perf_counter() - t) / reps)
        return (n, sum(len(m) for m in v.link_meshes.values()),
                sum(len(m) for m in v.capsule_meshes.values()), t_start,
                statistics.median(times["fk"]), statistics.median(times["push"]))
    finally:
        v.close()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    reps, rounds = (60, 3) if a.quick else (300, 5)
    rng = np.random.default_rng(0)
    rows = [_measure(n, reps, rounds, rng) for n in (2, 4)]
    print("| arms | link meshes | capsules | start-up [s] | fk of all arms [µs] (anchor) "
          "| push [µs] | × anchor | share of a 30 Hz frame |")
    print("|---|---|---|---|---|---|---|---|")
    for n, links, caps, ts, fk, pu in rows:
        print(f"| {n} | {links} | {caps} | {ts:.2f} | {fk * 1e6:.0f} | {pu * 1e6:.0f} | "
              f"{pu / fk:.0f} | {pu / (1 / 30):.1%} |")


if __name__ == "__main__":
    main()
