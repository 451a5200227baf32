"""Design sweeps: arm parameters × the port study -> a table of designs and their coverage.

A design parameter is one component of a URDF joint's origin (``xyz`` [m] or ``rpy`` [rad],
fixed-axis roll-pitch-yaw as in URDF), swept over values added to the URDF's own; the designs
are every combination. Each design is one task (on the same Dask cluster as the other
studies): the arm rebuilt with the changed origins, its RCM property checked
(:meth:`rcmarm.Robot.check_rcm`), then :func:`rcmarm.study.ports` over the same target region
and candidate ports (in the worker's process). A sweep file (TOML) names the parameters::

    [[origin]]
    joint = "Joint10"      # a URDF joint
    xyz = 2                # the component: xyz = 0 | 1 | 2, or rpy = 0 | 1 | 2
    values = [-0.02, 0.0, 0.02]
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._version import __version__
from ..cluster import StudyError, run_tasks
from ..model.arm import ArmDescription
from ..model.urdf import UrdfModel
from ..robot import Robot
from .sampling import model_hash

__all__ = ["DesignParam", "design_sweep", "DesignStudy", "read_sweep_file", "apply_design",
           "load_designs"]


@dataclass(frozen=True)
class DesignParam:
    """One swept value: ``joint``'s origin component ``kind`` (``"xyz"`` or ``"rpy"``)
    ``index`` (0..2), offset by each of ``values`` [m or rad]."""

    joint: str
    kind: str
    index: int
    values: tuple[float, ...]

    @property
    def name(self) -> str:
        return f"{self.joint}.{self.kind}[{self.index}]"


#: The most designs (combinations of the swept values) of one sweep, each a port study.
MAX_DESIGNS = 100_000


def read_sweep_file(path: str | os.PathLike) -> list[DesignParam]:
    """The design parameters of a sweep file (see the module docstring)."""
    from ..arm_io import read_toml_table

    p = Path(path)
    data = read_toml_table(p, "sweep file", StudyError)
    items = data.get("origin")
    if not isinstance(items, list) or not items:
        raise StudyError(f"{p}: a sweep file needs [[origin]] tables (joint, xyz or rpy, "
                         "values)")
    out = []
    for k, it in enumerate(items, 1):
        if not isinstance(it, dict) or not isinstance(it.get("joint"), str):
            raise StudyError(f"{p}: [[origin]] {k}: needs joint = \"NAME\"")
        kinds = [x for x in ("xyz", "rpy") if x in it]
        if len(kinds) != 1:
            raise StudyError(f"{p}: [[origin]] {k}: give one of xyz = 0|1|2 or rpy = 0|1|2")
        idx = it[kinds[0]]
        vals = it.get("values")
        if isinstance(idx, bool) or idx not in (0, 1, 2):
            raise StudyError(f"{p}: [[origin]] {k}: {kinds[0]} must be 0, 1 or 2")
        if not isinstance(vals, list) or not vals or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                for v in vals):
            raise StudyError(f"{p}: [[origin]] {k}: values must be a non-empty list of finite "
                             "numbers")
        out.append(DesignParam(it["joint"], kinds[0], int(idx), tuple(float(v) for v in vals)))
    return out


def _rpy(R: NDArray[np.float64]) -> NDArray[np.float64]:
    from scipy.spatial.transform import Rotation

    return np.asarray(Rotation.from_matrix(R).as_euler("xyz"))


def _from_rpy(rpy: ArrayLike) -> NDArray[np.float64]:
    from scipy.spatial.transform import Rotation

    return np.asarray(Rotation.from_euler("xyz", rpy).as_matrix())


def apply_design(urdf: UrdfModel, changes: Mapping[tuple[str, str, int], float]) -> UrdfModel:
    """The URDF with joint origins changed: ``(joint, "xyz" | "rpy", index) -> offset``."""
    by_name = {j.name: j for j in urdf.joints}
    joints = list(urdf.joints)
    for (name, kind, i), dv in changes.items():
        if name not in by_name:
            raise StudyError(f"unknown URDF joint {name!r} in the design; joints: "
                             f"{', '.join(by_name)}")
        k = next(n for n, j in enumerate(joints) if j.name == name)
        X = joints[k].origin.copy()
        if kind == "xyz":
            X[i, 3] += dv
        else:
            rpy = _rpy(X[:3, :3])
            rpy[i] += dv
            X[:3, :3] = _from_rpy(rpy)
        joints[k] = dataclasses.replace(joints[k], origin=X)
    return dataclasses.replace(urdf, joints=tuple(joints))


@dataclass
class DesignStudy:
    """One row per design (``columns``: name -> list, in design order: the first parameter
    varies slowest) and the per-port coverage ``coverage`` (D, K); ``meta`` the sweep."""

    columns: dict[str, list[Any]]
    coverage: NDArray[np.float64]
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.columns["design"])

    def to_arrow(self):
        from ..sim.sweep import parquet_modules

        pa, _ = parquet_modules()
        cols = dict(self.columns)
        cols["coverage_by_port"] = [list(map(float, r)) for r in self.coverage]
        return pa.table(cols).replace_schema_metadata({"rcmarm": json.dumps(self.meta)})

    def save(self, path: str | os.PathLike) -> Path:
        """One Parquet file, whole or not at all."""
        from ..sim.sweep import write_parquet

        return write_parquet(self.to_arrow(), path)

    @property
    def feasible(self) -> NDArray[np.bool_]:
        """The designs that can be recommended: the RCM holds (``rcm_ok``: the instrument
        passes through the pivot) and at least one port is feasible."""
        return (np.asarray(self.columns["rcm_ok"], dtype=bool)
                & (np.asarray(self.columns["feasible_ports"]) > 0))

    @property
    def best(self) -> int | None:
        """Among the feasible designs (:attr:`feasible`), the one with the best coverage at
        its best port (ties: the first); None when none is feasible (a design whose RCM
        misses the pivot is never recommended)."""
        ok = self.feasible
        if not ok.any():
            return None
        cov = np.where(ok, np.asarray(self.columns["best_coverage"], dtype=float), -np.inf)
        return int(np.argmax(cov))


def load_designs(path: str | os.PathLike) -> DesignStudy:
    """A table written by :meth:`DesignStudy.save` (or ``rcmarm design --out``)."""
    from ..sim.sweep import read_parquet

    t = read_parquet(path, "design table")
    cols = {k: t.column(k).to_pylist() for k in t.column_names if k != "coverage_by_port"}
    cov = np.array(t.column("coverage_by_port").to_pylist(), dtype=float)
    meta = json.loads((t.schema.metadata or {}).get(b"rcmarm", b"{}").decode())
    return DesignStudy(cols, cov, meta)


def _design_task(shared, d: int) -> dict[str, Any]:
    from .ports import ports

    urdf, desc, params, combos, region, P, N, kw = shared
    changes = {(p.joint, p.kind, p.index): v for p, v in zip(params, combos[d], strict=True)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # missing meshes etc. were reported for the base model
        robot = Robot(apply_design(urdf, changes), arm=desc)
    check = robot.check_rcm(n_samples=100)
    st = ports(robot, region, P, N, scheduler="process", progress=False, **kw)
    t = st.table
    b = st.best
    return {"design": d, "model_hash": model_hash(robot), "rcm_ok": bool(check.ok),
            "rcm_error": float(check.max_axis_distance),
            "best_port": b, "best_coverage": float(t["coverage"][b]),
            "mean_coverage": float(np.mean(t["coverage"])),
            "best_worst_sigma_min": float(t["worst_sigma_min"][b]),
            "best_margin": float(t["margin"][b]), "best_depth": float(t["depth"][b]),
            "feasible_ports": int(np.sum(t["feasible"])),
            "length_scale": float(st.meta["length_scale"]),
            "coverage": np.asarray(t["coverage"], dtype=float)}


def design_sweep(model: str | os.PathLike | None | tuple[UrdfModel, ArmDescription | None],
                 params: Sequence[DesignParam], target_region, candidate_ports: ArrayLike,
                 normals: ArrayLike, *, scheduler: str | None = None,
                 workers: int | None = None, progress: bool | None = None,
                 timeout: float = 60.0, out: str | os.PathLike | None = None,
                 **port_kwargs: Any) -> DesignStudy:
    """Run the port study for every design.

    Args:
        model: an arm description TOML (or a bundled name, None for Arm V1.0), or the
            ``(UrdfModel, ArmDescription)`` pair of :func:`rcmarm.model.loader.read_model`.
        params: the swept origins (:class:`DesignParam`, :func:`read_sweep_file`).
        target_region, candidate_ports, normals, port_kwargs: as :func:`rcmarm.study.ports`
            (one design's port study runs in one task's process; ``length_scale``, the L [m]
            of σ_min, by default each design's insertion travel, is the column
            ``length_scale``).
        scheduler, workers, progress, timeout: the designs' tasks (see
            :func:`rcmarm.cluster.run_tasks`). out: a Parquet file to write.
    """
    from ..model.loader import read_model
    from .ports import region_points

    desc: ArmDescription | None
    if isinstance(model, tuple):
        urdf, desc = model
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            urdf, desc = read_model(model)
    if desc is None:
        raise StudyError("a design sweep needs an arm description (an arm .toml)")
    if not params:
        raise StudyError("a design sweep needs at least one parameter")
    if out is not None:
        from ..sim.sweep import check_table_out, parquet_modules

        parquet_modules()  # a missing pyarrow fails before the designs run
        check_table_out(out, "design")
    names = [p.name for p in params]
    if len(set(names)) != len(names):
        raise StudyError("each origin component may be swept once")
    apply_design(urdf, {(p.joint, p.kind, p.index): 0.0 for p in params})  # names checked
    size = math.prod(len(p.values) for p in params)
    if size > MAX_DESIGNS:
        raise StudyError(f"the design sweep has {size} combinations of values, above "
                         f"{MAX_DESIGNS}: sweep fewer values")
    combos = list(itertools.product(*(p.values for p in params)))
    n_targets = int(port_kwargs.pop("n_targets", 1000))
    targets = region_points(target_region, n_targets, int(port_kwargs.get("seed", 0)))
    P = np.asarray(candidate_ports, dtype=float)
    N = np.asarray(normals, dtype=float)
    rows: list[dict[str, Any] | None] = [None] * len(combos)

    def on_result(i: int, r: dict[str, Any]) -> None:
        rows[r["design"]] = r

    run_tasks(_design_task, (urdf, desc, tuple(params), combos, targets, P, N, port_kwargs),
              list(range(len(combos))), on_result, scheduler=scheduler, workers=workers,
              progress=progress, description="designs", timeout=timeout)
    done = [r for r in rows if r is not None]
    columns: dict[str, list[Any]] = {"design": [r["design"] for r in done]}
    for j, name in enumerate(names):
        columns[name] = [float(combos[r["design"]][j]) for r in done]
    for k in ("model_hash", "rcm_ok", "rcm_error", "best_port", "best_coverage",
              "mean_coverage", "best_worst_sigma_min", "best_margin", "best_depth",
              "feasible_ports", "length_scale"):
        columns[k] = [r[k] for r in done]
    cov = np.array([r["coverage"] for r in done])
    meta = {"kind": "design", "robot": urdf.name, "params": names,
            "values": [list(p.values) for p in params], "ports": P.tolist(),
            "normals": N.tolist(), "n_targets": len(targets),
            "port_kwargs": {k: v for k, v in port_kwargs.items()
                            if isinstance(v, (int, float, str, bool))},
            "rcmarm_version": __version__}
    study = DesignStudy(columns, cov, meta)
    if out is not None:
        study.save(out)
    return study
