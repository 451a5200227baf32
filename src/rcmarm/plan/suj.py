"""The dVRK set-up joints (SUJ): the passive chain that carries a PSM or the ECM, solved for a
port (docs/planning.md, "Set-up joints").

A :class:`Suj` is one arm's SUJ (:data:`~rcmarm.plan.suj_data.SUJ_CLASSIC`, the dVRK's
published kinematics): :meth:`Suj.base` is the arm's base pose in the cart's world frame for
the six SUJ joints q (``world_to_suj · DH(q) · tip_to_arm``, the dVRK's forward kinematics);
the SUJ and the arm on it are one chain. :func:`suj_setup` solves the SUJ joints, within their
limits, that put the arm's RCM on a port with its neutral instrument direction (roll and
pitch mid-range, :func:`rcmarm.study.setup.neutral_q`) along the port's inward normal: bounded
least squares (``scipy.optimize.least_squares``) from the dVRK's simulated start and a fixed
set of other starts; six joints for five conditions leave one free (the arm's turn about the
insertion axis), which the solver takes nearest to the start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import PlanError
from ..kinematics.se3 import inverse
from ..model.dh import _angle, dh_transform
from ..robot import Robot
from ..study.sampling import inward_axis
from ..study.setup import neutral_q
from .suj_data import SUJ_CLASSIC, SUJ_LOWER, SUJ_SOURCE, SUJ_UPPER

__all__ = ["Suj", "SujSetup", "suj_setup", "dvrk_suj"]

F = NDArray[np.float64]


def _frame(Rt: Any) -> F:
    R, t = Rt[0], Rt[1]
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = np.asarray(R, dtype=float), np.asarray(t, dtype=float)
    return T


@dataclass(frozen=True)
class Suj:
    """One arm's set-up joints: ``rows`` (alpha, A, theta, D, type, offset) modified DH
    [m, rad]; ``world_to_suj`` and ``tip_to_arm`` (4, 4); ``lower``/``upper`` (6,) the joint
    limits [m, rad]; ``start`` (6,) the first start of the solve; ``name``, ``source``."""

    name: str
    rows: tuple[tuple[float, float, float, float, str, float], ...]
    world_to_suj: F
    tip_to_arm: F
    lower: F
    upper: F
    start: F
    source: str = SUJ_SOURCE

    def base(self, q: ArrayLike) -> F:
        """The arm's base pose (4, 4) in the cart's world frame at SUJ joints q (6,)."""
        qq = np.asarray(q, dtype=float)
        T = self.world_to_suj.copy()
        for (alpha, a, theta, d, kind, off), qi in zip(self.rows, qq, strict=True):
            if kind == "prismatic":
                T = T @ dh_transform("modified", _angle(alpha), a, _angle(theta), d + off + qi)
            else:
                T = T @ dh_transform("modified", _angle(alpha), a, _angle(theta) + off + qi, d)
        return T @ self.tip_to_arm


def dvrk_suj(name: str, lower: ArrayLike | None = None, upper: ArrayLike | None = None) -> Suj:
    """The dVRK Classic SUJ of arm ``name`` (``ECM``, ``PSM1``, ``PSM2``, ``PSM3``), with the
    published simulated limits (:mod:`rcmarm.plan.suj_data`) unless ``lower``/``upper`` (6,)
    give the cart's own."""
    d = SUJ_CLASSIC.get(name)
    if d is None:
        raise PlanError(f"no dVRK SUJ {name!r} (valid: {', '.join(SUJ_CLASSIC)})")
    lo = np.array(SUJ_LOWER if lower is None else lower, dtype=float)
    hi = np.array(SUJ_UPPER if upper is None else upper, dtype=float)
    if lo.shape != (6,) or hi.shape != (6,) or not (np.all(np.isfinite(lo))
                                                   and np.all(np.isfinite(hi))
                                                   and np.all(lo < hi)):
        raise PlanError("SUJ limits must be six finite numbers each, lower < upper [m, rad]")
    start = np.clip(np.array(d["start"], dtype=float), lo, hi)
    return Suj(name, tuple(d["dh"]), _frame(d["world_to_suj"]),  # type: ignore[arg-type]
               _frame(d["tip_to_arm"]), lo, hi, start)


