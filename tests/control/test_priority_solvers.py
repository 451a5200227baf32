"""Prioritized solvers on plain matrices, against closed forms and independent optimizers
(numpy pinv, scipy null_space/lstsq, scipy linprog)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import null_space
from scipy.optimize import linprog

from rcmarm.control.priority import (
    PRIORITY_SOLVERS,
    GradientProjection,
    HierarchicalQP,
    Level,
    NullSpace,
    SaturationInNullSpace,
    SingularityRobust,
    redundancy_resolution,
)
from rcmarm.control.priority.base import max_feasible_scale

ALL = tuple(PRIORITY_SOLVERS)
STRICT = ("nullspace", "robust", "sns", "hqp")  # strict priority (gradient is not)


def make(name):
    return PRIORITY_SOLVERS[name]()


def rand_levels(rng, n=8, dims=(3, 3, 2), scale=1.0):
    return [Level(f"L{k}", rng.normal(size=(m, n)), scale * rng.normal(size=m))
            for k, m in enumerate(dims)]


def test_registry():
    assert set(ALL) == {"nullspace", "robust", "sns", "hqp", "gradient"}


def test_nullspace_matches_the_two_level_closed_form(rng):
    for _ in range(20):
        L1, L2 = rand_levels(rng, dims=(3, 4))
        J1p = np.linalg.pinv(L1.J)
        N1 = np.eye(8) - J1p @ L1.J
        ref = J1p @ L1.t + np.linalg.pinv(L2.J @ N1) @ (L2.t - L2.J @ J1p @ L1.t)
        np.testing.assert_allclose(NullSpace().solve([L1, L2]).qd, ref, atol=1e-10)


@pytest.mark.parametrize("name", STRICT)
def test_strict_priority_against_nested_least_squares(name, rng):
    """Level 3 is solved in the least-squares sense over {J1 q̇ = t1, J2 q̇ = t2}, min norm."""
    for _ in range(10):
        L1, L2, L3 = rand_levels(rng, dims=(3, 3, 4))  # 10 rows on 8 joints: L3 incompatible
        qd = make(name).solve([L1, L2, L3]).qd
        np.testing.assert_allclose(L1.J @ qd, L1.t, atol=1e-9)
        np.testing.assert_allclose(L2.J @ qd, L2.t, atol=1e-9)
        A12 = np.vstack([L1.J, L2.J])
        q12 = np.linalg.lstsq(A12, np.concatenate([L1.t, L2.t]), rcond=None)[0]
        Z = null_space(A12)
        u = np.linalg.lstsq(L3.J @ Z, L3.t - L3.J @ q12, rcond=None)[0]
        ref = q12 + Z @ u
        np.testing.assert_allclose(L3.J @ qd, L3.J @ ref, atol=1e-8)


@pytest.mark.parametrize("name", STRICT)
def test_a_lower_level_never_changes_a_higher_one(name, rng):
    for _ in range(10):
        L1, L2, L3 = rand_levels(rng, dims=(3, 3, 3))
        lb, ub = -np.abs(rng.normal(size=8)) * 0.3, np.abs(rng.normal(size=8)) * 0.3
        s = make(name)
        base = s.solve([L1, L2], lb, ub).qd
        for extra in ([L1, L2, L3], [L1, L2, L3._replace(t=10 * L3.t)],
                      [L1, L2, Level("I", np.eye(8), rng.normal(size=8), True)]):
            qd = s.solve(extra, lb, ub).qd
            np.testing.assert_allclose(L1.J @ qd, L1.J @ base, atol=1e-9)
            np.testing.assert_allclose(L2.J @ qd, L2.J @ base, atol=1e-9)
        other = s.solve([L1, L2._replace(t=-3 * L2.t)], lb, ub).qd
        np.testing.assert_allclose(L1.J @ other, L1.J @ base, atol=1e-9)


def test_gradient_projection_is_the_documents_formula(rng):
    for _ in range(10):
        J = rng.normal(size=(6, 11))
        t, qd0 = rng.normal(size=6), rng.normal(size=11)
        Jp = np.linalg.pinv(J)
        ref = Jp @ t + (np.eye(11) - Jp @ J) @ qd0
        qd = redundancy_resolution(J, t, qd0)
        np.testing.assert_allclose(qd, ref, atol=1e-10)
        np.testing.assert_allclose(J @ qd, t, atol=1e-10)
        # q̇₀ only acts in the null space; with one task it equals the recursive method
        lv = [Level("task", J, t), Level("objective", np.eye(11), qd0, True)]
        np.testing.assert_allclose(GradientProjection().solve(lv).qd, ref, atol=1e-10)
        np.testing.assert_allclose(NullSpace().solve(lv).qd, ref, atol=1e-10)


def test_gradient_projection_shares_conflicts_instead_of_prioritizing(rng):
    L1, L2 = rand_levels(rng, n=4, dims=(3, 3))  # 6 rows, 4 joints: conflict
    qd = GradientProjection().solve([L1, L2]).qd
    ref = np.linalg.lstsq(np.vstack([L1.J, L2.J]), np.concatenate([L1.t, L2.t]), rcond=None)[0]
    np.testing.assert_allclose(qd, ref, atol=1e-9)
    assert np.linalg.norm(L1.J @ qd - L1.t) > 1e-3  # the first task is not met exactly


# ---------------------------------------------------------------- algorithmic singularity
def _algorithmic(eps):
    """J1, J2 each full rank (σ = 1); J2 P1 = [0, ε, 0] loses rank as ε → 0."""
    return [Level("L1", np.array([[1.0, 0.0, 0.0]]), np.array([1.0])),
            Level("L2", np.array([[1.0, eps, 0.0]]), np.array([0.0]))]


def test_nullspace_blows_up_like_one_over_sigma_robust_stays_bounded():
    rob, chi = SingularityRobust(), SingularityRobust(form="chiaverini")
    for eps in (1e-1, 1e-2, 1e-3, 1e-5, 1e-7):
        lv = _algorithmic(eps)
        ns = NullSpace().solve(lv)
        assert ns.levels[1].sigma_min == pytest.approx(eps, rel=1e-9)
        # q̇ = [1, −1/ε, 0]: |q̇|·σ → |t₂ − J₂ q̇₁| = 1
        assert np.linalg.norm(ns.qd) * eps == pytest.approx(1.0, rel=1e-2)
        for s in (rob, chi):
            qd = s.solve(lv).qd
            assert np.linalg.norm(qd) <= 1.0 + 1.0 / 0.02 + 1e-9
            assert qd[0] == pytest.approx(1.0, abs=1e-12)  # the primary task still exact
    # away from the singularity the damped form is the plain one
    lv = _algorithmic(0.5)
    np.testing.assert_allclose(rob.solve(lv).qd, NullSpace().solve(lv).qd, atol=1e-14)


# ---------------------------------------------------------------- bounds: SNS and HQP
def lp_scale(J, t, lb, ub):
    """Independent optimum: max s s.t. J q̇ = s t, lb ≤ q̇ ≤ ub, 0 ≤ s ≤ 1 (scipy linprog)."""
    n = J.shape[1]
    c = np.zeros(n + 1)
    c[-1] = -1.0
    res = linprog(c, A_eq=np.hstack([J, -t[:, None]]), b_eq=np.zeros(len(t)),
                  bounds=[*zip(lb, ub, strict=True), (0.0, 1.0)], method="highs")
    assert res.status == 0
    return res.x[-1]


def test_max_feasible_scale_against_a_fine_grid(rng):
    for _ in range(50):
        a, b = rng.normal(size=5), 0.1 * rng.normal(size=5)
        lb, ub = -np.abs(rng.normal(size=5)), np.abs(rng.normal(size=5))
        s, _ = max_feasible_scale(a, b, lb, ub)
        grid = np.linspace(0, 1, 20001)[:, None]
        ok = grid[np.all((grid * a + b >= lb) & (grid * a + b <= ub), axis=1), 0]
        if not ok.size:
            assert s == -1.0
        else:
            assert s == pytest.approx(ok.max(), abs=1e-4)


@pytest.mark.parametrize("name", ["sns", "hqp"])
def test_single_task_scaled_not_distorted_within_bounds(name, rng):
    solver = make(name)
    exact = 0
    for _ in range(30):
        J = rng.normal(size=(3, 7))
        t = 3.0 * rng.normal(size=3)
        lb, ub = -np.full(7, 0.5), np.full(7, 0.5)
        sol = solver.solve([Level("task", J, t)], lb, ub)
        qd, s = sol.qd, sol.levels[0].scale
        assert np.all(qd >= lb - 1e-12) and np.all(qd <= ub + 1e-12)
        assert 0.0 <= s <= 1.0
        if sol.levels[0].damping > 0.0:  # near a singularity the damping bends it a little
            continue
        exact += 1
        np.testing.assert_allclose(J @ qd, s * t, atol=1e-8)  # direction kept
        s_lp = lp_scale(J, t, lb, ub)
        assert s <= s_lp + 1e-7  # nobody beats the optimum
        if name == "hqp":
            assert s == pytest.approx(s_lp, abs=1e-6)  # HQP is the optimum (SNS: heuristic)
    assert exact >= 25


def test_sns_without_active_bounds_is_the_recursive_method(rng):
    for _ in range(10):
        lv = rand_levels(rng, dims=(3, 3, 2), scale=0.01)
        big = np.full(8, 1e3)
        np.testing.assert_allclose(SaturationInNullSpace(damping=False).solve(lv, -big, big).qd,
                                   NullSpace().solve(lv).qd, atol=1e-10)
        np.testing.assert_allclose(HierarchicalQP().solve(lv, -big, big).qd,
                                   NullSpace().solve(lv).qd, atol=1e-10)


def test_sns_saturates_a_joint_and_keeps_the_task_with_the_others():
    # 1 task row, 3 joints: the min-norm solution needs joint 0 beyond its bound; joint 0 is
    # saturated and the others take over: the task is met in full (s = 1).
    J = np.array([[1.0, 1.0, 1.0]])
    t = np.array([3.0])
    lb, ub = np.array([-0.5, -5, -5]), np.array([0.5, 5, 5])
    sol = SaturationInNullSpace().solve([Level("task", J, t)], lb, ub)
    np.testing.assert_allclose(sol.qd, [0.5, 1.25, 1.25], atol=1e-12)
    assert sol.levels[0].scale == 1.0


def test_hqp_falls_back_to_least_squares_for_an_incompatible_level(rng):
    L1 = Level("L1", rng.normal(size=(3, 6)), rng.normal(size=3))
    L2 = Level("posture", np.eye(6), 5 * rng.normal(size=6), True)  # rank 3 left of 6 rows
    lb, ub = -np.full(6, 2.0), np.full(6, 2.0)
    sol = HierarchicalQP().solve([L1, L2], lb, ub)
    assert np.all(sol.qd >= lb - 1e-9) and np.all(sol.qd <= ub + 1e-9)
    np.testing.assert_allclose(L1.J @ sol.qd, L1.t, atol=1e-8)
    assert 0.0 <= sol.levels[1].scale <= 1.0
