"""Prioritized velocity solvers: joint rates from a stack of tasks and rate bounds.

Level k of the stack is ``J_k q̇ = t_k`` (J_k (m_k, n), t_k (m_k,)); level 1 has the highest
priority. Bounds ``lower ≤ q̇ ≤ upper`` (n,) hold the joint limits (position limits through
Δt, and velocity limits) and are expected to contain q̇ = 0. A solver returns q̇ (n,) and,
per level, the scale it applied to t_k to respect the bounds and the rank, smallest
singular value and damping of the projected Jacobian ``J_k P_{k−1}``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ... import _core
from ..frozen import Immutable
from ..solvers.dls import damping_factor  # the one damping law of rcmarm

__all__ = ["Level", "LevelResult", "PrioritySolution", "PrioritySolver", "Decomposition",
           "decompose", "damping_factor", "rate_bounds", "max_feasible_scale", "RCOND",
           "BOUND_TOL"]

#: Singular values below ``RCOND · max(1, σ_max)`` count as zero (rank decisions).
RCOND = 1e-10
#: Bound violations up to this many rad/s (m/s) are rounding, not violations; a margin or a
#: rate this close to 0 is 0. The compiled core's RATE_TOL (1e-9): far above the rounding noise
#: of rates near a singularity, so both backends, on any CPU, decide the same (see _core/core.h).
BOUND_TOL = _core.RATE_TOL


class Level(NamedTuple):
    """One priority level: ``J q̇ = t``.

    ``J`` (m, n) over all actuated joints, ``t`` (m,) desired task velocity, ``name`` its
    label, ``objective`` True for a gradient objective (``J`` rows of the identity).
    ``rates`` (n,): the level's rates are given (the rows of a prioritized inequality solved
    together, :mod:`.inequality`: they meet the levels above, the bounds and ``J q̇ = t``);
    the level only keeps its rows ``J`` for the levels below. ``sns`` takes them as they are;
    the other algorithms solve ``J q̇ = t`` as an equality level.
    """

    name: str
    J: NDArray[np.float64]
    t: NDArray[np.float64]
    objective: bool = False
    rates: NDArray[np.float64] | None = None


@dataclass(frozen=True)
class LevelResult:
    """What a solver did at one level.

    Attributes:
        name: the level's label.
        scale: factor s in [0, 1] the level's velocity was multiplied by to respect the
            bounds (1: not slowed). For a level the bounds force to be solved in the
            least-squares sense (hqp), the ratio of the achieved to the demanded change.
        rank: rank of the projected Jacobian ``J_k P_{k−1}`` (what the level can still do).
        sigma_min: its smallest nonzero singular value (0 if the rank is 0).
        damping: λ of the damped inverse (0 if none).
    """

    name: str
    scale: float = 1.0
    rank: int = 0
    sigma_min: float = 0.0
    damping: float = 0.0


class PrioritySolution(NamedTuple):
    qd: NDArray[np.float64]  # (n,) joint rates [rad/s, m/s]
    levels: tuple[LevelResult, ...]


class PrioritySolver(Immutable, ABC):
    """Computes q̇ (n,) for a stack of levels and rate bounds.

    Attributes:
        name: registry key.
        handles_bounds: True if the result satisfies the bounds by construction; the
            controller scales the others' q̇ as a whole (direction kept) to respect them.
    """

    name: ClassVar[str] = ""
    handles_bounds: ClassVar[bool] = False
    #: True if the solver takes a level's given ``rates`` (:class:`Level`) as they are.
    takes_rates: ClassVar[bool] = False

    @abstractmethod
    def solve(self, levels: Sequence[Level], lower: NDArray[np.float64] | None = None,
              upper: NDArray[np.float64] | None = None) -> PrioritySolution:
        """q̇ for the stack ``levels`` (highest priority first) within the bounds."""

    def prefix(self, levels: Sequence[Level], lower: NDArray[np.float64],
               upper: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """What the levels below ``levels`` start from: ``(q̇ (n,), N (n, c))``, the rates of
        ``levels`` and an orthonormal basis of their null space (each level's rows projected
        into the null space of those above, rank by :data:`RCOND`)."""
        n = lower.size
        N = np.eye(n)
        for lv in levels:
            d = decompose(lv.J @ N, full=True)
            N = N @ d.Vt[d.rank:].T
        qd = self.solve(levels, lower, upper).qd if levels else np.zeros(n)
        return qd, N

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class Decomposition(NamedTuple):
    """Thin SVD ``A = U diag(s) Vt`` of a (m, n) matrix with its numerical rank r."""

    U: NDArray[np.float64]
    s: NDArray[np.float64]
    Vt: NDArray[np.float64]
    rank: int

    @property
    def sigma_min(self) -> float:
        """Smallest nonzero singular value (σ_r), 0 if the rank is 0."""
        return float(self.s[self.rank - 1]) if self.rank else 0.0

    def inverse(self, damping: float = 0.0) -> NDArray[np.float64]:
        """(n, m) ``Σ_{i<r} σ_i/(σ_i² + λ²) v_i u_iᵀ``: the pseudo-inverse (λ = 0) or the
        damped least-squares inverse restricted to the numerical range."""
        r = self.rank
        s = self.s[:r]
        return (self.Vt[:r].T * (s / (s * s + damping * damping))) @ self.U[:, :r].T

    def row_projector(self) -> NDArray[np.float64]:
        """(n, n) ``A⁺A = V_r V_rᵀ``, the orthogonal projector onto the row space."""
        V = self.Vt[:self.rank]
        return V.T @ V

    def null_basis(self) -> NDArray[np.float64]:
        """(n, n − r) orthonormal basis of the null space (needs the full SVD)."""
        return self.Vt[self.rank:].T


def decompose(A: NDArray[np.float64], full: bool = False, rcond: float = RCOND
              ) -> Decomposition:
    """SVD of A with the numerical rank (σ > rcond · max(1, σ_max)). ``full`` keeps all n
    right singular vectors (for :meth:`Decomposition.null_basis`)."""
    if A.size == 0:
        n = A.shape[1]
        return Decomposition(np.zeros((A.shape[0], 0)), np.zeros(0), np.eye(n), 0)
    U, s, Vt = np.linalg.svd(A, full_matrices=full)
    tol = rcond * max(1.0, float(s[0]))
    return Decomposition(U, s, Vt, int(np.count_nonzero(s > tol)))


def rate_bounds(n: int, lower: NDArray[np.float64] | None, upper: NDArray[np.float64] | None
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Joint-rate bounds (n,), (n,): the given ones, or unbounded where None."""
    return (np.full(n, -np.inf) if lower is None else lower,
            np.full(n, np.inf) if upper is None else upper)


