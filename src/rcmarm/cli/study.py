"""The studies' subcommands of the ``rcmarm`` CLI: ``workspace``, ``ports``, ``sweep`` and
``design``. :func:`register` adds their parsers (:mod:`rcmarm.cli` calls it); the studies are
imported when a command runs, and Dask, Zarr and pyarrow only when a study runs."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import StudyError
from ._base import seed_type

__all__ = ["register", "add_study_commands"]


def _cluster_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("where it runs")
    g.add_argument("--scheduler", metavar="ADDR",
                   help="an existing Dask scheduler, tcp://HOST:PORT (default: a local cluster "
                        "of --workers processes)")
    g.add_argument("--workers", type=int, default=None,
                   help="processes of the local cluster (default: the CPUs); with --scheduler, "
                        "wait for this many workers")
    g.add_argument("--single-process", action="store_true",
                   help="no Dask: run the tasks one after another in this process")
    g.add_argument("--timeout", type=float, default=30.0,
                   help="seconds to wait for the scheduler and the workers (default 30)")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")


def _where(args: argparse.Namespace) -> dict[str, Any]:
    if args.single_process and args.scheduler:
        raise StudyError("give --scheduler or --single-process, not both")
    return {"scheduler": "process" if args.single_process else args.scheduler,
            "workers": args.workers, "progress": False if args.no_progress else None,
            "timeout": args.timeout}


def _samplers() -> tuple[str, ...]:
    """The samplers of the studies (:data:`rcmarm.study.sampling.SAMPLERS`)."""
    from ..study.sampling import SAMPLERS

    return tuple(SAMPLERS)


def _joint_sets() -> tuple[str, ...]:
    """The named joint sets of the studies (:data:`rcmarm.study.sampling.JOINT_SETS`)."""
    from ..study.sampling import JOINT_SETS

    return tuple(JOINT_SETS)


def _model_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", nargs="?", default=None,
                   help="arm description (.toml) or a bundled model's name (default: the "
                        "bundled Arm V1.0)")


def _load(args: argparse.Namespace):
    from ..robot import load_robot

    robot = load_robot(args.model)
    if robot.arm is None:
        raise StudyError("a study needs an arm description (an arm .toml or a bundled name)")
    return robot


def _write_json(path: Path, obj: Any) -> None:
    from ..sim.log import atomic_write

    atomic_write(path, json.dumps(obj, indent=2) + "\n")


def _finish(args: argparse.Namespace, summary: dict[str, Any], lines: list[str]) -> int:
    if args.json:
        print(json.dumps(summary))
    else:
        print("\n".join(lines))
    return 0


# ---------------------------------------------------------------- workspace
def cmd_workspace(args: argparse.Namespace) -> int:
    from ..outdir import claimed

    if not args.no_figures:
        from ..study.figures import workspace_figure  # noqa: F401 - a missing extra fails now
    robot = _load(args)

    with claimed(args.out, "workspace", "--out") as out:
        return _workspace_in(args, robot, out)


def _workspace_in(args: argparse.Namespace, robot, out: Path) -> int:
    from ..study.workspace import workspace

    bounds = None if args.bounds is None else np.reshape(args.bounds, (2, 3))
    wmap = workspace(robot, n=args.n, resolution=args.resolution, bounds=bounds,
                     joints=args.joints, sampler=args.sampler, seed=args.seed,
                     sigma=not args.no_sigma, block=args.block, store=out / "workspace.zarr",
                     checkpoint=args.checkpoint, length_scale=args.length_scale,
                     **_where(args))
    summary = {**wmap.summary(), "store": str((out / "workspace.zarr").resolve())}
    files = [summary["store"]]
    if not args.no_figures:
        from ..study.figures import workspace_figure

        files.append(str(workspace_figure(wmap, out / "workspace.png").resolve()))
    summary["files"] = files
    _write_json(out / "summary.json", summary)
    return _finish(args, summary, [
        f"workspace of {robot.name}: {wmap.n_samples:,} samples, "
        f"{summary['voxels_reached']:,} voxels of {args.resolution * 1e3:g} mm reached "
        f"({summary['volume_m3'] * 1e6:.0f} cm^3), {wmap.outside:,} samples outside the grid",
        *_convergence_lines(summary),
        "  wrote " + ", ".join(files)])


def _convergence_lines(summary: dict[str, Any]) -> list[str]:
    """The map's convergence estimate and σ_min's length scale, for the terminal."""
    c = summary["convergence"]
    out = [f"  convergence (each half {c['n_half'][0]:,} / {c['n_half'][1]:,} samples; gain: "
           "what the last doubling added, spread: |half a - half b|):"]
    names = {"voxels_reached": ("voxels reached", "{:,.0f}"),
             "mean_direction_fraction": ("mean direction share", "{:.4f}"),
             "mean_sigma_min": ("mean sigma_min", "{:.4f}")}
    for k, (label, fmt) in names.items():
        if k in c:
            e = c[k]
            out.append(f"    {label:<21} {fmt.format(e['value'])}  gain {fmt.format(e['gain'])}"
                       f"  spread {fmt.format(e['spread'])}")
    if "mean_sigma_min" in c:
        out.append(f"  sigma_min of [v / L; w] with L = {summary['length_scale']:.4g} m")
    return out


def _add_workspace(sub) -> None:
    p = sub.add_parser("workspace", help="workspace map: where the tip reaches, with what "
                                         "dexterity (voxel grid in Zarr)")
    _model_arg(p)
    p.add_argument("--out", required=True, help="output folder (workspace.zarr, "
                                                "workspace.png, summary.json); a study "
                                                "already there is resumed")
    p.add_argument("--n", type=int, default=1 << 22, help="samples (default 2^22)")
    p.add_argument("--resolution", type=float, default=0.005, help="voxel side [m] "
                                                                   "(default 0.005)")
    p.add_argument("--bounds", type=float, nargs=6, metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"),
                   help="the grid's box [m], base frame (default: from a pilot sample)")
    p.add_argument("--joints", default="rcm", choices=_joint_sets(),
                   help="rcm: the RCM arm's joints, the Cartesian set-up at home (default); "
                        "all: the Cartesian joints too")
    p.add_argument("--sampler", default="random", choices=_samplers(),
                   help="random (default, the fastest) or scrambled Sobol blocks")
    p.add_argument("--seed", type=seed_type, default=0)
    p.add_argument("--block", type=int, default=1 << 20, help="samples per task (a power of "
                                                              "two; default 2^20)")
    p.add_argument("--no-sigma", action="store_true", help="skip the per-voxel sigma_min "
                                                            "(about 3x faster)")
    _length_scale_arg(p)
    p.add_argument("--checkpoint", type=float, default=60.0, metavar="SECONDS",
                   help="write the store every SECONDS (default 60; 0: after every block); "
                        "Ctrl-C writes it too before exiting, and the next run with the same "
                        "--out resumes")
    p.add_argument("--no-figures", action="store_true", help="write the store only")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    _cluster_args(p)


def _length_scale_arg(p) -> None:
    p.add_argument("--length-scale", type=float, default=None, metavar="L",
                   help="the characteristic length [m] of sigma_min, whose Jacobian rows are "
                        "[v / L; w] (dimensionless; default: the insertion joint's travel)")


# ---------------------------------------------------------------- ports
def _region(args: argparse.Namespace):
    from ..study.ports import Box, Ellipsoid, read_rows

    given = [x for x in (args.targets, args.box, args.ellipsoid) if x is not None]
    if len(given) != 1:
        raise StudyError("give exactly one of --targets FILE, --box or --ellipsoid")
    if args.box is not None:
        b = args.box
        return Box((b[0], b[1], b[2]), (b[3], b[4], b[5]))
    if args.ellipsoid is not None:
        e = args.ellipsoid
        return Ellipsoid((e[0], e[1], e[2]), (e[3], e[4], e[5]))
    return read_rows(args.targets, 3, "a target point is three numbers x y z")


def _candidates(args: argparse.Namespace):
    from ..study.ports import read_rows, sphere_ports

    if (args.ports is None) == (args.cap is None):
        raise StudyError("give exactly one of --ports FILE or --cap CX CY CZ RADIUS MAX_DEG")
    if args.ports is not None:
        a = read_rows(args.ports, 6, "a port is six numbers x y z nx ny nz")
        return a[:, :3], a[:, 3:]
    c = args.cap
    if not (c[3] > 0 and 0 <= c[4] <= 180):
        raise StudyError("--cap needs RADIUS > 0 and 0 <= MAX_DEG <= 180")
    return sphere_ports(c[:3], c[3], math.radians(c[4]), n_ring=args.ring_size,
                        n_rings=args.rings)


def _base(args: argparse.Namespace) -> np.ndarray | None:
    if args.base is None:
        return None
    from scipy.spatial.transform import Rotation

    b = args.base
    if not all(math.isfinite(v) for v in b):
        raise StudyError("--base needs six finite numbers")
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", b[3:]).as_matrix()
    T[:3, 3] = b[:3]
    return T


def _entry(args: argparse.Namespace) -> float:
    d = args.max_entry_deg
    if not (0 < d <= 90):
        raise StudyError(f"--max-entry-deg must be in (0, 90], got {d:g}")
    return math.radians(d)


def _write_csv(path: Path, rows: list[dict[str, float]]) -> None:
    import csv

    from ..sim.log import atomic_file

    with atomic_file(path, "w") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: (int(v) if k in ("port", "rank") else f"{v:.9g}")
                        for k, v in r.items()})


def cmd_ports(args: argparse.Namespace) -> int:
    from ..outdir import claimed

    if not args.no_figures:
        from ..study.figures import ports_figure  # noqa: F401 - a missing extra fails now
    robot = _load(args)
    region = _region(args)
    P, N = _candidates(args)
    with claimed(args.out, "ports", "--out") as out:
        return _ports_in(args, robot, out, region, P, N)


def _ports_in(args: argparse.Namespace, robot, out: Path, region, P, N) -> int:
    from ..study.ports import ports

    study = ports(robot, region, P, N, base=_base(args), n_targets=args.n_targets,
                  radius=args.radius,
                  min_dexterity=args.min_dexterity, n_samples=args.samples,
                  max_entry_angle=_entry(args),
                  sampler=args.sampler, seed=args.seed, sigma=not args.no_sigma,
                  length_scale=args.length_scale, store=out / "ports.zarr", **_where(args))
    rows = study.rows()
    _write_csv(out / "ports.csv", rows)
    files = [str((out / "ports.zarr").resolve()), str((out / "ports.csv").resolve())]
    if not args.no_figures:
        from ..study.figures import ports_figure

        files.append(str(ports_figure(study, out / "ports.png").resolve()))
    summary = {"robot": robot.name, "ports": len(P), "targets": len(study.targets),
               "length_scale": study.meta["length_scale"], "best": rows[0], "ranking": rows,
               "files": files}
    _write_json(out / "summary.json", summary)
    head = "  rank port      x      y      z  coverage  reach  sigma_min  margin  depth"
    lines = [f"port study of {robot.name}: {len(P)} ports, {len(study.targets)} target points",
             head]
    for r in rows[: args.top]:
        lines.append(f"  {int(r['rank']):4d} {int(r['port']):4d} {r['x']:6.3f} {r['y']:6.3f} "
                     f"{r['z']:6.3f}  {r['coverage']:8.3f}  {r['reach']:5.3f}  "
                     f"{r['worst_sigma_min']:9.4f}  {r['margin']:6.3f}  {r['depth']:5.3f}"
                     + ("" if r["feasible"] else "  (no set-up)"))
    lines.append(f"  sigma_min of [v / L; w] with L = {study.meta['length_scale']:.4g} m")
    lines.append("  wrote " + ", ".join(files))
    return _finish(args, summary, lines)


def _ports_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("target region (patient frame = base frame) [m]")
    g.add_argument("--targets", metavar="FILE", help="target points, one 'x y z' a line")
    g.add_argument("--box", type=float, nargs=6, metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"))
    g.add_argument("--ellipsoid", type=float, nargs=6,
                   metavar=("CX", "CY", "CZ", "RX", "RY", "RZ"))
    g.add_argument("--n-targets", type=int, default=1000,
                   help="points of a box or an ellipsoid (default 1000)")
    g = p.add_argument_group("candidate ports [m]")
    g.add_argument("--ports", metavar="FILE", help="one port a line: x y z nx ny nz (the body "
                                                   "surface's outward normal)")
    g.add_argument("--cap", type=float, nargs=5, metavar=("CX", "CY", "CZ", "R", "MAX_DEG"),
                   help="ports on a spherical cap of the body: centre, radius, out to MAX_DEG "
                        "from the top (+z)")
    g.add_argument("--rings", type=int, default=4, help="rings of the cap (default 4)")
    g.add_argument("--ring-size", type=int, default=6, help="ports per ring (default 6)")
    g = p.add_argument_group("scoring")
    g.add_argument("--radius", type=float, default=0.005,
                   help="a target is reached within this distance [m] (default 0.005)")
    g.add_argument("--min-dexterity", type=float, default=2 / 54,
                   help="share of the sphere of approach directions to count as covered "
                        "(default 2/54: two of the 54 direction cells)")
    g.add_argument("--samples", type=int, default=1 << 19,
                   help="configurations of the RCM arm sampled (default 2^19)")
    g.add_argument("--sampler", default="sobol", choices=_samplers())
    g.add_argument("--seed", type=seed_type, default=0)
    g.add_argument("--no-sigma", action="store_true", help="skip sigma_min")
    _length_scale_arg(g)
    g.add_argument("--max-entry-deg", type=float, default=60.0, metavar="DEG",
                   help="a target counts through a port only within DEG of the inward normal "
                        "(the insertion axis, port to target; default 60); a port with none "
                        "is infeasible (a flipped normal)")
    g.add_argument("--base", type=float, nargs=6, metavar=("X", "Y", "Z", "R", "P", "YAW"),
                   help="the robot base's pose in the patient frame [m, rad; fixed-axis "
                        "roll-pitch-yaw as in URDF] (default: the same frame)")


def _add_ports(sub) -> None:
    p = sub.add_parser("ports", help="port placement: score and rank candidate incision "
                                     "points for a target region")
    _model_arg(p)
    p.add_argument("--out", required=True, help="output folder (ports.zarr, ports.csv, "
                                                "ports.png, summary.json)")
    _ports_args(p)
    p.add_argument("--top", type=int, default=10, help="ports printed (default 10)")
    p.add_argument("--no-figures", action="store_true", help="write the table only")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    _cluster_args(p)


# ---------------------------------------------------------------- sweep
def _grid_arg(values: list[str] | None) -> dict[str, list[float]]:
    grid: dict[str, list[float]] = {}
    for item in values or []:
        name, eq, vals = item.partition("=")
        if not eq or not name.strip():
            raise StudyError(f"--grid takes NAME=V1,V2,..., got {item!r}")
        try:
            grid[name.strip()] = [float(v) for v in vals.split(",") if v.strip()]
        except ValueError:
            raise StudyError(f"--grid {name}: the values must be numbers, got {vals!r}") \
                from None
        if not grid[name.strip()]:
            raise StudyError(f"--grid {name}: no values")
    return grid


def cmd_sweep(args: argparse.Namespace) -> int:
    from ..sim.sweep import sweep

    robot = _load(args)
    if (args.offsets is None) == (args.random_offsets is None):
        raise StudyError("give exactly one of --offsets FILE or --random-offsets K RADIUS")
    if args.offsets is not None:
        from ..study.ports import read_rows

        off = read_rows(args.offsets, 3, "an offset is three numbers dx dy dz")
    else:
        from ..sim.sweep import MAX_SWEEP_RUNS

        k, radius = args.random_offsets
        if not (1 <= k <= MAX_SWEEP_RUNS and float(k).is_integer() and 0 < radius < math.inf):
            raise StudyError(f"--random-offsets needs K from 1 to {MAX_SWEEP_RUNS} (whole) and "
                             "a finite RADIUS > 0")
        rng = np.random.default_rng(args.seed)
        d = rng.normal(size=(int(k), 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        off = d * radius * rng.random((int(k), 1)) ** (1 / 3)  # uniform in the ball
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    out = Path(args.out)
    if out.suffix.lower() != ".parquet":
        raise StudyError(f"--out is a .parquet file, got {out.name!r}")
    res = sweep(robot, off, relative=True, controllers=modes, params_grid=_grid_arg(args.grid),
                max_time=args.max_time, out=out, **_where(args))
    counts = res.counts()
    summary = {"runs": len(res), "statuses": counts, "out": str(out.resolve())}
    return _finish(args, summary, [
        f"sweep of {robot.name}: {len(res)} runs ({len(off)} targets x {len(modes)} "
        f"controllers x {len(res) // max(1, len(off) * len(modes))} parameter sets): "
        + ", ".join(f"{v} {k}" for k, v in sorted(counts.items())),
        f"  wrote {out.resolve()}"])


def _add_sweep(sub) -> None:
    p = sub.add_parser("sweep", help="simulate targets x controllers x parameter sets in "
                                     "parallel; one Parquet table of outcomes")
    _model_arg(p)
    p.add_argument("--out", required=True, help="the Parquet table to write (.parquet)")
    g = p.add_argument_group("targets: offsets of the driven frame from its start [m]")
    g.add_argument("--offsets", metavar="FILE", help="one 'dx dy dz' a line")
    g.add_argument("--random-offsets", type=float, nargs=2, metavar=("K", "RADIUS"),
                   help="K offsets uniform in a ball of RADIUS [m] (--seed)")
    g.add_argument("--seed", type=seed_type, default=0)
    p.add_argument("--modes", default="spherical",
                   help="control modes, comma-separated (default: spherical)")
    p.add_argument("--grid", action="append", metavar="NAME=V1,V2",
                   help="a controller parameter and its values (repeatable), e.g. "
                        "--grid v_max=0.02,0.05")
    p.add_argument("--max-time", type=float, default=10.0, help="simulated time limit per "
                                                                "run [s]")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    _cluster_args(p)


# ---------------------------------------------------------------- design
def cmd_design(args: argparse.Namespace) -> int:
    from ..study.design import design_sweep, read_sweep_file

    params = read_sweep_file(args.sweep)
    region = _region(args)
    P, N = _candidates(args)
    out = Path(args.out)
    if out.suffix.lower() != ".parquet":
        raise StudyError(f"--out is a .parquet file, got {out.name!r}")
    st = design_sweep(args.model, params, region, P, N, base=_base(args),
                      n_targets=args.n_targets,
                      radius=args.radius, min_dexterity=args.min_dexterity,
                      max_entry_angle=_entry(args),
                      n_samples=args.samples, sampler=args.sampler, seed=args.seed,
                      sigma=not args.no_sigma, length_scale=args.length_scale, out=out,
                      **_where(args))
    c = st.columns
    b = st.best
    names = [p.name for p in params]
    summary = {"designs": len(st), "params": names, "out": str(out.resolve()),
               "best": None if b is None else
               {k: (v[b] if not isinstance(v[b], float) else float(v[b])) for k, v in c.items()}}
    lines = [f"design sweep: {len(st)} designs x {len(P)} ports",
             "  design " + " ".join(f"{n:>16}" for n in names)
             + "  best_port  coverage  mean_cov  rcm_ok"]
    for d in range(len(st)):
        lines.append(f"  {d:6d} " + " ".join(f"{c[n][d]:16.4g}" for n in names)
                     + f"  {c['best_port'][d]:9d}  {c['best_coverage'][d]:8.3f}  "
                       f"{c['mean_coverage'][d]:8.3f}  {'yes' if c['rcm_ok'][d] else 'NO'}")
    lines.append("  best: " + (f"design {b}" if b is not None else
                               "none (no design with rcm_ok and a feasible port)"))
    lines.append(f"  wrote {out.resolve()}")
    return _finish(args, summary, lines)


def _add_design(sub) -> None:
    p = sub.add_parser("design", help="design sweep: URDF origins x the port study; a "
                                      "Parquet table of designs and their coverage")
    _model_arg(p)
    p.add_argument("--sweep", required=True, metavar="FILE",
                   help="TOML: [[origin]] joint = NAME, xyz = 0|1|2 (or rpy), values = [...]")
    p.add_argument("--out", required=True, help="the Parquet table to write (.parquet)")
    _ports_args(p)
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    _cluster_args(p)


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``workspace``, ``ports``, ``sweep`` and ``design`` to the CLI's subparsers."""
    _add_workspace(sub)
    _add_ports(sub)
    _add_sweep(sub)
    _add_design(sub)
    for name, fn in (("workspace", cmd_workspace), ("ports", cmd_ports), ("sweep", cmd_sweep),
                     ("design", cmd_design)):
        sub.choices[name].set_defaults(func=fn)


def add_study_commands(sub) -> dict[str, Callable[[argparse.Namespace], int]]:
    """:func:`register`, returning the commands' functions by name (the older interface)."""
    register(sub)
    return {"workspace": cmd_workspace, "ports": cmd_ports, "sweep": cmd_sweep,
            "design": cmd_design}
