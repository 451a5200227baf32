"""Joint-rate solvers: pseudo-inverse (eq. 21) and damped least squares."""

from __future__ import annotations

import numpy as np

from rcmarm.control.solvers import DampedLeastSquares, PseudoInverse


def test_pinv_matches_numpy(rng):
    for shape in [(6, 6), (6, 11), (5, 5), (6, 4)]:
        J = rng.normal(size=shape)
        t = rng.normal(size=shape[0])
        np.testing.assert_allclose(PseudoInverse().solve(J, t).qd, np.linalg.pinv(J) @ t,
                                   atol=1e-12)


def test_dls_is_exact_away_from_singularities(rng):
    s = DampedLeastSquares(sigma0=0.02, lambda_max=0.02)
    for _ in range(50):
        J = rng.normal(size=(6, 6)) + 3 * np.eye(6)
        if np.linalg.svd(J, compute_uv=False)[-1] < 0.05:
            continue
        t = rng.normal(size=6)
        sol = s.solve(J, t)
        assert sol.damping == 0.0
        np.testing.assert_allclose(J @ sol.qd, t, atol=1e-10)


def test_dls_bounded_at_and_near_singularity():
    s = DampedLeastSquares(sigma0=0.02, lambda_max=0.02)
    t = np.ones(6)
    bound = np.linalg.norm(t) / (2 * 0.02)
    for eps in [1e-2, 1e-4, 1e-8, 0.0]:
        J = np.diag([1, 1, 1, 1, 1, eps])
        sol = s.solve(J, t)
        assert np.all(np.isfinite(sol.qd))
        assert np.linalg.norm(sol.qd) <= bound + np.sqrt(5) + 1e-9
        assert abs(sol.sigma_min - eps) < 1e-15
        # the plain pseudo-inverse blows up like 1/eps where eps > 0
    qd = PseudoInverse().solve(np.diag([1, 1, 1, 1, 1, 1e-8]), t).qd
    assert np.abs(qd).max() > 1e7


def test_dls_damping_law():
    s = DampedLeastSquares(sigma0=0.02, lambda_max=0.02)
    assert s.damping(0.03) == 0.0
    assert s.damping(0.0) == 0.02
    np.testing.assert_allclose(s.damping(0.01), 0.02 * np.sqrt(1 - 0.25))
