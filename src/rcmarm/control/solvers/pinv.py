"""Moore–Penrose pseudo-inverse (eq. 21)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .base import Solution, Solver


class PseudoInverse(Solver):
    """``q̇ = J⁺ t`` (eq. 21), minimum norm. Unbounded near singularities: prefer ``dls``.

    Singular values below ``rcond · σ_max`` are treated as zero (as numpy's pinv).
    """

    name = "pinv"

    def __init__(self, rcond: float = 1e-10):
        self.rcond = rcond

    def solve(self, J: NDArray[np.float64], t: NDArray[np.float64]) -> Solution:
        U, s, Vt = np.linalg.svd(J, full_matrices=False)
        keep = s > self.rcond * (s[0] if s.size else 0.0)
        inv = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
        qd = Vt.T @ (inv * (U.T @ t))
        return Solution(qd, float(s[-1]) if s.size else 0.0, 0.0)
