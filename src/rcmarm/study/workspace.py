"""Workspace maps: where the instrument tip reaches, and with what dexterity, as voxel grids.

:func:`workspace` samples the arm's joints (the RCM arm with the Cartesian set-up fixed, or
the Cartesian joints too) in reproducible blocks (:mod:`rcmarm.study.sampling`) and, chunk by
chunk, runs the C core's fused fold (``_core.Model.fold_rows``: the batched FK of the tip and
the per-sample voxel work, GIL released; :func:`_fold_numpy` is its readable reference, the
same grids bit for bit) into a voxel grid (base frame, cubic voxels of side ``resolution``
[m]):

- ``count`` (int64): samples whose tip fell in the voxel (reachability);
- ``cells`` (uint64): the approach directions seen, as a bit mask of 54 near-equal-area cells
  of the sphere (:func:`~rcmarm.study.sampling.direction_cell`); ``direction_fraction`` is
  the share of the sphere they cover, 0..1;
- ``sigma_min`` (float64): the best (largest) smallest singular value of the tip Jacobian
  over the sampled joints seen in the voxel (``sigma=True``);
- ``margin`` (float64): the best joint-limit margin seen (0 at a limit .. 0.5 mid-range).

Where ``count`` is 0 the other arrays are 0. Every block's partial grid is reduced exactly
(sums of integers, max, bitwise or), so the map is the same whatever the number of workers.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._version import __version__
from ..cluster import StudyError, run_tasks
from ..kinematics.fast import CHUNK, _windowed_map, compiled_model, default_threads
from ..robot import Robot
from .sampling import (
    _EDGE,
    BLOCK,
    N_CELLS,
    SAMPLERS,
    direction_cell,
    inward_axis,
    joint_indices,
    margin_from_unit,
    model_hash,
    popcount,
    sample_block,
    sample_block_u,
    sample_block_unit,
    sample_bounds,
    sigma_min,
    tip_frame,
)
from .store import read_store, write_store

__all__ = ["workspace", "WorkspaceMap", "load_workspace", "merge_workspaces", "MAX_VOXELS"]

#: The largest grid a study may hold (voxels): 5e7 voxels are 1.6 GB of arrays.
MAX_VOXELS = 50_000_000

#: The metadata that must match for two maps to be merged or a store resumed.
IDENTITY = ("kind", "model_hash", "frame", "joints", "q_fixed", "sampler", "seed", "block",
            "origin", "resolution", "shape", "sigma")


@dataclass
class WorkspaceMap:
    """A workspace map: voxel arrays of shape ``shape`` (nx, ny, nz), voxel (i, j, k) the cube
    ``origin + resolution * [i, j, k]`` .. ``+ resolution`` in the base frame [m].

    ``meta``: the study's metadata (model hash, frame, joints, sampler, seed, block, N, the
    blocks done, rcmarm version, ...). ``outside``: samples whose tip fell outside the grid.
    """

    count: NDArray[np.int64]
    cells: NDArray[np.uint64]
    sigma_min: NDArray[np.float64]
    margin: NDArray[np.float64]
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def origin(self) -> NDArray[np.float64]:
        return np.asarray(self.meta["origin"], dtype=float)

    @property
    def resolution(self) -> float:
        return float(self.meta["resolution"])

    @property
    def shape(self) -> tuple[int, int, int]:
        s = self.count.shape
        return (s[0], s[1], s[2])

    @property
    def n_samples(self) -> int:
        return int(self.meta["n_samples"])

    @property
    def outside(self) -> int:
        return int(self.meta.get("outside", 0))

    @property
    def blocks(self) -> dict[int, int]:
        """The blocks folded into the map: block index -> samples of it."""
        return {int(k): int(v) for k, v in self.meta.get("blocks", {}).items()}

    @property
    def direction_fraction(self) -> NDArray[np.float64]:
        """Share (0..1) of the 54 approach-direction cells seen in each voxel."""
        return popcount(self.cells) / N_CELLS

    @property
    def reachable(self) -> NDArray[np.bool_]:
        return self.count > 0

    def centers(self, index: ArrayLike) -> NDArray[np.float64]:
        """Centres [m] (k, 3) of the voxels with indices ``index`` (k, 3)."""
        return self.origin + (np.asarray(index, dtype=float) + 0.5) * self.resolution

    def voxel_of(self, points: ArrayLike) -> NDArray[np.int64]:
        """Voxel indices (k, 3) of points (k, 3) [m] (outside the grid: out of range)."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        return np.floor((p - self.origin) / self.resolution).astype(np.int64)

    def volume(self) -> float:
        """Volume [m³] of the reached voxels."""
        return float(self.reachable.sum()) * self.resolution ** 3

    def summary(self) -> dict[str, Any]:
        """The map in numbers (JSON-ready): samples and those outside the grid, voxels reached,
        volume [m³], resolution [m], grid shape and origin [m], the mean direction share of the
        reached voxels, the largest σ_min and joint-limit margin."""
        r = self.reachable
        return {
            "n_samples": self.n_samples, "outside": self.outside,
            "voxels_reached": int(r.sum()), "volume_m3": self.volume(),
            "resolution": self.resolution, "shape": list(self.shape),
            "origin": [float(v) for v in self.origin],
            "mean_direction_fraction": float(self.direction_fraction[r].mean()) if r.any()
            else 0.0,
            "max_sigma_min": float(self.sigma_min.max()) if r.any() else 0.0,
            "max_margin": float(self.margin.max()) if r.any() else 0.0,
        }

    def equal(self, other: WorkspaceMap) -> bool:
        """The same grid, bit for bit (the arrays and the blocks)."""
        return (self.shape == other.shape and self.blocks == other.blocks
                and all(np.array_equal(getattr(self, k), getattr(other, k))
                        for k in ("count", "cells", "sigma_min", "margin")))

    def merge(self, other: WorkspaceMap) -> WorkspaceMap:
        """The map of both studies' samples: the same study (model, joints, sampler, seed,
        grid) over disjoint blocks. StudyError otherwise."""
        for k in IDENTITY:
            if self.meta.get(k) != other.meta.get(k):
                raise StudyError(f"cannot merge workspace maps: their {k} differ "
                                 f"({self.meta.get(k)!r} vs {other.meta.get(k)!r})")
        both = set(self.blocks) & set(other.blocks)
        if both:
            raise StudyError(f"cannot merge workspace maps: both hold block(s) "
                             f"{sorted(both)[:5]} (the same samples would count twice)")
        meta = dict(self.meta)
        blocks = {**self.blocks, **other.blocks}
        meta["blocks"] = {str(k): v for k, v in sorted(blocks.items())}
        meta["n_samples"] = int(sum(blocks.values()))
        meta["outside"] = self.outside + other.outside
        return WorkspaceMap(self.count + other.count, self.cells | other.cells,
                            np.maximum(self.sigma_min, other.sigma_min),
                            np.maximum(self.margin, other.margin), meta)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the map as a Zarr store (a folder), whole or not at all."""
        arrays = {"count": self.count, "cells": self.cells, "sigma_min": self.sigma_min,
                  "margin": self.margin}
        return write_store(path, arrays, self.meta, chunks=(64, 64, 64))

    def __repr__(self) -> str:
        return (f"WorkspaceMap(shape={self.shape}, resolution={self.resolution:g}, "
                f"n_samples={self.n_samples}, voxels_reached={int(self.reachable.sum())})")


def load_workspace(path: str | os.PathLike) -> WorkspaceMap:
    """A map saved by :meth:`WorkspaceMap.save` (or by ``rcmarm workspace --out``)."""
    arrays, attrs = read_store(path)
    if attrs.get("kind") != "workspace":
        raise StudyError(f"{path} is not a workspace store (kind {attrs.get('kind')!r})")
    try:
        return WorkspaceMap(arrays["count"].astype(np.int64), arrays["cells"].astype(np.uint64),
                            arrays["sigma_min"].astype(float), arrays["margin"].astype(float),
                            attrs)
    except KeyError as e:
        raise StudyError(f"{path}: the workspace store lacks the array {e}") from None


def merge_workspaces(maps: Sequence[WorkspaceMap | str | os.PathLike]) -> WorkspaceMap:
    """Merge maps (or stores) of one study over disjoint blocks (:meth:`WorkspaceMap.merge`)."""
    loaded = [m if isinstance(m, WorkspaceMap) else load_workspace(m) for m in maps]
    if not loaded:
        raise StudyError("nothing to merge")
    out = loaded[0]
    for m in loaded[1:]:
        out = out.merge(m)
    return out


# ---------------------------------------------------------------- the chunk kernel
@dataclass(frozen=True)
class _Spec:
    """What every block needs (sent once to each worker with the robot)."""

    frame: int
    idx: tuple[int, ...]
    q_fixed: tuple[float, ...]
    sampler: str
    seed: int
    block: int
    origin: tuple[float, float, float]
    resolution: float
    shape: tuple[int, int, int]
    sigma: bool
    approach: tuple[float, float, float]  # the approach axis in the tip frame
    chunk: int
    threads: int = 1  # fold threads per block (the one-process path)
    fold: str = "compiled"  # a key of FOLDS


class _Grids:
    """A block's dense grids, one record of four 8-byte fields per voxel (flat, C order):
    ``rec`` (nvox, 4) int64 and the views ``count`` (int64), ``cells`` (uint64), ``margin``
    and ``sigma`` (float64) of its columns. The C fold updates a voxel's four fields in one
    cache line."""

    __slots__ = ("rec", "count", "cells", "margin", "sigma")

    def __init__(self, nvox: int):
        self.rec = np.zeros((nvox, 4), np.int64)
        self.count = self.rec[:, 0]
        self.cells = self.rec.view(np.uint64)[:, 1]
        self.margin = self.rec.view(np.float64)[:, 2]
        self.sigma = self.rec.view(np.float64)[:, 3]

    def merge(self, other: _Grids) -> None:
        """Fold another block's grids into these (exact: sum, or, max)."""
        np.add(self.count, other.count, out=self.count)
        np.bitwise_or(self.cells, other.cells, out=self.cells)
        np.maximum(self.margin, other.margin, out=self.margin)
        np.maximum(self.sigma, other.sigma, out=self.sigma)


