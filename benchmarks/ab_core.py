"""Two builds of the C core side by side: the same rcmarm calls timed in alternating processes.

    python benchmarks/ab_core.py --a /path/to/treeA/src --b /path/to/treeB/src [--rounds 8]

Each round runs this file once per tree (``--worker``, with ``PYTHONPATH`` set to that tree's
``src``), the order alternating, so both builds see the same machine load over the run. A
worker times each case in blocks of calls (the fastest block's mean) and prints JSON; the
driver prints, per case, the median (``--stat min``: the fastest) over the rounds for A and B
and the ratio B / A (< 1: B is faster). Cases (``--cases``, comma-separated; default all):
``fk`` and ``jacobian`` (end effector), ``rr_step`` (a resolved-rates step, spherical) and
``rr_step_cartesian5`` (converged), ``tp_step`` (a task-priority step of the default stack)
and ``tp_step_limit`` (the instrument roll at its limit), ``fk_batch_1e5`` and
``jac_batch_1e5`` (one thread) and ``fold_2^16`` (the workspace study's compiled fold, one
thread, sigma off).

The machine is shared: read the ratios, not the absolute times (docs/performance.md).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

EEF = "Link13"


def _blocks(fn, calls: int, blocks: int) -> float:
    """The fastest of ``blocks`` blocks: the mean time of one call in it [us] (the machine is
    shared: the other jobs only ever add time, so the fastest block is the least disturbed)."""
    fn()
    res = []
    for _ in range(blocks):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        res.append((time.perf_counter() - t0) / calls * 1e6)
    return min(res)


def worker() -> None:
    import numpy as np

    import rcmarm
    import rcmarm.study.workspace  # noqa: F401
    from rcmarm.control import ResolvedRates, TaskPriority
    from rcmarm.kinematics.fast import compiled_model
    from rcmarm.kinematics.so3 import exp_so3

    ws = sys.modules["rcmarm.study.workspace"]

    robot = rcmarm.load_robot()
    arm = robot.arm
    q = robot.home.copy()
    q[[5, 6, 7, 9]] = [0.3, 0.2, 0.05, 0.3]
    X_ref = robot.pose(q, EEF)
    X_ref[:3, 3] += [0.01, -0.02, 0.015]
    X_ref[:3, :3] = exp_so3([0.1, -0.2, 0.15]) @ X_ref[:3, :3]
    q_lim = q.copy()
    q_lim[arm.instrument_roll] = robot.upper[arm.instrument_roll]
    X_lim = robot.pose(q_lim, EEF)
    X_lim[:3, :3] = exp_so3([0.0, -0.2, 0.0]) @ X_lim[:3, :3]
    out: dict[str, float] = {}
    want = set(filter(None, os.environ.get("AB_CASES", "").split(",")))

    def on(case: str) -> bool:
        return not want or case in want

    if on("fk"):
        out["fk"] = _blocks(lambda: robot.pose(q, EEF), 2000, 15)
    if on("jacobian"):
        out["jacobian"] = _blocks(lambda: robot.jacobian(q, EEF), 2000, 15)
    for mode in ("spherical", "cartesian5"):
        key = "rr_step" if mode == "spherical" else "rr_step_cartesian5"
        if on(key):
            rr = ResolvedRates(mode)
            X_m = X_ref if mode == "spherical" else robot.pose(q, arm.rcm_frame)
            out[key] = _blocks(lambda rr=rr, X_m=X_m: rr.step(robot, q, X_m), 1000, 15)
    for key, qq, XX in (("tp_step", q, X_ref), ("tp_step_limit", q_lim, X_lim)):
        if on(key):
            tp = TaskPriority()
            tp.reset(robot, qq)
            out[key] = _blocks(lambda tp=tp, qq=qq, XX=XX: tp.step(robot, qq, XX), 500, 15)
    if not on("fk_batch_1e5") and not on("jac_batch_1e5") and not on("fold_2^16"):
        print(json.dumps(out))
        return
    rng = np.random.default_rng(0)
    Q = rng.uniform(robot.lower, robot.upper, (100_000, robot.n))
    cm = compiled_model(robot)
    f = robot.frame_id(EEF)
    oX, oJ = np.empty((len(Q), 4, 4)), np.empty((len(Q), 6, robot.n))
    if on("fk_batch_1e5"):
        out["fk_batch_1e5"] = _blocks(lambda: cm.fk_batch(Q, f, out=oX, threads=1), 1, 9) / 1e3
    if on("jac_batch_1e5"):
        out["jac_batch_1e5"] = _blocks(lambda: cm.jacobian_batch(Q, f, out=oJ, threads=1), 1,
                                       9) / 1e3
    if not on("fold_2^16"):
        print(json.dumps(out))
        return
    seen: list = []
    fold = ws.FOLDS["compiled"]

    def spy(robot_, spec, Q_, U, grids):
        if not seen:
            seen.append((robot_, spec, Q_, U, grids))
        return fold(robot_, spec, Q_, U, grids)

    ws.FOLDS["compiled"] = spy
    ws.workspace(robot, n=1 << 16, block=1 << 16, chunk=1 << 16, scheduler="process",
                 threads=1, sigma=False, progress=False)
    ws.FOLDS["compiled"] = fold
    r_, spec, Q_, U, grids = seen[0]
    out["fold_2^16"] = _blocks(lambda: fold(r_, spec, Q_, U, grids), 1, 9) / 1e3
    print(json.dumps(out))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a", help="tree A's src folder (the baseline)")
    ap.add_argument("--b", help="tree B's src folder")
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--cases", default="", help="comma-separated cases (default: all)")
    ap.add_argument("--stat", choices=("median", "min"), default="median",
                    help="over the rounds: the median, or the fastest (the least disturbed)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker()
        return
    res: dict[str, list[dict[str, float]]] = {"a": [], "b": []}
    for r in range(args.rounds):
        for side in ("ab" if r % 2 == 0 else "ba"):
            env = dict(os.environ, PYTHONPATH=getattr(args, side), AB_CASES=args.cases)
            p = subprocess.run([sys.executable, __file__, "--worker"], env=env, check=True,
                               capture_output=True, text=True)
            res[side].append(json.loads(p.stdout.strip().splitlines()[-1]))
        print(f"round {r + 1}/{args.rounds}", file=sys.stderr)
    units = {"fk_batch_1e5": "ms", "jac_batch_1e5": "ms", "fold_2^16": "ms"}
    print("| case | A | B | B / A |\n| --- | ---: | ---: | ---: |")
    stat = statistics.median if args.stat == "median" else min
    for case in res["a"][0]:
        a = stat(x[case] for x in res["a"])
        b = stat(x[case] for x in res["b"])
        u = units.get(case, "us")
        print(f"| {case} | {a:.2f} {u} | {b:.2f} {u} | {b / a:.3f} |")


if __name__ == "__main__":
    main()
