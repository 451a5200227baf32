"""``robust``: singularity-robust task priority (Chiaverini 1997), damped inverses."""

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

__all__ = ["SingularityRobust"]

FORMS = ("damped", "chiaverini")


class SingularityRobust(PrioritySolver):
    """Task priority with damped least-squares inverses, bounded near every singularity.

    ``form="damped"`` (default): the recursive method with the damped inverse of each
    projected Jacobian,

        ``q̇_k = q̇_{k−1} + (J_k P_{k−1})^{#λ_k} (t_k − J_k q̇_{k−1})``,

    ``λ_k = λ_max sqrt(1 − (σ_k/σ₀)²)`` when the smallest nonzero singular value σ_k of
    ``J_k P_{k−1}`` is below σ₀, else 0. Away from singularities it equals ``nullspace``;
    near a kinematic (level 1) or algorithmic (level k > 1) singularity the gain
    ``σ/(σ² + λ²)`` of each singular direction stays below
    ``max(1/σ₀, 1/(2λ_max sqrt(1 − λ_max²/σ₀²)))`` (1/σ₀ with the defaults σ₀ = λ_max)
    and falls to zero with σ: ``|q̇_k − q̇_{k−1}|`` is at most that gain times
    ``|t_k − J_k q̇_{k−1}|``. The
    projector ``P_k`` uses the undamped pseudo-inverse, so a lower level still never
    changes a higher one.

    ``form="chiaverini"``: Chiaverini's eq. 34 extended to k levels (as in null-space-based
    behavioural control): ``q̇ = Σ_k P_{k−1} J_k^{#λ} t_k``, each level solved alone by
    DLS and projected; the ill-conditioned ``J_k P_{k−1}`` is never inverted, so
    algorithmic singularities do not appear at all, at the price of a lower level being
    met only approximately even where it is compatible.

    The bounds are not used (the controller scales q̇ as a whole to respect them).

    Args:
        sigma0: σ₀, the singular value below which damping starts.
        lambda_max: λ_max, the largest damping.
        form: ``damped`` or ``chiaverini``.
        rcond: relative threshold of the rank decisions.
    """

    name = "robust"

    def __init__(self, sigma0: float = 0.02, lambda_max: float = 0.02, form: str = "damped",
                 rcond: float = RCOND):
        if form not in FORMS:
            raise ControlError(f"unknown robust form {form!r}; valid: {', '.join(FORMS)}")
        if not (sigma0 > 0 and lambda_max >= 0):
            raise ControlError("sigma0 must be > 0 and lambda_max >= 0")
        self.sigma0 = float(sigma0)
        self.lambda_max = float(lambda_max)
        self.form = form
        self.rcond = rcond

    def solve(self, levels: Sequence[Level], lower: NDArray[np.float64] | None = None,
              upper: NDArray[np.float64] | None = None) -> PrioritySolution:
        n = levels[0].J.shape[1] if levels else 0
        qd = np.zeros(n)
        P = np.eye(n)
        out = []
        for lv in levels:
            A = lv.J @ P  # (m, n)
            d = decompose(A, rcond=self.rcond)
            if self.form == "damped":
                lam = damping_factor(d.sigma_min, self.sigma0, self.lambda_max)
                if d.rank:
                    qd = qd + d.inverse(lam) @ (lv.t - lv.J @ qd)
                out.append(LevelResult(lv.name, 1.0, d.rank, d.sigma_min, lam))
            else:
                dj = decompose(lv.J, rcond=self.rcond)  # the level alone
                lam = damping_factor(dj.sigma_min, self.sigma0, self.lambda_max)
                if dj.rank:
                    qd = qd + P @ (dj.inverse(lam) @ lv.t)
                out.append(LevelResult(lv.name, 1.0, d.rank, d.sigma_min, lam))
            if d.rank:
                P = P - d.row_projector()
        return PrioritySolution(qd, tuple(out))

    def __repr__(self) -> str:
        return (f"SingularityRobust(sigma0={self.sigma0}, lambda_max={self.lambda_max}, "
                f"form={self.form!r})")