def _grids(spec: _Spec) -> _Grids:
    """Empty grids of the spec's shape."""
    return _Grids(int(np.prod(spec.shape)))


def _fold_numpy(robot: Robot, spec: _Spec, Q: NDArray[np.float64] | None,
                U: NDArray[np.float64], grids: _Grids) -> int:
    """The readable reference of the fold (numpy): one chunk's samples Q (c, n) with their
    unit samples U (c, len(idx)) folded into the block's grids (:class:`_Grids`). Returns
    the samples whose tip fell outside the grid. :func:`_fold_compiled` is held to it bit
    for bit."""
    assert Q is not None, "the numpy fold needs Q"
    count, cells, margin, sig = grids.count, grids.cells, grids.margin, grids.sigma
    fm = compiled_model(robot)
    X = fm.fk_batch(Q, spec.frame, threads=1)
    ijk = np.floor((X[:, :3, 3] - np.asarray(spec.origin)) * (1.0 / spec.resolution)
                   ).astype(np.int64)
    sx, sy, sz = spec.shape
    inside = ((ijk[:, 0] >= 0) & (ijk[:, 0] < sx) & (ijk[:, 1] >= 0) & (ijk[:, 1] < sy)
              & (ijk[:, 2] >= 0) & (ijk[:, 2] < sz))
    every = bool(inside.all())
    if not every:
        ijk = ijk[inside]
    flat = (ijk[:, 0] * sy + ijk[:, 1]) * sz + ijk[:, 2]
    # the approach axis R a, as a sum of R's columns (a is often a unit axis: one column)
    d = np.zeros((len(X), 3))
    for k, ak in enumerate(spec.approach):
        if ak != 0.0:
            d += ak * X[:, :3, k]
    if not every:
        d = d[inside]
    bits = np.left_shift(np.uint64(1), direction_cell(d).astype(np.uint64))
    m = margin_from_unit(robot, U if every else U[inside], spec.idx)
    np.add.at(count, flat, 1)  # O(chunk), not O(voxels) as a bincount would be
    np.bitwise_or.at(cells, flat, bits)
    np.maximum.at(margin, flat, m)
    if spec.sigma:
        np.maximum.at(sig, flat, sigma_min(robot, Q if every else Q[inside], spec.frame,
                                           spec.idx))
    return int(len(X) - len(flat))


