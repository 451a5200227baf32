"""The commanded twist: eq. 17 and eq. 19 zone by zone, and the robust orientation error."""

from __future__ import annotations

import math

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


# ---------------------------------------------------------------- no overflow (issue #9)
@pytest.mark.parametrize("d", [1e155, 1e200, 1e300, 1.7e308])
def test_far_errors_saturate_without_overflow(rng, d):
    """|p_e| from 1e155 m on squares beyond the float range: the twist is still v_max (ω_max)
    along the error, never 0 (it used to read the error as converged)."""
    for _ in range(20):
        u = _unit(rng)
        np.testing.assert_allclose(linear_velocity(d * u, PRM), PRM.v_max * u, rtol=1e-12)
        np.testing.assert_allclose(angular_velocity(d * u, PRM), PRM.w_max * u, rtol=1e-12)
    X_ref = np.eye(4)
    X_ref[:3, 3] = [d, 0.0, -d]
    t, p_e, _ = twist_from_poses(X_ref, np.eye(4), PRM)
    np.testing.assert_allclose(t[:3], PRM.v_max * np.array([1, 0, -1]) / np.sqrt(2),
                               rtol=1e-12)


def test_an_error_beyond_the_float_range_points_along_it():
    v = linear_velocity(np.array([np.inf, -np.inf, 1.0]), PRM)  # e.g. 1.7e308 − (−1.7e308)
    np.testing.assert_allclose(v, PRM.v_max * np.array([1, -1, 0]) / np.sqrt(2), rtol=1e-12)


def test_tiny_errors_do_not_underflow_into_a_wrong_zone():
    p = ResolvedRatesParams(p_eps=1e-300, theta_eps=1e-300)
    e = np.array([3e-200, 4e-200, 0.0])  # |e|² underflows to 0
    np.testing.assert_allclose(linear_velocity(e, p), e / (p.n_t * p.dt), rtol=1e-12)


@pytest.mark.parametrize("dt", [1e-300, 1e-3, 1e308])
@pytest.mark.parametrize("limit", [1e-300, 0.05, 1e308])
@pytest.mark.parametrize("cycles", [1.0, 50.0, 1e308])
def test_extreme_parameters_keep_the_zones(dt, limit, cycles):
    """Finite, never above the limit, along the error, and zero only inside the tolerance,
    for parameters up to 1e308 (``n_t·v_max·Δt`` and ``v_max·p_e`` used to overflow)."""
    p = ResolvedRatesParams(dt=dt, v_max=limit, w_max=limit, n_t=cycles, n_r=cycles)
    u = np.array([2.0, -1.0, 2.0]) / 3.0
    for d in (2e-4, 0.037, 1.0, 1e3, 1e200):
        for fn, lim, eps in ((linear_velocity, p.v_max, p.p_eps),
                             (angular_velocity, p.w_max, p.theta_eps)):
            v = fn(d * u, p)
            assert np.all(np.isfinite(v))
            if d < eps:
                assert np.all(v == 0.0)
                continue
            assert math.hypot(*v) <= lim * (1 + 1e-12)
            slow = d / cycles / dt  # the slow-down speed
            if slow >= lim:  # cruise: exactly the limit along the error
                np.testing.assert_allclose(v / lim, u, rtol=1e-12)
            elif slow > 1e-290:  # the slow-down zone (above the subnormal range)
                np.testing.assert_allclose(v, d * u / cycles / dt, rtol=1e-12)
