"""The ``rcmarm`` command line.

One function per subcommand (``@command(name)``); :func:`main` holds what every subcommand
shares: every error a user can cause prints one line ``rcmarm: error: ...`` on stderr and
exits with code 2; warnings print as ``rcmarm: warning: ...``; a closed stdout pipe
(``rcmarm ... --json | head``) ends quietly; Ctrl-C and SIGTERM end the command through its
clean-up (temporary files and folders removed).

Exit codes (:data:`EXIT_CODES`): 0 success; 1 ``rerun``: the run's log came out different;
2 bad input or usage; 3 ``simulate``: the run did not reach its target (stalled, singular,
no progress, time limit; ``--exit-zero`` keeps 0); 4 ``simulate``: the target was refused
(``--exit-zero`` keeps 0); 130 interrupted (SIGINT); 141 stdout closed (a broken pipe);
143 terminated (SIGTERM).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from .exceptions import RcmarmError

_COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {}

EXIT_OK, EXIT_DIFFERS, EXIT_USAGE, EXIT_NOT_REACHED, EXIT_REFUSED = 0, 1, 2, 3, 4
EXIT_INTERRUPTED, EXIT_BROKEN_PIPE, EXIT_TERMINATED = 130, 141, 143
#: The exit codes of ``rcmarm`` and what they mean.
EXIT_CODES = {
    EXIT_OK: "success (simulate: converged, or a trajectory completed)",
    EXIT_DIFFERS: "rerun: the run's log came out different",
    EXIT_USAGE: "bad input or usage (one line on stderr)",
    EXIT_NOT_REACHED: "simulate: the target was not reached (stalled, singular, no_progress, "
                      "max_time); --exit-zero keeps 0",
    EXIT_REFUSED: "simulate: the target was refused (nothing moved); --exit-zero keeps 0",
    EXIT_INTERRUPTED: "interrupted (Ctrl-C, SIGINT)",
    EXIT_BROKEN_PIPE: "stdout was closed (e.g. piped into head)",
    EXIT_TERMINATED: "terminated (SIGTERM)",
}
#: The prefix of every error line.
ERROR_PREFIX = "rcmarm: error: "


class UsageError(Exception):
    """A command-line usage error (bad flags)."""


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that the command's clean-up runs."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        raise UsageError(f"{self.prog}: {message}")


def command(name: str):
    def deco(fn):
        _COMMANDS[name] = fn
        return fn
    return deco


def _fmt(x: float) -> str:
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.6g}"


def _load(args: argparse.Namespace):
    from .robot import load_robot
    return load_robot(args.model)


def _q(robot, args) -> np.ndarray:
    if args.q is None:
        return robot.home
    return robot.check_q(args.q)


def _matrix(a: np.ndarray) -> list:
    return [[float(v) for v in row] for row in a]


def _print_matrix(a: np.ndarray, indent: str = "  ") -> None:
    for row in a:
        print(indent + " ".join(f"{v:12.6f}" for v in row))


# ---------------------------------------------------------------- info
def _coupling_json(m) -> dict | None:
    """A coupled joint's relation for ``info --json``: its source, or its terms."""
    from .model.coupling import LinearCoupling

    if m is None:
        return None
    if isinstance(m, LinearCoupling):
        return {"terms": [{"joint": j, "multiplier": v} for j, v in m.terms],
                "offset": m.offset}
    return {"joint": m.joint, "multiplier": m.multiplier, "offset": m.offset}


def _list_models() -> int:
    from .model.loader import bundled_model_summary, bundled_models

    models = bundled_models()
    width = max(len(n) for n in models)
    print("bundled models (rcmarm info NAME, rcmarm.load_robot(\"NAME\")):")
    for name in models:
        print(f"  {name:<{width}}  {bundled_model_summary(name)}")
    return 0


