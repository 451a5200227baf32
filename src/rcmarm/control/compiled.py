"""The compiled task-priority step: any stack of built-in tasks, solved by ``sns``, in C.

:func:`compile_stack` turns a stack (the tasks in priority order, as ``TaskPriority.tasks``
holds them) and its solver into a :class:`CompiledStack`, a ``rcmarm._core.StackStep``: one C
call per control step that does what ``TaskPriority._step_reference`` does with the same
decisions (docs/performance.md, "Any stack, compiled").

Each built-in task says how it compiles in its own file, with one method::

    def compile(self, robot) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        return "rcm", (self.gain,), (robot.arm.rcm_frame,)

the name of its C function (a key of ``rcmarm._core.TASK_TYPES``), its parameters frozen as
floats, and its int parameters (frame indices, joint rows). The solver does the same
(:meth:`SaturationInNullSpace.compile`). A task or algorithm without a compiled form raises
:class:`~rcmarm.exceptions.NotCompilable` naming it; ``TaskPriority(backend="auto")`` then runs
the numpy step.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from numpy.typing import ArrayLike

from .. import _core
from ..exceptions import NotCompilable
from ..kinematics.fast import compiled_model
from .controller import STEP_STATUSES, PlainReports, StepResult
from .params import ResolvedRatesParams
from .priority.base import RCOND, PrioritySolver
from .task_report import SCALE_TOL, holds_default_limits, idle_joints
from .tasks import JointLimits, RcmStationary, Task
from .tasks.forbidden_mesh import MeshBodyTask
from .tasks.task import EQUALITY, INEQUALITY, LEVEL_INEQUALITY

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["CompiledStack", "compile_stack", "step_spec", "step_result"]

#: The C step's task kinds (TK_* of _core/stack.h): equality, bound, prioritized inequality.
_KINDS = {EQUALITY: 0, INEQUALITY: 1, LEVEL_INEQUALITY: 2}

#: A subclass of a compiled class may define these and still compile: they do not change the
#: math (any other attribute, e.g. ``error`` or ``kind``, may, so such a subclass runs in numpy).
_NEUTRAL = frozenset({"type_name", "_repr_args", "_abc_impl"})


class CompiledStack(_core.StackStep):
    """A task-priority step for one robot, stack, solver and parameters, in C.

    ``step(q, X_ref) -> StepResult`` runs one control period (the reports in
    ``StepResult.tasks``, one :class:`~rcmarm.control.task_priority.TaskReport` per task:
    equality tasks in order, then the inequality tasks): the C step's plain values wrapped by
    :func:`step_result`. ``set_state(k, state)`` gives task k (its index in the stack) its run
    state: the rcm task's incision point (3,), None for the others (for the rcm task, None
    takes the RCM point at the next step). Built by :func:`compile_stack`.
    """

    __slots__ = ()

    def step(self, q: ArrayLike, X_ref: ArrayLike,  # type: ignore[override]
             feedforward: ArrayLike | None = None) -> StepResult:
        return step_result(_step(self, q, X_ref) if feedforward is None
                           else _step(self, q, X_ref, feedforward))


_step = _core.StackStep.step


def step_result(out: tuple) -> StepResult:
    """The :class:`StepResult` of the C step's plain values ``(q_next, qd, twist, status code,
    position_error, orientation_error, sigma_min, damping, scale, blocked, reports)``: the
    reports ``(name, type, residual, scale, rank, sigma_min, damping)`` given as
    :class:`~rcmarm.control.controller.PlainReports` (TaskReports when first read)."""
    q, qd, tw, code, pe, oe, smin, lam, scale, blocked, reports = out
    return StepResult(q, qd, tw, STEP_STATUSES[code], pe, oe, smin, lam, scale, blocked,
                      PlainReports(reports))


def _owner(cls: type, attr: str) -> type | None:
    """The class of ``cls``'s MRO that defines ``attr``."""
    for c in cls.__mro__:
        if attr in c.__dict__:
            return c
    return None


def _overridden(obj: Any, owner: type) -> str | None:
    """The first attribute that a class between ``type(obj)`` and ``owner`` (the class whose
    ``compile`` it inherits) defines and that may change the math, else None."""
    for c in type(obj).__mro__:
        if c is owner:
            return None
        for name in c.__dict__:
            if not (name in _NEUTRAL or (name.startswith("__") and name.endswith("__"))):
                return name
    return None


def _describe(task: Task) -> str:
    return f"task {task.name!r} ({type(task).__name__})"


def _task_entry(robot: Robot, task: Task) -> tuple[int, tuple[float, ...], tuple[int, ...]]:
    """(code, floats, ints) of a task's compiled form, or NotCompilable naming it."""
    owner = _owner(type(task), "compile")
    if owner is None:
        raise NotCompilable(f"{_describe(task)} has no compiled form (it defines no "
                            "compile(robot)); it runs in numpy (backend='auto' or 'reference')")
    changed = _overridden(task, owner)
    if changed is not None:
        raise NotCompilable(f"{_describe(task)} overrides {changed} of {owner.__name__}, so "
                            f"{owner.__name__}'s compiled form is not its math; it runs in numpy")
    name, floats, ints = task.compile(robot)  # type: ignore[attr-defined]  # checked above
    code = _core.TASK_TYPES.get(name)
    if code is None:
        raise NotCompilable(f"{_describe(task)}: the compiled core has no task type {name!r} "
                            f"(it has {', '.join(_core.TASK_TYPES)})")
    return code, tuple(float(x) for x in floats), tuple(int(i) for i in ints)


