"""The compiled task-priority step for several stacks, beside the default stack, in one process.

    python benchmarks/bench_stacks.py            # ~1 min
    python benchmarks/bench_stacks.py --quick    # ~15 s

Bundled Arm V1.0 (11 joints). For each stack, the compiled step (``rcmarm._core.StackStep``
from :func:`rcmarm.control.compiled.compile_stack`) is timed as a call from Python, in blocks of
calls interleaved with the other stacks (the median of the blocks' medians), at a moving state
(the end effector 1–2 cm and 0.2 rad from its target, no joint near a limit). Beside it:

- through ``TaskPriority.step`` (the controller's bookkeeping around the same C call);
- the numpy reference (``TaskPriority(backend="reference").step``);
- the distribution over a few thousand random *hard* steps (joints at and a hair inside their
  limits, saturated speeds, near-singular wrists, the RCM off its incision point): each state's
  cost (the fastest of 3 calls), its median, p99 and worst, and the worst single call (which
  includes the machine's scheduling jitter);
- the resolved-rates step (``ResolvedRates("spherical")``) for scale.

Prints a markdown table (docs/performance.md, "Any stack, compiled").
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np

import rcmarm
from rcmarm.control import ResolvedRates, TaskPriority
from rcmarm.control.compiled import compile_stack
from rcmarm.control.tasks import RcmStationary
from rcmarm.kinematics.so3 import exp_so3

STACKS = {
    "rcm, pose, limit_avoidance (default)": None,
    "rcm, position, posture": "rcm,position,posture",
    "rcm, pose, manipulability": "rcm,pose,manipulability",
    "rcm, position, orientation, posture": "rcm,position,orientation,posture",
    "rcm, pose, posture (3 joints)": {"tasks": ["rcm", "pose", {
        "type": "posture", "joints": ["Joint13", "Joint11", "Joint2"]}]},
    "rcm, pose, limit_avoidance, joint_limits (margin)":
        "rcm,pose,limit_avoidance,joint_limits:margin=0.02:gain=0.5",
}


def moving_state(robot):
    q = robot.home + 0.05
    X = robot.pose(q, robot.arm.eef_frame).copy()
    X[:3, 3] += [0.01, -0.008, 0.012]
    X[:3, :3] = exp_so3([0.1, -0.15, 0.1]) @ X[:3, :3]
    return q, X


def hard_states(robot, n: int, seed: int = 0):
    """(q, X, q0) with joints at and a hair inside their limits (the test's kind of state)."""
    rng = np.random.default_rng(seed)
    lo, hi, arm = robot.lower, robot.upper, robot.arm
    out = []
    for i in range(n):
        q = np.clip(robot.home + rng.uniform(-0.15, 0.15, robot.n)
                    * np.minimum(hi - lo, 2 * np.pi), lo, hi)
        for j in rng.choice(robot.n, size=rng.integers(1, 4), replace=False):
            h = 0.0 if rng.random() < 0.4 else 10 ** rng.uniform(-12, -6)
            q[j] = lo[j] + h if rng.random() < 0.5 else hi[j] - h
        if i % 7 == 3:
            q[[arm.pitch, *arm.wrist]] = rng.choice([0.0, 1e-4, 1e-2], size=1 + len(arm.wrist))
            q = np.clip(q, lo, hi)
        X = robot.pose(q, arm.eef_frame).copy()
        X[:3, 3] += rng.normal(size=3) * 0.05
        X[:3, :3] = exp_so3(rng.normal(size=3) * 0.8) @ X[:3, :3]
        q0 = q.copy()
        q0[list(arm.cartesian)] += rng.normal(size=len(arm.cartesian)) * 1e-3
        out.append((q, X, np.clip(q0, lo, hi)))
    return out


def block_us(fn, calls: int) -> float:
    t0 = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - t0) / calls * 1e6


