"""The task-priority controller: a stack of tasks with strict priorities (issue #4).

The design document's "future development: task priority redundancy resolution": with all
11 joints the arm has 5 spare degrees of freedom; the default stack uses them to hold the
RCM at the incision point (level 1) while the end effector reaches its target (level 2),
and to stay away from the joint limits (level 3), with the limits themselves as hard
bounds at every level.
"""

from __future__ import annotations

import inspect
import math
import warnings
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _core
from ..exceptions import ControlError, NotCompilable
from ..kinematics.fast import compiled_model
from .compiled import compile_stack
from .controller import (
    Controller,
    Controls,
    SlowPathWarning,
    StepResult,
    _check_backend,
    feedforward_array,
    joint_bounds,
    target_array,
)
from .params import ResolvedRatesParams
from .priority import PRIORITY_SOLVERS, Level, LevelResult, PrioritySolver
from .priority.base import decompose, max_feasible_scale
from .priority.inequality import inequality_level
from .stack import DEFAULT_ALGORITHM, DEFAULT_STACK, build_stack
from .task_report import REPORT_FIELDS as REPORT_FIELDS
from .task_report import SCALE_TOL as SCALE_TOL
from .task_report import TaskReport as TaskReport
from .task_report import _arm, holds_default_limits, idle_joints
from .tasks import ArmAvoidance, JointLimits, RcmStationary, Task, TaskContext, TaskTerms
from .tasks.task import INEQUALITY, LEVEL_INEQUALITY

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["TaskPriority", "TaskReport"]

#: A prioritized inequality's row is violated (and activated) beyond this [m/s, rad/s]: the
#: compiled core's RATE_TOL, far above rounding noise (see _core/core.h).
ACTIVE_TOL = _core.RATE_TOL
#: An external change of q (the arm moved by something other than this controller): a joint
#: moved more than JUMP_PERIODS control periods' worth of its velocity limit (of twice its last
#: rate, at least 1, where it has none), plus JUMP_SLACK, since the last step.
JUMP_PERIODS = 1.5
JUMP_SLACK = 1e-9


class _Run:
    """One run's state: the robot, each task's state by name, the last step's q and rates."""

    __slots__ = ("robot", "states", "q_in", "q_out", "qd", "restarts")

    def __init__(self, robot: Robot, states: dict[str, Any], q: NDArray[np.float64]):
        self.robot = robot
        self.states = states
        self.q_in = q
        self.q_out: NDArray[np.float64] | None = None
        self.qd = np.zeros(q.size)
        self.restarts = 0  # the compiled step's count when the states were last synced