def max_feasible_scale(a: NDArray[np.float64], b: NDArray[np.float64],
                       lower: NDArray[np.float64], upper: NDArray[np.float64],
                       free: NDArray[np.bool_] | None = None) -> tuple[float, int]:
    """The largest s in [0, 1] with ``lower ≤ s a + b ≤ upper`` on the ``free`` joints
    (Flacco et al.'s task scaling factor), and the joint that limits it.

    Returns ``(s, j)``; ``s = −1`` if no s in [0, 1] is feasible; ``j = −1`` if no joint
    limits s below 1.
    """
    if free is None:
        free = np.ones(a.size, dtype=bool)
    lo = lower - b
    hi = upper - b
    moving = free & (np.abs(a) > 1e-15)
    fixed = free & ~moving
    if np.any((lo[fixed] > BOUND_TOL) | (hi[fixed] < -BOUND_TOL)):
        return -1.0, -1
    with np.errstate(divide="ignore", invalid="ignore"):
        s1 = np.where(moving, lo / a, -np.inf)
        s2 = np.where(moving, hi / a, np.inf)
    smin = np.where(a < 0, s2, s1)
    smax = np.where(a < 0, s1, s2)
    smax = np.where(moving, smax, np.inf)
    smin = np.where(moving, smin, -np.inf)
    s_lo = max(0.0, float(smin.max()) if smin.size else 0.0)
    j = int(np.argmin(smax)) if smax.size else -1
    s_hi = float(smax[j]) if j >= 0 else np.inf
    if s_hi >= 1.0:
        s_hi, j = 1.0, -1
    if s_hi < s_lo - 1e-12 or s_hi < 0.0:
        return -1.0, j
    return s_hi, j
