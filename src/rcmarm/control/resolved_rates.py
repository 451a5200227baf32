"""The resolved-rates controller (the design document's section 3, eqs. 15–23)."""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from .. import _core
from ..exceptions import ControlError, NotCompilable
from ..kinematics.fast import compiled_model
from .controller import (
    STEP_STATUSES,
    Controller,
    Controls,
    SlowPathWarning,
    StepResult,
    _check_backend,
    feedforward_array,
    joint_bounds,
    target_array,
)
from .modes import MODES, Cartesian5, Cartesian6, ControlMode, Full, Spherical
from .params import ResolvedRatesParams
from .solvers import SOLVERS, DampedLeastSquares, Solver

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["ResolvedRates", "StepResult", "STEP_STATUSES"]

#: A joint within this of a position limit is at it [rad, m] (the compiled core's constant).
_LIMIT_TOL = _core.LIMIT_TOL
#: A joint at a limit blocks only when its rate pushes outward by more than this [rad/s, m/s]:
#: a rate at rounding level (e.g. an exact 0 computed as ±1e-17) is no push, so the choice does
#: not depend on rounding noise (both backends).
_RATE_TOL = _core.RATE_TOL
# The built-in modes the compiled step implements, as the rows of its "rates" task (kind 0: a 6D
# pose task of the mode's frame; kind 1: cartesian5's RCM point and roll-axis direction). A
# subclass may change the math (its task()), so the match is by exact type.
_FAST_MODES = {Spherical: 0, Full: 0, Cartesian6: 0, Cartesian5: 1}


