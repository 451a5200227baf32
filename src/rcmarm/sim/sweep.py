"""Sweeps: many simulated reaches, targets × controllers × parameter sets, run in parallel
processes (the studies' chunked tasks, :func:`rcmarm.cluster.run_tasks`: a local Dask
cluster by default, an existing one, or this process) into one table of outcomes, written as
Parquet (pyarrow).

Each run is :func:`rcmarm.sim.simulate` of one target under one controller built from one
parameter set; its row holds the run's indices, the parameters, the status, the steps, the
final errors, the RCM drift and the smallest σ_min. Rows are in run order (targets vary
slowest, then controllers, then parameter sets), the same whatever the number of workers.
"""

from __future__ import annotations

import itertools
import json
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..cluster import run_tasks
from ..control.controller import Controller
from ..control.factory import make_controller
from ..control.params import ResolvedRatesParams
from ..exceptions import ControlError
from ..kinematics.fast import model_hash
from ..robot import Robot
from .simulate import check_within_limits, simulate

__all__ = ["sweep", "SweepResult", "SWEEP_COLUMNS", "load_sweep"]

#: The outcome columns of every row (the parameter columns follow, one per swept parameter).
SWEEP_COLUMNS = ("run", "target", "controller", "status", "reason", "converged", "steps",
                 "time", "final_position_error", "final_orientation_error", "rcm_drift",
                 "min_sigma", "tx", "ty", "tz")

def parquet_modules():
    """``(pyarrow, pyarrow.parquet)``, or MissingDependencyError naming the study extra."""
    from .._optional import require

    with require("study", "a Parquet table", needs="pyarrow"):
        import pyarrow
        import pyarrow.parquet
    return pyarrow, pyarrow.parquet


def write_parquet(table, path: str | os.PathLike) -> Path:
    """Write a pyarrow ``table`` as one Parquet file at ``path``, whole or not at all (a
    temporary file renamed into place); its parent folders are made."""
    from .log import atomic_file

    _, pq = parquet_modules()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(p, "wb") as f:
        pq.write_table(table, f)
    return p


ControllerSpec = str | Mapping[str, Any] | Callable[[ResolvedRatesParams], Controller]


@dataclass
class SweepResult:
    """A sweep's outcomes: ``columns`` maps each column name to a list, one entry per run in
    run order (:data:`SWEEP_COLUMNS`, then one column per swept parameter); ``meta`` the
    sweep's description (JSON-ready)."""

    columns: dict[str, list[Any]]
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.columns["run"])

    def to_arrow(self):
        """The table as a ``pyarrow.Table`` (its schema metadata holds ``meta`` as JSON)."""
        pa, _ = parquet_modules()
        t = pa.table(self.columns)
        return t.replace_schema_metadata({"rcmarm": json.dumps(self.meta)})

    def save(self, path: str | os.PathLike) -> Path:
        """Write the table as one Parquet file, whole or not at all."""
        return write_parquet(self.to_arrow(), path)

    def counts(self) -> dict[str, int]:
        """Runs per status."""
        out: dict[str, int] = {}
        for s in self.columns["status"]:
            out[s] = out.get(s, 0) + 1
        return out

    def __repr__(self) -> str:
        c = ", ".join(f"{k} {v}" for k, v in sorted(self.counts().items()))
        return f"SweepResult({len(self)} runs: {c})"


def load_sweep(path: str | os.PathLike) -> SweepResult:
    """A table written by :meth:`SweepResult.save` (or ``rcmarm sweep --out``)."""
    _, pq = parquet_modules()
    t = pq.read_table(path)
    raw = (t.schema.metadata or {}).get(b"rcmarm", b"{}")
    return SweepResult({k: t.column(k).to_pylist() for k in t.column_names},
                       json.loads(raw.decode()))


@dataclass(frozen=True)
class _Job:
    robot: Robot
    targets: NDArray[np.float64]  # (T, 4, 4) or (T, 3)
    relative: bool
    controllers: tuple[tuple[str, Any], ...]
    grid: tuple[dict[str, float], ...]
    q0: NDArray[np.float64]
    max_time: float
    servo_tau: float | None


def _build(robot: Robot, spec: Any, params: ResolvedRatesParams) -> Controller:
    if isinstance(spec, str):
        return make_controller(spec, params, robot=robot)
    if isinstance(spec, Mapping):
        kw = dict(spec)
        mode = kw.pop("mode", "full")
        return make_controller(mode, params, robot=robot, **kw)
    return spec(params)


def _target_pose(job: _Job, ctrl: Controller, t: int) -> NDArray[np.float64]:
    T = job.targets[t]
    if T.shape == (4, 4):
        return T
    X = job.robot.pose(job.q0, ctrl.frame(job.robot)).copy()
    X[:3, 3] = X[:3, 3] + T if job.relative else T
    return X


def _run_one(job: _Job, run: int) -> dict[str, Any]:
    n_c, n_g = len(job.controllers), len(job.grid)
    t, rest = divmod(run, n_c * n_g)
    c, g = divmod(rest, n_g)
    name, spec = job.controllers[c]
    params = ResolvedRatesParams(**job.grid[g])
    ctrl = _build(job.robot, spec, params)
    X = _target_pose(job, ctrl, t)
    r = simulate(job.robot, job.q0, X, controller=ctrl, max_time=job.max_time,
                 servo_tau=job.servo_tau)
    row: dict[str, Any] = {
        "run": run, "target": t, "controller": name, "status": r.status, "reason": r.reason,
        "converged": r.converged, "steps": r.steps, "time": float(r.t[-1]),
        "final_position_error": r.final_position_error,
        "final_orientation_error": r.final_orientation_error, "rcm_drift": r.rcm_drift,
        "min_sigma": float(np.min(r.sigma_min)),
        "tx": float(X[0, 3]), "ty": float(X[1, 3]), "tz": float(X[2, 3]),
    }
    row.update(job.grid[g])
    return row


