"""A run's recipe: everything :func:`rcmarm.sim.simulate` needs to run it again, and
:func:`rerun`, which does.

The recipe is plain JSON (it sits in a run's ``summary.json``): the model (its path or bundled
name and the SHA-256 of each file read), the controller as data (its class, mode, solver,
stack, algorithm, every parameter), the start q0, the target poses and the run options, and
the rcmarm, numpy and Python versions. :func:`controller_spec` turns a controller into data
and :func:`build_controller` back; a controller that cannot be written as data (a user-defined
task, mode or solver) gives a recipe without one, and :func:`rerun` says so. The data part is
:mod:`rcmarm.sim.spec` (below the simulation, which writes it); this module runs it.
"""

from __future__ import annotations

import os

import numpy as np

from ..exceptions import RerunError as RerunError
from ..robot import Robot
from .log import load_run
from .simulate import SimResult, simulate
from .spec import RECIPE_VERSION as RECIPE_VERSION
from .spec import _unjson, build_controller, check_model
from .spec import compare_results as compare_results
from .spec import controller_spec as controller_spec
from .spec import model_source as model_source
from .spec import versions as versions

__all__ = ["RECIPE_VERSION", "controller_spec", "build_controller", "model_source",
           "versions", "rerun", "compare_results", "check_model", "RerunError"]


def rerun(run_dir: str | os.PathLike, robot: Robot | None = None) -> SimResult:
    """Run a saved run again from its recipe; the result is bit for bit the saved one on the
    same machine and versions (compare with :func:`compare_results`).

    Args:
        run_dir: a run folder written by :meth:`SimResult.save` or ``rcmarm simulate``.
        robot: the model (None: loaded from the recipe, checked against its hashes).

    Raises:
        RerunError: no recipe, a controller or target that was not recorded, a changed model.
    """
    summary, _ = load_run(run_dir, arrays=False)
    rec = summary.get("recipe")
    if not isinstance(rec, dict):
        raise RerunError(f"{run_dir}: the run has no recipe (written by an older rcmarm)")
    if rec.get("controller") is None:
        raise RerunError(f"{run_dir}: the run's controller was not recorded (a user-defined "
                         "task, mode or solver): it cannot be rebuilt")
    if rec.get("target") is None:
        raise RerunError(f"{run_dir}: the run's target was a trajectory function: it cannot "
                         "be recorded")
    if robot is None:
        if rec.get("model") is None:
            raise RerunError(f"{run_dir}: the run's model was not loaded from a file: pass "
                             "robot=")
        robot = check_model(rec["model"])
    if not rec.get("plant_recorded", True):
        raise RerunError(f"{run_dir}: the run's plant was an object ({rec.get('plant')}), "
                         "not a name: it cannot be rebuilt")
    ctrl = build_controller(rec["controller"])
    poses = np.asarray(_unjson(rec["target"]), dtype=float)
    target = poses[0] if len(poses) == 1 else list(poses)
    jaw = rec.get("jaw")
    return simulate(robot, np.asarray(rec["q0"], dtype=float), target, controller=ctrl,
                    max_time=rec["max_time"], servo_tau=rec.get("servo_tau"),
                    stall_window=rec["stall_window"], log_every=rec["log_every"],
                    jaw=None if jaw is None else np.asarray(jaw, dtype=float),
                    feedforward=rec.get("feedforward", True), plant=rec.get("plant"),
                    noise=np.asarray(rec.get("noise", 0.0), dtype=float),
                    latency=rec.get("latency", 0), seed=rec.get("seed", 0))
