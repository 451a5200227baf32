"""Velocity solvers: joint rates from a task Jacobian and a desired task velocity."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..frozen import Immutable

__all__ = ["Solver", "Solution"]


class Solution(NamedTuple):
    qd: NDArray[np.float64]  # (k,) joint rates
    sigma_min: float  # smallest singular value of J
    damping: float  # λ used (0 for the plain pseudo-inverse)


class Solver(Immutable, ABC):
    """Solves ``J q̇ ≈ t`` for q̇ (k,) given J (m, k) and t (m,)."""

    name: str = ""

    @abstractmethod
    def solve(self, J: NDArray[np.float64], t: NDArray[np.float64]) -> Solution:
        ...

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
