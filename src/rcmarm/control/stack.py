"""Parsing a task-priority stack: ``"rcm,pose,posture"`` or a TOML-style table.

>>> spec = build_stack("rcm,pose,posture:gain=2", algorithm="sns")
>>> [t.name for t in spec.tasks], spec.algorithm
(['rcm', 'pose', 'posture'], 'sns')

The table form (e.g. read from a TOML file)::

    algorithm = "hqp"
    options = { regularization = 1e-9 }        # optional, passed to the algorithm
    tasks = [{ type = "rcm", gain = 20.0 },
             { type = "pose" },
             { type = "posture", gain = 1.0, name = "home" }]
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from ..arm_io import read_toml_table
from ..exceptions import ControlError
from .priority import PRIORITY_SOLVERS
from .tasks import TASKS, Task

__all__ = ["StackSpec", "build_stack", "make_task", "below_rcm", "DEFAULT_STACK",
           "DEFAULT_ALGORITHM"]

#: The default stack: 1) RCM stationary, 2) end-effector pose, 3) joint-limit avoidance;
#: the joint limits (an inequality) hold at every level.
DEFAULT_STACK = "rcm,pose,limit_avoidance,joint_limits"
#: The default stack of an arm with fewer than six joints to drive (an endoscope arm): RCM, tip
#: position, joint-limit avoidance; the orientation is left free.
POSITION_STACK = "rcm,position,limit_avoidance,joint_limits"
DEFAULT_ALGORITHM = "sns"
_SPEC_KEYS = ("algorithm", "tasks", "options")


@dataclass(frozen=True)
class StackSpec:
    """A parsed stack: the tasks (highest priority first), the algorithm's registry name
    and its keyword options."""

    tasks: tuple[Task, ...]
    algorithm: str = DEFAULT_ALGORITHM
    options: dict[str, object] = field(default_factory=dict)


def _parameters(cls: type) -> list[str]:
    """The constructor's parameter names."""
    return list(inspect.signature(cls).parameters)


def make_task(type_name: str, **params: object) -> Task:
    """A task from its registry name and parameters; ControlError lists the valid names
    (unknown type) or the valid parameters (unknown parameter)."""
    if type_name not in TASKS:
        raise ControlError(f"unknown task type {type_name!r}; valid: {', '.join(TASKS)}")
    cls = TASKS[type_name]
    valid = _parameters(cls)
    bad = sorted(set(params) - set(valid))
    if bad:
        raise ControlError(f"task {type_name!r}: unknown parameter(s) {', '.join(bad)}; valid: "
                           f"{', '.join(valid)}")
    return cls(**params)  # type: ignore[arg-type]  # checked by name above; values by the task


def _parse_value(text: str) -> object:
    try:
        return float(text)
    except ValueError:
        return text


def _from_string(text: str) -> list[Task]:
    tasks = []
    for item in (s.strip() for s in text.split(",")):
        if not item:
            raise ControlError(f"empty task name in stack {text!r}")
        type_name, *opts = item.split(":")
        params: dict[str, object] = {}
        for o in opts:
            k, eq, v = o.partition("=")
            if not eq or not k.strip():
                raise ControlError(f"bad task option {o!r} in {item!r} (expected key=value)")
            params[k.strip()] = _parse_value(v.strip())
        tasks.append(make_task(type_name.strip(), **params))
    return tasks


def _from_entries(entries: object) -> list[Task]:
    if isinstance(entries, str):
        return _from_string(entries)
    if not isinstance(entries, Sequence):
        raise ControlError("'tasks' must be a list of tables like {type = \"pose\"} or a "
                           "string like \"rcm,pose,posture\"")
    tasks = []
    for e in entries:
        if isinstance(e, str):
            tasks.append(make_task(e))
            continue
        if not isinstance(e, Mapping) or "type" not in e:
            raise ControlError(f"each task needs a 'type' (one of {', '.join(TASKS)}), got "
                               f"{e!r}")
        params = {k: v for k, v in e.items() if k != "type"}
        tasks.append(make_task(str(e["type"]), **params))
    return tasks


