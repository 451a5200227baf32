"""Throughput of the studies (issue #14): prints a table.

- workspace in one process: the numpy fold (the reference) against the compiled fold
  (``_core.Model.fold_rows``) on 1 and 2 threads;
- workspace through Dask (a LocalCluster of 1 and 2 worker processes) against the anchor
  measured in the same process: ``fk_reduce`` direct (2 threads) folding the same voxel grid
  (counts and direction cells; the study also keeps the joint-limit margin, so the ratio is
  conservative), and plain ``fk_reduce`` with a trivial fold (the FK ceiling);
- a large study (``--big N``, e.g. 1e9): its time and the peak memory of the driver and its
  workers (resident set sizes summed, sampled every 0.2 s);
- the port study: candidate ports per second for a 1,000-point target region (after each
  worker's one-off sample set, whose time is reported apart).

Run: ``python benchmarks/bench_studies.py [--n 2**24] [--big 1e9 [--big-process]]``. The
machine is shared: compare the ratios, measured in one process, more than the absolute numbers.
"""

from __future__ import annotations

import argparse
import math
import os
import threading
import time

import numpy as np

import rcmarm
from rcmarm.kinematics.fast import fk_reduce
from rcmarm.study import Ellipsoid, ports, sphere_ports, workspace
from rcmarm.study.sampling import direction_cell, joint_indices, sample_bounds
from rcmarm.study.workspace import _approach_axis


class PeakRSS:
    """Peak of the summed resident set size [bytes] of this process and its descendants."""

    def __init__(self):
        import psutil

        self.me = psutil.Process(os.getpid())
        self.peak = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        import psutil

        while not self._stop.is_set():
            total = 0
            try:
                procs = [self.me, *self.me.children(recursive=True)]
                for p in procs:
                    try:
                        total += p.memory_info().rss
                    except psutil.Error:
                        pass
            except psutil.Error:
                pass
            self.peak = max(self.peak, total)
            time.sleep(0.2)

    def __enter__(self):
        self._t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join()


def anchor(robot, n: int, resolution: float, wmap) -> tuple[float, float]:
    """fk_reduce direct: (samples/s folding counts + cells, samples/s of a trivial fold)."""
    idx = joint_indices(robot, "rcm")
    lo, hi = sample_bounds(robot, idx)
    home = robot.home
    cols = list(idx)
    f = robot.arm.tip_frame
    origin, shape = wmap.origin, np.asarray(wmap.shape)
    nvox = int(np.prod(shape))
    approach = _approach_axis(robot, f)

    def sample(s, e):
        u = np.random.default_rng([0, s]).random((e - s, len(idx)))
        Q = np.tile(home, (e - s, 1))
        Q[:, cols] = lo + u * (hi - lo)
        return Q

    def fold(X):
        ijk = np.floor((X[:, :3, 3] - origin) / resolution).astype(np.int64)
        ok = np.all((ijk >= 0) & (ijk < shape), axis=1)
        ijk = ijk[ok]
        flat = (ijk[:, 0] * shape[1] + ijk[:, 1]) * shape[2] + ijk[:, 2]
        bits = np.left_shift(np.uint64(1),
                             direction_cell(X[ok, :3, :3] @ approach).astype(np.uint64))
        c = np.bincount(flat, minlength=nvox)
        cells = np.zeros(nvox, np.uint64)
        np.bitwise_or.at(cells, flat, bits)
        return c, cells

    def combine(a, b):
        return a[0] + b[0], a[1] | b[1]

    t = time.perf_counter()
    fk_reduce(robot, sample, f, fold, combine, n_configs=n, threads=2)
    fold_rate = n / (time.perf_counter() - t)
    t = time.perf_counter()
    fk_reduce(robot, sample, f, lambda X: float(X[:, 2, 3].max()), max, n_configs=n, threads=2)
    return fold_rate, n / (time.perf_counter() - t)


