"""The arm loop: one component reads the plant, steps the controller, writes the set-point
and advances; one rule says when a reach is done (docs/architecture.md, "The arm loop").

Every place rcmarm moves an arm runs on :class:`ArmLoop`: :func:`rcmarm.sim.simulate` (stepped
as fast as it computes), :func:`rcmarm.scene.simulate_scene` (one loop per arm, stepped
together), the viewer's control thread (paced at its control rate) and :class:`rcmarm.Arm`
(paced by its wall clock; its CRTK commands choose the set-point, the loop reads, writes and
advances). Simulation is a plant setting (:mod:`rcmarm.sim.plant`): the plant is the only
thing that moves q, a kinematic one (q follows the set-point, or a first-order servo), MuJoCo,
or a hardware driver.

One period::

    state = plant.read()                    # measured q (the loop keeps it: loop.q)
    st = controller.step(robot, q, X)       # loop.control(X)
    q_des = q_des + (st.q - q), clipped     # loop.setpoint(st.q): the command stream
    plant.write(q_des, st.qd)               #   integrated from the rates at the measured q
    plant.advance(dt)                       # loop.apply(st) does these three

:func:`reach_done` (:class:`ReachRule`) is the one rule that ends a reach toward a pose:
``converged`` when the controller says so **and** the controlled errors are within p_eps /
θ_eps, ``stalled`` / ``singular`` / ``no_progress`` when the error has not fallen by 0.1 %
over ``stall_window``, ``max_time`` when the time is up. ``simulate`` reports its status, a
scene run per arm, the viewer shows it, and ``Arm.move_cp`` ends ``done`` on ``converged``
and ``failed`` (naming the status) on any other.

Several arms on one plant (one physics model holding every arm of a scene): each arm has its
loop and its view of the plant; a plant view names the plant that runs them all in its
``group`` attribute (default: the plant itself). A scene writes every arm's set-point
(:meth:`ArmLoop.write`), then :func:`advance_all` advances each group once and every loop
reads its arm.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..control.controller import Controller, Controls, StepResult
from ..control.gripper import gripper_step
from ..control.params import ResolvedRatesParams
from .plant import Plant, PlantState

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["ArmLoop", "ReachRule", "REACH_STATUSES", "reach_done", "within_tolerances",
           "tolerances_text", "advance_all"]

#: How a reach ends (:class:`ReachRule`): ``converged`` (within p_eps / θ_eps), ``stalled``
#: (joints at their position limits block the way), ``singular`` (no progress near a
#: singularity), ``no_progress``, ``max_time``. The callers add their own: ``refused`` (a
#: target refused before anything moved), ``plant_error``, ``completed`` (a trajectory).
REACH_STATUSES = ("converged", "stalled", "singular", "no_progress", "blocked_by_region",
                  "max_time")
#: The task types whose active rows make a reach without progress ``blocked_by_region``.
REGION_PREFIXES = ("forbidden_", "guidance_", "workspace_")


def within_tolerances(st: StepResult, params: ResolvedRatesParams, controls: Controls) -> bool:
    """The converged test of the done rule: the step's status is ``converged`` and each
    controlled error is within its tolerance (``position_error <= p_eps``,
    ``orientation_error <= theta_eps``). A step that says converged outside them is not."""
    return (st.status == "converged"
            and (not controls.position or st.position_error <= params.p_eps)
            and (not controls.orientation or st.orientation_error <= params.theta_eps))


def tolerances_text(c: Controls) -> str:
    """The tolerances a reach with these controls is held to, for messages."""
    return ("p_eps and theta_eps" if c.position and c.orientation else
            "p_eps" if c.position else "theta_eps")


class ReachRule:
    """When a reach toward one pose is done: the one rule of every arm loop.

    Call :meth:`check` with every step's result (at step index ``k``, before the step's
    command is applied); it returns None while the reach goes on, else the status (one of
    :data:`REACH_STATUSES`) with :attr:`status` and :attr:`reason` set:

    - ``converged``: :func:`within_tolerances` (checked first, at every step);
    - no progress: the error in units of the tolerances, ``|p_e|/p_eps·[position] +
      θ/θ_eps·[orientation]``, has not fallen by 0.1 % for ``stall_window`` [s]:
      ``singular`` if the smallest σ_min in that window is below ``params.sigma_singular``
      (or joints are blocked and the reach passed below it), else ``stalled`` if a step in
      the window had joints at a position limit blocking the commanded direction
      (``StepResult.blocked``, or a step status ``stalled``), naming them; before that,
      ``blocked_by_region`` if the rows of a safety region (a ``forbidden_*``,
      ``guidance_*`` or ``workspace_*`` task) were active in that window, naming it (the
      target is behind the region); else ``no_progress``. Steps only slowed by the velocity
      limits never stall a reach;
    - ``max_time``: step ``k`` is ``steps_max`` (None: no time limit here).

    Args:
        params: the controller's parameters (dt, p_eps, theta_eps, sigma_singular).
        controls: what the controller drives (:meth:`Controller.controls`).
        stall_window: [s], > 0.
        steps_max: the step index at which time is up, or None.
        time_limit: the time limit [s] the ``max_time`` reason names (default
            ``steps_max · dt``).
    """

    __slots__ = ("params", "controls", "stall_window", "window", "steps_max", "status",
                 "reason", "time_limit", "_p", "_o", "_cp", "_co", "_p_eps", "_theta_eps",
                 "_best", "_best_k", "_blocked", "_stalled", "_sigma", "_reach_sigma", "_regions")

    def __init__(self, params: ResolvedRatesParams, controls: Controls,
                 stall_window: float = 0.5, steps_max: int | None = None,
                 time_limit: float | None = None):
        self.params, self.controls = params, controls
        self.stall_window = float(stall_window)
        self.window = max(1, int(round(min(stall_window / params.dt, 2e8))))
        self.steps_max = steps_max
        self.time_limit = (time_limit if time_limit is not None or steps_max is None
                           else steps_max * params.dt)
        # the error's weights: 1/p_eps on the position if controlled, 1/theta_eps likewise
        self._p = controls.position / params.p_eps
        self._o = controls.orientation / params.theta_eps
        self._cp, self._co = bool(controls.position), bool(controls.orientation)
        self._p_eps, self._theta_eps = params.p_eps, params.theta_eps
        self.status = ""
        self.reason = ""
        self.begin(0)

    def begin(self, k: int) -> None:
        """A new reach starts at step ``k`` (a waypoint reached, a new target)."""
        self._best, self._best_k = math.inf, k
        self._blocked: dict[str, None] = {}
        self._regions: dict[str, None] = {}  # the safety regions whose rows were active
        self._stalled = False
        self._sigma = math.inf  # the smallest σ_min since the last progress
        self._reach_sigma = math.inf  # ... since the reach began
        self.status, self.reason = "", ""

    def check(self, k: int, st: StepResult) -> str | None:
        """The verdict after step ``k``'s result ``st``: None (go on) or the status."""
        pe, oe = st.position_error, st.orientation_error
        if (st.status == "converged" and (not self._cp or pe <= self._p_eps)
                and (not self._co or oe <= self._theta_eps)):  # within_tolerances, inline
            c = self.controls
            self.status = "converged"
            self.reason = f"target reached: {c.text} within {tolerances_text(c)}"
            return "converged"
        err = pe * self._p + oe * self._o
        sigma = st.sigma_min
        if sigma < self._reach_sigma:
            self._reach_sigma = sigma
        if err < 0.999 * self._best:
            self._best, self._best_k = err, k
            self._blocked, self._stalled, self._sigma = {}, False, math.inf
            self._regions = {}
        else:
            if st.blocked:
                self._blocked.update(dict.fromkeys(st.blocked))
            for r in st.tasks:
                if r.rank > 0 and r.type.startswith(REGION_PREFIXES):
                    self._regions[r.name] = None
            self._stalled = self._stalled or st.status == "stalled"
            if sigma < self._sigma:
                self._sigma = sigma
        if k - self._best_k >= self.window:
            self.status, self.reason = _no_progress(st, self.params, self.stall_window,
                                                    self._blocked, self._stalled, self._sigma,
                                                    self._reach_sigma, self._regions)
            return self.status
        if self.steps_max is not None and k >= self.steps_max:
            self.status = "max_time"
            self.reason = f"time limit {self.time_limit:g} s reached"
            return "max_time"
        return None