def _solver_entry(solver: PrioritySolver) -> dict[str, Any]:
    """The compiled form of the solver (sns), or NotCompilable naming the algorithm."""
    label = f"algorithm {solver.name!r} ({type(solver).__name__})"
    owner = _owner(type(solver), "compile")
    if owner is None:
        if solver.name == "hqp":
            raise NotCompilable(f"{label} has no compiled form: it solves one QP per level with "
                                "qpsolvers (quadprog) and runs in numpy; only sns compiles")
        raise NotCompilable(f"{label} has no compiled form; only sns compiles")
    changed = _overridden(solver, owner)
    if changed is not None:
        raise NotCompilable(f"{label} overrides {changed} of {owner.__name__}; it runs in numpy")
    kind, values = solver.compile()  # type: ignore[attr-defined]  # checked above
    if kind != "sns":
        raise NotCompilable(f"{label}: the compiled core has no algorithm {kind!r}")
    return {"algorithm": "sns", **{k: float(v) for k, v in values.items()}}


def step_spec(robot: Robot, params: ResolvedRatesParams, solver: dict[str, Any],
              tasks: Sequence[dict[str, Any]], hard: dict[str, Any] | None = None, *,
              has_rcm: bool = False, velocity_limit: ArrayLike | None = None) -> dict[str, Any]:
    """The set-up of ``_core.StackStep(model, spec)`` (its keys in ``_core.pyi``): the robot's
    limits (``velocity_limit`` in place of its velocity limits), the controller's parameters,
    the insertion-depth bound, the frames, the solver row and the tasks."""
    arm = robot.arm
    assert arm is not None
    depth = params.min_insertion_depth
    return {
        "lower": robot.lower, "upper": robot.upper,
        "velocity": robot.velocity_limit if velocity_limit is None else velocity_limit,
        "dt": params.dt, "v_max": params.v_max, "w_max": params.w_max, "p_eps": params.p_eps,
        "theta_eps": params.theta_eps, "n_t": params.n_t, "n_r": params.n_r,
        "scale_tol": SCALE_TOL, "min_depth": depth,
        "insertion": arm.insertion if depth > 0 else -1,
        "insertion_frame": arm.insertion_frame, "depth_frame": arm.depth_frame,
        "insertion_axis": arm.insertion_axis,
        "eef": arm.eef_frame, "rcm": arm.rcm_frame, "has_rcm": has_rcm, "sigma_rcond": RCOND,
        "solver": solver, "tasks": tuple(tasks), "hard": hard,
    }


def compile_stack(robot: Robot, tasks: Sequence[Task], params: ResolvedRatesParams,
                  solver: PrioritySolver, velocity_limit: ArrayLike | None = None
                  ) -> CompiledStack:
    """The compiled step of a task-priority stack.

    Args:
        robot: the robot (with an arm description).
        tasks: the whole stack in priority order, equality and inequality tasks as
            ``TaskPriority.tasks`` holds them (with its ``joint_limits``).
        params: the controller's parameters.
        solver: the priority solver; only ``sns`` compiles.
        velocity_limit: joint velocity limits (n,) in place of the robot's (the IK
            iteration's per-step caps, :mod:`rcmarm.control.ik`).

    Raises:
        NotCompilable: a task (named, with its class) or the algorithm has no compiled form.
    """
    arm = robot.arm
    if arm is None:
        raise NotCompilable("the robot has no arm description (the compiled step reads its "
                            "end-effector, RCM and insertion frames)")
    sol = _solver_entry(solver)
    entries = []
    levels = []
    for t in tasks:
        code, floats, ints = _task_entry(robot, t)
        check = getattr(t, "check_gain", None)
        if t.kind == LEVEL_INEQUALITY and check is not None:
            check(params.dt)  # the damper's k dt <= 1, as the numpy step checks it
        entries.append({"type": code, "floats": floats, "ints": ints, "name": t.name,
                        "type_name": t.type_name, "tracks": bool(t.tracks_target),
                        "kind": _KINDS[t.kind]})
        if t.kind != INEQUALITY:
            levels.append(t)
    # The hard limits hold whatever the stack says: JointLimits() as well, unless the stack
    # holds the default ones.
    hard = None
    if not holds_default_limits(tasks):
        code, floats, ints = _task_entry(robot, JointLimits())
        hard = {"type": code, "floats": floats, "ints": ints}
    has_rcm = any(isinstance(t, RcmStationary) for t in levels)  # as TaskPriority._sigma_min
    kern = CompiledStack(compiled_model(robot), step_spec(
        robot, params, sol, entries, hard, has_rcm=has_rcm, velocity_limit=velocity_limit))
    kern.hold(idle_joints(robot, tasks))  # joints with no arm role: never driven
    for i, t in enumerate(tasks):  # the mesh tasks' meshes: the step queries them itself
        if isinstance(t, MeshBodyTask):
            kern.set_mesh(i, t.mesh.triangle_tree)
    return kern
