"""``rcmarm view``: the browser viewer (:class:`rcmarm.viz.viewer.Viewer`, or with ``--scene``
:class:`rcmarm.viz.scene_viewer.SceneViewer`), served until Ctrl-C."""

from __future__ import annotations

import argparse
import sys

from ._base import control_modes

__all__ = ["register", "run_view", "add_view_command"]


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
    g = p.add_argument_group("scenes (several arms, docs/viewer.md)")
    g.add_argument("--scene", metavar="FILE", default=None,
                   help="a scene TOML: every arm at its base pose, the fixtures (give no MODEL)")
    g.add_argument("--run", action="store_true",
                   help="with --scene: simulate the scene (rcmarm simulate --scene) and play it")
    g.add_argument("--max-time", type=float, default=5.0,
                   help="with --scene: simulated time of --run and of the Simulate button [s] "
                        "(default 5)")
    g.add_argument("--capsules", action="store_true",
                   help="with --scene: draw each arm's collision capsules")
    p.set_defaults(func=run_view)


def run_view(args: argparse.Namespace) -> int:
    """Run ``rcmarm view``: start the viewer, print its URL, serve until Ctrl-C. Returns 0.

    Raises:
        RcmarmError: bad model, port in use, malformed run (the CLI prints one line, exit 2).
    """
    from ..exceptions import ViewerError
    from ..viz.viewer import Viewer

    if getattr(args, "scene", None) is not None:
        from ..viz.scene_viewer import run_scene_view

        return run_scene_view(args)
    for opt in ("run", "capsules"):
        if getattr(args, opt, False):
            raise ViewerError(f"rcmarm view: --{opt} needs --scene FILE")
    viewer = Viewer(args.model, host=args.host, port=args.port,
                    mode=args.mode or "spherical", run=args.log)
    what = f"replaying {args.log}" if args.log else f"mode {viewer.mode or '-'}"
    print(f"rcmarm view: {viewer.robot.name} ({what}) at {viewer.url}  (Ctrl-C to stop)",
          flush=True)
    try:
        viewer.serve_forever()
    except KeyboardInterrupt:
        print("rcmarm view: stopped", file=sys.stderr)
    finally:
        viewer.close()
    return 0


#: The name this command's registration had in ``rcmarm.viz.viewer``.
add_view_command = register