def reach_done(steps: Sequence[StepResult], params: ResolvedRatesParams,
               controls: Controls | None = None, stall_window: float = 0.5,
               steps_max: int | None = None) -> tuple[str, str, int] | None:
    """The done rule (:class:`ReachRule`) over a reach's step results, in order: ``(status,
    reason, k)`` of the first step ``k`` that ends it, or None if none does."""
    rule = ReachRule(params, controls or Controls(), stall_window, steps_max)
    for k, st in enumerate(steps):
        if rule.check(k, st) is not None:
            return rule.status, rule.reason, k
    return None


def _no_progress(st: StepResult, prm: ResolvedRatesParams, stall_window: float,
                 blocked: dict[str, None], stalled: bool, sigma: float,
                 reach_sigma: float = math.inf,
                 regions: dict[str, None] | None = None) -> tuple[str, str]:
    """The status and reason of a reach that made no progress for ``stall_window``: ``sigma``
    the smallest σ_min in that window, ``reach_sigma`` since the reach began, ``regions``
    the safety regions whose rows were active in it."""
    head = f"no progress for {stall_window:g} s"
    if st.status == "converged":  # the controller stopped outside the tolerances
        head += (f" (the controller stopped {st.position_error:.3g} m / "
                 f"{st.orientation_error:.3g} rad from the target, outside p_eps "
                 f"{prm.p_eps:g} m / theta_eps {prm.theta_eps:g} rad)")
    # Near a singularity first, whatever the solver: a pseudo-inverse that blows up there
    # drives joints into their limits, and "blocked by" them would send the user to the
    # limits instead of the singularity (the joints are still named).
    if sigma < prm.sigma_singular:
        also = f"; at a position limit meanwhile: {', '.join(blocked)}" if blocked else ""
        return "singular", (f"{head} near a singularity (sigma_min {sigma:.3g} < "
                            f"sigma_singular {prm.sigma_singular:g}){also}")
    if (blocked or stalled) and reach_sigma < prm.sigma_singular:
        names = ", ".join(blocked) or "joints"
        return "singular", (f"{head}: the reach passed near a singularity (sigma_min "
                            f"{reach_sigma:.3g} < sigma_singular {prm.sigma_singular:g}), and "
                            f"the rates it called for drove {names} into their position limits")
    if regions:  # held back at a region: the target is behind it (docs/safety.md)
        also = f"; at a position limit meanwhile: {', '.join(blocked)}" if blocked else ""
        return "blocked_by_region", (f"{head}: blocked by the region {', '.join(regions)} "
                                     f"(its rows held the body back){also}")
    if blocked or stalled:
        names = ", ".join(blocked) or "joints at their position limits"
        return "stalled", f"{head}: blocked by {names}"
    return "no_progress", head


