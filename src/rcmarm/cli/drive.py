"""``rcmarm serve``, ``rcmarm teleop`` and ``rcmarm keys``: the drive commands of the CLI
(:func:`register`)."""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from ..exceptions import RcmarmError
from ..hosts import is_loopback
from ._base import plants, tool_modes

__all__ = ["register", "add_drive_commands", "run_serve", "run_teleop", "run_keys"]


def add_drive_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "serve", help="serve arms on the network (ZeroMQ): CRTK-style commands, docs/drive.md",
        description="Run each arm's control loop and answer rcmarm.connect() clients until "
                    "Ctrl-C. Binds 127.0.0.1 unless --host says otherwise.")
    p.add_argument("model", nargs="?", default=None,
                   help="the arm's model (default: the bundled Arm V1.0)")
    p.add_argument("--name", default="arm", help="the arm's name for clients (default: arm)")
    p.add_argument("--arm", action="append", default=[], metavar="NAME=MODEL",
                   help="another arm to serve (repeatable), e.g. psm2=dvrk_psm_si")
    p.add_argument("--port", type=int, default=5555, help="TCP port (default 5555; 0: any)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1; ::1 for IPv6 loopback; others "
                        "are reachable from the network and need --keys or --insecure)")
    p.add_argument("--keys", default=None, metavar="DIR",
                   help="CURVE keys written by `rcmarm keys DIR`: clients are authenticated "
                        "(DIR/clients/*.key) and every message is encrypted")
    p.add_argument("--insecure", action="store_true",
                   help="serve beyond loopback without keys (no authentication, no "
                        "encryption: anyone on the network can drive the arm)")
    p.add_argument("--lease", type=float, default=2.0,
                   help="seconds a client keeps control of an arm after its last request "
                        "(default 2)")
    _loop_args(p)
    p.set_defaults(func=run_serve)

    p = sub.add_parser(
        "keys", help="write CURVE keys for `rcmarm serve --keys DIR` and its clients",
        description="Write DIR/server.key (public: give it to every client), "
                    "DIR/server.key_secret (the server's), DIR/clients/NAME.key (the allowed "
                    "clients) and DIR/NAME.key_secret (give each to its client).")
    p.add_argument("dir", help="directory to write the keys into")
    p.add_argument("--client", action="append", default=[], metavar="NAME",
                   help="a client to allow (repeatable; default: one named 'client')")
    p.add_argument("--force", action="store_true", help="replace existing keys")
    p.set_defaults(func=run_keys)

    p = sub.add_parser(
        "teleop", help="teleoperate an arm from the browser viewer's gizmo (the master)",
        description="Serve the viewer with a teleoperation panel: the gizmo is the master, "
                    "the arm follows by scaled increments; clutch and scale in the panel.")
    p.add_argument("model", nargs="?", default=None,
                   help="the arm's model (default: the bundled Arm V1.0)")
    p.add_argument("--scale", type=float, default=0.2,
                   help="tool motion per master motion (default 0.2)")
    p.add_argument("--port", type=int, default=8080, help="viewer TCP port (default 8080)")
    p.add_argument("--host", default="127.0.0.1", help="viewer address (default 127.0.0.1)")
    _loop_args(p)
    p.set_defaults(func=run_teleop)


def _loop_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", default="spherical", choices=tool_modes(),
                   help="control mode of Cartesian commands (default: spherical)")
    p.add_argument("--rate", type=float, default=1000.0,
                   help="control loop rate [Hz] (default 1000)")
    p.add_argument("--plant", default="kinematic", choices=plants(),
                   help="what the loop drives: kinematic (default; q follows the set-point) or "
                        "mujoco (physics: inertia, gravity, servos)")
    p.add_argument("--realtime", action="store_true",
                   help="run the loop thread under SCHED_FIFO where permitted")


def _check_port(port: int) -> None:
    if not 0 <= port <= 65535:
        raise RcmarmError(f"--port must be 0..65535, got {port}")


def _warn_host(host: str, what: str) -> None:
    if not is_loopback(host):
        print(f"rcmarm: warning: {what} at {host} is reachable from the network; it has no "
              "authentication", file=sys.stderr)


def run_keys(args: argparse.Namespace) -> int:
    from ..drive.keys import make_keys

    clients = args.client or ["client"]
    d = make_keys(args.dir, clients, force=args.force)
    print(f"rcmarm keys: server key pair and {len(clients)} client key pair(s) "
          f"({', '.join(clients)}) in {d}")
    print(f"  server: --keys {d}; each client: {d / 'server.key'} and its NAME.key_secret")
    return 0


def _arm_specs(args: argparse.Namespace) -> list[tuple[str, str | None]]:
    specs: list[tuple[str, str | None]] = [(args.name, args.model)]
    for s in args.arm:
        name, sep, model = s.partition("=")
        if not sep or not name or not model:
            raise RcmarmError(f"--arm takes NAME=MODEL, got {s!r}")
        specs.append((name, model))
    names = [n for n, _ in specs]
    if len(set(names)) != len(names):
        raise RcmarmError(f"two arms share a name: {', '.join(names)}")
    return specs


def _stop_on_sigterm(stop) -> None:
    """SIGTERM stops like Ctrl-C (a service manager's stop)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *a: stop())


def run_serve(args: argparse.Namespace) -> int:
    from ..drive.arm import Arm
    from ..drive.server import Server

    _check_port(args.port)
    host = f"[{args.host}]" if ":" in args.host else args.host
    if not is_loopback(args.host) and args.keys is None and not args.insecure:
        raise RcmarmError(f"refusing to serve at {args.host} without keys: it is reachable "
                          "from the network; pass --keys DIR (rcmarm keys DIR) or --insecure")
    if args.keys is None:
        _warn_host(args.host, "the arm server")
    arms = [Arm(model, name=name, mode=args.mode, rate=args.rate, plant=args.plant,
                realtime=args.realtime) for name, model in _arm_specs(args)]
    server = Server(arms, f"tcp://{host}:{args.port}", keys=args.keys,
                    insecure=args.insecure, lease=args.lease)
    address = server.bind()
    _stop_on_sigterm(server._stop.set)
    for a in arms:
        print(f"rcmarm serve: arm {a.name!r} ({a.robot.name}, {a.controller.name}, "
              f"{a.rate:g} Hz, {a.plant.name} plant) at {address}"
              + (" (CURVE)" if args.keys else ""), flush=True)
    print("rcmarm serve: Ctrl-C to stop", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
    print("rcmarm serve: stopped", file=sys.stderr)
    return 0


def run_teleop(args: argparse.Namespace) -> int:
    from ..drive.arm import Arm
    from ..viz.viewer import Viewer

    _check_port(args.port)
    _warn_host(args.host, "the viewer")
    arm = Arm(args.model, mode=args.mode, rate=args.rate, plant=args.plant,
              realtime=args.realtime)
    viewer = Viewer(arm.robot, host=args.host, port=args.port, mode=args.mode)
    try:
        viewer.attach_teleop(arm, scale=args.scale)
        _stop_on_sigterm(viewer._stop.set)
        print(f"rcmarm teleop: {arm.robot.name} at {viewer.url}  (the gizmo is the master; "
              "Ctrl-C to stop)", flush=True)
        viewer.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        viewer.close()
        arm.stop()
    print("rcmarm teleop: stopped", file=sys.stderr)
    return 0


#: The CLI's registration of this module's commands (:mod:`rcmarm.cli`).
register = add_drive_commands