def _fold_compiled(robot: Robot, spec: _Spec, Q: NDArray[np.float64] | None,
                   U: NDArray[np.float64], grids: _Grids) -> int:
    """As :func:`_fold_numpy`, in the C core (``_core.Model.fold_rows``: the FK of the tip
    and the fold fused, one thread, GIL released). ``Q`` None: the kernel makes the
    configurations from U (no (c, n) array). σ_min per sample (``spec.sigma``) is computed
    there too: the tip's Jacobian over ``spec.idx`` and its smallest singular value by
    one-sided Jacobi, in lanes (to ~1e-15 σ_max of :func:`~rcmarm.study.sampling.sigma_min`'s
    LAPACK SVD, which the numpy fold uses)."""
    bounded = [k for k, i in enumerate(spec.idx)
               if math.isfinite(robot.lower[i]) and math.isfinite(robot.upper[i])]
    sampled = None
    if Q is None:  # the kernel makes Q from U (as sample_block_u does, bit for bit)
        lo, hi = sample_bounds(robot, spec.idx)
        sampled = (spec.idx, lo.tolist(), (hi - lo).tolist(), spec.q_fixed)
    sv = tuple(spec.idx) if spec.sigma else None  # the Jacobian's columns
    return int(compiled_model(robot).fold_rows(
        Q, U, spec.frame, spec.origin, 1.0 / spec.resolution, spec.shape, spec.approach,
        _EDGE, bounded, grids.rec, sv, sampled))


