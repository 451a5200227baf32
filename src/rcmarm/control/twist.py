"""The commanded end-effector twist from the pose error (eqs. 16–20)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..kinematics.so3 import log_so3
from .params import ResolvedRatesParams

__all__ = ["linear_velocity", "angular_velocity", "twist_from_poses", "with_feedforward",
           "feedforward_twist"]


def _norm3(v: NDArray[np.float64]) -> float:
    """|v| of a 3-vector without overflow or underflow in the squares (``math.hypot``): the
    norm of an error 1e200 m long is 1e200, not inf."""
    return math.hypot(v[0], v[1], v[2])


def _saturated(e: NDArray[np.float64], eps: float, cycles: float, limit: float,
               dt: float) -> NDArray[np.float64]:
    """The three zones of eqs. 17 and 19 for an error ``e`` (3,): zero inside ``eps``,
    ``e/(cycles Δt)`` while that is slower than ``limit``, else ``limit`` along ``e``.

    Written so that no intermediate overflows for finite inputs up to 1.8e308 (errors and
    parameters alike): the slow-down speed is ``|e|/cycles/Δt`` (never the product
    ``cycles·limit·Δt``), the cruise velocity ``(e/|e|)·limit``. An error longer than the float
    range (components near 1e308, or infinite: a difference of two coordinates beyond the
    range) points along its scaled-down direction.
    """
    d = _norm3(e)
    if d < eps:  # (NaN compares false)
        return np.zeros(3)
    if math.isnan(d):  # NaN in, NaN out (targets holding NaN are refused before this)
        return np.full(3, math.nan)
    if math.isinf(d):  # |e| beyond the float range: the direction from e scaled down
        big = np.isinf(e)
        u = np.where(big, np.sign(e), 0.0) if big.any() else e / float(np.abs(e).max())
        return u * (limit / _norm3(u))
    if d / cycles / dt < limit:  # the slow-down zone (eq. 17: |e| < cycles·limit·Δt)
        return e / cycles / dt
    return (e / d) * limit


def linear_velocity(p_e: NDArray[np.float64], prm: ResolvedRatesParams) -> NDArray[np.float64]:
    """Eq. 17: zero inside p_eps, ``p_e/(n_t Δt)`` in the slow-down zone, else ``v_max`` along
    ``p_e``. ``p_e`` (3,) [m] → (3,) [m/s]. Overflow-free: a target 1e200 m away gets
    ``v_max`` toward it."""
    return _saturated(p_e, prm.p_eps, prm.n_t, prm.v_max, prm.dt)


def angular_velocity(rotvec: NDArray[np.float64], prm: ResolvedRatesParams
                     ) -> NDArray[np.float64]:
    """Eq. 19 with the unit axis: ``rotvec = θ u`` (3,) [rad] → (3,) [rad/s].

    The draft writes ``θ η/(n_r Δt)`` and ``ω_max η`` with ``η = sin θ · u`` (eq. 18); that
    shrinks the rate by sin θ and stalls at θ = π. The unit axis ``u`` is used instead.
    """
    return _saturated(rotvec, prm.theta_eps, prm.n_r, prm.w_max, prm.dt)


def twist_from_poses(X_ref: NDArray[np.float64], X_cur: NDArray[np.float64],
                     prm: ResolvedRatesParams):
    """Commanded twist ``t = [v; ω]`` (6,) (eq. 20) and the errors.

    Returns ``(t, p_e, rotvec)``: the twist, the position error ``p_ref − p`` (eq. 16) [m] and
    the rotation error ``θ u = log(R_ref Rᵀ)`` [rad] (eqs. 16, 18), all in the base frame.
    """
    p_e = X_ref[:3, 3] - X_cur[:3, 3]
    rotvec = log_so3(X_ref[:3, :3] @ X_cur[:3, :3].T)
    t = np.concatenate([linear_velocity(p_e, prm), angular_velocity(rotvec, prm)])
    return t, p_e, rotvec


def with_feedforward(t: NDArray[np.float64], ff: NDArray[np.float64], limit: float
                     ) -> NDArray[np.float64]:
    """The reference's velocity ``ff`` (3,) added to the proportional term ``t`` (3,) of
    eq. 17 or 19, then saturated along the sum: ``ff + t``, scaled down (direction kept) to
    ``|ff + t| ≤ limit`` (v_max [m/s] or ω_max [rad/s]). A new array."""
    v = t + ff
    d = _norm3(v)
    if d > limit:
        v = v * (limit / d)
    return v


def feedforward_twist(t: NDArray[np.float64], ff: NDArray[np.float64] | None,
                      prm: ResolvedRatesParams) -> NDArray[np.float64]:
    """A 6-row twist ``[v; ω]`` with the feedforward ``ff`` (6,) (None: ``t`` unchanged):
    ``[sat(v + ff_v, v_max); sat(ω + ff_ω, ω_max)]`` (:func:`with_feedforward`)."""
    if ff is None:
        return t
    return np.concatenate([with_feedforward(t[:3], ff[:3], prm.v_max),
                           with_feedforward(t[3:], ff[3:], prm.w_max)])
