"""Plants: the arm a control loop drives — a simulation or a hardware driver.

A :class:`Plant` is what sits under :class:`rcmarm.Arm`'s control loop (and under
``simulate(..., plant=...)``). Every control period the loop does::

    state = plant.read()               # measured t, q (n,), q̇ (n,)
    q_des, qd_des = controller(state)  # the set-point of this period
    plant.write(q_des, qd_des)         # the servo command
    plant.advance(dt)                  # simulated plants run dt of time; hardware: nothing

q is the actuated joint vector in tree order (``robot.actuated_joint_names``), SI units
[rad, m]. A hardware driver implements the four methods (``advance`` is a no-op there: the
loop's clock paces it; ``paced = True`` says so) and plugs in without touching the rest.
"""

from __future__ import annotations

import importlib
import math
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..control.params import finite_float
from ..exceptions import ConfigurationError, InvalidArgumentError

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["Plant", "PlantState", "KinematicPlant", "make_plant", "PLANTS", "PLANT_REGISTRY",
           "plant_names", "register_plant"]


class PlantState(NamedTuple):
    """What a plant measures: time ``t`` [s] (the plant's clock), joint positions ``q`` (n,)
    [rad, m] and velocities ``qd`` (n,) [rad/s, m/s]."""

    t: float
    q: NDArray[np.float64]
    qd: NDArray[np.float64]


class Plant(ABC):
    """The contract between a control loop and the arm it drives.

    Attributes:
        paced: True for a plant that runs in real time by itself (hardware): the loop must
            not call :meth:`advance` to make time pass. False for simulations (the loop's
            clock, or a batch run, decides when time passes).
        name: a short label (``kinematic``, ``mujoco``...).
        exact: True for a plant whose measured q is, after each period, exactly the
            set-point written (the kinematic plant without a servo): the arm loop's
            set-point is then the controller's next q itself (:meth:`ArmLoop.setpoint
            <rcmarm.sim.loop.ArmLoop.setpoint>`).
    """

    paced: bool = False
    name: str = ""
    exact: bool = False

    @abstractmethod
    def start(self, robot: Robot, q0: ArrayLike) -> None:
        """Bind to ``robot`` and start at ``q0`` (n,): a simulation places the arm there; a
        hardware driver connects and may ignore ``q0`` (its :meth:`read` tells)."""

    @abstractmethod
    def read(self) -> PlantState:
        """The measured state now (copies: the caller may keep them)."""

    @abstractmethod
    def write(self, q_des: NDArray[np.float64], qd_des: NDArray[np.float64]) -> None:
        """The servo set-point of this period: positions ``q_des`` (n,) within the joint
        limits and the velocity feed-forward ``qd_des`` (n,)."""

    def advance(self, dt: float) -> None:  # noqa: B027 - a paced plant does nothing here
        """Run ``dt`` [s] of simulated time under the last set-point (simulations)."""

    def servo(self, q_des: NDArray[np.float64], qd_des: NDArray[np.float64],
              dt: float) -> NDArray[np.float64]:
        """One period of a plant that moves alone: :meth:`write`, :meth:`advance` by ``dt``
        (not for a ``paced`` plant), and the measured q (n,) after it (the arm loop's fast
        path, :class:`rcmarm.sim.loop.ArmLoop` with ``state=False``). The caller hands
        ``q_des`` and ``qd_des`` over (a plant may keep them without a copy) and does not
        write into the array returned. By default the three calls; a plant may fuse them."""
        self.write(q_des, qd_des)
        if not self.paced:
            self.advance(dt)
        return self.read().q

    def close(self) -> None:  # noqa: B027 - nothing to release by default
        """Release what :meth:`start` took (a connection, a physics model)."""


