"""The layers of rcmarm, lowest first (docs/architecture.md, "Layers"; tests/test_layering.py
checks every module against them).

A *unit* is a subpackage of :mod:`rcmarm` (``model`` is ``rcmarm.model`` and everything below
it) or a top-level module (``robot`` is ``rcmarm/robot.py``; ``rcmarm`` is the package's own
``__init__``, the facade). A module may import, at run time (at module level or inside a
function), modules of its own unit and of the units of lower layers, never of its own layer's
other units nor of a higher layer. Imports under ``if TYPE_CHECKING:`` are annotations only (a
control function takes a :class:`~rcmarm.Robot`) and are not bound by the order. No two modules
import each other, directly or through others, at run time: :data:`ALLOWED_CYCLES` is empty.

This module is data: it imports nothing.
"""

from __future__ import annotations

#: The units of each layer, lowest first, each with what it holds.
LAYERS: tuple[tuple[tuple[str, str], ...], ...] = (
    (("exceptions", "every error and warning class"),
     ("_version", "the version"),
     ("_core", "the compiled core (C extension)"),
     ("_layers", "this table")),
    (("_optional", "the optional packages (extras) and their messages"),
     ("arm_io", "bounded file reading, TOML"),
     ("hosts", "loopback addresses"),
     ("progress", "progress bars"),
     ("figure_rc", "the matplotlib settings figure files are written with"),
     ("outdir", "typed output folders: markers, stages, clean-up")),
    (("model", "URDF, DH, the tree, coupling, the arm description, dynamics data"),),
    (("kinematics", "FK, Jacobians, SO(3)/SE(3), the compiled model"),),
    (("geometry", "capsules, meshes, distances"),),
    (("control", "modes, solvers, tasks, controllers, IK"),),
    (("robot", "the Robot facade over model, kinematics and control.ik"),),
    (("export", "MJCF: one arm, or a scene's arms and tissues in one model"),
     ("cluster", "chunked tasks on dask.distributed")),
    (("sim", "plants (one arm; several arms in one MuJoCo model), the simulation, run logs "
             "and recipes, sweeps"),),
    (("scene", "several arms and fixtures, simulated together"),
     ("study", "workspace, port and design studies"),
     ("drive", "the driven arm, its server and client, teleoperation")),
    (("viz", "figures, animations, the browser viewers"),
     ("ros", "CRTK over ROS 1: the bridge, the ros plant, ROS bags"),
     ("plan", "procedure planning: body mesh, ports, set-up joints, plan search")),
    (("cli", "the rcmarm command"),
     ("teleop", "rcmarm.teleop, the older path of rcmarm.drive.teleop")),
    (("rcmarm", "the package's facade (rcmarm/__init__.py)"),),
)

#: Unit -> its layer's index (0: the lowest).
LAYER_OF: dict[str, int] = {u: i for i, layer in enumerate(LAYERS) for u, _ in layer}

#: Import cycles between modules that are allowed, each with the reason: frozenset of module
#: names -> why. None are.
ALLOWED_CYCLES: dict[frozenset[str], str] = {}


def unit_of(module: str) -> str:
    """The unit of a module name of rcmarm (``rcmarm.sim.log`` -> ``sim``; ``rcmarm`` ->
    ``rcmarm``)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]
