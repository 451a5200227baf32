"""The reference path: numpy kinematics of a tree and its coupling (``robot.reference``).

The same methods as :class:`Robot` (``fk``, ``pose``, ``jacobian``, ``fk_batch``,
``jacobian_batch``), computed by the readable numpy implementation of :mod:`.fk` and
:mod:`.jacobian` (eqs. 2–14), with the same input checks and errors. The public API runs on the
compiled fast path (:mod:`.fast`); tests compare the two on random configurations.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ConfigurationError
from ..model.coupling import Coupling
from ..model.tree import KinematicTree
from . import fk as _fk
from . import jacobian as _jac

__all__ = ["ReferenceKinematics"]


class ReferenceKinematics:
    """Numpy kinematics of a tree and its coupling (see :class:`rcmarm.Robot` for the
    conventions); ``robot.reference`` is the robot's."""

    def __init__(self, tree: KinematicTree, coupling: Coupling):
        self.tree = tree
        self.coupling = coupling

    def fk(self, q: ArrayLike) -> NDArray[np.float64]:
        """Poses of every frame (n_frames, 4, 4) (eqs. 3–6)."""
        return _fk.fk_all(self.tree, self.coupling.to_urdf(self.coupling.check_q(q)))

    def pose(self, q: ArrayLike, frame: str | int) -> NDArray[np.float64]:
        """Pose (4, 4) of one frame in the base frame."""
        return self.fk(q)[self.tree.frame_id(frame)]

    def fk_batch(self, Q: ArrayLike, frame: str | int | None = None) -> NDArray[np.float64]:
        """(N, 4, 4) for one frame, else (N, n_frames, 4, 4); vectorized over N."""
        t = self.tree
        Qu = self.coupling.to_urdf(self.coupling.check_Q(Q))
        if frame is None:
            return _fk.fk_frames_batch(t, Qu, np.arange(t.n_frames))
        return _fk.fk_frames_batch(t, Qu, np.array([t.frame_id(frame)]))[:, 0]

    def jacobian(self, q: ArrayLike, frame: str | int, point: ArrayLike | None = None
                 ) -> NDArray[np.float64]:
        """Geometric Jacobian (6, n), rows ``[v; ω]``, base frame; ``J = J_urdf A``.
        ``point`` (3,) in the frame's own coordinates, as :meth:`rcmarm.Robot.jacobian`."""
        f = self.tree.frame_id(frame)
        X = self.fk(q)
        p = None
        if point is not None:
            try:
                pt = np.asarray(point, dtype=float)
            except (TypeError, ValueError):
                raise ConfigurationError(f"point must be 3 finite numbers, got {point!r}") from None
            if pt.shape != (3,) or not np.all(np.isfinite(pt)):
                raise ConfigurationError(f"point must be 3 finite numbers, got {point!r}")
            p = X[f, :3, :3] @ pt + X[f, :3, 3]
        return _jac.frame_jacobian(self.tree, self.coupling, X, f, p)

    def jacobian_batch(self, Q: ArrayLike, frame: str | int) -> NDArray[np.float64]:
        """(N, 6, n) Jacobians of the frame's origin (a loop over :meth:`jacobian`)."""
        Qa = self.coupling.check_Q(Q)
        out = np.empty((Qa.shape[0], 6, self.coupling.n))
        for i, q in enumerate(Qa):
            out[i] = self.jacobian(q, frame)
        return out
