"""``rcmarm.Arm``: one arm, its controller and a plant, driven with the CRTK command names.

::

    with rcmarm.Arm() as arm:                 # the bundled arm, kinematic plant, 1 kHz loop
        X = arm.measured_cp()                 # 4x4, base frame, the end effector
        X[:3, 3] += [0.01, 0, 0]
        arm.move_cp(X).wait()                 # a straight line, the RCM held
        arm.servo_cp(X)                       # streaming: one set-point a period

The control loop runs in a background thread at ``rate``. Every period it reads the plant
(measured q, q̇), turns the command in force into the next set-point q_des and writes it
(:mod:`rcmarm.sim.plant`). Commands come from any thread; a new command replaces the one in
force, a streamed set-point the previous one (applied one per period, at most SERVO_QUEUE
periods late: never a backlog).
Names and meanings follow CRTK (docs/drive.md): ``measured_*`` is what the plant measures,
``setpoint_*`` what the loop last sent, ``servo_*`` a streamed set-point applied at once,
``move_*`` a planned, smooth move that returns a :class:`~rcmarm.drive.moves.MoveHandle`.

Joint vectors here are the *arm's* joints: the actuated joints, in tree order, without the
gripper joints (``arm.joint_names``); the gripper is ``arm.jaw``, commanded on its own.
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..control.controller import Controller, StepResult
from ..control.factory import make_controller
from ..control.gripper import gripper_step
from ..control.params import ResolvedRatesParams, finite_float
from ..exceptions import ArmDescriptionError, ArmDisabled, ConfigurationError, DriveError
from ..model.arm import line_distances
from ..robot import Robot, load_robot
from ..sim.plant import Plant, PlantState, make_plant
from .moves import CartesianMove, JointMove, MoveHandle, MoveLimits
from .timing import LoopTiming, TimingStats

__all__ = ["Arm", "Jaw", "JointState"]

# Defaults of joint moves where the URDF gives no finite velocity limit [rad/s, m/s], and the
# time to reach the velocity limit / the acceleration limit (acceleration = v / T_ACC, jerk =
# acceleration / T_JERK): the URDF has velocity limits only.
_V_DEFAULT = {"revolute": 1.0, "continuous": 1.0, "prismatic": 0.1}
_T_ACC = 0.2
_T_JERK = 0.05

#: Streamed set-points that may wait for a period (see ``Arm._pending``): the latency they add
#: is at most this many periods.
SERVO_QUEUE = 2

# SCHED_FIFO priority of a realtime loop thread: above normal threads, below the kernel's own
# (threaded IRQs run at 50).
_RT_PRIORITY = 40


class JointState(NamedTuple):
    """CRTK's joint state: ``name`` (m,), ``position`` (m,) [rad, m], ``velocity`` (m,)
    [rad/s, m/s], plant time ``t`` [s]."""

    name: tuple[str, ...]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    t: float


@dataclass
class _Command:
    kind: str  # hold | servo_jp | servo_cp | move_jp | move_cp
    target: NDArray[np.float64] | None = None
    tick0: int = 0  # the period a move starts at, or a streamed set-point arrived
    move: JointMove | CartesianMove | None = None
    handle: MoveHandle | None = None
    new: bool = True  # a streamed set-point not yet applied
    twist: NDArray[np.float64] | None = None  # its velocity (feedforward) [v; w]


class Arm:
    """An RCM arm under a real-time control loop, with the CRTK command names.

    Args:
        model: a :class:`~rcmarm.Robot`, a model path or bundled name (``None``: the bundled
            Arm V1.0), as :func:`rcmarm.load_robot` takes it. It needs an arm description.
        plant: a :class:`~rcmarm.sim.Plant` or its name (``"kinematic"``: q follows q_des).
        rate: the loop rate [Hz] (default: ``1 / controller.params.dt``, 1 kHz). The
            controller's Δt must be the period.
        controller: any :class:`~rcmarm.control.Controller` for Cartesian set-points
            (default: ``make_controller(mode)`` at this rate).
        mode: the control mode of the default controller (``spherical``: the RCM arm and
            the instrument, the RCM held by construction; ``full``: every joint, the RCM held
            by task priority).
        q0: the start configuration (n,) of a simulated plant (default: home).
        name: the arm's name on a server.
        stream_timeout: a ``servo_cp`` stream that sends nothing for this long [s] loses its
            feed-forward twist (the arm settles on the last set-point and holds).
        move_limits: :class:`~rcmarm.drive.moves.MoveLimits` of Cartesian moves.
        settle_time: after its trajectory a Cartesian move has this long [s] to come within
            p_eps / θ_eps of its goal, else it ends ``failed``.
        realtime: run the loop thread under SCHED_FIFO where the process may (Linux, with
            the privilege; ``arm.realtime_active`` tells): fewer late wake-ups under load.

    Raises:
        ArmDescriptionError: the model has no arm description.
        ConfigurationError: a bad rate, q0 or plant; a controller whose Δt is not the period.
    """

    def __init__(self, model: Robot | str | None = None, plant: str | Plant = "kinematic",
                 rate: float | None = None, controller: Controller | None = None, *,
                 mode: str = "spherical", q0: ArrayLike | None = None, name: str = "arm",
                 stream_timeout: float = 0.05, move_limits: MoveLimits | None = None,
                 settle_time: float = 2.0, realtime: bool = False):
        robot = model if isinstance(model, Robot) else load_robot(model)
        if robot.arm is None:
            raise ArmDescriptionError("an Arm needs an arm description (load the arm from its "
                                      "TOML)")
        if rate is not None and not 0 < (finite_float(rate) or 0.0) <= 100_000:
            raise ConfigurationError(f"rate must be a number of Hz in (0, 100000], got {rate!r}")
        if controller is None:
            dt = 1.0 / (1000.0 if rate is None else float(rate))
            controller = make_controller(mode, ResolvedRatesParams(dt=dt), robot=robot)
        elif rate is not None and abs(controller.params.dt * rate - 1.0) > 1e-9:
            raise ConfigurationError(f"the controller's dt ({controller.params.dt:g} s) is not "
                                     f"the loop's period (1 / {rate:g} Hz)")
        for v, what in ((stream_timeout, "stream_timeout"), (settle_time, "settle_time")):
            if not (finite_float(v) or 0.0) > 0:
                raise ConfigurationError(f"{what} must be a positive number of seconds, "
                                         f"got {v!r}")
        self.robot = robot
        self.name = name
        self.controller = controller
        self.dt = controller.params.dt
        self.rate = 1.0 / self.dt
        self.plant = make_plant(plant)
        self.stream_timeout = float(stream_timeout)
        self.settle_time = float(settle_time)
        self.realtime = bool(realtime)
        self.realtime_active = False
        self.move_limits = move_limits or MoveLimits()
        arm = robot.arm
        self._gripper = list(arm.gripper)
        self._idx = np.array([i for i in range(robot.n) if i not in arm.gripper], dtype=np.intp)
        names = robot.actuated_joint_names
        #: The arm's joints (no gripper), the order of every joint vector here.
        self.joint_names: tuple[str, ...] = tuple(names[i] for i in self._idx)
        self._lower, self._upper = np.asarray(robot.lower), np.asarray(robot.upper)
        self.velocity_limit = self._velocity_limits()
        self.acceleration_limit = self.velocity_limit / _T_ACC
        self.jerk_limit = self.acceleration_limit / _T_JERK
        self._frame = controller.frame(robot)
        # what the controller drives to a target (an endoscope arm: the position, the roll)
        self._controls = controller.controls(robot)
        self._q0 = robot.home if q0 is None else robot.check_q(q0)
        if not robot.within_limits(self._q0, 1e-9):
            raise ConfigurationError("q0 is outside the joint limits")
        self.timing = LoopTiming(self.rate)
        self._lock = threading.Lock()
        self._cmd = _Command("hold")
        # Streamed set-points not yet applied, oldest first: one is applied per period, so two
        # arriving within one period (a client's clock beside the loop's) are both applied,
        # one period apart; at most SERVO_QUEUE wait (never a backlog: the oldest is dropped).
        self._pending: deque[_Command] = deque(maxlen=SERVO_QUEUE)
        self._thread: threading.Thread | None = None
        self._manual = False  # started with thread=False: periods run by step()
        self._stop = threading.Event()
        self._enabled = False
        self._tick = 0
        self._q_des = self._q0.copy()
        self._jaw: NDArray[np.float64] | None = None  # the gripper's set-point
        self._meas: PlantState | None = None  # the state after the last period
        self._last: StepResult | None = None
        self.fault = ""
        #: Set-points received by servo_jp/servo_cp, and those the loop applied (see
        #: stream_stats).
        self.servo_received = 0
        self.servo_applied = 0
        self.incision_point = np.zeros(3)
        self.jaw = Jaw(self) if self._gripper else None

    # ------------------------------------------------------------------ life cycle
    def start(self, enable: bool = True, thread: bool = True) -> Arm:
        """Start the plant and the control loop (enabled unless ``enable=False``).

        ``thread=False``: no background loop; the caller runs the periods with :meth:`step`
        (a deterministic run, faster or slower than real time, e.g. in tests and batch
        studies)."""
        if self._thread is not None or self._manual:
            raise DriveError(f"arm {self.name!r} is already started")
        self.plant.start(self.robot, self._q0)
        st = self.plant.read()
        self._meas = st
        self._q_des = np.clip(np.array(st.q, dtype=float), self._lower, self._upper)
        self.controller.reset(self.robot, self._q_des)
        arm = self.robot.arm
        assert arm is not None
        self.incision_point = self.robot.pose(self._q_des, arm.rcm_frame)[:3, 3].copy()
        self._cmd = _Command("hold")
        self._enabled = enable
        self.fault = ""
        self._stop.clear()
        if not thread:
            self._manual = True
            return self
        # A waiting loop thread gets the GIL within the switch interval (5 ms by default:
        # five periods at 1 kHz); a tenth of a period keeps its wake-up on time.
        if sys.getswitchinterval() > self.dt / 10:
            sys.setswitchinterval(max(self.dt / 10, 1e-5))
        self._thread = threading.Thread(target=self._loop, name=f"rcmarm-arm-{self.name}",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the loop (the arm holds its last set-point) and close the plant."""
        t = self._thread
        if t is None and not self._manual:
            return
        self._stop.set()
        if t is not None:
            t.join()
        self._thread = None
        self._manual = False
        self._end_move("cancelled", "the arm was stopped")
        self.plant.close()

    def __enter__(self) -> Arm:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._manual or (self._thread is not None and self._thread.is_alive())

    def step(self, periods: int = 1) -> None:
        """Run ``periods`` control periods now, in the calling thread (an arm started with
        ``thread=False``)."""
        if not self._manual:
            raise DriveError("step() runs an arm started with start(thread=False); this one "
                             + ("runs its own loop" if self._thread else "is not started"))
        for _ in range(int(periods)):
            if self.fault:
                raise DriveError(f"arm {self.name!r} stopped on a fault: {self.fault}")
            try:
                self._period()
            except Exception as e:
                self._fault(e)
                raise

    def enable(self) -> None:
        """Accept motion commands again (the arm holds where it is)."""
        self._need_running()
        with self._lock:
            self._pending.clear()
            self._cmd = _Command("hold")
            self._enabled = True

    def disable(self) -> None:
        """Hold where the arm is and refuse motion commands (:class:`ArmDisabled`) until
        :meth:`enable`."""
        with self._lock:
            self._end_move_locked("disabled", "the arm was disabled")
            self._pending.clear()
            self._cmd = _Command("hold")
            self._enabled = False

    @property
    def enabled(self) -> bool:
        return self._enabled

    def hold(self) -> None:
        """Stop any move or stream: the arm holds its current set-point."""
        self._need_running()
        with self._lock:
            self._end_move_locked("cancelled", "hold")
            self._pending.clear()
            self._cmd = _Command("hold")

    # ------------------------------------------------------------------ queries
    def measured_js(self) -> JointState:
        st = self._state()
        return JointState(self.joint_names, st.q[self._idx], st.qd[self._idx], st.t)

    def measured_q(self) -> NDArray[np.float64]:
        """Measured positions (n,) of every actuated joint, the gripper's included (the
        robot's q, for its kinematics)."""
        return self._state().q.copy()

    def measured_jp(self) -> NDArray[np.float64]:
        """Measured joint positions (m,) [rad, m] of the arm's joints."""
        return self._state().q[self._idx]

    def measured_jv(self) -> NDArray[np.float64]:
        """Measured joint velocities (m,) [rad/s, m/s]."""
        return self._state().qd[self._idx]

    def measured_cp(self) -> NDArray[np.float64]:
        """Measured pose (4, 4) of the end effector in the base frame."""
        arm = self.robot.arm
        assert arm is not None
        return self.robot.pose(self._state().q, arm.eef_frame)

    def measured_cv(self) -> NDArray[np.float64]:
        """Measured twist ``[v; ω]`` (6,) of the end effector, base frame [m/s, rad/s]."""
        arm = self.robot.arm
        assert arm is not None
        st = self._state()
        return self.robot.jacobian(st.q, arm.eef_frame) @ st.qd

    def setpoint_js(self) -> JointState:
        q = self._q_des
        return JointState(self.joint_names, q[self._idx], np.zeros(len(self._idx)),
                          self._tick * self.dt)

    def setpoint_jp(self) -> NDArray[np.float64]:
        """The joint set-point (m,) the loop last sent to the plant."""
        return self._q_des[self._idx].copy()

    def setpoint_cp(self) -> NDArray[np.float64]:
        """The end-effector pose (4, 4) of the last joint set-point (its forward kinematics)."""
        arm = self.robot.arm
        assert arm is not None
        return self.robot.pose(self._q_des, arm.eef_frame)

    def measured_rcm(self) -> NDArray[np.float64]:
        """The RCM point (3,) [m] at the measured configuration, base frame."""
        arm = self.robot.arm
        assert arm is not None
        return self.robot.pose(self._state().q, arm.rcm_frame)[:3, 3]

    def incision_distance(self) -> float:
        """Distance [m] of the instrument line from the incision point (the RCM point when the
        arm started): 0 while the RCM is held."""
        arm = self.robot.arm
        assert arm is not None
        X = self.robot.pose(self._state().q, arm.instrument_frame)
        return float(line_distances(self.incision_point, X[None, :3, 3],
                                    (X[:3, :3] @ arm.instrument_axis)[None])[0])

    def timing_stats(self) -> TimingStats:
        """Loop timing (period mean/p50/p99/max, step time, overruns) since the start or the
        last :meth:`reset_timing`."""
        return self.timing.stats()

    def reset_timing(self) -> None:
        self.timing.reset()

    def stream_stats(self) -> dict[str, int]:
        """``servo_*`` set-points ``received`` since the start, and ``applied`` by the loop
        (one per period; more than ``SERVO_QUEUE`` waiting: the oldest is dropped)."""
        return {"received": self.servo_received, "applied": self.servo_applied}

    @property
    def last_step(self) -> StepResult | None:
        """The controller's last :class:`~rcmarm.control.StepResult` (Cartesian commands)."""
        return self._last

    # ------------------------------------------------------------------ commands
    def servo_jp(self, q: ArrayLike) -> None:
        """Stream a joint set-point (m,): applied at the next period, at most at the joints'
        velocity limits (a far set-point is approached, never jumped to)."""
        target = self._joint_target(q)
        self._set(_Command("servo_jp", target, tick0=self._tick), servo=True)

    def servo_cp(self, X: ArrayLike, twist: ArrayLike | None = None) -> None:
        """Stream a pose (4, 4, base frame) of the controller's frame (the end effector in
        ``spherical`` and ``full``): each period the controller steps toward the latest one.

        ``twist`` (6,) ``[v; ω]`` [m/s, rad/s], base frame: the set-point's velocity, fed
        forward so that a moving set-point is tracked without lag. A stream that sends
        nothing for ``stream_timeout`` loses its feed-forward: the arm settles on the last
        set-point and holds there.
        """
        X = self.controller.check_target(self.robot, self._state().q, X)
        ff = None
        if twist is not None:
            ff = np.asarray(twist, dtype=float)
            if ff.shape != (6,) or not np.isfinite(ff).all():
                raise ConfigurationError(f"twist must be 6 finite numbers [v; w], got shape "
                                         f"{ff.shape}")
        self._set(_Command("servo_cp", X, tick0=self._tick, twist=ff), servo=True)

    def move_jp(self, q: ArrayLike) -> MoveHandle:
        """A jerk-limited move of the arm's joints to ``q`` (m,), within the velocity,
        acceleration and jerk limits (``velocity_limit``, ``acceleration_limit``,
        ``jerk_limit``), every joint arriving together."""
        target = self._joint_target(q)
        self._need_enabled()
        start = self._q_des[self._idx]
        mv = JointMove(start, target, self.velocity_limit, self.acceleration_limit,
                       self.jerk_limit)
        return self._start_move("move_jp", target, mv)

    def move_cp(self, X: ArrayLike) -> MoveHandle:
        """A Cartesian move of the controller's frame to ``X`` (4, 4, base frame): the straight
        line and the slerp from the current set-point's pose, time-scaled within
        ``move_limits``; done when within p_eps / θ_eps of ``X`` in what the controller drives
        (``controller.controls(robot)``: on a 4-joint endoscope arm the position and the roll,
        or the position alone)."""
        self._need_enabled()
        X = self.controller.check_target(self.robot, self._state().q, X)
        X0 = self.robot.pose(self._q_des, self._frame)
        mv = CartesianMove(X0, X, self.move_limits)
        return self._start_move("move_cp", X, mv)

    # ------------------------------------------------------------------ internals
    def _velocity_limits(self) -> NDArray[np.float64]:
        v = np.asarray(self.robot.velocity_limit, dtype=float)[self._idx].copy()
        types = [self.robot.joint_types[i] for i in self._idx]
        for k, (vk, typ) in enumerate(zip(v, types, strict=True)):
            if not (math.isfinite(vk) and vk > 0):
                v[k] = _V_DEFAULT.get(typ, 1.0)
        return v

    def _need_running(self) -> None:
        if self._thread is None and not self._manual:
            raise DriveError(f"arm {self.name!r} is not started (arm.start(), or use it in "
                             "a with block)")
        if self.fault:
            raise DriveError(f"arm {self.name!r} stopped on a fault: {self.fault}")

    def _need_enabled(self) -> None:
        self._need_running()
        if not self._enabled:
            raise ArmDisabled(f"arm {self.name!r} is disabled: enable() it before sending "
                              "motion commands")

    def _state(self) -> PlantState:
        st = self._meas
        if st is None:
            raise DriveError(f"arm {self.name!r} is not started (arm.start(), or use it in "
                             "a with block)")
        return st

    def _joint_target(self, q: ArrayLike) -> NDArray[np.float64]:
        try:
            a = np.asarray(q, dtype=float)
        except (TypeError, ValueError):
            raise ConfigurationError(f"joint set-point must be {len(self._idx)} numbers "
                                     f"({', '.join(self.joint_names)}), got {q!r}") from None
        if a.shape != (len(self._idx),):
            raise ConfigurationError(f"joint set-point must have shape ({len(self._idx)},) "
                                     f"({', '.join(self.joint_names)}), got {a.shape}")
        if not np.isfinite(a).all():
            raise ConfigurationError("joint set-point holds NaN or inf")
        lo, hi = self._lower[self._idx], self._upper[self._idx]
        bad = np.flatnonzero((a < lo - 1e-9) | (a > hi + 1e-9))
        if bad.size:
            k = int(bad[0])
            raise ConfigurationError(f"joint set-point of {self.joint_names[k]} = {a[k]:g} is "
                                     f"outside its limits [{lo[k]:g}, {hi[k]:g}]")
        return np.clip(a, lo, hi)

    def _set(self, cmd: _Command, servo: bool = False) -> None:
        self._need_enabled()
        with self._lock:
            old = self._cmd
            self.servo_received += servo
            if servo and old.kind == cmd.kind:  # the same stream: queued for the next periods
                self._pending.append(cmd)  # (a full queue drops its oldest)
                return
            self._end_move_locked("superseded", f"superseded by {cmd.kind}")
            self._pending.clear()
            self._cmd = cmd

    def _start_move(self, kind: str, target, mv) -> MoveHandle:
        h = MoveHandle(kind, mv.duration, cancel_fn=self._cancel)
        with self._lock:
            self._end_move_locked("superseded", f"superseded by {kind}")
            self._pending.clear()
            self._cmd = _Command(kind, target, tick0=self._tick, move=mv, handle=h)
        return h

    def _cancel(self, h: MoveHandle) -> None:
        with self._lock:
            if self._cmd.handle is h:
                self._cmd = _Command("hold")
            h._finish("cancelled", "cancelled")

    def _end_move_locked(self, status: str, reason: str) -> None:
        h = self._cmd.handle
        if h is not None:
            h._finish(status, reason)

    def _end_move(self, status: str, reason: str) -> None:
        with self._lock:
            self._end_move_locked(status, reason)

    def _loop(self) -> None:
        self.realtime_active = _tune_loop_thread(self.realtime)
        period = self.dt
        timing = self.timing
        clock = time.perf_counter
        nxt = clock()
        last = None
        while not self._stop.is_set():
            t0 = clock()
            try:
                self._period()
            except Exception as e:  # noqa: BLE001 - the loop never dies silently: it faults
                self._fault(e)
                return
            t1 = clock()
            nxt += period
            overrun = t1 > nxt
            if last is not None:
                timing.add(t0 - last, t1 - t0, overrun)
            last = t0
            if overrun:
                if t1 > nxt + period:  # more than a period late: do not try to catch up
                    nxt = t1
                continue
            delay = nxt - clock()
            if delay > 0:
                time.sleep(delay)

    def _fault(self, e: Exception) -> None:
        self.fault = f"{type(e).__name__}: {e}"
        self._enabled = False
        self._end_move("failed", self.fault)
        self._cmd = _Command("hold")

    def _period(self) -> None:
        """One control period: read, command, write, advance."""
        plant, robot = self.plant, self.robot
        st = self._meas = plant.read() if self.plant.paced or self._meas is None else self._meas
        q = st.q
        q_des = self._q_des
        qn = q_des.copy()
        with self._lock:
            if self._pending and not self._cmd.new:  # the one in force has been applied
                if self._cmd.kind == self._pending[0].kind:
                    self._cmd = self._pending.popleft()
                else:  # pragma: no cover - cleared whenever the command changes
                    self._pending.clear()
            cmd = self._cmd
            fresh = cmd.new
            cmd.new = False
        kind = cmd.kind
        twist = cmd.twist
        if kind in ("servo_jp", "servo_cp"):
            if fresh:
                self.servo_applied += 1
            elif twist is not None and (self._tick - cmd.tick0) * self.dt > self.stream_timeout:
                twist = None  # the stream stopped: settle on its last set-point, no run-away
        idx = self._idx
        if kind == "servo_jp":
            assert cmd.target is not None
            dq = np.clip(cmd.target - q_des[idx], -self.velocity_limit * self.dt,
                         self.velocity_limit * self.dt)
            qn[idx] = q_des[idx] + dq
        elif kind == "servo_cp":
            self._cartesian(cmd.target, twist, q, qn)
        elif kind == "move_jp":
            mv = cmd.move
            assert isinstance(mv, JointMove)
            t = (self._tick - cmd.tick0 + 1) * self.dt
            qn[idx] = mv.at(t)[0]
            if t >= mv.duration:
                self._finish(cmd, "done")
        elif kind == "move_cp":
            mv = cmd.move
            assert isinstance(mv, CartesianMove)
            t = (self._tick - cmd.tick0) * self.dt
            X, twist = mv.at(t)
            r = self._cartesian(X, twist, q, qn)
            if t >= mv.duration:
                prm, c = self.controller.params, self._controls
                if (r.status == "converged" and (not c.position or r.position_error <= prm.p_eps)
                        and (not c.orientation or r.orientation_error <= prm.theta_eps)):
                    self._finish(cmd, "done")
                elif t >= mv.duration + self.settle_time:
                    self._finish(cmd, "failed", f"not within p_eps / theta_eps of the goal "
                                 f"{self.settle_time:g} s after the trajectory "
                                 f"({r.position_error:.3g} m, {r.orientation_error:.3g} rad; "
                                 f"last step {r.status})")
        if self._gripper and self._jaw is not None:
            qn = gripper_step(robot, qn, self._jaw, self.dt)
        plant.write(qn, (qn - q_des) / self.dt)
        if not plant.paced:
            plant.advance(self.dt)
            self._meas = plant.read()
        self._q_des = qn
        self._tick += 1

    def _cartesian(self, X, twist, q, qn) -> StepResult:
        """The controller's step toward ``X`` from the measured ``q``, integrated into the
        set-point ``qn`` (in place): q_des + (q_next − q), within the limits."""
        r = (self.controller.step(self.robot, q, X) if twist is None else
             self.controller.step(self.robot, q, X, feedforward=twist))
        self._last = r
        qn += r.q - q
        np.clip(qn, self._lower, self._upper, out=qn)
        return r

    def _finish(self, cmd: _Command, status: str, reason: str = "") -> None:
        with self._lock:
            if cmd.handle is not None:
                cmd.handle._finish(status, reason)
            if self._cmd is cmd:
                self._cmd = _Command("hold")

    def __repr__(self) -> str:
        state = ("running" if self.running else "stopped") + (", enabled" if self._enabled
                                                              else ", disabled")
        return (f"Arm({self.name!r}, {self.robot.name}, {self.plant.name} plant, "
                f"{self.rate:g} Hz, {self.controller.name}, {state})")


