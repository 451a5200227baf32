"""``rcmarm view``: the browser viewer (:class:`rcmarm.viz.viewer.Viewer`, or with ``--scene``
:class:`rcmarm.viz.scene_viewer.SceneViewer`), served until Ctrl-C."""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ._base import control_modes

__all__ = ["register", "run_view", "run_scene_view", "add_view_command"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``rcmarm view`` to the CLI's subparsers (``run_view`` runs it)."""
    p = subparsers.add_parser(
        "view", help="interactive 3-D viewer in the browser (viser)",
        description="Serve a web page showing the arm: joint sliders, a draggable target the "
                    "arm follows with resolved rates, frames, the RCM point; or replay a "
                    "saved run. Serves until Ctrl-C.")
    p.add_argument("model", nargs="?", default=None,
                   help="URDF or arm description (.toml); default: the bundled Arm V1.0")
    p.add_argument("--port", type=int, default=8080, help="TCP port (default 8080; 0: any)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1; others are reachable from the "
                        "network and warn)")
    p.add_argument("--log", metavar="RUN_DIR", default=None,
                   help="replay a saved `rcmarm simulate` output folder (with --scene: of "
                        "`rcmarm simulate --scene`)")
    p.add_argument("--mode", choices=control_modes(), default=None,
                   help="control mode of the target gizmo (default spherical; with --log, "
                        "the run's)")
    c = p.add_argument_group("a live arm (docs/viewer.md)")
    c.add_argument("--connect", metavar="ADDRESS", default=None,
                   help="follow an arm served by `rcmarm serve` (tcp://HOST:PORT): its measured "
                        "joints, live (give its MODEL unless it is the bundled one)")
    c.add_argument("--arm", default="arm", help="with --connect: the served arm's name "
                                               "(default arm)")
    c.add_argument("--keys", metavar="DIR", default=None,
                   help="with --connect: the CURVE keys of `rcmarm keys DIR`")
    c.add_argument("--client", default="client",
                   help="with --connect and --keys: this client's key name (default client)")
    g = p.add_argument_group("scenes (several arms, docs/viewer.md)")
    g.add_argument("--scene", metavar="FILE", default=None,
                   help="a scene TOML: every arm at its base pose, the fixtures (give no MODEL)")
    g.add_argument("--run", action="store_true",
                   help="with --scene: simulate the scene (rcmarm simulate --scene) and play it")
    g.add_argument("--max-time", type=float, default=5.0,
                   help="with --scene: simulated time of --run and of the Simulate button [s] "
                        "(default 5)")
    g.add_argument("--allow-start-in-collision", action="store_true",
                   help="with --scene --run: run a scene that starts in collision")
    g.add_argument("--capsules", action="store_true",
                   help="with --scene: draw each arm's collision capsules")
    p.set_defaults(func=run_view)


def _serve(viewer: Any, remote: Any = None) -> int:
    """Serve ``viewer`` until Ctrl-C, then close it (and the followed ``remote`` arm); 0."""
    try:
        viewer.serve_forever()
    except KeyboardInterrupt:
        print("rcmarm view: stopped", file=sys.stderr)
    finally:
        viewer.close()
        if remote is not None:
            remote.close()
    return 0


def run_view(args: argparse.Namespace) -> int:
    """Run ``rcmarm view``: start the viewer, print its URL, serve until Ctrl-C. Returns 0.

    Raises:
        RcmarmError: bad model, port in use, malformed run (the CLI prints one line, exit 2).
    """
    from ..exceptions import ViewerError
    from ..viz.viewer import Viewer

    if getattr(args, "scene", None) is not None:
        return run_scene_view(args)
    for opt in ("run", "capsules"):
        if getattr(args, opt, False):
            raise ViewerError(f"rcmarm view: --{opt} needs --scene FILE")
    remote = None
    if args.connect is not None:
        if args.log is not None:
            raise ViewerError("rcmarm view: --connect follows a live arm, --log replays a saved "
                              "run; give one")
        from ..drive.client import connect

        remote = connect(args.connect, args.arm, keys=args.keys, client=args.client)
    elif args.keys is not None or args.arm != "arm":
        raise ViewerError("rcmarm view: --arm and --keys need --connect ADDRESS")
    try:
        viewer = Viewer(args.model, host=args.host, port=args.port,
                        mode=args.mode or "spherical", run=args.log)
    except BaseException:
        if remote is not None:
            remote.close()
        raise
    what = f"replaying {args.log}" if args.log else f"mode {viewer.mode or '-'}"
    if remote is not None:
        try:
            viewer.follow(remote)
        except BaseException:
            viewer.close()
            remote.close()
            raise
        what = f"following {args.arm} at {args.connect}"
    print(f"rcmarm view: {viewer.robot.name} ({what}) at {viewer.url}  (Ctrl-C to stop)",
          flush=True)
    return _serve(viewer, remote)


def run_scene_view(args: argparse.Namespace) -> int:
    """``rcmarm view --scene FILE [--run [--max-time T] | --log RUN_DIR] [--capsules]``: serve
    the scene (simulated first with ``--run``; a saved ``rcmarm simulate --scene`` run played
    with ``--log``) until Ctrl-C. Returns 0.

    Raises:
        RcmarmError: a model with --scene, --log or --mode with --scene, a bad scene file, a
            bad --max-time, a port in use (the CLI prints one line, exit 2).
    """
    from ..exceptions import RcmarmWarning, SceneError, ViewerError
    from ..scene import load_scene, load_scene_run, simulate_scene
    from ..viz.scene_viewer import SceneViewer

    for opt, bad in (("MODEL", args.model is not None), ("--mode", args.mode is not None)):
        if bad:
            raise ViewerError(f"rcmarm view: --scene names its arms' models and has no "
                              f"{opt}; give only the scene file")
    if args.run and args.log is not None:
        raise ViewerError("rcmarm view: --run simulates the scene, --log replays a saved run; "
                          "give one")
    if args.run and not (np.isfinite(args.max_time) and args.max_time > 0):
        raise ViewerError(f"rcmarm view: --max-time must be a positive number of seconds, got "
                          f"{args.max_time}")
    p = Path(args.scene)
    if not p.is_file():
        raise SceneError(f"scene file not found: {p}")
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r".*mesh file\(s\) not found",
                                category=RcmarmWarning)
        scene = load_scene(p)
    result = None
    if args.log is not None:
        result = load_scene_run(args.log)
    if args.run:
        print(f"rcmarm view: simulating {p.name} ({args.max_time:g} s)...", file=sys.stderr,
              flush=True)
        result = simulate_scene(scene, max_time=args.max_time,
                                allow_start_in_collision=args.allow_start_in_collision)
    viewer = SceneViewer(scene, host=args.host, port=args.port, result=result,
                         max_time=args.max_time, capsules=args.capsules)
    arms = ", ".join(a.name for a in scene.arms)
    what = (f"playing {'run ' + str(args.log) if args.log else 'a run'} of {result.t[-1]:.3g} s"
            if result is not None else "at q0")
    print(f"rcmarm view: scene {p.name} ({arms}; {what}) at {viewer.url}  (Ctrl-C to stop)",
          flush=True)
    return _serve(viewer)


#: The name this command's registration had in ``rcmarm.viz.viewer``.
add_view_command = register