@command("info")
def cmd_info(args: argparse.Namespace) -> int:
    if args.list:
        if args.model is not None or args.json:
            raise UsageError("rcmarm info: --list takes no model and no --json")
        return _list_models()
    robot = _load(args)
    c = robot.coupling
    check = robot.check_rcm() if robot.arm is not None else None
    if args.json:
        out = {
            "name": robot.name,
            "n_actuated": robot.n,
            "actuated_joint_names": list(robot.actuated_joint_names),
            "joints": [
                {"name": j.name, "type": j.type, "parent": j.parent, "child": j.child,
                 "lower": j.lower if math.isfinite(j.lower) else None,
                 "upper": j.upper if math.isfinite(j.upper) else None,
                 "velocity": j.velocity if math.isfinite(j.velocity) else None,
                 "coupling": _coupling_json(c.mimics().get(j.name))}
                for j in robot.urdf.joints],
            "coupling_matrix": _matrix(c.A),
            "frames": list(robot.frame_names),
        }
        if check is not None:  # the model has an arm description
            a = robot.arm
            out["arm"] = {
                "eef_frame": robot.frame_names[a.eef_frame],
                "rcm_frame": robot.frame_names[a.rcm_frame],
                "cartesian_joints": [robot.actuated_joint_names[i] for i in a.cartesian],
                "spherical_joints": [robot.actuated_joint_names[i] for i in a.spherical],
                "home": [float(v) for v in a.home],
                "gripper_joints": [robot.actuated_joint_names[i] for i in a.gripper],
                "held_joints": [robot.actuated_joint_names[i] for i in a.held],
                "rcm_check": {"max_axis_distance": check.max_axis_distance,
                              "max_rcm_motion": check.max_rcm_motion,
                              "pivot": list(check.pivot),
                              "pivot_distance": check.pivot_distance,
                              "pivot_offset": check.pivot_offset,
                              "tolerance": check.tolerance,
                              "ok": check.ok,
                              "n_samples": check.n_samples},
            }
        print(json.dumps(out, indent=2))
        return 0
    print(f"robot {robot.name!r}: {robot.n} actuated joints, {len(robot.joint_names)} moving "
          f"URDF joints, {robot.n_frames} frames (root {robot.frame_names[0]!r})")
    wj = max([22, *(len(j.name) + 2 for j in robot.urdf.joints)])
    wp = max([40, *(len(j.parent) + len(j.child) + 6 for j in robot.urdf.joints)])
    lims = {j.name: ("", "", "") if j.type == "fixed" else (_fmt(j.lower), _fmt(j.upper),
                                                             _fmt(j.velocity))
            for j in robot.urdf.joints}
    wl = max([10, *(len(v) + 1 for t in lims.values() for v in t)])  # e.g. -1.23457e-05
    print(f"\n{'joint':<{wj}}{'type':<11}{'parent -> child':<{wp}}{'lower':>{wl}}"
          f"{'upper':>{wl}}{'velocity':>{wl}}  coupling")
    from .model.coupling import LinearCoupling

    mim = c.mimics()
    for j in robot.urdf.joints:
        cp = ""
        if j.name in mim:
            m = mim[j.name]
            cp = (f"= {m}" if isinstance(m, LinearCoupling) else  # several sources
                  f"= {m.multiplier:g}·{m.joint}" + (f" + {m.offset:g}" if m.offset else ""))
        elif j.type != "fixed":
            cp = f"q[{robot.actuated_joint_names.index(j.name)}]"
        pc = f"{j.parent} -> {j.child}"
        lim = lims[j.name]
        print(f"{j.name:<{wj}}{j.type:<11}{pc:<{wp}}{lim[0]:>{wl}}{lim[1]:>{wl}}{lim[2]:>{wl}}"
              f"  {cp}".rstrip())
    print(f"\ncoupling A: {c.A.shape[0]}x{c.A.shape[1]} (q_urdf = A q + b)")
    print(f"frames: {', '.join(robot.frame_names)}")
    if check is not None:  # the model has an arm description
        a = robot.arm
        names = robot.actuated_joint_names
        print("\narm parts:")
        print(f"  end effector frame : {robot.frame_names[a.eef_frame]}")
        print(f"  RCM frame          : {robot.frame_names[a.rcm_frame]}")
        print(f"  p_car (roll origin): {robot.frame_names[a.car_frame]}")
        print(f"  cartesian joints   : {', '.join(names[i] for i in a.cartesian) or '-'}")
        print(f"  spherical + wrist  : {', '.join(names[i] for i in a.spherical)}")
        if a.gripper or a.held:
            print(f"  gripper / held     : {', '.join(names[i] for i in a.gripper) or '-'} / "
                  f"{', '.join(names[i] for i in a.held) or '-'} (never driven by a controller)")
        print(f"  home q             : {' '.join(f'{v:g}' for v in a.home)}")
        tol_mm = check.tolerance * 1e3
        status = "ok" if check.ok else f"WARNING: above the rcm_tolerance of {tol_mm:g} mm"
        print(f"RCM check ({check.n_samples} samples of roll, pitch, insertion, instrument roll): "
              f"the instrument line passes within {check.max_axis_distance * 1e3:.3g} mm of the "
              f"RCM point (its best common pivot: {check.pivot_distance * 1e3:.3g} mm, "
              f"{check.pivot_offset * 1e3:.3g} mm from the RCM point); the RCM point moved "
              f"{check.max_rcm_motion * 1e3:.3g} mm: {status}")
        if not check.ok:
            print(f"rcmarm: warning: the instrument line passes "
                  f"{check.max_axis_distance * 1e3:.3g} mm from the RCM point (rcm_tolerance "
                  f"{tol_mm:g} mm): not a true RCM arm, or rcm_frame is not at the remote "
                  "center", file=sys.stderr)
    return 0


