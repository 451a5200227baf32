"""The one controller contract, and the safety functions every controller shares.

A :class:`Controller` turns the current configuration ``q`` and a target pose into the next
joint set-point. :class:`~rcmarm.control.ResolvedRates` (the document's modes, eqs. 15–23) and
:class:`~rcmarm.control.TaskPriority` (a stack of tasks with strict priorities) implement it;
:func:`rcmarm.sim.simulate`, the CLI and the viewer take any ``Controller``::

    ctrl.reset(robot, q)                       # start of a run (stateful tasks capture q)
    X_ref = ctrl.check_target(robot, q, X_ref) # TargetRefused / ControlError, or the pose
    step = ctrl.step(robot, q, X_ref)          # StepResult: q_des, rates, status, reports
    step = ctrl.step(robot, q, X_ref, feedforward=twist)  # a moving reference: its velocity

The safety rules are written once, here: the target's form (:func:`validate_pose`), the
clearance of a tip target from the RCM point *at the current q* (:func:`check_clearance`), the
minimum insertion depth as a lower joint bound (:func:`joint_bounds`).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _core
from ..exceptions import ArmDescriptionError, ControlError, TargetRefused
from ..exceptions import SlowPathWarning as SlowPathWarning
from ..kinematics.so3 import is_rotation
from .params import ResolvedRatesParams

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["Controller", "Controls", "StepResult", "STEP_STATUSES", "BACKENDS",
           "SlowPathWarning",
           "validate_pose",
           "target_array", "feedforward_array", "check_clearance", "joint_bounds", "rcm_point"]

#: Per-step statuses: ``converged`` (inside p_eps and θ_eps: no motion), ``moving``,
#: ``limited`` (the step was scaled down by a joint velocity or position limit),
#: ``stalled`` (no motion possible: joints at their position limits block the commanded
#: direction).
STEP_STATUSES: tuple[str, ...] = _core.STEP_STATUSES  # the compiled steps' status codes

#: ``fast``: the compiled core, or an error naming what cannot be compiled; ``auto``: the
#: compiled core where possible, else numpy with a warning; ``reference``: always numpy.
BACKENDS = ("fast", "auto", "reference")


#: A target's rotation may differ from a rotation matrix by this much (|RᵀR − I|, det).
_ROT_TOL = 1e-6


class PlainReports(tuple):
    """Task reports as the compiled step returns them: one plain tuple per task, a
    :class:`~rcmarm.control.task_priority.TaskReport`'s fields in order. Given as a
    :class:`StepResult`'s ``tasks``, they become TaskReports when ``tasks`` is first read (a
    control loop that never reads them never pays for the objects)."""

    __slots__ = ()


class _Tasks:
    """The descriptor of :attr:`StepResult.tasks` (a dataclass field with a descriptor
    default): stores the value, makes :class:`PlainReports` TaskReports on first read."""

    def __get__(self, obj: StepResult | None, objtype: type | None = None) -> tuple:
        if obj is None:
            return ()  # the field's default
        v = obj.__dict__.get("_tasks", ())
        if type(v) is PlainReports:
            from .task_report import TaskReport  # imports the tasks: a late import

            v = obj.__dict__["_tasks"] = tuple([TaskReport(*x) for x in v])
        return v

    def __set__(self, obj: StepResult, value: tuple) -> None:
        obj.__dict__["_tasks"] = value


@dataclass(init=False)
class StepResult:
    """One control step.

    Attributes:
        q: next joint configuration q_des (n,) (eq. 23).
        qd: joint rates (n,) [rad/s, m/s], zero for held joints (eq. 22).
        twist: commanded velocity of the driven frame (m,) (eq. 20; 6 rows, 5 in
            ``cartesian5``).
        status: one of ``STEP_STATUSES``.
        position_error: [m] before the step.
        orientation_error: [rad] before the step.
        sigma_min: smallest singular value of the task Jacobian (for a task-priority
            controller: of the end-effector Jacobian in the null space of the RCM task).
        damping: λ used by the solver.
        scale: factor (0..1] applied to the step by the limits.
        blocked: names of joints at a position limit that the step pushes against (they are
            held there); empty when no position limit acts.
        tasks: per-task reports of a task-priority controller (empty for resolved rates):
            one :class:`~rcmarm.control.task_priority.TaskReport` per task (given as
            :class:`PlainReports`, they are made TaskReports when first read).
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
    tasks: tuple = _Tasks()  # type: ignore[assignment]  # a descriptor-typed field

    def __init__(self, q: NDArray[np.float64], qd: NDArray[np.float64],
                 twist: NDArray[np.float64], status: str, position_error: float,
                 orientation_error: float, sigma_min: float, damping: float = 0.0,
                 scale: float = 1.0, blocked: tuple[str, ...] = (), tasks: tuple = ()):
        # the dataclass's own __init__, but tasks stored past its descriptor (_Tasks): a
        # Python __set__ per step would cost a control loop ~0.1-0.3 µs
        self.q = q
        self.qd = qd
        self.twist = twist
        self.status = status
        self.position_error = position_error
        self.orientation_error = orientation_error
        self.sigma_min = sigma_min
        self.damping = damping
        self.scale = scale
        self.blocked = blocked
        self._tasks = tasks

    def __repr__(self) -> str:  # compact: one line, the arrays summarised
        extra = f", blocked={list(self.blocked)}" if self.blocked else ""
        if self.tasks:
            extra += f", tasks=[{', '.join(getattr(t, 'name', '?') for t in self.tasks)}]"
        return (f"StepResult(status={self.status!r}, n={len(self.q)}, "
                f"|qd|={float(np.linalg.norm(self.qd)):.3g}, "
                f"position_error={self.position_error:.3g} m, "
                f"orientation_error={self.orientation_error:.3g} rad, "
                f"sigma_min={self.sigma_min:.3g}, scale={self.scale:.3g}{extra})")

    def _repr_html_(self) -> str:
        return _html_table("StepResult", [
            ("status", self.status), ("|q̇|", f"{float(np.linalg.norm(self.qd)):.4g}"),
            ("position error", f"{self.position_error:.4g} m"),
            ("orientation error", f"{self.orientation_error:.4g} rad"),
            ("σ_min", f"{self.sigma_min:.4g}"), ("damping", f"{self.damping:.4g}"),
            ("scale", f"{self.scale:.4g}"), ("blocked", ", ".join(self.blocked) or "-"),
            ("tasks", ", ".join(getattr(t, "name", "?") for t in self.tasks) or "-")])


