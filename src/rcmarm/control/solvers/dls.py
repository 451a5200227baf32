"""Damped least squares with damping that grows as σ_min falls."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ... import _core
from ...exceptions import ControlError
from .base import Solution, Solver


def _finite(x: object) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and bool(np.isfinite(x))


def damping_factor(sigma_min: float, sigma0: float, lambda_max: float) -> float:
    """The adaptive damping: ``λ = λ_max sqrt(1 − (σ_min/σ₀)²)`` below σ₀, else 0 (Nakamura &
    Hanafusa 1986; Chiaverini 1997). Bounds ``|inverse| ≤ 1/(2λ)``. Shared by the task-priority
    solvers (``rcmarm.control.priority``)."""
    if sigma_min >= sigma0 or lambda_max <= 0.0:
        return 0.0
    return lambda_max * float(np.sqrt(1.0 - (sigma_min / sigma0) ** 2))


class DampedLeastSquares(Solver):
    """``q̇ = Jᵀ (J Jᵀ + λ² I)⁻¹ t`` with ``λ² = λ_max² (1 − (σ_min/σ₀)²)`` below σ₀, else 0.

    The damping law (Nakamura & Hanafusa 1986; Chiaverini 1997) leaves the solution exact away
    from singularities and bounds ``|q̇| ≤ |t| / (2λ)`` at and near them. Computed from the SVD
    so any J shape works: ``q̇ = Σ σᵢ/(σᵢ² + λ²) vᵢ uᵢᵀ t``.
    """

    name = "dls"

    def __init__(self, sigma0: float = 0.02, lambda_max: float = 0.02):
        # NaN and inf fail these tests too
        if not (_finite(sigma0) and sigma0 > 0 and _finite(lambda_max) and lambda_max >= 0):
            raise ControlError(f"DampedLeastSquares: sigma0 must be > 0 and lambda_max >= 0, got "
                               f"sigma0={sigma0!r}, lambda_max={lambda_max!r}")
        self.sigma0 = sigma0
        self.lambda_max = lambda_max

    def damping(self, sigma_min: float) -> float:
        return damping_factor(sigma_min, self.sigma0, self.lambda_max)

    def solve(self, J: NDArray[np.float64], t: NDArray[np.float64]) -> Solution:
        U, s, Vt = np.linalg.svd(J, full_matrices=False)
        m, k = J.shape
        # A rank-deficient shape (k < m) has min singular value of the k columns; with k >= m
        # the task's smallest singular value is s[m-1].
        smin = float(s[-1]) if s.size else 0.0
        lam = self.damping(smin)
        denom = s * s + lam * lam
        tiny = _core.CONSTANTS["tiny"]  # as the compiled step
        inv = np.where(denom > tiny, s / np.where(denom > tiny, denom, 1.0), 0.0)
        qd = Vt.T @ (inv * (U.T @ t))
        return Solution(qd, smin, float(lam))

    def __repr__(self) -> str:
        return f"DampedLeastSquares(sigma0={self.sigma0}, lambda_max={self.lambda_max})"
