"""The commanded end-effector twist from the pose error (eqs. 16–20)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..kinematics.so3 import log_so3
from .params import ResolvedRatesParams

__all__ = ["linear_velocity", "angular_velocity", "twist_from_poses"]


def linear_velocity(p_e: NDArray[np.float64], prm: ResolvedRatesParams) -> NDArray[np.float64]:
    """Eq. 17: zero inside p_eps, ``p_e/(n_t Δt)`` in the slow-down zone, else ``v_max`` along
    ``p_e``. ``p_e`` (3,) [m] → (3,) [m/s]."""
    d = float(np.linalg.norm(p_e))
    if d < prm.p_eps:
        return np.zeros(3)
    if d < prm.n_t * prm.v_max * prm.dt:
        return p_e / (prm.n_t * prm.dt)
    return prm.v_max * p_e / d


def angular_velocity(rotvec: NDArray[np.float64], prm: ResolvedRatesParams
                     ) -> NDArray[np.float64]:
    """Eq. 19 with the unit axis: ``rotvec = θ u`` (3,) [rad] → (3,) [rad/s].

    The draft writes ``θ η/(n_r Δt)`` and ``ω_max η`` with ``η = sin θ · u`` (eq. 18); that
    shrinks the rate by sin θ and stalls at θ = π. The unit axis ``u`` is used instead.
    """
    theta = float(np.linalg.norm(rotvec))
    if theta < prm.theta_eps:
        return np.zeros(3)
    if theta < prm.n_r * prm.w_max * prm.dt:
        return rotvec / (prm.n_r * prm.dt)
    return prm.w_max * rotvec / theta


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
