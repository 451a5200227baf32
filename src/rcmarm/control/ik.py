"""Inverse kinematics of an RCM arm: a position-level solve with the RCM held (issue #11.4).

:func:`solve_ik` (``Robot.ik`` is a thin facade) finds a configuration q whose driven frame
is at a target pose, within the joint limits and the minimum insertion depth, with the RCM at
the incision point, by iterating the compiled controller cores as a damped Gauss–Newton
method:

- the step is the controller's own (the same tasks, the same limit handling), run with
  ``Δt = 1`` and ``n_t = n_r = 1``: the proportional twist is the whole pose error, so one
  step is one damped least-squares Newton step ``Δq = J⁺_λ e``; ``v_max`` / ``ω_max`` (per
  iteration: :data:`MAX_STEP`) bound how far one iteration moves the frame (a trust
  region), the joint position limits clip it exactly as in control (a blocked joint is
  removed and the step re-solved; the step is scaled so no joint crosses a limit);
- ``spherical`` (and ``full`` on an arm without Cartesian joints): the compiled step of
  :class:`ResolvedRates` over the RCM arm's joints; the Cartesian joints do not move, so the
  RCM point stays exactly where it is at ``q0``;
- ``full``: first the RCM arm alone (as ``spherical``) when the incision is the RCM point at
  q0, then the compiled task-priority stack ``rcm > pose`` (sns, joint limits as hard bounds
  at every level) over the Cartesian and RCM-arm joints; the rcm task, at gain 1 per
  iteration, is a Newton step on the RCM's distance from the incision point;
- ``cartesian6`` / ``cartesian5``: the RCM frame to a pose (the Cartesian set-up), the
  compiled resolved-rates step of those modes;
- an arm or mode the compiled steps do not cover (an endoscope arm's 4-joint spherical mode:
  the tip position and the roll about the scope axis) iterates the numpy step of the same
  controller.

An attempt ends when it converges, when it cannot move, when its error (in units of the
tolerances) has not fallen by 10 % in :data:`PATIENCE` iterations, or after
``max_iterations``. Then the next attempt starts from a seed: the RCM arm's joints (all the
driven joints for an incision away from q0's RCM point; the mode's joints in the Cartesian
modes) uniform within their effective limits, the other joints at q0, from
``numpy.random.default_rng(seed)`` (deterministic: the same call gives the same answer).
Gripper and held joints are never moved. docs/ik.md has the measurements.
"""

from __future__ import annotations

import math
import threading
import warnings
import weakref
from collections.abc import Iterator
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ArmDescriptionError, ConfigurationError, ControlError, TargetRefused
from ..kinematics.fast import compiled_model
from .controller import STEP_STATUSES, SlowPathWarning, joint_bounds, validate_pose
from .params import ResolvedRatesParams
from .priority.sns import SaturationInNullSpace
from .resolved_rates import ResolvedRates
from .tasks import EndEffectorPose, JointLimits, RcmStationary

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["IKResult", "IKErrors", "IK_STATUSES", "IK_MODES", "solve_ik"]

#: ``converged``: within the tolerances (and the RCM within ``rcm_tol`` of the incision);
#: ``joint_limits``: no attempt converged and the best one ended pressed against joint
#: limits (named in ``IKResult.blocked``); ``unreachable``: no attempt converged, the best
#: one stopped at a stationary point of the error with no limit acting (the pose is out of
#: the workspace, or reachable only through a singularity); ``stalled``: the iterations ran
#: out while the best attempt was still making progress (slow convergence: more iterations
#: may solve it).
IK_STATUSES = ("converged", "joint_limits", "unreachable", "stalled")
#: The modes: the frame the target gives and the joints that move, as the controller modes
#: (:data:`rcmarm.control.MODES`), with ``full`` holding the RCM at the incision point.
IK_MODES = ("spherical", "full", "cartesian6", "cartesian5")
#: Largest motion of the driven frame in one iteration: [m], [rad] (the trust region).
MAX_STEP = (0.05, 1.0)
#: The iteration's damped least squares, (σ₀, λ_max): lighter than the controller's (0.02,
#: 0.02), which bounds the joint *rates* near a singularity; a position-level solve has the
#: trust region for that, and heavy damping slows its last iterations to a crawl near one
#: (measured on 1,000 random poses of the Si PSM: 0.6 % unsolved at 0.02, 0.1 % at 0.005,
#: none at 0.002).
DAMPING = (0.002, 0.002)
#: Iterations without a 10 % fall of the error before an attempt is abandoned.
PATIENCE = 5
_STEP_STALLED = STEP_STATUSES.index("stalled")
_DEFAULT_PARAMS = ResolvedRatesParams()


