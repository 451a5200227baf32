"""The reference path bound to a robot: ``robot.reference``.

The same methods as :class:`Robot` (``fk``, ``pose``, ``jacobian``, ``fk_batch``,
``jacobian_batch``), computed by the readable numpy implementation of :mod:`.fk` and
:mod:`.jacobian` (eqs. 2–14), with the same input checks and errors. The public API runs on the
compiled fast path (:mod:`.fast`); tests compare the two on random configurations.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ConfigurationError
from . import fk as _fk
from . import jacobian as _jac

if TYPE_CHECKING:
    from ..model.robot import Robot

__all__ = ["ReferenceKinematics"]


class ReferenceKinematics:
    """Numpy kinematics of ``robot`` (see :class:`Robot` for the conventions)."""

    def __init__(self, robot: Robot):
        self.robot = robot

    def fk(self, q: ArrayLike) -> NDArray[np.float64]:
        """Poses of every frame (n_frames, 4, 4) (eqs. 3–6)."""
        r = self.robot
        return _fk.fk_all(r.tree, r.q_urdf(q))

    def pose(self, q: ArrayLike, frame: str | int) -> NDArray[np.float64]:
        """Pose (4, 4) of one frame in the base frame."""
        return self.fk(q)[self.robot.frame_id(frame)]

    def fk_batch(self, Q: ArrayLike, frame: str | int | None = None) -> NDArray[np.float64]:
        """(N, 4, 4) for one frame, else (N, n_frames, 4, 4); vectorized over N."""
        r = self.robot
        Qu = r.coupling.to_urdf(r.check_Q(Q))
        if frame is None:
            return _fk.fk_frames_batch(r.tree, Qu, np.arange(r.tree.n_frames))
        return _fk.fk_frames_batch(r.tree, Qu, np.array([r.frame_id(frame)]))[:, 0]

    def jacobian(self, q: ArrayLike, frame: str | int, point: ArrayLike | None = None
                 ) -> NDArray[np.float64]:
        """Geometric Jacobian (6, n), rows ``[v; ω]``, base frame; ``J = J_urdf A``."""
        r = self.robot
        f = r.frame_id(frame)
        X = self.fk(q)
        p = X[f, :3, 3]
        if point is not None:
            try:
                pt = np.asarray(point, dtype=float)
            except (TypeError, ValueError):
                raise ConfigurationError(f"point must be 3 finite numbers, got {point!r}") from None
            if pt.shape != (3,) or not np.all(np.isfinite(pt)):
                raise ConfigurationError(f"point must be 3 finite numbers, got {point!r}")
            p = X[f, :3, :3] @ pt + p
        return _jac.jacobian_urdf(r.tree, X, f, p) @ r.coupling.A

    def jacobian_batch(self, Q: ArrayLike, frame: str | int) -> NDArray[np.float64]:
        """(N, 6, n) Jacobians of the frame's origin (a loop over :meth:`jacobian`)."""
        Qa = self.robot.check_Q(Q)
        out = np.empty((Qa.shape[0], 6, self.robot.n))
        for i, q in enumerate(Qa):
            out[i] = self.jacobian(q, frame)
        return out
