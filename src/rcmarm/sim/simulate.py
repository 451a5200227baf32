"""The simulation of an RCM arm reaching a target under a :class:`~rcmarm.control.Controller`."""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..control.controller import Controller
from ..control.factory import make_controller
from ..control.gripper import gripper_step
from ..control.params import _show
from ..exceptions import ConfigurationError, ControlError, RcmarmError, TargetRefused
from ..kinematics.fast import model_hash
from ..robot import Robot
from .log import MAX_STEPS as MAX_STEPS
from .loop import ArmLoop, ReachRule
from .plant import KinematicPlant, Plant, make_plant
from .result import RunRecorder
from .result import SimResult as SimResult
from .result import plant_summary as plant_summary
from .sensing import Sensed
from .spec import RECIPE_VERSION, _jsonable, controller_spec, kernel_info, versions
from .targets import Target, as_target

__all__ = ["simulate", "SimResult", "SIM_STATUSES", "MAX_STEPS", "MAX_LOG_ROWS", "Q_LIMIT_TOL",
           "limit_violations", "check_within_limits"]

#: ``converged`` (every target reached within p_eps/θ_eps), ``completed`` (a trajectory was
#: tracked for the whole time), ``stalled`` (joints at their position limits block the way),
#: ``singular`` (no progress near a singularity), ``no_progress``, ``max_time``, ``refused``
#: (the target is unsafe, e.g. at the RCM point; nothing moved), ``plant_error`` (the plant
#: failed: a physics simulation diverged; the reason says why), ``blocked_by_region`` (no
#: progress while a forbidden region, guidance or workspace set held the body back; the
#: reason names it). The done rule's are :data:`rcmarm.sim.loop.REACH_STATUSES`.
SIM_STATUSES = ("converged", "completed", "stalled", "singular", "no_progress", "max_time",
                "refused", "plant_error", "blocked_by_region")

#: The most rows one run may log (``max_time / dt / log_every``): 4e6 rows (1 h 7 min at 1 kHz,
#: every step logged) are at most 4 GB (about 0.7 KB per row for the bundled arm). A run that
#: could log more is refused before it starts (ControlError naming the ``log_every`` needed).
MAX_LOG_ROWS = 4_000_000

#: A start configuration may lie this far outside a joint limit [rad, m] (the rounding of a
#: limit typed by hand or converted from degrees); further out it is refused.
Q_LIMIT_TOL = 1e-9




def limit_violations(robot: Robot, q: ArrayLike, tol: float = Q_LIMIT_TOL) -> list[str]:
    """The joints of ``q`` (n,) more than ``tol`` outside their position limits, each as
    ``"Joint6 = 2 (limits [-1.570796327, 1.570796327])"``; empty when q is within them."""
    a = robot.check_q(q)
    lo, hi = np.asarray(robot.lower), np.asarray(robot.upper)
    bad = np.flatnonzero((a < lo - tol) | (a > hi + tol))
    return [f"{robot.actuated_joint_names[i]} = {a[i]:.10g} (limits [{lo[i]:.10g}, "
            f"{hi[i]:.10g}])" for i in bad]


def check_within_limits(robot: Robot, q: ArrayLike, what: str = "q0") -> NDArray[np.float64]:
    """``q`` as a float array (n,), or :class:`ConfigurationError` naming the joints outside
    their limits (beyond :data:`Q_LIMIT_TOL`) and the limits."""
    a = robot.check_q(q)
    bad = limit_violations(robot, a)
    if bad:
        raise ConfigurationError(f"{what} is outside the joint limits: {'; '.join(bad)}")
    return a


def _seconds(value, name: str) -> float:
    """A finite time > 0 [s] as a float (not a bool), or ControlError naming it."""
    try:
        x = float(value) if isinstance(value, numbers.Real) else math.nan
    except OverflowError:  # an int beyond the float range
        x = math.inf
    if isinstance(value, (bool, np.bool_)) or not (math.isfinite(x) and x > 0):
        raise ControlError(f"{name} must be a finite number of seconds > 0, got "
                           f"{_show(value)}")
    return x