@dataclass(frozen=True)
class SujSetup:
    """A SUJ solved for a port: ``q`` (6,) the SUJ joints; ``base`` (4, 4) the arm's base in
    the patient frame; ``rcm_error`` [m]; ``direction_error`` [rad] (neutral instrument
    direction vs the inward normal); ``margin`` the joints' smallest distance to a limit as a
    share of their range (0..0.5); ``feasible``: both errors within tolerance."""

    q: F
    base: F
    rcm_error: float
    direction_error: float
    margin: float
    feasible: bool


def suj_setup(suj: Suj, robot: Robot, port: ArrayLike, inward: ArrayLike,
              cart: ArrayLike | None = None, *, tol: float = 1e-4,
              angle_tol: float = math.radians(0.5)) -> SujSetup:
    """Solve ``suj`` for a port (3,) [m] and its inward normal (3,), patient frame; ``cart``
    (4, 4) is the patient frame in the cart's world frame (default: the same). Feasible when
    the RCM is within ``tol`` [m] of the port and the neutral direction within ``angle_tol``
    [rad] of the normal, the joints within their limits (the solve is bounded)."""
    from scipy.optimize import least_squares

    arm = robot.arm
    if arm is None:
        raise PlanError("an arm on set-up joints needs an arm description")
    C = np.eye(4) if cart is None else np.asarray(cart, dtype=float)
    p = np.asarray(port, dtype=float)
    n = np.asarray(inward, dtype=float)
    if p.shape != (3,) or n.shape != (3,) or not (np.all(np.isfinite(p))
                                                 and np.all(np.isfinite(n))) \
            or np.linalg.norm(n) < 1e-12:
        raise PlanError("a port and its inward normal must be finite 3-vectors")
    n = n / np.linalg.norm(n)
    p_w = C[:3, :3] @ p + C[:3, 3]
    n_w = C[:3, :3] @ n
    X = robot.fk(neutral_q(robot))
    rcm_b = X[arm.rcm_frame, :3, 3]
    u_b = X[arm.instrument_frame, :3, :3] @ inward_axis(robot)

    def res(q: F) -> F:
        B = suj.base(q)
        return np.concatenate([B[:3, :3] @ rcm_b + B[:3, 3] - p_w, 0.3 * (B[:3, :3] @ u_b - n_w)])

    starts = [suj.start]
    mid = 0.5 * (suj.lower + suj.upper)
    for k in (1, 2, 3):  # the first revolute joints turned by a quarter turn each way
        for f in (0.5, -0.5):
            s = suj.start.copy()
            s[k] = np.clip(s[k] + f * math.pi, suj.lower[k], suj.upper[k])
            starts.append(s)
    starts.append(np.clip(mid, suj.lower, suj.upper))
    best: tuple[float, F] | None = None
    for s in starts:
        r = least_squares(res, s, bounds=(suj.lower, suj.upper), xtol=1e-12, ftol=1e-12,
                          gtol=1e-12, max_nfev=100)
        cost = float(np.linalg.norm(r.fun))
        if best is None or cost < best[0] - 1e-12:
            best = (cost, r.x)
        if np.linalg.norm(r.fun[:3]) <= 0.1 * tol \
                and np.linalg.norm(r.fun[3:]) / 0.3 <= 0.1 * angle_tol:
            break  # on the port and along the normal: no other start can do better enough
    assert best is not None
    q = np.clip(best[1], suj.lower, suj.upper)
    B = suj.base(q)
    e_p = float(np.linalg.norm(B[:3, :3] @ rcm_b + B[:3, 3] - p_w))
    e_d = float(math.acos(max(-1.0, min(1.0, float((B[:3, :3] @ u_b) @ n_w)))))
    span = suj.upper - suj.lower
    margin = float(np.min(np.minimum(q - suj.lower, suj.upper - q) / span))
    return SujSetup(q, inverse(C) @ B, e_p, e_d, margin, e_p <= tol and e_d <= angle_tol)