class IKErrors(NamedTuple):
    """The errors of an IK answer: ``position`` [m] and ``orientation`` [rad] of the driven
    frame (the components the mode controls), ``rcm`` [m] the distance of the RCM point from
    the incision point (tip modes; 0 in the Cartesian modes, whose target is the RCM frame)."""

    position: float
    orientation: float
    rcm: float


@dataclass(frozen=True, eq=False)  # holds arrays: compared by identity
class IKResult:
    """The answer of :func:`solve_ik`. Unpacks as ``q, status, errors = robot.ik(X)``.

    Attributes:
        q: the configuration (n,) [rad, m], within the joint limits (the best one found when
            not converged).
        status: one of :data:`IK_STATUSES`.
        errors: :class:`IKErrors` (position [m], orientation [rad], rcm [m]) at ``q``.
        iterations: steps taken over all attempts.
        restarts: attempts after the first (from random seeds).
        blocked: joints at a position limit in the best attempt's last step (names).
        incision_point: (3,) [m] base frame: the incision the RCM was held at (tip modes).
        incision_distance: [m] distance of the instrument line (the instrument-roll axis)
            from the incision point at ``q``: what the tissue sees (equals ``errors.rcm`` on
            a true RCM arm; an arm whose shaft misses a common pivot shows its own error).
        mode: the mode solved.
    """

    q: NDArray[np.float64]
    status: str
    errors: IKErrors
    iterations: int = 0
    restarts: int = 0
    blocked: tuple[str, ...] = ()
    incision_point: NDArray[np.float64] | None = None
    incision_distance: float = 0.0
    mode: str = "spherical"

    def __iter__(self) -> Iterator[Any]:
        return iter((self.q, self.status, self.errors))

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def position_error(self) -> float:
        """[m]"""
        return self.errors.position

    @property
    def orientation_error(self) -> float:
        """[rad]"""
        return self.errors.orientation

    @property
    def rcm_error(self) -> float:
        """[m]"""
        return self.errors.rcm


def _number(name: str, v: object) -> float:
    """A finite float > 0, or ControlError naming the option."""
    try:
        x = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ControlError(f"ik: {name} must be a number, got {v!r}") from None
    if isinstance(v, bool) or not math.isfinite(x) or x <= 0:
        raise ControlError(f"ik: {name} must be a finite number > 0, got {v!r}")
    return x


def _count(name: str, v: object, least: int = 0) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < least:
        raise ControlError(f"ik: {name} must be an int >= {least}, got {v!r}")
    return int(v)


class _Kernel:
    """One iteration of one mode on one robot: the compiled step (the resolved-rates
    step, a one-level ``StackStep`` on its DLS row, or the ``rcm > pose`` stack on sns), or the
    numpy step where none compiles."""

    def __init__(self, robot: Robot, mode: str, prm: ResolvedRatesParams):
        arm = robot.arm
        assert arm is not None
        self.model = compiled_model(robot)
        self.stack = mode == "full" and bool(arm.cartesian)
        prism = np.array([t == "prismatic" for t in robot.joint_types])
        # the joints' trust region: v_max per iteration for a prismatic joint, ω_max for a
        # revolute one (the controller's velocity limits, at Δt = 1)
        caps = np.where(prism, prm.v_max, prm.w_max)
        self.kernel: Any = None
        self.ctrl: ResolvedRates | None = None
        if self.stack:
            from .compiled import compile_stack  # imports task_priority: a late import

            solver = SaturationInNullSpace(sigma0=prm.sigma_damping, lambda_max=prm.lambda_max)
            tasks = (RcmStationary(gain=1.0), EndEffectorPose(), JointLimits())
            self.kernel = compile_stack(robot, tasks, prm, solver, velocity_limit=caps)
        else:
            ctrl = ResolvedRates("spherical" if mode == "full" else mode, prm)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", SlowPathWarning)
                built = ctrl._build_stepper(robot, velocity_limit=caps)
            if built[2] is None:  # no compiled form on this arm: the numpy step
                ctrl.backend = "reference"
                self.ctrl = ctrl
            else:
                self.kernel = built[2]

    def step(self, robot: Robot, q: NDArray[np.float64], X: NDArray[np.float64]
             ) -> tuple[NDArray[np.float64], bool, float, float, tuple[str, ...]]:
        """One iteration at q: (q_next, no motion possible, position error at q, orientation
        error at q, joints blocked at a limit)."""
        if self.ctrl is not None:
            st = self.ctrl._step_reference(robot, q, X)
            return st.q, st.status == "stalled", st.position_error, st.orientation_error, \
                st.blocked
        if self.stack:
            st = self.kernel.step(q, X)
            return st.q, st.status == "stalled", st.position_error, st.orientation_error, \
                st.blocked
        qn, _, _, code, pe, oe, _, _, _, blocked, _ = self.kernel.step(q, X)
        return qn, code == _STEP_STALLED, pe, oe, blocked


