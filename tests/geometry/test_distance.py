"""Distances of rcmarm.geometry against coal (hpp-fcl, installed with Pinocchio) and brute force."""

from __future__ import annotations

import numpy as np
import pytest

from rcmarm.geometry.distance import (
    closest_segment_segment,
    convex_hull,
    segment_capsule,
    segment_convex,
    segment_halfspace,
    segment_sphere,
)

coal = pytest.importorskip("coal")  # a dependency of pin (the test extra): never skipped in CI

N = 200


def _coal_capsule(a, b, r):
    """A coal capsule (its axis is z, centered) and its placement for the segment [a, b]."""
    d = b - a
    L = float(np.linalg.norm(d))
    z = d / L if L > 0 else np.array([0.0, 0.0, 1.0])
    x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    return coal.Capsule(r, L), coal.Transform3s(R, 0.5 * (a + b))


def _coal_distance(o1, T1, o2, T2):
    req = coal.DistanceRequest()
    req.gjk_tolerance = 1e-12  # the default (1e-6) leaves 1e-7 m on near-parallel capsules
    return coal.distance(o1, T1, o2, T2, req, coal.DistanceResult())


def _segments(rng, k=N, scale=0.1):
    p1, q1 = rng.normal(size=(k, 3)) * scale, rng.normal(size=(k, 3)) * scale
    p2, q2 = rng.normal(size=(k, 3)) * scale, rng.normal(size=(k, 3)) * scale
    return p1, q1, p2, q2


def test_segment_segment_against_coal_and_brute_force():
    rng = np.random.default_rng(1)
    p1, q1, p2, q2 = _segments(rng)
    c1, c2, s, t = closest_segment_segment(p1, q1, p2, q2)
    assert np.all((s >= 0) & (s <= 1) & (t >= 0) & (t <= 1))
    d = np.linalg.norm(c1 - c2, axis=1)
    grid = np.linspace(0, 1, 201)
    for i in range(N):
        r1, r2 = 0.003, 0.005
        o1, T1 = _coal_capsule(p1[i], q1[i], r1)
        o2, T2 = _coal_capsule(p2[i], q2[i], r2)
        dc = _coal_distance(o1, T1, o2, T2)
        if dc > 0:  # coal reports a penetration depth (not a distance) when they overlap
            assert d[i] - r1 - r2 == pytest.approx(dc, abs=1e-9)
        # brute force on a grid: never below the exact minimum, and close to it
        P = p1[i] + grid[:, None] * (q1[i] - p1[i])
        Q = p2[i] + grid[:, None] * (q2[i] - p2[i])
        bf = np.linalg.norm(P[:, None] - Q[None], axis=2).min()
        assert d[i] <= bf + 1e-12 and bf - d[i] < 2e-3


@pytest.mark.parametrize("case", ["parallel", "point_first", "point_second", "both_points",
                                  "collinear"])
def test_segment_segment_degenerate(case):
    a, b = np.array([0.0, 0, 0]), np.array([1.0, 0, 0])
    c, e = {"parallel": ([0.5, 1, 0], [2.0, 1, 0]), "point_first": ([0.3, 2, 0], [0.3, 2, 0]),
            "point_second": ([0.3, 2, 0], [0.3, 2, 0]), "both_points": ([3.0, 4, 0], [3.0, 4, 0]),
            "collinear": ([2.0, 0, 0], [3.0, 0, 0])}[case]
    c, e = np.array(c), np.array(e)
    if case == "point_first":
        a, b, c, e = c, e, a, b
    if case == "both_points":
        b = a
    c1, c2, _, _ = closest_segment_segment(a, b, c, e)
    expect = {"parallel": 1.0, "point_first": 2.0, "point_second": 2.0, "both_points": 5.0,
              "collinear": 1.0}[case]
    assert np.linalg.norm(c1 - c2) == pytest.approx(expect, abs=1e-15)


def test_segment_sphere_capsule_halfspace_against_coal():
    rng = np.random.default_rng(2)
    p1, q1, p2, q2 = _segments(rng)
    r = 0.004
    for i in range(N):
        o1, T1 = _coal_capsule(p1[i], q1[i], r)
        # sphere
        R = 0.02
        d, w, n = segment_sphere(p1[i], q1[i], p2[i], R)
        T2 = coal.Transform3s(np.eye(3), p2[i])
        dc = _coal_distance(o1, T1, coal.Sphere(R), T2)
        if dc > 0:
            assert d - r == pytest.approx(dc, abs=1e-9)
        assert np.linalg.norm(w - p2[i]) - R == pytest.approx(d, abs=1e-12)
        # capsule
        d, w, o, n = segment_capsule(p1[i], q1[i], p2[i], q2[i], 0.01)
        o2, T2 = _coal_capsule(p2[i], q2[i], 0.01)
        dc = _coal_distance(o1, T1, o2, T2)
        if dc > 0:
            assert d - r == pytest.approx(dc, abs=1e-9)
        # half-space: free side n, the forbidden solid {n x <= n p} is coal.s Halfspace(n, n p)
        nrm = rng.normal(size=3)
        nrm /= np.linalg.norm(nrm)
        d, w, n = segment_halfspace(p1[i], q1[i], p2[i], nrm)
        dc = _coal_distance(o1, T1, coal.Halfspace(nrm, float(nrm @ p2[i])),
                            coal.Transform3s())
        if dc > 0:
            assert d - r == pytest.approx(dc, abs=1e-9)
        ends = [nrm @ (p1[i] - p2[i]), nrm @ (q1[i] - p2[i])]  # inside: the deeper end
        assert d == pytest.approx(min(ends), abs=1e-15)


def test_segment_convex_against_coal():
    rng = np.random.default_rng(3)
    V = rng.normal(size=(30, 3)) * 0.03
    A, c, tris = convex_hull(V)
    pts = coal.StdVec_Vec3s()
    for v in V:
        pts.append(v)
    hull = coal.Convex.convexHull(pts, False, "")  # the same hull, and coal's own GJK
    p1, q1, _, _ = _segments(rng, 100)
    inside = 0
    for i in range(100):
        d, w, n = segment_convex(p1[i], q1[i], A, c, tris)
        o1, T1 = _coal_capsule(p1[i], q1[i], 1e-9)
        dc = _coal_distance(o1, T1, hull, coal.Transform3s())
        if d > 0:
            assert d == pytest.approx(dc, abs=1e-7)
            assert np.all(A @ (w - d * n) <= c + 1e-7)  # the polytope's witness is in it
        else:
            inside += 1
            assert dc <= 1e-7
    assert 0 < inside < 100  # both branches are exercised


def test_convex_inside_depth_of_a_point_is_exact():
    V = np.array([[x, y, z] for x in (-1, 1) for y in (-2, 2) for z in (-3, 3)], dtype=float)
    A, c, tris = convex_hull(V)
    p = np.array([0.5, 0.0, 0.0])
    d, w, n = segment_convex(p, p, A, c, tris)
    assert d == pytest.approx(-0.5, abs=1e-12)
    np.testing.assert_allclose(n, [1, 0, 0], atol=1e-12)
    d, _, _ = segment_convex(np.array([3.0, 0, 0]), np.array([3.0, 0, 0]), A, c, tris)
    assert d == pytest.approx(2.0, abs=1e-9)
