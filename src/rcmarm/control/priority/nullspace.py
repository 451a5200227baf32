"""``nullspace``: the recursive null-space task-priority method (Siciliano & Slotine 1991)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from .base import RCOND, Level, LevelResult, PrioritySolution, PrioritySolver, decompose

__all__ = ["NullSpace"]


class NullSpace(PrioritySolver):
    """``q̇_k = q̇_{k−1} + (J_k P_{k−1})⁺ (t_k − J_k q̇_{k−1})``,
    ``P_k = P_{k−1} − (J_k P_{k−1})⁺ (J_k P_{k−1})``, from ``q̇_0 = 0``, ``P_0 = I``.

    Level k is met exactly where it is compatible with the levels above, and never changes
    their velocities (``J_i P_{k−1} = 0`` for i < k). The pseudo-inverses are plain
    (singular values below ``rcond`` are dropped): near a kinematic singularity of J_1, or
    an algorithmic one (J_k P_{k−1} losing rank while J_k is full rank), |q̇| grows like
    1/σ. The bounds are not used (the controller scales q̇ as a whole to respect them).

    Args:
        rcond: relative threshold of the rank decisions.
    """

    name = "nullspace"

    def __init__(self, rcond: float = RCOND):
        self.rcond = rcond

    def solve(self, levels: Sequence[Level], lower: NDArray[np.float64] | None = None,
              upper: NDArray[np.float64] | None = None) -> PrioritySolution:
        n = levels[0].J.shape[1] if levels else 0
        qd = np.zeros(n)
        P = np.eye(n)
        out = []
        for lv in levels:
            A = lv.J @ P  # (m, n) projected Jacobian
            d = decompose(A, rcond=self.rcond)
            if d.rank:
                qd = qd + d.inverse() @ (lv.t - lv.J @ qd)
                P = P - d.row_projector()
            out.append(LevelResult(lv.name, 1.0, d.rank, d.sigma_min, 0.0))
        return PrioritySolution(qd, tuple(out))

    def __repr__(self) -> str:
        return f"NullSpace(rcond={self.rcond})"
