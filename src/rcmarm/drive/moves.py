"""Smooth moves: jerk-limited joint trajectories and time-scaled Cartesian straight lines.

Both are computed once, when the move is commanded, by Ruckig (a time-optimal online trajectory
generator, ``pip install ruckig``), and sampled each control period:

- :class:`JointMove`: every arm joint from rest to rest within its velocity, acceleration and
  jerk limits, all joints arriving together (Ruckig's time synchronisation).
- :class:`CartesianMove`: the end effector along the straight line from p₀ to p₁ and the slerp
  from R₀ to R₁, one path parameter s ∈ [0, 1] shared by both; s(t) is Ruckig's
  jerk-limited profile with the limits ``min(v_lin / L, ω_max / Θ)`` (and the same for the
  accelerations and jerks), so neither the linear nor the angular limit is exceeded.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._optional import require
from ..control.params import finite_float
from ..exceptions import DriveError
from ..kinematics.so3 import exp_so3, log_so3

__all__ = ["MoveHandle", "JointMove", "CartesianMove", "MoveLimits", "MOVE_STATUSES"]

#: A move handle's statuses: ``moving``; then ``done`` (reached), ``cancelled``
#: (:meth:`MoveHandle.cancel`), ``superseded`` (another command took over), ``failed``
#: (did not reach its goal: ``reason`` says why), ``disabled`` (the arm was disabled).
MOVE_STATUSES = ("moving", "done", "cancelled", "superseded", "failed", "disabled")


@dataclass(frozen=True)
class MoveLimits:
    """Limits of Cartesian moves: linear speed [m/s], acceleration [m/s²], jerk [m/s³];
    angular speed [rad/s], acceleration [rad/s²], jerk [rad/s³]."""

    v: float = 0.02
    a: float = 0.1
    j: float = 1.0
    w: float = 0.5
    alpha: float = 2.0
    jerk_w: float = 20.0

    def __post_init__(self) -> None:
        for name in ("v", "a", "j", "w", "alpha", "jerk_w"):
            x = getattr(self, name)
            if not (finite_float(x) or 0.0) > 0:
                raise DriveError(f"move limit {name} must be a positive number, got {x!r}")


class MoveHandle:
    """A commanded move: :meth:`wait`, :meth:`is_busy`, :meth:`cancel`; ``status`` (one of
    :data:`MOVE_STATUSES`) and ``reason`` once it ends; ``duration`` [s] of the planned
    trajectory."""

    def __init__(self, kind: str, duration: float, cancel_fn=None):
        self.kind = kind
        self.duration = duration
        self.status = "moving"
        self.reason = ""
        self._done = threading.Event()
        self._cancel_fn = cancel_fn

    def _finish(self, status: str, reason: str = "") -> None:
        if not self._done.is_set():
            self.status, self.reason = status, reason
            self._done.set()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the move ends or ``timeout`` [s] passes; True if it ended ``done``."""
        self._done.wait(timeout)
        return self.status == "done"

    def is_busy(self) -> bool:
        """True while the move runs (CRTK ``is_busy``)."""
        return not self._done.is_set()

    def cancel(self) -> None:
        """Stop the move: the arm holds where it is now."""
        if self._cancel_fn is not None and self.is_busy():
            self._cancel_fn(self)

    def __repr__(self) -> str:
        return f"MoveHandle({self.kind}, {self.status}, duration={self.duration:.3g} s)"


def _ruckig():
    with require("drive", "smooth moves", needs="ruckig"):
        import ruckig
    return ruckig


def _calculate(rk, m: int, inp, traj, what: str):
    """Ruckig's plan, its own errors (a multi-line text for values it cannot take, such as
    1e308) as one :class:`DriveError` line.

    Ruckig 0.19 fails on some inputs where two limits are reached at the same instant (a
    rest-to-rest move of 2 mm at the default MoveLimits: the jerk phase ends exactly as the
    velocity limit is met); the plan is retried once with the jerk limit 0.1 % lower, which
    moves the profile off that boundary (and never above a limit)."""
    first = ""
    for attempt in range(2):
        try:
            return rk.Ruckig(m).calculate(inp, traj)
        except Exception as e:  # noqa: BLE001 - ruckig.RuckigError and whatever it raises
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            if attempt == 0:
                inp.max_jerk = [0.999 * x for x in inp.max_jerk]
    raise DriveError(f"{what} could not be planned: the values are out of range for the "
                     f"trajectory generator (ruckig: {first[:200]})")


