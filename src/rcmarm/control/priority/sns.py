"""``sns``: saturation in the null space (Flacco, De Luca & Khatib 2012, 2015), multi-task.

The null space of the levels above is carried as an orthonormal basis ``N`` (n, c), with the
projector ``P = N Nᵀ``, never as an n × n projector updated by subtraction. Every matrix the
method decomposes is then ``M P = (M N) Nᵀ``, whose SVD is that of the small ``M N = U S Wᵀ``
with right vectors ``N W``; the next basis is ``N W[:, rank:]``, orthonormal to working
precision. An updated projector ``P − v vᵀ`` accumulates rounding: a joint the levels above
have used up leaves a row of noise in P, which a rank decision can count as a direction, and
the lower levels then move the higher ones (observed on the arm: the RCM rate changed by up to
3e-2 m/s). The compiled step (``rcmarm._core.StackStep``, ``tp_level``) runs the same
algorithm with the same decisions, on the constants :meth:`SaturationInNullSpace.compile`
hands it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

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
    rate_bounds,
)

__all__ = ["SaturationInNullSpace", "MOVE_TOL", "SCALE_GAP", "task_scale"]

#: A joint moves with the level (counts in the task scale) when ``|a_j|`` exceeds this share
#: of the largest ``|a|`` of the free joints. An exact 0 (a joint parallel to a saturated one)
#: comes out as rounding noise of ~1e-16 of it, up to ~4e-11 with plain pseudo-inverses near
#: a singularity: relative, and far above that, so the decision never depends on it.
MOVE_TOL = 1e-8
#: A feasible interval of task scales ``[s_lo, s_hi]`` empty by less than this is rounding.
SCALE_GAP = 1e-9


def _in_basis(B: NDArray[np.float64], N: NDArray[np.float64], rcond: float) -> Decomposition:
    """The decomposition of ``M P = (M N) Nᵀ`` from ``B = M N`` (m, c): the SVD of B with its
    right vectors mapped back, ``Vt = Wᵀ Nᵀ`` (c, n). ``Vt[:rank]`` spans the row space of
    ``M P``, ``Vt[rank:]`` the rest of ``range(N)`` (:meth:`Decomposition.null_basis`)."""
    d = decompose(B, full=True, rcond=rcond)
    return d._replace(Vt=d.Vt @ N.T)


def task_scale(a: NDArray[np.float64], b: NDArray[np.float64], lb: NDArray[np.float64],
               ub: NDArray[np.float64], free: NDArray[np.bool_]) -> tuple[float, int]:
    """The largest s in [0, 1] with ``lb ≤ s a + b ≤ ub`` on the ``free`` joints (Flacco et
    al.'s task scaling factor) and the joint that limits it: ``(s, j)``, ``s = −1`` if no s is
    feasible, ``j = −1`` if no joint limits s below 1.

    Two rounding rules make the decisions independent of rounding noise (so that the compiled
    step, which rounds differently, decides the same): a margin ``lb − b`` or ``ub − b``
    within ``BOUND_TOL`` of 0 is 0 (a joint at its bound), and a joint moves with the level
    only when ``|a_j| > MOVE_TOL · max |a_free|``; the others must already be within their
    bounds (to ``BOUND_TOL``).
    """
    lo = lb - b
    hi = ub - b
    lo = np.where(np.abs(lo) <= BOUND_TOL, 0.0, lo)
    hi = np.where(np.abs(hi) <= BOUND_TOL, 0.0, hi)
    mag = np.abs(a)
    amax = float(mag[free].max()) if free.any() else 0.0
    moving = free & (mag > MOVE_TOL * amax)
    fixed = free & ~moving
    if np.any((lo[fixed] > 0.0) | (hi[fixed] < 0.0)):
        return -1.0, -1
    with np.errstate(divide="ignore", invalid="ignore"):
        s1 = np.where(moving, lo / a, -np.inf)
        s2 = np.where(moving, hi / a, np.inf)
    smin = np.where(moving, np.where(a < 0, s2, s1), -np.inf)
    smax = np.where(moving, np.where(a < 0, s1, s2), np.inf)
    s_lo = max(0.0, float(smin.max()))
    j = int(np.argmin(smax))  # the first of equal ones
    s_hi = float(smax[j])
    if s_hi >= 1.0:
        s_hi, j = 1.0, -1
    if s_hi < s_lo - SCALE_GAP or s_hi < 0.0:
        return -1.0, j
    return s_hi, j


def _saturate(N: NDArray[np.float64], qd_prev: NDArray[np.float64], sat: list[int],
              v_sat: NDArray[np.float64]
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Put the saturated joints at their bound values by a motion in range(N) (the null
    space of the levels above) and return ``(q̇_base, N̄)``: the rates with the saturated
    joints set, and an orthonormal basis of ``{x ∈ range(N): x_j = 0 for j saturated}``.

    With S the selection of the saturated joints and ``S P = (S N) Nᵀ``: ``q̇_base = q̇_prev
    + (S P)⁺ (v_S − S q̇_prev)``, ``N̄ = N W[:, rank:]`` from the SVD of the rows ``S N``.

    None when ``S P`` has lost rank: the last joint's rate is already fixed by the others
    (and by the levels above) at a value out of its bounds, so the saturations cannot all
    be met; a least-squares ``q̇_base`` would leave a saturated joint out of its bounds, and
    clipping it would change the levels above."""
    idx = np.asarray(sat, dtype=np.intp)
    d = _in_basis(N[idx], N, RCOND)
    if d.rank < len(sat):
        return None
    base = qd_prev + d.inverse() @ (v_sat[idx] - qd_prev[idx])
    return base, d.null_basis()


@dataclass(frozen=True)
class SaturationInNullSpace(PrioritySolver):
    """Strict priority under hard rate bounds by saturating joints and scaling tasks.

    For each level k (highest first), with q̇_{k−1} the rates of the levels above (within
    the bounds) and N_{k−1} an orthonormal basis of their null space (P_{k−1} = N Nᵀ):

    1. ``q̇_k = b + a`` with ``a = (J_k P̄)^# t_k`` and ``b = q̇_base − (J_k P̄)^# J_k q̇_base``,
       starting with no saturated joint (``P̄ = P_{k−1}``, ``q̇_base = q̇_{k−1}``).
    2. If a joint j leaves its bounds: compute the task scaling factor s (the largest
       s ≤ 1 with ``s a + b`` within the bounds, :func:`task_scale`) and keep the best
       configuration; saturate the joint that limits s (its rate is set to the bound it
       crosses, by a motion in the null space of the levels above, see :func:`_saturate`)
       and remove it from ``P̄``; repeat.
    3. When saturating a joint would cost the level rank (it can no longer be met as
       well), use the best scaled configuration: ``q̇_k = s* a* + b*``, the level's
       velocity scaled by s* < 1, its direction kept.

    ``N_k = N_{k−1} W[:, rank:]`` from the SVD ``J_k N_{k−1} = U S Wᵀ``. The result is within
    the bounds by construction and a level never changes the velocities of the levels above.
    The inverse ``^#`` is damped (as ``robust``) when ``damping`` is on, so q̇ stays bounded
    near singularities as well. Rates within ``BOUND_TOL`` of 0 are returned as exactly 0:
    they are the rounding of an exact 0 (a saturated joint at its limit), whose sign would
    otherwise decide whether the joint is reported blocked.

    Args:
        sigma0, lambda_max: the adaptive damping (see ``robust``); ``damping=False`` uses
            plain pseudo-inverses.
        damping: use the damping (True) or plain pseudo-inverses.
        rcond: relative threshold of the rank decisions of the levels.
    """

    sigma0: float = 0.02
    lambda_max: float = 0.02
    damping: bool = True
    rcond: float = RCOND

    name: ClassVar[str] = "sns"
    handles_bounds: ClassVar[bool] = True
    takes_rates: ClassVar[bool] = True

    def __post_init__(self) -> None:
        for f in ("sigma0", "lambda_max", "rcond"):
            v = getattr(self, f)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ControlError(f"sns: {f} must be a finite number, got {v!r}")
            object.__setattr__(self, f, float(v))
        if not (self.sigma0 > 0 and self.lambda_max >= 0):
            raise ControlError("sigma0 must be > 0 and lambda_max >= 0")
        if not 0.0 < self.rcond < 1.0:
            raise ControlError(f"sns: rcond must be in (0, 1), got {self.rcond}")
        if not isinstance(self.damping, (bool, np.bool_)):
            raise ControlError(f"sns: damping must be True or False, got {self.damping!r}")
        object.__setattr__(self, "damping", bool(self.damping))

    @property
    def lambda_in_use(self) -> float:
        """λ_max of the damped inverse: ``lambda_max``, or 0 without damping."""
        return self.lambda_max if self.damping else 0.0

    def replace(self, **changes: object) -> SaturationInNullSpace:
        """A copy with some parameters changed (``sns.replace(rcond=1e-8)``)."""
        bad = sorted(set(changes) - {f.name for f in dataclasses.fields(self)})
        if bad:
            raise ControlError(f"SaturationInNullSpace.replace: unknown parameter(s) "
                               f"{', '.join(bad)}; valid: sigma0, lambda_max, damping, rcond")
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]  # names checked

    def compile(self) -> tuple[str, dict[str, float]]:
        """The compiled core's form (:mod:`rcmarm.control.compiled`): ``("sns", {sigma0, the
        lambda_max in use, rcond, the saturation's rcond_sat, bound_tol (BOUND_TOL), move_tol
        (MOVE_TOL), s_gap (SCALE_GAP)})``, the keys of ``_core.StackStep``'s solver row."""
        return "sns", {"sigma0": self.sigma0, "lambda_max": self.lambda_in_use,
                       "rcond": self.rcond, "rcond_sat": RCOND, "bound_tol": BOUND_TOL,
                       "move_tol": MOVE_TOL, "s_gap": SCALE_GAP}

    def solve(self, levels: Sequence[Level], lower: NDArray[np.float64] | None = None,
              upper: NDArray[np.float64] | None = None) -> PrioritySolution:
        n = levels[0].J.shape[1] if levels else 0
        lb, ub = rate_bounds(n, lower, upper)
        qd, _, out = self._levels(levels, n, lb, ub)
        qd = np.where(np.abs(qd) <= BOUND_TOL, 0.0, qd)
        return PrioritySolution(qd, tuple(out))

    def prefix(self, levels: Sequence[Level], lower: NDArray[np.float64],
               upper: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The rates and null-space basis after ``levels``, as :meth:`solve` carries them to
        the next level (before the rounding of its result)."""
        qd, N, _ = self._levels(levels, lower.size, lower, upper)
        return qd, N

    def _levels(self, levels: Sequence[Level], n: int, lb: NDArray[np.float64],
                ub: NDArray[np.float64]
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], list[LevelResult]]:
        qd = np.zeros(n)
        N = np.eye(n)
        out = []
        for lv in levels:
            d0 = _in_basis(lv.J @ N, N, self.rcond)
            if lv.rates is not None:  # rows solved together (inequality.py): kept below
                qd, res = lv.rates, LevelResult(lv.name, 1.0, d0.rank, d0.sigma_min, 0.0)
            else:
                qd, res = self._level(lv, qd, N, d0, lb, ub)
            out.append(res)
            N = d0.null_basis()
        return qd, N, out

    def _level(self, lv: Level, qd_prev: NDArray[np.float64], N: NDArray[np.float64],
               d0: Decomposition, lb: NDArray[np.float64], ub: NDArray[np.float64]
               ) -> tuple[NDArray[np.float64], LevelResult]:
        J, t = lv.J, lv.t
        n = qd_prev.size
        if d0.rank == 0:
            return qd_prev, LevelResult(lv.name, 1.0, 0, 0.0, 0.0)
        lam_max = self.lambda_in_use
        sat: list[int] = []
        v_sat = np.zeros(n)
        free = np.ones(n, dtype=bool)
        best: tuple | None = None
        d, base = d0, qd_prev
        for _ in range(n + 1):
            lam = damping_factor(d.sigma_min, self.sigma0, lam_max)
            inv = d.inverse(lam)  # (n, m)
            a = inv @ t
            b = base - inv @ (J @ base)
            qd = a + b
            viol = free & ((qd < lb - BOUND_TOL) | (qd > ub + BOUND_TOL))
            if not viol.any():
                return (np.clip(qd, lb, ub),
                        LevelResult(lv.name, 1.0, d.rank, d.sigma_min, lam))
            s, j = task_scale(a, b, lb, ub, free)
            if s >= 0.0 and (best is None or s > best[0]):
                best = (s, a, b, d, lam)
            if j < 0:  # no joint limits s: take the worst violation
                over = np.where(free, np.maximum(lb - qd, qd - ub), -np.inf)
                j = int(np.argmax(over))
            v_sat[j] = ub[j] if qd[j] > ub[j] else lb[j]
            sat.append(j)
            free[j] = False
            saturated = _saturate(N, qd_prev, sat, v_sat)
            if saturated is None:
                break
            base, Nbar = saturated
            d = _in_basis(J @ Nbar, Nbar, self.rcond)
            if d.rank < d0.rank or not free.any():
                break
        if best is None:  # no feasible scaling at all: the level does nothing
            return qd_prev, LevelResult(lv.name, 0.0, d0.rank, d0.sigma_min, 0.0)
        s, a, b, d, lam = best
        return (np.clip(s * a + b, lb, ub),
                LevelResult(lv.name, float(s), d.rank, d.sigma_min, lam))