class ArmLoop:
    """One arm's loop: read the plant, step the controller, write the set-point, advance.

    The loop holds the measured q (:attr:`q`, and the whole :attr:`state` unless
    ``state=False``) and the set-point in force (:attr:`q_des`, within the joint limits). It
    never moves q itself: q is what the plant measures after :meth:`advance`.

    Args:
        robot: the arm (with an arm description).
        controller: its controller; ``controller.params.dt`` is the period.
        plant: the plant (a :class:`~rcmarm.sim.plant.Plant`, started by :meth:`start`).
        state: keep the plant's whole state after each period (:attr:`state`: t, q, q̇; a
            driven arm reports q̇). False: q only, through :meth:`Plant.servo` (a
            simulation's fast path: the kinematic plant fuses write, advance and read).
        jaw: a gripper command (:func:`rcmarm.control.gripper_step`) applied by
            :meth:`apply` (None: the gripper joints stay where they are).
    """

    def __init__(self, robot: Robot, controller: Controller, plant: Plant, *,
                 state: bool = True, jaw: float | ArrayLike | None = None):
        self.robot, self.controller, self.plant = robot, controller, plant
        self.dt = float(controller.params.dt)
        self.keep_state = bool(state)
        self.jaw = jaw
        self.lower, self.upper = np.asarray(robot.lower), np.asarray(robot.upper)
        self.q: NDArray[np.float64] = np.zeros(robot.n)
        self.q_des: NDArray[np.float64] = np.zeros(robot.n)
        self.state: PlantState | None = None
        self.exact = bool(getattr(plant, "exact", False))
        self.k = 0  # periods advanced since start

    @property
    def group(self) -> object:
        """What :func:`advance_all` advances once for every arm it runs: the plant's
        ``group`` (a plant shared by several arms), else the plant."""
        return getattr(self.plant, "group", self.plant)

    def start(self, q0: ArrayLike, setpoint: ArrayLike | None = None,
              reset: bool = True) -> NDArray[np.float64]:
        """Start the plant at ``q0`` (n,), read it, take ``setpoint`` (default: the measured
        q, clipped into the limits) as the set-point in force, and reset the controller there
        (``reset``). Returns the measured q."""
        self.plant.start(self.robot, q0)
        self.exact = bool(getattr(self.plant, "exact", False))
        self.sense()
        sp = self.q if setpoint is None else setpoint
        self.q_des = np.clip(np.array(sp, dtype=float), self.lower, self.upper)
        if reset:
            self.controller.reset(self.robot, self.q_des)
        self.k = 0
        return self.q

    def sense(self) -> NDArray[np.float64]:
        """Read the plant: the measured q (n,) (and :attr:`state`)."""
        st = self.state = self.plant.read()
        self.q = st.q
        return self.q

    def control(self, X: NDArray[np.float64], feedforward: ArrayLike | None = None
                ) -> StepResult:
        """The controller's step toward the pose ``X`` (4×4, the driven frame's, base frame)
        from the measured q (with the reference's velocity ``feedforward`` if given)."""
        if feedforward is None:
            return self.controller.step(self.robot, self.q, X)
        return self.controller.step(self.robot, self.q, X, feedforward=feedforward)

    def setpoint(self, q_next: NDArray[np.float64]) -> NDArray[np.float64]:
        """The set-point of a step that computed ``q_next`` from the measured q: the command
        stream integrated, ``q_des + (q_next − q)``, within the joint limits (eq. 23: the
        rates computed at the measured q move the set-point, not the measured q). When the
        plant measures the set-point itself (``plant.exact``: the kinematic plant without a
        servo, where q_des = q), that is ``q_next`` (the controller keeps it within the
        limits)."""
        if self.exact:
            return q_next
        return np.clip(self.q_des + (q_next - self.q), self.lower, self.upper)

    def write(self, q_des: NDArray[np.float64], qd_des: NDArray[np.float64]) -> None:
        """Write the set-point of this period (n,) within the limits, and the feed-forward
        rates (n,), to the plant; it is the one in force (:attr:`q_des`)."""
        self.plant.write(q_des, qd_des)
        self.q_des = q_des

    def measure(self) -> PlantState:
        """The measured state a period starts from: read now from a ``paced`` plant (it
        moves by itself; and at the first period), else the state read after the last
        advance."""
        if self.plant.paced or self.state is None:
            self.sense()
        assert self.state is not None
        return self.state

    def advance(self) -> NDArray[np.float64]:
        """Let the period pass: a simulated plant runs dt and is read; a ``paced`` one runs by
        itself and is read when the next period starts (:meth:`measure`). Returns the
        measured q."""
        self.k += 1
        if self.plant.paced:
            return self.q
        self.plant.advance(self.dt)
        return self.sense()

    def servo(self, q_des: NDArray[np.float64], qd_des: NDArray[np.float64]
              ) -> NDArray[np.float64]:
        """:meth:`write` and :meth:`advance`: one period of an arm on a plant of its own
        (``state=False``: :meth:`Plant.servo`, q only). Returns the measured q."""
        if self.keep_state:
            self.write(q_des, qd_des)
            return self.advance()
        self.q_des = q_des
        self.q = self.plant.servo(q_des, qd_des, self.dt)
        self.k += 1
        return self.q

    def apply(self, st: StepResult) -> NDArray[np.float64]:
        """The rest of the period of a controller step ``st`` (from :meth:`control`): the
        gripper's own command (:attr:`jaw`), the integrated set-point (:meth:`setpoint`), the
        plant written and advanced (:meth:`servo`). Returns the measured q."""
        q_next = st.q
        if self.jaw is not None:
            q_next = st.q = gripper_step(self.robot, q_next, self.jaw, self.dt)
        if not self.exact:  # setpoint(), inline: this is every simulated step
            q_next = np.clip(self.q_des + (q_next - self.q), self.lower, self.upper)
        if self.keep_state:
            self.write(q_next, st.qd)
            return self.advance()
        self.q_des = q_next
        q = self.q = self.plant.servo(q_next, st.qd, self.dt)
        self.k += 1
        return q

    def step(self, X: NDArray[np.float64], feedforward: ArrayLike | None = None
             ) -> StepResult:
        """A whole period toward ``X``: :meth:`control`, then :meth:`apply`."""
        st = self.control(X, feedforward)
        self.apply(st)
        return st


def advance_all(loops: Sequence[ArmLoop]) -> None:
    """Let one period pass for arms whose set-points are written (:meth:`ArmLoop.write`):
    each plant group (:attr:`ArmLoop.group`: one physics model holding several arms counts
    once) advances once, then every loop reads its arm."""
    seen: set[int] = set()
    for lp in loops:
        g = lp.group
        if id(g) not in seen:
            seen.add(id(g))
            if not lp.plant.paced:
                g.advance(lp.dt)  # type: ignore[attr-defined]
    for lp in loops:
        lp.k += 1
        lp.sense()