#: The folds: "compiled" (the default) and "numpy" (the reference).
FOLDS: dict[str, Callable[[Robot, _Spec, NDArray[np.float64] | None, NDArray[np.float64],
                           _Grids], int]] = {"compiled": _fold_compiled, "numpy": _fold_numpy}


def _workspace_block(shared: tuple[Robot, _Spec], task: tuple[int, int]):
    """Task: block ``b``'s first ``n`` samples -> the sparse partial grid (voxel indices and
    their count, cells, best σ_min, best margin) and the samples outside the grid.

    With ``spec.threads`` > 1 (the one-process path) the chunks are folded on that many
    threads, each into its own grids, reduced exactly at the end of the block."""
    robot, spec = shared
    b, n = task
    fold = FOLDS[spec.fold]
    chunks: Iterator[tuple[NDArray[np.float64] | None, NDArray[np.float64]]]
    if spec.fold == "compiled":  # no Q: the kernel makes it from U
        chunks = ((None, u) for u in sample_block_unit(robot, spec.idx, spec.sampler,
                                                       spec.seed, b, n, spec.chunk))
    else:
        chunks = sample_block_u(robot, spec.idx, np.asarray(spec.q_fixed), spec.sampler,
                                spec.seed, b, n, spec.chunk)
    if spec.threads <= 1:
        grids = _grids(spec)
        outside = 0
        for Q, U in chunks:
            outside += fold(robot, spec, Q, U, grids)
    else:
        local = threading.local()
        every: list[_Grids] = []
        lock = threading.Lock()

        def work(item) -> int:
            g = getattr(local, "grids", None)
            if g is None:
                g = local.grids = _grids(spec)
                with lock:
                    every.append(g)
            return fold(robot, spec, item[0], item[1], g)

        outside = sum(_windowed_map(work, chunks, spec.threads))
        grids = every[0]
        for g in every[1:]:
            grids.merge(g)
    nz = np.flatnonzero(grids.count)
    return (nz, grids.count[nz], grids.cells[nz], grids.sigma[nz], grids.margin[nz],
            outside)


# ---------------------------------------------------------------- the study
def _grid(robot: Robot, frame: int, idx: tuple[int, ...], q_fixed: NDArray[np.float64],
          resolution: float, bounds: ArrayLike | None):
    if not (isinstance(resolution, (int, float)) and math.isfinite(resolution)
            and resolution > 0):
        raise StudyError(f"resolution must be a finite length > 0 [m], got {resolution!r}")
    if bounds is None:
        # a pilot of random samples, its box grown by 10 % and a voxel, snapped to the grid
        Q = next(sample_block(robot, idx, q_fixed, "random", 12345, 0, 16384, 16384))
        p = compiled_model(robot).fk_batch(Q, frame, threads=1)[:, :3, 3]
        lo, hi = p.min(axis=0), p.max(axis=0)
        pad = 0.1 * (hi - lo) + resolution
        lo, hi = lo - pad, hi + pad
    else:
        b = np.asarray(bounds, dtype=float)
        if b.shape != (2, 3) or not np.all(np.isfinite(b)) or np.any(b[1] <= b[0]):
            raise StudyError("bounds must be [[xmin, ymin, zmin], [xmax, ymax, zmax]] [m], "
                             "finite, max > min")
        lo, hi = b[0], b[1]
    origin = np.floor(lo / resolution) * resolution
    shape = np.maximum(1, np.ceil((hi - origin) / resolution - 1e-9)).astype(int)
    if int(np.prod(shape)) > MAX_VOXELS:
        raise StudyError(f"a grid of {' x '.join(map(str, shape))} voxels exceeds "
                         f"{MAX_VOXELS:.0e}: use a coarser resolution or smaller bounds")
    return origin, shape


