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

from ..control.controller import Controller, StepResult, validate_pose
from ..control.factory import make_controller
from ..control.gripper import gripper_step
from ..control.ik import IK_MODES
from ..control.params import ResolvedRatesParams, finite_float
from ..exceptions import (
    ArmDescriptionError,
    ArmDisabled,
    ArmFault,
    ArmNotReady,
    ConfigurationError,
    DriveError,
    TargetRefused,
)
from ..kinematics.so3 import exp_so3, rotation_angle
from ..model.arm import line_distances
from ..robot import Robot, load_robot
from ..sim.loop import ArmLoop, ReachRule
from ..sim.plant import Plant, PlantState, make_plant
from .moves import CartesianMove, JointMove, MoveHandle, MoveLimits
from .timing import LoopTiming, TimingStats

__all__ = ["Arm", "Jaw", "JointState", "OperatingState", "OPERATING_STATES", "STATE_COMMANDS",
           "FAULT_KINDS"]

# Defaults of joint moves where the URDF gives no finite velocity limit [rad/s, m/s], and the
# time to reach the velocity limit / the acceleration limit (acceleration = v / T_ACC, jerk =
# acceleration / T_JERK): the URDF has velocity limits only.
_V_DEFAULT = {"revolute": 1.0, "continuous": 1.0, "prismatic": 0.1}
_T_ACC = 0.2
_T_JERK = 0.05

#: Streamed set-points that may wait for a period (see ``Arm._pending``): the latency they add
#: is at most this many periods.
SERVO_QUEUE = 2

#: CRTK's operating states (``arm.operating_state().state``).
OPERATING_STATES = ("DISABLED", "ENABLED", "PAUSED", "FAULT")
#: CRTK's state commands (``arm.state_command(cmd)``).
STATE_COMMANDS = ("enable", "disable", "pause", "resume", "home", "unhome")
#: What puts an arm in FAULT (``operating_state().fault``, ``ArmFault.fault``).
FAULT_KINDS = ("tracking_error", "plant", "rcm_drift", "joint_limit")

# The streamed commands: a stream that sends nothing for stream_timeout holds where it is.
_STREAMS = ("servo_jp", "servo_cp", "servo_jv", "servo_cv")

# A pose farther than this from the base origin [m] is no arm's goal: refused before any
# numerics (1e308 would overflow them).
_FAR = 1e3

# SCHED_FIFO priority of a realtime loop thread: above normal threads, below the kernel's own
# (threaded IRQs run at 50).
_RT_PRIORITY = 40


class _JointStateFields(NamedTuple):
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    effort: NDArray[np.float64]
    time: float


class JointState(_JointStateFields):
    """CRTK's joint state, as a dVRK script unpacks it::

        position, velocity, effort, time = arm.measured_js()

    ``position`` (m,) [rad, m], ``velocity`` (m,) [rad/s, m/s], ``effort`` (m,) [N m, N]
    where the plant measures efforts (MuJoCo) else empty (0,), ``time`` the plant's clock
    [s]; ``name`` (m,) the joint names (an attribute, not unpacked)."""

    name: tuple[str, ...]

    def __new__(cls, position, velocity, effort, time, name=()):  # noqa: D102
        self = super().__new__(cls, position, velocity, effort, time)
        self.name = tuple(name)
        return self

    @property
    def t(self) -> float:
        """The plant time [s] (``time``)."""
        return self.time

    def _asdict(self) -> dict:
        return {"name": list(self.name), "position": self.position, "velocity": self.velocity,
                "effort": self.effort, "time": self.time}


class OperatingState(NamedTuple):
    """CRTK's operating state: ``state`` (one of :data:`OPERATING_STATES`), ``is_homed``,
    ``is_busy`` (a move is running), and ``fault``: in ``FAULT``, what stopped the arm
    (``"rcm_drift: ..."``), else ``""``."""

    state: str
    is_homed: bool
    is_busy: bool
    fault: str = ""


@dataclass
class _Command:
    kind: str  # hold | servo_jp | servo_cp | servo_jv | servo_cv | move_jp | move_cp
    target: NDArray[np.float64] | None = None
    tick0: int = 0  # the period a move starts at, or a streamed set-point arrived
    move: JointMove | CartesianMove | None = None
    handle: MoveHandle | None = None
    new: bool = True  # a streamed set-point not yet applied
    twist: NDArray[np.float64] | None = None  # its velocity (feedforward) [v; w]
    instrument_out: bool = False  # the caller said the instrument is out: the RCM may move
    homes: bool = False  # home(): the arm is homed when it is done
    rule: ReachRule | None = None  # a Cartesian move's done rule, once its trajectory ended
    settle0: int = 0  # ... and the period it began settling in


def _pair(x, what: str) -> tuple[float, float]:
    """A (metres, radians) pair of positive numbers."""
    try:
        a, b = (float(v) for v in x)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{what} must be a pair (metres, radians) of positive "
                                 f"numbers, got {x!r}") from None
    if not (math.isfinite(a) and math.isfinite(b) and a > 0 and b > 0):
        raise ConfigurationError(f"{what} must be a pair (metres, radians) of positive "
                                 f"numbers, got {x!r}")
    return a, b