class ResolvedRates(Controller):
    """Resolved-rates control of an RCM arm in one of the document's modes.

    >>> ctrl = ResolvedRates(mode="spherical")
    >>> step = ctrl.step(robot, q, X_ref)   # doctest: +SKIP
    >>> q = step.q

    Args:
        mode: ``spherical``, ``cartesian5``, ``cartesian6``, ``full`` or a ``ControlMode``.
        params: :class:`ResolvedRatesParams` (defaults for a surgical arm at 1 kHz).
        solver: ``dls`` (default), ``pinv`` or a ``Solver``.
        backend: ``auto`` (default): the compiled core (``rcmarm._core``; the same results as
            the reference to 1e-12, docs/performance.md) for a built-in mode with the ``dls``
            solver, else the numpy code with a warning. ``fast``: the compiled core or
            :class:`~rcmarm.exceptions.NotCompilable`. ``reference``: always the numpy code
            (:meth:`_step_reference`). Mode, solver and params are immutable values: assigning
            a new one rebuilds the compiled step.
    """

    def __init__(self, mode: str | ControlMode = "spherical",
                 params: ResolvedRatesParams | None = None, solver: str | Solver = "dls",
                 backend: str = "auto"):
        self.backend = _check_backend(backend)
        self._fast_cache: tuple | None = None
        self.params = params or ResolvedRatesParams()
        if isinstance(mode, str):
            if mode not in MODES:
                raise ControlError(f"unknown control mode {mode!r}; valid: {', '.join(MODES)}")
            mode = MODES[mode]()
        self.mode = mode
        if not isinstance(mode, ControlMode):
            raise ControlError(f"mode must be a mode name or a ControlMode, got {mode!r}")
        if isinstance(solver, str):
            if solver not in SOLVERS:
                raise ControlError(f"unknown solver {solver!r}; valid: {', '.join(SOLVERS)}")
            if solver == "dls":
                solver = DampedLeastSquares(self.params.sigma_damping, self.params.lambda_max)
            else:
                solver = SOLVERS[solver]()
        self.solver = solver

    def __repr__(self) -> str:
        return f"ResolvedRates(mode={self.mode.name!r}, solver={self.solver!r})"

    def __setattr__(self, name: str, value) -> None:
        if name in ("mode", "solver", "params", "backend"):  # the compiled step depends on them
            self.__dict__["_fast_cache"] = None
        if name == "mode":
            object.__setattr__(self, "name", value.name)
        object.__setattr__(self, name, value)

    def controls(self, robot: Robot) -> Controls:
        """What the mode drives to the target on this arm (e.g. an endoscope arm's
        spherical mode: the tip position and the roll about the scope axis)."""
        return self.mode.controls(robot)

    def frame(self, robot: Robot) -> int:
        """The mode's driven frame: the end effector (spherical, full) or the RCM frame
        (cartesian5, cartesian6)."""
        return self.mode.frame(robot)

    # ---------------------------------------------------------------- the step
    def step(self, robot: Robot, q: ArrayLike, X_ref: ArrayLike, *,
             feedforward: ArrayLike | None = None) -> StepResult:
        """One control period: pose error → twist → joint rates → limits → q_des (eq. 23).

        ``q`` (n,) is the current configuration, ``X_ref`` (4, 4) the target pose of the
        mode's frame in the base frame (its rotation and the RCM clearance are not validated
        here: see :meth:`check_target`; a target that is not 4×4 or holds NaN/inf raises
        :class:`ControlError`). ``feedforward`` (6,) ``[v; ω]``: the target's velocity, base
        frame, added to the proportional twist of each part then saturated at v_max / ω_max
        along the sum (:meth:`Controller.step`); with a nonzero one the step is never
        ``converged``.
        """
        c = self._fast_cache  # reset when mode, solver, params or backend are assigned
        if c is None or c[0] is not robot or c[1] is not compiled_model(robot):
            c = self._fast_cache = self._build_stepper(robot)
        if c[2] is None:
            return self._step_reference(robot, q, X_ref, feedforward=feedforward)
        out = c[2].step(q, X_ref) if feedforward is None else c[2].step(q, X_ref, feedforward)
        qn, qd, t, code, pe, oe, smin, lam, scale, blocked, _ = out  # no task reports
        return StepResult(qn, qd, t, STEP_STATUSES[code], pe, oe, smin, lam, scale, blocked)

    def _build_stepper(self, robot: Robot, velocity_limit: ArrayLike | None = None) -> tuple:
        """(robot, its compiled model, the compiled step or None when the numpy step
        applies). ``velocity_limit`` (n,) replaces the robot's joint velocity limits (the IK
        iteration's per-step caps, :mod:`rcmarm.control.ik`).

        The compiled step is the task-priority core's (``_core.StackStep``) as a one-level
        stack: one "rates" task (the mode's Jacobian columns and twist) solved by its DLS
        solver row, ResolvedRates._step_reference's algorithm; its ``step(q, X_ref[,
        feedforward])`` returns plain values (compiled.step_result's order; no reports)."""
        model = compiled_model(robot)
        arm = self.mode._arm(robot)
        if isinstance(self.mode, (Cartesian5, Cartesian6)) and not arm.cartesian:
            raise ControlError(f"mode {self.mode.name!r} drives the Cartesian arm, and this arm "
                               "has no Cartesian joints (use spherical or full)")
        if not self.mode.joints(robot):
            raise ControlError(f"mode {self.mode.name!r} moves no joint of this arm")
        if self.backend == "reference":
            return (robot, model, None)
        kind = _FAST_MODES.get(type(self.mode)) if self.mode.compiled(robot) else None
        why = ""
        if kind is None:
            why = f"the mode {self.mode!r} has no compiled form on this arm"
        elif type(self.solver) is not DampedLeastSquares:
            why = (f"the solver {self.solver.name!r} ({self.solver!r}) has no compiled form "
                   "(the compiled step is dls)")
        if why:
            if self.backend == "fast":
                raise NotCompilable(f"ResolvedRates(backend='fast'): {why}; use "
                                    "backend='auto' or 'reference' for the numpy step")
            warnings.warn(f"ResolvedRates: {why}; the step runs in numpy (slower)",
                          SlowPathWarning, stacklevel=3)
            return (robot, model, None)
        from .compiled import step_spec  # imports task_priority: a late import

        sol = self.solver
        assert isinstance(sol, DampedLeastSquares) and kind is not None
        task = {"type": _core.TASK_TYPES["rates"],
                "floats": tuple(float(x) for x in arm.roll_axis),
                "ints": (kind, self.mode.frame(robot), arm.car_frame,
                         *(int(j) for j in self.mode.joints(robot))),
                "name": self.mode.name, "type_name": "rates", "tracks": True, "kind": 0}
        spec = step_spec(robot, self.params,
                         {"algorithm": "dls", "sigma0": sol.sigma0, "lambda_max": sol.lambda_max},
                         (task,), velocity_limit=velocity_limit)
        return (robot, model, _core.StackStep(model, spec))

    def _step_reference(self, robot: Robot, q: ArrayLike, X_ref: ArrayLike, *,
                        feedforward: ArrayLike | None = None) -> StepResult:
        """:meth:`step` in numpy: any mode and solver; the definition the compiled step is
        tested against."""
        q = robot.check_q(q)
        X_ref = target_array(X_ref)
        ff = feedforward_array(feedforward)
        prm = self.params
        X = robot.fk(q)
        if ff is None:
            task = self.mode.task(robot, X, X_ref, prm)
        else:
            try:
                task = self.mode.task(robot, X, X_ref, prm, feedforward=ff)
            except TypeError as e:
                if "feedforward" not in str(e):
                    raise
                raise ControlError(f"the mode {self.mode!r} takes no feedforward (its task() "
                                   "has no feedforward argument)") from None
        n = robot.n
        # Converged means inside p_eps and theta_eps, nothing else (eqs. 17, 19), and a
        # reference that does not move (no nonzero feedforward).
        if (task.position_error < prm.p_eps and task.orientation_error < prm.theta_eps
                and (ff is None or not ff.any())):
            s = self.solver.solve(task.J, task.t)
            return StepResult(q.copy(), np.zeros(n), task.t, "converged", task.position_error,
                              task.orientation_error, s.sigma_min, s.damping)
        joints = np.array(self.mode.joints(robot), dtype=np.intp)
        lower, upper = joint_bounds(robot, q, X, prm)
        qj, lo, hi, vlim = q[joints], lower[joints], upper[joints], robot.velocity_limit[joints]

        active = np.ones(len(joints), dtype=bool)
        sol = self.solver.solve(task.J, task.t)
        sigma_min, damping = sol.sigma_min, sol.damping
        qd = sol.qd
        while True:
            # A joint at a limit that the solution pushes further out (faster than _RATE_TOL) is
            # removed and the task re-solved with the others (the commanded direction is then
            # met as well as the remaining joints allow).
            out = active & (((qj <= lo + _LIMIT_TOL) & (qd < -_RATE_TOL)) |
                            ((qj >= hi - _LIMIT_TOL) & (qd > _RATE_TOL)))
            if not out.any():
                break
            active &= ~out
            qd = np.zeros(len(joints))
            if not active.any():
                break
            qd[active] = self.solver.solve(task.J[:, active], task.t).qd
        blocked = tuple(robot.actuated_joint_names[j] for j in joints[~active])

        # Scale the whole step (direction kept): velocity limits, then position limits.
        scale = 1.0
        a = np.abs(qd)
        with np.errstate(divide="ignore", invalid="ignore"):
            rv = np.where(a > vlim, vlim / a, 1.0)
        scale = min(scale, float(rv.min()) if rv.size else 1.0)
        dq = qd * scale * prm.dt
        nxt = qj + dq
        # A joint at a limit (within _LIMIT_TOL, a hair outside included) scales nothing: the
        # blocking rule above governs it, the clip below holds it.
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # unused entries
            over = np.where((nxt > hi) & (qj < hi - _LIMIT_TOL), (hi - qj) / dq, 1.0)
            under = np.where((nxt < lo) & (qj > lo + _LIMIT_TOL), (lo - qj) / dq, 1.0)
        s_pos = float(min(over.min(), under.min())) if len(joints) else 1.0
        scale *= max(0.0, min(1.0, s_pos))
        qd_full = np.zeros(n)
        qd_full[joints] = qd * scale
        q_next = q.copy()
        q_next[joints] = np.clip(qj + qd * scale * prm.dt, np.minimum(lo, qj),
                                 np.maximum(hi, qj))
        moved = float(np.abs(qd_full).max()) > 0.0
        if not moved:
            status = "stalled"
        elif scale < 1.0 or blocked:
            status = "limited"
        else:
            status = "moving"
        return StepResult(q_next, qd_full, task.t, status, task.position_error,
                          task.orientation_error, sigma_min, damping, scale, blocked)