def _html_table(caption: str, rows: list[tuple[str, object]]) -> str:
    """A small HTML table for notebooks (``_repr_html_``), every cell escaped."""
    import html

    body = "".join(f"<tr><th style='text-align:left'>{html.escape(str(k))}</th>"
                   f"<td style='text-align:left'>{html.escape(str(v))}</td></tr>"
                   for k, v in rows)
    return f"<table><caption>{html.escape(caption)}</caption>{body}</table>"


class Controls(NamedTuple):
    """What a controller drives its target to (:meth:`Controller.controls`): whether the
    position and the orientation errors it reports are controlled (a run converges when those
    are within p_eps / θ_eps), and a sentence saying so for messages."""

    position: bool = True
    orientation: bool = True
    text: str = "the position and orientation of the driven frame"


class Controller(ABC):
    """The contract of every rcmarm controller.

    Attributes:
        params: :class:`ResolvedRatesParams` (Δt, speeds, tolerances, safety distances).
        name: a short label (the control mode: ``spherical``, ``cartesian5``, ``cartesian6``,
            ``full``), written into run logs.
    """

    name: ClassVar[str] = ""
    params: ResolvedRatesParams

    @abstractmethod
    def frame(self, robot: Robot) -> int:
        """Index of the frame whose target pose :meth:`step` takes (the driven frame)."""

    def controls(self, robot: Robot) -> Controls:
        """What this controller drives to the target on ``robot`` (default: the driven
        frame's position and orientation)."""
        return Controls()

    def reset(self, robot: Robot, q: ArrayLike | None = None) -> None:  # noqa: B027
        """Start a run at ``q`` (n,) (default: home). Stateless controllers do nothing."""

    def check_target(self, robot: Robot, q: ArrayLike, X_ref: ArrayLike
                     ) -> NDArray[np.float64]:
        """Validate a target pose (4, 4) of the driven frame for a run at ``q``.

        Returns the pose as a float array. Raises :class:`ControlError` for a malformed pose
        (shape, NaN/inf, bottom row, not a rotation) and :class:`TargetRefused` for an unsafe
        one (a tip target within ``rcm_clearance`` of the RCM point at q).
        """
        X = validate_pose(X_ref)
        if robot.arm is not None and self.frame(robot) == robot.arm.eef_frame:
            check_clearance(robot, robot.check_q(q), X, self.params)
        return X

    @abstractmethod
    def step(self, robot: Robot, q: ArrayLike, X_ref: ArrayLike, *,
             feedforward: ArrayLike | None = None) -> StepResult:
        """One control period from ``q`` (n,) toward ``X_ref`` (4, 4), base frame.

        ``feedforward``: the reference's velocity, a twist (6,) ``[v; ω]`` [m/s, rad/s] of the
        driven frame in the base frame (``v`` the velocity of the reference frame's origin),
        or None. It is added to the proportional term of every part that follows the target
        (``t = feedforward + sat(error)``), then the sum is saturated at v_max / ω_max along
        its direction and the usual joint limits apply; a step with a nonzero feedforward is
        never ``converged`` (the reference moves). Malformed: :class:`ControlError`.
        """


