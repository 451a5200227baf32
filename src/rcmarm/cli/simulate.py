"""``rcmarm simulate`` (one arm, or a scene of several) and ``rcmarm rerun``."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import warnings
from pathlib import Path

import numpy as np

from ..control.stack import DEFAULT_ALGORITHM
from ..exceptions import RcmarmWarning
from ._base import (
    ERROR_PREFIX,
    EXIT_DIFFERS,
    EXIT_NOT_REACHED,
    EXIT_OK,
    EXIT_REFUSED,
    UsageError,
    _figure_args,
    _load,
    _model_arg,
    backends,
    control_modes,
    export_formats,
    figure_formats,
    one_of,
    priority_algorithms,
    solvers,
)
from .physics import (
    add_plant_arguments,
    plant_from_args,
    plant_lines,
    scene_plant_from_args,
    write_plant_outputs,
)

__all__ = ["register"]

# ---------------------------------------------------------------- simulate
def _controller_params(args: argparse.Namespace):
    from ..arm_io import read_toml_table
    from ..control import ResolvedRatesParams

    d: dict = {}
    if args.params is not None:
        d.update(read_toml_table(args.params, "controller parameters"))
    for name in ("dt", "v_max", "w_max", "p_eps", "theta_eps", "n_t", "n_r"):
        v = getattr(args, name)
        if v is not None:
            d[name] = v
    return ResolvedRatesParams.from_dict(d)


def _target_pose(robot, args, q0: np.ndarray, frame: int) -> np.ndarray:
    from ..kinematics.so3 import rpy_to_matrix

    X0 = robot.fk(q0)[frame]
    vals = args.target if args.target is not None else args.offset
    if len(vals) not in (3, 6):
        flag = "--target" if args.target is not None else "--offset"
        raise UsageError(f"rcmarm simulate: {flag} takes 3 numbers (x y z) or 6 (x y z r p y), "
                         f"got {len(vals)}")
    if not all(math.isfinite(v) for v in vals):
        raise UsageError("rcmarm simulate: the target holds NaN or inf")
    if len(vals) == 6 and (big := [v for v in vals[3:] if abs(v) > 2 * math.pi]):
        # radians: 90 is 14 turns, not a quarter turn (a slip into degrees converged silently)
        v = big[0]
        flag = "--target" if args.target is not None else "--offset"
        warnings.warn(f"{flag}: the angles are in radians and {v:g} is beyond 2 pi "
                      f"({math.degrees(v):.4g} deg; {v:g} deg would be "
                      f"{math.radians(v):.4g} rad)", RcmarmWarning, stacklevel=2)
    X = X0.copy()
    if args.target is not None:
        X[:3, 3] = vals[:3]
        if len(vals) == 6:
            X[:3, :3] = rpy_to_matrix(vals[3:])
    else:
        X[:3, 3] = X0[:3, 3] + np.asarray(vals[:3])
        if len(vals) == 6:  # a rotation about base-frame axes, applied to the start orientation
            X[:3, :3] = rpy_to_matrix(vals[3:]) @ X0[:3, :3]
    return X


def _run_exit(status: str, exit_zero: bool) -> int:
    """The exit code of a simulation's status."""
    if exit_zero or status in ("converged", "completed"):
        return EXIT_OK
    return EXIT_REFUSED if status == "refused" else EXIT_NOT_REACHED


def _simulate_scene(args: argparse.Namespace) -> int:
    """``rcmarm simulate --scene FILE``: every arm of the scene toward its target."""
    from ..scene import load_scene, save_scene_run, simulate_scene

    if args.model is not None:
        raise UsageError("rcmarm simulate: --scene names its arms' models; give no MODEL")
    plant, options = scene_plant_from_args(args)
    scene = load_scene(args.scene, backend=args.backend)
    result = simulate_scene(scene, max_time=args.max_time, plant=plant, plant_options=options,
                            allow_start_in_collision=args.allow_start_in_collision)
    from ..viz.safety import plot_safety  # matplotlib is imported when it draws

    summary = save_scene_run(scene, result, args.out,
                             plots=None if args.no_plots else plot_safety)
    # as a single run: 0 when every arm reached its target (or --exit-zero), else not reached
    rc = _run_exit("converged" if all(st == "converged" for st in result.status.values())
                   else "max_time", args.exit_zero)
    if args.json:
        print(json.dumps(summary))
        return rc
    for name, st in result.status.items():
        print(f"{name}: {st}")
    for k, v in summary["min_margin"].items():
        print(f"  {k}: smallest margin to d_safe {1e3 * v:.3f} mm")
    if "contacts" in summary:
        c = summary["contacts"]
        print(f"  plant {summary['plant']}: {c['count']} contacts in {c['steps']} steps"
              + (f" ({summary['reason']})" if summary.get("reason") else ""))
        for pair, e in c["pairs"].items():
            print(f"    {pair}: peak normal force {e['max_force']:.3g} N, deepest "
                  f"{1e3 * e['max_depth']:.3g} mm, in {e['steps']} steps")
    for f in summary["files"]:
        print(f"  wrote {f}")
    return rc