def _tune_loop_thread(realtime: bool) -> bool:
    """Tune the calling (loop) thread on Linux: a 1 µs timer slack (the default 50 µs is added
    to every sleep's wake-up), and with ``realtime`` the SCHED_FIFO policy, which needs the
    privilege (root, or CAP_SYS_NICE / an rtprio limit). Returns whether SCHED_FIFO is on;
    elsewhere, or without the privilege, the loop runs as a normal thread."""
    if not sys.platform.startswith("linux"):
        return False
    try:  # prctl(PR_SET_TIMERSLACK = 29, 1000 ns): no Python API for it
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(29, 1000, 0, 0, 0)
    except (OSError, AttributeError):
        pass
    if not realtime:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(_RT_PRIORITY))
    except (OSError, AttributeError):
        return False
    return True


class Jaw:
    """The gripper of an arm with ``gripper_joints``: commanded on its own, never by the
    arm's controllers. Values [rad or m], one per gripper joint (a scalar for all)."""

    def __init__(self, arm: Arm):
        self._arm = arm
        self.joint_names = tuple(arm.robot.actuated_joint_names[i] for i in arm._gripper)

    def measured_jp(self) -> NDArray[np.float64]:
        return self._arm._state().q[self._arm._gripper]

    def setpoint_jp(self) -> NDArray[np.float64]:
        return self._arm._q_des[self._arm._gripper].copy()

    def _target(self, v: float | ArrayLike) -> NDArray[np.float64]:
        a = self._arm
        a._need_enabled()
        # gripper_step checks the value against the limits (ControlError) before anything
        gripper_step(a.robot, a._q_des, v, a.dt)
        return np.broadcast_to(np.asarray(v, dtype=float), (len(a._gripper),)).copy()

    def servo_jp(self, v: float | ArrayLike) -> None:
        """Set the jaw's set-point: reached at the gripper joints' velocity limit."""
        self._arm._jaw = self._target(v)

    def move_jp(self, v: float | ArrayLike) -> MoveHandle:
        """Move the jaw to ``v`` at the gripper joints' velocity limit; the handle is done
        when the measured jaw is there (within 1e-9)."""
        target = self._target(v)
        a = self._arm
        g = a._gripper
        vlim = np.asarray(a.robot.velocity_limit, dtype=float)[g]
        vlim = np.where(np.isfinite(vlim) & (vlim > 0), vlim, 1.0)
        duration = float(np.max(np.abs(target - a._q_des[g]) / vlim))
        h = MoveHandle("jaw.move_jp", duration)
        a._jaw = target

        def watch() -> None:
            while h.is_busy():
                if not a.running:
                    h._finish("cancelled", "the arm was stopped")
                elif a._jaw is not target:
                    h._finish("superseded", "a newer jaw command")
                elif np.abs(a._state().q[g] - target).max() <= 1e-9:
                    h._finish("done")
                time.sleep(a.dt)

        threading.Thread(target=watch, daemon=True, name="rcmarm-jaw-move").start()
        return h
