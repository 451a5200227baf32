"""Measurement imperfections in front of any plant: noise and latency of the joint sensors."""

from __future__ import annotations

import collections
import math
import numbers
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ConfigurationError
from .plant import Plant, PlantState

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["Sensed"]


class Sensed(Plant):
    """``plant`` as the control loop measures it: :meth:`read` returns the state of
    ``latency`` control periods ago (``advance`` calls; the start state until then) with
    Gaussian noise of standard deviation ``noise`` [rad, m] on q and ``qd_noise``
    [rad/s, m/s] on q̇ (scalars or (n,) per joint), drawn from ``seed``. Writes and time go
    to ``plant`` unchanged; :meth:`extras` adds the true ``q_true`` (n,) to the plant's own.
    """

    def __init__(self, plant: Plant, noise: float | ArrayLike = 0.0,
                 qd_noise: float | ArrayLike = 0.0, latency: int = 0, seed: int | None = 0):
        if not isinstance(plant, Plant):
            raise ConfigurationError(f"Sensed wraps a rcmarm.sim.Plant, got {plant!r}")
        if isinstance(latency, bool) or not isinstance(latency, numbers.Integral) \
                or not 0 <= latency <= 1000:
            raise ConfigurationError(f"latency must be a whole number of control periods in "
                                     f"0..1000, got {latency!r}")
        self.noise: NDArray[np.float64] = self._std(noise, "noise")
        self.qd_noise: NDArray[np.float64] = self._std(qd_noise, "qd_noise")
        self.plant: Plant = plant
        self.latency = int(latency)
        self.name, self.paced = plant.name, plant.paced
        self._rng: np.random.Generator = np.random.default_rng(seed)
        self._past: collections.deque[PlantState] = collections.deque(maxlen=self.latency + 1)

    @staticmethod
    def _std(v, what: str) -> NDArray[np.float64]:
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            a = np.array(math.nan)
        if a.ndim > 1 or not np.isfinite(a).all() or (a < 0).any():
            raise ConfigurationError(f"{what} must be a standard deviation >= 0 (a number or "
                                     f"one per joint), got {v!r}")
        return a

    def start(self, robot: Robot, q0: ArrayLike) -> None:
        self.plant.start(robot, q0)
        for a, what in ((self.noise, "noise"), (self.qd_noise, "qd_noise")):
            if a.ndim == 1 and a.shape != (robot.n,):
                raise ConfigurationError(f"{what} per joint must have {robot.n} values, got "
                                         f"{a.shape[0]}")
        self._past.clear()
        self._past.append(self.plant.read())

    def read(self) -> PlantState:
        s = self._past[0]
        q, qd = s.q.copy(), s.qd.copy()
        if self.noise.any():
            q += self._rng.standard_normal(q.shape) * self.noise
        if self.qd_noise.any():
            qd += self._rng.standard_normal(qd.shape) * self.qd_noise
        return PlantState(s.t, q, qd)

    def write(self, q_des: NDArray[np.float64], qd_des: NDArray[np.float64]) -> None:
        self.plant.write(q_des, qd_des)

    def advance(self, dt: float) -> None:
        self.plant.advance(dt)
        self._past.append(self.plant.read())  # the oldest falls out at latency + 1

    def close(self) -> None:
        self.plant.close()

    def extras(self) -> dict:
        get = getattr(self.plant, "extras", None)
        out = dict(get()) if get is not None else {}
        out["q_true"] = self.plant.read().q
        return out
