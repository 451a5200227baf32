"""The ROS commands of the CLI: ``rcmarm replay BAG`` and ``rcmarm ros`` (docs/ros.md);
:func:`register` adds them."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable

__all__ = ["register", "add_ros_commands", "cmd_replay", "cmd_ros"]


def add_ros_commands(sub) -> dict[str, Callable[[argparse.Namespace], int]]:
    """Add ``replay`` and ``ros`` to the CLI's subparsers; return their functions by name."""
    p = sub.add_parser(
        "replay", help="check a dVRK recording (ROS bag): FK of measured_js against "
                       "measured_cp, the RCM, joint limits and velocities",
        description="Read one arm's measured_js and measured_cp from a ROS 1 .bag or a ROS 2 "
                    "bag (.mcap, .db3 or its folder), recompute the forward kinematics of the "
                    "recorded joints with the model and report the difference from the "
                    "recorded pose, the instrument line's distance from the RCM, and the "
                    "samples past a joint limit or above a velocity limit.")
    p.add_argument("bag", metavar="BAG", help="a .bag, .mcap or .db3 file or a ROS 2 bag folder")
    p.add_argument("--arm", required=True, metavar="MODEL",
                   help="the arm's model (a bundled name such as dvrk_psm_classic, or a .toml)")
    p.add_argument("--namespace", help="the arm's namespace in the bag, e.g. PSM1 (default: "
                                       "the one arm it holds)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC",
                   help="the measured_js topic and optionally the measured_cp topic (instead "
                        "of --namespace)")
    p.add_argument("--plots", metavar="FILE",
                   help="also plot the replay into FILE (.png, .pdf, .svg; the viz extra)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")

    from ..ros.bridge import add_ros_parser

    add_ros_parser(sub)
    return {"replay": cmd_replay, "ros": cmd_ros}


def _mm(x: float | None) -> str:
    return "n/a" if x is None else f"{x * 1e3:.4g} mm"


def _deg(x: float | None) -> str:
    return "n/a" if x is None else f"{math.degrees(x):.4g} deg"


def cmd_replay(args: argparse.Namespace) -> int:
    from ..robot import load_robot
    from ..ros.bags import read_bag, replay

    robot = load_robot(args.arm)
    if robot.arm is None:
        from ..exceptions import ArmDescriptionError

        raise ArmDescriptionError(f"rcmarm replay: --arm {args.arm} has no arm description "
                                  "(give its .toml or a bundled arm)")
    if args.plots:  # a missing extra fails before the bag is read
        from .._optional import require

        with require("viz", "plotting"):
            import matplotlib  # noqa: F401
    rec = read_bag(args.bag, namespace=args.namespace, topics=args.topics)
    rep = replay(rec, robot)
    s = rep.summary
    if args.plots:
        from ..ros.bags import plot_replay

        s["plots"] = str(plot_replay(rep, args.plots))
    if args.json:
        print(json.dumps(s))
        return 0
    js, cp = s["measured_js"], s["measured_cp"]
    print(f"{s['bag']} ({s['format']}), arm {s['namespace']}: {js['messages']} measured_js "
          f"over {js['duration']:.3f} s, {cp['messages']} measured_cp ({cp['paired']} paired by "
          f"{cp.get('pairing', 'time')}" + (f", {cp['unpaired']} without a joint sample"
                                            if cp["unpaired"] else "") + ")")
    print(f"  joints matched {s['joint_order']}")
    fp, fo = s["fk_position_error"], s["fk_orientation_error"]
    print(f"  FK of measured_js vs measured_cp: position max {_mm(fp['max'])}, rms "
          f"{_mm(fp['rms'])}; orientation max {_deg(fo['max'])}, rms {_deg(fo['rms'])}")
    print(f"  instrument line from the RCM (first sample's): max "
          f"{_mm(s['incision_distance_max'])}")
    print(f"  velocities: {s['velocity_source']}")
    for j in s["joints"]:
        lim = (f"{j['max_velocity']:.4g} of {j['velocity_limit']:.4g}"
               if j["velocity_limit"] else f"{j['max_velocity']:.4g} (no limit)")
        flags = []
        if j["outside_limits"]:
            flags.append(f"{j['outside_limits']} samples outside its limits (worst "
                         f"{j['worst_excess']:.3g})")
        if j["above_velocity_limit"]:
            flags.append(f"{j['above_velocity_limit']} samples above its velocity limit")
        print(f"  {j['name']}: [{j['min']:.4g}, {j['max']:.4g}] within [{j['lower']:.4g}, "
              f"{j['upper']:.4g}], |v| max {lim}" + ("; " + "; ".join(flags) if flags else ""))
    if "plots" in s:
        print(f"  wrote {s['plots']}")
    return 0


def cmd_ros(args: argparse.Namespace) -> int:
    from ..ros.bridge import run_ros

    return run_ros(args)


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``replay`` and ``ros`` (each parser's ``func`` its command)."""
    for name, func in add_ros_commands(sub).items():
        sub.choices[name].set_defaults(func=func)