def _unique_names(tasks: list[Task]) -> list[Task]:
    """The tasks with repeated labels suffixed (``posture``, ``posture_2``)."""
    seen: dict[str, int] = {}
    out = []
    for t in tasks:
        if t.name in seen:
            seen[t.name] += 1
            t = t.replace(name=f"{t.name}_{seen[t.name]}")
        else:
            seen[t.name] = 1
        out.append(t)
    return out


def build_stack(spec: str | os.PathLike | Mapping | Sequence | None = None,
                algorithm: str | None = None) -> StackSpec:
    """Parse a stack description.

    Args:
        spec: a comma-separated string of task types, each optionally followed by
            ``:key=value`` options (``"rcm:gain=20,pose,posture:gain=2"``); a list of task
            types or tables; a table ``{algorithm, tasks, options}`` (e.g. from TOML); the
            path of a ``.toml`` file holding that table; None for :data:`DEFAULT_STACK`.
        algorithm: overrides the table's algorithm (``sns``, ``hqp``, ``nullspace``,
            ``robust``, ``gradient``); default :data:`DEFAULT_ALGORITHM`.

    Repeated labels get a suffix (``posture``, ``posture_2``).

    Raises:
        ControlError: unknown task type, parameter, algorithm or key, listing the valid ones.
    """
    options: dict[str, object] = {}
    algo = None
    if spec is None:
        tasks = _from_string(DEFAULT_STACK)
    elif isinstance(spec, (str, os.PathLike)) and str(spec).endswith(".toml"):
        return build_stack(read_toml_table(spec, "stack file", ControlError), algorithm)
    elif isinstance(spec, str):
        tasks = _from_string(spec)
    elif isinstance(spec, Mapping):
        bad = sorted(set(spec) - set(_SPEC_KEYS))
        if bad:
            raise ControlError(f"unknown stack key(s) {', '.join(bad)}; valid: "
                               f"{', '.join(_SPEC_KEYS)}")
        if "tasks" not in spec:
            raise ControlError("a stack table needs 'tasks'")
        tasks = _from_entries(spec["tasks"])
        algo = spec.get("algorithm")
        opts = spec.get("options", {})
        if not isinstance(opts, Mapping):
            raise ControlError("'options' must be a table of the algorithm's parameters")
        options = dict(opts)
    else:
        tasks = _from_entries(spec)
    if not tasks:
        raise ControlError("the stack has no task")
    algo = algorithm or algo or DEFAULT_ALGORITHM
    if algo not in PRIORITY_SOLVERS:
        raise ControlError(f"unknown task-priority algorithm {algo!r}; valid: "
                           f"{', '.join(PRIORITY_SOLVERS)}")
    valid = _parameters(PRIORITY_SOLVERS[algo])
    bad = sorted(set(options) - set(valid))
    if bad:
        raise ControlError(f"algorithm {algo!r}: unknown option(s) {', '.join(bad)}; valid: "
                           f"{', '.join(valid)}")
    return StackSpec(tuple(_unique_names(tasks)), str(algo), options)


def below_rcm(tasks: Sequence[Task], safety: Sequence[Task]) -> tuple[Task, ...]:
    """The stack ``tasks`` with the ``safety`` tasks inserted just below the RCM task (the
    default place of the safety tasks, docs/safety.md), or at the top when it has none:
    ``below_rcm(build_stack().tasks, [ForbiddenSphere(...)])`` is ``rcm, forbidden_sphere,
    pose, limit_avoidance, joint_limits``."""
    out = list(tasks)
    at = next((i + 1 for i, t in enumerate(out) if t.type_name == "rcm"), 0)
    return tuple(out[:at] + list(safety) + out[at:])