# ---------------------------------------------------------------- shared safety functions
def target_array(X_ref: ArrayLike) -> NDArray[np.float64]:
    """``X_ref`` as a finite (4, 4) float array, or :class:`ControlError` (the compiled
    steps' read_target checks the same). The full check is :func:`validate_pose`."""
    try:
        X = np.asarray(X_ref, dtype=float)
    except (TypeError, ValueError):
        raise ControlError(f"target must be a 4x4 pose, got {X_ref!r}") from None
    if X.shape != (4, 4):
        raise ControlError(f"target must be a 4x4 pose, got shape {X.shape}")
    if not np.isfinite(X).all():
        raise ControlError("target pose holds NaN or inf")
    return X


def feedforward_array(ff: ArrayLike | None) -> NDArray[np.float64] | None:
    """A feedforward twist as a finite (6,) float array, None for None; else
    :class:`ControlError` (the compiled steps' read_feedforward checks the same)."""
    if ff is None:
        return None
    try:
        a = np.asarray(ff, dtype=float)
    except (TypeError, ValueError):
        raise ControlError(f"feedforward must be a twist of 6 numbers [v; w], got {ff!r}"
                           ) from None
    if a.shape != (6,):
        raise ControlError(f"feedforward must be a twist of 6 numbers [v; w], got shape "
                           f"{a.shape}")
    if not np.isfinite(a).all():
        raise ControlError("feedforward twist holds NaN or inf")
    return a


def validate_pose(X_ref: ArrayLike) -> NDArray[np.float64]:
    """A rigid transform (4, 4): finite, bottom row ``[0 0 0 1]``, a proper rotation; else
    :class:`ControlError` saying which."""
    X = target_array(X_ref)
    if X[3].tolist() != [0.0, 0.0, 0.0, 1.0]:  # exactly (X is finite: target_array)
        raise ControlError(f"target pose: the bottom row must be [0 0 0 1], got {X[3].tolist()}")
    if not is_rotation(X[:3, :3], _ROT_TOL):
        raise ControlError("target rotation is not a proper rotation matrix")
    return X


def rcm_point(robot: Robot, q: NDArray[np.float64]) -> NDArray[np.float64]:
    """The RCM point (3,) [m] in the base frame at ``q``."""
    if robot.arm is None:
        raise ArmDescriptionError("the RCM point needs an arm description (load the arm from "
                                  "its TOML)")
    return robot.pose(q, robot.arm.rcm_frame)[:3, 3]


def check_clearance(robot: Robot, q: NDArray[np.float64], X_ref: NDArray[np.float64],
                    params: ResolvedRatesParams) -> None:
    """Refuse a tip target within ``params.rcm_clearance`` of the RCM point at ``q``
    (:class:`TargetRefused` with the distance)."""
    d = math.hypot(*(X_ref[:3, 3] - rcm_point(robot, q)))  # no overflow far away
    if d < params.rcm_clearance:
        raise TargetRefused(
            f"target refused: {d * 1e3:.3g} mm from the RCM point (the clearance is "
            f"{params.rcm_clearance * 1e3:g} mm)", reason="rcm_clearance", distance=d)


def joint_bounds(robot: Robot, q: NDArray[np.float64], X: NDArray[np.float64],
                 params: ResolvedRatesParams
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Effective position bounds (n,), (n,) at ``q`` (poses ``X`` (n_frames, 4, 4)): the URDF
    limits, and the minimum insertion depth as a lower bound of the insertion joint.

    The depth ``(p_wrist − p_rcm)·ẑ_ins`` is measured from the RCM point at this q; it grows
    one-for-one with the insertion joint.
    """
    lower = np.array(robot.lower)
    arm = robot.arm
    if arm is not None and params.min_insertion_depth > 0:
        z = X[arm.insertion_frame, :3, :3] @ arm.insertion_axis
        depth = float((X[arm.depth_frame, :3, 3] - X[arm.rcm_frame, :3, 3]) @ z)
        lower[arm.insertion] = max(lower[arm.insertion], float(q[arm.insertion])
                                   + params.min_insertion_depth - depth)
    return lower, np.array(robot.upper)


def _check_backend(backend: str) -> str:
    if backend not in BACKENDS:
        raise ControlError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")
    return backend
