"""The state every task reads during one control step: one FK, Jacobians on demand.

A :class:`TaskContext` is built once per control step by the controller. Tasks read the
configuration, the poses of all frames (one FK), the controller's target and parameters, and
ask for frame Jacobians (``Robot.jacobian``), cached for the step.
:func:`frame_jacobian` computes the same Jacobian from poses already computed, in numpy.
"""

from __future__ import annotations

import weakref
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ...exceptions import ArmDescriptionError, ControlError
from ...kinematics.jacobian import joint_axes
from ...model.tree import REVOLUTE
from ..params import ResolvedRatesParams
from ..twist import twist_from_poses

if TYPE_CHECKING:
    from ...model.robot import RcmArm, Robot

__all__ = ["TaskContext", "frame_jacobian"]


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``a × b`` over the last axis (size 3), broadcasting; faster than ``np.cross`` on
    small arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


class _ChainData:
    """Per-robot constants of the Jacobian kernel: which URDF joints are revolute, and which
    lie on the chain from the root to each frame (cached, built once per robot)."""

    def __init__(self, robot: Robot):
        tree = robot.tree
        self.revolute = tree.jtype[tree.moving_frame] == REVOLUTE  # (n_urdf,)
        self.A = robot.coupling.A  # (n_urdf, n)
        self._masks: dict[int, NDArray[np.bool_]] = {}
        self._tree = tree

    def mask(self, frame: int) -> NDArray[np.bool_]:
        """(n_urdf,) True for the URDF joints between the root and ``frame``."""
        m = self._masks.get(frame)
        if m is None:
            m = np.zeros(len(self._tree.moving_joint_names), dtype=bool)
            k = self._tree.qidx[self._tree.chain(frame)]
            m[k[k >= 0]] = True
            self._masks[frame] = m
        return m


_CHAIN_DATA: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _chain_data(robot: Robot) -> _ChainData:
    d = _CHAIN_DATA.get(robot)
    if d is None:
        d = _CHAIN_DATA[robot] = _ChainData(robot)
    return d


def frame_jacobian(robot: Robot, X: NDArray[np.float64], frame: int,
                   point: NDArray[np.float64] | None = None,
                   axes: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
                   ) -> NDArray[np.float64]:
    """Geometric Jacobian (6, n) over the actuated joints, base frame, rows ``[v; ω]``.

    The same quantity as :meth:`rcmarm.Robot.jacobian` (``J_urdf A``), computed from the
    poses ``X`` (n_frames, 4, 4) of an FK already done, in one vectorized pass.

    Args:
        robot: the robot.
        X: poses of every frame in the base frame at the current configuration.
        frame: frame index; ``v`` is the velocity of a point fixed to this frame.
        point: that point in base-frame coordinates [m] (3,); None for the frame origin.
        axes: ``joint_axes(tree, X)`` if already computed (base-frame joint axes and origins).
    """
    cd = _chain_data(robot)
    z, o = joint_axes(robot.tree, X) if axes is None else axes  # (n_urdf, 3) each
    p = X[frame, :3, 3] if point is None else point
    mask = cd.mask(frame)
    lin = np.where(cd.revolute[:, None], _cross(z, p - o), z)  # (n_urdf, 3)
    Ju = np.empty((6, z.shape[0]))
    Ju[:3] = (lin * mask[:, None]).T
    Ju[3:] = (z * (mask & cd.revolute)[:, None]).T
    return Ju @ cd.A


class TaskContext:
    """What the tasks of one control step read. Built by the controller, read-only for tasks.

    Attributes:
        robot: the robot (with an arm description for the RCM and end-effector tasks).
        q: configuration (n,) [rad, m].
        X: poses of every frame in the base frame (n_frames, 4, 4), ``X[i] = X_base_i``.
        X_ref: the controller's target pose (4, 4) of the end effector (base frame), or None.
        params: the controller's :class:`ResolvedRatesParams` (Δt, v_max, ω_max, ε's).
        lower, upper: effective position limits (n,) [rad, m] at this step (the URDF limits
            and the minimum insertion depth).
    """

    def __init__(self, robot: Robot, q: NDArray[np.float64], X: NDArray[np.float64],
                 params: ResolvedRatesParams, X_ref: NDArray[np.float64] | None = None,
                 lower: NDArray[np.float64] | None = None,
                 upper: NDArray[np.float64] | None = None):
        self.robot = robot
        self.q = q
        self.X = X
        self.params = params
        self.X_ref = X_ref
        self.lower = np.asarray(robot.lower) if lower is None else lower
        self.upper = np.asarray(robot.upper) if upper is None else upper
        self._jac: dict[tuple, NDArray[np.float64]] = {}
        self._twist: dict[tuple[int, int], tuple] = {}

    @property
    def n(self) -> int:
        """Number of actuated joints (columns of every task Jacobian)."""
        return self.robot.n

    @property
    def arm(self) -> RcmArm:
        """The robot's RCM arm parts (raises if the robot has no arm description)."""
        if self.robot.arm is None:
            raise ArmDescriptionError("task-priority control needs an arm description (load "
                                      "the arm from its TOML)")
        return self.robot.arm

    def target(self) -> NDArray[np.float64]:
        """The controller's target pose (4, 4); raises if the step was given none."""
        if self.X_ref is None:
            raise ControlError("this task follows the controller's target, but the step was "
                               "given none")
        return self.X_ref

    def twist(self, frame: int, X_ref: NDArray[np.float64]
              ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """The document's saturated twist toward ``X_ref`` (4, 4) of ``frame`` (eqs. 16–20):
        ``(t (6,), p_e (3,) [m], θu (3,) [rad])`` as :func:`twist_from_poses`, cached for
        the step (the pose task and the controller's report share it)."""
        key = (frame, id(X_ref))
        out = self._twist.get(key)
        if out is None or out[0] is not X_ref:
            out = (X_ref, *twist_from_poses(X_ref, self.X[frame], self.params))
            self._twist[key] = out
        return out[1], out[2], out[3]

    def jacobian(self, frame: int, point: NDArray[np.float64] | None = None
                 ) -> NDArray[np.float64]:
        """(6, n) geometric Jacobian, base frame, rows ``[v; ω]``; ``v`` of ``point``
        (base-frame coordinates [m], fixed to ``frame``) or of the frame origin. Cached for
        the step: do not modify the returned array."""
        key = (frame, None if point is None else point.tobytes())
        J = self._jac.get(key)
        if J is None:
            if point is None:
                J = self.robot.jacobian(self.q, frame)
            else:  # Robot.jacobian takes the point in the frame's own coordinates
                Xf = self.X[frame]
                J = self.robot.jacobian(self.q, frame, Xf[:3, :3].T @ (point - Xf[:3, 3]))
            J.setflags(write=False)
            self._jac[key] = J
        return J