# ---------------------------------------------------------------- fk
@command("fk")
def cmd_fk(args: argparse.Namespace) -> int:
    robot = _load(args)
    q = _q(robot, args)
    if args.q is not None:  # FK is defined outside the limits too: computed, with a warning
        from .model import RcmarmWarning
        from .sim.simulate import limit_violations

        bad = limit_violations(robot, q)
        if bad:
            warnings.warn(f"q is outside the joint limits (computed anyway): {'; '.join(bad)}",
                          RcmarmWarning, stacklevel=1)
    X = robot.fk(q)
    if args.frame is not None:
        frames = [robot.frame_names[robot.frame_id(args.frame)]]
    elif robot.arm is not None and not args.all:
        a = robot.arm
        frames = [robot.frame_names[i] for i in (a.car_frame, a.rcm_frame, a.eef_frame)]
        if a.tip_frame is not None:
            frames.append(robot.frame_names[a.tip_frame])
    else:
        frames = list(robot.frame_names)
    if args.json:
        print(json.dumps({"joint_names": list(robot.actuated_joint_names),
                          "q": [float(v) for v in q],
                          "poses": {f: _matrix(X[robot.frame_id(f)]) for f in frames}}))
        return 0
    print("q = " + " ".join(f"{v:g}" for v in q))
    for f in frames:
        print(f"{f}:")
        _print_matrix(X[robot.frame_id(f)])
    return 0


# ---------------------------------------------------------------- jacobian
def _distal_frame(robot) -> str:
    """The default frame of ``jacobian`` on a model without an arm description: among the
    frames with the most moving joints between them and the root, the last in tree order."""
    depth = [len(robot.chain_joints(i)) for i in range(robot.n_frames)]
    return robot.frame_names[max(i for i, d in enumerate(depth) if d == max(depth))]


@command("jacobian")
def cmd_jacobian(args: argparse.Namespace) -> int:
    robot = _load(args)
    q = _q(robot, args)
    if args.frame is not None and args.which is not None:
        raise UsageError("rcmarm jacobian: give --frame or --which, not both")
    if args.frame is not None or (robot.arm is None and args.which is None):
        frame = args.frame if args.frame is not None else _distal_frame(robot)
        J = robot.jacobian(q, frame)
        cols = list(robot.actuated_joint_names)
        what = {"frame": robot.frame_names[robot.frame_id(frame)]}
    else:
        which = args.which or "all"
        if robot.arm is not None and not robot.arm.indices(which):  # car5 of an arm without
            raise UsageError("rcmarm jacobian: this arm has no Cartesian joints: "  # any
                             f"{which} is empty")
        J = robot.arm_jacobian(q, which)
        cols = [robot.actuated_joint_names[i] for i in robot.arm.indices(which)]
        what = {"which": which}
    if args.json:
        print(json.dumps({"joint_names": list(robot.actuated_joint_names),
                          "q": [float(v) for v in q], **what, "columns": cols,
                          "jacobian": _matrix(J)}))
        return 0
    label = ", ".join(f"{k} {v}" for k, v in what.items())
    print(f"Jacobian ({label}), 6x{J.shape[1]}, rows [vx vy vz wx wy wz], columns "
          f"{' '.join(cols)}:")
    _print_matrix(J)
    return 0


# ---------------------------------------------------------------- simulate
def _controller_params(args: argparse.Namespace):
    from .arm_io import read_toml_table
    from .control import ResolvedRatesParams

    d: dict = {}
    if args.params is not None:
        d.update(read_toml_table(args.params, "controller parameters"))
    for name in ("dt", "v_max", "w_max", "p_eps", "theta_eps", "n_t", "n_r"):
        v = getattr(args, name)
        if v is not None:
            d[name] = v
    return ResolvedRatesParams.from_dict(d)


