"""Signed segment distances from triangle meshes (rcmarm.geometry.mesh_distance) against brute
force: every triangle's closest point, and the sign by the generalized winding number, on
concave closed meshes (an L and a U of voxels, a torus) and an open surface."""

from __future__ import annotations

import numpy as np
import pytest
from tests.helpers import (
    brute_segment_mesh,
    brute_signed_segment_mesh,
    torus_mesh,
    voxel_mesh,
    winding_number,
)

from rcmarm.exceptions import MeshError

pytest.importorskip("coal")
from rcmarm.geometry.mesh_distance import TriangleMesh  # noqa: E402


def _l_mesh():
    m = np.zeros((3, 3, 2), bool)
    m[0, :, :] = True
    m[:, 0, :] = True  # an L, two voxels thick: a reflex edge and concave corners
    return voxel_mesh(m, 0.01)


def _u_mesh():
    m = np.zeros((3, 3, 1), bool)
    m[0, :, 0] = m[2, :, 0] = m[:, 0, 0] = True
    return voxel_mesh(m, 0.01)


MESHES = {"L": _l_mesh, "U": _u_mesh,
          "torus": lambda: torus_mesh(0.02, 0.007, 36, 18, axis_R=np.array(
              [[1, 0, 0], [0, 0.6, -0.8], [0, 0.8, 0.6]]))}


@pytest.mark.parametrize("name", MESHES)
def test_segment_distances_equal_brute_force(name):
    V, T = MESHES[name]()
    mesh = TriangleMesh(V, T, closed=True)
    lo, hi = V.min(axis=0) - 0.01, V.max(axis=0) + 0.01
    rng = np.random.default_rng(5)
    inside = outside = 0
    for k in range(200):  # every other one short, within the mesh's box (inside, often)
        a = rng.uniform(lo, hi) if k % 2 else rng.uniform(V.min(axis=0), V.max(axis=0))
        b = a + rng.normal(size=3) * (rng.choice([1e-3, 5e-3, 2e-2]) if k % 2 else 1e-3)
        d, w, g = mesh.segment_distance(a, b)
        ref = brute_signed_segment_mesh(V, T, a, b)
        assert d == pytest.approx(ref, abs=1e-12), (a, b)
        inside += ref < 0
        outside += ref > 0
        # the witness is on the segment and |d| away from the surface; g is a unit vector
        s = np.dot(w - a, b - a) / np.dot(b - a, b - a)
        assert -1e-12 <= s <= 1 + 1e-12
        np.testing.assert_allclose(w, a + s * (b - a), atol=1e-12)
        if d != 0.0:  # (crossing: coal's penetration witness, some point of the segment)
            assert brute_segment_mesh(V, T, w, w) == pytest.approx(abs(d), abs=1e-12)
        assert np.linalg.norm(g) == pytest.approx(1.0)
    assert inside >= 5 and outside >= 50  # both sides were tried


@pytest.mark.parametrize("name", MESHES)
def test_direction_is_the_gradient(name):
    """Moving the witness's segment by h along g raises d by h (first order)."""
    V, T = MESHES[name]()
    mesh = TriangleMesh(V, T, closed=True)
    rng = np.random.default_rng(6)
    lo, hi = V.min(axis=0) - 0.005, V.max(axis=0) + 0.005
    n = 0
    while n < 40:
        a = rng.uniform(lo, hi)
        b = a + rng.normal(size=3) * 3e-3
        d, _, g = mesh.segment_distance(a, b)
        if abs(d) < 1e-4:
            continue
        h = 1e-7
        d2 = brute_signed_segment_mesh(V, T, a + h * g, b + h * g)
        assert (d2 - d) / h == pytest.approx(1.0, abs=1e-3)
        n += 1


@pytest.mark.parametrize("name", MESHES)
def test_sign_equals_the_winding_number_near_the_surface(name):
    """Points 1e-7 m off the surface, next to the vertices and edges (the concave ones too),
    are inside exactly where the generalized winding number says so."""
    V, T = MESHES[name]()
    mesh = TriangleMesh(V, T, closed=True)
    rng = np.random.default_rng(7)
    P = V[T]
    # near vertices, edge midpoints and faces, pushed 1e-7 m in random directions
    base = np.concatenate([V, 0.5 * (P[:, 0] + P[:, 1]), P.mean(axis=1)])
    X = base + rng.normal(size=base.shape) * 1e-7
    wn = winding_number(V, T, X)
    s = np.array([mesh.signed_point(x) for x in X])
    keep = np.abs(s) > 1e-10
    assert keep.sum() > 0.9 * len(X)
    np.testing.assert_array_equal(s[keep] < 0, wn[keep] > 0.5)


