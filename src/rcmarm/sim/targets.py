"""Simulation targets: one pose, waypoints, or a trajectory given as a function of time."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ControlError
from ..kinematics.so3 import log_so3

__all__ = ["Target", "as_target"]


@dataclass(frozen=True)
class Target:
    """``kind`` is ``pose`` (one pose), ``waypoints`` (reached in turn) or ``trajectory``
    (``fn(t) -> (4, 4)`` tracked for the whole run).

    A trajectory may give its velocity, ``velocity(t) -> (6,)``: the twist ``[v; ω]``
    [m/s, rad/s] of the reference frame in the base frame at t (``v`` the velocity of its
    origin, ``ω`` its angular velocity: ``Ṙ = [ω]× R``). ``simulate`` hands it to the
    controller as the step's feedforward; without it, ``simulate`` uses the finite
    difference of ``fn`` over the next period (:meth:`finite_difference`).
    """

    kind: str
    poses: tuple[NDArray[np.float64], ...] = ()
    fn: Callable[[float], NDArray[np.float64]] | None = None
    velocity: Callable[[float], NDArray[np.float64]] | None = None

    def twist(self, t: float) -> NDArray[np.float64]:
        """``velocity(t)`` as a finite (6,) float array, or :class:`ControlError`."""
        assert self.velocity is not None
        try:
            v = np.asarray(self.velocity(t), dtype=float)
        except (TypeError, ValueError):
            v = np.zeros(0)
        if v.shape != (6,) or not np.all(np.isfinite(v)):
            raise ControlError(f"trajectory velocity returned a bad twist at t = {t:g} s "
                               "(expected 6 finite numbers [v; w])")
        return v

    @staticmethod
    def finite_difference(X0: NDArray[np.float64], X1: NDArray[np.float64], dt: float
                          ) -> NDArray[np.float64]:
        """The twist (6,) ``[v; ω]`` that takes pose ``X0`` to ``X1`` (4, 4) in ``dt`` [s]:
        ``v = (p1 − p0)/dt``, ``ω = log(R1 R0ᵀ)/dt`` (base frame). As the feedforward of a
        step toward X0 it is what the reference does during the next period, so a
        trajectory sampled every period is followed without the lag of the proportional
        term."""
        return np.concatenate([(X1[:3, 3] - X0[:3, 3]) / dt,
                               log_so3(X1[:3, :3] @ X0[:3, :3].T) / dt])

    def at(self, t: float, index: int) -> NDArray[np.float64]:
        """The target pose (4, 4), base frame, at time ``t`` [s]: a trajectory's sample (checked
        finite, with the bottom row [0 0 0 1]), or waypoint ``index``'s pose."""
        if self.kind == "trajectory":
            if self.fn is None:  # a Target built by hand without its function
                raise ControlError("a trajectory Target needs fn(t) -> (4, 4)")
            X = np.asarray(self.fn(t), dtype=float)
            if X.shape != (4, 4) or not np.all(np.isfinite(X)):
                raise ControlError(f"trajectory returned a bad pose at t = {t:g} s (expected a "
                                   "finite 4x4 matrix)")
            # The full check (a rotation, the RCM clearance) is the controller's check_target,
            # run on the sample at t = 0; every later sample gets this cheap one.
            if (X[3, 0], X[3, 1], X[3, 2], X[3, 3]) != (0.0, 0.0, 0.0, 1.0):
                raise ControlError(f"trajectory returned a bad pose at t = {t:g} s: the bottom "
                                   f"row must be [0 0 0 1], got {X[3].tolist()}")
            return X
        return self.poses[index]


def as_target(target) -> Target:
    """Accept a 4×4 pose, a sequence of poses (N, 4, 4) or a callable ``t -> 4×4``."""
    if isinstance(target, Target):
        return target
    if callable(target):
        return Target("trajectory", fn=target)
    try:
        a = np.asarray(target, dtype=float)
    except (TypeError, ValueError):
        a = None
    if a is None or a.ndim not in (2, 3) or a.shape[-2:] != (4, 4) or a.size == 0:
        raise ControlError("target must be a 4x4 pose, a sequence of 4x4 poses or a function "
                           "of time returning a 4x4 pose")
    if not np.all(np.isfinite(a)):
        raise ControlError("target pose holds NaN or inf")
    if a.ndim == 2:
        return Target("pose", poses=(a,))
    return Target("waypoints", poses=tuple(a))
