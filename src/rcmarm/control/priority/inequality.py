"""The rows of a prioritized inequality solved together (issue #26): an exact active-set QP.

A level of prioritized inequalities (the safety tasks of docs/safety.md) bounds ``A q̇ ≥ lo``
(m rows) below the levels above it, whose rates are ``q̇_prev`` and whose null space has the
orthonormal basis ``N`` (n, c). The level takes the rates closest to ``q̇_des`` (what the
whole stack asked for without the inequalities) that meet every row and the joint-rate
bounds, without touching the levels above:

    min ½ |q̇ − q̇_des|²   over q̇ = q̇_prev + N z,
    s.t.  A q̇ ≥ lo,  lb ≤ q̇ ≤ ub.

In z: ``min ½ |z − z₀|²`` with ``z₀ = Nᵀ (q̇_des − q̇_prev)`` and constraints ``G z ≥ h``, a
strictly convex QP solved by the dual active-set method of Goldfarb & Idnani (1983) with the
identity Hessian: it starts at the unconstrained optimum z₀ and adds the most violated
constraint, dropping those whose multiplier would turn negative, until none is violated. Its
optimum is unique, so the order in which ties are broken does not change it; the decisions are
tolerances far above rounding (:data:`ACTIVE_TOL`, :data:`DEP_TOL`). When the rows cannot all
be met (their bounds conflict under the joint-rate bounds and the levels above), the method
finds no feasible point and the QP is solved again with one slack per row, weight
``1 / SLACK_SIGMA²`` (the joint-rate bounds stay hard): the least violation, nearly first.

The compiled core runs the same algorithm (``tp_ineq`` in ``src/rcmarm/_core/sns.c``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ... import _core

__all__ = ["ACTIVE_TOL", "DEP_TOL", "DEP_R", "SLACK_SIGMA", "project", "inequality_level"]

#: A constraint is violated (enters the active set) below ``−ACTIVE_TOL`` [m/s, rad/s], and a
#: row binds (the levels below keep it) within ``ACTIVE_TOL`` of its bound: the compiled core's
#: RATE_TOL, far above rounding.
ACTIVE_TOL = _core.RATE_TOL
#: A constraint is linearly dependent on the active ones when the squared norm of its normal
#: projected off their span is below this share of its squared norm (an angle below 1e-6 rad).
DEP_TOL = 1e-12
#: A constraint's coefficient in the new one's normal blocks the step only above this share
#: (of the normals' lengths): a smaller one is the rounding of 0.
DEP_R = 1e-9
#: The slack of a row in the QP whose rows conflict: a violation v costs ``½ (v / σ)²``.
SLACK_SIGMA = 1e-2
#: At most this many steps of the active-set method per constraint (it ends in far fewer).
STEPS_PER_CONSTRAINT = 4

F = NDArray[np.float64]


def project(G: F, h: F, z0: F, sig2: F, reach2: float = np.inf, tol: float = ACTIVE_TOL
            ) -> tuple[F, bool]:
    """``min ½ |z − z₀|² + ½ Σ w_i² s.t. G z + σ_i w ≥ h`` (``sig2 = σ²`` per constraint,
    0: hard) by Goldfarb–Idnani's dual method: ``(z, feasible)``. ``feasible`` False when the
    hard constraints have no common point (z is then the last iterate). ``reach2``: the
    objective (twice) of some feasible point bounds the optimum's, and the method's objective
    only grows: beyond it the constraints have no common point (also where nearly dependent
    rows with conflicting bounds would have it wander off to huge rates)."""
    m, c = G.shape
    u = np.zeros(m)  # the multipliers; z = z0 + Gᵀ u, and a soft row's slack is σ² u
    act: list[int] = []
    z = z0.copy()
    for _ in range(STEPS_PER_CONSTRAINT * (m + c) + 8):
        s = G @ z + sig2 * u - h
        s[act] = np.inf
        p = int(np.argmin(s)) if m else 0
        if m == 0 or s[p] >= -tol:
            return z, True
        while True:  # add p: partial steps drop constraints until it is active
            A = G[act]
            gp = G[p]
            if act:
                K = A @ A.T + np.diag(sig2[act])
                r = np.linalg.solve(K, A @ gp)
                dz = gp - A.T @ r
            else:
                r = np.zeros(0)
                dz = gp
            q = float(dz @ dz + sig2[p] + np.sum(sig2[act] * r * r))
            sp = float(gp @ z + sig2[p] * u[p] - h[p])
            t2 = -sp / q if q > DEP_TOL * float(gp @ gp + sig2[p]) else np.inf
            t1, k = np.inf, -1
            gn = DEP_R * float(np.sqrt(gp @ gp + sig2[p]))
            for i, j in enumerate(act):  # a coefficient that is rounding noise does not block
                if (r[i] * float(np.sqrt(G[j] @ G[j] + sig2[j])) > gn
                        and u[j] / r[i] < t1):
                    t1, k = u[j] / r[i], i
            if t1 == np.inf and t2 == np.inf:
                return z, False  # p cannot be met with the active ones: infeasible
            t = min(t1, t2)
            if act:
                u[act] -= t * r
            u[p] += t
            z = z0 + G.T @ u
            if float((z - z0) @ (z - z0) + sig2 @ (u * u)) > reach2:
                return z, False
            if t2 <= t1:
                act.append(p)
                break
            u[act[k]] = 0.0
            del act[k]
    return z, True


def reach2(f: float) -> float:
    """The bound of :func:`project`'s objective from a feasible point's ``f``, with room for
    rounding (a feasible problem's optimum stays well inside it)."""
    return f * (1.0 + 1e-6) + 1e-12


def inequality_level(A: F, lo: F, up: F, qd_prev: F, N: F, qd_des: F, lb: F, ub: F
                     ) -> tuple[F, NDArray[np.bool_]]:
    """One level of prioritized inequalities ``lo ≤ A q̇ ≤ up`` (rows with infinite bounds are
    free) below levels with rates ``qd_prev`` and null-space basis ``N`` (n, c), joint-rate
    bounds ``lb ≤ q̇ ≤ ub``: the rates closest to ``qd_des`` that meet them (the module's
    QP) and the rows that bind there (within :data:`ACTIVE_TOL` of a bound, or violated: the
    levels below keep their rates)."""
    rows: list[tuple[int, float, float]] = []
    for i in range(A.shape[0]):  # a row's lower bound, then its upper (none in the core)
        if np.isfinite(lo[i]):
            rows.append((i, 1.0, lo[i]))
        if np.isfinite(up[i]):
            rows.append((i, -1.0, -up[i]))
    nr = len(rows)
    gs, hs = [], []
    for i, sg, b in rows:
        gs.append(sg * (A[i] @ N))
        hs.append(b - sg * float(A[i] @ qd_prev))
    for j in range(qd_prev.size):  # the joint-rate bounds, hard
        if np.isfinite(lb[j]):
            gs.append(N[j].copy())
            hs.append(lb[j] - qd_prev[j])
        if np.isfinite(ub[j]):
            gs.append(-N[j])
            hs.append(qd_prev[j] - ub[j])
    c = N.shape[1]
    G = np.array(gs).reshape(len(gs), c)
    h = np.array(hs)
    z0 = N.T @ (qd_des - qd_prev)
    sig2 = np.zeros(len(hs))
    # a feasible point is within the rate bounds: its distance from qd_des bounds the optimum's
    far = np.maximum(ub - qd_des, qd_des - lb)
    z, ok = project(G, h, z0, sig2, reach2(float(far @ far)))
    if not ok:  # the rows conflict: the least violation
        sig2[:nr] = SLACK_SIGMA ** 2
        # qd_prev (z = 0) with each row's slack is a feasible point of this one
        v = np.maximum(h[:nr], 0.0)
        z, ok = project(G, h, z0, sig2, reach2(float(z0 @ z0 + v @ v / SLACK_SIGMA ** 2)))
        if not ok:  # (rounding): stay with the levels above
            z = np.zeros(c)
    qd = np.clip(qd_prev + N @ z, lb, ub)  # on the bounds it reached, to rounding
    bind = np.zeros(A.shape[0], dtype=bool)
    for i, sg, b in rows:
        if sg * float(A[i] @ qd) - b <= ACTIVE_TOL:
            bind[i] = True
    return qd, bind