def test_orientation_of_a_closed_mesh_does_not_matter():
    V, T = _l_mesh()
    a, b = np.array([0.015, 0.015, 0.005]), np.array([0.015, 0.025, 0.005])
    d1 = TriangleMesh(V, T, closed=True).segment_distance(a, b)[0]
    d2 = TriangleMesh(V, T[:, ::-1], closed=True).segment_distance(a, b)[0]
    assert d1 == d2 == pytest.approx(brute_signed_segment_mesh(V, T, a, b), abs=1e-12)
    inside = np.array([0.005, 0.015, 0.01])
    assert TriangleMesh(V, T[:, ::-1], closed=True).signed_point(inside) < 0


def test_open_surface_sign_is_its_orientation():
    """A bumpy open sheet (z = f(x, y), normals up): above is allowed (> 0), below not."""
    n = 12
    x = np.linspace(-0.02, 0.02, n)
    X, Y = np.meshgrid(x, x, indexing="ij")
    Z = 0.004 * np.sin(150 * X) * np.cos(120 * Y)
    V = np.stack([X, Y, Z], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a, b, c, d = i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1
    T = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                        np.stack([a, c, d], -1).reshape(-1, 3)])
    sheet = TriangleMesh(V, T, closed=False)
    rng = np.random.default_rng(8)
    step = x[1] - x[0]

    def height(px, py):  # the piecewise-linear sheet's z over (px, py)
        i, j = int((px - x[0]) // step), int((py - x[0]) // step)
        u, v = (px - x[i]) / step, (py - x[j]) / step
        za, zb, zc, zd = Z[i, j], Z[i + 1, j], Z[i + 1, j + 1], Z[i, j + 1]
        if u >= v:
            return za + u * (zb - za) + v * (zc - zb)
        return za + v * (zd - za) + u * (zc - zd)

    for _ in range(100):
        p = np.array([*rng.uniform(-0.012, 0.012, 2), 0.0])
        h = rng.uniform(1e-4, 3e-3) * rng.choice([-1, 1])
        q = p + [0, 0, height(p[0], p[1]) + h]
        d = sheet.signed_point(q)
        assert np.sign(d) == np.sign(h)
        assert abs(d) == pytest.approx(brute_segment_mesh(V, T, q, q), abs=1e-12)
    with pytest.raises(MeshError, match="not closed"):
        TriangleMesh(V, T, closed=True)


def test_a_triangle_soup_is_welded():
    V, T = _u_mesh()
    soup = TriangleMesh(None, V[T], closed=True)
    assert len(soup.vertices) == len(V)
    p = np.array([0.015, 0.025, 0.005])  # in the U's notch: outside
    assert soup.signed_point(p) == pytest.approx(brute_signed_segment_mesh(V, T, p, p))
    assert soup.signed_point(p) > 0


@pytest.mark.parametrize("change, match", [
    (lambda V, T: (np.where(V == V.max(), np.nan, V), T), "NaN"),
    (lambda V, T: (V * 1e308, T), "farther than"),
    (lambda V, T: (V, T[:-1]), "not closed"),
    (lambda V, T: (V, np.concatenate([T[:1, ::-1], T[1:]])), "not closed|oriented"),
    (lambda V, T: (V, np.concatenate([T, T[:1]])), "shared by 3"),
    (lambda V, T: (V, np.concatenate([T, [[0, 0, 1]]])), "degenerate"),
    (lambda V, T: (V, T + len(V)), "index"),
    (lambda V, T: (V[:, :2], T), "shape"),
])
def test_bad_meshes_are_refused(change, match):
    V, T = _l_mesh()
    with pytest.raises(MeshError, match=match):
        TriangleMesh(*change(V, T), closed=True)


def test_rows_near_a_concave_corner():
    """Near the L's inner corner a segment gets a row for each wall (both within band of the
    nearest): each row is the segment's true distance from a point of the surface, and the
    nearest row is the mesh distance."""
    V, T = _l_mesh()
    mesh = TriangleMesh(V, T, closed=True)
    # the L's notch is x, y in [0.01, 0.03]; its inner corner edge at x = y = 0.01
    a = np.array([0.013, 0.0135, 0.01])
    b = a + [0.0, 0.0, 0.002]
    shape = mesh.segment_shape(0.002)
    center = 0.5 * (a + b)
    rows = mesh.rows(shape, np.eye(3), center, band=0.001, max_rows=4)
    assert len(rows) >= 2
    d0 = brute_signed_segment_mesh(V, T, a, b)
    assert rows[0][0] == pytest.approx(d0, abs=1e-12)
    normals = []
    for d, w, g in rows:
        assert d0 - 1e-12 <= d <= d0 + 0.001 + 1e-12
        p = w - d * g  # the row's surface point
        assert brute_segment_mesh(V, T, p, p) == pytest.approx(0.0, abs=1e-12)
        s = (w - a) @ (b - a) / ((b - a) @ (b - a))
        np.testing.assert_allclose(w, a + s * (b - a), atol=1e-12)
        normals.append(g)
    # the two walls' directions: +x and +y (the free side of each)
    assert max(g[0] for g in normals) > 0.99 and max(g[1] for g in normals) > 0.99
