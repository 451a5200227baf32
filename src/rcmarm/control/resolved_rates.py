"""The resolved-rates controller (the design document's section 3, eqs. 15–23)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _core
from ..exceptions import ControlError
from .modes import MODES, Cartesian5, Cartesian6, ControlMode, Full, Spherical
from .params import ResolvedRatesParams
from .solvers import SOLVERS, DampedLeastSquares, Solver

if TYPE_CHECKING:
    from ..model.robot import Robot

__all__ = ["ResolvedRates", "StepResult", "STEP_STATUSES"]

#: Per-step statuses: ``converged`` (inside p_eps and θ_eps: no motion), ``moving``,
#: ``limited`` (the step was scaled down by a joint velocity or position limit),
#: ``stalled`` (joints at their limits block the commanded direction: no motion possible).
STEP_STATUSES = ("converged", "moving", "limited", "stalled")

_LIMIT_TOL = 1e-12
#: A joint at a limit blocks only when its rate pushes outward by more than this [rad/s, m/s]:
#: a rate at rounding level (e.g. an exact 0 computed as ±1e-17) is no push, so the choice does
#: not depend on rounding noise (both backends).
_RATE_TOL = 1e-12
BACKENDS = ("fast", "reference")
# The built-in modes the compiled step implements (kind 0: a 6D pose task of the mode's frame;
# kind 1: cartesian5's RCM point and roll-axis direction).
_FAST_MODES = {Spherical: 0, Full: 0, Cartesian6: 0, Cartesian5: 1}


@dataclass
class StepResult:
    """One control step.

    Attributes:
        q: next joint configuration q_des (n,) (eq. 23).
        qd: joint rates (n,) [rad/s, m/s], zero for held joints (eq. 22).
        twist: commanded task velocity (m,) (eq. 20; 6 rows, 5 in ``cartesian5``).
        status: one of ``STEP_STATUSES``.
        position_error: [m] before the step.
        orientation_error: [rad] before the step.
        sigma_min: smallest singular value of the task Jacobian.
        damping: λ used by the solver.
        scale: factor (0..1] applied to the whole step by the limits.
        blocked: names of joints removed from the solve because they sit at a limit.
        tasks: per-task reports of a task-priority controller (empty here).
    """

    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    twist: NDArray[np.float64]
    status: str
    position_error: float
    orientation_error: float
    sigma_min: float
    damping: float = 0.0
    scale: float = 1.0
    blocked: tuple[str, ...] = field(default=())
    tasks: tuple = field(default=())


class ResolvedRates:
    """Resolved-rates control of an RCM arm in one of the document's modes.

    >>> ctrl = ResolvedRates(mode="spherical")
    >>> step = ctrl.step(robot, q, X_ref)   # doctest: +SKIP
    >>> q = step.q

    Args:
        mode: ``spherical``, ``cartesian5``, ``cartesian6``, ``full`` or a ``ControlMode``.
        params: :class:`ResolvedRatesParams` (defaults for a surgical arm at 1 kHz).
        solver: ``dls`` (default), ``pinv`` or a ``Solver``.
        backend: ``fast`` (default): a built-in mode with the ``dls`` solver runs the whole step
            in the compiled core (``rcmarm._core``; same results as the reference to 1e-12, see
            docs/performance.md); other modes and solvers run the numpy code. The compiled step
            reads the solver's ``sigma0`` and ``lambda_max`` when it is built: assign a new
            solver (or mode, params) to change them.
            ``reference``: always the numpy code (:meth:`_step_reference`).
    """

    def __init__(self, mode: str | ControlMode = "spherical",
                 params: ResolvedRatesParams | None = None, solver: str | Solver = "dls",
                 backend: str = "fast"):
        if backend not in BACKENDS:
            raise ControlError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")
        self.backend = backend
        self._fast_cache: tuple | None = None
        self.params = params or ResolvedRatesParams()
        if isinstance(mode, str):
            if mode not in MODES:
                raise ControlError(f"unknown control mode {mode!r}; valid: {', '.join(MODES)}")
            mode = MODES[mode]()
        self.mode = mode
        if isinstance(solver, str):
            if solver not in SOLVERS:
                raise ControlError(f"unknown solver {solver!r}; valid: {', '.join(SOLVERS)}")
            if solver == "dls":
                solver = SOLVERS[solver](self.params.sigma_damping, self.params.lambda_max)
            else:
                solver = SOLVERS[solver]()
        self.solver = solver

    def __repr__(self) -> str:
        return f"ResolvedRates(mode={self.mode.name!r}, solver={self.solver!r})"

    def __setattr__(self, name: str, value) -> None:
        if name in ("mode", "solver", "params", "backend"):  # the compiled step depends on them
            self.__dict__["_fast_cache"] = None
        object.__setattr__(self, name, value)

    # ---------------------------------------------------------------- safety
    def check_target(self, robot: Robot, X_ref: ArrayLike) -> NDArray[np.float64]:
        """Validate a target pose (4, 4): finite, a rigid transform, not at the RCM point.

        Raises:
            ControlError: NaN/inf, not a rotation, or (for the end-effector modes) a target
                within ``rcm_clearance`` of the RCM point.
        """
        X = np.asarray(X_ref, dtype=float)
        if X.shape != (4, 4):
            raise ControlError(f"target must be a 4x4 pose, got shape {X.shape}")
        if not np.all(np.isfinite(X)):
            raise ControlError("target pose holds NaN or inf")
        R = X[:3, :3]
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
            raise ControlError("target rotation is not a proper rotation matrix")
        arm = robot.arm
        if arm is not None and self.mode.frame(robot) == arm.eef_frame:
            p_rcm = robot.pose(robot.home, arm.rcm_frame)[:3, 3]
            d = float(np.linalg.norm(X[:3, 3] - p_rcm))
            if d < self.params.rcm_clearance:
                raise ControlError(f"target refused: {d * 1e3:.3g} mm from the RCM point (the "
                                   f"clearance is {self.params.rcm_clearance * 1e3:g} mm)")
        return X

    def joint_bounds(self, robot: Robot, q: NDArray[np.float64], X: NDArray[np.float64]
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Effective position bounds (n,) at q (poses X): URDF limits and the minimum
        insertion depth."""
        lower = np.array(robot.lower)
        arm = robot.arm
        if arm is not None and self.params.min_insertion_depth > 0:
            # depth = (p_wrist − p_rcm)·ẑ_ins grows one-for-one with the insertion joint.
            ins_f, wf = _insertion_frames(robot)
            z = X[ins_f, :3, :3] @ robot.tree.axis[ins_f]
            depth = float((X[wf, :3, 3] - X[arm.rcm_frame, :3, 3]) @ z)
            lower[arm.insertion] = max(lower[arm.insertion], float(q[arm.insertion])
                                       + self.params.min_insertion_depth - depth)
        return lower, np.array(robot.upper)

    # ---------------------------------------------------------------- the step
    def step(self, robot: Robot, q: ArrayLike, X_ref: ArrayLike) -> StepResult:
        """One control period: pose error → twist → joint rates → limits → q_des (eq. 23).

        ``q`` (n,) is the current configuration, ``X_ref`` (4, 4) the target pose of the
        mode's frame in the base frame (its rotation and the RCM clearance are not validated
        here: see :meth:`check_target`; a target that is not 4×4 or holds NaN/inf raises
        :class:`ControlError`).
        """
        c = self._fast_cache  # reset when mode, solver, params or backend are assigned
        if c is None or c[0] is not robot or c[1] is not robot._fast:
            c = self._fast_cache = self._build_stepper(robot)
        if c[2] is None:
            return self._step_reference(robot, q, X_ref)
        qn, qd, t, code, pe, oe, smin, lam, scale, blocked = c[2].step(q, X_ref)
        return StepResult(qn, qd, t, STEP_STATUSES[code], pe, oe, smin, lam, scale, blocked)

    def _build_stepper(self, robot: Robot) -> tuple:
        """(robot, robot._fast, the compiled step or None when the numpy step applies)."""
        key = (robot, robot._fast)
        kind = _FAST_MODES.get(type(self.mode))
        if (self.backend != "fast" or kind is None
                or type(self.solver) is not DampedLeastSquares):
            return (*key, None)
        prm, arm = self.params, self.mode._arm(robot)
        ins_f, wf = _insertion_frames(robot)
        ins = arm.insertion if prm.min_insertion_depth > 0 else -1
        stepper = _core.Stepper(
            robot._fast, kind, self.mode.frame(robot),
            np.array(self.mode.joints(robot), dtype=np.int64),
            robot.lower, robot.upper, robot.velocity_limit,
            (prm.dt, prm.v_max, prm.w_max, prm.p_eps, prm.theta_eps, prm.n_t, prm.n_r,
             self.solver.sigma0, self.solver.lambda_max, prm.min_insertion_depth),
            ins, ins_f, wf, arm.rcm_frame, arm.car_frame,
            robot.tree.axis[ins_f], robot.tree.axis[arm.car_frame])
        return (*key, stepper)

    def _step_reference(self, robot: Robot, q: ArrayLike, X_ref: ArrayLike) -> StepResult:
        """:meth:`step` in numpy: any mode and solver; the definition the compiled step is
        tested against."""
        q = robot.check_q(q)
        X_ref = target_array(X_ref)
        prm = self.params
        X = robot.fk(q)
        task = self.mode.task(robot, X, X_ref, prm)
        n = robot.n
        if not np.any(task.t):
            s = self.solver.solve(task.J, task.t)
            return StepResult(q.copy(), np.zeros(n), task.t, "converged", task.position_error,
                              task.orientation_error, s.sigma_min, s.damping)
        joints = np.array(self.mode.joints(robot), dtype=np.intp)
        lower, upper = self.joint_bounds(robot, q, X)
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
        with np.errstate(divide="ignore", invalid="ignore"):
            over = np.where(nxt > hi, (hi - qj) / dq, 1.0)
            under = np.where(nxt < lo, (lo - qj) / dq, 1.0)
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


def target_array(X_ref: ArrayLike) -> NDArray[np.float64]:
    """``X_ref`` as a finite (4, 4) float array, or :class:`ControlError` with the compiled
    steps' messages (``_core``'s read_target). Rotation and clearance: :meth:`check_target`."""
    try:
        X = np.asarray(X_ref, dtype=float)
    except (TypeError, ValueError):
        raise ControlError(f"target must be a 4x4 pose, got {X_ref!r}") from None
    if X.shape != (4, 4):
        raise ControlError(f"target must be a 4x4 pose, got shape {X.shape}")
    if not np.isfinite(X).all():
        raise ControlError("target pose holds NaN or inf")
    return X


def _insertion_frames(robot: Robot) -> tuple[int, int]:
    """Frames of the insertion joint and of the wrist (the first wrist joint, else the end
    effector) between which the insertion depth is measured."""
    arm = robot.arm
    names = robot.coupling.urdf_joint_names
    ins_f = int(robot.tree.moving_frame[names.index(robot.actuated_joint_names[arm.insertion])])
    wf = (int(robot.tree.moving_frame[names.index(robot.actuated_joint_names[arm.wrist[0]])])
          if arm.wrist else arm.eef_frame)
    return ins_f, wf
