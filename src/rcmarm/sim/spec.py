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
import os
import platform
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..exceptions import RcmarmError
from ..exceptions import RerunError as RerunError
from ..model.loader import model_source

if TYPE_CHECKING:
    from ..control.controller import Controller
    from ..robot import Robot
    from .result import SimResult

__all__ = ["RECIPE_VERSION", "controller_spec", "build_controller", "model_source",
           "versions", "compare_results", "check_model", "check_recipe", "check_robot",
           "kernel_info", "kernel_changes", "RerunError"]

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
    except (KeyError, TypeError, AttributeError, ValueError) as e:
        if isinstance(e, RcmarmError):
            raise RerunError(f"the recipe's controller: {e}") from None
        raise RerunError(f"malformed controller in the recipe: {e!r}") from None
    raise RerunError(f"unknown controller class {spec.get('class')!r} in the recipe")


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _numbers(v: Any) -> np.ndarray | None:
    """A nested list of finite numbers as a float array, or None."""
    def ok(x: Any) -> bool:
        return all(ok(y) for y in x) if isinstance(x, list) else _is_num(x)

    if not isinstance(v, list) or not ok(v):
        return None
    try:
        a = np.asarray(v, dtype=float)
    except ValueError:  # ragged
        return None
    return a


def check_recipe(rec: Any, where: str = "the recipe") -> dict:
    """Validate a recipe as data before anything is built from it (a tampered or damaged
    ``summary.json``): every field of the right type and range. RerunError naming every bad
    field (``q0: not a list of finite numbers``...) otherwise. Returns ``rec``."""
    if not isinstance(rec, dict):
        raise RerunError(f"{where}: not a JSON object")
    bad: list[str] = []
    if rec.get("version", RECIPE_VERSION) != RECIPE_VERSION:
        bad.append(f"version: {rec.get('version')!r}, this rcmarm reads {RECIPE_VERSION}")
    m = rec.get("model")
    if m is not None:
        if not isinstance(m, dict):
            bad.append("model: not an object")
        else:
            if not isinstance(m.get("model"), str):
                bad.append("model.model: not a string (a bundled name or a path)")
            files = m.get("files", {})
            if not isinstance(files, dict) or not all(
                    isinstance(k, str) and isinstance(v, str) and len(v) == 64
                    and all(c in "0123456789abcdef" for c in v) for k, v in files.items()):
                bad.append("model.files: not an object of path -> sha256 (64 hex digits)")
    c = rec.get("controller")
    if c is not None:
        if not isinstance(c, dict) or c.get("class") not in ("ResolvedRates", "TaskPriority"):
            bad.append("controller: not an object with class ResolvedRates or TaskPriority")
        else:
            if not isinstance(c.get("params"), dict):
                bad.append("controller.params: not an object")
            if c["class"] == "ResolvedRates" and (
                    not isinstance(c.get("mode"), str) or not isinstance(c.get("solver"), dict)
                    or not isinstance(c["solver"].get("name"), str)
                    or not isinstance(c["solver"].get("options", {}), dict)):
                bad.append("controller: mode must be a string and solver an object with a "
                           "name and options")
            if c["class"] == "TaskPriority" and (
                    not isinstance(c.get("stack"), dict)
                    or not isinstance(c["stack"].get("tasks"), list)
                    or not all(isinstance(t, dict) for t in c["stack"]["tasks"])):
                bad.append("controller.stack: not an object with a list of tasks")
            if not isinstance(c.get("backend", "auto"), str):
                bad.append("controller.backend: not a string")
    q0 = _numbers(_unjson(rec.get("q0")))
    if q0 is None or q0.ndim != 1 or q0.size == 0:
        bad.append("q0: not a list of finite numbers")
    t = rec.get("target")
    if t is not None:
        a = _numbers(_unjson(t))
        if a is None or a.ndim not in (2, 3) or a.shape[-2:] != (4, 4) or a.size == 0:
            bad.append("target: not a 4x4 pose or a list of them (finite numbers)")
    mt: Any = rec.get("max_time")
    if not _is_num(mt) or mt <= 0:
        bad.append("max_time: not a finite number > 0 [s]")
    sw: Any = rec.get("stall_window")
    if not _is_num(sw) or sw <= 0:
        bad.append("stall_window: not a finite number > 0 [s]")
    le: Any = rec.get("log_every")
    if not _is_int(le) or le < 1:
        bad.append("log_every: not a whole number >= 1")
    st: Any = rec.get("servo_tau")
    if st is not None and (not _is_num(st) or st < 0):
        bad.append("servo_tau: not null or a finite number >= 0 [s]")
    jaw = rec.get("jaw")
    if jaw is not None and not _is_num(jaw) and _numbers(jaw) is None:
        bad.append("jaw: not null or finite numbers")
    if not isinstance(rec.get("feedforward", True), bool):
        bad.append("feedforward: not true or false")
    pl = rec.get("plant")
    if pl is not None and not isinstance(pl, str):
        bad.append("plant: not null or a plant's name")
    nz = rec.get("noise", 0.0)
    na = np.asarray(nz, dtype=float) if _is_num(nz) else _numbers(nz)
    if na is None or np.any(na < 0):
        bad.append("noise: not finite numbers >= 0")
    la: Any = rec.get("latency", 0)
    if not _is_int(la) or la < 0:
        bad.append("latency: not a whole number >= 0 [steps]")
    sd: Any = rec.get("seed", 0)
    if sd is not None and (not _is_int(sd) or sd < 0):
        bad.append("seed: not null or a whole number >= 0")
    if bad:
        raise RerunError(f"{where} is malformed: " + "; ".join(bad))
    return rec