def _count(value, name: str) -> int:
    """A positive int (not a bool), or ControlError naming it."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or value < 1:
        raise ControlError(f"{name} must be a whole number >= 1, got {_show(value)}")
    return int(value)


def simulate(robot: Robot, q0: ArrayLike | None, target, mode: str = "spherical",
             controller: Controller | None = None, max_time: float = 10.0,
             servo_tau: float | None = None, stall_window: float = 0.5,
             progress: Callable[[float], None] | None = None,
             log_every: int = 1, jaw: float | ArrayLike | None = None,
             feedforward: bool = True, plant: str | Plant | None = None,
             noise: float | ArrayLike = 0.0, latency: int = 0,
             seed: int | None = 0) -> SimResult:
    """Simulate the arm driven by a controller until it reaches the target.

    Args:
        robot: a robot with an arm description.
        q0: start configuration (n,), within the joint limits; None for ``robot.home``.
        target: a 4×4 pose of the controller's frame (base frame), a sequence of poses
            (waypoints, reached in turn) or a function ``t -> 4×4`` (a trajectory, tracked for
            ``max_time``). Every pose, and the trajectory at t = 0, goes through
            ``controller.check_target`` before anything moves.
        mode: control mode when ``controller`` is None (see
            :func:`rcmarm.control.make_controller`: ``full`` holds the RCM by task priority).
        controller: any :class:`~rcmarm.control.Controller` (ResolvedRates, TaskPriority);
            its ``reset(robot, q0)`` is called before the run.
        max_time: simulated time limit [s]. A run takes at most ``max_time / dt`` steps, and
            at most :data:`MAX_STEPS` (1e8); it logs at most :data:`MAX_LOG_ROWS` (4e6) rows,
            ``max_time / dt / log_every``. A run that could exceed either is refused before
            it starts (ControlError naming the numbers).
        servo_tau: None for a kinematic simulation (q follows q_des); else the time constant
            [s] of the kinematic plant's first-order joint servo, ``q̇ = (q_des − q)/τ``.
        stall_window: a run whose error (in units of the tolerances, ``|p_e|/p_eps +
            θ/θ_eps``) has not fallen by 0.1 % for this time [s] stops (see below).
        progress: called with the fraction done (0..1) about every 1 % of ``max_time``.
        log_every: log every k-th step only (plus the steps that reach a waypoint and the
            last step). A run holds about 0.7 KB per logged row for the bundled 11-joint
            arm (below 1 KB with the log's growth margin, 8 bytes more per task of a
            task-priority controller).
        jaw: a gripper command (:func:`rcmarm.control.gripper_step`): the arm's gripper joints
            move toward this value at their velocity limit while the controller drives the
            arm (None: they stay where they are; no controller ever moves them).
        feedforward: on a trajectory, hand the controller the reference's velocity at each
            step (``step(..., feedforward=twist)``): the target's ``velocity(t)`` when it
            gives one (:class:`~rcmarm.sim.targets.Target`), else the finite difference of
            the trajectory over the next period, ``(X(t + Δt) ⊖ X(t))/Δt``
            (:meth:`Target.finite_difference`; the sample at t + Δt is the next step's
            target, so it costs no extra call). It removes the proportional term's lag
            ``n_t Δt v``. False: the proportional term alone (the controller's ``step`` is
            then called without the keyword).
        plant: the plant the arm loop (:class:`rcmarm.sim.loop.ArmLoop`) drives; it alone
            moves q. None or ``"kinematic"``: :class:`~rcmarm.sim.plant.KinematicPlant`
            (q follows q_des, or the ``servo_tau`` servo). A
            :class:`~rcmarm.sim.plant.Plant` or its name (``"mujoco"``:
            :class:`~rcmarm.sim.mujoco_plant.MujocoPlant`): every period the loop reads the
            measured q from it, runs the controller there, writes the set-point q_des (the
            command stream integrated, within the limits) with the rates as feed-forward,
            and advances it by dt. The run's ``plant_series`` (any plant but the plain
            kinematic one) log q_des and what the plant measures (port force, RCM drift at
            the shaft line).
        noise, latency, seed: the joint sensors (:class:`~rcmarm.sim.sensing.Sensed`):
            Gaussian noise of this standard deviation [rad, m] on the measured q, which is
            ``latency`` control periods old; with either, the run goes through a plant
            (the kinematic one if ``plant`` is None).

    End of a run (``SimResult.status``): the done rule of every arm loop
    (:class:`rcmarm.sim.loop.ReachRule`), per waypoint:

    - ``converged``: the controller reports ``converged`` **and** the errors are within the
      tolerances, ``position_error <= p_eps`` and ``orientation_error <= theta_eps``, for
      the last target (each waypoint is passed the same way). A step that says converged
      outside them does not end the run.
    - ``completed`` / ``max_time``: the time ran out, on a trajectory / on a pose target.
    - no progress for ``stall_window``: ``singular`` if the smallest ``sigma_min`` in the
      window is below ``params.sigma_singular`` (1e-3 by default: the DLS damping threshold
      ``sigma_damping`` plays no part), whatever the solver (a pseudo-inverse that blows up
      near a singularity drives joints into their limits: the reason names them too), or if
      joints are blocked and the reach's smallest ``sigma_min`` was below it; else
      ``stalled`` if some step in that window had joints at a position limit blocking the
      commanded direction (``StepResult.blocked`` non-empty, or a step status ``stalled``),
      naming those joints; before that, ``blocked_by_region`` if the rows of a safety region
      (a ``forbidden_*``, ``guidance_*`` or ``workspace_*`` task) were active in that window,
      naming it (the target is behind the region); else ``no_progress``. Steps
      only slowed by the velocity limits (status ``limited``, nothing blocked) never make a
      run ``stalled``.
    - ``refused``: a target the controller refuses (:class:`TargetRefused`); nothing moved.
    - ``plant_error``: the plant failed (a physics simulation diverged); the log ends there.

    Raises:
        ControlError: a bad target (NaN, not a rigid transform), bad times, too many steps,
            a bad ``log_every``.
        ConfigurationError: a bad q0, or a q0 outside the joint limits.
    """
    ctrl = controller or make_controller(mode, robot=robot)
    prm = ctrl.params
    if robot.arm is None:
        raise RcmarmError("simulate needs an arm description (load the arm from its TOML)")
    max_time = _seconds(max_time, "max_time")
    servo_tau = None if servo_tau is None else _seconds(servo_tau, "servo_tau")
    stall_window = _seconds(stall_window, "stall_window")
    every = _count(log_every, "log_every")
    ratio = max_time / prm.dt
    if not ratio <= MAX_STEPS:
        raise ControlError(f"too many steps: max_time / dt = {max_time:g} s / {prm.dt:g} s = "
                           f"{ratio:.3g} steps, above the limit of {MAX_STEPS:.0e} per run; "
                           "shorten max_time or lengthen dt")
    n_steps = int(math.ceil(ratio - 1e-9))
    if n_steps // every + 1 > MAX_LOG_ROWS:
        need = -(-n_steps // (MAX_LOG_ROWS - 1))
        raise ControlError(f"too long a log: max_time / dt = {max_time:g} s / {prm.dt:g} s = "
                           f"{n_steps:.3g} steps, logged every {every}, could fill "
                           f"{n_steps // every + 1:.3g} rows, above the limit of "
                           f"{MAX_LOG_ROWS:.0e} per run; log every {need}th step or fewer "
                           "(log_every, --log-every), or shorten max_time")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))
                             or seed < 0):
        raise ControlError(f"seed must be None or a whole number >= 0, got {seed!r}")
    sim_plant, record = _sim_plant(plant, servo_tau, noise, latency, seed)
    tgt: Target = as_target(target)
    q = robot.home if q0 is None else check_within_limits(robot, q0).copy()
    ctrl.reset(robot, q)  # e.g. the RCM task takes its incision point at the start
    if jaw is not None:
        gripper_step(robot, q, jaw, prm.dt)  # a bad jaw command is refused before the run
    frame = ctrl.frame(robot)
    traj = tgt.kind == "trajectory"

    # Validate every target up front (the trajectory at t = 0): a refused one moves nothing.
    refused = ""
    poses: list[NDArray[np.float64]] = []
    for X in (tgt.poses if not traj else (tgt.at(0.0, 0),)):
        try:
            poses.append(ctrl.check_target(robot, q, X))
        except TargetRefused as e:
            refused = refused or str(e)
            poses.append(np.asarray(X, dtype=float))

    recipe = _recipe(robot, ctrl, q, None if traj else tgt.poses, max_time, servo_tau,
                     stall_window, every, jaw, feedforward=feedforward, plant=plant,
                     noise=noise, latency=latency, seed=seed)
    log = RunRecorder(robot.n, min(n_steps // every + 2 + (len(poses) if not traj else 0),
                            n_steps + 1), traj)
    wp = 0
    X_ref = poses[0]
    if refused:
        log.add_refused(q, X_ref)
        res = log.result(robot, ctrl, frame, poses, "refused", refused, tgt.kind, 0, every)
        res.recipe = recipe
        return res

    plog: list[dict] = []
    # The arm loop (rcmarm.sim.loop): the plant alone moves q; the set-point starts at the
    # measured q (clipped into the limits).
    loop = ArmLoop(robot, ctrl, sim_plant, state=False, jaw=jaw)
    q = loop.start(q, reset=False)
    status, reason = "max_time", f"time limit {max_time:g} s reached"
    # the done rule: one per reach (a waypoint), the time limit the run's
    rule = ReachRule(prm, ctrl.controls(robot), stall_window, n_steps, max_time)
    last_pct = -1
    use_ff = traj and bool(feedforward)
    X_next: NDArray[np.float64] | None = None  # the trajectory sampled one period ahead
    control, apply, check = loop.control, loop.apply, rule.check
    k = 0
    for k in range(n_steps + 1):
        t = k * prm.dt
        if traj:
            X_ref = tgt.at(t, 0) if X_next is None else X_next
        if use_ff:
            if tgt.velocity is not None:
                ff = tgt.twist(t)
            else:
                X_next = tgt.at((k + 1) * prm.dt, 0)
                ff = Target.finite_difference(X_ref, X_next, prm.dt)
            st = control(X_ref, ff)
        else:
            st = control(X_ref)
        end = k == n_steps
        reached = False
        if not traj:
            verdict = check(k, st)
            if verdict is not None:
                reached = verdict == "converged"
                if not reached or wp + 1 >= len(poses):
                    status, reason = verdict, rule.reason
                    end = True
        if end or reached or k % every == 0:
            log.add(t, q, st, wp, X_ref)
            if record:
                plog.append(_plant_row(sim_plant, loop.q_des))
        if end:
            break
        if reached:  # the next waypoint (the converged step did not move)
            wp += 1
            X_ref = poses[wp]
            rule.begin(k)
            continue
        try:
            q = apply(st)
        except ConfigurationError:
            raise  # a bad setting (say a period that is no whole number of physics steps)
        except RcmarmError as e:
            status, reason = "plant_error", f"{sim_plant.name} plant: {e}"
            if not k % every == 0:
                log.add(t, q, st, wp, X_ref)
                plog.append(_plant_row(sim_plant, loop.q_des))
            break
        if progress is not None:
            pct = int(100 * k / n_steps)
            if pct != last_pct:
                last_pct = pct
                progress(k / n_steps)
    if traj and status == "max_time":
        status, reason = "completed", f"trajectory tracked for {max_time:g} s"
    if progress is not None:
        progress(1.0)
    result = log.result(robot, ctrl, frame, poses, status, reason, tgt.kind, k, every)
    sim_plant.close()
    if record:
        result.plant = sim_plant.name
        ps = result.plant_series = {key: np.array([row[key] for row in plog], dtype=float)
                                    for key in plog[0]} if plog else {}
        if "q_true" in ps:  # the controller saw noisy or late q: the error the arm really has
            X = robot.fk_batch(ps["q_true"], frame)
            ps["true_position_error"] = np.linalg.norm(X[:, :3, 3] - result.target[:, :3, 3],
                                                       axis=1)
    result.recipe = recipe
    return result


def _sim_plant(plant, servo_tau: float | None, noise, latency, seed) -> tuple[Plant, bool]:
    """The Plant a run goes through, and whether the run records its series (any but the
    plain kinematic plant: a named or given plant, or sensors with noise or latency)."""
    try:
        quiet = bool(np.all(np.asarray(noise, dtype=float) == 0))
    except (TypeError, ValueError):
        quiet = False  # Sensed names the bad value
    sensed = not (quiet and isinstance(latency, numbers.Integral) and latency == 0)
    if (plant is None or plant == "kinematic") and not sensed:
        return KinematicPlant(servo_tau), False
    if plant is None or plant == "kinematic":
        base: Plant = KinematicPlant(servo_tau)
    else:
        if servo_tau is not None:
            raise ControlError("servo_tau is the kinematic plant's servo; a plant brings its "
                               f"own (got plant={plant!r} and servo_tau={servo_tau:g})")
        base = make_plant(plant)
    return (Sensed(base, noise, latency=latency, seed=seed) if sensed else base), True


def _plant_row(plant: Plant, q_des: NDArray[np.float64]) -> dict:
    """One logged row of a plant run: the set-point in force and the plant's measurements."""
    get = getattr(plant, "extras", None)
    row = dict(get()) if get is not None else {}
    row["q_des"] = q_des.copy()
    return row


