"""``sns``: saturation in the null space (Flacco, De Luca & Khatib 2012, 2015), multi-task."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ...exceptions import ControlError
from .base import (
    BOUND_TOL,
    RCOND,
    Decomposition,
    Level,
    LevelResult,
    PrioritySolution,
    PrioritySolver,
    damping_factor,
    decompose,
    max_feasible_scale,
    rate_bounds,
)

__all__ = ["SaturationInNullSpace"]


def _saturate(P: NDArray[np.float64], qd_prev: NDArray[np.float64], sat: list[int],
              v_sat: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Put the saturated joints at their bound values by a motion in range(P) (the null
    space of the levels above) and return ``(q̇_base, P̄)``: the rates with the saturated
    joints set, and the projector onto ``{x ∈ range(P): x_j = 0 for j saturated}``.

    With S the selection of the saturated joints: ``q̇_base = q̇_prev + (S P)⁺ (v_S −
    S q̇_prev)``, ``P̄ = P − (S P)⁺ (S P)``."""
    idx = np.asarray(sat, dtype=np.intp)
    d = decompose(P[idx])  # S P: the rows of P (P symmetric)
    base = qd_prev + d.inverse() @ (v_sat[idx] - qd_prev[idx])
    return base, P - d.row_projector()


class SaturationInNullSpace(PrioritySolver):
    """Strict priority under hard rate bounds by saturating joints and scaling tasks.

    For each level k (highest first), with q̇_{k−1} the rates of the levels above (within
    the bounds) and P_{k−1} the projector onto their null space:

    1. ``q̇_k = b + a`` with ``a = (J_k P̄)^# t_k`` and ``b = q̇_base − (J_k P̄)^# J_k q̇_base``,
       starting with no saturated joint (``P̄ = P_{k−1}``, ``q̇_base = q̇_{k−1}``).
    2. If a joint j leaves its bounds: compute the task scaling factor s (the largest
       s ≤ 1 with ``s a + b`` within the bounds) and keep the best configuration; saturate
       the joint that limits s (its rate is set to the bound it crosses, by a motion in
       the null space of the levels above, see :func:`_saturate`) and remove it from
       ``P̄``; repeat.
    3. When saturating a joint would cost the level rank (it can no longer be met as
       well), use the best scaled configuration: ``q̇_k = s* a* + b*``, the level's
       velocity scaled by s* < 1, its direction kept.

    ``P_k = P_{k−1} − (J_k P_{k−1})⁺ (J_k P_{k−1})``. The result is within the bounds by
    construction and a level never changes the velocities of the levels above. The
    inverse ``^#`` is damped (as ``robust``) when ``damping`` is on, so q̇ stays bounded
    near singularities as well.

    Args:
        sigma0, lambda_max: the adaptive damping (see ``robust``); ``damping=False`` uses
            plain pseudo-inverses.
        rcond: relative threshold of the rank decisions.
    """

    name = "sns"
    handles_bounds = True

    def __init__(self, sigma0: float = 0.02, lambda_max: float = 0.02, damping: bool = True,
                 rcond: float = RCOND):
        if not (sigma0 > 0 and lambda_max >= 0):
            raise ControlError("sigma0 must be > 0 and lambda_max >= 0")
        self.sigma0 = float(sigma0)
        self.lambda_max = float(lambda_max) if damping else 0.0
        self.rcond = rcond

    def solve(self, levels: Sequence[Level], lower: NDArray[np.float64] | None = None,
              upper: NDArray[np.float64] | None = None) -> PrioritySolution:
        n = levels[0].J.shape[1] if levels else 0
        lb, ub = rate_bounds(n, lower, upper)
        qd = np.zeros(n)
        P = np.eye(n)
        out = []
        for lv in levels:
            d0 = decompose(lv.J @ P, rcond=self.rcond)
            qd, res = self._level(lv, qd, P, d0, lb, ub)
            out.append(res)
            if d0.rank:
                P = P - d0.row_projector()
        return PrioritySolution(qd, tuple(out))

    def _level(self, lv: Level, qd_prev: NDArray[np.float64], P: NDArray[np.float64],
               d0: Decomposition, lb: NDArray[np.float64], ub: NDArray[np.float64]
               ) -> tuple[NDArray[np.float64], LevelResult]:
        J, t = lv.J, lv.t
        n = qd_prev.size
        if d0.rank == 0:
            return qd_prev, LevelResult(lv.name, 1.0, 0, 0.0, 0.0)
        sat: list[int] = []
        v_sat = np.zeros(n)
        free = np.ones(n, dtype=bool)
        best: tuple | None = None
        d, base = d0, qd_prev
        for _ in range(n + 1):
            lam = damping_factor(d.sigma_min, self.sigma0, self.lambda_max)
            inv = d.inverse(lam)  # (n, m)
            a = inv @ t
            b = base - inv @ (J @ base)
            qd = a + b
            viol = free & ((qd < lb - BOUND_TOL) | (qd > ub + BOUND_TOL))
            if not viol.any():
                return (np.clip(qd, lb, ub),
                        LevelResult(lv.name, 1.0, d.rank, d.sigma_min, lam))
            s, j = max_feasible_scale(a, b, lb, ub, free)
            if s >= 0.0 and (best is None or s > best[0]):
                best = (s, a, b, d, lam)
            if j < 0 or not free[j]:  # no joint limits s: take the worst violation
                over = np.where(free, np.maximum(lb - qd, qd - ub), -np.inf)
                j = int(np.argmax(over))
            v_sat[j] = ub[j] if qd[j] > ub[j] else lb[j]
            sat.append(j)
            free[j] = False
            base, Pbar = _saturate(P, qd_prev, sat, v_sat)
            d = decompose(J @ Pbar, rcond=self.rcond)
            if d.rank < d0.rank or not free.any():
                break
        if best is None:  # no feasible scaling at all: the level does nothing
            return qd_prev, LevelResult(lv.name, 0.0, d0.rank, d0.sigma_min, 0.0)
        s, a, b, d, lam = best
        return (np.clip(s * a + b, lb, ub),
                LevelResult(lv.name, float(s), d.rank, d.sigma_min, lam))

    def __repr__(self) -> str:
        return f"SaturationInNullSpace(sigma0={self.sigma0}, lambda_max={self.lambda_max})"