def _target_pose(robot, args, q0: np.ndarray, frame: int) -> np.ndarray:
    from .kinematics.so3 import rpy_to_matrix

    X0 = robot.fk(q0)[frame]
    vals = args.target if args.target is not None else args.offset
    if len(vals) not in (3, 6):
        flag = "--target" if args.target is not None else "--offset"
        raise UsageError(f"rcmarm simulate: {flag} takes 3 numbers (x y z) or 6 (x y z r p y), "
                         f"got {len(vals)}")
    if not all(math.isfinite(v) for v in vals):
        raise UsageError("rcmarm simulate: the target holds NaN or inf")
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
    from .scene import load_scene, save_scene_run, simulate_scene

    if args.model is not None:
        raise UsageError("rcmarm simulate: --scene names its arms' models; give no MODEL")
    scene = load_scene(args.scene, backend=args.backend)
    result = simulate_scene(scene, max_time=args.max_time)
    summary = save_scene_run(scene, result, args.out, plots=not args.no_plots)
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
    for f in summary["files"]:
        print(f"  wrote {f}")
    return rc


@command("simulate")
def cmd_simulate(args: argparse.Namespace) -> int:
    from .cli_physics import plant_from_args, plant_lines, write_plant_outputs
    from .control import make_controller
    from .progress import progress_bar
    from .sim import simulate
    from .sim.log import export_log, run_folder, write_run
    from .sim.simulate import check_within_limits

    # The plotting imports come first, so that a missing extra fails before the simulation.
    if not args.no_plots:
        from .viz import plot_run
    if args.animate:
        from .viz import animate_run
    if args.bag:  # docs/ros.md
        from .ros import bags
        bags.check_available()
    if args.scene is not None:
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
        names = ["log.csv", "summary.json"]
        for fmt in args.export or ():
            names.append(export_log(result, stage / f"log.{fmt}", fmt).name)
        if result.status != "refused":
            if not args.no_plots:
                names += [p.name for p in plot_run(result, robot, stage, fmt=args.plot_format,
                                                   dpi=args.dpi, title=not args.no_title,
                                                   style=args.style).values()]
                # the margins of the stack's safety tasks (docs/safety.md)
                from .viz.safety import plot_run_safety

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
@command("rerun")
def cmd_rerun(args: argparse.Namespace) -> int:
    from .sim.log import load_result
    from .sim.recipe import compare_results, rerun

    saved = load_result(args.run_dir)
    again = rerun(args.run_dir)
    diff = compare_results(saved, again)
    if args.out is not None:
        again.save(args.out)
    same = not diff
    if args.json:
        print(json.dumps({"identical": same, "rows": len(saved.t), "status": again.status,
                          "differences": {k: (None if math.isinf(v) else v)
                                          for k, v in diff.items()}}))
    elif same:
        print(f"reproduced: {len(saved.t)} rows identical bit for bit (status "
              f"{again.status}, {again.steps} steps)")
    else:
        print(f"differs: {', '.join(f'{k} (max {v:.3g})' for k, v in diff.items())}")
    if args.out is not None and not args.json:
        print(f"  wrote {Path(args.out).resolve()}")
    return EXIT_OK if same else EXIT_DIFFERS


