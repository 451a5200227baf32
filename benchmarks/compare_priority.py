"""Task-priority algorithms compared on the same reachable targets (docs/control.md).

    python benchmarks/compare_priority.py [--targets 200] [--seed 0] [--algorithms sns,hqp]

Every algorithm runs the default stack (1 RCM stationary, 2 end-effector pose, 3 joint-limit
avoidance; joint limits as hard bounds) with the full arm (11 joints) and the default
ResolvedRatesParams, from the same starts to the same targets:

- ``near home``: the start is home with the Cartesian set-up perturbed (each Cartesian joint
  by up to ±10 % of its range); the target is the end-effector pose (FK) of the start with the
  spherical joints (roll, pitch, insertion, instrument roll, wrist) moved by up to ±10 % of
  their range (2π for a wider one). Start and target share the RCM point, so the target is
  reachable with the RCM held.
- ``at a limit``: as above, but the roll or the pitch joint starts 0.2 % of its range inside
  a limit, and the target is the pose of a configuration with that joint 10 % of its range
  *beyond* the limit: reachable within the limits only through the redundancy (the RCM-fixed
  self-motion of the Cartesian joints, roll and pitch), with the joint pressed against its
  limit.

Prints Markdown tables: share reached (within p_eps/θ_eps in 6 s of simulated time; a run
whose error does not fall for 0.5 s has stalled), median
steps of the reached, worst RCM drift over every step, worst joint-limit margin over every
step (negative = a limit exceeded), median time per control step.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import rcmarm
from rcmarm.control import PRIORITY_SOLVERS, ResolvedRates, TaskPriority

MAX_STEPS = 6000
STALL_STEPS = 500  # a run that does not reduce its error for 0.5 s has stalled
INSIDE, BEYOND = 0.002, 0.1  # 'at a limit': start inside, target beyond (share of range)


def make_targets(robot: rcmarm.Robot, n: int, seed: int, frac: float = 0.1,
                 at_limit: bool = False) -> list[tuple[np.ndarray, np.ndarray]]:
    """(q0 (n_joints,), X_target (4, 4)) pairs with a common RCM point (see the docstring)."""
    arm = robot.arm
    rng = np.random.default_rng(seed)
    span = np.minimum(robot.upper - robot.lower, 2 * np.pi)
    cart, sph = list(arm.cartesian), list(arm.spherical)
    out = []
    for _ in range(n):
        q0 = robot.home.copy()
        q0[cart] += rng.uniform(-frac, frac, len(cart)) * span[cart]
        qt = q0.copy()
        qt[sph] += rng.uniform(-frac, frac, len(sph)) * span[sph]
        qt = np.clip(qt, robot.lower, robot.upper)
        if at_limit:  # roll or pitch: their values change along the RCM-fixed self-motion
            j = int(rng.choice([arm.roll, arm.pitch]))
            sign = 1.0 if rng.integers(2) else -1.0
            lim = robot.upper[j] if sign > 0 else robot.lower[j]
            q0[j] = lim - sign * INSIDE * span[j]  # inside, near the limit
            qt[j] = lim + sign * BEYOND * span[j]  # beyond it: reachable only by the redundancy
        out.append((q0, robot.pose(qt, arm.eef_frame)))
    return out


def run(robot: rcmarm.Robot, ctrl, q0: np.ndarray, X: np.ndarray) -> dict:
    """Step ``ctrl`` from q0 toward X until converged (or MAX_STEPS); statistics."""
    arm = robot.arm
    if hasattr(ctrl, "reset"):
        ctrl.reset(robot, q0)
    q = q0.copy()
    Q = [q]
    times = []
    reached = False
    best, best_k = np.inf, 0
    prm = ctrl.params
    for k in range(MAX_STEPS):
        t0 = time.perf_counter()
        st = ctrl.step(robot, q, X)
        times.append(time.perf_counter() - t0)
        if st.status == "converged":
            reached = True
            break
        err = st.position_error / prm.p_eps + st.orientation_error / prm.theta_eps
        if err < 0.999 * best:
            best, best_k = err, k
        elif k - best_k > STALL_STEPS:  # no progress (as simulate's stall window)
            break
        q = st.q
        Q.append(q)
    Q = np.array(Q)
    p = robot.fk_batch(Q, arm.rcm_frame)[:, :3, 3]
    return {"reached": reached, "steps": len(Q) - 1,
            "drift": float(np.linalg.norm(p - p[0], axis=1).max()),
            "margin": float(np.minimum(Q - robot.lower, robot.upper - Q).min()),
            "times": times}


HEADER = ["| algorithm | reached | median steps | worst RCM drift [mm] | "
          "worst joint-limit margin | time per step [µs, median] |",
          "|---|---|---|---|---|---|"]


def table(robot: rcmarm.Robot, cases, algorithms) -> list[str]:
    """One Markdown row per algorithm (printed as it is done)."""
    rows = []
    for name in algorithms:
        ctrl = ResolvedRates("full") if name == "rr_full" else TaskPriority(algorithm=name)
        rs = [run(robot, ctrl, q0, X) for q0, X in cases]
        ok = [r for r in rs if r.get("reached")]
        times = np.concatenate([r["times"] for r in rs])
        label = "resolved rates, full mode (no RCM task)" if name == "rr_full" else name
        rows.append(
            f"| {label} | {len(ok)}/{len(rs)} ({100 * len(ok) / len(rs):.1f} %) | "
            f"{int(np.median([r['steps'] for r in ok])) if ok else '-'} | "
            f"{max(r['drift'] for r in rs) * 1e3:.3g} | "
            f"{min(r['margin'] for r in rs):.3g} | {np.median(times) * 1e6:.0f} |")
        print(rows[-1], flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--algorithms", default=",".join(PRIORITY_SOLVERS) + ",rr_full")
    ap.add_argument("--sets", default="near_home,at_limit")
    args = ap.parse_args()
    robot = rcmarm.load_robot()
    algos = [a.strip() for a in args.algorithms.split(",") if a.strip()]
    for s in args.sets.split(","):
        cases = make_targets(robot, args.targets, args.seed, at_limit=(s == "at_limit"))
        print(f"\n{args.targets} targets '{s}', model {robot.name}, seed {args.seed}\n",
              flush=True)
        print("\n".join(HEADER), flush=True)
        table(robot, cases, algos)


if __name__ == "__main__":
    main()