def cmd_simulate(args: argparse.Namespace) -> int:
    from ..control import make_controller
    from ..progress import progress_bar
    from ..sim import simulate
    from ..sim.log import export_log, run_folder, write_run
    from ..sim.simulate import check_within_limits

    # The plotting imports come first, so that a missing extra fails before the simulation.
    if not args.no_plots:
        from ..viz import plot_run
    if args.animate:
        from ..viz import animate_run
    if args.bag:  # docs/ros.md: checked before the simulation
        from ..ros import bags

        bags.check_available()
    if args.scene is not None:
        if args.bag:
            raise UsageError("rcmarm simulate: --bag records a single arm's run, not a scene")
        return _simulate_scene(args)
    if (args.target is None) == (args.offset is None):
        raise UsageError("rcmarm simulate: give exactly one of --target or --offset")
    robot = _load(args)
    if robot.arm is None:
        raise UsageError("rcmarm simulate: the model needs an arm description (an arm .toml)")
    q0 = robot.home if args.q0 is None else check_within_limits(robot, args.q0, "--q0")
    params = _controller_params(args)
    ctrl = make_controller(args.mode, params, stack=args.stack, algorithm=args.algorithm,
                           solver=args.solver, backend=args.backend, robot=robot)
    X_ref = _target_pose(robot, args, q0, ctrl.frame(robot))
    plant = plant_from_args(args)
    with progress_bar("simulating") as update:
        result = simulate(robot, q0, X_ref, controller=ctrl, max_time=args.max_time,
                          servo_tau=args.servo_tau, progress=update, jaw=args.jaw,
                          log_every=args.log_every, plant=plant, noise=args.noise,
                          latency=args.latency, seed=args.seed)
    out = Path(os.path.abspath(args.out))
    # Everything is written into a new folder, which then replaces --out whole.
    with run_folder(out) as stage:
        summary = write_run(result, stage, out)
        names = ["log.csv", "run.npz", "summary.json"]  # every file written (issue 25.6)
        for fmt in args.export or ():
            names.append(export_log(result, stage / f"log.{fmt}", fmt,
                                    robot.joint_types).name)
        if result.status != "refused":
            if not args.no_plots:
                names += [p.name for p in plot_run(result, robot, stage, fmt=args.plot_format,
                                                   dpi=args.dpi, title=not args.no_title,
                                                   style=args.style).values()]
                # the margins of the stack's safety tasks (docs/safety.md)
                from ..viz.safety import plot_run_safety

                if (sp := plot_run_safety(result, robot, ctrl, stage)) is not None:
                    names.append(sp.name)
            if args.animate:
                with progress_bar("animating", unit="frame") as update:
                    names.append(animate_run(result, robot, stage / "animation.gif",
                                             progress=update).name)
            names += [Path(f).name for f in write_plant_outputs(result, stage,
                                                                 not args.no_plots)]
    files = [str(out / n) for n in names]
    if args.bag:
        files.append(str(bags.write_run(result, args.bag, robot).resolve()))
    summary["files"] = files
    rc = _run_exit(result.status, args.exit_zero)
    if result.status == "refused":
        print(f"{ERROR_PREFIX}{result.reason}", file=sys.stderr)
        if args.json:
            print(json.dumps(summary))
        return rc
    if args.json:
        print(json.dumps(summary))
        return rc
    print(f"{result.status}: {result.reason}")
    print(f"  mode {result.mode}, {result.steps} steps ({result.t[-1]:.3f} s at "
          f"dt = {params.dt:g} s)")
    print(f"  final position error {result.final_position_error * 1e3:.4f} mm, orientation "
          f"error {math.degrees(result.final_orientation_error):.4f} deg, RCM drift "
          f"{result.rcm_drift * 1e3:.3g} mm")
    for line in plant_lines(summary):
        print(line)
    print("  wrote " + ", ".join(files))
    return rc