#: Built kernels by robot, then (thread, mode, iteration parameters): a kernel holds its
#: scratch and the stack's incision point, so each thread has its own.
_KERNELS: weakref.WeakKeyDictionary[Robot, dict[tuple, _Kernel]] = weakref.WeakKeyDictionary()


def _kernel(robot: Robot, mode: str, prm: ResolvedRatesParams) -> _Kernel:
    per = _KERNELS.get(robot)
    if per is None:
        per = _KERNELS[robot] = {}
    key = (threading.get_ident(), mode, prm)
    k = per.get(key)
    if k is None or k.model is not compiled_model(robot):  # a changed tree: rebuilt
        if len(per) > 64:  # threads come and go: keep the cache small
            per.clear()
        k = per[key] = _Kernel(robot, mode, prm)
    return k


@lru_cache(maxsize=64)
def _iteration_params(prm: ResolvedRatesParams, p_eps: float, theta_eps: float
                      ) -> ResolvedRatesParams:
    """The iteration's parameters: Δt = 1 and the whole error in one step (n_t = n_r = 1), the
    trust region (:data:`MAX_STEP`) as v_max / ω_max, the tolerances as p_eps / θ_eps, the
    damping :data:`DAMPING`, the clearance and insertion depth of ``prm``."""
    return ResolvedRatesParams(
        dt=1.0, v_max=MAX_STEP[0], w_max=MAX_STEP[1], p_eps=p_eps, theta_eps=theta_eps,
        n_t=1.0, n_r=1.0, sigma_damping=DAMPING[0], lambda_max=DAMPING[1],
        sigma_singular=prm.sigma_singular, rcm_clearance=prm.rcm_clearance,
        min_insertion_depth=prm.min_insertion_depth)


class _Attempt(NamedTuple):
    """How one attempt ended: its best point, the joints blocked at its end, and why."""

    score: float
    q: NDArray[np.float64]
    position: float
    orientation: float
    blocked: tuple[str, ...]
    end: str
    converged: bool
    iterations: int


def _attempt(robot: Robot, k: _Kernel, q: NDArray[np.float64], X: NDArray[np.float64],
             tol: tuple[float, float, float], rcm: tuple[int, NDArray[np.float64]] | None,
             max_iterations: int) -> _Attempt:
    """Iterate the kernel from q until converged, stuck, no progress or max_iterations.
    ``rcm`` (the RCM frame, the incision point) when the RCM can move (the stack)."""
    p_tol, theta_tol, rcm_tol = tol
    a_best = math.inf
    point: tuple[float, NDArray[np.float64], float, float] | None = None
    since = 0
    end = "stalled"  # the iterations ran out while the error still fell
    blocked: tuple[str, ...] = ()
    it = 0
    for it in range(1, max_iterations + 1):  # noqa: B007  (the count is returned)
        qn, stuck, pe, oe, blocked = k.step(robot, q, X)
        score = pe / p_tol + oe / theta_tol
        inside = pe < p_tol and oe < theta_tol
        if rcm is not None:
            rc = math.dist(robot.pose(q, rcm[0])[:3, 3], rcm[1])
            inside = inside and rc <= rcm_tol
            score += rc / p_tol  # a position error, as the tip's
        if inside:
            return _Attempt(score, q, pe, oe, (), "converged", True, it)
        if point is None or score < point[0]:
            point = (score, q, pe, oe)
        if score < 0.9 * a_best:
            a_best, since = score, 0
        else:
            since += 1
        if stuck or since >= PATIENCE:  # no motion possible, or no progress
            end = "joint_limits" if blocked else "unreachable"
            break
        q = qn
    assert point is not None
    return _Attempt(*point, tuple(blocked), end, False, it)


