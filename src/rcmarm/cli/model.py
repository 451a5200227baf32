"""``rcmarm info``, ``compare``, ``fk`` and ``jacobian``: a model, its kinematics and how two
models of one arm relate."""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings

import numpy as np

from ._base import (
    UsageError,
    _fmt,
    _load,
    _matrix,
    _model_arg,
    _print_matrix,
    _q,
    _q_arg,
    arm_jacobians,
)

__all__ = ["register"]


# ---------------------------------------------------------------- info
def _coupling_json(m) -> dict | None:
    """A coupled joint's relation for ``info --json``: its source, or its terms."""
    from ..model.coupling import LinearCoupling

    if m is None:
        return None
    if isinstance(m, LinearCoupling):
        return {"terms": [{"joint": j, "multiplier": v} for j, v in m.terms],
                "offset": m.offset}
    return {"joint": m.joint, "multiplier": m.multiplier, "offset": m.offset}


def _list_models() -> int:
    from ..model.loader import bundled_model_summary, bundled_models

    models = bundled_models()
    width = max(len(n) for n in models)
    print("bundled models (rcmarm info NAME, rcmarm.load_robot(\"NAME\")):")
    for name in models:
        print(f"  {name:<{width}}  {bundled_model_summary(name)}")
    return 0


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
    from ..model.coupling import LinearCoupling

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
def cmd_fk(args: argparse.Namespace) -> int:
    robot = _load(args)
    q = _q(robot, args)
    if args.q is not None:  # FK is defined outside the limits too: computed, with a warning
        from ..model import RcmarmWarning
        from ..sim.simulate import limit_violations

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


# ---------------------------------------------------------------- compare
def cmd_compare(args: argparse.Namespace) -> int:
    from ..model.compare import compare_models
    from ..robot import load_robot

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


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``info``, ``compare``, ``fk`` and ``jacobian``."""
    p = sub.add_parser("info", help="joints, limits, coupling, frames and the RCM check")
    _model_arg(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--list", action="store_true", help="list the bundled models")
    p.set_defaults(func=cmd_info)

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
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("fk", help="forward kinematics: poses in the base frame")
    _model_arg(p)
    _q_arg(p)
    p.add_argument("--frame", help="one frame (default: p_car, RCM, end effector, tip)")
    p.add_argument("--all", action="store_true", help="every frame")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_fk)

    p = sub.add_parser("jacobian", help="geometric Jacobian, rows [v; w], base frame")
    _model_arg(p)
    _q_arg(p)
    p.add_argument("--frame", help="Jacobian of this frame's origin, all actuated joints "
                                   "(default without an arm description: the most distal "
                                   "frame)")
    p.add_argument("--which", choices=arm_jacobians(),
                   help="the document's named Jacobian (default: all)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_jacobian)