# ---------------------------------------------------------------- compare
@command("compare")
def cmd_compare(args: argparse.Namespace) -> int:
    from .model.compare import compare_models
    from .robot import load_robot

    if args.samples < 4:
        raise UsageError(f"rcmarm compare: --samples must be at least 4, got {args.samples}")
    a, b = load_robot(args.model_a), load_robot(args.model_b)
    c = compare_models(a, b, frame_a=args.frame_a, frame_b=args.frame_b,
                       n_samples=args.samples, seed=args.seed)
    if args.json:
        print(json.dumps(c.to_dict(), indent=2))
        return 0

    def ang(x: float) -> str:
        return f"{math.degrees(x):.4g} deg"

    def z(v: float) -> float:  # no "-0.0000", no 1e-16 noise
        return round(v, 6) or 0.0

    def rng(lo: float, hi: float, prism: bool) -> str:
        k, u = (1e3, "mm") if prism else (180 / math.pi, "deg")
        return f"{_fmt(z(lo * k))} .. {_fmt(z(hi * k))} {u}"

    def pose(X: np.ndarray) -> str:
        from scipy.spatial.transform import Rotation

        rv = Rotation.from_matrix(X[:3, :3]).as_rotvec()
        th = float(np.linalg.norm(rv))
        axis = " ".join(f"{z(v):.3f}" for v in rv / max(th, 1e-300))
        rot = f"turned {math.degrees(th):.4g} deg about ({axis})" if th > 1e-9 else "not turned"
        return f"{rot}, moved ({' '.join(f'{z(v * 1e3):.3f}' for v in X[:3, 3])}) mm"

    print(f"A: {args.model_a} ({c.name_a!r}), frame {c.frame_a}")
    print(f"B: {args.model_b} ({c.name_b!r}), frame {c.frame_b}")
    print("T_A(q_A) = X_base T_B(q_B) X_tool, q_B = sign q_A + offset; joints matched along the "
          "chains:")
    wa = max(len("joint A"), *(len(j.joint_a) for j in c.joints)) + 2
    wb = max(len("joint B"), *(len(j.joint_b) for j in c.joints)) + 2
    print(f"  {'joint A':<{wa}}{'joint B':<{wb}}{'sign':>5}{'offset':>14}   "
          f"{'A limits':<24}B limits in A's q")
    for j in c.joints:
        pr = j.type == "prismatic"
        off = f"{z(j.offset * 1e3):.4f} mm" if pr else f"{z(math.degrees(j.offset)):.4f} deg"
        print(f"  {j.joint_a:<{wa}}{j.joint_b:<{wb}}{j.sign:>+5d}{off:>14}   "
              f"{rng(j.lower_a, j.upper_a, pr):<24}{rng(j.lower_b, j.upper_b, pr)}")
    mirrored = [j.joint_a for j in c.joints if j.sign < 0]
    print(f"mirrored joints: {', '.join(mirrored) if mirrored else 'none'}")
    print(f"X_base (B's base in A's): {pose(c.X_base)}")
    print(f"X_tool (A's {c.frame_a} in B's {c.frame_b}): {pose(c.X_tool)}")
    print(f"residual over {c.n_samples} fresh configurations within both models' limits: "
          f"position max {c.max_position * 1e3:.4g} mm, rms {c.rms_position * 1e3:.4g} mm; "
          f"angle max {ang(c.max_angle)}, rms {ang(c.rms_angle)}")
    for alt in c.alternatives:
        m = [j.joint_a for j in alt.joints if j.sign < 0]
        print(f"fits as well (a symmetry): mirrored {', '.join(m) if m else 'none'}, X_base "
              f"{pose(alt.X_base)} (max {alt.max_position * 1e3:.4g} mm)")
    return 0


@command("figure")
def cmd_figure(args: argparse.Namespace) -> int:
    from .viz import figure_home

    robot = _load(args)
    q = _q(robot, args)
    # --dpi is the resolution: the figure keeps its size in inches (1000 x 800 px at 120).
    k = 1.0 if args.dpi is None else args.dpi / 120.0
    path = figure_home(robot, args.out, q=q, dpi=args.dpi, title=False if args.no_title else None,
                       style=args.style, size_px=(round(1000 * k), round(800 * k)))
    print(f"wrote {path}")
    return 0


@command("export")
def cmd_export(args: argparse.Namespace) -> int:
    from .cli_physics import run_export

    return run_export(args)


@command("view")
def cmd_view(args: argparse.Namespace) -> int:
    from .viz.viewer import run_view

    return run_view(args)


@command("serve")
@command("teleop")
@command("keys")
def cmd_drive(args: argparse.Namespace) -> int:
    return args.func(args)


def _model_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", nargs="?", default=None,
                   help="URDF, dVRK DH json, arm description (.toml) or a bundled model's name "
                        "(rcmarm info --list); default: the bundled Arm V1.0")


def _q_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--q", nargs="+", type=float, metavar="Q",
                   help="actuated joint values [rad, m], one per joint (default: home)")