def kernel_for(robot, ctrl: TaskPriority, q0):
    """The compiled step of ctrl's stack with the run's state at q0."""
    ctrl.reset(robot, q0)
    kern = compile_stack(robot, ctrl.tasks, ctrl.params, ctrl.solver)
    for k, t in enumerate(ctrl.tasks):
        kern.set_state(k, ctrl.incision_point if isinstance(t, RcmStationary) else None)
    return kern


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer rounds and hard states")
    args = ap.parse_args()
    rounds, calls, n_hard = (5, 300, 600) if args.quick else (11, 1000, 3000)

    robot = rcmarm.load_robot()
    q, X = moving_state(robot)
    kernels, ctrls, refs = {}, {}, {}
    for name, spec in STACKS.items():
        ctrl = TaskPriority.from_spec(spec, backend="fast")
        kernels[name] = kernel_for(robot, ctrl, q)
        ctrl.reset(robot, q)
        ctrls[name] = ctrl
        ref = TaskPriority.from_spec(spec, backend="reference")
        ref.reset(robot, q)
        refs[name] = ref
        a, b = kernels[name].step(q, X), ref.step(robot, q, X)
        assert a.status == b.status, (name, a.status, b.status)
        assert np.abs(a.q - b.q).max() < 1e-12, name

    rr = ResolvedRates("spherical")
    rr.step(robot, q, X)
    # interleaved blocks: every round times every stack once, in rotating order
    times: dict[str, list[float]] = {k: [] for k in [*STACKS, "rr"]}
    ctrl_times: dict[str, list[float]] = {k: [] for k in STACKS}
    names = list(STACKS)
    for r in range(rounds):
        order = names[r % len(names):] + names[:r % len(names)]
        for name in order:
            kern, ctrl = kernels[name], ctrls[name]
            times[name].append(block_us(lambda k=kern: k.step(q, X), calls))
            ctrl_times[name].append(block_us(lambda c=ctrl: c.step(robot, q, X), calls))
        times["rr"].append(block_us(lambda: rr.step(robot, q, X), calls))
    ref_us = {name: block_us(lambda r=refs[name]: r.step(robot, q, X), max(20, calls // 20))
              for name in names}

    # hard steps: every call timed on its own
    hard = hard_states(robot, n_hard)
    dist = {}
    for name, spec in STACKS.items():
        ctrl = TaskPriority.from_spec(spec, backend="fast")
        kern = compile_stack(robot, ctrl.tasks, ctrl.params, ctrl.solver)
        ts, raw = [], 0.0
        for qh, Xh, q0 in hard:
            ctrl.reset(robot, q0)
            kern.set_state(0, ctrl.incision_point)
            best = np.inf
            for _ in range(3):  # the state's own cost: the fastest of 3 (OS jitter aside)
                t0 = time.perf_counter_ns()
                kern.step(qh, Xh)
                dt = (time.perf_counter_ns() - t0) / 1e3
                best, raw = min(best, dt), max(raw, dt)
            ts.append(best)
        ts.sort()
        dist[name] = (statistics.median(ts), ts[int(0.99 * len(ts))], ts[-1], raw)

    med = {k: statistics.median(v) for k, v in times.items()}
    cmed = {k: statistics.median(v) for k, v in ctrl_times.items()}
    base = med[names[0]]
    print(f"# bench_stacks: {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, Python {platform.python_version()}, numpy {np.__version__}; "
          f"{rounds} rounds x {calls} calls, {n_hard} hard steps\n")
    print("| stack | compiled step [µs] | vs default | via TaskPriority.step [µs] | numpy "
          "reference [µs] | hard steps: median / p99 / worst [µs] | worst single call [µs] |")
    print("|---|---|---|---|---|---|---|")
    for name in names:
        m, p99, worst, raw = dist[name]
        print(f"| {name} | **{med[name]:.1f}** | {med[name] / base:.2f}× | {cmed[name]:.1f} | "
              f"{ref_us[name]:.0f} | {m:.1f} / {p99:.1f} / {worst:.0f} | {raw:.0f} |")
    print(f"\nresolved-rates step (`ResolvedRates(\"spherical\").step`): **{med['rr']:.2f} µs**")


if __name__ == "__main__":
    main()
