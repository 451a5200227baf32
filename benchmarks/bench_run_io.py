"""What writing and reading a run costs: the run folder as a unit, the readers' size checks,
the exports, a rerun.

    python benchmarks/bench_run_io.py            # a 20 s reach at 1 kHz, every step logged
    python benchmarks/bench_run_io.py --quick    # a 5 s one

One process, one run (the bundled arm, task priority: ~20k rows x 11 joints), each operation
timed in rotating order over rounds (medians). The anchors are the plain numpy calls the run
folder wraps: ``np.savez_compressed`` of the same arrays (what ``run.npz`` is) and ``np.load``
of it; the table gives each operation's time and its ratio to its anchor.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

import rcmarm
from rcmarm.control import ResolvedRatesParams, TaskPriority
from rcmarm.sim import simulate
from rcmarm.sim.log import _arrays, _npz_headers, save_run
from rcmarm.sim.recipe import compare_results, rerun
from rcmarm.sim.result import load_result


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    seconds = 5.0 if a.quick else 20.0
    rounds = 3 if a.quick else 5
    robot = rcmarm.load_robot()
    X = robot.pose(robot.home, robot.arm.eef_frame).copy()
    X[:3, 3] += [0.03, 0.02, -0.03]
    ctrl = TaskPriority(params=ResolvedRatesParams(v_max=0.05 * 5.0 / seconds / 2))
    t0 = time.perf_counter()
    res = simulate(robot, None, X, controller=ctrl, max_time=seconds)
    t_sim = time.perf_counter() - t0
    tmp = Path(tempfile.mkdtemp(prefix="rcmarm-bench-"))
    try:
        save_run(res, tmp / "run")
        arrays = _arrays(res)

        def anchor_save():
            with open(tmp / "plain.npz", "wb") as f:
                np.savez_compressed(f, **arrays)

        def anchor_load():
            with np.load(tmp / "plain.npz") as z:
                {k: z[k] for k in z.files}

        ops = {
            "np.savez_compressed (anchor)": anchor_save,
            "save_run (csv + npz + summary, folder as a unit)": lambda: save_run(res, tmp / "run"),
            "np.load (anchor)": anchor_load,
            "npz size checks alone (_npz_headers)": lambda: _npz_headers(tmp / "run" / "run.npz"),
            "SimResult.load (checks + load + build)": lambda: load_result(tmp / "run"),
            "export parquet": lambda: res.export(tmp / "log.parquet"),
            "export mat": lambda: res.export(tmp / "log.mat"),
            "export csv": lambda: res.export(tmp / "log.csv"),
        }
        times: dict[str, list[float]] = {k: [] for k in ops}
        names = list(ops)
        for r in range(rounds):
            for k in names[r % len(names):] + names[:r % len(names)]:
                t = time.perf_counter()
                ops[k]()
                times[k].append(time.perf_counter() - t)
        t = time.perf_counter()
        again = rerun(tmp / "run")
        t_rerun = time.perf_counter() - t
        assert compare_results(res, again) == {}
        med = {k: statistics.median(v) for k, v in times.items()}
        print(f"run: {len(res.t)} rows x {res.q.shape[1]} joints, task priority, "
              f"{res.status}; simulated in {t_sim * 1e3:.0f} ms; rerun (load, check hashes, "
              f"simulate, identical) {t_rerun * 1e3:.0f} ms")
        print(f"{'operation':<52}{'median':>10}{'vs anchor':>11}")
        anchors = {"save_run (csv + npz + summary, folder as a unit)":
                   "np.savez_compressed (anchor)",
                   "npz size checks alone (_npz_headers)": "np.load (anchor)",
                   "SimResult.load (checks + load + build)": "np.load (anchor)"}
        for k in names:
            ratio = f"{med[k] / med[anchors[k]]:.2f}x" if k in anchors else ""
            print(f"{k:<52}{med[k] * 1e3:>8.1f} ms{ratio:>11}")
        sizes = {p.name: p.stat().st_size for p in [*(tmp / "run").iterdir(),
                                                      tmp / "log.parquet", tmp / "log.mat"]}
        print("sizes: " + ", ".join(f"{k} {v / 1e6:.2f} MB" for k, v in sorted(sizes.items())))
    finally:
        shutil.rmtree(tmp)


if __name__ == "__main__":
    main()