class Arm:
    """An RCM arm under a real-time control loop, with the CRTK command names and states.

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
        stream_timeout: a ``servo_*`` stream that sends nothing for this long [s] ends: the
            arm holds where it is (the set-point becomes the measured position).
        move_limits: :class:`~rcmarm.drive.moves.MoveLimits` of Cartesian moves.
        settle_time: after its trajectory a Cartesian move has this long [s] to come within
            p_eps / θ_eps of its goal, else it ends ``failed``.
        stall_window: a Cartesian move that settles toward its goal fails early when its
            error has not fallen for this long [s] (``stalled``, ``singular``,
            ``no_progress``: the done rule of every arm loop, :class:`rcmarm.sim.loop.ReachRule`).
        realtime: run the loop thread under SCHED_FIFO where the process may (Linux, with
            the privilege; ``arm.realtime_active`` tells): fewer late wake-ups under load.
        servo_step: (m, rad): a ``servo_*`` set-point farther than this from the current
            set-point (a prismatic joint's metres, a revolute joint's radians; a pose's
            position and angle) is refused and the arm holds.
        max_move_duration: a planned move longer than this [s] is refused.
        tracking_tolerance: (m, rad): a joint measured farther than this from its set-point
            is a ``tracking_error`` fault.
        limit_tolerance: (m, rad): a joint measured past its limit by more than this is a
            ``joint_limit`` fault.
        rcm_tolerance: the RCM point measured farther than this [m] from the incision point
            is an ``rcm_drift`` fault (5 mm: the MuJoCo Arm V1.0's Cartesian stage, under
            gravity and its servos, lets the RCM wander 2.8 mm in a 1 cm move).

    Raises:
        ArmDescriptionError: the model has no arm description.
        ConfigurationError: a bad rate, q0, plant or bound; a controller whose Δt is not the
            period.
    """

    def __init__(self, model: Robot | str | None = None, plant: str | Plant = "kinematic",
                 rate: float | None = None, controller: Controller | None = None, *,
                 mode: str = "spherical", q0: ArrayLike | None = None, name: str = "arm",
                 stream_timeout: float = 0.05, move_limits: MoveLimits | None = None,
                 settle_time: float = 2.0, stall_window: float = 0.5,
                 realtime: bool = False,
                 servo_step: tuple[float, float] = (0.01, 0.1),
                 max_move_duration: float = 60.0,
                 tracking_tolerance: tuple[float, float] = (0.01, 0.1),
                 limit_tolerance: tuple[float, float] = (0.002, 0.02),
                 rcm_tolerance: float = 0.005):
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
        for v, what in ((stream_timeout, "stream_timeout"), (settle_time, "settle_time"),
                        (stall_window, "stall_window"),
                        (max_move_duration, "max_move_duration"),
                        (rcm_tolerance, "rcm_tolerance")):
            if not (finite_float(v) or 0.0) > 0:
                raise ConfigurationError(f"{what} must be a positive number, got {v!r}")
        self.robot = robot
        self.name = name
        self.controller = controller
        self.dt = controller.params.dt
        self.rate = 1.0 / self.dt
        self.plant = make_plant(plant)
        # the arm loop: it holds the measured state and the set-point (rcmarm.sim.loop)
        self._armloop = ArmLoop(robot, controller, self.plant)
        self.stream_timeout = float(stream_timeout)
        self.settle_time = float(settle_time)
        self.stall_window = float(stall_window)
        self.max_move_duration = float(max_move_duration)
        self.rcm_tolerance = float(rcm_tolerance)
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
        prismatic = np.array([t == "prismatic" for t in robot.joint_types])
        self._prismatic = prismatic

        def per_joint(pair: tuple[float, float]) -> NDArray[np.float64]:
            return np.where(prismatic, pair[0], pair[1])

        self.servo_step = _pair(servo_step, "servo_step")
        self.tracking_tolerance = _pair(tracking_tolerance, "tracking_tolerance")
        self.limit_tolerance = _pair(limit_tolerance, "limit_tolerance")
        self._servo_step_q = per_joint(self.servo_step)[self._idx]
        self._track_tol = per_joint(self.tracking_tolerance)
        self._limit_tol = per_joint(self.limit_tolerance)
        self._cart = [k for k, i in enumerate(self._idx) if i in arm.cartesian]
        self._frame = controller.frame(robot)
        # what the controller drives to a target (an endoscope arm: the position, the roll)
        self._controls = controller.controls(robot)
        self._q0 = robot.home if q0 is None else robot.check_q(q0)
        if not robot.within_limits(self._q0, 1e-9):
            raise ConfigurationError("q0 is outside the joint limits")
        self.timing = LoopTiming(self.rate)
        self._lock = threading.Lock()
        self._start_lock = threading.Lock()  # one loop, whoever calls start() at once
        self._cmd = _Command("hold")
        # Streamed set-points not yet applied, oldest first: one is applied per period, so two
        # arriving within one period (a client's clock beside the loop's) are both applied,
        # one period apart; at most SERVO_QUEUE wait (never a backlog: the oldest is dropped).
        self._pending: deque[_Command] = deque(maxlen=SERVO_QUEUE)
        self._thread: threading.Thread | None = None
        self._manual = False  # started with thread=False: periods run by step()
        self._stop = threading.Event()
        self._state_name = "DISABLED"
        self._homed = False
        self._plant_dead = False  # the plant raised: the loop stopped (stop() and start())
        self._tick = 0
        self._due = 0.0  # the loop's next period start (time.perf_counter)
        self._period_done = threading.Event()  # set after each period (see quiet())
        self._last_servo_tick = 0  # the period the newest streamed set-point arrived in
        self._armloop.q_des = self._q0.copy()
        self._qd_des = np.zeros(robot.n)
        self._cv_X: NDArray[np.float64] | None = None  # servo_cv's integrated reference
        self._reset_controller = False  # the incision moved (instrument out): reset it
        self._jaw: NDArray[np.float64] | None = None  # the gripper's set-point
        self._effort: NDArray[np.float64] | None = None
        self._last: StepResult | None = None
        #: What put the arm in FAULT ("kind: what was measured"), "" otherwise; the last one
        #: acknowledged by disable() stays in ``last_fault``.
        self.fault = ""
        self.fault_kind = ""
        self.last_fault = ""
        #: Set-points received by the servo_* commands, and those the loop applied (see
        #: stream_stats); streams that timed out, and (last message's period, hold's period)
        #: of the latest.
        self.servo_received = 0
        self.servo_applied = 0
        self.stream_timeouts = 0
        self.last_stream_timeout: tuple[int, int] | None = None
        self.incision_point = np.zeros(3)
        self.jaw = Jaw(self) if self._gripper else None

    # ------------------------------------------------------------------ life cycle
    def start(self, enable: bool = True, thread: bool = True) -> Arm:
        """Start the plant and the control loop (``ENABLED`` unless ``enable=False``).

        ``thread=False``: no background loop; the caller runs the periods with :meth:`step`
        (a deterministic run, faster or slower than real time, e.g. in tests and batch
        studies). Called from several threads at once, one starts the loop and the others
        raise :class:`DriveError`."""
        with self._start_lock:
            if self._thread is not None or self._manual:
                raise DriveError(f"arm {self.name!r} is already started")
            # the plant started and read; the set-point its measured q; the controller reset
            self._armloop.start(self._q0)
            self._effort = self._read_effort()
            self._qd_des = np.zeros(self.robot.n)
            self.incision_point = self._rcm(self._q_des)
            self._cmd = _Command("hold")
            self._state_name = "ENABLED" if enable else "DISABLED"
            # a simulation knows where its joints are; a hardware plant says (``homed``)
            self._homed = bool(getattr(self.plant, "homed", True))
            self._plant_dead = False
            self.fault = self.fault_kind = ""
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

    def quiet(self, guard: float | None = None) -> float:
        """Wait (blocked, without the interpreter lock) while the loop's period is due within
        ``guard`` [s] (default 0.15 periods) or running; return the time [s] left before it
        must be quiet again (``inf`` for an arm without a loop thread).

        A thread that does its Python work only inside these windows (the server, between
        the loop's periods) never holds or asks for the interpreter lock while a period runs:
        the loop is not delayed by the switch interval, whatever that thread's traffic."""
        if self._thread is None or not self._thread.is_alive():
            return math.inf
        g = 0.15 * self.dt if guard is None else guard
        clock = time.perf_counter
        left = self._due - clock() - g
        if left > 0:
            return left
        ev = self._period_done
        tick = self._tick
        ev.clear()
        if self._tick == tick:  # (the loop sets it after each period: no lost wake-up)
            ev.wait(3 * self.dt)  # bounded: a stalled loop does not stall the caller
        return max(self._due - clock() - g, 0.0)

    def stop(self) -> None:
        """Stop the loop (the arm holds its last set-point) and close the plant."""
        with self._start_lock:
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
        """True while the arm's control loop runs (between :meth:`start` and :meth:`stop`)."""
        return self._manual or (self._thread is not None and self._thread.is_alive())

    def step(self, periods: int = 1) -> None:
        """Run ``periods`` control periods now, in the calling thread (an arm started with
        ``thread=False``)."""
        if not self._manual:
            raise DriveError("step() runs an arm started with start(thread=False); this one "
                             + ("runs its own loop" if self._thread else "is not started"))
        for _ in range(int(periods)):
            if self._plant_dead:
                raise self._fault_error()
            try:
                self._period()
            except Exception as e:
                self._plant_fault(e)
                raise

    # ------------------------------------------------------------------ operating state
    def operating_state(self) -> OperatingState:
        """CRTK's operating state: ``(state, is_homed, is_busy, fault)``."""
        return OperatingState(self._state_name, self._homed, self.is_busy(),
                              f"{self.fault_kind}: {self.fault}" if self.fault else "")

    def is_busy(self) -> bool:
        """True while a move (``move_*``, ``home``) runs."""
        h = self._cmd.handle
        return h is not None and h.is_busy()

    @property
    def enabled(self) -> bool:
        """True in the CRTK ``ENABLED`` state (motion commands are accepted)."""
        return self._state_name == "ENABLED"

    @property
    def is_homed(self) -> bool:
        """True once the arm has been homed (:meth:`home`), until :meth:`unhome`."""
        return self._homed

    def state_command(self, command: str) -> MoveHandle | None:
        """CRTK's state command: ``enable``, ``disable``, ``pause``, ``resume``, ``home``
        (returns the move's handle), ``unhome``."""
        if command not in STATE_COMMANDS:
            raise ConfigurationError(f"unknown state command {command!r}; valid: "
                                     f"{', '.join(STATE_COMMANDS)}")
        if command == "home":
            return self.home()
        getattr(self, command)()
        return None

    def enable(self) -> None:
        """``DISABLED`` or ``PAUSED`` → ``ENABLED``: accept motion commands again (the arm
        holds where it is). A fault must be acknowledged first (:meth:`disable`)."""
        self._need_running()
        with self._lock:
            if self._state_name == "FAULT":
                raise ArmFault(f"arm {self.name!r} stopped on a fault ({self.fault_kind}: "
                               f"{self.fault}); disable() acknowledges it, then enable()",
                               self.fault_kind)
            if self._plant_dead:
                raise DriveError(f"arm {self.name!r}: its plant failed ({self.last_fault}); "
                                 "stop() and start() the arm again")
            self._pending.clear()
            self._cmd = _Command("hold")
            self._state_name = "ENABLED"

    def disable(self) -> None:
        """→ ``DISABLED``: hold where the arm is and refuse motion commands
        (:class:`ArmDisabled`) until :meth:`enable`. From ``FAULT`` it acknowledges the fault
        (kept in ``last_fault``)."""
        with self._lock:
            self._end_move_locked("disabled", "the arm was disabled")
            self._pending.clear()
            self._cmd = _Command("hold")
            if self._state_name == "FAULT":
                self.last_fault = f"{self.fault_kind}: {self.fault}"
                self.fault = self.fault_kind = ""
            self._state_name = "DISABLED"

    def pause(self) -> None:
        """``ENABLED`` → ``PAUSED``: the move or stream in force stops (the arm holds its
        set-point) and motion commands are refused until :meth:`resume`."""
        self._need_enabled(homed=False)
        with self._lock:
            self._end_move_locked("cancelled", "the arm was paused")
            self._pending.clear()
            self._cmd = _Command("hold")
            self._state_name = "PAUSED"

    def resume(self) -> None:
        """``PAUSED`` → ``ENABLED``."""
        self._need_running()
        with self._lock:
            if self._state_name != "PAUSED":
                raise ArmNotReady(f"arm {self.name!r} is {self._state_name}, not PAUSED: "
                                  "nothing to resume", self._state_name)
            self._state_name = "ENABLED"

    def home(self, instrument_out: bool = False) -> MoveHandle:
        """A joint move to the arm's home (``robot.home``); the arm is homed when it is done.
        Moving the Cartesian stage with the instrument in is refused unless
        ``instrument_out`` (see :meth:`move_jp`)."""
        target = np.asarray(self.robot.home, dtype=float)[self._idx]
        return self._move_jp(target, instrument_out, homes=True)

    def unhome(self) -> None:
        """Mark the arm not homed: motion commands other than :meth:`home` are refused."""
        self._need_running()
        with self._lock:
            self._end_move_locked("cancelled", "unhome")
            self._pending.clear()
            self._cmd = _Command("hold")
            self._homed = False

    def hold(self) -> None:
        """Stop any move or stream: the arm holds its current set-point."""
        self._need_running()
        with self._lock:
            self._end_move_locked("cancelled", "hold")
            self._pending.clear()
            self._cmd = _Command("hold")

    # ------------------------------------------------------------------ queries
    def measured_js(self) -> JointState:
        """``position, velocity, effort, time`` (CRTK, as the dVRK's client): see
        :class:`JointState`."""
        st = self._state()
        e = self._effort
        return JointState(st.q[self._idx], st.qd[self._idx],
                          np.zeros(0) if e is None else e[self._idx], st.t, self.joint_names)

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

    def measured_jf(self) -> NDArray[np.float64]:
        """Measured joint efforts (m,) [N m, N]: the actuators' generalized forces, where the
        plant measures them (MuJoCo); else :class:`DriveError`."""
        self._state()
        e = self._effort
        if e is None:
            raise DriveError(f"the {self.plant.name} plant measures no joint efforts "
                             "(measured_jf needs a plant with effort(): mujoco)")
        return e[self._idx].copy()

    def measured_cp(self) -> NDArray[np.float64]:
        """The end-effector pose (4, 4, base frame) at the measured configuration."""
        arm = self.robot.arm
        assert arm is not None
        return self.robot.pose(self._state().q, arm.eef_frame)

    def measured_cv(self) -> NDArray[np.float64]:
        """The end effector's twist (6,) ``[v; ω]`` (base frame) at the measured q, q̇."""
        arm = self.robot.arm
        assert arm is not None
        st = self._state()
        return self.robot.jacobian(st.q, arm.eef_frame) @ st.qd

    def setpoint_js(self) -> JointState:
        """The set-point the loop last sent: ``position, velocity, effort (empty), time``."""
        return JointState(self._q_des[self._idx].copy(), self._qd_des[self._idx].copy(),
                          np.zeros(0), self._tick * self.dt, self.joint_names)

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
        return self._rcm(self._state().q)

    def incision_distance(self) -> float:
        """Distance [m] of the instrument line from the incision point (the RCM point when the
        arm started, or where an instrument-out move left it): 0 while the RCM is held."""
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
        """Forget the loop's period statistics (:meth:`timing_stats` starts anew)."""
        self.timing.reset()

    def stream_stats(self) -> dict[str, int]:
        """``servo_*`` set-points ``received`` since the start, ``applied`` by the loop (one
        per period; more than ``SERVO_QUEUE`` waiting: the oldest is dropped), and the
        streams that ``timed_out`` (the arm held where it was)."""
        return {"received": self.servo_received, "applied": self.servo_applied,
                "timed_out": self.stream_timeouts}

    @property
    def last_step(self) -> StepResult | None:
        """The controller's last :class:`~rcmarm.control.StepResult` (Cartesian commands)."""
        return self._last

    # ------------------------------------------------------------------ commands
    def servo_jp(self, q: ArrayLike, instrument_out: bool = False) -> None:
        """Stream a joint set-point (m,): applied at the next period, at most at the joints'
        velocity limits. One farther than ``servo_step`` from the current set-point is
        refused (:class:`TargetRefused`, ``reason="servo_step"``) and the arm holds.
        Cartesian-stage motion that moves the RCM needs ``instrument_out`` (:meth:`move_jp`).
        """
        self._need_enabled()
        target = self._joint_target(q)
        self._check_rcm_move(target, instrument_out)
        d = np.abs(target - self._q_des[self._idx]) - self._servo_step_q
        if (d > 0).any():
            k = int(np.argmax(d))
            self._refuse_servo(f"servo_jp set-point of {self.joint_names[k]} is "
                               f"{d[k] + self._servo_step_q[k]:.4g} from the current set-point, "
                               f"more than the servo step {self._servo_step_q[k]:g}")
        self._set(_Command("servo_jp", target, tick0=self._tick,
                           instrument_out=bool(instrument_out)), servo=True)

    def servo_jr(self, dq: ArrayLike, instrument_out: bool = False) -> None:
        """:meth:`servo_jp` of the current set-point plus ``dq`` (m,)."""
        self.servo_jp(self.setpoint_jp() + self._joint_vector(dq, "servo_jr increment"),
                      instrument_out)

    def servo_jv(self, v: ArrayLike, instrument_out: bool = False) -> None:
        """Stream joint velocities (m,) [rad/s, m/s]: the set-point moves at ``v`` (within
        the joint limits) until the next one, or holds when the stream stops. A velocity
        over ``velocity_limit`` is refused; Cartesian-stage velocities need
        ``instrument_out``."""
        self._need_enabled()
        a = self._joint_vector(v, "servo_jv velocity")
        over = np.abs(a) - self.velocity_limit
        if (over > 0).any():
            k = int(np.argmax(over))
            self._refuse_servo(f"servo_jv velocity of {self.joint_names[k]} is {a[k]:g}, over "
                               f"its limit {self.velocity_limit[k]:g}", "velocity")
        if not instrument_out and self._cart and np.abs(a[self._cart]).max() > 0:
            raise TargetRefused(
                f"servo_jv moves the Cartesian-stage joints "
                f"({', '.join(self.joint_names[k] for k in self._cart)}), which drags the RCM "
                "off the incision; with the instrument out, pass instrument_out=True",
                reason="rcm")
        self._set(_Command("servo_jv", a, tick0=self._tick, instrument_out=bool(instrument_out)),
                  servo=True)

    def servo_cp(self, X: ArrayLike, twist: ArrayLike | None = None) -> None:
        """Stream a pose (4, 4, base frame) of the controller's frame (the end effector in
        ``spherical`` and ``full``): each period the controller steps toward the latest one.

        ``twist`` (6,) ``[v; ω]`` [m/s, rad/s], base frame: the set-point's velocity, fed
        forward so that a moving set-point is tracked without lag. A pose farther than
        ``servo_step`` from the current set-point's is refused (``reason="servo_step"``) and
        the arm holds. A stream that sends nothing for ``stream_timeout`` ends: the arm holds
        where it is.
        """
        self._need_enabled()
        X = self.controller.check_target(self.robot, self._state().q, X)
        ff = None
        if twist is not None:
            ff = np.asarray(twist, dtype=float)
            if ff.shape != (6,) or not np.isfinite(ff).all():
                raise ConfigurationError(f"twist must be 6 finite numbers [v; w], got shape "
                                         f"{ff.shape}")
        X0 = self.robot.pose(self._q_des, self._frame)
        c = self._controls
        dp = math.hypot(*(X[:3, 3] - X0[:3, 3]))
        dth = rotation_angle(X0[:3, :3].T @ X[:3, :3]) if c.orientation else 0.0
        if (c.position and not dp <= self.servo_step[0]) or not dth <= self.servo_step[1]:
            self._refuse_servo(f"servo_cp set-point is {dp * 1e3:.4g} mm and {dth:.3g} rad from "
                               f"the current set-point's pose, more than the servo step "
                               f"({self.servo_step[0] * 1e3:g} mm, {self.servo_step[1]:g} rad)")
        self._set(_Command("servo_cp", X, tick0=self._tick, twist=ff), servo=True)

    def servo_cr(self, dX: ArrayLike, twist: ArrayLike | None = None) -> None:
        """:meth:`servo_cp` of the current set-point's pose moved by ``dX`` (4, 4): its
        translation added, its rotation applied in the base frame (``R = dR R₀``)."""
        self.servo_cp(_compose(self.setpoint_cp(), dX), twist)

    def servo_cv(self, twist: ArrayLike) -> None:
        """Stream a Cartesian velocity (6,) ``[v; ω]`` [m/s, rad/s], base frame, of the
        controller's frame: the reference moves at it from the current set-point's pose
        (fed forward to the controller) until the next one, or holds when the stream
        stops. Over the controller's ``v_max`` / ``w_max``: refused."""
        self._need_enabled()
        tw = np.asarray(twist, dtype=float)
        if tw.shape != (6,) or not np.isfinite(tw).all():
            raise ConfigurationError(f"servo_cv takes 6 finite numbers [v; w], got shape "
                                     f"{tw.shape}")
        prm = self.controller.params
        v, w = math.hypot(*tw[:3]), math.hypot(*tw[3:])
        if v > prm.v_max or w > prm.w_max:
            self._refuse_servo(f"servo_cv twist ({v:.3g} m/s, {w:.3g} rad/s) is over the "
                               f"controller's v_max / w_max ({prm.v_max:g} m/s, "
                               f"{prm.w_max:g} rad/s)", "velocity")
        self._set(_Command("servo_cv", None, tick0=self._tick, twist=tw), servo=True)

    def move_jp(self, q: ArrayLike, instrument_out: bool = False) -> MoveHandle:
        """A jerk-limited move of the arm's joints to ``q`` (m,), within the velocity,
        acceleration and jerk limits (``velocity_limit``, ``acceleration_limit``,
        ``jerk_limit``), every joint arriving together.

        A target that moves the RCM point off the incision (the Cartesian-stage joints with
        the instrument inserted) is refused (:class:`TargetRefused`, ``reason="rcm"``)
        unless ``instrument_out=True``: then the incision point follows the RCM (it is where
        the move leaves it). A move longer than ``max_move_duration`` is refused."""
        return self._move_jp(self._joint_target(q), instrument_out)

    def move_jr(self, dq: ArrayLike, instrument_out: bool = False) -> MoveHandle:
        """:meth:`move_jp` to the current set-point plus ``dq`` (m,)."""
        return self.move_jp(self.setpoint_jp() + self._joint_vector(dq, "move_jr increment"),
                            instrument_out)

    def move_cp(self, X: ArrayLike) -> MoveHandle:
        """A Cartesian move of the controller's frame to ``X`` (4, 4, base frame): the straight
        line and the slerp from the current set-point's pose, time-scaled within
        ``move_limits``; done when within p_eps / θ_eps of ``X`` in what the controller drives
        (``controller.controls(robot)``: on a 4-joint endoscope arm the position and the roll,
        or the position alone).

        The goal is checked first with ``robot.ik`` from the current set-point: one the arm
        cannot reach is refused (:class:`TargetRefused` whose ``reason`` is ``reach``,
        ``insertion_depth``, ``joint_limits`` or ``rcm_clearance``), as is a move longer than
        ``max_move_duration`` (``duration``)."""
        self._need_enabled()
        X = self.controller.check_target(self.robot, self._state().q, X)
        X0 = self.robot.pose(self._q_des, self._frame)
        if math.hypot(*X[:3, 3]) > _FAR:
            raise TargetRefused(f"move_cp goal refused (reach): {math.hypot(*X[:3, 3]):.3g} m "
                                "from the base, beyond any arm's reach", reason="reach")
        self._check_reachable(X)
        mv = CartesianMove(X0, X, self.move_limits)
        self._check_duration(mv.duration, "move_cp")
        return self._start_move("move_cp", X, mv)

    def move_cr(self, dX: ArrayLike) -> MoveHandle:
        """:meth:`move_cp` to the current set-point's pose moved by ``dX`` (4, 4) (see
        :meth:`servo_cr`)."""
        return self.move_cp(_compose(self.setpoint_cp(), dX))

    # ------------------------------------------------------------------ internals
    def _velocity_limits(self) -> NDArray[np.float64]:
        v = np.asarray(self.robot.velocity_limit, dtype=float)[self._idx].copy()
        types = [self.robot.joint_types[i] for i in self._idx]
        for k, (vk, typ) in enumerate(zip(v, types, strict=True)):
            if not (math.isfinite(vk) and vk > 0):
                v[k] = _V_DEFAULT.get(typ, 1.0)
        return v

    def _rcm(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        arm = self.robot.arm
        assert arm is not None
        return self.robot.pose(q, arm.rcm_frame)[:3, 3].copy()

    def _read_effort(self) -> NDArray[np.float64] | None:
        f = getattr(self.plant, "effort", None)
        return None if f is None else np.asarray(f(), dtype=float)

    def _need_running(self) -> None:
        if self._thread is None and not self._manual:
            raise DriveError(f"arm {self.name!r} is not started (arm.start(), or use it in "
                             "a with block)")

    def _fault_error(self) -> ArmFault:
        kind, what = self.fault_kind or "plant", self.fault or self.last_fault
        return ArmFault(f"arm {self.name!r} stopped on a fault ({kind}: {what}); disable() "
                        "acknowledges it, then enable()", kind)

    def _need_enabled(self, homed: bool = True) -> None:
        self._need_running()
        s = self._state_name
        if s == "FAULT":
            raise self._fault_error()
        if s == "DISABLED":
            raise ArmDisabled(f"arm {self.name!r} is disabled: enable() it before sending "
                              "motion commands")
        if s == "PAUSED":
            raise ArmNotReady(f"arm {self.name!r} is paused: resume() it before sending "
                              "motion commands", s)
        if homed and not self._homed:
            raise ArmNotReady(f"arm {self.name!r} is not homed: home() it first",
                              s)

    def _state(self) -> PlantState:
        st = self._meas
        if st is None:
            raise DriveError(f"arm {self.name!r} is not started (arm.start(), or use it in "
                             "a with block)")
        return st

    def _joint_vector(self, q: ArrayLike, what: str) -> NDArray[np.float64]:
        m = len(self._idx)
        try:
            a = np.asarray(q, dtype=float)
        except (TypeError, ValueError):
            raise ConfigurationError(f"{what} must be {m} numbers ({', '.join(self.joint_names)})"
                                     f", got {q!r}") from None
        if a.shape != (m,):
            raise ConfigurationError(f"{what} must have shape ({m},) "
                                     f"({', '.join(self.joint_names)}), got {a.shape}")
        if not np.isfinite(a).all():
            raise ConfigurationError(f"{what} holds NaN or inf")
        return a

    def _joint_target(self, q: ArrayLike) -> NDArray[np.float64]:
        a = self._joint_vector(q, "joint set-point")
        lo, hi = self._lower[self._idx], self._upper[self._idx]
        bad = np.flatnonzero((a < lo - 1e-9) | (a > hi + 1e-9))
        if bad.size:
            k = int(bad[0])
            raise ConfigurationError(f"joint set-point of {self.joint_names[k]} = {a[k]:g} is "
                                     f"outside its limits [{lo[k]:g}, {hi[k]:g}]")
        return np.clip(a, lo, hi)

    def _check_rcm_move(self, target: NDArray[np.float64], instrument_out: bool) -> None:
        """Refuse a joint target whose path moves the RCM point off the incision (checked at
        the end and along the joint-space line to it), unless the instrument is out."""
        if instrument_out or not self._cart:
            return
        q0 = self._q_des
        q1 = q0.copy()
        q1[self._idx] = target
        if np.array_equal(q1[self._idx][self._cart], q0[self._idx][self._cart]):
            return  # the Cartesian stage stays: the RCM too
        worst = 0.0
        for s in (0.25, 0.5, 0.75, 1.0):
            d = math.dist(self._rcm(q0 + s * (q1 - q0)).tolist(), self.incision_point.tolist())
            worst = max(worst, d)
        if worst > self.rcm_tolerance:
            moving = [self.joint_names[k] for k in self._cart if q1[self._idx][k] !=
                      q0[self._idx][k]]
            raise TargetRefused(
                f"joint target refused: it moves the Cartesian-stage joints "
                f"({', '.join(moving)}), which takes the RCM {worst * 1e3:.3g} mm off the "
                f"incision (tolerance {self.rcm_tolerance * 1e3:g} mm) with the instrument "
                "inserted; retract the instrument and pass instrument_out=True",
                reason="rcm", distance=worst)

    def _check_reachable(self, X: NDArray[np.float64]) -> None:
        """Refuse a move_cp goal the arm cannot reach (robot.ik from the set-point)."""
        mode = self.controller.name
        prm = self.controller.params
        if mode not in IK_MODES or not isinstance(prm, ResolvedRatesParams):
            return  # a controller ik does not model: it decides by itself
        r = self.robot.ik(X, self._q_des, mode=mode, params=prm, restarts=8)
        if r.converged:
            return
        arm = self.robot.arm
        assert arm is not None
        ins = self.robot.actuated_joint_names[arm.insertion]
        d = math.dist(X[:3, 3].tolist(), self.incision_point.tolist())
        why = {"joint_limits": "joint_limits", "unreachable": "reach", "stalled": "reach"}
        reason = why.get(r.status, "reach")
        detail = ""
        if ins in r.blocked:
            qi = float(r.q[arm.insertion])
            lo, hi = self._lower[arm.insertion], self._upper[arm.insertion]
            if hi - qi < qi - lo:
                reason, detail = "reach", f"the insertion {ins} at its maximum {hi:g} m"
            else:
                reason = "insertion_depth"
                detail = (f"the insertion {ins} at its least depth (min_insertion_depth "
                          f"{prm.min_insertion_depth * 1e3:g} mm past the RCM)")
        elif r.blocked:
            detail = f"joints at their limits: {', '.join(r.blocked)}"
        raise TargetRefused(
            f"move_cp goal refused ({reason}): robot.ik from the set-point ends "
            f"{r.position_error * 1e3:.4g} mm and {r.orientation_error:.3g} rad from it "
            f"({r.status}{'; ' + detail if detail else ''}); the goal is {d * 1e3:.4g} mm "
            "from the incision point", reason=reason, distance=r.position_error)

    def _check_duration(self, duration: float, kind: str) -> None:
        if not duration <= self.max_move_duration:
            raise TargetRefused(f"{kind} refused (duration): it would take {duration:.4g} s, "
                                f"more than max_move_duration {self.max_move_duration:g} s",
                                reason="duration")

    def _refuse_servo(self, message: str, reason: str = "servo_step") -> None:
        """Refuse a streamed set-point: the stream ends and the arm holds its set-point."""
        with self._lock:
            if self._cmd.kind in _STREAMS:
                self._pending.clear()
                self._cmd = _Command("hold")
        raise TargetRefused(message + "; the arm holds", reason=reason)

    def _set(self, cmd: _Command, servo: bool = False) -> None:
        self._need_enabled()
        with self._lock:
            old = self._cmd
            self.servo_received += servo
            if servo:
                self._last_servo_tick = self._tick
            if servo and old.kind == cmd.kind:  # the same stream: queued for the next periods
                self._pending.append(cmd)  # (a full queue drops its oldest)
                return
            self._end_move_locked("superseded", f"superseded by {cmd.kind}")
            self._pending.clear()
            self._cmd = cmd

    def _move_jp(self, target: NDArray[np.float64], instrument_out: bool,
                 homes: bool = False) -> MoveHandle:
        self._need_enabled(homed=not homes)
        self._check_rcm_move(target, instrument_out)
        start = self._q_des[self._idx]
        mv = JointMove(start, target, self.velocity_limit, self.acceleration_limit,
                       self.jerk_limit)
        self._check_duration(mv.duration, "home" if homes else "move_jp")
        return self._start_move("home" if homes else "move_jp", target, mv,
                                instrument_out=bool(instrument_out), homes=homes)

    def _start_move(self, kind: str, target, mv, instrument_out: bool = False,
                    homes: bool = False) -> MoveHandle:
        h = MoveHandle(kind, mv.duration, cancel_fn=self._cancel)
        with self._lock:
            self._end_move_locked("superseded", f"superseded by {kind}")
            self._pending.clear()
            self._cmd = _Command("move_jp" if kind == "home" else kind, target,
                                 tick0=self._tick, move=mv, handle=h,
                                 instrument_out=instrument_out, homes=homes)
        return h

    def _cancel(self, h: MoveHandle) -> None:
        with self._lock:
            if self._cmd.handle is h:
                self._cmd = _Command("hold", instrument_out=self._cmd.instrument_out)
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
            self._due = nxt  # this period's start: other threads keep off the GIL around it
            t0 = clock()
            try:
                self._period()
            except Exception as e:  # noqa: BLE001 - the loop never dies silently: it faults
                self._plant_fault(e)
                return
            t1 = clock()
            nxt += period
            overrun = t1 > nxt
            if last is not None:
                timing.add(t0 - last, t1 - t0, overrun)
            last = t0
            self._due = nxt
            if overrun:
                if t1 > nxt + period:  # more than a period late: do not try to catch up
                    nxt = self._due = t1
                self._period_done.set()
                continue
            self._period_done.set()  # a window for the threads waiting in quiet()
            delay = nxt - clock()
            if delay > 0:
                time.sleep(delay)

    def _plant_fault(self, e: Exception) -> None:
        """An exception in a period (the plant's): FAULT, and the loop stops."""
        self._plant_dead = True
        self._fault("plant", f"{type(e).__name__}: {e}")
        try:  # stop where it is, if the plant still listens
            st = self._meas
            if st is not None:
                self.plant.write(self._q_des, np.zeros_like(self._q_des))
        except Exception:  # noqa: BLE001, S110 - it failed already; the fault says so
            pass

    def _fault(self, kind: str, message: str) -> None:
        """Enter FAULT: the move fails naming the fault, the set-point becomes the measured
        position (the arm stops where it is), motion commands are refused."""
        with self._lock:
            self.fault, self.fault_kind = message, kind
            self._state_name = "FAULT"
            self._end_move_locked("failed", f"fault ({kind}): {message}")
            self._pending.clear()
            self._cmd = _Command("hold")
            st = self._meas
            if st is not None:
                q = np.clip(np.asarray(st.q, dtype=float), self._lower, self._upper)
                qd = self._q_des.copy()
                qd[self._idx] = q[self._idx]
                self._q_des = qd
                self._qd_des = np.zeros_like(qd)

    def _monitor(self, st: PlantState, cmd: _Command) -> bool:
        """The fault checks of a period on the measured state; True if one tripped."""
        q = st.q
        pf = getattr(self.plant, "fault", "")
        if pf:
            self._fault("plant", f"the plant reports a fault: {pf}")
            return True
        past = np.maximum(self._lower - q, q - self._upper) - self._limit_tol
        if (past > 0).any():
            i = int(np.argmax(past))
            self._fault("joint_limit", f"joint {self.robot.actuated_joint_names[i]} measured at "
                        f"{q[i]:.6g}, past its limits [{self._lower[i]:g}, {self._upper[i]:g}] "
                        f"by more than {self._limit_tol[i]:g}")
            return True
        err = np.abs(q - self._q_des) - self._track_tol
        if (err > 0).any():
            i = int(np.argmax(err))
            self._fault("tracking_error", f"joint {self.robot.actuated_joint_names[i]} "
                        f"measured {abs(q[i] - self._q_des[i]):.4g} from its set-point, more "
                        f"than the tracking tolerance {self._track_tol[i]:g}")
            return True
        p = self._rcm(q)
        if cmd.instrument_out:  # the caller took the instrument out: the incision follows
            if not np.array_equal(p, self.incision_point):
                self.incision_point = p
                self._reset_controller = True
            return False
        d = math.dist(p.tolist(), self.incision_point.tolist())
        if d > self.rcm_tolerance:
            self._fault("rcm_drift", f"the RCM point measured {d * 1e3:.4g} mm from the "
                        f"incision, more than the tolerance {self.rcm_tolerance * 1e3:g} mm")
            return True
        return False

    def _period(self) -> None:
        """One control period: read, check, command, write, advance."""
        robot = self.robot
        st = self._armloop.measure()
        q = st.q
        if self._state_name != "FAULT":
            self._monitor(st, self._cmd)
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
            if kind in _STREAMS and (self._tick - self._last_servo_tick) * self.dt > \
                    self.stream_timeout:
                # the stream stopped: hold where the arm IS, not where the stream pointed
                self._cmd = cmd = _Command("hold", instrument_out=cmd.instrument_out)
                self._pending.clear()
                kind = "hold"
                self.stream_timeouts += 1
                self.last_stream_timeout = (self._last_servo_tick, self._tick)
                qn[self._idx] = np.clip(q[self._idx], self._lower[self._idx],
                                        self._upper[self._idx])
        if self._reset_controller and kind != "hold":
            self._reset_controller = False
            self.controller.reset(robot, q_des)
        twist = cmd.twist
        if kind in _STREAMS and fresh:
            self.servo_applied += 1
        idx = self._idx
        if kind == "servo_jp":
            assert cmd.target is not None
            dq = np.clip(cmd.target - q_des[idx], -self.velocity_limit * self.dt,
                         self.velocity_limit * self.dt)
            qn[idx] = q_des[idx] + dq
        elif kind == "servo_jv":
            assert cmd.target is not None
            qn[idx] = np.clip(q_des[idx] + cmd.target * self.dt, self._lower[idx],
                              self._upper[idx])
        elif kind == "servo_cp":
            self._cartesian(cmd.target, twist, qn)
        elif kind == "servo_cv":
            assert twist is not None
            Xr = self._cv_X if self._cv_X is not None else robot.pose(q_des, self._frame)
            X = Xr.copy()
            X[:3, 3] += twist[:3] * self.dt
            X[:3, :3] = exp_so3(twist[3:] * self.dt) @ Xr[:3, :3]
            # the reference does not run away from an arm that cannot follow (a limit)
            Xq = robot.pose(q, self._frame)
            if math.dist(X[:3, 3].tolist(), Xq[:3, 3].tolist()) <= self.servo_step[0]:
                Xr = X
            self._cv_X = Xr
            self._cartesian(Xr, twist, qn)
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
            r = self._cartesian(X, twist, qn)
            if t >= mv.duration:  # settling on the goal: the done rule of every arm loop
                if cmd.rule is None:
                    cmd.rule = ReachRule(self.controller.params, self._controls,
                                         self.stall_window,
                                         int(math.ceil(self.settle_time / self.dt - 1e-9)),
                                         self.settle_time)
                    cmd.settle0 = self._tick
                verdict = cmd.rule.check(self._tick - cmd.settle0, r)
                if verdict == "converged":
                    self._finish(cmd, "done")
                elif verdict == "max_time":
                    self._finish(cmd, "failed", f"not within p_eps / theta_eps of the goal "
                                 f"{self.settle_time:g} s after the trajectory "
                                 f"({r.position_error:.3g} m, {r.orientation_error:.3g} rad; "
                                 f"last step {r.status})")
                elif verdict is not None:
                    self._finish(cmd, "failed", f"{verdict}: {cmd.rule.reason} after the "
                                 f"trajectory ({r.position_error:.3g} m, "
                                 f"{r.orientation_error:.3g} rad from the goal)")
        if kind != "servo_cv":
            self._cv_X = None
        if self._gripper and self._jaw is not None:
            qn = gripper_step(robot, qn, self._jaw, self.dt)
        qd = (qn - q_des) / self.dt
        self._armloop.write(qn, qd)  # the set-point in force: qn
        self._armloop.advance()
        if self._effort is not None:
            self._effort = self._read_effort()
        self._qd_des = qd
        self._tick += 1

    def _cartesian(self, X, twist, qn) -> StepResult:
        """The controller's step toward ``X`` from the measured ``q``, integrated into the
        set-point ``qn`` (in place): q_des + (q_next − q), within the limits."""
        r = self._armloop.control(X, twist)  # at the measured q
        self._last = r
        qn[:] = self._armloop.setpoint(r.q)
        return r

    def _finish(self, cmd: _Command, status: str, reason: str = "") -> None:
        with self._lock:
            if status == "done" and cmd.homes:
                self._homed = True
            if cmd.handle is not None:
                cmd.handle._finish(status, reason)
            if self._cmd is cmd:
                self._cmd = _Command("hold", instrument_out=cmd.instrument_out)

    @property
    def _q_des(self) -> NDArray[np.float64]:
        """The set-point in force (n,): the arm loop's."""
        return self._armloop.q_des

    @_q_des.setter
    def _q_des(self, q: NDArray[np.float64]) -> None:
        self._armloop.q_des = q

    @property
    def _meas(self) -> PlantState | None:
        """The state measured last (None before the start): the arm loop's."""
        return self._armloop.state

    def __repr__(self) -> str:
        state = ("running" if self.running else "stopped") + f", {self._state_name}"
        return (f"Arm({self.name!r}, {self.robot.name}, {self.plant.name} plant, "
                f"{self.rate:g} Hz, {self.controller.name}, {state})")


def _compose(X0: NDArray[np.float64], dX: ArrayLike) -> NDArray[np.float64]:
    """``X0`` moved by the increment ``dX`` (4, 4): p = p₀ + dp, R = dR R₀ (base frame)."""
    D = validate_pose(dX)
    X = np.eye(4)
    X[:3, 3] = X0[:3, 3] + D[:3, 3]
    X[:3, :3] = D[:3, :3] @ X0[:3, :3]
    return X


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
        """Measured jaw joint positions (k,) [rad]."""
        return self._arm._state().q[self._arm._gripper]

    def setpoint_jp(self) -> NDArray[np.float64]:
        """The jaw's current set-point (k,) [rad] (a copy)."""
        return self._arm._q_des[self._arm._gripper].copy()

    def _target(self, v: float | ArrayLike) -> NDArray[np.float64]:
        a = self._arm
        a._need_enabled()
        g = len(a._gripper)
        try:
            arr = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.shape not in ((), (g,)):
            raise ConfigurationError(
                f"jaw set-point must be a number or {g} number(s) "
                f"({', '.join(self.joint_names)}), got {v!r}")
        if not np.isfinite(arr).all():
            raise ConfigurationError("jaw set-point holds NaN or inf")
        # gripper_step checks the value against the limits (ControlError) before anything
        gripper_step(a.robot, a._q_des, arr, a.dt)
        return np.broadcast_to(arr, (g,)).copy()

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
