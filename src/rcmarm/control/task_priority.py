"""The task-priority controller: a stack of tasks with strict priorities (issue #4).

The design document's "future development: task priority redundancy resolution": with all
11 joints the arm has 5 spare degrees of freedom; the default stack uses them to hold the
RCM at the incision point (level 1) while the end effector reaches its target (level 2),
and to stay away from the joint limits (level 3), with the limits themselves as hard
bounds at every level.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _core
from ..exceptions import ControlError
from .modes import Full
from .params import ResolvedRatesParams
from .priority import PRIORITY_SOLVERS, Level, LevelResult, PrioritySolver
from .priority.base import decompose, max_feasible_scale
from .priority.sns import SaturationInNullSpace
from .resolved_rates import (
    BACKENDS,
    STEP_STATUSES,
    ResolvedRates,
    StepResult,
    _insertion_frames,
    target_array,
)
from .stack import DEFAULT_ALGORITHM, DEFAULT_STACK, build_stack
from .tasks import (
    EndEffectorPose,
    JointLimitAvoidance,
    JointLimits,
    RcmStationary,
    Task,
    TaskContext,
    TaskTerms,
)
from .tasks.task import INEQUALITY

if TYPE_CHECKING:
    from ..model.robot import Robot

__all__ = ["TaskPriority", "TaskReport"]

_SCALE_TOL = 1e-9


@dataclass(frozen=True)
class TaskReport:
    """What one task got at one step (``StepResult.tasks``).

    Attributes:
        name: the task's label.
        type: its registry name (``rcm``, ``pose``, ...).
        residual: ``|J_k q̇ − t_k|`` with the commanded q̇ [task units: m/s, rad/s, ...]; for
            an inequality task, the largest bound violation (0 when met).
        scale: factor in [0, 1] its velocity was slowed by to respect the limits (the
            solver's task scaling times the controller's overall scaling); 1 if not slowed.
        rank: rank of its Jacobian projected into the null space of the tasks above.
        sigma_min: smallest nonzero singular value of that projected Jacobian.
        damping: λ the solver used for it.
    """

    name: str
    type: str
    residual: float
    scale: float = 1.0
    rank: int = 0
    sigma_min: float = 0.0
    damping: float = 0.0


class TaskPriority:
    """Strict task-priority control of an RCM arm over all its joints.

    The same interface as :class:`ResolvedRates` (``params``, ``mode``, ``check_target``,
    ``step``), so :func:`rcmarm.sim.simulate` runs it.

    >>> ctrl = TaskPriority()                        # rcm > pose > limit avoidance, sns
    >>> ctrl = TaskPriority.from_spec("rcm,pose,posture", algorithm="hqp")
    >>> step = ctrl.step(robot, q, X_ref)            # doctest: +SKIP
    >>> [(r.name, r.residual, r.scale) for r in step.tasks]   # doctest: +SKIP

    Args:
        tasks: the stack, highest priority first (equality tasks in order; inequality tasks
            are hard constraints at every level). None for the default stack
            (:data:`rcmarm.control.stack.DEFAULT_STACK`). A :class:`JointLimits` is added
            if the stack has no inequality task: the joint limits always hold.
        algorithm: ``sns`` (default), ``hqp``, ``nullspace``, ``robust``, ``gradient`` or a
            :class:`PrioritySolver`.
        params: :class:`ResolvedRatesParams` (Δt, v_max, ω_max, ε's of the pose tasks; the
            damping σ₀ = ``sigma_damping`` and λ_max = ``lambda_max`` of the solvers).
        options: keyword options of the algorithm (e.g. ``{"form": "chiaverini"}``).
        backend: ``fast`` (default): the default stack (``rcm``, ``pose``,
            ``limit_avoidance``, ``joint_limits``; any gains, joint-limit margin and velocity
            scale, names) with the ``sns`` algorithm (any options) runs the whole step in the
            compiled core (``rcmarm._core``; same results as the numpy code, see
            docs/performance.md); other stacks and algorithms run the numpy code. The
            compiled step reads the tasks' and the solver's parameters when it is built, at
            the first step of a run (:meth:`reset`; ``simulate`` resets every run) or after
            ``params``, ``solver`` or ``backend`` is assigned.
            ``reference``: always the numpy code (:meth:`_step_reference`).
    """

    _kernel: tuple | None = None

    def __init__(self, tasks: Sequence[Task] | None = None,
                 algorithm: str | PrioritySolver = DEFAULT_ALGORITHM,
                 params: ResolvedRatesParams | None = None,
                 options: Mapping[str, object] | None = None, backend: str = "fast"):
        if backend not in BACKENDS:
            raise ControlError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")
        self.backend = backend
        self.params = params or ResolvedRatesParams()
        self.mode = Full()
        self._rr = ResolvedRates(self.mode, self.params)  # target checks, joint bounds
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
        self.tasks: tuple[Task, ...] = tuple(tasks)
        self._levels = tuple(t for t in tasks if t.kind != INEQUALITY)
        self._constraints = tuple(t for t in tasks if t.kind == INEQUALITY)
        if not self._levels:
            raise ControlError("the stack needs at least one equality task (e.g. pose)")
        self._hard = JointLimits()
        self._default_limits = any(type(c) is JointLimits and c.gain == 1.0
                                   and c.velocity_scale == 1.0 for c in self._constraints)
        self._has_rcm = any(isinstance(t, RcmStationary) for t in self._levels)
        self.solver = self._make_solver(algorithm, dict(options or {}))
        self._robot: Robot | None = None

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
                  backend: str = "fast") -> TaskPriority:
        """Build from a stack description (see :func:`rcmarm.control.stack.build_stack`):
        ``"rcm,pose,posture"`` or ``{algorithm = "sns", tasks = [{type = "rcm"}, ...]}``."""
        s = build_stack(spec, algorithm)
        return cls(s.tasks, s.algorithm, params, s.options, backend)

    def __setattr__(self, name: str, value) -> None:
        if name in ("params", "solver", "backend"):  # the compiled step depends on them
            self.__dict__["_kernel"] = None
        object.__setattr__(self, name, value)

    def __getstate__(self) -> dict:  # pickle, deepcopy: the compiled step is rebuilt on use
        state = self.__dict__.copy()
        state["_kernel"] = None
        return state

    def __repr__(self) -> str:
        return (f"TaskPriority(tasks=[{', '.join(t.name for t in self.tasks)}], "
                f"solver={self.solver!r})")

    # ---------------------------------------------------------------- run control
    def reset(self, robot: Robot, q: ArrayLike | None = None) -> None:
        """Start a run at q (default: home): stateful tasks capture their references (the
        RCM task its incision point). :func:`rcmarm.sim.simulate` calls it; ``step`` calls
        it on its first use with a robot."""
        qq = robot.home if q is None else robot.check_q(q)
        if robot.arm is None:
            raise ControlError("task-priority control needs an arm description (load the arm "
                               "from its TOML)")
        for t in self.tasks:
            t.reset(robot, qq)
        self._robot = robot
        self._kernel = None  # rebuilt at the next step with the tasks' current parameters

    def check_target(self, robot: Robot, X_ref: ArrayLike) -> NDArray[np.float64]:
        """Validate an end-effector target (4, 4): as :meth:`ResolvedRates.check_target`."""
        return self._rr.check_target(robot, X_ref)

    # ---------------------------------------------------------------- the step
    def step(self, robot: Robot, q: ArrayLike, X_ref: ArrayLike) -> StepResult:
        """One control period: tasks → prioritized joint rates within the limits → q_des.

        ``q`` (n,) the current configuration, ``X_ref`` (4, 4) the end-effector target in the
        base frame (its rotation and the RCM clearance are not validated here: see
        :meth:`check_target`; a target that is not 4×4 or holds NaN/inf raises
        :class:`ControlError`). The result's ``twist``, ``position_error`` and
        ``orientation_error`` are the end effector's (eqs. 16–20); ``sigma_min`` is the
        smallest singular value of the end-effector Jacobian projected into the null space of
        the RCM task (of the plain Jacobian without an RCM task); ``scale`` the smallest task
        scale; ``tasks`` one :class:`TaskReport` per task.
        """
        k = self._kernel  # reset by reset() and when params, solver or backend are assigned
        if k is None or k[0] is not robot or k[1] is not robot._fast:
            k = self._build_kernel(robot, q)
        if k[2] is None:
            return self._step_reference(robot, q, X_ref)
        qn, qd, tw, st, pe, oe, smin, lam, scale, blocked, a, b, c, d = k[2].step(q, X_ref,
                                                                                 k[3]._p0)
        # The reports' fields come as dicts: TaskReport objects without the frozen dataclass's
        # __init__ (~0.2 µs instead of ~0.9 µs each); the same objects.
        ra, rb, rc, rd = _new(TaskReport), _new(TaskReport), _new(TaskReport), _new(TaskReport)
        ra.__dict__.update(a)
        rb.__dict__.update(b)
        rc.__dict__.update(c)
        rd.__dict__.update(d)
        return StepResult(qn, qd, tw, st, pe, oe, smin, lam, scale, blocked, (ra, rb, rc, rd))

    def _build_kernel(self, robot: Robot, q: ArrayLike) -> tuple:
        """(robot, robot._fast, the compiled step or None when the numpy step applies, the
        rcm task); resets the run for a new robot as step does."""
        if self._robot is not robot:
            self.reset(robot, robot.check_q(q))
        lv, cons = self._levels, self._constraints
        kern = None
        if (self.backend == "fast" and type(self.solver) is SaturationInNullSpace
                and [type(t) for t in lv] == [RcmStationary, EndEffectorPose, JointLimitAvoidance]
                and len(cons) == 1 and type(cons[0]) is JointLimits
                and lv[1].target is None and lv[0].incision_point is not None):
            arm = robot.arm
            if lv[1].frame is None or robot.frame_id(lv[1].frame) == arm.eef_frame:
                prm, sol, jl = self.params, self.solver, cons[0]
                depth = self._rr.params.min_insertion_depth  # as joint_bounds reads it
                ins_f, wf = _insertion_frames(robot)
                kern = _core.TaskPriorityStep(
                    robot._fast, arm.eef_frame, arm.rcm_frame, robot.lower, robot.upper,
                    robot.velocity_limit,
                    (prm.dt, prm.v_max, prm.w_max, prm.p_eps, prm.theta_eps, prm.n_t, prm.n_r,
                     depth),
                    arm.insertion if depth > 0 else -1, ins_f, wf, robot.tree.axis[ins_f],
                    (sol.sigma0, sol.lambda_max, sol.rcond),
                    (lv[0].gain, lv[2].gain, jl.gain, jl.margin, jl.velocity_scale,
                     not self._default_limits),
                    _REPORT_FIELDS, tuple((t.name, t.type_name) for t in (*lv, *cons)),
                    STEP_STATUSES)
        k = (robot, robot._fast, kern, lv[0])
        self._kernel = k
        return k

    def _step_reference(self, robot: Robot, q: ArrayLike, X_ref: ArrayLike) -> StepResult:
        """:meth:`step` in numpy: any stack and algorithm; the definition the compiled step is
        tested against."""
        q = robot.check_q(q)
        if self._robot is not robot:
            self.reset(robot, q)
        prm = self.params
        X = robot.fk(q)
        lower, upper = self._rr.joint_bounds(robot, q, X)
        X_ref = target_array(X_ref)
        ctx = TaskContext(robot, q, X, prm, X_ref, lower, upper)
        arm = ctx.arm
        t_eef, p_e, rv = ctx.twist(arm.eef_frame, X_ref)
        perr, oerr = float(np.linalg.norm(p_e)), float(np.linalg.norm(rv))
        terms = [t.compute(ctx) for t in self._levels]
        lb = ub = None
        cons = []
        for c in self._constraints:
            ct = c.compute(ctx)
            if ct.J.shape != (robot.n, robot.n):
                raise ControlError(f"inequality task {c.name!r}: only bounds on the joint "
                                   "rates (J = I) are supported")
            if lb is None:
                lb, ub = ct.lower, ct.upper
            else:
                lb, ub = np.maximum(lb, ct.lower), np.minimum(ub, ct.upper)
            cons.append(ct)
        if not self._default_limits:  # the hard limits hold whatever the stack says
            hlb, hub = self._hard.bounds(ctx)
            lb, ub = np.maximum(lb, hlb), np.minimum(ub, hub)
        sigma_min = self._sigma_min(ctx)
        n = robot.n

        tracking = [k for k, t in enumerate(self._levels) if t.tracks_target]
        if tracking and not any(np.any(terms[k].t) for k in tracking):
            reports = self._reports(terms, cons, np.zeros(n), None, 1.0)
            return StepResult(q.copy(), np.zeros(n), t_eef, "converged", perr, oerr,
                              sigma_min, 0.0, 1.0, (), reports)

        levels = [Level(t.name, tm.J, tm.t, t.is_objective)
                  for t, tm in zip(self._levels, terms, strict=True)]
        sol = self.solver.solve(levels, lb, ub)
        qd = sol.qd
        # The overall scaling (direction kept) that keeps every algorithm within the
        # limits; a no-op for the algorithms that handle the bounds themselves.
        s_all = 1.0
        if np.any(qd < lb) or np.any(qd > ub):
            s_all = max(0.0, max_feasible_scale(qd, np.zeros(n), lb, ub)[0])
            if s_all > 1.0 - _SCALE_TOL:
                s_all = 1.0
            qd = np.clip(qd * s_all, lb, ub)
        q_next = np.clip(q + qd * prm.dt, np.minimum(lower, q), np.maximum(upper, q))

        # joints that end the step at a position limit (they hold the motion there)
        at_limit = (((q_next >= upper - 1e-12) & (qd >= 0))
                    | ((q_next <= lower + 1e-12) & (qd <= 0)))
        blocked = tuple(robot.actuated_joint_names[j] for j in np.flatnonzero(at_limit))
        moving_wanted = any(np.any(tm.t) for tm in terms)
        reports = self._reports(terms, cons, qd, sol.levels, s_all)
        scale = min([r.scale for r in reports] + [s_all])
        if float(np.abs(qd).max()) == 0.0 and moving_wanted:
            status = "stalled"
        elif scale < 1.0 - _SCALE_TOL:
            status = "limited"
        else:
            status = "moving"
        damping = max((lr.damping for lr in sol.levels), default=0.0)
        return StepResult(q_next, qd, t_eef, status, perr, oerr, sigma_min, damping, scale,
                          blocked, reports)

    def _reports(self, terms: list[TaskTerms], cons: list[TaskTerms], qd: NDArray[np.float64],
                 levels: tuple[LevelResult, ...] | None, s_all: float
                 ) -> tuple[TaskReport, ...]:
        """One report per task: equality tasks in order, then the inequality tasks."""
        out = []
        for k, (t, tm) in enumerate(zip(self._levels, terms, strict=True)):
            res = float(np.linalg.norm(tm.J @ qd - tm.t))
            if levels is None:
                out.append(TaskReport(t.name, t.type_name, res))
            else:
                lr = levels[k]
                out.append(TaskReport(t.name, t.type_name, res, lr.scale * s_all, lr.rank,
                                      lr.sigma_min, lr.damping))
        for c, ct in zip(self._constraints, cons, strict=True):
            v = ct.J @ qd
            viol = float(max(0.0, np.max(ct.lower - v), np.max(v - ct.upper)))
            out.append(TaskReport(c.name, c.type_name, viol))
        return tuple(out)

    def _sigma_min(self, ctx: TaskContext) -> float:
        """σ_min (6th singular value) of the end-effector Jacobian projected into the null
        space of the RCM task (its linear RCM rows)."""
        arm = ctx.arm
        J = ctx.jacobian(arm.eef_frame)  # (6, n)
        if self._has_rcm:
            d = decompose(ctx.jacobian(arm.rcm_frame)[:3])
            V = d.Vt[:d.rank]  # (r, n) row space of the RCM task
            J = J - (J @ V.T) @ V
        ev = np.linalg.eigvalsh(J @ J.T)  # σ² ascending
        return float(np.sqrt(max(ev[0], 0.0)))


_new = object.__new__
_REPORT_FIELDS = tuple(f.name for f in fields(TaskReport))
