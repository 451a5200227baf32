"""A run's recipe as data (below the simulation, which records it, and
:func:`rcmarm.sim.recipe.rerun`, which runs it again): everything :func:`rcmarm.sim.simulate`
needs to run it again.

The recipe is plain JSON (it sits in a run's ``summary.json``): the model (its path or bundled
name and the SHA-256 of each file read), the controller as data (its class, mode, solver,
stack, algorithm, every parameter), the start q0, the target poses and the run options, and
the rcmarm, numpy and Python versions. :func:`controller_spec` turns a controller into data
and :func:`build_controller` back; a controller that cannot be written as data (a user-defined
task, mode or solver) gives a recipe without one, and :func:`rerun` says so.
"""

from __future__ import annotations

import dataclasses
import math
import platform
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..exceptions import RerunError as RerunError
from ..model.loader import _sha256, model_source

if TYPE_CHECKING:
    from ..control.controller import Controller
    from ..robot import Robot
    from .simulate import SimResult

__all__ = ["RECIPE_VERSION", "controller_spec", "build_controller", "model_source",
           "versions", "compare_results", "check_model", "RerunError"]

#: The recipe's format version (``summary.json``'s ``recipe.version``).
RECIPE_VERSION = 1


def _jsonable(v: Any) -> Any:
    """A parameter value as JSON data (arrays and tuples as lists), or TypeError."""
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())  # a 0-d array is a scalar
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        x = float(v)
        if not math.isfinite(x):  # JSON has no inf/NaN: written as a string, read back
            return repr(x)
        return x
    if v is None or isinstance(v, str):
        return v
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    raise TypeError(f"not JSON data: {type(v).__name__}")


def _unjson(v: Any) -> Any:
    if v in ("inf", "-inf", "nan"):
        return float(v)
    if isinstance(v, list):
        return [_unjson(x) for x in v]
    if isinstance(v, dict):
        return {k: _unjson(x) for k, x in v.items()}
    return v


def _init_args(obj: Any) -> dict[str, Any]:
    """The constructor arguments of an rcmarm parameter object (an ``Immutable`` or a frozen
    dataclass), or TypeError."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj) if f.init}
    args = obj.__dict__.get("_init_args")
    if args is None:
        raise TypeError(f"{type(obj).__name__} has no recorded constructor arguments")
    return dict(args)


def _registered(obj: Any, registry: Mapping[str, type], attr: str = "name") -> str:
    """The registry name of a built-in part, or TypeError for a user-defined one."""
    name = getattr(type(obj), attr, None)
    if not isinstance(name, str) or registry.get(name) is not type(obj):
        raise TypeError(f"{type(obj).__name__} is not a registered rcmarm part")
    return name


def controller_spec(ctrl: Controller) -> dict | None:
    """The controller as JSON data (:func:`build_controller` rebuilds it), or None when some
    part of it is user-defined (a task, mode, solver or algorithm outside rcmarm's
    registries)."""
    from ..control.modes import MODES
    from ..control.priority import PRIORITY_SOLVERS
    from ..control.resolved_rates import ResolvedRates
    from ..control.solvers import SOLVERS
    from ..control.task_priority import TaskPriority
    from ..control.tasks import TASKS

    try:
        if type(ctrl) is ResolvedRates:
            return {"class": "ResolvedRates", "mode": _registered(ctrl.mode, MODES),
                    "solver": {"name": _registered(ctrl.solver, SOLVERS),
                               "options": _jsonable(_init_args(ctrl.solver))},
                    "backend": ctrl.backend, "params": _jsonable(ctrl.params.as_dict())}
        if type(ctrl) is TaskPriority:
            tasks = [{"type": _registered(t, TASKS, "type_name"), **_jsonable(_init_args(t))}
                     for t in ctrl.tasks]
            return {"class": "TaskPriority",
                    "stack": {"algorithm": _registered(ctrl.solver, PRIORITY_SOLVERS),
                              "options": _jsonable(_init_args(ctrl.solver)), "tasks": tasks},
                    "backend": ctrl.backend, "params": _jsonable(ctrl.params.as_dict())}
    except TypeError:
        return None
    return None


def build_controller(spec: Mapping[str, Any]) -> Controller:
    """The controller of a :func:`controller_spec`. Raises RerunError for a malformed one."""
    from ..control import ResolvedRates, ResolvedRatesParams, TaskPriority
    from ..control.solvers import SOLVERS

    try:
        params = ResolvedRatesParams.from_dict(_unjson(dict(spec["params"])))
        if spec["class"] == "ResolvedRates":
            s = spec["solver"]
            solver = SOLVERS[s["name"]](**_unjson(s["options"]))
            return ResolvedRates(spec["mode"], params=params, solver=solver,
                                 backend=spec["backend"])
        if spec["class"] == "TaskPriority":
            st = _unjson(dict(spec["stack"]))
            return TaskPriority.from_spec(st, params=params, backend=spec["backend"])
    except (KeyError, TypeError, AttributeError) as e:
        raise RerunError(f"malformed controller in the recipe: {e!r}") from None
    raise RerunError(f"unknown controller class {spec.get('class')!r} in the recipe")


def versions() -> dict[str, str]:
    """The versions that make a run: rcmarm, numpy, scipy, Python, the platform."""
    import scipy

    from .._version import __version__

    return {"rcmarm": __version__, "numpy": np.__version__, "scipy": scipy.__version__,
            "python": platform.python_version(), "platform": platform.platform()}


def check_model(source: Mapping[str, Any]) -> Robot:
    """Load the model a recipe names, after checking that every file it read still has its
    hash (RerunError naming the file otherwise)."""
    from ..robot import load_robot

    files = source.get("files", {})
    for f, digest in files.items():
        p = Path(f)
        if not p.is_file():
            raise RerunError(f"model file missing: {f} (the run was made with it)")
        if _sha256(p) != digest:
            raise RerunError(f"model file changed since the run: {f} (sha256 {_sha256(p)[:12]}"
                             f"..., the run's {str(digest)[:12]}...)")
    return load_robot(source["model"])


def compare_results(a: SimResult, b: SimResult) -> dict[str, float]:
    """The arrays in which two results differ, with their largest absolute difference
    (inf for a shape or a status that differs); empty when they are identical bit for bit."""
    out: dict[str, float] = {}
    for name in ("t", "q", "qd", "eef", "frame_pose", "target", "position_error",
                 "orientation_error", "twist", "sigma_min", "rcm", "incision_distance",
                 "waypoint"):
        x, y = getattr(a, name), getattr(b, name)
        if x.shape != y.shape:
            out[name] = math.inf
        elif not np.array_equal(x, y, equal_nan=True):
            out[name] = float(np.nanmax(np.abs(x.astype(float) - y.astype(float))))
    for k in set(a.task_errors) | set(b.task_errors):
        x, y = a.task_errors.get(k), b.task_errors.get(k)
        if x is None or y is None or x.shape != y.shape:
            out[f"task_{k}"] = math.inf
        elif not np.array_equal(x, y, equal_nan=True):
            out[f"task_{k}"] = float(np.nanmax(np.abs(x - y)))
    for k in set(a.plant_series) | set(b.plant_series):
        x, y = a.plant_series.get(k), b.plant_series.get(k)
        if x is None or y is None or x.shape != y.shape:
            out[f"plant_{k}"] = math.inf
        elif not np.array_equal(x, y, equal_nan=True):
            out[f"plant_{k}"] = float(np.nanmax(np.abs(x - y)))
    if a.status != b.status or a.step_status != b.step_status or a.steps != b.steps:
        out["status"] = math.inf
    return out
