"""The base of the safety tasks: distances with a velocity damper (docs/safety.md).

A safety task measures ``m`` distance-like quantities ``d_i`` [m] (to a forbidden region, to
a workspace boundary, to a guidance set, between arms) and their Jacobians ``ḋ = J q̇``
(m, n). As a prioritized inequality (``LEVEL_INEQUALITY``) at its place in the stack it
bounds each row with the velocity damper of Faverjon & Tournassoud (1987):

    ḋ_i ≥ −k (d_i − d_safe)       for d_i < d_safe + influence (no bound farther away)

so ``d`` may shrink at most at rate ``k (d − d_safe)``. In discrete time, with ``k Δt ≤ 1``,
``d_{t+Δt} − d_safe ≥ (1 − k Δt)(d_t − d_safe) ≥ 0`` to first order in Δt, whatever the
speed the levels below ask for: the distance approaches ``d_safe`` exponentially and never
crosses it; a row already below ``d_safe`` is pushed back out at rate ``k (d_safe − d)``.

The body of a task is a set of the arm's capsules (:func:`rcmarm.geometry.arm_capsules`;
by default the whole instrument beyond the RCM, its ``tip`` and ``shaft`` capsules, those the
arm has) or one point of a frame (``frame``/``point``, the guidance and workspace tasks).
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...exceptions import ControlError
from ...geometry.capsules import Capsule, arm_capsules
from .task import LEVEL_INEQUALITY, Task, _length, _vector

if TYPE_CHECKING:
    from ...robot import Robot
    from .context import TaskContext

__all__ = ["point_jacobian", "DistanceTask", "CapsuleBodyTask", "PointBodyTask",
           "INSTRUMENT", "DEFAULT_DAMPER_GAIN", "DEFAULT_D_SAFE", "DEFAULT_INFLUENCE",
           "compiled_capsules"]

#: k of the velocity damper [1/s]: with k = 10/s the arm approaches d_safe with a time
#: constant of 0.1 s (the distance may shrink at 5 cm/s = v_max at 5 mm from d_safe).
DEFAULT_DAMPER_GAIN = 10.0
#: d_safe of a forbidden region [m]: a margin beyond the body's own radius.
DEFAULT_D_SAFE = 0.002
#: rows farther than d_safe + influence [m] are not bounded.
DEFAULT_INFLUENCE = 0.05
#: The default body of a fixture: the instrument beyond the RCM (the capsules the arm has).
INSTRUMENT = ("tip", "shaft")

F = NDArray[np.float64]


def point_jacobian(ctx: TaskContext, frame: int, w: F) -> F:
    """(3, n) linear Jacobian of the point ``w`` (3,) [m, base frame] fixed to ``frame``:
    ``J_v(w) = J_v(o) − [w − o]× J_ω`` from the frame's cached Jacobian (one per frame and
    step, however many witness points)."""
    J = ctx.jacobian(frame)
    r = w - ctx.X[frame, :3, 3]
    Jv, Jw = J[:3], J[3:]
    return Jv + np.array([r[2] * Jw[1] - r[1] * Jw[2], r[0] * Jw[2] - r[2] * Jw[0],
                          r[1] * Jw[0] - r[0] * Jw[1]])


class DistanceTask(Task):
    """A prioritized inequality on distances ``d`` (m,) with the velocity damper.

    Subclasses implement :meth:`distances` -> ``(d (m,), J (m, n))``. ``error`` is
    ``d − d_safe`` (m,) [m] (negative: a violated row), ``bounds`` are the damper's.

    Args:
        gain: k of the damper [1/s], with ``k Δt ≤ 1``.
        d_safe: the smallest distance allowed [m] (may be 0 or negative for a guidance set's
            own tolerance).
        influence: rows with ``d > d_safe + influence`` [m] are not bounded (> 0).
        name: report label.
    """

    kind = LEVEL_INEQUALITY

    def __init__(self, gain: float = DEFAULT_DAMPER_GAIN, d_safe: float = DEFAULT_D_SAFE,
                 influence: float = DEFAULT_INFLUENCE, name: str | None = None):
        super().__init__(gain, name)
        if self.gain <= 0:
            raise ControlError(f"{self.type_name}: the damper gain must be > 0, got {self.gain}")
        self.d_safe = _length(f"{self.type_name}: d_safe", d_safe)
        self.influence = _length(f"{self.type_name}: influence", influence)
        if self.influence <= 0:
            raise ControlError(f"{self.type_name}: influence must be > 0, got {self.influence}")

    @abstractmethod
    def distances(self, ctx: TaskContext) -> tuple[F, F]:
        """``(d (m,) [m], J (m, n))``: the distances and ``ḋ = J q̇``."""

    def _cached(self, ctx: TaskContext) -> tuple[F, F]:
        key = ("distances", id(self))
        out = ctx.cache.get(key)  # one evaluation per step (error, jacobian, bounds)
        if out is None or out[0] is not self:
            out = (self, *self.distances(ctx))
            ctx.cache[key] = out
        return out[1], out[2]

    def error(self, ctx: TaskContext) -> F:
        """``d − d_safe`` (m,) [m]: negative where a row is violated."""
        return self._cached(ctx)[0] - self.d_safe

    def jacobian(self, ctx: TaskContext) -> F:
        return self._cached(ctx)[1]

    def check_gain(self, dt: float) -> None:
        """ControlError unless ``k Δt ≤ 1`` (the discrete damper's guarantee)."""
        if self.gain * dt > 1.0:
            raise ControlError(f"{self.name}: the damper gain {self.gain}/s times dt {dt} s "
                               "exceeds 1: the distance could cross d_safe in one step")

    def bounds(self, ctx: TaskContext) -> tuple[F, F]:
        """``(−k (d − d_safe), +inf)`` (m,) [m/s]; ``−inf`` beyond the influence distance."""
        self.check_gain(ctx.params.dt)
        e = self.error(ctx)
        lower = np.where(e < self.influence, -self.gain * e, -np.inf)
        return lower, np.full(e.shape, np.inf)

    def _repr_args(self) -> dict[str, object]:
        out = super()._repr_args()
        out.update(d_safe=self.d_safe, influence=self.influence)
        return out


class CapsuleBodyTask(DistanceTask):
    """A :class:`DistanceTask` on some of the arm's capsules (``body``, names of
    :func:`rcmarm.geometry.arm_capsules`; default None: the whole instrument beyond the RCM,
    :data:`INSTRUMENT`, the ones the arm has): one row per capsule, the capsule's signed
    distance from a static obstacle. Subclasses implement :meth:`segment_distance`."""

    def __init__(self, body: Sequence[str] | str | None = None,
                 gain: float = DEFAULT_DAMPER_GAIN, d_safe: float = DEFAULT_D_SAFE,
                 influence: float = DEFAULT_INFLUENCE, name: str | None = None):
        super().__init__(gain, d_safe, influence, name)
        if body is None:
            self.body: tuple[str, ...] | None = None
            return
        names = (body,) if isinstance(body, str) else tuple(body)
        if not names or not all(isinstance(b, str) and b for b in names):
            raise ControlError(f"{self.type_name}: body must be capsule names, got {body!r}")
        self.body = names

    def prepare(self, robot: Robot, q: NDArray[np.float64]) -> tuple[Capsule, ...]:
        """The body's capsules (the run's state: resolved once per robot)."""
        caps = {c.name: c for c in arm_capsules(robot)}
        if self.body is None:
            mine = tuple(caps[b] for b in INSTRUMENT if b in caps)
            if not mine:
                raise ControlError(f"{self.name}: the arm has no instrument capsule (tip or "
                                   f"shaft; it has {', '.join(caps) or 'none'}): name a body")
            return mine
        missing = [b for b in self.body if b not in caps]
        if missing:
            raise ControlError(f"{self.name}: the arm has no capsule {missing} (it has "
                               f"{', '.join(caps) or 'none'}; add them in its TOML [collision])")
        return tuple(caps[b] for b in self.body)

    def compiled_form(self, robot: Robot, params: Sequence[float]
                      ) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form (:mod:`rcmarm.control.compiled`) of a capsule-body task
        with the obstacle's ``params``: :func:`compiled_capsules` of its body."""
        return compiled_capsules(self, self.prepare(robot, robot.home), params)

    @abstractmethod
    def segment_distance(self, a: F, b: F) -> tuple[F, F, F]:
        """Signed distance of segments ``[a, b]`` (k, 3) from the obstacle, before the radius:
        ``(d (k,), witness on the segment (k, 3), unit normal (k, 3))``."""

    def distances(self, ctx: TaskContext) -> tuple[F, F]:
        caps: tuple[Capsule, ...] = ctx.state(self)
        A = np.array([c.segment(ctx.X)[0] for c in caps])
        B = np.array([c.segment(ctx.X)[1] for c in caps])
        d, w, nrm = self.segment_distance(A, B)
        J = np.array([nrm[i] @ point_jacobian(ctx, c.frame, w[i]) for i, c in enumerate(caps)])
        return d - np.array([c.radius for c in caps]), J

    def _repr_args(self) -> dict[str, object]:
        out = super()._repr_args()
        if self.body is not None:
            out["body"] = list(self.body)
        return out


class PointBodyTask(DistanceTask):
    """A task on one point fixed to a frame: ``frame`` (default the arm's tip frame, else its
    end effector) and ``offset``, the point in that frame's coordinates [m] (default its
    origin)."""

    def __init__(self, frame: str | None = None, offset: ArrayLike | None = None,
                 gain: float = DEFAULT_DAMPER_GAIN, d_safe: float = 0.0,
                 influence: float = DEFAULT_INFLUENCE, name: str | None = None):
        super().__init__(gain, d_safe, influence, name)
        self.frame = frame
        self.offset = None if offset is None else _vector(f"{self.type_name}: offset", offset, 3)

    def prepare(self, robot: Robot, q: NDArray[np.float64]) -> None:
        if self.frame is not None:
            robot.frame_id(self.frame)

    def body_frame(self, ctx: TaskContext) -> int:
        if self.frame is not None:
            return ctx.robot.frame_id(self.frame)
        arm = ctx.arm
        return arm.eef_frame if arm.tip_frame is None else arm.tip_frame

    def compiled_form(self, robot: Robot, params: Sequence[float]
                      ) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
        """The compiled core's form (:mod:`rcmarm.control.compiled`) of a point-body task
        with the set's ``params``: floats ``(k, d_safe, influence, 1, *params, offset (3))``,
        ints ``(frame, has an offset)``."""
        arm = robot.arm
        if self.frame is not None:
            f = robot.frame_id(self.frame)
        elif arm is None:
            raise ControlError(f"{self.name}: the robot has no arm description")
        else:
            f = arm.eef_frame if arm.tip_frame is None else arm.tip_frame
        off = (0.0, 0.0, 0.0) if self.offset is None else tuple(self.offset.tolist())
        return (self.type_name,
                (self.gain, self.d_safe, self.influence, 1.0, *map(float, params), *off),
                (f, int(self.offset is not None)))

    def body_point(self, ctx: TaskContext) -> tuple[int, F, F]:
        """``(frame, p (3,) base frame [m], J_p (3, n))``: the point and its linear Jacobian."""
        f = self.body_frame(ctx)
        T = ctx.X[f]
        p = T[:3, 3] if self.offset is None else T[:3, :3] @ self.offset + T[:3, 3]
        return f, p, ctx.jacobian(f, None if self.offset is None else p)[:3]

    def _repr_args(self) -> dict[str, object]:
        out = super()._repr_args()
        if self.frame is not None:
            out["frame"] = self.frame
        if self.offset is not None:
            out["offset"] = self.offset.tolist()
        return out


def compiled_capsules(task: DistanceTask, caps: Sequence[Capsule], params: Sequence[float],
                      share: float = 1.0) -> tuple[str, tuple[float, ...], tuple[int, ...]]:
    """The compiled form of a safety task on the capsules ``caps``: floats ``(k, d_safe,
    influence, share, *params, then a, b, radius of each capsule)``, ints ``(number of
    capsules, their frames)``."""
    geo = [x for c in caps for x in (*c.a, *c.b, c.radius)]
    return (task.type_name,
            (task.gain, task.d_safe, task.influence, share, *map(float, params), *geo),
            (len(caps), *(c.frame for c in caps)))


def unit(what: str, v: ArrayLike) -> F:
    """A unit vector (3,) from ``v``, or ControlError (zero, NaN, wrong size)."""
    a = np.array(_vector(what, v, 3))
    n = float(np.linalg.norm(a))
    if not n > 1e-12:
        raise ControlError(f"{what} must be a nonzero vector, got {a.tolist()}")
    out = a / n
    out.setflags(write=False)
    return out


def pose_or_point(what: str, v: ArrayLike) -> F:
    """A 4×4 pose from a pose or a point (3,) (the identity rotation), or ControlError."""
    from .task import _pose_or_none

    a = np.asarray(v, dtype=float) if not isinstance(v, np.ndarray) else v
    if np.shape(a) == (3,):
        X = np.eye(4)
        X[:3, 3] = _vector(what, a, 3)
        X.setflags(write=False)
        return X
    X2 = _pose_or_none(what, v)
    assert X2 is not None
    return X2
