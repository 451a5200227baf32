"""The physics parts of the command line: ``rcmarm simulate --plant mujoco ...`` (its options
and outputs, which :mod:`rcmarm.cli.simulate` adds) and ``rcmarm export mjcf [MODEL] --out DIR``
(:func:`register`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import RcmarmError
from ._base import UsageError, actuators, plants, seed_type

__all__ = ["add_plant_arguments", "plant_from_args", "scene_plant_from_args", "write_plant_outputs",
           "register", "add_export_command", "run_export"]

# flag -> DynamicsSpec key of the MuJoCo plant
_MUJOCO_FLAGS = {"gravity_compensation": "gravity_compensation", "port_stiffness":
                 "port_stiffness", "port_damping": "port_damping", "servo_bandwidth":
                 "servo_bandwidth", "actuator": "actuator", "physics_dt": "timestep"}


def add_plant_arguments(p: argparse.ArgumentParser) -> None:
    """The ``simulate`` options of the plant and of the joint sensors."""
    g = p.add_argument_group("plant (physics in the loop)")
    g.add_argument("--plant", default="kinematic", choices=plants(),
                   help="kinematic (default: q follows q_des) or mujoco (the arm in MuJoCo: "
                        "inertia, gravity, servos; needs rcmarm[physics])")
    g.add_argument("--gravity-compensation", action="store_true", default=None,
                   help="mujoco: feed the gravity terms forward to the joints")
    g.add_argument("--port-stiffness", type=float, metavar="N_PER_M",
                   help="mujoco: the incision as a lateral spring at the RCM [N/m]")
    g.add_argument("--port-damping", type=float, metavar="NS_PER_M",
                   help="mujoco: the incision's damping [N s/m]")
    g.add_argument("--servo-bandwidth", type=float, metavar="HZ",
                   help="mujoco: the servo bandwidth of the default gains [Hz] (default 20)")
    g.add_argument("--actuator", choices=actuators(),
                   help="mujoco: the servo kind (default: the arm TOML's, else position)")
    g.add_argument("--physics-dt", type=float, metavar="S",
                   help="mujoco: the physics step [s] (default 0.0005)")
    g.add_argument("--noise", type=float, default=0.0, metavar="STD",
                   help="joint sensor noise, standard deviation [rad, m]")
    g.add_argument("--latency", type=int, default=0, metavar="N",
                   help="joint sensor latency [control periods]")
    g.add_argument("--seed", type=seed_type, default=0, help="of the sensor noise")


def _mujoco_options(args: argparse.Namespace) -> dict[str, Any]:
    """The MuJoCo options given; RcmarmError for one without ``--plant mujoco`` and for
    ``--servo-tau`` with it."""
    given = {key: getattr(args, flag) for flag, key in _MUJOCO_FLAGS.items()
             if getattr(args, flag, None) is not None}
    if args.plant != "mujoco":
        if given:
            flags = [("--" + f.replace("_", "-")) for f in _MUJOCO_FLAGS
                     if getattr(args, f, None) is not None]
            raise RcmarmError(f"{', '.join(flags)} {'needs' if len(flags) == 1 else 'need'} "
                              "--plant mujoco")
    elif args.servo_tau is not None:
        raise RcmarmError("--servo-tau is the kinematic plant's servo; --plant mujoco has its "
                          "own (see --servo-bandwidth)")
    return given


def plant_from_args(args: argparse.Namespace) -> Any:
    """``None`` (the kinematic plant), a MujocoPlant built from the options, or the name of
    another registered plant (:func:`rcmarm.sim.plant.register_plant`: the run builds it); a
    MuJoCo option without ``--plant mujoco`` is refused (RcmarmError)."""
    given = _mujoco_options(args)
    if args.plant != "mujoco":
        if args.plant in (None, "kinematic"):
            return None
        if args.servo_tau is not None:
            raise RcmarmError(f"--servo-tau is the kinematic plant's servo; --plant "
                              f"{args.plant} has its own")
        return args.plant
    from ..sim.mujoco_plant import MujocoPlant

    return MujocoPlant(**given)


def scene_plant_from_args(args: argparse.Namespace) -> tuple[str | None, dict[str, Any]]:
    """``rcmarm simulate --scene``'s plant: ``(None, {})`` (kinematic) or ``("mujoco",
    options)`` (:func:`rcmarm.scene.simulate_scene`'s ``plant``, ``plant_options``).
    RcmarmError for another plant, the port (a scene's arms touch its ``[[tissue]]`` bodies
    instead) and the sensor options (a scene run has no sensor model)."""
    given = _mujoco_options(args)
    if args.plant not in (None, "kinematic", "mujoco"):
        raise RcmarmError(f"--plant {args.plant}: a scene runs on the kinematic or the mujoco "
                          f"plant")
    port = [f"--{k.replace('_', '-')}" for k in ("port_stiffness", "port_damping") if k in given]
    if port:
        raise RcmarmError(f"{', '.join(port)}: the port is the single-arm plant's; a scene's "
                          f"instruments touch its [[tissue]] bodies")
    sensed = [f for f in ("noise", "latency") if getattr(args, f, 0)]
    if sensed:
        raise RcmarmError(f"{', '.join('--' + f for f in sensed)}: a scene run has no sensor "
                          f"model (single-arm runs only)")
    return ("mujoco", given) if args.plant == "mujoco" else (None, {})


def write_plant_outputs(result, out: Path, plots: bool) -> list[str]:
    """``plant.npz`` (t and the plant series) and, with plots, ``plant.png``; the paths."""
    if not result.plant_series:
        return []
    from ..sim.log import atomic_file

    files = []
    with atomic_file(out / "plant.npz", "wb") as f:
        np.savez_compressed(f, t=result.t, **result.plant_series)
    files.append(str((out / "plant.npz").resolve()))
    if plots:
        from ..viz.physics import plot_plant

        files.append(str(plot_plant(result, out / "plant.png").resolve()))
    return files


def plant_lines(summary: dict) -> list[str]:
    """The plant figures of a run, for the text output."""
    if "max_tracking_error" not in summary:
        return []
    out = [f"  plant {summary['plant']}: max tracking error |q_des - q| "
           f"{summary['max_tracking_error'] * 1e3:.3g} mrad/mm"]
    if "max_shaft_distance" in summary:
        out.append(f"  RCM drift at the shaft line (plant) "
                   f"{summary['max_shaft_distance'] * 1e3:.3g} mm, peak port force "
                   f"{summary.get('max_port_force', 0.0):.3g} N")
    return out


def register(sub) -> None:
    """Add ``export``."""
    p = sub.add_parser("export", help="export the arm to another tool's format (mjcf: MuJoCo)")
    from ..export import FORMATS

    p.add_argument("format", choices=tuple(FORMATS),
                   help="; ".join(f"{k}: {v}" for k, v in FORMATS.items()))
    p.add_argument("model", nargs="?", default=None,
                   help="arm description (.toml) or a bundled model's name; default: the "
                        "bundled Arm V1.0")
    p.add_argument("--out", required=True, help="folder to write (<name>.xml, meshes/)")
    p.add_argument("--gravity-compensation", action="store_true", default=None,
                   help="bodies compensated for gravity (MuJoCo gravcomp)")
    p.add_argument("--actuator", choices=actuators())
    p.add_argument("--collision", action="store_true",
                   help="the arm's capsules as contact geoms (always with --scene)")
    p.add_argument("--scene", metavar="FILE",
                   help="a scene TOML: all its arms (at their bases, names prefixed <arm>/) "
                        "and tissues in one model; give no MODEL")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run_export)


def _export_scene(args: argparse.Namespace, changes: dict[str, Any]) -> int:
    from ..export import to_mjcf
    from ..export.mjcf_scene import scene_mjcf
    from ..scene import load_scene

    if args.model is not None:
        raise UsageError("rcmarm export: --scene names its arms' models; give no MODEL")
    scene = load_scene(args.scene)
    sm = scene_mjcf([(a.name, to_mjcf(a.robot, collision=a.capsules, **changes), a.base)
                     for a in scene.arms], scene.tissues, name=Path(args.scene).stem)
    sm.compile()  # MuJoCo loads it, or the error says why
    path = sm.write(args.out, name=Path(args.scene).stem)
    info = {"xml": str(path.resolve()), "meshes": len(sm.meshes), "arms": list(sm.arms),
            "tissues": [t.name for t in sm.tissues]}
    if args.json:
        print(json.dumps(info))
    else:
        print(f"wrote {info['xml']} ({len(sm.arms)} arms, {len(sm.tissues)} tissues, "
              f"{len(sm.meshes)} meshes)")
    return 0


def run_export(args: argparse.Namespace) -> int:
    from ..export import to_mjcf
    from ..robot import load_robot

    changes = {k: getattr(args, k) for k in ("gravity_compensation", "actuator")
               if getattr(args, k) is not None}
    if args.scene is not None:
        return _export_scene(args, changes)
    robot = load_robot(args.model)
    mj = to_mjcf(robot, collision=args.collision, **changes)
    mj.compile()  # MuJoCo loads it, or the error says why
    path = mj.write(args.out, name=robot.name)
    info = {"xml": str(path.resolve()), "meshes": len(mj.meshes), "joints": list(mj.joint_names),
            "coupled": list(mj.coupled), "kp": mj.kp.tolist(), "kv": mj.kv.tolist(),
            "default_inertial": list(mj.default_inertial)}
    if args.json:
        print(json.dumps(info))
        return 0
    print(f"wrote {info['xml']} ({len(mj.meshes)} meshes, {robot.n} actuators, "
          f"{len(mj.coupled)} coupled joints held by equality constraints)")
    if mj.default_inertial:
        print(f"  no <inertial> in the URDF for {', '.join(mj.default_inertial)}: given "
              f"{mj.dynamics.default_link_mass:g} kg each ([dynamics] default_link_mass)")
    return 0


#: The name this module's registration had in ``rcmarm.cli_physics``.
add_export_command = register