def sigma_rates(robot, n: int = 1 << 20, repeats: int = 3) -> tuple[float, float]:
    """Samples/s of a one-process, one-thread study with sigma_min per sample, the way it was
    computed until issue 22.7 (numpy's batched Jacobian + LAPACK SVD, folded by the kernel)
    and in the kernel (one-sided Jacobi in lanes), alternated; the best of ``repeats``."""
    import importlib

    from rcmarm.kinematics.fast import compiled_model
    from rcmarm.study.sampling import sigma_min

    ws = importlib.import_module("rcmarm.study.workspace")  # the module, not the function

    def numpy_sigma(robot, spec, Q, U, grids):  # the fold as it was: the SVD in numpy
        bounded = [k for k, i in enumerate(spec.idx)
                   if math.isfinite(robot.lower[i]) and math.isfinite(robot.upper[i])]
        sv = np.ascontiguousarray(sigma_min(robot, Q, spec.frame, spec.idx,
                                            spec.length_scale))
        return int(compiled_model(robot).fold_rows(
            Q, U, spec.frame, spec.origin, 1.0 / spec.resolution, spec.shape, spec.approach,
            ws._EDGE, bounded, grids.rec, sv, None))

    ws.FOLDS["numpy_sigma"] = numpy_sigma
    kw = dict(n=n, scheduler="process", threads=1, resolution=0.005, sampler="random",
              progress=False, sigma=True)
    best = {"numpy_sigma": 0.0, "compiled": 0.0}
    maps = {}
    try:
        for _ in range(repeats):
            for fold in best:
                t = time.perf_counter()
                maps[fold] = workspace(robot, fold=fold, **kw)
                best[fold] = max(best[fold], n / (time.perf_counter() - t))
    finally:
        del ws.FOLDS["numpy_sigma"]
    a, b = maps["numpy_sigma"], maps["compiled"]
    assert np.array_equal(a.count, b.count) and np.array_equal(a.cells, b.cells)
    print(f"sigma_min in the kernel vs numpy's SVD: max |difference| "
          f"{float(np.abs(a.sigma_min - b.sigma_min).max()):.2g}")
    return best["numpy_sigma"], best["compiled"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=float, default=2 ** 24, help="samples per workspace run")
    ap.add_argument("--big", type=float, default=0, help="also a study of this many samples")
    ap.add_argument("--big-process", action="store_true",
                    help="the big study also in one process (scheduler='process')")
    ap.add_argument("--ports", type=int, default=64, help="candidate ports")
    args = ap.parse_args()
    robot = rcmarm.load_robot()
    n = int(args.n)
    kw = dict(resolution=0.005, sampler="random", sigma=False, progress=False)
    rows = []
    w_single = workspace(robot, n=1 << 16, scheduler="process", **kw)  # warm-up
    single = {}
    for fold, th in (("numpy", 1), ("compiled", 1), ("compiled", 2)):
        t = time.perf_counter()
        workspace(robot, n=1 << 22, scheduler="process", fold=fold, threads=th, **kw)
        single[fold, th] = 2 ** 22 / (time.perf_counter() - t)
        rows.append((f"workspace, one process, 2^22 (sigma off), fold={fold}, {th} thread(s)",
                     single[fold, th]))
    fold_rate, fk_rate = anchor(robot, n, 0.005, w_single)
    rows.append((f"anchor: fk_reduce direct, 2 threads, same fold (counts + cells), N={n:.3g}",
                 fold_rate))
    rows.append((f"anchor: fk_reduce direct, 2 threads, trivial fold, N={n:.3g}", fk_rate))
    import logging

    import distributed

    rates = {}
    for w in (1, 2):
        t = time.perf_counter()
        with distributed.LocalCluster(n_workers=w, threads_per_worker=1,
                                      dashboard_address=None,
                                      silence_logs=logging.CRITICAL) as cluster:
            start = time.perf_counter() - t
            t = time.perf_counter()  # warm-up: the workers import rcmarm, build the model
            workspace(robot, n=w << 20, scheduler=cluster.scheduler_address, **kw)
            warm = time.perf_counter() - t
            t = time.perf_counter()
            workspace(robot, n=n, scheduler=cluster.scheduler_address, **kw)
            rates[w] = n / (time.perf_counter() - t)
        rows.append((f"workspace on Dask, {w} worker(s), N={n:.3g} (apart: cluster start "
                     f"{start:.1f} s, first blocks {warm:.1f} s)", rates[w]))
    t = time.perf_counter()
    workspace(robot, n=1 << 20, scheduler="process", resolution=0.005, sampler="sobol",
              progress=False)
    rows.append(("workspace, one process, 2^20, sobol, with sigma_min", 2 ** 20 /
                 (time.perf_counter() - t)))
    t = time.perf_counter()
    workspace(robot, n=1 << 20, scheduler="process", resolution=0.005, sampler="random",
              progress=False)
    sig_rate = 2 ** 20 / (time.perf_counter() - t)
    rows.append(("workspace, one process, 2^20, random, with sigma_min (2 threads)", sig_rate))
    sig_np, sig_c = sigma_rates(robot)
    rows.append(("workspace, one process, 2^20, random, sigma_min by numpy's SVD (until 22.7), "
                 "1 thread", sig_np))
    rows.append(("workspace, one process, 2^20, random, sigma_min in the kernel, 1 thread",
                 sig_c))
    print(f"{'case':<92} {'samples/s':>12}")
    for name, r in rows:
        print(f"{name:<92} {r / 1e6:>10.2f} M")
    print(f"Dask 2 workers / fk_reduce same fold: {rates[2] / fold_rate:.2f}; "
          f"Dask 2 workers / fk_reduce trivial fold: {rates[2] / fk_rate:.2f}; "
          f"2 workers / 1 worker: {rates[2] / rates[1]:.2f}")
    speedup = single["compiled", 1] / single["numpy", 1]
    print(f"one process, 1 thread: compiled / numpy fold {speedup:.2f}; "
          f"1 -> 2 threads {single['compiled', 2] / single['compiled', 1]:.2f}; "
          f"sigma on / off (2 threads) {sig_rate / single['compiled', 2]:.3f}; "
          f"sigma_min in the kernel / by numpy's SVD {sig_c / sig_np:.2f}")

    if args.big:
        nb = int(args.big)
        with PeakRSS() as mem:  # as a user runs it: cluster start and warm-up included
            t = time.perf_counter()
            m = workspace(robot, n=nb, workers=2, **kw)
            dt = time.perf_counter() - t
        print(f"big study: {nb:.3g} samples in {dt:.1f} s ({nb / dt / 1e6:.2f} M/s), peak RSS "
              f"(driver + workers) {mem.peak / 2**20:.0f} MB; {m.reachable.sum():,} voxels")
        if args.big_process:
            with PeakRSS() as mem:
                t = time.perf_counter()
                m = workspace(robot, n=nb, scheduler="process", **kw)
                dt = time.perf_counter() - t
            print(f"big study, one process (2 fold threads): {nb:.3g} samples in {dt:.1f} s "
                  f"({nb / dt / 1e6:.2f} M/s), peak RSS {mem.peak / 2**20:.0f} MB")

    # the port study
    c = robot.pose(robot.home, "rcm")[:3, 3] + [0, 0, -0.12]
    region = Ellipsoid(tuple(c), (0.03, 0.03, 0.02))
    rings = max(1, int(math.sqrt(args.ports)))
    P, N = sphere_ports(c, 0.10, math.radians(60), n_ring=max(1, (args.ports - 1) // rings),
                        n_rings=rings)
    K = len(P)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None,
                                  silence_logs=logging.CRITICAL) as cluster:
        for where in ("process", cluster.scheduler_address):
            pk = dict(n_targets=1000, n_samples=1 << 19, progress=False, scheduler=where,
                      ports_per_task=4)
            t = time.perf_counter()
            ports(robot, region, P[:4], N[:4], **pk)  # each worker's sample set, once
            t1 = time.perf_counter() - t
            t = time.perf_counter()
            ports(robot, region, P, N, **pk)
            dt = time.perf_counter() - t
            name = "one process" if where == "process" else "Dask, 2 workers"
            print(f"ports ({name}): {K} ports x 1000 targets, 2^19 samples: {dt:.2f} s = "
                  f"{K / dt:.1f} ports/s incl. the set-up solves (the sample set, once per "
                  f"worker: {t1:.2f} s)")


if __name__ == "__main__":
    main()
