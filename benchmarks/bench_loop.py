"""The arm loop's throughput: ``simulate()`` steps/s beside the bare controller step.

    python benchmarks/bench_loop.py            # ~30 s
    python benchmarks/bench_loop.py --quick    # ~10 s

One process, interleaved rounds (the best of each: CPU time of the thread; the machine's
other load only ever slows a round down): the anchor is the controller's own step called in a
bare Python loop (``q = ctrl.step(robot, q, X).q``: no plant, no done rule, no log), the
measured one ``simulate()`` of the same reach (the arm loop: read the plant, step the
controller, write the set-point, advance; the done rule; the log). The ratio
simulate / bare is what the loop costs on top of the step; comparing it between two trees
(issue #20: within 10 % of the old loop) compares the loops without the CPU's speed.

Cases: one reach of the bundled Arm V1.0 (3 cm, 0.5 rad; it converges in ~860 steps) in the
spherical mode, the same with ``servo_tau`` (a first-order servo), and in ``full`` (task
priority). The bare loop runs as many steps as the run took.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from rcmarm import load_robot
from rcmarm.control import make_controller
from rcmarm.kinematics.so3 import rpy_to_matrix
from rcmarm.sim import simulate


def _goal(robot):
    X = robot.fk(robot.home)[robot.arm.eef_frame].copy()
    X[:3, 3] += [0.03, -0.02, 0.01]
    X[:3, :3] = rpy_to_matrix([0.2, -0.3, 0.4]) @ X[:3, :3]
    return X


def _bare(robot, ctrl, X, n):
    ctrl.reset(robot, robot.home)
    q = robot.home
    step = ctrl.step
    t0 = time.thread_time()
    for _ in range(n):
        q = step(robot, q, X).q
    return time.thread_time() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    robot = load_robot()
    X = _goal(robot)
    rounds = 5 if args.quick else 11
    T = 1.0 if args.quick else 2.0
    print(f"rcmarm arm loop: simulate() vs the bare controller step, {rounds} rounds, "
          f"{T:g} s simulated at 1 kHz")
    print(f"{'case':<22} {'bare steps/s':>13} {'simulate steps/s':>17} {'ratio':>7}")
    for name, mode, kw in (("spherical", "spherical", {}),
                           ("spherical, servo_tau", "spherical", {"servo_tau": 0.005}),
                           ("full (task priority)", "full", {})):
        ctrl = make_controller(mode, robot=robot)
        r = simulate(robot, robot.home, X, controller=ctrl, max_time=T, **kw)  # warm-up
        n = r.steps
        bare, sim = [], []
        for _ in range(rounds):
            t0 = time.thread_time()
            simulate(robot, robot.home, X, controller=ctrl, max_time=T, **kw)
            sim.append(n / (time.thread_time() - t0))
            bare.append(n / _bare(robot, ctrl, X, n))
        # the best round of each (CPU time of this thread): the machine's other load only
        # ever slows a round down
        b, s = max(bare), max(sim)
        print(f"{name:<22} {b:13.0f} {s:17.0f} {s / b:7.3f}   ({n} steps, {r.status})")


if __name__ == "__main__":
    np.seterr(all="raise")
    main()