class KinematicPlant(Plant):
    """A perfect plant: the joints follow the set-point exactly (``q ← q_des`` at each
    :meth:`advance`), or through a first-order servo of time constant ``servo_tau`` [s]
    (``q̇ = (q_des − q)/τ``, integrated exactly over the period). The plant of
    :func:`rcmarm.sim.simulate`.
    """

    name = "kinematic"

    def __init__(self, servo_tau: float | None = None):
        if servo_tau is not None and not (finite_float(servo_tau) or 0.0) > 0:
            raise ConfigurationError(f"servo_tau must be a positive number of seconds or None, "
                                     f"got {servo_tau!r}")
        self.servo_tau = servo_tau
        self._t = 0.0
        self._q = np.zeros(0)
        self._qd: NDArray[np.float64] | None = np.zeros(0)
        self._q_des = np.zeros(0)
        self._q_prev = np.zeros(0)  # q before the last servo() period (its q̇, when read)
        self._dt = 0.0

    @property
    def exact(self) -> bool:  # type: ignore[override]
        """True without a servo: q is the set-point after each period."""
        return self.servo_tau is None

    def start(self, robot: Robot, q0: ArrayLike) -> None:
        q = np.array(robot.check_q(q0), dtype=float)
        self._t, self._q, self._qd, self._q_des = 0.0, q, np.zeros_like(q), q.copy()

    def read(self) -> PlantState:
        if self._qd is None:  # after servo(): the rate of its period, computed when asked
            self._qd = (self._q - self._q_prev) / self._dt if self._dt > 0 else \
                np.zeros_like(self._q)
        return PlantState(self._t, self._q.copy(), self._qd.copy())

    def servo(self, q_des: NDArray[np.float64], qd_des: NDArray[np.float64],
              dt: float) -> NDArray[np.float64]:
        """:meth:`write` + :meth:`advance` + :meth:`read`'s q, fused (the arm loop's every
        simulated step): the set-point handed over is kept uncopied and unchecked (the arm
        loop's set-point is the controller's output, finite, within the limits) and, without
        a servo, becomes q itself; q̇ is computed when :meth:`read` asks for it."""
        q0 = self._q
        if self.servo_tau is None:
            q1 = q_des
        else:  # the same arithmetic as advance()
            q1 = q0 + (q_des - q0) * (1.0 - math.exp(-dt / self.servo_tau))
        self._q_prev, self._q_des, self._q = q0, q_des, q1
        self._qd, self._dt = None, dt
        self._t += dt
        return q1

    def write(self, q_des: NDArray[np.float64], qd_des: NDArray[np.float64]) -> None:
        q_des = np.asarray(q_des, dtype=float)
        if q_des.shape != self._q.shape or not np.isfinite(q_des).all():
            raise ConfigurationError(f"set-point must be a finite ({self._q.size},) vector, "
                                     f"got shape {q_des.shape}")
        self._q_des = q_des.copy()

    def advance(self, dt: float) -> None:
        q0 = self._q
        if self.servo_tau is None:
            q1 = self._q_des.copy()
        else:
            q1 = q0 + (self._q_des - q0) * (1.0 - math.exp(-dt / self.servo_tau))
        self._qd = (q1 - q0) / dt if dt > 0 else np.zeros_like(q0)
        self._q = q1
        self._t += dt


#: The plants that can be named (``Arm(plant="kinematic")``): name -> "module:Class" (imported
#: when asked for: a plant that needs an optional package costs nothing until used) or the
#: class. A new plant is one file with one class, registered here or with
#: :func:`register_plant`; every name here is a choice of ``rcmarm simulate --plant`` and
#: ``rcmarm serve --plant``.
PLANT_REGISTRY: dict[str, str | type[Plant]] = {
    "kinematic": "rcmarm.sim.plant:KinematicPlant",
    "mujoco": "rcmarm.sim.mujoco_plant:MujocoPlant",
    "ros": "rcmarm.ros.plant:RosPlant",  # an arm on a ROS 1 graph (docs/ros.md)
}
#: The built-in plants' names (:func:`plant_names` also gives those registered later).
PLANTS = tuple(PLANT_REGISTRY)


def plant_names() -> tuple[str, ...]:
    """The names :func:`make_plant` takes now (the registry's, in order)."""
    return tuple(PLANT_REGISTRY)


def register_plant(name: str, plant: str | type[Plant]) -> None:
    """Make ``name`` a plant :func:`make_plant` (``Arm(plant=name)``, ``simulate(...,
    plant=name)``, ``--plant name``) builds: a :class:`Plant` subclass, or ``"module:Class"``
    imported when first asked for. InvalidArgumentError for anything else."""
    ok = (isinstance(plant, str) and plant.count(":") == 1 and all(plant.split(":"))) or (
        isinstance(plant, type) and issubclass(plant, Plant))
    if not isinstance(name, str) or not name or not ok:
        raise InvalidArgumentError(f"register_plant: a name and a Plant subclass or "
                                   f"'module:Class', got {name!r}, {plant!r}")
    PLANT_REGISTRY[name] = plant


def make_plant(plant: str | Plant | None, **options) -> Plant:
    """A :class:`Plant` from a name of :func:`plant_names` (``None``: ``kinematic``), built
    with ``options``, or the plant itself."""
    if isinstance(plant, Plant):
        return plant
    name = "kinematic" if plant is None else plant
    where = PLANT_REGISTRY.get(name) if isinstance(name, str) else None
    if where is None:
        raise ConfigurationError(f"unknown plant {plant!r}; choose one of "
                                 f"{', '.join(PLANT_REGISTRY)} or pass a rcmarm.sim.Plant")
    if isinstance(where, type):
        return where(**options)
    module, cls = where.split(":")
    return getattr(importlib.import_module(module), cls)(**options)
