"""Convergence statistics of the resolved-rates controller per mode (docs/control.md).

    python benchmarks/convergence.py [--targets 200] [--seed 0]

Targets are reachable: FK of random configurations near home over the mode's joints (each
joint moved by up to ±12 % of its range). Prints a Markdown table: share converged, median
steps, worst final position / orientation error, worst RCM drift, worst joint-limit margin.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import rcmarm
from rcmarm.control import ResolvedRates
from rcmarm.sim import simulate

MODES = ("spherical", "cartesian5", "cartesian6", "full")


def reachable_target(robot, ctrl, rng, frac=0.12):
    js = list(ctrl.mode.joints(robot))
    span = np.minimum(robot.upper - robot.lower, 2 * np.pi)[js]
    q = robot.home.copy()
    q[js] += rng.uniform(-frac, frac, len(js)) * span
    return robot.pose(np.clip(q, robot.lower, robot.upper), ctrl.frame(robot))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--model", default=None)
    args = ap.parse_args()
    robot = rcmarm.load_robot(args.model)
    print(f"{args.targets} reachable targets per mode, model {robot.name}, seed {args.seed}\n")
    print("| mode | converged | median steps | worst final pos. error [mm] | worst final "
          "orient. error [mrad] | worst RCM drift [mm] | min joint-limit margin | "
          "wall time [s] |")
    print("|---|---|---|---|---|---|---|---|")
    for mode in MODES:
        rng = np.random.default_rng(args.seed)
        ctrl = ResolvedRates(mode)
        t0 = time.perf_counter()
        rs = [simulate(robot, None, reachable_target(robot, ctrl, rng), controller=ctrl,
                       max_time=10.0) for _ in range(args.targets)]
        wall = time.perf_counter() - t0
        ok = [r for r in rs if r.converged]
        margin = min(float(np.min(np.minimum(r.q - robot.lower, robot.upper - r.q)))
                     for r in rs)
        print(f"| {mode} | {len(ok)}/{len(rs)} ({100 * len(ok) / len(rs):.1f} %) | "
              f"{int(np.median([r.steps for r in ok])) if ok else '-'} | "
              f"{max(r.final_position_error for r in ok) * 1e3:.4f} | "
              f"{max(r.final_orientation_error for r in ok) * 1e3:.4f} | "
              f"{max(r.rcm_drift for r in rs) * 1e3:.3g} | {margin:.3g} | {wall:.1f} |")


if __name__ == "__main__":
    main()
