"""Two builds of the control steps compared by instructions executed, not by time.

    python benchmarks/ab_instructions.py --a /path/to/treeA/src --b /path/to/treeB/src \
        [--cases rr_step,rr_step_cartesian5,tp_step] [--steps 20000]

On a shared machine the timings of two builds (benchmarks/ab_core.py) move by several percent
between runs; the instructions a step executes do not. Each case runs in a fresh interpreter
under ``valgrind --tool=callgrind`` (needs valgrind; ~1 min a run), once with ``--steps`` steps
and once with none, for each tree's ``src`` on ``PYTHONPATH``; the difference over the steps is
the instructions of one step: the whole ``controller.step`` call from Python (the C step and
its Python wrapping). Prints per case the instructions a step for A and B and B / A.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile

CASES = ("rr_step", "rr_step_cartesian5", "tp_step")


def worker(case: str, steps: int) -> None:
    import rcmarm
    from rcmarm.control import ResolvedRates, TaskPriority
    from rcmarm.kinematics.so3 import exp_so3

    robot = rcmarm.load_robot()
    q = robot.home.copy()
    q[[5, 6, 7, 9]] = [0.3, 0.2, 0.05, 0.3]
    X = robot.pose(q, "Link13")
    X[:3, 3] += [0.01, -0.02, 0.015]
    X[:3, :3] = exp_so3([0.1, -0.2, 0.15]) @ X[:3, :3]
    if case == "rr_step":
        rr = ResolvedRates("spherical")
        rr.step(robot, q, X)

        def fn():
            rr.step(robot, q, X)
    elif case == "rr_step_cartesian5":
        rr5 = ResolvedRates("cartesian5")
        Xc = robot.pose(q, robot.arm.rcm_frame)
        rr5.step(robot, q, Xc)

        def fn():
            rr5.step(robot, q, Xc)
    else:
        tp = TaskPriority()
        tp.reset(robot, q)
        tp.step(robot, q, X)

        def fn():
            tp.step(robot, q, X)
    for _ in range(steps):
        fn()


def instructions(src: str, case: str, steps: int) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        p = subprocess.run(
            ["valgrind", "--tool=callgrind", f"--callgrind-out-file={tmp}/cg.out",
             sys.executable, __file__, "--worker", case, str(steps)],
            env=dict(os.environ, PYTHONPATH=src), capture_output=True, text=True, check=True)
    m = re.search(r"Collected : (\d+)", p.stderr)
    if not m:
        raise RuntimeError(f"callgrind printed no count:\n{p.stderr[-2000:]}")
    return int(m.group(1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a", help="tree A's src folder (the baseline)")
    ap.add_argument("--b", help="tree B's src folder")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--worker", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(args.worker[0], int(args.worker[1]))
        return
    print("| case | A [instructions/step] | B | B / A |\n| --- | ---: | ---: | ---: |")
    for case in filter(None, args.cases.split(",")):
        per = {}
        for side in ("a", "b"):
            src = getattr(args, side)
            per[side] = (instructions(src, case, args.steps) -
                         instructions(src, case, 0)) / args.steps
        print(f"| {case} | {per['a']:.0f} | {per['b']:.0f} | {per['b'] / per['a']:.4f} |",
              flush=True)


if __name__ == "__main__":
    main()