class JointMove:
    """A rest-to-rest, jerk-limited, time-synchronised move of the joints ``q0 → q1`` (m,)
    within ``v_max``, ``a_max``, ``j_max`` (m,) (positive, finite)."""

    def __init__(self, q0: NDArray[np.float64], q1: NDArray[np.float64],
                 v_max: NDArray[np.float64], a_max: NDArray[np.float64],
                 j_max: NDArray[np.float64]):
        rk = _ruckig()
        m = len(q0)
        self.q0, self.q1 = np.array(q0, dtype=float), np.array(q1, dtype=float)
        inp = rk.InputParameter(m)
        inp.current_position = self.q0.tolist()
        inp.current_velocity = [0.0] * m
        inp.current_acceleration = [0.0] * m
        inp.target_position = self.q1.tolist()
        inp.target_velocity = [0.0] * m
        inp.target_acceleration = [0.0] * m
        inp.max_velocity = np.asarray(v_max, dtype=float).tolist()
        inp.max_acceleration = np.asarray(a_max, dtype=float).tolist()
        inp.max_jerk = np.asarray(j_max, dtype=float).tolist()
        self._traj = rk.Trajectory(m)
        res = _calculate(rk, m, inp, self._traj, "joint move")
        if res not in (rk.Result.Working, rk.Result.Finished):
            raise DriveError(f"joint move could not be planned (ruckig: {res})")
        self.duration = float(self._traj.duration)

    def at(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Position (m,) and velocity (m,) at time ``t`` [s] from the start."""
        if t >= self.duration:
            return self.q1.copy(), np.zeros_like(self.q1)
        p, v, _ = self._traj.at_time(max(t, 0.0))
        return np.asarray(p), np.asarray(v)


class CartesianMove:
    """The straight line and slerp from pose ``X0`` to ``X1`` (4, 4, base frame), time-scaled
    within ``limits`` (:class:`MoveLimits`). :meth:`at` gives the pose and its twist
    ``[v; ω]`` (6,) in the base frame."""

    def __init__(self, X0: NDArray[np.float64], X1: NDArray[np.float64], limits: MoveLimits):
        rk = _ruckig()
        self.X0, self.X1 = np.array(X0, dtype=float), np.array(X1, dtype=float)
        self.p0, self.dp = self.X0[:3, 3], self.X1[:3, 3] - self.X0[:3, 3]
        self.R0 = self.X0[:3, :3]
        self.rotvec = log_so3(self.R0.T @ self.X1[:3, :3])  # body-frame rotation of the slerp
        L = math.hypot(*self.dp.tolist())  # (no overflow warning: 1e308 gives inf)
        if not math.isfinite(L):
            raise DriveError(f"Cartesian move could not be planned: its length is {L} m")
        th = float(np.linalg.norm(self.rotvec))
        # limits of s: the tighter of the linear and the angular one (a zero length: none)
        inf = math.inf

        def lim(lin: float, ang: float) -> float:
            return min(lin / L if L > 0 else inf, ang / th if th > 0 else inf)

        vs = lim(limits.v, limits.w)
        self.duration = 0.0
        self._traj = None
        if math.isfinite(vs):
            inp = rk.InputParameter(1)
            inp.current_position, inp.target_position = [0.0], [1.0]
            inp.current_velocity = inp.current_acceleration = [0.0]
            inp.target_velocity = inp.target_acceleration = [0.0]
            inp.max_velocity = [vs]
            inp.max_acceleration = [lim(limits.a, limits.alpha)]
            inp.max_jerk = [lim(limits.j, limits.jerk_w)]
            self._traj = rk.Trajectory(1)
            res = _calculate(rk, 1, inp, self._traj, "Cartesian move")
            if res not in (rk.Result.Working, rk.Result.Finished):
                raise DriveError(f"Cartesian move could not be planned (ruckig: {res})")
            self.duration = float(self._traj.duration)

    def at(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Pose (4, 4) and twist (6,) ``[v; ω]`` (base frame) at time ``t`` [s]."""
        if self._traj is None or t >= self.duration:
            return self.X1.copy(), np.zeros(6)
        p, v, _ = self._traj.at_time(max(t, 0.0))
        s, sd = float(p[0]), float(v[0])
        X = np.eye(4)
        X[:3, 3] = self.p0 + s * self.dp
        X[:3, :3] = self.R0 @ exp_so3(s * self.rotvec)
        twist = np.empty(6)
        twist[:3] = sd * self.dp
        twist[3:] = sd * (self.R0 @ self.rotvec)  # the slerp's axis is fixed in space
        return X, twist
