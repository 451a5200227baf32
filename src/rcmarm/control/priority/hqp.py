"""``hqp``: lexicographic hierarchical quadratic programming with hard rate bounds."""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..._optional import require
from ...exceptions import ControlError, MissingDependencyError
from .base import (
    BOUND_TOL,
    RCOND,
    Level,
    LevelResult,
    PrioritySolution,
    PrioritySolver,
    damping_factor,
    decompose,
    rate_bounds,
)

__all__ = ["HierarchicalQP"]


_NEEDS = ("qp", "the hqp algorithm", "qpsolvers and quadprog")


def _available_solvers() -> list[str]:
    with require(*_NEEDS):
        import qpsolvers

    return list(qpsolvers.available_solvers)


class HierarchicalQP(PrioritySolver):
    """One QP per level, each keeping the optimum of the levels above (lexicographic).

    Level k is solved over ``q̇ = q̇_{k−1} + Z_{k−1} u``, ``Z_{k−1}`` an orthonormal basis
    of the null space of ``[J_1; …; J_{k−1}]`` (so the levels above keep their achieved
    velocities exactly), with the rate bounds ``lower ≤ q̇ ≤ upper`` as inequalities:

    - if the unconstrained (damped) least-squares step is within the bounds it is taken
      (then the result equals ``robust``/``nullspace``);
    - else, if the level can be met exactly (``J_k Z_{k−1}`` full row rank), its velocity
      is **scaled**, not distorted: ``max s`` (as ``min (1 − s)² + ε|u|²``) subject to
      ``J_k q̇ = s t_k``, ``0 ≤ s ≤ 1`` and the bounds;
    - otherwise (or if that QP is infeasible or gives s = 0) the level is met in the
      least-squares sense: ``min |J_k q̇ − t_k|² + (λ² + ε)|u|²`` subject to the bounds.

    The achieved ``J_k q̇`` is then fixed for the levels below (``Z_k = Z_{k−1} N(J_k
    Z_{k−1})``).

    Args:
        solver: a qpsolvers backend (``quadprog``, ``proxqp``, ...); None picks quadprog
            if installed, else the first available.
        sigma0, lambda_max: adaptive damping of the least-squares steps (see ``robust``).
        regularization: ε, the small weight on |u|² that makes every QP strictly convex.
        rcond: relative threshold of the rank decisions.
    """

    name = "hqp"
    handles_bounds = True

    def __init__(self, solver: str | None = None, sigma0: float = 0.02,
                 lambda_max: float = 0.02, regularization: float = 1e-9,
                 rcond: float = RCOND):
        avail = _available_solvers()
        if solver is None:
            if not avail:
                raise MissingDependencyError("the hqp algorithm needs qpsolvers and quadprog: "
                                             "pip install 'rcmarm[qp]'")
            solver = "quadprog" if "quadprog" in avail else avail[0]
        elif solver not in avail:
            raise ControlError(f"QP solver {solver!r} is not available; installed: "
                               f"{', '.join(avail) or 'none'}")
        if not (sigma0 > 0 and lambda_max >= 0 and regularization > 0):
            raise ControlError("sigma0 and regularization must be > 0, lambda_max >= 0")
        self.solver = solver
        self.sigma0 = float(sigma0)
        self.lambda_max = float(lambda_max)
        self.eps = float(regularization)
        self.rcond = rcond
        # qpsolvers logs a warning for every infeasible problem; infeasibility is handled.
        logging.getLogger("qpsolvers").setLevel(logging.ERROR)

    def _qp(self, P: NDArray[np.float64], c: NDArray[np.float64], G: NDArray[np.float64],
            h: NDArray[np.float64], A: NDArray[np.float64] | None = None,
            b: NDArray[np.float64] | None = None) -> NDArray[np.float64] | None:
        """``min ½xᵀPx + cᵀx`` s.t. ``Gx ≤ h`` (infinite rows dropped), ``Ax = b``; None if
        infeasible."""
        with require(*_NEEDS):
            import qpsolvers

        keep = np.isfinite(h)
        return qpsolvers.solve_qp(P, c, G[keep], h[keep], A, b, solver=self.solver)

    def solve(self, levels: Sequence[Level], lower: NDArray[np.float64] | None = None,
              upper: NDArray[np.float64] | None = None) -> PrioritySolution:
        n = levels[0].J.shape[1] if levels else 0
        lb, ub = rate_bounds(n, lower, upper)
        qd = np.zeros(n)
        Z = np.eye(n)
        out = []
        for lv in levels:
            r = Z.shape[1]
            if r == 0:
                out.append(LevelResult(lv.name, 1.0, 0, 0.0, 0.0))
                continue
            A = lv.J @ Z  # (m, r)
            d = decompose(A, full=True, rcond=self.rcond)
            if d.rank == 0:
                out.append(LevelResult(lv.name, 1.0, 0, 0.0, 0.0))
                continue
            lam = damping_factor(d.sigma_min, self.sigma0, self.lambda_max)
            rhs = lv.t - lv.J @ qd
            u_free = d.inverse(lam) @ rhs
            x = qd + Z @ u_free
            s = 1.0
            u: NDArray[np.float64] | None
            if np.all(x >= lb - BOUND_TOL) and np.all(x <= ub + BOUND_TOL):
                u = u_free
            else:
                u = None
                if d.rank == A.shape[0]:
                    u, s = self._scaled(A, lv.t, lv.J @ qd, Z, qd, lb, ub)
                if u is None:
                    u_ls = self._least_squares(A, rhs, Z, qd, lb, ub, lam)
                    # None cannot happen with q̇_{k−1} feasible; stay safe
                    u = np.zeros(r) if u_ls is None else u_ls
                    full = float(np.linalg.norm(A @ u_free))
                    s = min(1.0, float(np.linalg.norm(A @ u)) / full) if full > 0 else 1.0
            qd = qd + Z @ u
            out.append(LevelResult(lv.name, float(s), d.rank, d.sigma_min, lam))
            Z = Z @ d.null_basis()
        return PrioritySolution(np.clip(qd, lb, ub), tuple(out))

    def _bounds_rows(self, Z: NDArray[np.float64], qd: NDArray[np.float64],
                     lb: NDArray[np.float64], ub: NDArray[np.float64], extra: int
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``G x ≤ h`` rows (2n) of ``lb ≤ qd + Z u ≤ ub`` for x = (u (r,), extra
        variables)."""
        n = Z.shape[0]
        Zx = np.hstack([Z, np.zeros((n, extra))])
        return np.vstack([Zx, -Zx]), np.concatenate([ub - qd, qd - lb])

    def _scaled(self, A: NDArray[np.float64], t: NDArray[np.float64],
                Jqd: NDArray[np.float64], Z: NDArray[np.float64], qd: NDArray[np.float64],
                lb: NDArray[np.float64], ub: NDArray[np.float64]
                ) -> tuple[NDArray[np.float64] | None, float]:
        """``max s`` s.t. ``A u − s t = −J q̇_{k−1}``, bounds, ``0 ≤ s ≤ 1``, with A = J_k Z
        (m, r); returns (u (r,), s) or (None, 0) if infeasible or s = 0."""
        r = Z.shape[1]
        H = np.diag(np.concatenate([np.full(r, 2.0 * self.eps), [2.0]]))
        c = np.zeros(r + 1)
        c[-1] = -2.0
        G, h = self._bounds_rows(Z, qd, lb, ub, 1)
        es = np.zeros((2, r + 1))
        es[0, -1], es[1, -1] = 1.0, -1.0
        G = np.vstack([G, es])
        h = np.concatenate([h, [1.0, 0.0]])
        Aeq = np.hstack([A, -t[:, None]])
        x = self._qp(H, c, G, h, Aeq, -Jqd)
        if x is None or x[-1] <= 1e-9:
            return None, 0.0
        return x[:r], float(min(1.0, x[-1]))

    def _least_squares(self, A: NDArray[np.float64], rhs: NDArray[np.float64],
                       Z: NDArray[np.float64], qd: NDArray[np.float64],
                       lb: NDArray[np.float64], ub: NDArray[np.float64], lam: float
                       ) -> NDArray[np.float64] | None:
        """``min |A u − rhs|² + (λ² + ε)|u|²`` s.t. the bounds; u (r,) or None."""
        r = Z.shape[1]
        H = 2.0 * (A.T @ A + (lam * lam + self.eps) * np.eye(r))
        c = -2.0 * (A.T @ rhs)
        G, h = self._bounds_rows(Z, qd, lb, ub, 0)
        return self._qp(H, c, G, h)

    def __repr__(self) -> str:
        return f"HierarchicalQP(solver={self.solver!r})"
