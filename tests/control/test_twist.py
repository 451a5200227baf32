"""The commanded twist: eq. 17 and eq. 19 zone by zone, and the robust orientation error."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rcmarm.control import ResolvedRatesParams
from rcmarm.control.twist import angular_velocity, linear_velocity, twist_from_poses

PRM = ResolvedRatesParams()


def _unit(rng):
    u = rng.normal(size=3)
    return u / np.linalg.norm(u)


def test_linear_zones(rng):
    p = PRM
    edge = p.n_t * p.v_max * p.dt  # start of the slow-down zone
    for _ in range(200):
        u = _unit(rng)
        d_in = rng.uniform(0, p.p_eps * 0.999)
        assert np.all(linear_velocity(d_in * u, p) == 0.0)
        d_mid = rng.uniform(p.p_eps, edge * 0.999)
        np.testing.assert_allclose(linear_velocity(d_mid * u, p), d_mid * u / (p.n_t * p.dt),
                                   rtol=1e-14)
        d_far = rng.uniform(edge, 1.0)
        v = linear_velocity(d_far * u, p)
        np.testing.assert_allclose(v, p.v_max * u, rtol=1e-12)
    # continuous at the zone edge: p_e/(n_t dt) = v_max there
    np.testing.assert_allclose(np.linalg.norm(linear_velocity(edge * (1 - 1e-12) * u, p)),
                               p.v_max, rtol=1e-9)


def test_angular_zones_use_the_unit_axis(rng):
    p = PRM
    edge = p.n_r * p.w_max * p.dt
    for _ in range(200):
        u = _unit(rng)
        assert np.all(angular_velocity(rng.uniform(0, p.theta_eps * 0.999) * u, p) == 0.0)
        th = rng.uniform(p.theta_eps, edge * 0.999)
        np.testing.assert_allclose(angular_velocity(th * u, p), th * u / (p.n_r * p.dt),
                                   rtol=1e-14)
        th = rng.uniform(edge, np.pi)
        np.testing.assert_allclose(angular_velocity(th * u, p), p.w_max * u, rtol=1e-12)


@pytest.mark.parametrize("theta", [1e-7, 0.3, 2.0, np.pi - 1e-6, np.pi - 1e-9])
def test_twist_from_poses_matches_scipy(rng, theta):
    for _ in range(50):
        u = _unit(rng)
        R_cur = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
        R_e = Rotation.from_rotvec(theta * u).as_matrix()
        X_cur, X_ref = np.eye(4), np.eye(4)
        X_cur[:3, :3], X_cur[:3, 3] = R_cur, rng.normal(size=3)
        X_ref[:3, :3], X_ref[:3, 3] = R_e @ R_cur, rng.normal(size=3)
        t, p_e, rv = twist_from_poses(X_ref, X_cur, PRM)
        np.testing.assert_allclose(p_e, X_ref[:3, 3] - X_cur[:3, 3], atol=1e-15)
        ref = Rotation.from_matrix(X_ref[:3, :3] @ X_cur[:3, :3].T).as_rotvec()
        if theta > np.pi - 1e-5:  # ±u are the same rotation at π: compare the angle, the line
            assert abs(np.linalg.norm(rv) - np.linalg.norm(ref)) < 1e-7
            assert abs(abs(rv @ ref) - np.linalg.norm(rv) * np.linalg.norm(ref)) < 1e-6
        else:
            np.testing.assert_allclose(rv, ref, atol=1e-9)
        if theta > 1.0:  # saturated: |ω| = ω_max even near π (the draft's η = sin θ u → 0)
            np.testing.assert_allclose(np.linalg.norm(t[3:]), PRM.w_max, rtol=1e-12)
