"""The simulation of an RCM arm reaching a target under resolved-rates control."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..control.factory import make_controller
from ..control.resolved_rates import ResolvedRates
from ..exceptions import ControlError, RcmarmError
from ..kinematics.se3 import pose_error
from ..robot import Robot
from .targets import Target, as_target

__all__ = ["simulate", "SimResult", "SIM_STATUSES"]

#: ``converged`` (every target reached within p_eps/θ_eps), ``completed`` (a trajectory was
#: tracked for the whole time), ``stalled`` (joints at their limits block the way),
#: ``singular`` (no progress near a singularity), ``no_progress``, ``max_time``, ``refused``
#: (the target is unsafe, e.g. at the RCM point; nothing moved).
SIM_STATUSES = ("converged", "completed", "stalled", "singular", "no_progress", "max_time",
                "refused")


@dataclass
class SimResult:
    """Time series of a simulation (N samples: the initial state and one per step).

    Arrays: ``t`` (N,) [s]; ``q``, ``qd`` (N, n); ``eef`` (N, 4, 4) end-effector poses and
    ``frame_pose`` (N, 4, 4) poses of the driven frame (the RCM frame in the Cartesian
    modes); ``target`` (N, 4, 4) the target in force; ``position_error`` [m] and
    ``orientation_error`` [rad] (N,) of the driven frame; ``twist`` (N, m) commanded;
    ``sigma_min`` (N,); ``rcm`` (N, 3) RCM point [m]; ``waypoint`` (N,) index of the target;
    ``task_errors`` per task of a task-priority controller, its residual ``|J_k q̇ − t_k|``
    (N,) (empty for resolved rates).
    Row k > 0 holds the state after step k; the commanded values of step k sit in row k − 1
    (the last row repeats them).
    """

    robot_name: str
    mode: str
    joint_names: tuple[str, ...]
    params: dict[str, float]
    status: str
    reason: str
    t: NDArray[np.float64]
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    eef: NDArray[np.float64]
    frame_pose: NDArray[np.float64]
    target: NDArray[np.float64]
    position_error: NDArray[np.float64]
    orientation_error: NDArray[np.float64]
    twist: NDArray[np.float64]
    sigma_min: NDArray[np.float64]
    rcm: NDArray[np.float64]
    waypoint: NDArray[np.intp]
    step_status: tuple[str, ...] = field(default=())
    target_kind: str = "pose"
    task_errors: dict[str, NDArray[np.float64]] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return len(self.t) - 1

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def final_position_error(self) -> float:
        return float(self.position_error[-1])

    @property
    def final_orientation_error(self) -> float:
        return float(self.orientation_error[-1])

    @property
    def rcm_drift(self) -> float:
        """Largest distance [m] of the RCM point from its start."""
        return float(np.linalg.norm(self.rcm - self.rcm[0], axis=1).max())

    def summary(self) -> dict:
        """JSON-ready summary (the CLI's ``--json`` object, without the log path)."""
        out = {
            "status": self.status,
            "reason": self.reason,
            "converged": self.converged,
            "mode": self.mode,
            "robot": self.robot_name,
            "target_kind": self.target_kind,
            "steps": self.steps,
            "time": float(self.t[-1]),
            "final_position_error": self.final_position_error,
            "final_orientation_error": self.final_orientation_error,
            "max_rcm_drift": self.rcm_drift,
            "min_sigma": float(np.min(self.sigma_min)),
            "q_final": [float(v) for v in self.q[-1]],
            "joint_names": list(self.joint_names),
            "params": {k: self.params[k] for k in ("dt", "v_max", "w_max", "p_eps",
                                                   "theta_eps", "n_t", "n_r")},
        }
        if self.task_errors:
            out["max_task_residual"] = {k: float(np.max(v)) for k, v in
                                        self.task_errors.items()}
        if self.target_kind == "trajectory":
            out["max_tracking_position_error"] = float(np.max(self.position_error))
            out["rms_tracking_position_error"] = float(np.sqrt(np.mean(
                self.position_error ** 2)))
            out["max_tracking_orientation_error"] = float(np.max(self.orientation_error))
        return out


def simulate(robot: Robot, q0: ArrayLike | None, target, mode: str = "spherical",
             controller: ResolvedRates | None = None, max_time: float = 10.0,
             servo_tau: float | None = None, stall_window: float = 0.5,
             progress: Callable[[float], None] | None = None) -> SimResult:
    """Simulate the arm driven by resolved rates until it reaches the target.

    Args:
        robot: a robot with an arm description.
        q0: start configuration (n,); None for ``robot.home``.
        target: a 4×4 pose of the mode's frame (base frame), a sequence of poses (waypoints,
            reached in turn) or a function ``t -> 4×4`` (a trajectory, tracked for
            ``max_time``).
        mode: control mode when ``controller`` is None (see
            :func:`rcmarm.control.make_controller`: ``full`` holds the RCM by task priority).
        controller: a :class:`ResolvedRates` or a
            :class:`~rcmarm.control.TaskPriority` (its mode wins over ``mode``); a
            controller with a ``reset(robot, q0)`` method has it called before the run.
        max_time: simulated time limit [s].
        servo_tau: None for a kinematic simulation (q follows q_des); else the time constant
            [s] of a first-order joint servo, ``q̇ = (q_des − q)/τ``.
        stall_window: a run with no error reduction over this time [s] stops (stalled,
            singular or no_progress).
        progress: called with the fraction done (0..1) about every 1 % of ``max_time``.

    Raises:
        ControlError: bad target (NaN, not a pose), bad times.
        ConfigurationError: bad q0.
    """
    ctrl = controller or make_controller(mode)
    prm = ctrl.params
    if robot.arm is None:
        raise RcmarmError("simulate needs an arm description (load the arm from its TOML)")
    if not (math.isfinite(max_time) and max_time > 0):
        raise ControlError(f"max_time must be a positive number of seconds, got {max_time}")
    if servo_tau is not None and not (math.isfinite(servo_tau) and servo_tau > 0):
        raise ControlError(f"servo_tau must be > 0 [s], got {servo_tau}")
    tgt: Target = as_target(target)
    q = robot.home if q0 is None else robot.check_q(q0).copy()
    reset = getattr(ctrl, "reset", None)
    if callable(reset):  # e.g. the RCM task takes its incision point at the start
        reset(robot, q)
    arm = robot.arm
    frame = ctrl.mode.frame(robot)
    n_steps = int(math.ceil(max_time / prm.dt - 1e-9))
    window = max(1, int(round(stall_window / prm.dt)))

    # Validate every pose target up front: a refused target moves nothing.
    refused = ""
    for X in tgt.poses:
        try:
            ctrl.check_target(robot, X)
        except ControlError as e:
            if "refused" not in str(e):
                raise
            refused = str(e)
    if tgt.kind == "trajectory":
        ctrl.check_target(robot, tgt.at(0.0, 0))

    rows: list[tuple] = []
    wp = 0
    status, reason = "max_time", f"time limit {max_time:g} s reached"
    best = math.inf
    best_step = 0
    window_limited = 0
    X_ref = tgt.at(0.0, 0)
    q_des = q.copy()
    last_pct = -1
    # The logged poses (end effector, driven frame, RCM) come from one call of the compiled model
    # per step (its bound method: no Python layer in the loop); rows keep views of that array.
    poses, logged = robot._fast.poses, (arm.eef_frame, frame, arm.rcm_frame)
    for k in range(n_steps + 1):
        t = k * prm.dt
        if tgt.kind == "trajectory":
            X_ref = tgt.at(t, 0)
        X_log = poses(q, logged)  # (3, 4, 4)
        if refused:
            st = None
        else:
            st = ctrl.step(robot, q, X_ref)
        rows.append((t, q.copy(), X_log[0], X_log[1], X_ref, X_log[2, :3, 3], wp, st))
        if refused:
            status, reason = "refused", refused
            break
        if k == n_steps:
            break
        if st.status == "converged" and tgt.kind != "trajectory":
            if wp + 1 < len(tgt.poses):
                wp += 1
                X_ref = tgt.poses[wp]
                best, best_step = math.inf, k
                continue
            status, reason = "converged", "target reached within p_eps and theta_eps"
            break
        # Progress: the error (in units of the tolerances) must fall over each window.
        err = st.position_error / prm.p_eps + st.orientation_error / prm.theta_eps
        if err < 0.999 * best:
            best, best_step = err, k
        window_limited += st.status in ("limited", "stalled")
        if tgt.kind != "trajectory" and k - best_step >= window:
            if st.status == "stalled" or window_limited > 0:
                status = "stalled"
                names = ", ".join(st.blocked) or "joints at their limits"
                reason = f"no progress for {stall_window:g} s: blocked by {names}"
            elif st.sigma_min < max(prm.sigma_singular, prm.sigma_damping):
                status, reason = "singular", (f"no progress for {stall_window:g} s near a "
                                              f"singularity (sigma_min {st.sigma_min:.3g})")
            else:
                status, reason = "no_progress", f"no progress for {stall_window:g} s"
            break
        if k - best_step == 0:
            window_limited = 0
        if servo_tau is None:
            q = st.q
        else:
            # A position-controlled drive: the controller integrates its command stream
            # q_des (eq. 23) from rates computed at the measured q; the servo follows q_des.
            q_des = np.clip(q_des + (st.q - q), robot.lower, robot.upper)
            q = q + (q_des - q) * (1.0 - math.exp(-prm.dt / servo_tau))
        if progress is not None:
            pct = int(100 * k / n_steps)
            if pct != last_pct:
                last_pct = pct
                progress(k / n_steps)
    if tgt.kind == "trajectory" and status == "max_time":
        status, reason = "completed", f"trajectory tracked for {max_time:g} s"
    if progress is not None:
        progress(1.0)
    return _collect(robot, ctrl, rows, status, reason, tgt.kind)


def _collect(robot: Robot, ctrl: ResolvedRates, rows, status: str, reason: str, kind: str
             ) -> SimResult:
    N = len(rows)
    n = robot.n
    m = next((len(r[7].twist) for r in rows if r[7] is not None), 6)
    qd = np.zeros((N, n))
    twist = np.zeros((N, m))
    perr, oerr, smin = np.zeros(N), np.zeros(N), np.zeros(N)
    step_status = []
    task_errors: dict[str, NDArray[np.float64]] = {}
    sts = [r[7] for r in rows]
    if all(st is not None and not st.tasks for st in sts):
        # The common case (every row commanded, no per-task reports): whole arrays at once.
        qd, twist = np.array([st.qd for st in sts]), np.array([st.twist for st in sts])
        perr = np.array([st.position_error for st in sts])
        oerr = np.array([st.orientation_error for st in sts])
        smin = np.array([st.sigma_min for st in sts])
        step_status = [st.status for st in sts]
        rows_to_scan: list[tuple] = []
    else:
        rows_to_scan = rows
    for i, r in enumerate(rows_to_scan):
        st = r[7]
        if st is None:  # refused: report the error to the target, nothing was commanded
            e = pose_error(r[4], r[3])
            perr[i], oerr[i] = np.linalg.norm(e[:3]), np.linalg.norm(e[3:])
            step_status.append("refused")
            continue
        qd[i], twist[i] = st.qd, st.twist
        perr[i], oerr[i], smin[i] = st.position_error, st.orientation_error, st.sigma_min
        step_status.append(st.status)
        for rep in st.tasks:  # per-task residuals of a task-priority controller
            task_errors.setdefault(rep.name, np.zeros(N))[i] = rep.residual
    if N > 1:  # the last row's command did not run: show the state, zero rates
        qd[-1] = 0.0
    return SimResult(
        robot_name=robot.name, mode=ctrl.mode.name, joint_names=robot.actuated_joint_names,
        params=ctrl.params.as_dict(), status=status, reason=reason,
        t=np.array([r[0] for r in rows]), q=np.array([r[1] for r in rows]), qd=qd,
        eef=np.array([r[2] for r in rows]), frame_pose=np.array([r[3] for r in rows]),
        target=np.array([r[4] for r in rows]), position_error=perr, orientation_error=oerr,
        twist=twist, sigma_min=smin, rcm=np.array([r[5] for r in rows]),
        waypoint=np.array([r[6] for r in rows], dtype=np.intp), step_status=tuple(step_status),
        target_kind=kind, task_errors=task_errors)
