"""``gradient``: the document's redundancy resolution, ``q̇ = J⁺t + (I − J⁺J) q̇₀``."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ...exceptions import ControlError
from .base import (
    RCOND,
    Level,
    LevelResult,
    PrioritySolution,
    PrioritySolver,
    damping_factor,
    decompose,
)

__all__ = ["GradientProjection", "redundancy_resolution"]


def redundancy_resolution(J: NDArray[np.float64], t: NDArray[np.float64],
                          qd0: NDArray[np.float64], rcond: float = RCOND
                          ) -> NDArray[np.float64]:
    """``q̇ = J⁺ t + (I − J⁺J) q̇₀`` (n,): the minimum-norm solution of ``J q̇ = t`` (eq. 21)
    plus the part of ``q̇₀`` (n,) that does not disturb it (gradient projection, Liégeois
    1977). ``J`` (m, n), ``t`` (m,); with ``q̇₀ = k ∇w(q)`` it climbs a secondary criterion
    w (joint-limit distance, manipulability, posture) in the null space of J."""
    d = decompose(J, rcond=rcond)
    Jp = d.inverse()
    return Jp @ t + qd0 - d.row_projector() @ qd0


class GradientProjection(PrioritySolver):
    """The document's redundancy resolution on a stack: no priority among the tasks.

    All non-objective levels are stacked into one augmented task ``J = [J_1; J_2; …]``,
    ``t = [t_1; t_2; …]``, solved by the (damped, as ``robust``) pseudo-inverse; the
    objectives (``J_k`` rows of the identity, ``t_k = gain ∇w_k``) are summed into
    ``q̇₀ = Σ J_kᵀ t_k`` and projected into the null space of the augmented task:
    ``q̇ = J^# t + (I − J⁺J) q̇₀``. Where the stacked tasks conflict the error is shared
    between them (least squares) instead of going to the lower one. The bounds are not
    used (the controller scales q̇ as a whole to respect them).

    Args:
        sigma0, lambda_max: adaptive damping of the augmented inverse.
        rcond: relative threshold of the rank decisions.
    """

    name = "gradient"

    def __init__(self, sigma0: float = 0.02, lambda_max: float = 0.02, rcond: float = RCOND):
        if not (sigma0 > 0 and lambda_max >= 0):
            raise ControlError("sigma0 must be > 0 and lambda_max >= 0")
        self.sigma0 = float(sigma0)
        self.lambda_max = float(lambda_max)
        self.rcond = rcond

    def solve(self, levels: Sequence[Level], lower: NDArray[np.float64] | None = None,
              upper: NDArray[np.float64] | None = None) -> PrioritySolution:
        n = levels[0].J.shape[1] if levels else 0
        tasks = [lv for lv in levels if not lv.objective]
        qd0 = np.zeros(n)
        for lv in levels:
            if lv.objective:
                qd0 = qd0 + lv.J.T @ lv.t
        if tasks:
            J = np.vstack([lv.J for lv in tasks])
            t = np.concatenate([lv.t for lv in tasks])
            d = decompose(J, rcond=self.rcond)
            lam = damping_factor(d.sigma_min, self.sigma0, self.lambda_max)
            qd = d.inverse(lam) @ t + qd0 - d.row_projector() @ qd0
            rank, smin = d.rank, d.sigma_min
        else:
            qd, rank, smin, lam = qd0, 0, 0.0, 0.0
        out = tuple(LevelResult(lv.name, 1.0, rank if not lv.objective else n - rank,
                                smin if not lv.objective else 0.0,
                                lam if not lv.objective else 0.0) for lv in levels)
        return PrioritySolution(qd, out)

    def __repr__(self) -> str:
        return f"GradientProjection(sigma0={self.sigma0}, lambda_max={self.lambda_max})"