def _run_chunk(job: _Job, runs: tuple[int, int]) -> list[dict[str, Any]]:
    return [_run_one(job, k) for k in range(*runs)]


def _grid(params_grid: Mapping[str, Sequence[float]] | None) -> tuple[dict[str, float], ...]:
    if not params_grid:
        return ({},)
    names = {f.name for f in fields(ResolvedRatesParams)}
    keys = list(params_grid)
    for k in keys:
        if k not in names:
            raise ControlError(f"unknown controller parameter {k!r} in params_grid; valid: "
                               f"{', '.join(sorted(names))}")
        v = params_grid[k]
        if isinstance(v, (str, bytes)) or not isinstance(v, Sequence) or len(v) == 0:
            raise ControlError(f"params_grid[{k!r}] must be a non-empty list of values")
    combos = tuple(dict(zip(keys, vals, strict=True))
                   for vals in itertools.product(*(params_grid[k] for k in keys)))
    for c in combos:
        ResolvedRatesParams(**c)  # a bad value is refused before anything runs
    return tuple({k: float(v) for k, v in c.items()} for c in combos)


def sweep(robot: Robot, targets: ArrayLike, *,
          controllers: Sequence[str] | Mapping[str, ControllerSpec] = ("spherical",),
          params_grid: Mapping[str, Sequence[float]] | None = None, relative: bool = False,
          q0: ArrayLike | None = None, max_time: float = 10.0, servo_tau: float | None = None,
          runs_per_task: int = 8, scheduler: str | None = None, workers: int | None = None,
          progress: bool | None = None, timeout: float = 60.0,
          out: str | os.PathLike | None = None) -> SweepResult:
    """Simulate every target under every controller and parameter set.

    Args:
        robot: an arm with an arm description.
        targets: (T, 4, 4) poses of each controller's driven frame, or (T, 3) positions (the
            start orientation kept), base frame [m]; with ``relative=True`` the positions
            are offsets from the driven frame's start position.
        controllers: control modes (``"spherical"``, ``"cartesian5"``, ``"cartesian6"``,
            ``"full"``), or a mapping name -> a mode, a dict of
            :func:`~rcmarm.control.make_controller` arguments (``{"mode": "full", "stack":
            "rcm,position,posture"}``) or a module-level function ``params -> Controller``.
        params_grid: controller parameters (:class:`~rcmarm.control.ResolvedRatesParams`
            fields) -> values; every combination is a parameter set.
        q0: the start configuration (default home), within the limits.
        max_time, servo_tau: as :func:`~rcmarm.sim.simulate`.
        runs_per_task, scheduler, workers, progress, timeout: the tasks (see
            :func:`rcmarm.cluster.run_tasks`; ``scheduler="process"`` runs here).
        out: a Parquet file to write the table to.

    Returns:
        The :class:`SweepResult` (``.to_arrow()``, ``.save(path)``).
    """
    if robot.arm is None:
        raise ControlError("a sweep needs an arm description (load the arm from its TOML)")
    if out is not None:
        parquet_modules()  # a missing pyarrow fails before the runs, not after
    T = np.asarray(targets, dtype=float)
    if T.ndim == 2 and T.shape[1] == 3:
        pass
    elif T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ControlError(f"targets must be (T, 4, 4) poses or (T, 3) positions, got shape "
                           f"{T.shape}")
    if len(T) == 0 or not np.all(np.isfinite(T)):
        raise ControlError("targets must be finite and at least one")
    if isinstance(controllers, Mapping):
        ctrls = tuple((str(k), v) for k, v in controllers.items())
    elif isinstance(controllers, str):
        ctrls = ((controllers, controllers),)
    else:
        ctrls = tuple((str(c), c) for c in controllers)
    if not ctrls:
        raise ControlError("controllers must name at least one controller")
    grid = _grid(params_grid)
    q = robot.home if q0 is None else check_within_limits(robot, q0, "q0")
    for _, spec in ctrls:  # a bad mode or stack is refused before anything runs
        _build(robot, spec, ResolvedRatesParams(**grid[0]))
    if int(runs_per_task) < 1:
        raise ControlError("runs_per_task must be >= 1")
    job = _Job(robot, T, bool(relative), ctrls, grid, q, float(max_time), servo_tau)
    n = len(T) * len(ctrls) * len(grid)
    k = int(runs_per_task)
    tasks = [(a, min(a + k, n)) for a in range(0, n, k)]
    rows: list[dict[str, Any] | None] = [None] * n

    def on_result(i: int, r: list[dict[str, Any]]) -> None:
        for row in r:
            rows[row["run"]] = row

    run_tasks(_run_chunk, job, tasks, on_result, scheduler=scheduler, workers=workers,
              progress=progress, description="sweep", timeout=timeout)
    names = list(SWEEP_COLUMNS) + (list(grid[0]) if grid[0] else [])
    columns = {c: [r[c] for r in rows if r is not None] for c in names}
    meta = {"kind": "sweep", "robot": robot.name, "model_hash": model_hash(robot),
            "controllers": [name for name, _ in ctrls],
            "controller_specs": [s if isinstance(s, (str, dict)) else repr(s)
                                 for _, s in ctrls],
            "params_grid": {k: [float(v) for v in vs] for k, vs in (params_grid or {}).items()},
            "q0": [float(v) for v in q], "max_time": float(max_time),
            "servo_tau": servo_tau, "relative": bool(relative), "n_targets": len(T)}
    from .._version import __version__

    meta["rcmarm_version"] = __version__
    result = SweepResult(columns, meta)
    if out is not None:
        result.save(out)
    return result