# ---------------------------------------------------------------- rerun
def cmd_rerun(args: argparse.Namespace) -> int:
    from ..sim.recipe import compare_results, rerun
    from ..sim.result import load_result
    from ..sim.spec import kernel_changes

    saved = load_result(args.run_dir)
    again = rerun(args.run_dir, model=args.model)
    diff = compare_results(saved, again)
    changes = kernel_changes(saved.recipe or {})
    if args.out is not None:
        again.save(args.out)
    same = not diff
    if args.json:
        print(json.dumps({"identical": same, "rows": len(saved.t), "status": again.status,
                          "changed_since_the_run": changes,
                          "differences": {k: (None if math.isinf(v) else v)
                                          for k, v in diff.items()}}))
    elif same:
        print(f"reproduced: {len(saved.t)} rows identical bit for bit (status "
              f"{again.status}, {again.steps} steps)")
    else:
        print(f"differs: {', '.join(f'{k} (max {v:.3g})' for k, v in diff.items())}")
        print("  since the run: " + (", ".join(changes) if changes else
                                     "the same kernels and versions"))
    if args.out is not None and not args.json:
        print(f"  wrote {Path(args.out).resolve()}")
    return EXIT_OK if same else EXIT_DIFFERS


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``simulate`` and ``rerun``."""
    p = sub.add_parser("simulate", help="simulate the arm reaching a target; write log and plots")
    _model_arg(p)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--target", nargs="+", type=float, metavar="V",
                   help="X Y Z [R P Y]: target of the driven frame in the base frame [m, rad; "
                        "fixed-axis roll-pitch-yaw as in URDF]; without R P Y the start "
                        "orientation is kept")
    g.add_argument("--offset", nargs="+", type=float, metavar="V",
                   help="DX DY DZ [DR DP DY]: target relative to the start pose (translation "
                        "in the base frame; rotation about base axes)")
    g.add_argument("--scene", metavar="FILE",
                   help="a scene TOML (several arms, their targets and fixtures, arm-arm "
                        "avoidance; docs/safety.md): simulate all its arms together")
    p.add_argument("--mode", default="spherical", choices=control_modes(),
                   help="control mode (default: spherical)")
    p.add_argument("--out", default="rcmarm_run", help="output folder (default: rcmarm_run)")
    p.add_argument("--q0", nargs="+", type=float, metavar="Q",
                   help="start configuration (default: the arm's home)")
    p.add_argument("--max-time", type=float, default=10.0, help="simulated time limit [s]")
    p.add_argument("--allow-start-in-collision", action="store_true",
                   help="with --scene: run a scene whose arms start closer than d_safe or "
                        "inside a region (refused otherwise, naming the pairs)")
    p.add_argument("--log-every", type=int, default=1, metavar="K",
                   help="log every K-th step only (plus the waypoints and the last step; "
                        "default: every step)")
    p.add_argument("--servo-tau", type=float, default=None,
                   help="first-order joint servo time constant [s] (default: kinematic)")
    p.add_argument("--solver", default="dls", choices=solvers(),
                   help=f"joint-rate solver: {one_of(solvers(), 'dls')}")
    p.add_argument("--params", help="TOML file of controller parameters")
    for name, unit in (("dt", "s"), ("v_max", "m/s"), ("w_max", "rad/s"), ("p_eps", "m"),
                       ("theta_eps", "rad"), ("n_t", "cycles"), ("n_r", "cycles")):
        p.add_argument("--" + name.replace("_", "-"), dest=name, type=float,
                       help=f"controller parameter {name} [{unit}]")
    p.add_argument("--stack", help="mode full: task stack, e.g. 'rcm,pose,limit_avoidance' "
                                   "(the default) or a TOML file; 'none': plain minimum-norm "
                                   "J_all (the RCM is not held)")
    p.add_argument("--algorithm", choices=priority_algorithms(),
                   help="mode full: task-priority algorithm: "
                        f"{one_of(priority_algorithms(), DEFAULT_ALGORITHM)}")
    p.add_argument("--jaw", type=float, default=None,
                   help="a gripper command: the gripper joints move to this value [rad] at "
                        "their velocity limit (no controller ever moves them)")
    p.add_argument("--backend", default="auto", choices=backends(),
                   help="auto (default): the compiled core where it has the parts, else numpy; "
                        "fast: the compiled core or an error naming what it lacks; reference: "
                        "numpy")
    p.add_argument("--animate", action="store_true", help="also write animation.gif")
    p.add_argument("--no-plots", action="store_true", help="write the log only")
    _figure_args(p)
    p.add_argument("--plot-format", default="png", choices=figure_formats(),
                   help="format of the plots (default: png)")
    p.add_argument("--export", nargs="+", choices=export_formats(),
                   metavar="FMT", help="also write the log as log.FMT: parquet (pyarrow), "
                                       "mat (MATLAB), npz, csv")
    p.add_argument("--exit-zero", action="store_true",
                   help="exit 0 when the target is not reached or refused (default: 3 / 4)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--bag", help="also record the run as a ROS bag with the dVRK's topics: "
                                 "FILE.mcap (ROS 2), FILE.bag (ROS 1) or a folder (docs/ros.md)")
    add_plant_arguments(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("rerun", help="run a saved run again from its recipe and check that "
                                     "the log is the same bit for bit")
    p.add_argument("run_dir", metavar="DIR", help="a run folder (rcmarm simulate --out)")
    p.add_argument("--out", help="also write the new run into this folder")
    p.add_argument("--model", metavar="PATH",
                   help="the run's model, where it is now (a path or a bundled name); its "
                        "files' sha256 must be the run's (default: the bundled model of the "
                        "run's name, its recorded path, or its path relative to DIR)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_rerun)
