"""Inverse kinematics (``Robot.ik``): success rate and solve time per arm, in one process.

    python benchmarks/bench_ik.py              # 1,000 poses per arm and mode, ~2 min
    python benchmarks/bench_ik.py --quick      # 100 poses

For each arm (the bundled Arm V1.0; the dVRK PSM Classic and Si URDFs, bundled and identical to
``/work/shared/models/``; the Si DH model; the ECM for the family) targets are FK of random
configurations with the RCM arm's joints uniform within their effective limits (the minimum
insertion depth included) and the Cartesian joints at home, so the RCM stays at home's point;
the solve starts from home (``robot.ik(X)``; ``mode="full"`` as well on an arm with a Cartesian
arm). A pose counts as solved when the answer is ``converged`` *and*, checked here from FK of
the answer: the end effector within p_eps / θ_eps (ResolvedRatesParams defaults: 0.1 mm,
1 mrad), every joint within its limits, the RCM point within 1e-6 m of the incision point.
Also ``full`` with the incision moved: targets of random q over all the arm's joints, the
incision at that q's RCM point (the Cartesian arm must carry the RCM there).

Columns: solved / N, the median and p90 solve time [µs] (one call each, the wall clock) and
the median in units of the anchor, the mean iterations and the share of solves that needed a
restart, the largest RCM error and instrument-line distance [m] over the solved poses. Anchor
in the same process: one ``ResolvedRates("spherical").step`` (the compiled step the IK
iterates) [µs]; the machine is shared, so compare ratios.
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import time
import warnings

import numpy as np

import rcmarm
from rcmarm.control import ResolvedRates, ResolvedRatesParams
from rcmarm.control.controller import joint_bounds
from rcmarm.kinematics.so3 import log_so3

PRM = ResolvedRatesParams()
ARMS = ("arm_v1", "dvrk_psm_classic", "dvrk_psm_si", "dvrk_psm_si_dh", "dvrk_ecm_classic")


def targets(robot, n: int, seed: int, joints):
    arm = robot.arm
    lo, hi = joint_bounds(robot, robot.home, robot.fk(robot.home), PRM)
    lo = np.where(np.isfinite(lo), lo, -math.pi)
    hi = np.where(np.isfinite(hi), hi, math.pi)
    idx = list(joints)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = robot.home.copy()
        q[idx] = rng.uniform(lo[idx], hi[idx])
        out.append((robot.pose(q, arm.eef_frame), robot.pose(q, arm.rcm_frame)[:3, 3]))
    return out


def run(robot, cases, mode: str, moved: bool, controls) -> dict:
    arm = robot.arm
    times, its, restarts, rcm, line = [], [], 0, [], []
    ok = 0
    for X, inc in cases:
        kw = {"incision": inc} if moved else {}
        t0 = time.perf_counter()
        res = robot.ik(X, mode=mode, **kw)
        times.append(time.perf_counter() - t0)
        its.append(res.iterations)
        restarts += res.restarts > 0
        if res.status != "converged":
            continue
        Y = robot.pose(res.q, arm.eef_frame)
        pe = float(np.linalg.norm(Y[:3, 3] - X[:3, 3]))
        if controls.orientation and len(arm.spherical) >= 6:
            oe = float(np.linalg.norm(log_so3(X[:3, :3] @ Y[:3, :3].T)))
        else:  # an endoscope arm: the roll about the scope axis (the rest is free)
            oe = res.errors.orientation
        p_inc = inc if moved else robot.pose(robot.home, arm.rcm_frame)[:3, 3]
        rc = float(np.linalg.norm(robot.pose(res.q, arm.rcm_frame)[:3, 3] - p_inc))
        if (pe <= PRM.p_eps and oe <= PRM.theta_eps and robot.within_limits(res.q)
                and rc <= 1e-6):
            ok += 1
            rcm.append(rc)
            line.append(float(robot.incision_distance(res.q[None], p_inc)[0]))
    t = np.array(times) * 1e6
    return {"ok": ok, "n": len(cases), "median": float(np.median(t)),
            "p90": float(np.percentile(t, 90)), "its": float(np.mean(its)),
            "restart": restarts / len(cases), "rcm": max(rcm, default=math.nan),
            "line": max(line, default=math.nan)}


def anchor(robot) -> float:
    ctrl = ResolvedRates("spherical")
    X = robot.pose(robot.home, robot.arm.eef_frame).copy()
    X[:3, 3] += 0.01
    ctrl.step(robot, robot.home, X)
    best = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(2000):
            ctrl.step(robot, robot.home, X)
        best.append((time.perf_counter() - t0) / 2000 * 1e6)
    return statistics.median(best)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="100 poses per arm and mode")
    ap.add_argument("-n", type=int, default=None, help="poses per arm and mode")
    ap.add_argument("--seed", type=int, default=0, help="offset of the targets' seeds")
    a = ap.parse_args()
    n = a.n or (100 if a.quick else 1000)
    print(f"python {platform.python_version()}, numpy {np.__version__}, "
          f"{platform.machine()}, {n} poses per row\n")
    print("| arm | mode | solved | median µs | p90 µs | median / RR step | mean iterations | "
          "restarted | max RCM error m | max line distance m | RR step µs |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name in ARMS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", rcmarm.RcmarmWarning)
            robot = rcmarm.load_robot(name)
        arm = robot.arm
        step_us = anchor(robot) if len(arm.spherical) >= 6 else math.nan
        controls = ResolvedRates("spherical").controls(robot)
        seed = sum(map(ord, name)) + 1000 * a.seed
        rows = [("spherical", False, targets(robot, n, seed, arm.spherical))]
        if arm.cartesian:
            rows.append(("full", False, rows[0][2]))
            rows.append(("full, incision moved", True, targets(robot, n, seed + 1, arm.driven)))
        for label, moved, cases in rows:
            mode = label.split(",")[0]
            r = run(robot, cases[: n if len(arm.spherical) >= 6 else min(n, 100)], mode, moved,
                    controls)
            print(f"| {name} | {label} | {r['ok']} / {r['n']} ({100 * r['ok'] / r['n']:.1f} %) "
                  f"| {r['median']:.0f} | {r['p90']:.0f} | {r['median'] / step_us:.0f} | "
                  f"{r['its']:.1f} | "
                  f"{100 * r['restart']:.1f} % | {r['rcm']:.1e} | {r['line']:.1e} | "
                  f"{step_us:.1f} |")


if __name__ == "__main__":
    main()
