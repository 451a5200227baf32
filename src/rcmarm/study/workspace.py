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
- ``sigma_min`` (float64): the best (largest) smallest singular value of the tip's
  normalized Jacobian over the sampled joints seen in the voxel (``sigma=True``):
  dimensionless, rows [v / L; ω] with the characteristic length L (``length_scale``; default
  the insertion joint's travel, :func:`~rcmarm.study.sampling.default_length_scale`);
- ``margin`` (float64): the best joint-limit margin seen (0 at a limit .. 0.5 mid-range).

Where ``count`` is 0 the other arrays are 0. Every block's partial grid is reduced exactly
(sums of integers, max, bitwise or), so the map is the same whatever the number of workers.

The map also keeps the count, cells and σ_min of each half of the sample (``halves``: each
block's first half and the rest, :func:`~rcmarm.study.sampling.half_split`), from which
:meth:`WorkspaceMap.convergence` estimates how converged its numbers are.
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
from ..outdir import signals_deferred
from ..robot import Robot
from .sampling import (
    _EDGE,
    BLOCK,
    N_CELLS,
    SAMPLERS,
    check_length_scale,
    convergence,
    direction_cell,
    half_split,
    inward_axis,
    jacobian_weights,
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

__all__ = ["workspace", "WorkspaceMap", "load_workspace", "merge_workspaces", "MAX_VOXELS",
           "MAX_SAMPLES", "MAX_BLOCKS", "MAX_BLOCK"]

#: The largest grid a study may hold (voxels): 5e7 voxels are 1.6 GB of arrays.
MAX_VOXELS = 50_000_000
#: The most samples a study may draw: 2^40 (1.1e12; days of computing on a cluster).
MAX_SAMPLES = 1 << 40
#: The most blocks of a study (its task list, and its record in the store).
MAX_BLOCKS = 1 << 20
#: The largest block (samples per task).
MAX_BLOCK = 1 << 30

#: The metadata that must match for two maps to be merged or a store resumed.
IDENTITY = ("kind", "model_hash", "frame", "joints", "q_fixed", "sampler", "seed", "block",
            "origin", "resolution", "shape", "sigma", "length_scale")

#: The per-half arrays of a map (:attr:`WorkspaceMap.halves`): half b's count is
#: ``count - count_a``.
HALVES = ("count_a", "cells_a", "cells_b", "sigma_min_a", "sigma_min_b")


def _half_dtype(name: str) -> type:
    """The dtype of the half array ``name`` (that of the map's array it halves)."""
    return np.int64 if name == "count_a" else np.uint64 if name.startswith("cells") else float


#: The map's statistics that :meth:`WorkspaceMap.convergence` estimates.
CONVERGENCE_STATS = ("voxels_reached", "mean_direction_fraction", "mean_sigma_min")


@dataclass
class WorkspaceMap:
    """A workspace map: voxel arrays of shape ``shape`` (nx, ny, nz), voxel (i, j, k) the cube
    ``origin + resolution * [i, j, k]`` .. ``+ resolution`` in the base frame [m].

    ``meta``: the study's metadata (model hash, frame, joints, sampler, seed, block, N, the
    blocks done, the length scale L of σ_min, rcmarm version, ...). ``outside``: samples
    whose tip fell outside the grid. ``halves``: the arrays of :data:`HALVES`, the count,
    cells and σ_min of each half of the sample (:meth:`convergence`).
    """

    count: NDArray[np.int64]
    cells: NDArray[np.uint64]
    sigma_min: NDArray[np.float64]
    margin: NDArray[np.float64]
    meta: dict[str, Any] = field(default_factory=dict)
    halves: dict[str, NDArray[Any]] = field(default_factory=dict)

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

    @property
    def length_scale(self) -> float:
        """The characteristic length L [m] of σ_min (rows [v / L; ω])."""
        return float(self.meta["length_scale"])

    def _stats(self, count: NDArray[np.int64], cells: NDArray[np.uint64],
               sig: NDArray[np.float64]) -> dict[str, float]:
        """:data:`CONVERGENCE_STATS` of one sample's arrays."""
        r = count > 0
        any_r = bool(r.any())
        return {"voxels_reached": float(r.sum()),
                "mean_direction_fraction": float((popcount(cells[r]) / N_CELLS).mean())
                if any_r else 0.0,
                "mean_sigma_min": float(sig[r].mean()) if any_r else 0.0}

    def convergence(self) -> dict[str, Any]:
        """How converged the map's numbers are (:func:`~rcmarm.study.sampling.convergence`,
        the port study's estimate): for each of :data:`CONVERGENCE_STATS` (the voxels reached,
        the mean direction share and the mean best σ_min of the reached voxels) its value over
        the whole sample and over each half (``half_a``: each block's first half,
        ``half_b``: the rest), ``gain`` (value - the halves' mean: what the last doubling of
        samples added) and ``spread`` (abs(half a - half b)). ``n_half``: the samples of
        each half."""
        h = self.halves
        full = self._stats(self.count, self.cells, self.sigma_min)
        a = self._stats(h["count_a"], h["cells_a"], h["sigma_min_a"])
        b = self._stats(self.count - h["count_a"], h["cells_b"], h["sigma_min_b"])
        n_a = sum(half_split(nb) for nb in self.blocks.values())
        out: dict[str, Any] = {"n_half": [n_a, self.n_samples - n_a]}
        for k in CONVERGENCE_STATS:
            if k == "mean_sigma_min" and not self.meta.get("sigma"):
                continue
            out[k] = {"value": full[k], "half_a": a[k], "half_b": b[k],
                      **convergence(full[k], a[k], b[k])}
        return out

    def summary(self) -> dict[str, Any]:
        """The map in numbers (JSON-ready): samples and those outside the grid, voxels reached,
        volume [m³], resolution [m], grid shape and origin [m], the mean direction share of the
        reached voxels, the mean and largest σ_min (dimensionless) and its length scale L [m],
        the largest joint-limit margin, and the convergence estimate (:meth:`convergence`)."""
        r = self.reachable
        return {
            "n_samples": self.n_samples, "outside": self.outside,
            "voxels_reached": int(r.sum()), "volume_m3": self.volume(),
            "resolution": self.resolution, "shape": list(self.shape),
            "origin": [float(v) for v in self.origin],
            "mean_direction_fraction": float(self.direction_fraction[r].mean()) if r.any()
            else 0.0,
            "mean_sigma_min": float(self.sigma_min[r].mean()) if r.any() else 0.0,
            "max_sigma_min": float(self.sigma_min.max()) if r.any() else 0.0,
            "length_scale": self.length_scale,
            "max_margin": float(self.margin.max()) if r.any() else 0.0,
            "convergence": self.convergence(),
        }

    def equal(self, other: WorkspaceMap) -> bool:
        """The same grid, bit for bit (the arrays and the blocks)."""
        return (self.shape == other.shape and self.blocks == other.blocks
                and all(np.array_equal(getattr(self, k), getattr(other, k))
                        for k in ("count", "cells", "sigma_min", "margin"))
                and all(k in self.halves and k in other.halves
                        and np.array_equal(self.halves[k], other.halves[k]) for k in HALVES))

    def check(self, where: str = "workspace map") -> None:
        """Check the map's sample counts: every block's samples a whole number from 1 to
        ``block``, only the last block of a study short, ``n_samples`` their sum, and
        ``count.sum() + outside == n_samples`` (each sample counted once, in a voxel or
        outside). StoreIntegrityError naming what does not add up."""
        from ..exceptions import StoreIntegrityError

        try:
            raw = self.meta.get("blocks", {})
            blocks = {int(k): int(v) for k, v in raw.items()}
            n, outside, block = (int(self.meta["n_samples"]), int(self.meta.get("outside", 0)),
                                 int(self.meta["block"]))
        except (TypeError, ValueError, KeyError, AttributeError) as e:
            raise StoreIntegrityError(f"{where}: malformed blocks, n_samples, outside or "
                                      f"block ({e})", "blocks") from None
        for b, nb in sorted(blocks.items()):
            if b < 0 or not 1 <= nb <= block:
                raise StoreIntegrityError(f"{where}: block {b} claims {nb} samples (a block "
                                          f"holds 1..{block}); refused", f"block {b}")
        if n != sum(blocks.values()):
            raise StoreIntegrityError(f"{where}: n_samples is {n}, its blocks hold "
                                      f"{sum(blocks.values())}; refused", "n_samples")
        held = int(self.count.sum())
        if held + outside != n:
            raise StoreIntegrityError(f"{where}: the grid holds {held} samples and {outside} "
                                      f"fell outside, {held + outside} in all, but the map "
                                      f"claims n_samples = {n}; refused", "count")
        h = self.halves
        if set(h) != set(HALVES) or any(v.shape != self.count.shape for v in h.values()):
            raise StoreIntegrityError(f"{where}: the halves' arrays are missing or of another "
                                      "shape; refused", "halves")
        # the whole map is the union of its halves (exact: sum, or, max)
        if not (np.all(h["count_a"] >= 0) and np.all(h["count_a"] <= self.count)
                and np.array_equal(h["cells_a"] | h["cells_b"], self.cells)
                and np.array_equal(np.maximum(h["sigma_min_a"], h["sigma_min_b"]),
                                   self.sigma_min)):
            raise StoreIntegrityError(f"{where}: the halves' count, cells or sigma_min do not "
                                      "add up to the map's; refused", "halves")

    def merge(self, other: WorkspaceMap) -> WorkspaceMap:
        """The map of both studies' samples: the same study (model, joints, sampler, seed,
        grid) over disjoint blocks. StudyError otherwise."""
        self.check()
        other.check()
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
        h, g = self.halves, other.halves
        halves = {"count_a": h["count_a"] + g["count_a"], "cells_a": h["cells_a"] | g["cells_a"],
                  "cells_b": h["cells_b"] | g["cells_b"],
                  "sigma_min_a": np.maximum(h["sigma_min_a"], g["sigma_min_a"]),
                  "sigma_min_b": np.maximum(h["sigma_min_b"], g["sigma_min_b"])}
        return WorkspaceMap(self.count + other.count, self.cells | other.cells,
                            np.maximum(self.sigma_min, other.sigma_min),
                            np.maximum(self.margin, other.margin), meta, halves)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the map as a Zarr store (a folder), whole or not at all."""
        arrays = {"count": self.count, "cells": self.cells, "sigma_min": self.sigma_min,
                  "margin": self.margin, **self.halves}
        return write_store(path, arrays, self.meta, chunks=(64, 64, 64))

    def __repr__(self) -> str:
        return (f"WorkspaceMap(shape={self.shape}, resolution={self.resolution:g}, "
                f"n_samples={self.n_samples}, voxels_reached={int(self.reachable.sum())})")


def load_workspace(path: str | os.PathLike) -> WorkspaceMap:
    """A map saved by :meth:`WorkspaceMap.save` (or by ``rcmarm workspace --out``)."""
    arrays, attrs = read_store(path)
    if attrs.get("kind") != "workspace":
        raise StudyError(f"{path} is not a workspace store (kind {attrs.get('kind')!r})")
    if "length_scale" not in attrs or any(k not in arrays for k in HALVES):
        raise StudyError(f"{path}: a workspace store of an rcmarm before the unit-consistent "
                         "sigma_min and the halves' convergence estimate: run the study again")
    try:
        halves: dict[str, NDArray[Any]] = {k: arrays[k].astype(_half_dtype(k)) for k in HALVES}
        wmap = WorkspaceMap(arrays["count"].astype(np.int64), arrays["cells"].astype(np.uint64),
                            arrays["sigma_min"].astype(float), arrays["margin"].astype(float),
                            attrs, halves)
    except KeyError as e:
        raise StudyError(f"{path}: the workspace store lacks the array {e}") from None
    wmap.check(str(path))
    return wmap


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
    length_scale: float = 1.0  # L [m] of σ_min's normalized Jacobian (jacobian_weights)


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
                                           spec.idx, spec.length_scale))
    return int(len(X) - len(flat))


def _fold_compiled(robot: Robot, spec: _Spec, Q: NDArray[np.float64] | None,
                   U: NDArray[np.float64], grids: _Grids) -> int:
    """As :func:`_fold_numpy`, in the C core (``_core.Model.fold_rows``: the FK of the tip
    and the fold fused, one thread, GIL released). ``Q`` None: the kernel makes the
    configurations from U (no (c, n) array). σ_min per sample (``spec.sigma``) is computed
    there too: the tip's normalized Jacobian over ``spec.idx`` (:func:`jacobian_weights`)
    and its smallest singular value by one-sided Jacobi, in lanes (to ~1e-15 σ_max of
    :func:`~rcmarm.study.sampling.sigma_min`'s LAPACK SVD, which the numpy fold uses)."""
    bounded = [k for k, i in enumerate(spec.idx)
               if math.isfinite(robot.lower[i]) and math.isfinite(robot.upper[i])]
    sampled = None
    if Q is None:  # the kernel makes Q from U (as sample_block_u does, bit for bit)
        lo, hi = sample_bounds(robot, spec.idx)
        sampled = (spec.idx, lo.tolist(), (hi - lo).tolist(), spec.q_fixed)
    sv = ((tuple(spec.idx), *jacobian_weights(robot, spec.idx, spec.length_scale))
          if spec.sigma else None)  # the Jacobian's columns and their weights
    return int(compiled_model(robot).fold_rows(
        Q, U, spec.frame, spec.origin, 1.0 / spec.resolution, spec.shape, spec.approach,
        _EDGE, bounded, grids.rec, sv, sampled))


#: The folds: "compiled" (the default) and "numpy" (the reference).
FOLDS: dict[str, Callable[[Robot, _Spec, NDArray[np.float64] | None, NDArray[np.float64],
                           _Grids], int]] = {"compiled": _fold_compiled, "numpy": _fold_numpy}


def _halved(chunks: Iterator[tuple[NDArray[np.float64] | None, NDArray[np.float64]]],
            n: int) -> Iterator[tuple[NDArray[np.float64] | None, NDArray[np.float64], int]]:
    """A block's chunks (Q, U) of its ``n`` samples, each with its half (0: the block's first
    :func:`half_split` samples, 1: the rest); the chunk across the boundary split in two."""
    h, s = half_split(n), 0
    for Q, U in chunks:
        c = U.shape[0]
        if s + c <= h or s >= h:
            yield Q, U, 0 if s + c <= h else 1
        else:
            k = h - s
            yield (None if Q is None else Q[:k]), U[:k], 0
            yield (None if Q is None else Q[k:]), U[k:], 1
        s += c


def _workspace_block(shared: tuple[Robot, _Spec], task: tuple[int, int]):
    """Task: block ``b``'s first ``n`` samples -> the sparse partial grids of its two halves
    (voxel indices; each half's count, cells and best σ_min; the best margin) and the samples
    outside the grid.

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
        grids = (_grids(spec), _grids(spec))
        outside = 0
        for Q, U, half in _halved(chunks, n):
            outside += fold(robot, spec, Q, U, grids[half])
    else:
        local = threading.local()
        every: list[tuple[_Grids, _Grids]] = []
        lock = threading.Lock()

        def work(item) -> int:
            g = getattr(local, "grids", None)
            if g is None:
                g = local.grids = (_grids(spec), _grids(spec))
                with lock:
                    every.append(g)
            return fold(robot, spec, item[0], item[1], g[item[2]])

        outside = sum(_windowed_map(work, _halved(chunks, n), spec.threads))
        grids = every[0]
        for g in every[1:]:
            grids[0].merge(g[0])
            grids[1].merge(g[1])
    a, z = grids
    nz = np.flatnonzero(a.count | z.count)
    return (nz, a.count[nz], z.count[nz], a.cells[nz], z.cells[nz], a.sigma[nz], z.sigma[nz],
            np.maximum(a.margin[nz], z.margin[nz]), outside)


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
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        origin = np.floor(lo / resolution) * resolution
    # the voxel count in floats first: a fine resolution overflows int64 (1e-7 m over a
    # metre is 1e21 voxels; 1e-300 m is inf), which must not wrap round below the cap
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        sides = np.maximum(1.0, np.ceil((hi - origin) / resolution - 1e-9))
        n_float = float(np.prod(sides))
    if not np.all(np.isfinite(origin)) or not math.isfinite(n_float) or n_float > MAX_VOXELS:
        shown = " x ".join(f"{v:.3g}" for v in sides)
        raise StudyError(f"a grid of {shown} voxels (resolution {resolution:g} m) exceeds "
                         f"{MAX_VOXELS:.0e}: use a coarser resolution or smaller bounds")
    shape = sides.astype(np.int64)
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
              fold: str = "compiled", length_scale: float | None = None) -> WorkspaceMap:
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
            sample in the kernel: about 3× the cost of the FK; off for the largest studies),
            of the normalized Jacobian (rows [v / L; ω], a prismatic column times L:
            dimensionless, the same in any unit of length).
        length_scale: L [m] (default: the insertion joint's travel,
            :func:`~rcmarm.study.sampling.default_length_scale`); recorded in ``meta``.
        blocks: run only these blocks of the study (e.g. one machine's share, merged later
            with :func:`merge_workspaces`); default all ``ceil(n / block)``.
        store: a Zarr folder: the map is written there (whole, every ``checkpoint`` seconds,
            at the end, and when the study is interrupted: Ctrl-C, SIGTERM under the CLI, an
            error); a store of the same study already there is resumed (its blocks are not
            run again).
        checkpoint: seconds between two writes of the store (>= 0; 0: after every block).
        scheduler, workers, progress, timeout: see :func:`rcmarm.cluster.run_tasks`.
        threads: fold threads per block with ``scheduler="process"`` (default: the CPUs this
            process may use); on Dask each worker process folds on one thread.
        fold: ``"compiled"`` (default: the C core's fused FK + fold) or ``"numpy"`` (the
            readable reference; the same map bit for bit, ~3x slower).

    Returns:
        The :class:`WorkspaceMap` (base frame), with its convergence estimate
        (:meth:`WorkspaceMap.convergence`).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= MAX_SAMPLES:
        raise StudyError(f"n must be a whole number of samples from 1 to {MAX_SAMPLES:.3g} "
                         f"(2^40), got {n!r}")
    if isinstance(block, bool) or not isinstance(block, (int, np.integer)) or block < 1 \
            or block & (block - 1) or block > MAX_BLOCK:
        raise StudyError(f"block must be a power of two from 1 to 2^30, got {block!r}")
    if -(-int(n) // int(block)) > MAX_BLOCKS:
        raise StudyError(f"n = {n} in blocks of {block} is {-(-int(n) // int(block))} blocks, "
                         f"above {MAX_BLOCKS} (2^20): use a larger block")
    if sampler not in SAMPLERS:
        raise StudyError(f"unknown sampler {sampler!r}; valid: {', '.join(SAMPLERS)}")
    if isinstance(checkpoint, bool) or not isinstance(checkpoint, (int, float)) \
            or not checkpoint >= 0 or not math.isfinite(checkpoint):
        raise StudyError(f"checkpoint must be a finite number of seconds >= 0, got "
                         f"{checkpoint!r}")
    if fold not in FOLDS:
        raise StudyError(f"unknown fold {fold!r}; valid: {', '.join(FOLDS)}")
    if threads is not None and (isinstance(threads, bool)
                                or not isinstance(threads, (int, np.integer)) or threads < 1):
        raise StudyError(f"threads must be a whole number >= 1, got {threads!r}")
    n_threads = 1 if scheduler != "process" else (default_threads() if threads is None
                                                  else int(threads))
    f = tip_frame(robot, frame)
    idx = joint_indices(robot, joints)
    L = check_length_scale(robot, length_scale)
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
        "frame_of_grid": "base", "units": "m; sigma_min dimensionless",
        "length_scale": L, "length_scale_rule": "insertion joint travel" if length_scale is None
        else "given", "dexterity": "sigma_min of the tip Jacobian [v / L; w], prismatic "
        "columns times L",
        "rcm_point": [float(v) for v in robot.pose(q_fixed, robot.arm.rcm_frame)[:3, 3]],  # type: ignore[union-attr]
    }
    nvox = int(np.prod(shape))
    wmap = WorkspaceMap(np.zeros(shape, np.int64), np.zeros(shape, np.uint64),
                        np.zeros(shape), np.zeros(shape),
                        {**meta, "blocks": {}, "n_samples": 0, "outside": 0},
                        {k: np.zeros(shape, _half_dtype(k)) for k in HALVES})
    if store is not None:
        from ..outdir import check_folder

        check_folder(store, "workspace-store", "study store")  # before any work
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
                 int(chunk), n_threads, fold, L)
    count, cells = wmap.count.reshape(nvox), wmap.cells.reshape(nvox)
    sig, margin = wmap.sigma_min.reshape(nvox), wmap.margin.reshape(nvox)
    half = {k: v.reshape(nvox) for k, v in wmap.halves.items()}
    blocks_done = dict(done)
    state: dict[str, Any] = {"outside": wmap.outside, "saved": time.monotonic(),
                             "dirty": False}

    def current() -> WorkspaceMap:
        m = dict(wmap.meta)
        m["blocks"] = {str(k): v for k, v in sorted(blocks_done.items())}
        m["n_samples"] = int(sum(blocks_done.values()))
        m["outside"] = int(state["outside"])
        return WorkspaceMap(wmap.count, wmap.cells, wmap.sigma_min, wmap.margin, m, wmap.halves)

    def on_result(i: int, r) -> None:
        nz, ca, cb, bits_a, bits_b, sa, sb, mg, out = r
        # a block is folded whole or not at all: Ctrl-C waits for the end of the fold (the
        # grid and blocks_done stay consistent, so the checkpoint on Ctrl-C is valid)
        with signals_deferred():
            count[nz] += ca + cb
            half["count_a"][nz] += ca
            cells[nz] |= bits_a | bits_b
            half["cells_a"][nz] |= bits_a
            half["cells_b"][nz] |= bits_b
            sig[nz] = np.maximum(sig[nz], np.maximum(sa, sb))
            half["sigma_min_a"][nz] = np.maximum(half["sigma_min_a"][nz], sa)
            half["sigma_min_b"][nz] = np.maximum(half["sigma_min_b"][nz], sb)
            np.maximum(margin[nz], mg, out=mg)
            margin[nz] = mg
            state["outside"] += out
            b, nb = tasks[i]
            blocks_done[b] = nb
            state["dirty"] = True
        if store is not None and time.monotonic() - state["saved"] > checkpoint:
            current().save(store)
            state["saved"] = time.monotonic()
            state["dirty"] = False

    try:
        run_tasks(_workspace_block, (robot, spec), tasks, on_result, scheduler=scheduler,
                  workers=workers, progress=progress, description="workspace",
                  timeout=timeout)
    except BaseException:
        # Ctrl-C, SIGTERM (the CLI's), a lost cluster: the blocks folded so far are kept
        if store is not None and state.get("dirty"):
            current().save(store)
        raise
    result = current()
    if store is not None:
        result.save(store)
    return result