def _figure_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dpi", type=float, default=None,
                   help="resolution of a PNG [dots per inch] (default: the style's)")
    p.add_argument("--no-title", action="store_true", help="no titles (a paper's caption)")
    p.add_argument("--style", default="screen", choices=["screen", "column", "page"],
                   help="screen (default), column (a journal column, 3.5 in wide) or page "
                        "(a full page width, 7.16 in)")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = _Parser(prog="rcmarm", description="Kinematics, control and simulation of "
                     "surgical robot arms with a remote center of motion.")
    parser.add_argument("--version", action="version", version=f"rcmarm {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("info", help="joints, limits, coupling, frames and the RCM check")
    _model_arg(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--list", action="store_true", help="list the bundled models")

    p = sub.add_parser("compare", help="relate two models of one arm (e.g. URDF and DH): joint "
                                       "signs and offsets, base and tool transforms, residuals")
    p.add_argument("model_a", metavar="A", help="model A (a file or a bundled name)")
    p.add_argument("model_b", metavar="B", help="model B (a file or a bundled name)")
    p.add_argument("--frame-a", help="A's frame to align (default: its tip, else its end "
                                     "effector, else the most distal frame)")
    p.add_argument("--frame-b", help="B's frame to align (default: as for A)")
    p.add_argument("--samples", type=int, default=60,
                   help="configurations fitted, and as many for the residuals (default 60)")
    p.add_argument("--seed", type=int, default=0, help="of the random configurations")
    p.add_argument("--json", action="store_true", help="print one JSON object")

    p = sub.add_parser("fk", help="forward kinematics: poses in the base frame")
    _model_arg(p)
    _q_arg(p)
    p.add_argument("--frame", help="one frame (default: p_car, RCM, end effector, tip)")
    p.add_argument("--all", action="store_true", help="every frame")
    p.add_argument("--json", action="store_true", help="print one JSON object")

    p = sub.add_parser("jacobian", help="geometric Jacobian, rows [v; w], base frame")
    _model_arg(p)
    _q_arg(p)
    p.add_argument("--frame", help="Jacobian of this frame's origin, all actuated joints "
                                   "(default without an arm description: the most distal "
                                   "frame)")
    p.add_argument("--which", choices=["car5", "car6", "rcm", "all"],
                   help="the document's named Jacobian (default: all)")
    p.add_argument("--json", action="store_true", help="print one JSON object")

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
    p.add_argument("--mode", default="spherical",
                   choices=["spherical", "cartesian5", "cartesian6", "full"],
                   help="control mode (default: spherical)")
    p.add_argument("--out", default="rcmarm_run", help="output folder (default: rcmarm_run)")
    p.add_argument("--q0", nargs="+", type=float, metavar="Q",
                   help="start configuration (default: the arm's home)")
    p.add_argument("--max-time", type=float, default=10.0, help="simulated time limit [s]")
    p.add_argument("--log-every", type=int, default=1, metavar="K",
                   help="log every K-th step only (plus the waypoints and the last step; "
                        "default: every step)")
    p.add_argument("--servo-tau", type=float, default=None,
                   help="first-order joint servo time constant [s] (default: kinematic)")
    p.add_argument("--solver", default="dls", choices=["dls", "pinv"],
                   help="joint-rate solver (default: dls)")
    p.add_argument("--params", help="TOML file of controller parameters")
    for name, unit in (("dt", "s"), ("v_max", "m/s"), ("w_max", "rad/s"), ("p_eps", "m"),
                       ("theta_eps", "rad"), ("n_t", "cycles"), ("n_r", "cycles")):
        p.add_argument("--" + name.replace("_", "-"), dest=name, type=float,
                       help=f"controller parameter {name} [{unit}]")
    p.add_argument("--stack", help="mode full: task stack, e.g. 'rcm,pose,limit_avoidance' "
                                   "(the default) or a TOML file; 'none': plain minimum-norm "
                                   "J_all (the RCM is not held)")
    p.add_argument("--algorithm", help="mode full: task-priority algorithm: sns (default), hqp, "
                                       "robust, nullspace, gradient")
    p.add_argument("--jaw", type=float, default=None,
                   help="a gripper command: the gripper joints move to this value [rad] at "
                        "their velocity limit (no controller ever moves them)")
    p.add_argument("--backend", default="auto", choices=["auto", "fast", "reference"],
                   help="auto (default): the compiled core where it has the parts, else numpy; "
                        "fast: the compiled core or an error naming what it lacks; reference: "
                        "numpy")
    p.add_argument("--animate", action="store_true", help="also write animation.gif")
    p.add_argument("--no-plots", action="store_true", help="write the log only")
    _figure_args(p)
    p.add_argument("--plot-format", default="png", choices=["png", "pdf", "svg"],
                   help="format of the plots (default: png)")
    p.add_argument("--export", nargs="+", choices=["parquet", "mat", "npz", "csv"],
                   metavar="FMT", help="also write the log as log.FMT: parquet (pyarrow), "
                                       "mat (MATLAB), npz, csv")
    p.add_argument("--exit-zero", action="store_true",
                   help="exit 0 when the target is not reached or refused (default: 3 / 4)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--bag", help="also record the run as a ROS bag with the dVRK's topics: "
                                 "FILE.mcap (ROS 2), FILE.bag (ROS 1) or a folder (docs/ros.md)")
    from .cli_physics import add_plant_arguments

    add_plant_arguments(p)

    p = sub.add_parser("rerun", help="run a saved run again from its recipe and check that "
                                     "the log is the same bit for bit")
    p.add_argument("run_dir", metavar="DIR", help="a run folder (rcmarm simulate --out)")
    p.add_argument("--out", help="also write the new run into this folder")
    p.add_argument("--json", action="store_true", help="print one JSON object")

    p = sub.add_parser("figure", help="figures of the arm")
    p.add_argument("kind", choices=["home"], help="home: the home configuration with the "
                                                  "base, p_car, RCM and end-effector frames")
    _model_arg(p)
    _q_arg(p)
    p.add_argument("--out", default="home.png",
                   help="file to write; its suffix gives the format: .png, .pdf, .svg "
                        "(default: home.png)")
    _figure_args(p)

    from .drive.cli import add_drive_commands
    from .viz.viewer import add_view_command

    add_view_command(sub)
    add_drive_commands(sub)
    from .cli_physics import add_export_command

    add_export_command(sub)
    from .study.cli import add_study_commands  # workspace, ports, sweep, design

    _COMMANDS.update(add_study_commands(sub))
    from .ros.cli import add_ros_commands  # replay, ros

    _COMMANDS.update(add_ros_commands(sub))
    return parser


def _print_warnings(caught: list[warnings.WarningMessage]) -> None:
    seen = set()
    for w in caught:
        msg = str(w.message)
        if msg not in seen:
            seen.add(msg)
            print(f"rcmarm: warning: {msg}", file=sys.stderr)


def _error_line(e: BaseException) -> str:
    """The one error line: ``rcmarm: error: <subcommand>: <message>``."""
    msg = str(e)
    if msg.startswith("rcmarm: "):  # the top-level parser's "rcmarm: message"
        msg = msg[len("rcmarm: "):]
    elif msg.startswith("rcmarm "):  # "rcmarm simulate: message"
        msg = msg[len("rcmarm "):]
    return ERROR_PREFIX + msg


def _on_sigterm(signum: int, frame: object) -> None:
    raise Terminated()


def _quiet_stdout() -> None:
    """After a broken pipe: stdout to /dev/null, so that the flush at exit stays quiet."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # pragma: no cover - no real stdout
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI (see the module's doc for the exit codes). Warnings are printed after a
    command that succeeds; a failed command prints only its one-line error (the viewer, which
    runs until stopped, prints them as they come)."""
    from .control.controller import SlowPathWarning

    main_thread = threading.current_thread() is threading.main_thread()
    old_term = signal.signal(signal.SIGTERM, _on_sigterm) if main_thread else None
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("default")
            # an option chosen on the command line (pinv, hqp) runs in numpy: no notice needed
            warnings.simplefilter("ignore", SlowPathWarning)
            try:
                parser = build_parser()
                args = parser.parse_args(argv)
                if args.command is None:
                    parser.print_help()
                    return EXIT_USAGE
                if args.command == "view":
                    _print_warnings(caught)
                    warnings.showwarning = lambda m, *a, **k: _print_warnings(
                        [warnings.WarningMessage(m, UserWarning, "", 0)])
                rc = _COMMANDS[args.command](args)
                sys.stdout.flush()  # a closed pipe shows here, inside the handlers
            except BrokenPipeError:
                _quiet_stdout()
                return EXIT_BROKEN_PIPE
            except (UsageError, RcmarmError, OSError) as e:
                print(_error_line(e), file=sys.stderr)
                return EXIT_USAGE
            except KeyboardInterrupt:
                print("rcmarm: interrupted", file=sys.stderr)
                return EXIT_INTERRUPTED
            except Terminated:
                print("rcmarm: terminated", file=sys.stderr)
                return EXIT_TERMINATED
        _print_warnings(caught)
        return rc
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, old_term)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
