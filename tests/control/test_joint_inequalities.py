"""The rows of a prioritized inequality solved together (issue #26, point 2).

- The level's QP (``priority/inequality.py`` and the compiled ``tp_ineq``, through
  ``_core._ineq``) against scipy's SLSQP on the same problem: the same rates, every bound met.
- A hand-built stack on Arm V1.0 with 2-3 nearly parallel rows against the motion: one row
  activated at a time (the earlier method) left bounds unmet; now every satisfiable bound is met
  (to ACTIVE_TOL), the RCM task keeps its rows exact and the pose task yields.
- Crossing scenes (two PSMs, Arm V1.0 + PSM, three PSMs): the arms never come closer than
  d_safe, recomputed from the logged q with robot.fk and this file's own segment distance.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.optimize import linprog, minimize

from helpers import crossing_scene
from rcmarm import _core
from rcmarm.control import TaskPriority
from rcmarm.control.priority.inequality import ACTIVE_TOL, inequality_level
from rcmarm.control.stack import below_rcm, build_stack
from rcmarm.control.tasks.task import LEVEL_INEQUALITY, Task
from rcmarm.geometry import arm_capsules
from rcmarm.scene import simulate_scene


def _scipy_level(A, lo, N, qd_prev, qd_des, lb, ub):
    """min |qd - qd_des|² over qd = qd_prev + N z with A qd >= lo, lb <= qd <= ub (SLSQP)."""
    c = N.shape[1]
    z0 = N.T @ (qd_des - qd_prev)
    fin = np.isfinite(lo)
    cons = [{"type": "ineq", "fun": lambda z: A[fin] @ (qd_prev + N @ z) - lo[fin],
             "jac": lambda z: A[fin] @ N},
            {"type": "ineq", "fun": lambda z: qd_prev + N @ z - lb, "jac": lambda z: N},
            {"type": "ineq", "fun": lambda z: ub - qd_prev - N @ z, "jac": lambda z: -N}]
    r = minimize(lambda z: 0.5 * (z - z0) @ (z - z0), np.zeros(c), jac=lambda z: z - z0,
                 constraints=cons, method="SLSQP", options={"ftol": 1e-15, "maxiter": 1000})
    return qd_prev + N @ r.x


def _feasible(A, lo, N, qd_prev, lb, ub) -> bool:
    fin = np.isfinite(lo)
    G = np.vstack([-(A[fin] @ N), N, -N])
    h = np.concatenate([A[fin] @ qd_prev - lo[fin], ub - qd_prev, qd_prev - lb])
    r = linprog(np.zeros(N.shape[1]), A_ub=G, b_ub=h - 1e-7, bounds=(None, None))
    return r.status == 0


@pytest.mark.parametrize("seed", range(6))
def test_the_level_qp_is_scipys(seed):
    """2-3 coupled rows (nearly parallel, against qd_des) and random ones, within random rate
    bounds, in the null space of a random level: numpy and compiled equal SLSQP's solution
    (where feasible: every bound met) and each other (1e-9)."""
    rng = np.random.default_rng(seed)
    checked = pushed = 0
    for _ in range(40):
        n = int(rng.integers(4, 10))
        c = int(rng.integers(2, n + 1))
        N = np.linalg.qr(rng.normal(size=(n, n)))[0][:, :c]
        qd_prev = rng.normal(size=n) * 0.01
        qd_des = qd_prev + N @ rng.normal(size=c)
        u = N @ (N.T @ (qd_des - qd_prev))
        u /= np.linalg.norm(u)
        k = int(rng.integers(2, 4))
        A = np.array([-u + 0.02 * rng.normal(size=n) for _ in range(k)])  # coupled rows
        A = np.vstack([A, rng.normal(size=(int(rng.integers(0, 5)), n))])
        lo = A @ qd_prev - rng.uniform(0.0, 0.05, A.shape[0])
        lo[k:][rng.uniform(size=A.shape[0] - k) < 0.3] = -np.inf  # beyond influence
        lb = np.minimum(-rng.uniform(0.3, 2.0, n), qd_prev)
        ub = np.maximum(rng.uniform(0.3, 2.0, n), qd_prev)
        ours, bind = inequality_level(A, lo, np.full(A.shape[0], np.inf), qd_prev, N, qd_des,
                                      lb, ub)
        comp, cbind = _core._ineq(A, lo, N, qd_prev, qd_des, lb, ub)
        assert np.abs(comp - ours).max() < 1e-9 and np.array_equal(bind, cbind)
        assert np.all(ours >= lb) and np.all(ours <= ub)
        if not _feasible(A, lo, N, qd_prev, lb, ub):
            continue
        checked += 1
        fin = np.isfinite(lo)
        assert np.all(A[fin] @ ours - lo[fin] >= -ACTIVE_TOL)  # every bound met
        assert np.allclose(ours - qd_prev, N @ (N.T @ (ours - qd_prev)), atol=1e-12)
        ref = _scipy_level(A, lo, N, qd_prev, qd_des, lb, ub)
        assert np.abs(ref - ours).max() < 1e-6, (ref, ours)
        pushed += bool(bind[:k].any())  # the coupled rows bind: the motion pushed into them
    assert checked >= 20 and pushed >= checked // 2, (checked, pushed)


class Rows(Task):
    """Fixed rows ``A q̇ ≥ lo`` as a prioritized inequality (a hand-built safety task)."""

    type_name = "rows"
    kind = LEVEL_INEQUALITY

    def __init__(self, A, lo):
        super().__init__(1.0, "rows")
        self.A = np.asarray(A, dtype=float)
        self.lo = np.asarray(lo, dtype=float)

    def error(self, ctx):
        return np.zeros(self.A.shape[0])

    def jacobian(self, ctx):
        return self.A

    def bounds(self, ctx):
        return self.lo, np.full(self.lo.size, np.inf)


def _coupled_case(robot, rng, k):
    """At a moving state of Arm V1.0: k rows nearly parallel (within ~1°) against the
    rates the default stack asks for, each allowing a little of that motion."""
    q = robot.home + rng.uniform(-0.05, 0.05, robot.n)
    X = robot.pose(q, robot.arm.eef_frame).copy()
    X[:3, 3] += rng.normal(size=3) * 0.01
    free = TaskPriority(backend="reference")
    free.reset(robot, q)
    qd0 = free.step(robot, q, X).qd
    u = qd0 / np.linalg.norm(qd0)
    A = np.array([-0.4 * (u + 0.015 * rng.normal(size=robot.n)) for _ in range(k)])
    lo = A @ qd0 * rng.uniform(0.1, 0.4, k)  # A qd0 < lo < 0: each row cuts the motion
    return q, X, A, lo


@pytest.mark.parametrize("k", [2, 3])
def test_coupled_rows_are_all_held(arm_v1, k):
    """2 or 3 coupled rows below the RCM task: every bound met in every case (one row at a
    time left some unmet: the damped solve of nearly dependent rows pinned to different
    bounds), the RCM rows exact (the level above unchanged)."""
    rng = np.random.default_rng(k)
    rcm = build_stack("rcm").tasks[0]
    unmet = 0
    for _ in range(12):
        q, X, A, lo = _coupled_case(arm_v1, rng, k)
        ctrl = TaskPriority(below_rcm(build_stack().tasks, [Rows(A, lo)]), backend="reference")
        ctrl.reset(arm_v1, q)
        st = ctrl.step(arm_v1, q, X)
        unmet += bool(np.any(A @ st.qd - lo < -ACTIVE_TOL))
        rep = {r.name: r for r in st.tasks}
        assert rep["rows"].rank > 0 and rep["rows"].residual <= ACTIVE_TOL
        # the RCM task's rows as without the inequality (its level is above)
        alone = TaskPriority([rcm, build_stack("joint_limits").tasks[0]], backend="reference")
        alone.reset(arm_v1, q)
        assert rep["rcm"].residual < 1e-9
        ctx_rcm = arm_v1.jacobian(q, arm_v1.arm.rcm_frame)[:3]
        ref_rcm = alone.step(arm_v1, q, X)
        assert np.allclose(ctx_rcm @ st.qd, ctx_rcm @ ref_rcm.qd, atol=1e-9)
    assert unmet == 0


def _seg_dist(P1, Q1, P2, Q2):
    """Distance between segments [P1, Q1] and [P2, Q2] ((N, 3) each): the smallest of the
    interior critical point (if inside the unit square) and the four end-point-to-segment
    distances: a direct minimisation, not the Ericson code of rcmarm.geometry."""
    def point_seg(p, a, b):
        d = b - a
        dd = np.einsum("ij,ij->i", d, d)
        t = np.where(dd > 0, np.einsum("ij,ij->i", p - a, d) / np.where(dd > 0, dd, 1), 0)
        t = np.clip(t, 0.0, 1.0)
        return np.linalg.norm(p - (a + t[:, None] * d), axis=1)
    u, v, w = Q1 - P1, Q2 - P2, P1 - P2
    a, b, c = (np.einsum("ij,ij->i", x, y) for x, y in ((u, u), (u, v), (v, v)))
    d, e = np.einsum("ij,ij->i", u, w), np.einsum("ij,ij->i", v, w)
    den = a * c - b * b
    ok = den > 1e-14 * np.maximum(a * c, 1e-300)
    s = np.where(ok, (b * e - c * d) / np.where(ok, den, 1), -1)
    t = np.where(ok, (a * e - b * d) / np.where(ok, den, 1), -1)
    inside = ok & (s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)
    crit = np.linalg.norm(w + s[:, None] * u - t[:, None] * v, axis=1)
    best = np.minimum.reduce([point_seg(P1, P2, Q2), point_seg(Q1, P2, Q2),
                              point_seg(P2, P1, Q1), point_seg(Q2, P1, Q1)])
    return np.where(inside, np.minimum(crit, best), best)


def _world_capsules(arm, Q):
    """Each capsule's end points in the world at every logged q (robot.fk, the capsule's
    frame and points), and its radius."""
    out = []
    for cap in arm_capsules(arm.robot):
        P, R = [], []
        for q in Q:
            T = arm.base @ arm.robot.fk(q)[cap.frame]
            P.append(T[:3, :3] @ cap.a + T[:3, 3])
            R.append(T[:3, :3] @ cap.b + T[:3, 3])
        out.append((np.array(P), np.array(R), cap.radius))
    return out


def _closest(scene, res) -> float:
    caps = {a.name: _world_capsules(a, res.q[a.name]) for a in scene.arms}
    names = list(caps)
    best = np.inf
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            for P1, Q1, r1 in caps[names[i]]:
                for P2, Q2, r2 in caps[names[j]]:
                    best = min(best, float((_seg_dist(P1, Q1, P2, Q2) - r1 - r2).min()))
    return best


#: (models, scenes, seed, crossing_scene's keywords); before the joint solve, 3 of the 30,
#: 4 of the 20 and 1 of the 12 dipped below d_safe (to 9.972, 9.912 and 9.964 mm).
CROSSINGS = [
    (("dvrk_psm_classic", "dvrk_psm_classic"), 30, 0, {}),
    (("arm_v1", "dvrk_psm_classic"), 20, 0, {}),
    (("dvrk_psm_classic",) * 3, 12, 7, {"radius": (0.018, 0.03), "dz": 0.02}),
]


@pytest.mark.parametrize("models, count, seed, kw", CROSSINGS,
                         ids=["two_psm", "v1_psm", "three_psm"])
def test_crossing_scenes_never_below_d_safe(models, count, seed, kw):
    """Arms driven through each other's places (helpers.crossing_scene): the smallest
    capsule distance between any two arms over every logged step stays at d_safe (to the
    damper's second-order remainder, 1 µm); before, 2-3 active rows at once were not all held
    and the arms dipped up to 0.1 mm below it."""
    worst = np.inf
    for s in range(count):
        scene, targets = crossing_scene(models, np.random.default_rng([seed, s]), **kw)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = simulate_scene(scene, targets, max_time=1.5)
        d = _closest(scene, res)
        assert d >= 0.01 - 1e-6, (s, d)
        worst = min(worst, d)
    assert worst < 0.0101  # the avoidance acted: they came to d_safe


def test_own_segment_distance_is_right():
    """The test's distance against a brute-force grid (never below it, within its step)."""
    rng = np.random.default_rng(5)
    P1, Q1, P2, Q2 = (rng.normal(size=(200, 3)) for _ in range(4))
    Q2[:20] = P2[:20] + (Q1[:20] - P1[:20]) * 0.5  # parallel pairs
    d = _seg_dist(P1, Q1, P2, Q2)
    s = np.linspace(0, 1, 201)
    for i in range(0, 200, 7):
        A = P1[i] + s[:, None] * (Q1[i] - P1[i])
        B = P2[i] + s[:, None] * (Q2[i] - P2[i])
        g = np.linalg.norm(A[:, None] - B[None], axis=2).min()
        assert d[i] <= g + 1e-12 and g - d[i] < 0.02 * max(1.0, np.linalg.norm(Q1[i] - P1[i]))