def _approach_axis(robot: Robot, frame: int) -> NDArray[np.float64]:
    """The instrument's direction into the body in the tip frame: the shaft's inward
    direction at home (so at wrist zero the approach axis is the shaft)."""
    arm = robot.arm
    assert arm is not None
    X = robot.fk(arm.home)
    u = X[arm.instrument_frame, :3, :3] @ inward_axis(robot)
    a = X[frame, :3, :3].T @ u
    a = a / np.linalg.norm(a)
    a[np.abs(a) < 1e-12] = 0.0  # rounding of an axis-aligned axis: one column of R, not three
    return a / np.linalg.norm(a)


def workspace(robot: Robot, *, n: int = 1 << 22, resolution: float = 0.005,
              bounds: ArrayLike | None = None, joints: str | Sequence[str] = "rcm",
              sampler: str = "random", seed: int = 0, q: ArrayLike | None = None,
              frame: str | int | None = None, sigma: bool = True, block: int = BLOCK,
              blocks: Sequence[int] | None = None, store: str | os.PathLike | None = None,
              checkpoint: float = 60.0, scheduler: str | None = None,
              workers: int | None = None, progress: bool | None = None,
              timeout: float = 60.0, chunk: int = CHUNK, threads: int | None = None,
              fold: str = "compiled") -> WorkspaceMap:
    """Sample the arm's joints and map where its tip reaches.

    Args:
        robot: an arm with an arm description.
        n: samples (configurations) in all, in blocks of ``block`` (a power of two).
        resolution: voxel side [m]. bounds: the grid's box ``[[x0, y0, z0], [x1, y1, z1]]``
            [m], base frame (default: from a pilot sample, grown by 10 %).
        joints: ``"rcm"`` (the RCM arm: roll, pitch, insertion, instrument roll, wrist; the
            Cartesian set-up fixed at ``q``), ``"all"`` (the Cartesian joints too) or names.
        sampler: ``"random"`` (default; the fastest) or ``"sobol"`` (scrambled Sobol
            blocks: a more even cover for small studies, about 10x the sampling cost);
            seed: the study's seed.
        q: the joints not sampled (default: home). frame: the frame mapped (default: tip).
        sigma: also the best σ_min per voxel (a Jacobian and a one-sided Jacobi SVD per
            sample in the kernel: about 3× the cost of the FK; off for the largest studies).
        blocks: run only these blocks of the study (e.g. one machine's share, merged later
            with :func:`merge_workspaces`); default all ``ceil(n / block)``.
        store: a Zarr folder: the map is written there (whole, every ``checkpoint`` seconds
            and at the end); a store of the same study already there is resumed (its blocks
            are not run again).
        scheduler, workers, progress, timeout: see :func:`rcmarm.cluster.run_tasks`.
        threads: fold threads per block with ``scheduler="process"`` (default: the CPUs this
            process may use); on Dask each worker process folds on one thread.
        fold: ``"compiled"`` (default: the C core's fused FK + fold) or ``"numpy"`` (the
            readable reference; the same map bit for bit, ~3x slower).

    Returns:
        The :class:`WorkspaceMap` (base frame).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise StudyError(f"n must be a whole number of samples >= 1, got {n!r}")
    if isinstance(block, bool) or not isinstance(block, (int, np.integer)) or block < 1 \
            or block & (block - 1):
        raise StudyError(f"block must be a power of two, got {block!r}")
    if sampler not in SAMPLERS:
        raise StudyError(f"unknown sampler {sampler!r}; valid: {', '.join(SAMPLERS)}")
    if fold not in FOLDS:
        raise StudyError(f"unknown fold {fold!r}; valid: {', '.join(FOLDS)}")
    if threads is not None and (isinstance(threads, bool)
                                or not isinstance(threads, (int, np.integer)) or threads < 1):
        raise StudyError(f"threads must be a whole number >= 1, got {threads!r}")
    n_threads = 1 if scheduler != "process" else (default_threads() if threads is None
                                                  else int(threads))
    f = tip_frame(robot, frame)
    idx = joint_indices(robot, joints)
    q_fixed = robot.home if q is None else robot.check_q(q)
    if not robot.within_limits(q_fixed, 1e-9):
        raise StudyError("q (the joints not sampled) is outside the joint limits")
    origin, shape = _grid(robot, f, idx, q_fixed, float(resolution), bounds)
    n, block = int(n), int(block)
    n_blocks = -(-n // block)
    want = list(range(n_blocks)) if blocks is None else sorted({int(b) for b in blocks})
    if any(b < 0 or b >= n_blocks for b in want):
        raise StudyError(f"blocks must lie in 0..{n_blocks - 1}")
    sizes = {b: min(block, n - b * block) for b in want}
    meta: dict[str, Any] = {
        "kind": "workspace", "model_hash": model_hash(robot), "robot": robot.name,
        "frame": robot.frame_names[f], "joints": [robot.actuated_joint_names[i] for i in idx],
        "q_fixed": [float(v) for v in q_fixed], "sampler": sampler, "seed": int(seed),
        "block": block, "origin": [float(v) for v in origin], "resolution": float(resolution),
        "shape": [int(v) for v in shape], "sigma": bool(sigma), "rcmarm_version": __version__,
        "frame_of_grid": "base", "units": "m",
        "rcm_point": [float(v) for v in robot.pose(q_fixed, robot.arm.rcm_frame)[:3, 3]],  # type: ignore[union-attr]
    }
    nvox = int(np.prod(shape))
    wmap = WorkspaceMap(np.zeros(shape, np.int64), np.zeros(shape, np.uint64),
                        np.zeros(shape), np.zeros(shape),
                        {**meta, "blocks": {}, "n_samples": 0, "outside": 0})
    if store is not None and Path(store).exists():
        old = load_workspace(store)
        for k in IDENTITY:
            if old.meta.get(k) != meta.get(k):
                raise StudyError(f"the store {store} holds another study (its {k} is "
                                 f"{old.meta.get(k)!r}, this study's {meta.get(k)!r}); "
                                 "choose another --out or remove it")
        for b, nb in old.blocks.items():
            if b in sizes and nb != sizes[b]:
                raise StudyError(f"the store {store} holds block {b} with {nb} samples, this "
                                 f"study needs {sizes[b]}: extend a study by whole blocks")
        wmap = old
    done = wmap.blocks
    tasks = [(b, sizes[b]) for b in want if b not in done]
    spec = _Spec(f, idx, tuple(float(v) for v in q_fixed), sampler, int(seed), block,
                 (float(origin[0]), float(origin[1]), float(origin[2])), float(resolution),
                 (int(shape[0]), int(shape[1]), int(shape[2])), bool(sigma),
                 tuple(float(v) for v in _approach_axis(robot, f)),  # type: ignore[arg-type]
                 int(chunk), n_threads, fold)
    count, cells = wmap.count.reshape(nvox), wmap.cells.reshape(nvox)
    sig, margin = wmap.sigma_min.reshape(nvox), wmap.margin.reshape(nvox)
    blocks_done = dict(done)
    state = {"outside": wmap.outside, "saved": time.monotonic()}

    def current() -> WorkspaceMap:
        m = dict(wmap.meta)
        m["blocks"] = {str(k): v for k, v in sorted(blocks_done.items())}
        m["n_samples"] = int(sum(blocks_done.values()))
        m["outside"] = int(state["outside"])
        return WorkspaceMap(wmap.count, wmap.cells, wmap.sigma_min, wmap.margin, m)

    def on_result(i: int, r) -> None:
        nz, c, bits, s, mg, out = r
        count[nz] += c
        cells[nz] |= bits
        np.maximum(sig[nz], s, out=s)
        sig[nz] = s
        np.maximum(margin[nz], mg, out=mg)
        margin[nz] = mg
        state["outside"] += out
        b, nb = tasks[i]
        blocks_done[b] = nb
        if store is not None and time.monotonic() - state["saved"] > checkpoint:
            current().save(store)
            state["saved"] = time.monotonic()

    run_tasks(_workspace_block, (robot, spec), tasks, on_result, scheduler=scheduler,
              workers=workers, progress=progress, description="workspace",
              timeout=timeout)
    result = current()
    if store is not None:
        result.save(store)
    return result
