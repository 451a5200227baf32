"""The ``rcmarm`` command line.

Every error a user can cause prints one line on stderr and exits with code 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from collections.abc import Callable, Sequence

import numpy as np

from .exceptions import RcmarmError

_COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {}


class UsageError(Exception):
    """A command-line usage error (bad flags)."""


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
    from .model.loader import load_robot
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
@command("info")
def cmd_info(args: argparse.Namespace) -> int:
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
                 "coupling": (None if j.name not in c.mimics() else
                              {"joint": c.mimics()[j.name].joint,
                               "multiplier": c.mimics()[j.name].multiplier,
                               "offset": c.mimics()[j.name].offset})}
                for j in robot.urdf.joints],
            "coupling_matrix": _matrix(c.A),
            "frames": list(robot.frame_names),
        }
        if robot.arm is not None:
            a = robot.arm
            out["arm"] = {
                "eef_frame": robot.frame_names[a.eef_frame],
                "rcm_frame": robot.frame_names[a.rcm_frame],
                "cartesian_joints": [robot.actuated_joint_names[i] for i in a.cartesian],
                "spherical_joints": [robot.actuated_joint_names[i] for i in a.spherical],
                "home": [float(v) for v in a.home],
                "rcm_check": {"max_axis_distance": check.max_axis_distance,
                              "max_rcm_motion": check.max_rcm_motion,
                              "n_samples": check.n_samples},
            }
        print(json.dumps(out, indent=2))
        return 0
    print(f"robot {robot.name!r}: {robot.n} actuated joints, {len(robot.joint_names)} moving "
          f"URDF joints, {robot.tree.n_frames} frames (root {robot.frame_names[0]!r})")
    print(f"\n{'joint':<22}{'type':<11}{'parent -> child':<40}{'lower':>10}{'upper':>10}"
          f"{'velocity':>10}  coupling")
    mim = c.mimics()
    for j in robot.urdf.joints:
        cp = ""
        if j.name in mim:
            m = mim[j.name]
            cp = f"= {m.multiplier:g}·{m.joint}" + (f" + {m.offset:g}" if m.offset else "")
        elif j.type != "fixed":
            cp = f"q[{robot.actuated_joint_names.index(j.name)}]"
        pc = f"{j.parent} -> {j.child}"
        lim = ("", "", "") if j.type == "fixed" else (_fmt(j.lower), _fmt(j.upper),
                                                      _fmt(j.velocity))
        print(f"{j.name:<22}{j.type:<11}{pc:<40}{lim[0]:>10}{lim[1]:>10}{lim[2]:>10}  {cp}")
    print(f"\ncoupling A: {c.A.shape[0]}x{c.A.shape[1]} (q_urdf = A q + b)")
    print(f"frames: {', '.join(robot.frame_names)}")
    if robot.arm is not None:
        a = robot.arm
        names = robot.actuated_joint_names
        print("\narm parts:")
        print(f"  end effector frame : {robot.frame_names[a.eef_frame]}")
        print(f"  RCM frame          : {robot.frame_names[a.rcm_frame]}")
        print(f"  p_car (roll origin): {robot.frame_names[a.car_frame]}")
        print(f"  cartesian joints   : {', '.join(names[i] for i in a.cartesian) or '-'}")
        print(f"  spherical + wrist  : {', '.join(names[i] for i in a.spherical)}")
        print(f"  home q             : {' '.join(f'{v:g}' for v in a.home)}")
        status = "ok" if check.ok else "WARNING: not a true RCM (above 1e-6 m)"
        print(f"RCM check ({check.n_samples} samples of roll, pitch, insertion, instrument roll): "
              f"instrument axis within {check.max_axis_distance:.3g} m of the RCM point, RCM "
              f"point moved {check.max_rcm_motion:.3g} m: {status}")
        if not check.ok:
            print(f"rcmarm: warning: instrument axis passes {check.max_axis_distance:.3g} m from "
                  "the RCM point (above 1e-6 m)", file=sys.stderr)
    return 0


# ---------------------------------------------------------------- fk
@command("fk")
def cmd_fk(args: argparse.Namespace) -> int:
    robot = _load(args)
    q = _q(robot, args)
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
@command("jacobian")
def cmd_jacobian(args: argparse.Namespace) -> int:
    robot = _load(args)
    q = _q(robot, args)
    if args.frame is not None and args.which is not None:
        raise UsageError("rcmarm jacobian: give --frame or --which, not both")
    if args.frame is not None or robot.arm is None:
        frame = args.frame if args.frame is not None else robot.frame_names[-1]
        J = robot.jacobian(q, frame)
        cols = list(robot.actuated_joint_names)
        what = {"frame": robot.frame_names[robot.frame_id(frame)]}
    else:
        which = args.which or "all"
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


def _model_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", nargs="?", default=None,
                   help="URDF or arm description (.toml); default: the bundled Arm V1.0")


def _q_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--q", nargs="+", type=float, metavar="Q",
                   help="actuated joint values [rad, m], one per joint (default: home)")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = _Parser(prog="rcmarm", description="Kinematics, control and simulation of "
                     "surgical robot arms with a remote center of motion.")
    parser.add_argument("--version", action="version", version=f"rcmarm {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("info", help="joints, limits, coupling, frames and the RCM check")
    _model_arg(p)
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
    p.add_argument("--frame", help="Jacobian of this frame's origin, all actuated joints")
    p.add_argument("--which", choices=["car5", "car6", "rcm", "all"],
                   help="the document's named Jacobian (default: all)")
    p.add_argument("--json", action="store_true", help="print one JSON object")

    return parser


def _warn_line(message, category, filename, lineno, file=None, line=None):
    print(f"rcmarm: warning: {message}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    warnings.showwarning = _warn_line
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 2
        return _COMMANDS[args.command](args)
    except UsageError as e:
        print(f"{e}", file=sys.stderr)
        return 2
    except (RcmarmError, OSError) as e:
        print(f"rcmarm: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rcmarm: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