class TaskPriority(Controller):
    """Strict task-priority control of an RCM arm over all its joints.

    A :class:`~rcmarm.control.Controller` (``simulate``, the CLI and the viewer run it).

    >>> ctrl = TaskPriority()                        # rcm > pose > limit avoidance, sns
    >>> ctrl = TaskPriority.from_spec("rcm,pose,posture", algorithm="hqp")
    >>> step = ctrl.step(robot, q, X_ref)            # doctest: +SKIP
    >>> [(r.name, r.residual, r.scale) for r in step.tasks]   # doctest: +SKIP

    Args:
        tasks: the stack, highest priority first (equality tasks in order; inequality tasks
            are hard constraints at every level; prioritized inequalities, the safety tasks of
            docs/safety.md, hold at their place in the order, their rows solved together).
            None for the default stack (:data:`rcmarm.control.stack.DEFAULT_STACK`). A
            :class:`JointLimits` is added if the stack has no inequality task: the joint limits
            always hold.
        algorithm: ``sns`` (default), ``hqp``, ``nullspace``, ``robust``, ``gradient`` or a
            :class:`PrioritySolver`.
        params: :class:`ResolvedRatesParams` (Δt, v_max, ω_max, ε's of the pose tasks; the
            damping σ₀ = ``sigma_damping`` and λ_max = ``lambda_max`` of the solvers).
        options: keyword options of the algorithm (e.g. ``{"form": "chiaverini"}``).
        backend: ``auto`` (default): the compiled core (:mod:`rcmarm.control.compiled`) for
            any stack of built-in tasks with ``sns``, else the numpy code with a warning;
            ``fast``: the compiled core or :class:`~rcmarm.exceptions.NotCompilable` naming
            the task or algorithm that has no compiled form; ``reference``: always numpy
            (:meth:`_step_reference`). Tasks, solver and params are immutable values:
            assigning new ones rebuilds the compiled step.

    The run's state (the RCM task's incision point) is taken by :meth:`reset`, and again at
    the first step after the arm was moved from outside: a step whose q is not where the last
    step left it (a joint moved more than 1.5 periods of its velocity limit, or of twice its
    last rate where it has none) starts a new run there, so the incision point is never
    stale. Hand ``step`` the measured q.
    """

    name = "full"

    def __init__(self, tasks: Sequence[Task] | None = None,
                 algorithm: str | PrioritySolver = DEFAULT_ALGORITHM,
                 params: ResolvedRatesParams | None = None,
                 options: Mapping[str, object] | None = None, backend: str = "auto"):
        self.backend = _check_backend(backend)
        self.params = params or ResolvedRatesParams()
        tasks = list(build_stack(DEFAULT_STACK).tasks if tasks is None else tasks)
        for t in tasks:
            if not isinstance(t, Task):
                raise ControlError(f"stack entries must be Task objects, got {t!r}")
        names = [t.name for t in tasks]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ControlError(f"task names must be unique in a stack; repeated: {dup} (give "
                               "each a name=)")
        if not any(t.kind == INEQUALITY for t in tasks):
            tasks.append(JointLimits())
        self.tasks = tuple(tasks)
        self.solver = self._make_solver(algorithm, dict(options or {}))
        safety = [t.name for t in tasks if t.kind == LEVEL_INEQUALITY]
        if safety and self.solver.name == "gradient":
            raise ControlError(f"the gradient algorithm stacks all tasks with no priority, so it "
                               f"cannot hold the prioritized inequalities {safety}; use sns, "
                               "hqp, robust or nullspace")

    def _make_solver(self, algorithm: str | PrioritySolver, options: dict) -> PrioritySolver:
        if isinstance(algorithm, PrioritySolver):
            if options:
                raise ControlError("options apply to an algorithm given by name")
            return algorithm
        if algorithm not in PRIORITY_SOLVERS:
            raise ControlError(f"unknown task-priority algorithm {algorithm!r}; valid: "
                               f"{', '.join(PRIORITY_SOLVERS)}")
        cls = PRIORITY_SOLVERS[algorithm]
        valid = [p for p in inspect.signature(cls.__init__).parameters if p != "self"]
        bad = sorted(set(options) - set(valid))
        if bad:
            raise ControlError(f"algorithm {algorithm!r}: unknown option(s) {', '.join(bad)}; "
                               f"valid: {', '.join(valid)}")
        defaults = {"sigma0": self.params.sigma_damping, "lambda_max": self.params.lambda_max}
        kw = {k: v for k, v in defaults.items() if k in valid}
        kw.update(options)
        return cls(**kw)

    @classmethod
    def from_spec(cls, spec: str | Mapping | Sequence | None = None,
                  algorithm: str | None = None, params: ResolvedRatesParams | None = None,
                  backend: str = "auto") -> TaskPriority:
        """Build from a stack description (see :func:`rcmarm.control.stack.build_stack`):
        ``"rcm,pose,posture"`` or ``{algorithm = "sns", tasks = [{type = "rcm"}, ...]}``."""
        s = build_stack(spec, algorithm)
        return cls(s.tasks, s.algorithm, params, s.options, backend)

    def __setattr__(self, name: str, value: Any) -> None:
        if name in ("params", "solver", "backend", "tasks"):  # the compiled step reads them
            self.__dict__["_kernel"] = None
        if name == "tasks":
            object.__setattr__(self, "_levels",
                               tuple(t for t in value if t.kind != INEQUALITY))
            object.__setattr__(self, "_constraints",
                               tuple(t for t in value if t.kind == INEQUALITY))
            if not self._levels:
                raise ControlError("the stack needs at least one equality task (e.g. pose)")
            self.__dict__["_run"] = None  # new tasks: a new run
        object.__setattr__(self, name, value)

    def __getstate__(self) -> dict:  # pickle, deepcopy: the compiled step is rebuilt on use
        state = self.__dict__.copy()
        state["_kernel"] = None
        return state

    def __repr__(self) -> str:
        return (f"TaskPriority(tasks=[{', '.join(t.name for t in self.tasks)}], "
                f"solver={self.solver!r})")

    _kernel: Any = None
    _run: _Run | None = None
    _levels: tuple[Task, ...] = ()  # the equality tasks (set with ``tasks``)
    _constraints: tuple[Task, ...] = ()  # the inequality tasks

    # ---------------------------------------------------------------- the contract
    def controls(self, robot: Robot) -> Controls:
        """What the stack drives to the target: the union of what its tracking tasks do."""
        tr = [t.tracked for t in self._levels if t.tracks_target]
        pos, ori = any(p for p, _ in tr), any(o for _, o in tr)
        if pos and ori:
            return Controls()
        if pos:
            return Controls(True, False, "the end-effector position (the stack has no "
                                         "orientation task)")
        if ori:
            return Controls(False, True, "the end-effector orientation (the stack has no "
                                         "position task)")
        return Controls(False, False, "nothing (the stack has no task that follows the target)")

    def frame(self, robot: Robot) -> int:
        """The end effector: the controller's target is the end-effector pose."""
        return _arm(robot).eef_frame

    def reset(self, robot: Robot, q: ArrayLike | None = None) -> None:
        """Start a run at q (default: home): every task prepares its state (the RCM task
        takes its incision point, the RCM point at q unless a fixed point was given)."""
        _arm(robot)
        qq = np.array(robot.home if q is None else robot.check_q(q), dtype=float)
        states = {t.name: t.prepare(robot, qq) for t in self.tasks}
        self._run = _Run(robot, states, qq)
        k = self.__dict__.get("_kernel")
        if k is not None and k[0] is robot and k[2] is not None:
            self._load_states(k[2])

    @property
    def incision_point(self) -> NDArray[np.float64] | None:
        """The RCM task's incision point p_rcm0 (3,) [m] of the current run (None before a
        run, or without an RCM task)."""
        run = self._run
        for t in self.tasks:
            if isinstance(t, RcmStationary):
                return None if run is None else run.states.get(t.name)
        return None

    # ---------------------------------------------------------------- the step
    def step(self, robot: Robot, q: ArrayLike, X_ref: ArrayLike, *,
             feedforward: ArrayLike | None = None) -> StepResult:
        """One control period: tasks → prioritized joint rates within the limits → q_des.

        ``q`` (n,) the measured configuration, ``X_ref`` (4, 4) the end-effector target in
        the base frame (its rotation and the RCM clearance are not validated here: see
        :meth:`check_target`; a target that is not 4×4 or holds NaN/inf raises
        :class:`ControlError`). The result's ``twist``, ``position_error`` and
        ``orientation_error`` are the end effector's (eqs. 16–20); ``sigma_min`` is the
        smallest singular value of the end-effector Jacobian projected into the null space of
        the RCM task (of the plain Jacobian without an RCM task); ``scale`` the smallest task
        scale; ``tasks`` one :class:`TaskReport` per task. ``feedforward`` (6,) ``[v; ω]``:
        the target's velocity (base frame), added to the velocity of every task that follows
        the controller's target (pose, rcm_pose: 6 rows; position: v; orientation: ω), each
        part then saturated at v_max / ω_max; with a nonzero one the step is never
        ``converged`` (:meth:`Controller.step`).
        """
        run = self._run
        if run is None or run.robot is not robot:
            self.reset(robot, q)
            run = self._run
            assert run is not None
        k = self._kernel  # reset when tasks, params, solver or backend are assigned
        if k is None or k[0] is not robot or k[1] is not compiled_model(robot):
            k = self._build_kernel(robot)
        kern = k[2]
        if kern is not None:  # the compiled step watches for an external change itself
            for i, obstacles in k[3]:  # the other arms, now (a Scene keeps them up to date)
                kern.set_obstacles(i, *obstacles.segments())
            st = kern.step(q, X_ref) if feedforward is None else kern.step(q, X_ref, feedforward)
            if kern.restarts != run.restarts:  # it started a new run: take its states
                self._sync_states(kern)
            return st
        if q is not run.q_out and self._jumped(q):
            self.reset(robot, q)
        st = self._step_reference(robot, q, X_ref, feedforward=feedforward)
        # a copy: a caller that writes the next measurement into the same buffer is still seen
        run.q_in, run.q_out, run.qd = np.array(q, dtype=float), st.q, st.qd
        return st

    def _jumped(self, q: ArrayLike) -> bool:
        """Did q move since the last step by more than any plant following the commands
        could have (an external change)?"""
        run = self._run
        assert run is not None
        try:
            qa = np.asarray(q, dtype=float)
        except (TypeError, ValueError):
            return False  # step's check_q reports it
        if qa.shape != run.q_in.shape:
            return False
        vlim = np.asarray(run.robot.velocity_limit)
        cap = np.where(np.isfinite(vlim), vlim, np.maximum(1.0, 2.0 * np.abs(run.qd)))
        tol = JUMP_PERIODS * self.params.dt * cap + JUMP_SLACK
        with np.errstate(invalid="ignore"):
            return bool(np.any(np.abs(qa - run.q_in) > tol))

    def _build_kernel(self, robot: Robot) -> tuple:
        """(robot, its compiled model, the compiled step or None when the numpy step
        applies, the (index, obstacles) of its arm_avoidance tasks); the compiled step gets
        the external-change watch and the run's states."""
        _arm(robot)
        kern = None
        if self.backend != "reference":
            try:
                kern = compile_stack(robot, self.tasks, self.params, self.solver)
            except NotCompilable as e:
                if self.backend == "fast":
                    raise
                warnings.warn(f"TaskPriority: {e}; the step runs in numpy (slower)",
                              SlowPathWarning, stacklevel=4)
        if kern is not None:
            kern.watch(JUMP_PERIODS, JUMP_SLACK,
                       [i for i, t in enumerate(self.tasks) if t.state_from_q])
        # the arm_avoidance tasks' obstacles, handed to the compiled step at every step
        avoid = tuple((i, t.obstacles) for i, t in enumerate(self.tasks)
                      if isinstance(t, ArmAvoidance) and t.obstacles is not None)
        k = (robot, compiled_model(robot), kern, avoid if kern is not None else ())
        self._kernel = k
        if kern is not None and self._run is not None and self._run.robot is robot:
            self._load_states(kern)
        return k

    def _load_states(self, kern: Any) -> None:
        """Hand the run's states and its start q to the compiled step."""
        run = self._run
        assert run is not None
        for i, t in enumerate(self.tasks):  # the rcm task's incision point: the only state
            # the compiled step keeps (a safety task's capsules are compiled into it)
            kern.set_state(i, run.states.get(t.name) if isinstance(t, RcmStationary) else None)
        if run.q_out is None:
            kern.begin(run.q_in)
        run.restarts = kern.restarts

    def _sync_states(self, kern: Any) -> None:
        """The compiled step started a new run at an external change of q: its states."""
        run = self._run
        assert run is not None
        for i, t in enumerate(self.tasks):
            if t.state_from_q:
                run.states[t.name] = kern.get_state(i)
        run.restarts = kern.restarts

    def _step_reference(self, robot: Robot, q: ArrayLike, X_ref: ArrayLike, *,
                        feedforward: ArrayLike | None = None) -> StepResult:
        """:meth:`step` in numpy: any stack and algorithm; the definition the compiled step is
        tested against."""
        q = robot.check_q(q)
        ff = feedforward_array(feedforward)
        if self._run is None or self._run.robot is not robot:
            self.reset(robot, q)
        run = self._run
        assert run is not None
        prm = self.params
        X = robot.fk(q)
        lower, upper = joint_bounds(robot, q, X, prm)
        X_ref = target_array(X_ref)
        ctx = TaskContext(robot, q, X, prm, X_ref, lower, upper, run.states, ff)
        arm = ctx.arm
        t_eef, p_e, rv = ctx.twist(arm.eef_frame, X_ref)
        t_eef = ctx.feedforward_twist(t_eef)
        perr, oerr = math.hypot(*p_e), math.hypot(*rv)
        n = robot.n
        idle = self.idle_joints(robot)
        terms = [_hold(t, t.compute(ctx), idle, n) for t in self._levels]
        lb, ub = -np.inf * np.ones(n), np.inf * np.ones(n)
        cons = []
        for c in self._constraints:
            ct = c.compute(ctx)
            if ct.J.shape != (robot.n, robot.n) or ct.lower is None or ct.upper is None:
                raise ControlError(f"inequality task {c.name!r}: only bounds on the joint "
                                   "rates (J = I) are supported")
            lb, ub = np.maximum(lb, ct.lower), np.minimum(ub, ct.upper)
            cons.append(ct)
        if not holds_default_limits(self.tasks):  # the hard limits hold whatever it says
            hlb, hub = JointLimits().bounds(ctx)
            lb, ub = np.maximum(lb, hlb), np.minimum(ub, hub)
        if idle:
            lb[list(idle)] = 0.0  # a joint with no arm role is never driven
            ub[list(idle)] = 0.0
        sigma_min = self._sigma_min(ctx, idle)

        tracking = [t for t in self._levels if t.tracks_target]
        if (tracking and (ff is None or not ff.any())  # a moving reference is followed
                and all(t.reached(ctx) for t in tracking)):
            reports = self._reports(terms, cons, np.zeros(n), None, 1.0)
            return StepResult(q.copy(), np.zeros(n), t_eef, "converged", perr, oerr,
                              sigma_min, 0.0, 1.0, (), reports)

        sol, used = self._solve_active(terms, lb, ub)
        qd = sol.qd
        # The overall scaling (direction kept) that keeps every algorithm within the
        # limits; a no-op for the algorithms that handle the bounds themselves.
        s_all = 1.0
        if np.any(qd < lb) or np.any(qd > ub):
            s_all = max(0.0, max_feasible_scale(qd, np.zeros(n), lb, ub)[0])
            if s_all > 1.0 - SCALE_TOL:
                s_all = 1.0
            qd = np.clip(qd * s_all, lb, ub)
        if idle:  # exactly zero, whatever the algorithm's rounding
            qd = qd.copy()
            qd[list(idle)] = 0.0
        q_next = np.clip(q + qd * prm.dt, np.minimum(lower, q), np.maximum(upper, q))

        # joints that end the step at a position limit (they hold the motion there)
        # (not leaving it faster than RATE_TOL: an exact 0 may come out as rounding noise)
        tol, rtol = _core.LIMIT_TOL, _core.RATE_TOL
        at_limit = (((q_next >= upper - tol) & (qd >= -rtol))
                    | ((q_next <= lower + tol) & (qd <= rtol)))
        blocked = tuple(robot.actuated_joint_names[j] for j in np.flatnonzero(at_limit))
        moving_wanted = any(np.any(tm.t) for tm in terms)
        reports = self._reports(terms, cons, qd, sol.levels, s_all, used)
        scale = min([r.scale for r in reports] + [s_all])
        if float(np.abs(qd).max()) == 0.0 and moving_wanted:
            status = "stalled"
        elif scale < 1.0 - SCALE_TOL:
            status = "limited"
        else:
            status = "moving"
        damping = max((lr.damping for lr in sol.levels), default=0.0)
        return StepResult(q_next, qd, t_eef, status, perr, oerr, sigma_min, damping, scale,
                          blocked, reports)

    def _solve_active(self, terms: list[TaskTerms], lb: NDArray[np.float64],
                      ub: NDArray[np.float64]) -> tuple[Any, list[int | None]]:
        """Solve the levels, with the prioritized inequalities (``LEVEL_INEQUALITY``): first
        without them; if that leaves a bound, again with each such level's rows solved
        together (:func:`~rcmarm.control.priority.inequality.inequality_level`: the rates
        closest to the first solution that meet every row, the joint-rate bounds and the
        levels above) and the rows that bind there kept by the levels below (their rates
        fixed). A row the levels below still move past its bound is kept too (at the rate
        the level gave it) and the levels are solved again: at most one pass per row.
        Returns the solution and, per task of ``_levels``, its index among the solved
        levels (None: an inequality out of the solve)."""
        ineq = [t.kind == LEVEL_INEQUALITY for t in self._levels]
        levels: list[Level] = []
        used: list[int | None] = []
        for t, tm, q in zip(self._levels, terms, ineq, strict=True):
            used.append(None if q else len(levels))
            if not q:
                levels.append(Level(t.name, tm.J, tm.t, t.is_objective))
        sol = self.solver.solve(levels, lb, ub)
        held = [np.zeros(tm.J.shape[0], dtype=bool) for tm in terms]
        if not any(_violated(tm, sol.qd).any() for tm, q in zip(terms, ineq, strict=True) if q):
            return sol, used
        qd_des = sol.qd  # what the stack asks for without the inequalities
        keep = list(held)
        for _ in range(sum(h.size for h in held) + 1):
            levels, used = [], []
            for k, (t, tm, q) in enumerate(zip(self._levels, terms, ineq, strict=True)):
                if not q:
                    used.append(len(levels))
                    levels.append(Level(t.name, tm.J, tm.t, t.is_objective))
                    continue
                assert tm.lower is not None and tm.upper is not None
                qd_prev, N = self.solver.prefix(levels, lb, ub)
                qd_k, bind = inequality_level(tm.J, tm.lower, tm.upper, qd_prev, N, qd_des,
                                              lb, ub)
                keep[k] = bind | held[k]
                if not keep[k].any() and not self.solver.takes_rates:
                    used.append(None)
                    continue
                used.append(len(levels))
                J = tm.J[keep[k]]
                levels.append(Level(t.name, J, J @ qd_k, False, qd_k))
            sol = self.solver.solve(levels, lb, ub)
            more = False
            for k, (tm, q) in enumerate(zip(terms, ineq, strict=True)):
                if q:
                    new = _violated(tm, sol.qd) & ~keep[k]
                    held[k] = held[k] | new
                    more |= bool(new.any())
            if not more:
                break
        return sol, used

    def _reports(self, terms: list[TaskTerms], cons: list[TaskTerms], qd: NDArray[np.float64],
                 levels: tuple[LevelResult, ...] | None, s_all: float,
                 used: Sequence[int | None] | None = None) -> tuple[TaskReport, ...]:
        """One report per task: equality tasks (and prioritized inequalities) in order, then
        the inequality tasks. A prioritized inequality's residual is its largest bound
        violation."""
        out = []
        for k, (t, tm) in enumerate(zip(self._levels, terms, strict=True)):
            if t.kind == LEVEL_INEQUALITY:
                assert tm.lower is not None and tm.upper is not None
                v = tm.J @ qd
                res = float(max(0.0, np.max(tm.lower - v, initial=0.0),
                                np.max(v - tm.upper, initial=0.0)))
            else:
                res = float(np.linalg.norm(tm.J @ qd - tm.t))
            j = k if used is None else used[k]
            if levels is None or j is None:
                out.append(TaskReport(t.name, t.type_name, res))
            else:
                lr = levels[j]
                out.append(TaskReport(t.name, t.type_name, res, lr.scale * s_all, lr.rank,
                                      lr.sigma_min, lr.damping))
        for c, ct in zip(self._constraints, cons, strict=True):
            assert ct.lower is not None and ct.upper is not None
            v = ct.J @ qd
            viol = float(max(0.0, np.max(ct.lower - v), np.max(v - ct.upper)))
            out.append(TaskReport(c.name, c.type_name, viol))
        return tuple(out)

    def idle_joints(self, robot: Robot) -> tuple[int, ...]:
        """The actuated joints this controller never drives (rate exactly 0): those with no
        arm role to drive (a gripper, a held joint, no role; :attr:`RcmArm.driven`) that no
        task names."""
        return idle_joints(robot, self.tasks)

    def _sigma_min(self, ctx: TaskContext, idle: tuple[int, ...] = ()) -> float:
        """σ_min (6th singular value) of the end-effector Jacobian (over the driven joints)
        projected into the null space of the RCM task (its linear RCM rows)."""
        arm = ctx.arm
        J = _without(ctx.jacobian(arm.eef_frame), idle)  # (6, n)
        if any(isinstance(t, RcmStationary) for t in self._levels):
            d = decompose(_without(ctx.jacobian(arm.rcm_frame), idle)[:3])
            V = d.Vt[:d.rank]  # (r, n) row space of the RCM task
            J = J - (J @ V.T) @ V
        ev = np.linalg.eigvalsh(J @ J.T)  # σ² ascending
        return float(np.sqrt(max(ev[0], 0.0)))


def _violated(tm: TaskTerms, qd: NDArray[np.float64]) -> NDArray[np.bool_]:
    """The rows of a prioritized inequality that the rates qd leave by more than
    :data:`ACTIVE_TOL`."""
    assert tm.lower is not None and tm.upper is not None
    v = tm.J @ qd
    with np.errstate(invalid="ignore"):
        viol = np.maximum(tm.lower - v, v - tm.upper)
    return np.isfinite(viol) & (viol > ACTIVE_TOL)


def _without(J: NDArray[np.float64], idle: tuple[int, ...]) -> NDArray[np.float64]:
    """J with the columns of the idle joints zeroed (a copy when there are any)."""
    if not idle:
        return J
    J = J.copy()
    J[:, list(idle)] = 0.0
    return J


def _hold(task: Task, tm: TaskTerms, idle: tuple[int, ...], n: int) -> TaskTerms:
    """A level's terms with the idle joints taken out: the columns of J zeroed, or for an
    objective over all joints (J = I) their desired rates set to 0."""
    if not idle:
        return tm
    if task.is_objective and tm.J.shape == (n, n):
        t = tm.t.copy()
        t[list(idle)] = 0.0
        return tm._replace(t=t)
    return tm._replace(J=_without(tm.J, idle))