def solve_ik(robot: Robot, X: ArrayLike, q0: ArrayLike | None = None, *,
             mode: str = "spherical", incision: ArrayLike | None = None,
             params: ResolvedRatesParams | None = None, p_tol: float | None = None,
             theta_tol: float | None = None, rcm_tol: float = 1e-7,
             max_iterations: int = 50, restarts: int = 20, seed: int = 0) -> IKResult:
    """Inverse kinematics of an RCM arm: q with the mode's frame at ``X``, RCM held.

    Args:
        robot: a robot with an arm description.
        X: target pose (4, 4), base frame: of the end effector (``spherical``, ``full``) or of
            the RCM frame (``cartesian6``, ``cartesian5``).
        q0: start configuration (n,) within the joint limits (default: home). The joints the
            mode does not move, and the gripper and held joints, keep their q0 values.
        mode: ``spherical`` (the RCM arm's joints; the Cartesian joints fixed, so the RCM
            stays at its q0 point), ``full`` (the Cartesian and RCM-arm joints, the RCM held
            at the incision point by the task-priority stack ``rcm > pose``; it first tries
            the RCM arm alone when the incision is the RCM point at q0; on an arm without
            Cartesian joints it is the spherical mode), ``cartesian6`` / ``cartesian5`` (the
            RCM frame to ``X``: the set-up). An endoscope arm's 4 joints solve the tip
            position and the roll about the scope axis (:meth:`Controller.controls`).
        incision: the incision point (3,) [m], base frame (``full``); default the RCM point
            at q0. The spherical mode cannot move the RCM: an incision elsewhere is an error.
        params: :class:`ResolvedRatesParams`: the tolerances' defaults (p_eps, θ_eps), the
            minimum insertion depth, the RCM clearance (the iteration's damping is
            :data:`DAMPING`).
        p_tol, theta_tol: tolerances [m], [rad] (default ``params.p_eps``, ``params.theta_eps``:
            0.1 mm and 1 mrad).
        rcm_tol: largest distance [m] of the RCM point from the incision (``full``).
        max_iterations: iterations per attempt.
        restarts: attempts from random seeds after the first (from q0).
        seed: the seeds' random generator (``numpy.random.default_rng(seed)``).

    Returns:
        :class:`IKResult` (unpacks as ``q, status, errors``).

    Raises:
        ControlError: a malformed target (shape, NaN, not a rigid transform), an unknown
            mode, bad options; :class:`TargetRefused`: a tip target within ``rcm_clearance``
            of the incision point. ConfigurationError: a bad q0 or one outside the limits.
        ArmDescriptionError: the robot has no arm description.
    """
    arm = robot.arm
    if arm is None:
        raise ArmDescriptionError("ik needs an arm description (load the arm from its TOML)")
    if mode not in IK_MODES:
        raise ControlError(f"ik: unknown mode {mode!r}; valid: {', '.join(IK_MODES)}")
    tip = mode in ("spherical", "full")
    if not tip and not arm.cartesian:
        raise ControlError(f"ik: mode {mode!r} drives the Cartesian arm, and this arm has no "
                           "Cartesian joints (use spherical or full)")
    Xt = validate_pose(X)
    prm = _DEFAULT_PARAMS if params is None else params
    if not isinstance(prm, ResolvedRatesParams):
        raise ControlError(f"ik: params must be ResolvedRatesParams, got {prm!r}")
    tol = (prm.p_eps if p_tol is None else _number("p_tol", p_tol),
           prm.theta_eps if theta_tol is None else _number("theta_tol", theta_tol),
           _number("rcm_tol", rcm_tol))
    max_iterations = _count("max_iterations", max_iterations, 1)
    restarts = _count("restarts", restarts)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ControlError(f"ik: seed must be an int, got {seed!r}")
    q_start = robot.home.copy() if q0 is None else robot.check_q(q0).copy()
    bad = [nm for nm, v, lo, hi in zip(robot.actuated_joint_names, q_start.tolist(),
                                       robot.lower.tolist(), robot.upper.tolist(), strict=True)
           if not lo - 1e-9 <= v <= hi + 1e-9]  # (on floats: cheaper than the arrays)
    if bad:
        raise ConfigurationError(f"ik: q0 is outside the joint limits ({', '.join(bad)})")

    p_rcm0 = robot.pose(q_start, arm.rcm_frame)[:3, 3]
    inc = None
    if incision is not None:
        if not tip:
            raise ControlError(f"ik: mode {mode!r} moves the RCM frame itself; an incision "
                               "applies to the tip modes (spherical, full)")
        try:
            inc = np.array(incision, dtype=float).reshape(3)
        except (TypeError, ValueError):
            raise ControlError(f"ik: incision must be a point of 3 numbers, got {incision!r}"
                               ) from None
        if not np.isfinite(inc).all():
            raise ControlError("ik: the incision point holds NaN or inf")
    stack = mode == "full" and bool(arm.cartesian)
    at_q0 = inc is None or math.dist(inc, p_rcm0) <= tol[2]
    if tip and not stack and not at_q0:
        assert inc is not None
        raise ControlError(
            f"ik: mode {mode!r} holds the Cartesian joints"
            f"{'' if arm.cartesian else ' (this arm has none)'}, so the RCM stays at the RCM "
            f"point at q0, {np.round(p_rcm0, 6).tolist()}; an incision "
            f"{math.dist(inc, p_rcm0) * 1e3:.3g} mm away needs "
            f"{'mode=full' if arm.cartesian else 'a q0 with the RCM there'}")
    incision_point = (p_rcm0.copy() if inc is None else inc) if tip else None
    if incision_point is not None:
        d = math.dist(Xt[:3, 3], incision_point)
        if d < prm.rcm_clearance:
            raise TargetRefused(
                f"ik: target refused: {d * 1e3:.3g} mm from the incision point (the clearance "
                f"is {prm.rcm_clearance * 1e3:g} mm)", reason="rcm_clearance", distance=d)

    # The kernels: the stack's p_eps/θ_eps are tighter than the tolerances, so it keeps moving
    # until the RCM too is within rcm_tol (this loop decides convergence).
    kernels: list[tuple[_Kernel, tuple[int, NDArray[np.float64]] | None]] = []
    if stack:
        assert incision_point is not None
        if at_q0:  # the RCM arm alone first: the RCM exactly where it is
            kernels.append((_kernel(robot, "spherical",
                                    _iteration_params(prm, tol[0], tol[1])), None))
        ks = _kernel(robot, "full", _iteration_params(prm, tol[0] * 1e-3, tol[1] * 1e-3))
        ks.kernel.set_state(0, incision_point)
        kernels.append((ks, (arm.rcm_frame, incision_point)))
    else:
        kernels.append((_kernel(robot, mode, _iteration_params(prm, tol[0], tol[1])), None))

    # The joints a restart seeds: the RCM arm's in the tip modes (the Cartesian joints stay at
    # q0, so a seed starts with the RCM where q0 has it); for an incision elsewhere every other
    # restart seeds all the driven joints (the Cartesian arm must carry the RCM there: seeds
    # over its range too); the mode's joints in the Cartesian modes.
    narrow = list(arm.spherical if tip else ResolvedRates(mode).mode.joints(robot))
    wide = list(arm.driven) if tip and not at_q0 else narrow
    seeder = None
    lo_s = hi_s = np.zeros(0)
    best: _Attempt | None = None
    total = 0
    attempt = 0
    for attempt in range(restarts + 1):
        q = q_start.copy()
        if attempt:
            if seeder is None:  # only a solve that restarts pays for the generator
                seeder = np.random.default_rng(seed)
                lo, hi = joint_bounds(robot, q_start, robot.fk(q_start), prm)
                lo_s = np.where(np.isfinite(lo), lo, -math.pi)
                hi_s = np.where(np.isfinite(hi), hi, math.pi)
            idx = wide if attempt % 2 == 0 else narrow
            q[idx] = seeder.uniform(lo_s[idx], hi_s[idx])
        for k, rcm in (kernels if attempt == 0 else kernels[-1:]):
            a = _attempt(robot, k, q, Xt, tol, rcm, max_iterations)
            total += a.iterations
            if a.converged:
                return _result(robot, a.q, "converged", a, total, attempt, incision_point,
                               mode)
            if best is None or a.score < best.score:
                best = a
    assert best is not None
    return _result(robot, best.q, best.end, best, total, attempt, incision_point, mode)


def _result(robot: Robot, q: NDArray[np.float64], status: str, a: _Attempt, iterations: int,
            restarts: int, incision: NDArray[np.float64] | None, mode: str) -> IKResult:
    arm = robot.arm
    assert arm is not None
    q = np.array(q, dtype=float)
    rc = dist = 0.0
    if incision is not None:  # (on floats: a few 3-vectors cost more as arrays)
        p = incision.tolist()
        rc = math.dist(robot.pose(q, arm.rcm_frame)[:3, 3].tolist(), p)
        T = robot.pose(q, arm.instrument_frame).tolist()
        ax = arm.instrument_axis.tolist()
        ux, uy, uz = (r[0] * ax[0] + r[1] * ax[1] + r[2] * ax[2] for r in T[:3])  # unit
        dx, dy, dz = (p[i] - T[i][3] for i in range(3))
        dist = math.hypot(dy * uz - dz * uy, dz * ux - dx * uz, dx * uy - dy * ux)  # |d × u|
    return IKResult(q, status, IKErrors(float(a.position), float(a.orientation), rc),
                    iterations, restarts, a.blocked,
                    None if incision is None else incision.copy(), dist, mode)