def versions() -> dict[str, str]:
    """The versions that make a run: rcmarm, numpy, scipy, Python, the platform."""
    import scipy

    from .._version import __version__

    return {"rcmarm": __version__, "numpy": np.__version__, "scipy": scipy.__version__,
            "python": platform.python_version(), "platform": platform.platform()}


def kernel_info() -> dict[str, str]:
    """What computed the run, beyond the versions: the batch kernels of the compiled core
    (``avx2+fma`` or ``baseline``, :func:`rcmarm._core.simd`), the machine and processor."""
    from .. import _core

    return {"simd": str(_core.simd()), "machine": platform.machine(),
            "processor": platform.processor() or platform.machine()}


def kernel_changes(recipe: Mapping[str, Any]) -> list[str]:
    """How this process's kernels and versions differ from the ones a recipe records
    (``simd: avx2+fma -> baseline``...); empty when the same (or not recorded)."""
    out = []
    rec_k, now_k = recipe.get("kernel") or {}, kernel_info()
    rec_v, now_v = recipe.get("versions") or {}, versions()
    for rec, now in ((rec_k, now_k), (rec_v, now_v)):
        if not isinstance(rec, Mapping):
            continue
        for k, v in now.items():
            if k in rec and rec[k] != v:
                out.append(f"{k}: {rec[k]} -> {v}")
    return out


def _digests(files: Mapping[str, Any]) -> list[str]:
    return [str(v) for v in files.values()]


def _candidate(model: str | os.PathLike) -> tuple[dict, str]:
    """The model source of a candidate (a bundled name or a path), or RerunError."""
    try:
        src = model_source(model)
    except (RcmarmError, OSError) as e:
        raise RerunError(f"cannot read the model {model}: {e}") from None
    return src, str(src["model"])


def check_model(source: Mapping[str, Any], run_dir: str | os.PathLike | None = None,
                model: str | os.PathLike | None = None, relative: str | None = None) -> Robot:
    """Load the model a recipe names, after checking that the files read have the hashes the
    run recorded (RerunError naming the file otherwise). Where it is found, in order:
    ``model`` (``rerun --model``: a path or a bundled name, e.g. the run's model copied to a
    colleague), the bundled model of that name in this install, the absolute path recorded,
    the path relative to the run folder (``relative``: the summary's ``model_relative``; a
    project moved as a whole). The files are
    compared by their SHA-256, in order (the arm TOML, then the URDF it names)."""
    from ..robot import load_robot

    files = source.get("files", {})
    want = _digests(files)
    name = str(source.get("model", ""))
    bundled = bool(name) and "/" not in name and os.sep not in name and not name.endswith(
        (".toml", ".urdf", ".json"))
    cands: list[tuple[str | os.PathLike, str]] = []
    if model is not None:
        cands.append((model, "given"))
    elif bundled:
        cands.append((name, "bundled"))  # found in this install, wherever it is
    else:
        cands.append((name, "recorded"))
        if isinstance(relative, str) and run_dir is not None:
            cands.append((os.path.normpath(os.path.join(os.fspath(run_dir), relative)),
                          "relative"))
    tried: list[str] = []
    for c, kind in cands:
        if kind in ("recorded", "relative") and not os.path.isfile(c):
            tried.append(f"{c} (missing)")
            continue
        src, arg = _candidate(c)
        got = _digests(src["files"])
        if got == want:
            return load_robot(arg)
        bad = next((str(f) for f, d, w in zip(src["files"], got, want, strict=False)
                    if d != w), str(c))
        msg = (f"model file changed since the run: {bad} (its sha256 is not the run's)"
               if len(got) == len(want) else
               f"the model {c} reads {len(got)} file(s), the run's read {len(want)}")
        if kind == "given":
            raise RerunError(f"--model {model}: not the run's model: {msg}")
        if kind in ("recorded", "bundled"):
            raise RerunError(msg)
        tried.append(f"{c} ({msg})")
    first = next(iter(files), name)
    raise RerunError(f"model file missing: {first} (the run was made with it; tried "
                     f"{'; '.join(tried) or 'nothing'}): give the model with --model PATH")


def check_robot(robot: Robot, recipe: Mapping[str, Any]) -> None:
    """The robot given to a rerun (``robot=``) is the run's model: its kinematic hash
    (:func:`rcmarm.kinematics.fast.model_hash`) is the one recorded, or, for a recipe without
    it, the hashes of its files. RerunError otherwise, or when neither can be checked."""
    from ..kinematics.fast import model_hash

    rec = recipe.get("model_hash")
    if isinstance(rec, str):
        got = model_hash(robot)
        if got != rec:
            raise RerunError(f"the robot given is not the run's model (model hash {got[:12]}"
                             f"..., the run's {rec[:12]}...)")
        return
    src = getattr(robot, "source", None)
    m = recipe.get("model")
    if isinstance(src, Mapping) and isinstance(m, Mapping):
        if _digests(src.get("files", {})) == _digests(m.get("files", {})):
            return
        raise RerunError("the robot given is not the run's model (its files' sha256 differ)")
    raise RerunError("the robot given cannot be checked against the run (the recipe records "
                     "no model hash and the robot no files): load it from its file")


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