def _recipe(robot: Robot, ctrl: Controller, q0: NDArray[np.float64], poses, max_time: float,
            servo_tau: float | None, stall_window: float, every: int, jaw, *,
            feedforward: bool, plant, noise, latency, seed) -> dict | None:
    """What the run needs to be run again (:mod:`rcmarm.sim.recipe`): JSON data. A plant
    given as an object (not by name) is not data: ``plant_recorded`` is then False."""
    try:
        return {"version": RECIPE_VERSION, "model": robot.source,
                "controller": controller_spec(ctrl), "q0": _jsonable(q0),
                "target": None if poses is None else _jsonable(np.asarray(poses)),
                "max_time": max_time, "servo_tau": servo_tau, "stall_window": stall_window,
                "log_every": every,
                "jaw": None if jaw is None else _jsonable(np.asarray(jaw)),
                "feedforward": bool(feedforward),
                "plant": plant if plant is None or isinstance(plant, str)
                else type(plant).__name__,
                "plant_recorded": plant is None or isinstance(plant, str),
                "noise": _jsonable(np.asarray(noise, dtype=float)), "latency": int(latency),
                "seed": None if seed is None else int(seed),  # the sensor noise's
                "model_hash": model_hash(robot), "kernel": kernel_info(),
                "versions": versions()}
    except (TypeError, ValueError):  # a value that is no data: the run is not recorded
        return None
